# The shape branch of the shipped weights trained on with proposal-feature dropout: trained without
# it, its skip-propagation encoder ignores the points (benchmarks/shape_code_sources.py, 40 val
# rooms, top 10 proposals: occupancy IoU 0.663 with each proposal's own points, 0.658 with another
# room's, 0.402 with another room's proposal feature), so the code is the detector's feature. Half
# of the kept proposals reach the encoder without their feature, which makes it learn from the
# points. Detector frozen (the completion stage).
# rfdnet train --stage completion --init rfdnet/weights/rfdnet-synth.safetensors --data data/mixed600
# Tried, not shipped: the encoder then read the points, but scored lower with both inputs (0.679
# against 0.687, top 5 proposals; docs/results/shape.md, checkpoints/completion-fdrop).
base: cpu-small-completion-40k-more.yaml
shape:
  feature_dropout: 0.5
train:
  epochs: 16
  lr_end_to_end: 3.0e-4
  lr_step_epochs: 10
  val_every: 16
