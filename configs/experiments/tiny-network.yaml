# A network for the tiny scale: the narrowest layers that still run the paper's structure.
base: ../cpu-small.yaml
detector:
  sa_centers: [256, 128, 64, 32]
  sa_samples: [8, 8, 8, 8]
  sa_mlps: [[16, 16, 32], [32, 32, 32], [32, 32, 32], [32, 32, 32]]
  fp_mlps: [[32, 32], [32, 32]]
  vote_mlp: [32]
  num_proposals: 32
  aggregation_mlp: [32, 32]
  proposal_mlp: [32]
shape:
  align_to_unit_box: false
  detach_boxes: false
  group_points: 64
  code_dim: 32
  encoder_hidden: 32
  latent_dim: 8
  decoder_width: 32
  decoder_blocks: 2
  num_queries: 128
inference:
  mesh_threshold: 0.5
  mesh_class_thresholds: []
  mesh_resolution0: 16
  mesh_upsampling_steps: 0
