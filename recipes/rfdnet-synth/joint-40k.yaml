# Joint stage 2: end to end (paper Eq. 3) at the paper's 1e-4, from completion-refit-40k.yaml's
# last.pt, data/mixed600 at 40K points; 6 epochs of 60 steps.
base: ../../configs/cpu-small.yaml
data:
  num_points: 40000
train:
  lr_step_epochs: 4
  epochs: 6
  val_every: 6
