# Stage 3 (end to end, L_box + λ L_shape, the paper's 1e-4) after cpu-small-completion-40k.yaml,
# on mixed600 at 40K points: rfdnet train --stage joint --init COMPLETION_RUN/last.pt.
# Short on 2 cores: about 2.7 s per step, 60 steps per epoch.
base: cpu-small-joint.yaml
data:
  num_points: 40000
train:
  epochs: 6
  lr_step_epochs: 4
  val_every: 6
