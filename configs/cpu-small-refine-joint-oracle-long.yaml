# The config of the weights shipped before the mixed1500 completion stage:
# cpu-small-refine-joint-oracle-ft.yaml, whose run trained the box refiner after the joint stage on
# the branch from the 18000-step oracle
# (rfdnet train --config configs/cpu-small-refine-joint-oracle-ft.yaml --stage refine
#  --init runs/joint-oracle-long/last.pt --data data/mixed600, checkpoints/refine-joint-oracle-long),
# with the iso-levels chosen for those weights. The levels are not used in training, so this file
# trains the same run; export-weights writes them into the weights.
base: cpu-small-refine-joint-oracle-ft.yaml
shape:
  # Chosen after the run, on 20 validation rooms (docs/results/mesh_threshold_joint_oracle_long.md).
  mesh_threshold: 0.65
  mesh_class_thresholds: [0.85, 0.7, 0.5, 0.65, 0.7, 0.6, 0.5, 0.65]   # table chair bookshelf sofa trash_bin cabinet display bathtub
