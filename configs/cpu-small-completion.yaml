# Stage 2 of cpu-small: the shape branch on the frozen detector (rfdnet train --stage completion
# --init DETECTION_RUN/best.pt). 1000 steps (50 epochs of 20), far fewer than the paper trains, so
# a learning rate 10x the paper's 1e-4 for a shape branch that starts from scratch.
base: cpu-small.yaml
train:
  epochs: 50
  lr_end_to_end: 1.0e-3
  lr_step_epochs: 30
  val_every: 15                          # detection is frozen: its val mAP cannot change
