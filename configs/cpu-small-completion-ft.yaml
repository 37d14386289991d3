# The shape branch of a trained model re-fitted to a detector trained further on its own
# (rfdnet train --stage completion --init WEIGHTS --init-detector DETECTION_RUN/best.pt): the
# detector stays frozen, the shape branch starts trained, so a rate between the completion stage's
# 1e-3 and the paper's 1e-4.
base: cpu-small.yaml
train:
  epochs: 15
  lr_end_to_end: 3.0e-4
  lr_step_epochs: 10
  val_every: 15                          # detection is frozen: its val mAP cannot change
