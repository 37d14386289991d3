# The joint stage (end to end, L_box + λ L_shape, paper Eq. 3) on the weights shipped with the
# oracle-initialised shape branch (cpu-small-completion-oracle-init.yaml, then
# cpu-small-refine-oracle-ft.yaml): the backbone has not yet trained beside that branch. ΔR stays
# bounded; the rate starts at half the paper's 1e-4, nearer where the completion stage ended, and
# halves every 4 epochs. The box refiner trains on at the completion stage's rate.
# rfdnet train --stage joint --init rfdnet/weights/rfdnet-synth.safetensors --data data/mixed600
base: cpu-small-joint-40k.yaml
shape:
  box_refinement: true
  align_max_delta: 0.5
  refiner_lr: 1.0e-4
train:
  epochs: 10
  lr_end_to_end: 5.0e-5
  lr_step_epochs: 4
  val_every: 10
