# RfD-Net as published: the paper's sizes and method (Appendix A; VoteNet's ScanNet settings), and the
# reference code's values where the paper gives none (augmentation, encoder width). These are also the
# defaults of rfdnet.config, written out so a reader sees them in one place; each of our deviations
# is a key here set to the paper's value.
detector:
  backbone: votenet             # Table 4: votenet, boxnet, mlcvnet or votenet_dgcnn
  num_input_features: 1          # height above the floor
  sa_centers: [2048, 1024, 512, 256]
  sa_radii: [0.2, 0.4, 0.8, 1.2]
  sa_samples: [64, 32, 16, 16]
  sa_mlps: [[64, 64, 128], [128, 128, 256], [128, 128, 256], [128, 128, 256]]
  fp_mlps: [[256, 256], [256, 256]]   # back up to SA2: 1024 seeds x 256-d
  vote_mlp: [256, 256]
  num_proposals: 256             # N_p
  aggregation_radius: 0.3
  aggregation_samples: 16
  aggregation_mlp: [128, 128, 128]   # D_p = 128
  proposal_mlp: [128, 128]       # MLP[128, 128, 69]
  num_heading_bins: 12
  objectness_positive: 0.3
  objectness_negative: 0.6
  objectness_class_weights: [0.2, 0.8]
  lambda_cls: 0.1
  lambda_sem: 0.1                # lambda_l
  lambda_obj: 0.5
  nms_iou: 0.25
  fps: exact                     # greedy farthest-point sampling (ours: approximate on the CPU)
data:
  num_points: 80000              # N = 80K
  max_objects: 64
  augment: true
  max_rotation_deg: 45.0         # the reference's: flips, +-45 deg about z, no scaling
  scale_range: [1.0, 1.0]
shape:
  num_proposals: 10              # N_d, objectness dropout
  group_radius: 1.0              # r of group & align
  group_points: 1024             # M_p
  align_max_delta: 0.0           # ΔR unbounded (ours: a soft clip)
  align_to_unit_box: false       # Eq. 1: the cluster stays in metres (ours: the unit box)
  detach_boxes: false            # the shape loss reaches the boxes too (ours: detached)
  code_dim: 512                  # D_s
  encoder_hidden: 512            # the reference's ResnetPointnet width
  latent_dim: 32                 # L
  decoder_width: 256
  decoder_blocks: 5
  num_queries: 2048              # 1024 inside + 1024 outside
  lambda_seg: 100.0
  lambda_shape: 0.005            # λ
  box_refinement: false          # ours
inference:                       # refine_boxes and clip_align_delta do nothing without a refiner or a ΔR bound
  min_box_points: 0              # the reference code drops boxes of fewer than 5 points (remove_empty_box)
  mesh_resolution0: 32           # MISE 32^3 -> 128^3
  mesh_upsampling_steps: 2
  mesh_threshold: 0.5
