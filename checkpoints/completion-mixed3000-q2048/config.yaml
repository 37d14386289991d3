detector:
  num_input_features: 1
  sa_centers:
  - 1024
  - 512
  - 256
  - 128
  sa_radii:
  - 0.2
  - 0.4
  - 0.8
  - 1.2
  sa_samples:
  - 32
  - 16
  - 8
  - 8
  sa_mlps:
  - - 32
    - 32
    - 64
  - - 64
    - 64
    - 128
  - - 64
    - 64
    - 128
  - - 64
    - 64
    - 128
  fp_mlps:
  - - 128
    - 128
  - - 128
    - 128
  vote_mlp:
  - 128
  - 128
  num_proposals: 128
  aggregation_radius: 0.3
  aggregation_samples: 16
  aggregation_mlp:
  - 128
  - 128
  - 128
  proposal_mlp:
  - 128
  - 128
  num_heading_bins: 12
  objectness_positive: 0.3
  objectness_negative: 0.6
  objectness_class_weights:
  - 0.2
  - 0.8
  lambda_cls: 0.1
  lambda_sem: 0.1
  lambda_obj: 0.5
  nms_iou: 0.25
data:
  num_points: 40000
  max_objects: 64
  augment: true
  max_rotation_deg: 30.0
  scale_range:
  - 0.9
  - 1.1
shape:
  num_proposals: 5
  group_radius: 1.0
  group_points: 512
  align_hidden: 128
  align_max_delta: 0.5
  denoiser_hidden: 128
  code_dim: 256
  encoder_hidden: 128
  latent_dim: 32
  latent_hidden: 128
  decoder_width: 128
  decoder_blocks: 5
  num_queries: 2048
  lambda_seg: 100.0
  lambda_shape: 0.005
  feature_dropout: 0.0
  box_refinement: true
  refiner_hidden: 128
  lambda_refine: 100.0
  refiner_lr: 0.0001
  mesh_resolution0: 32
  mesh_upsampling_steps: 2
  mesh_threshold: 0.65
  mesh_class_thresholds:
  - 0.85
  - 0.65
  - 0.4
  - 0.6
  - 0.65
  - 0.5
  - 0.65
  - 0.65
  mesh_fit_iterations: 0
  mesh_score_distance: 0.0
  floor_snap_distance: 0.0
train:
  lr_pretrain: 0.001
  lr_end_to_end: 2.5e-05
  lr_step_epochs: 1
  lr_decay: 0.5
  epochs: 1
  batch_size: 8
  val_every: 1
  seed: 0
  num_workers: 1
