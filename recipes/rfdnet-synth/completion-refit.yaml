# Completion stage 2: the shape branch of the weights from joint.yaml re-fitted, detector frozen, to
# the detector of detection-mixed600.yaml (--init WEIGHTS --init-detector its best.pt), data/mixed600,
# 20K points. The branch starts trained, so a rate between 1e-3 and the paper's 1e-4.
base: ../../configs/cpu-small.yaml
train:
  lr_end_to_end: 3.0e-4
  lr_step_epochs: 10
  epochs: 15
  val_every: 15                          # the detector is frozen: its val mAP cannot change
