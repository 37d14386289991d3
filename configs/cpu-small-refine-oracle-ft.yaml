# The box refiner trained on alone after cpu-small-completion-oracle-init.yaml's run: it reads the
# denoiser's foreground probabilities, which that run retrained, and its validation mAP@0.5 fell
# from 0.6945 to 0.682. 8 epochs at the rate its last refine run ended on, halved after 4; ΔR
# keeps the completion run's bound.
# rfdnet train --stage refine --init runs/oracle-ft.safetensors --data data/mixed600
base: cpu-small-refine-40k-more.yaml
shape:
  align_max_delta: 0.5
  refiner_lr: 2.5e-4
train:
  epochs: 8
  lr_step_epochs: 4
  val_every: 8
