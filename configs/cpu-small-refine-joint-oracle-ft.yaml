# The box refiner trained on after cpu-small-joint-oracle-ft.yaml, every other weight fixed, as
# cpu-small-refine-oracle-ft.yaml did after the completion stage: the joint stage moved the
# detector's boxes and features under it.
# rfdnet train --stage refine --init runs/joint-oracle-ft/last.pt --data data/mixed600
base: cpu-small-refine-oracle-ft.yaml
shape:
  # Chosen after the run, on 20 validation rooms (docs/results/mesh_threshold_joint_oracle_ft.md), and
  # written into the weights by export-weights; not used in training.
  mesh_threshold: 0.65
  mesh_class_thresholds: [0.9, 0.65, 0.6, 0.65, 0.7, 0.5, 0.7, 0.7]   # table chair bookshelf sofa trash_bin cabinet display bathtub
  # Each mesh fitted to its object's points after MISE (rfdnet.mesh.fit, not in the paper), set in
  # the weights by export-weights --mesh-fit-iterations; chosen on 12 validation rooms (docs/results/shape.md).
  mesh_fit_iterations: 15
  # Each meshed object's score weighed by exp(-d / 0.04), d the mean distance from its points to its
  # mesh (rfdnet.mesh.agreement, not in the paper), set in the weights by export-weights
  # --mesh-score-distance; chosen on 24 validation rooms (docs/results/mesh_score_distance.md).
  mesh_score_distance: 0.04
  # Each placed box whose bottom ends within 0.1 m of the scan's floor made to end on it, its top kept
  # (rfdnet.geometry.floor, not in the paper), set in the weights by export-weights
  # --floor-snap-distance; chosen on 24 validation rooms (docs/results/floor_snap.md).
  floor_snap_distance: 0.1
