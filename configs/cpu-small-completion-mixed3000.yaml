# The completion stage (detector frozen) again on the shipped weights, on rooms they have not seen:
# mixed3000 (seed 4, 2940 training rooms). On mixed1500 four more epochs on the same rooms did not
# raise validation (cpu-small-completion-mixed1500-more.yaml) while the first six on new rooms did;
# the guess tested here is that new rooms still help where repeats no longer do.
# Three epochs of 368 steps: about the steps of the mixed1500 run, each room seen three times.
# The rate starts where that run started and halves every epoch.
# Stopped after epoch 2 of 3 (last.pt of epoch 2, rates 5e-5 then 2.5e-5): the host's CPU steal rose to
# 40-50% of the 2 cores and steps went from 2.9 s to 7-9 s.
# Shipped: validation IoU at 32^3 0.662 -> 0.676 on 24 rooms; on the test split it fell 0.630 -> 0.622
# while completion mAP@0.5 rose 0.486 -> 0.531 (docs/results/shape.md).
# A later session ran epoch 3 with --resume (checkpoints/completion-mixed3000-ep3): validation IoU at 32^3
# 0.675, completion mAP@0.5 0.530; not kept, the two-epoch weights stay shipped.
# rfdnet train --stage completion --init rfdnet/weights/rfdnet-synth.safetensors --data data/mixed3000
base: cpu-small-completion-mixed1500.yaml
train:
  epochs: 3
  lr_step_epochs: 1
  val_every: 3
