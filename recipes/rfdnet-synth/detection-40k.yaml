# Detection stage 3: the detector of detection-mixed600.yaml (--init its best.pt) at twice the input
# points (40K, the shipped weights' count), data/mixed600. best.pt (epoch 30) starts
# completion-refit-40k.yaml. The original run went 18 epochs and was resumed with train.epochs 40;
# the schedule and the validations (every 6 epochs) are those of one 40-epoch run.
base: ../../configs/cpu-small.yaml
data:
  num_points: 40000
train:
  lr_pretrain: 2.5e-4
  lr_step_epochs: 10
  epochs: 40
  val_every: 6
