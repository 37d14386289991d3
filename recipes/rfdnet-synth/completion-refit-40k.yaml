# Completion stage 3: completion-refit.yaml at 40K points: the shape branch of the weights from
# completion-refit.yaml re-fitted, detector frozen, to detection-40k.yaml's best.pt, data/mixed600.
base: ../../configs/cpu-small.yaml
data:
  num_points: 40000
train:
  lr_end_to_end: 3.0e-4
  lr_step_epochs: 10
  epochs: 15
  val_every: 15                          # the detector is frozen: its val mAP cannot change
