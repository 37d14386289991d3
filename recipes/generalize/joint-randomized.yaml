# Does randomized training data close the generalization gap (issue 34)? The shipped weights trained
# on, end to end (joint stage, paper Eq. 3) at the paper's 1e-4, on rooms of `rfdnet synth
# --randomize` (shapes stretched and warped; the walking camera's noise, range, height and views;
# the room's crowding and a share of objects off the walls at any heading: all drawn per room),
# mixed furniture as the shipped weights'. The tripod and fused sensors and the scatter layout of
# bench_generalization's sets stay unseen.
#   rfdnet synth --out data/randomized600 --scenes 600 --seed 6 --shape-library data/cad_lib \
#       --cad-fraction 0.5 --randomize --split-fractions 0.96,0.02,0.02 --workers 2
#   rfdnet train --config recipes/generalize/joint-randomized.yaml --stage joint \
#       --init rfdnet/weights/rfdnet-synth.safetensors --data data/randomized600 --out runs/joint-randomized --device cpu
#   rfdnet export-weights runs/joint-randomized/last.pt --out runs/joint-randomized.safetensors \
#       --mesh-threshold 0.65 --class-mesh-thresholds 0.85,0.7,0.5,0.65,0.7,0.6,0.5,0.65 \
#       --mesh-fit-iterations 15 --mesh-score-distance 0.04 --floor-snap-distance 0.1   # the shipped settings
# The same stage on rooms whose layout and sensor are drawn but whose shapes are not warped
# (bench_generalization's "layout-sensor" row; the library as the shipped recipe's, 40 distractors):
#   rfdnet synth --out data/layoutsensor600 --scenes 600 --seed 6 --shape-library data/cad_lib40 \
#       --cad-fraction 0.5 --randomize recipes/generalize/randomize-layout-sensor.yaml \
#       --split-fractions 0.96,0.02,0.02 --workers 2
#   rfdnet train ... --data data/layoutsensor600 --out runs/joint-layout-sensor, exported as above
base: ../../configs/cpu-small.yaml
data:
  num_points: 40000
shape:
  align_max_delta: 0.5
  box_refinement: true
  refiner_lr: 1.0e-4
train:
  lr_step_epochs: 4
  epochs: 6
  val_every: 6
