# The shape branch of cpu-small-refine-40k-more.yaml's run trained on with the detector frozen:
# training occupancy IoU was still rising at the end of checkpoints/completion-40k and joint-40k
# (0.68 -> 0.705), faster at the joint stage's 1e-4 than at 1e-3, so a rate near 1e-4. The box
# refiner trains on with it, at the rate its own run ended on, on the N_d = 5 kept proposals.
# rfdnet train --stage completion --init runs/refine-40k-more/last.pt --data data/mixed600
# Tried, not shipped: stopped after 8 of 20 epochs with training occupancy IoU flat at 0.696-0.702
# (checkpoints/completion-40k-more).
base: cpu-small-completion-40k.yaml
shape:
  box_refinement: true
  refiner_lr: 2.5e-4
train:
  epochs: 20
  lr_end_to_end: 2.0e-4
  lr_step_epochs: 12
  val_every: 20
