# The shipped weights' config: cpu-small-completion-mixed3000.yaml, whose run trained the shape branch
# of the weights shipped before (checkpoints/completion-mixed1500) on mixed3000's 2940 rooms for 2 epochs
# (rfdnet train --config configs/cpu-small-completion-mixed3000.yaml --stage completion
#  --init rfdnet/weights/rfdnet-synth.safetensors --data data/mixed3000, checkpoints/completion-mixed3000),
# with the test-time settings of the weights before it, which training does not read; export-weights
# writes them into the weights.
base: cpu-small-completion-mixed3000.yaml
shape:
  # Chosen for the weights before the mixed1500 stage, on 20 validation rooms
  # (docs/results/mesh_threshold_joint_oracle_long.md). Chosen again for these in a later session
  # (docs/results/mesh_threshold_shipped_mixed3000.md): validation moved too little, so these stay.
  mesh_threshold: 0.65
  mesh_class_thresholds: [0.85, 0.7, 0.5, 0.65, 0.7, 0.6, 0.5, 0.65]   # table chair bookshelf sofa trash_bin cabinet display bathtub
  mesh_fit_iterations: 15
  mesh_score_distance: 0.04
  floor_snap_distance: 0.1
