# RfD-Net at the paper's sizes (Appendix A of the paper; VoteNet's ScanNet settings).
# These are also the defaults of rfdnet.config, written out so a reader sees them in one place.
detector:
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
data:
  num_points: 80000              # N = 80K
  max_objects: 64
  augment: true
  max_rotation_deg: 30.0
  scale_range: [0.9, 1.1]
