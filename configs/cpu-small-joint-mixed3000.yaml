# The joint stage (end to end, L_box + λ L_shape, paper Eq. 3) on the shipped weights (the completion
# stage on mixed3000, two epochs), on the same 2940 training rooms: the backbone has not trained
# beside this branch since the longer-oracle joint stage. One epoch of 368 steps at the rate where
# that completion stage ended (2.5e-5), to keep the detector near where it is; the box refiner
# trains on at the completion stage's rate.
# Not kept: validation IoU at 32^3 0.664 and completion mAP@0.5 0.483 on 24 rooms against the shipped
# 0.676 / 0.545 (docs/results/shape.md).
# rfdnet train --stage joint --init rfdnet/weights/rfdnet-synth.safetensors --data data/mixed3000
base: cpu-small-joint-oracle-ft.yaml
train:
  epochs: 1
  lr_end_to_end: 2.5e-5
  lr_step_epochs: 1
  val_every: 1
