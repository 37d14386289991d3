# The completion stage (detector frozen) run again after the joint stage on the branch from the
# 18000-step oracle (cpu-small-joint-oracle-ft.yaml, then cpu-small-refine-joint-oracle-ft.yaml, on
# checkpoints/completion-oracle-long): that joint stage's training occupancy IoU still rose
# (0.711 -> 0.729) while its validation detection mAP@0.5 fell (0.728 -> 0.702 against the branch
# before), so the shape branch trains on here with the detector fixed. The rate starts where that
# joint stage started and halves every 3 epochs.
# rfdnet train --stage completion --init runs/refine-joint-oracle-long/last.pt --data data/mixed600
base: cpu-small-completion-oracle-init.yaml
train:
  lr_end_to_end: 5.0e-5
