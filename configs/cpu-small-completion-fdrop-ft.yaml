# cpu-small-completion-fdrop.yaml's run trained on without the dropout: its encoder had come to
# read the points, and this asks whether, with the feature always there again, it combines both.
# rfdnet train --stage completion --init runs/completion-fdrop/last.pt --data data/mixed600
# Tried, not shipped: lower still, 0.669 (docs/results/shape.md, checkpoints/completion-fdrop-ft).
base: cpu-small-completion-fdrop.yaml
shape:
  feature_dropout: 0.0
train:
  epochs: 8
  lr_end_to_end: 1.5e-4
  lr_step_epochs: 8
  val_every: 8
