# Detection stage 2: the detector of detection.yaml (--init its last.pt) trained on on data/mixed600's
# 480 training rooms, at 20K points: a fresh Adam at half the first stage's rate, halved every 20 epochs.
base: ../../configs/cpu-small.yaml
train:
  lr_pretrain: 5.0e-4
  lr_step_epochs: 20
  epochs: 60
