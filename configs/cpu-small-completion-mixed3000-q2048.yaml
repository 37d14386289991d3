# The completion stage (detector frozen) on the shipped weights with the paper's 2048 occupancy
# queries per object (1024 inside, 1024 outside; cpu-small halves them), on mixed3000's 2940
# training rooms: one epoch of 368 steps at 2.5e-5, the rate where the shipped completion stage ended.
# The guess tested: twice the queries per object give thin parts (table tops, legs, shelves) more
# labelled points near their surfaces in every step.
# Not kept: validation IoU at 32^3 0.664 and completion mAP@0.5 0.535 on 24 rooms against the shipped
# 0.676 / 0.545 (docs/results/shape.md; record in checkpoints/completion-mixed3000-q2048).
# rfdnet train --stage completion --init rfdnet/weights/rfdnet-synth.safetensors --data data/mixed3000
base: cpu-small-completion-mixed3000.yaml
shape:
  num_queries: 2048
train:
  epochs: 1
  lr_end_to_end: 2.5e-5
  lr_step_epochs: 1
  val_every: 1
