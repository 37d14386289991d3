# The joint stage of cpu-small-joint-40k.yaml continued: end to end at the paper's 1e-4 for longer,
# since its training occupancy IoU was still rising (0.695 -> 0.705 over its last epochs).
# rfdnet train --stage joint --init runs/joint-40k/last.pt --data data/mixed600
# About 145 s per epoch on 2 cores.
base: cpu-small-joint-40k.yaml
train:
  epochs: 40
  lr_step_epochs: 30
  val_every: 10
