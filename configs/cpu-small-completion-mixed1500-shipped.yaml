# The config of the weights shipped before the mixed3000 rooms (sha256 c824d533):
# cpu-small-completion-mixed1500.yaml, whose run trained the shape branch of the weights shipped
# before those (checkpoints/refine-joint-oracle-long) on mixed1500's 1440 rooms
# (rfdnet train --config configs/cpu-small-completion-mixed1500.yaml --stage completion
#  --init runs/refine-joint-oracle-long/last.pt --data data/mixed1500, checkpoints/completion-mixed1500),
# with the test-time settings of the weights before it, which training does not read; export-weights
# writes them into the weights.
base: cpu-small-completion-mixed1500.yaml
shape:
  # Chosen for the weights before, on 20 validation rooms (docs/results/mesh_threshold_joint_oracle_long.md).
  mesh_threshold: 0.65
  mesh_class_thresholds: [0.85, 0.7, 0.5, 0.65, 0.7, 0.6, 0.5, 0.65]   # table chair bookshelf sofa trash_bin cabinet display bathtub
  mesh_fit_iterations: 15
  mesh_score_distance: 0.04
  floor_snap_distance: 0.1
