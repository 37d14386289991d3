# The mixed600 detector at twice the input points (40K): small objects (trash bins, displays) get
# twice the points, for about 12% more time per training step (docs/results/detector_speed.md).
# rfdnet train --stage detection --init checkpoints/det-ft600/best.pt --data data/mixed600
base: cpu-small-detection-ft.yaml
data:
  num_points: 40000
train:
  epochs: 18
  lr_pretrain: 2.5e-4
  lr_step_epochs: 10
  val_every: 6
