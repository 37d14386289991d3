# The completion stage from a network whose encoder and decoder were trained on oracle inputs
# (benchmarks/decoder_capacity.py --runs jittered:128 --lr-step 1500 --save, put in with
# benchmarks/oracle_shape_init.py, which also zeroes group & align's (ΔR, Δc)). The denoiser
# relearns its input frame and the encoder learns to read the proposal feature beside the points;
# the rate is halved every 3 epochs, as the oracle's was, from the rate its training ended near.
# ΔR is soft-clipped to +-0.5 per entry: unbounded, it grew to a norm of 14 in the shipped weights
# and the points no longer turned with the box.
# rfdnet train --stage completion --init runs/oracle-init.safetensors --data data/mixed600
base: cpu-small-completion-40k-more.yaml
shape:
  align_max_delta: 0.5
  refiner_lr: 1.0e-4
train:
  epochs: 12
  lr_end_to_end: 1.0e-4
  lr_step_epochs: 3
  val_every: 12
