# Does randomized training data close the generalization gap (issue 34)? The shipped weights trained
# on, end to end (joint stage, paper Eq. 3) at a quarter of the paper's rate, on rooms of
# `rfdnet synth --randomize` (shapes stretched and warped, the walking camera's noise, range, height
# and views drawn per room), mixed furniture as the shipped weights'. The sensors and layouts of
# bench_generalization's tripod, fused and scatter sets stay unseen.
#   rfdnet synth --out data/randomized400 --scenes 400 --seed 6 --shape-library data/cad_lib \
#       --cad-fraction 0.5 --randomize --split-fractions 0.94,0.03,0.03 --workers 2
#   rfdnet train --config recipes/generalize/joint-randomized.yaml --stage joint \
#       --init rfdnet/weights/rfdnet-synth.safetensors --data data/randomized400 --out runs/joint-randomized --device cpu
base: ../../configs/cpu-small.yaml
data:
  num_points: 40000
shape:
  align_max_delta: 0.5
  box_refinement: true
  refiner_lr: 5.0e-5
train:
  lr_end_to_end: 2.5e-5
  lr_step_epochs: 2
  epochs: 4
  val_every: 4
