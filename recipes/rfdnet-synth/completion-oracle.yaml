# The completion stage (detector frozen) on a network whose shape encoder and decoder were first
# trained on oracle inputs (tools/decoder_capacity.py --save, put in by tools/oracle_shape_init.py,
# which also zeroes group & align's (ΔR, Δc)), data/mixed600. Run twice: on the 6000-step oracle
# and on the 18000-step one. The rate halves every 3 epochs, as the oracle's did. ΔR is soft-clipped
# to +-0.5 per entry (ShapeConfig.align_max_delta, not in the paper). The box refiner trains on.
base: ../../configs/cpu-small.yaml
data:
  num_points: 40000
shape:
  align_max_delta: 0.5
  box_refinement: true
  refiner_lr: 1.0e-4
train:
  lr_step_epochs: 3
  epochs: 12
  val_every: 12
