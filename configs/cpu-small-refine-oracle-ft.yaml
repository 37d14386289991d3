# The box refiner trained on alone after cpu-small-completion-oracle-init.yaml's run: it reads the
# denoiser's foreground probabilities, which that run retrained, and its validation mAP@0.5 fell
# from 0.6945 to 0.682. 8 epochs at the rate its last refine run ended on, halved after 4; ΔR
# keeps the completion run's bound.
# rfdnet train --stage refine --init runs/oracle-ft.safetensors --data data/mixed600
# Validation mAP@0.5 (VOC07) 0.682 -> 0.687 (checkpoints/refine-oracle-ft); the shipped weights.
base: cpu-small-refine-40k-more.yaml
shape:
  align_max_delta: 0.5
  refiner_lr: 2.5e-4
  # Chosen after the run, on 20 validation rooms (docs/results/mesh_threshold_oracle_ft.md), and
  # written into the weights by export-weights; not used in training.
  mesh_threshold: 0.65
  mesh_class_thresholds: [0.9, 0.65, 0.5, 0.6, 0.65, 0.5, 0.7, 0.65]   # table chair bookshelf sofa trash_bin cabinet display bathtub
train:
  epochs: 8
  lr_step_epochs: 4
  val_every: 8
