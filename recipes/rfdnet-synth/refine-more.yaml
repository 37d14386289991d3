# Refine stage 2: the box refiner of refine.yaml 30 more epochs (its validation mAP@0.5 was still
# rising), at the rate it ended on, halved after 15; data/mixed600.
base: ../../configs/cpu-small.yaml
data:
  num_points: 40000
shape:
  num_proposals: 10
  box_refinement: true
  refiner_lr: 5.0e-4
train:
  lr_step_epochs: 15
  epochs: 30
  val_every: 10
