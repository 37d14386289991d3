# Four more epochs of the completion stage on mixed1500 (cpu-small-completion-mixed1500.yaml ended
# with training occupancy IoU still rising, 0.741 -> 0.743 in its last epoch), from its last
# checkpoint at twice its last rate, halved every 2 epochs.
# Not kept: validation IoU at 32^3 0.662 -> 0.656 on 24 rooms (docs/results/shape.md).
# rfdnet train --stage completion --init runs/completion-mixed1500/last.pt --data data/mixed1500
base: cpu-small-completion-mixed1500.yaml
train:
  epochs: 4
  lr_end_to_end: 2.5e-5
  val_every: 4
