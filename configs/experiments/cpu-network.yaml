# The network of `--scale cpu`: configs/cpu-small.yaml's sizes with the paper's method: clusters in
# metres, boxes not detached, the reference's augmentation, iso-level 0.5 (--method paper at
# scoring turns the rest of our extras off). FPS stays approximate (exact greedy FPS on 20K points
# costs more than the rest of a detector step on 2 cores).
base: ../cpu-small.yaml
data:
  max_rotation_deg: 45.0
  scale_range: [1.0, 1.0]
shape:
  align_to_unit_box: false
  detach_boxes: false
inference:
  mesh_threshold: 0.5
  mesh_class_thresholds: []
