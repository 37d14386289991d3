# The completion stage (detector frozen) on the weights of checkpoints/refine-joint-oracle-long with
# three times the training rooms: mixed1500 (seed 3, 1440 training rooms) instead of mixed600's 480.
# The same stage on mixed600's rooms (cpu-small-completion-joint-oracle-long.yaml, 12 epochs) raised
# training occupancy IoU (0.727 -> 0.737) and not validation; the guess tested here is that the
# branch is held back by its rooms rather than its steps.
# The rate starts where that run started and halves every 2 epochs (an epoch is 180 steps here).
# rfdnet train --stage completion --init runs/refine-joint-oracle-long/last.pt --data data/mixed1500
base: cpu-small-completion-oracle-init.yaml
train:
  epochs: 6
  lr_end_to_end: 5.0e-5
  lr_step_epochs: 2
  val_every: 6
