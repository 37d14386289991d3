# Refine stage 3: the box refiner alone for 8 epochs after a stage that moved the features under it.
# Run three times, each on data/mixed600: after the first completion-oracle.yaml run, and after each
# of the two joint-oracle.yaml runs. ΔR keeps its bound.
base: ../../configs/cpu-small.yaml
data:
  num_points: 40000
shape:
  num_proposals: 10
  align_max_delta: 0.5
  box_refinement: true
  refiner_lr: 2.5e-4
train:
  lr_step_epochs: 4
  epochs: 8
  val_every: 8
