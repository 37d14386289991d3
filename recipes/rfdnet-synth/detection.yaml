# Detection stage 1: the cpu-small detector from scratch on data/synth200 (160 procedural training
# rooms, 20K points). Run to epoch 179 of 240 and stopped by hand; its best.pt (epoch 160, by
# validation mAP@0.5) starts completion.yaml and its last.pt (epoch 179) detection-mixed600.yaml.
# The original run went 120 epochs on cpu-small.yaml and was resumed with train.epochs 240; the
# rate halves every 50 epochs either way, so one 240-epoch run is the same schedule. (That run
# predates cpu-small's shape section; the detection stage builds the detector only.)
base: ../../configs/cpu-small.yaml
train:
  epochs: 240
