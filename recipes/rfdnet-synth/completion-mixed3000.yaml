# The last stage of the shipped weights: the completion stage (detector frozen) on the 2940 training
# rooms of data/mixed3000, from the weights of completion-mixed1500.yaml; 368 steps an epoch, the
# rate halved every epoch. The run was planned for 3 epochs and stopped after 2 (host CPU steal);
# the shipped weights are its last.pt of epoch 2, which `epochs: 2` gives without a stop.
# With the network sizes of cpu-small.yaml, this file is the shipped weights' config.
base: ../../configs/cpu-small.yaml
data:
  num_points: 40000
shape:
  align_max_delta: 0.5
  box_refinement: true
  refiner_lr: 1.0e-4
train:
  lr_end_to_end: 5.0e-5
  lr_step_epochs: 1
  epochs: 2
  val_every: 3                           # as run; the last epoch validates either way
# Test-time settings of the shipped weights; training does not read them. reproduce.sh writes the
# same values into the weights with `rfdnet export-weights`. Chosen on validation rooms of
# data/mixed600 (docs/results/mesh_threshold.md, mesh_score_distance.md, floor_snap.md).
inference:
  mesh_class_thresholds: [0.85, 0.7, 0.5, 0.65, 0.7, 0.6, 0.5, 0.65]   # table chair bookshelf sofa trash_bin cabinet display bathtub
  mesh_fit_iterations: 15                # trimmed ICP of each mesh to its points (rfdnet.mesh.fit)
  mesh_score_distance: 0.04              # score x exp(-d / 0.04 m) (rfdnet.mesh.agreement)
  floor_snap_distance: 0.1               # box bottoms within 0.1 m of the floor end on it (rfdnet.geometry.floor)
