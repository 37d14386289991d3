# The shape branch of the shipped weights trained on with the detector frozen, its rate halved
# every 5 epochs: on oracle inputs (benchmarks/decoder_capacity.py, docs/results/shape.md) the
# same encoder and decoder levelled off at 0.70 occupancy IoU under a constant rate and reached
# 0.745 once the rate was halved below 1.25e-4. The box refiner trains on at the same rates.
# rfdnet train --stage completion --init rfdnet/weights/rfdnet-synth.safetensors --data data/mixed600
# Tried, not shipped: stopped after 12 of 20 epochs (checkpoints/completion-anneal), training
# occupancy IoU 0.705 -> 0.710 and the validation shape code unchanged (0.687; docs/results/shape.md).
base: cpu-small-completion-40k-more.yaml
shape:
  refiner_lr: 1.0e-4
train:
  epochs: 20
  lr_end_to_end: 1.0e-4
  lr_step_epochs: 5
  val_every: 20
