# Joint stage 3: end to end (paper Eq. 3) on an oracle-initialised shape branch, whose backbone had
# not yet trained beside it. Run twice, each on data/mixed600: on the 6000-step oracle's branch and on
# the 18000-step one's. ΔR stays bounded; the rate starts at half the paper's 1e-4 and halves every
# 4 epochs; the box refiner trains on at the completion stage's rate.
base: ../../configs/cpu-small.yaml
data:
  num_points: 40000
shape:
  align_max_delta: 0.5
  box_refinement: true
  refiner_lr: 1.0e-4
train:
  lr_end_to_end: 5.0e-5
  lr_step_epochs: 4
  epochs: 10
  val_every: 10
