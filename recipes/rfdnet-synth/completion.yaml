# Completion stage 1: the shape branch from scratch on the frozen detector of detection.yaml
# (--init its best.pt), data/synth200. 1000 steps (50 epochs of 20), far fewer than the paper
# trains, so a rate 10x the paper's 1e-4.
base: ../../configs/cpu-small.yaml
train:
  lr_end_to_end: 1.0e-3
  lr_step_epochs: 30
  epochs: 50
  val_every: 15                          # the detector is frozen: its val mAP cannot change
