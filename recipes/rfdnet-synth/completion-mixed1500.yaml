# The completion stage (detector frozen) on the 1440 training rooms of data/mixed1500, from the
# last refine-short.yaml run's last.pt: the rate the joint stage started at, halved every 2 epochs
# (an epoch is 180 steps here).
base: ../../configs/cpu-small.yaml
data:
  num_points: 40000
shape:
  align_max_delta: 0.5
  box_refinement: true
  refiner_lr: 1.0e-4
train:
  lr_end_to_end: 5.0e-5
  lr_step_epochs: 2
  epochs: 6
  val_every: 6
