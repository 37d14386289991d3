# Stage 3 of cpu-small: end to end, L_box + λ L_shape, at the paper's 1e-4
# (rfdnet train --stage joint --init COMPLETION_RUN/last.pt).
base: cpu-small.yaml
train:
  epochs: 30
  lr_step_epochs: 20
