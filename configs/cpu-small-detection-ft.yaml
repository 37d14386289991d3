# The cpu-small detector, trained further on a bigger room set (rfdnet train --stage detection
# --init DETECTION_RUN/last.pt --data data/mixed600): it had stopped gaining on the 160 training
# rooms of data/synth200. A fresh Adam at half the first stage's rate, halved every 20 epochs.
base: cpu-small.yaml
train:
  epochs: 60
  lr_pretrain: 5.0e-4
  lr_step_epochs: 20
  val_every: 5
