# The box refiner of cpu-small-refine-40k.yaml trained on: its validation mAP was still rising at
# epoch 30 (0.655 -> 0.680 over the last 10 epochs at 5e-4), so 30 more epochs from the shipped
# weights at the rate it ended on, halved after 15.
# rfdnet train --stage refine --init rfdnet/weights/rfdnet-synth.safetensors --data data/mixed600
base: cpu-small-refine-40k.yaml
shape:
  refiner_lr: 5.0e-4
train:
  epochs: 30
  lr_step_epochs: 15
  val_every: 10
