# A detector that trains on a CPU in hours, not days: a quarter of the points and half the centres,
# seeds and proposals of the paper, and half-width backbone MLPs. Radii stay the paper's, since
# furniture keeps its size in metres; ball samples are halved with the point density.
# The proposal features keep D_p = 128, the width the shape branch is built for.
# Keys left out keep the paper's values (configs/paper.yaml).
detector:
  sa_centers: [1024, 512, 256, 128]      # paper 2048/1024/512/256: 512 seeds instead of 1024
  sa_samples: [32, 16, 8, 8]             # paper 64/32/16/16
  sa_mlps: [[32, 32, 64], [64, 64, 128], [64, 64, 128], [64, 64, 128]]   # paper 64..256 wide
  fp_mlps: [[128, 128], [128, 128]]      # seeds are 128-d (paper 256)
  vote_mlp: [128, 128]
  num_proposals: 128                     # paper 256
  fps: approximate                       # QuickFPS on the CPU (paper: exact)
data:
  num_points: 20000                      # paper 80K
  max_rotation_deg: 30.0                 # VoteNet's SUN RGB-D augmentation (reference: 45, no scaling)
  scale_range: [0.9, 1.1]
train:
  epochs: 120                            # paper 240; the synthetic train split is small and augmented
  lr_step_epochs: 50                     # paper 80: halve twice within the shorter schedule
  val_every: 5
  num_workers: 1                         # 2 cores: one loader process keeps up with the model
# The shape branch at a quarter of the paper's width, so that a completion step of 8 scenes takes
# about 2.5 s on 2 cores (the paper's sizes: 48 s; benchmarks/bench_shape_step.py): half the cluster
# points, the proposals kept per scene (N_d), the training queries and the code size; half-width
# encoder and decoder.
shape:
  align_to_unit_box: true                # ours: clusters in the unit box (paper: metres)
  detach_boxes: true                     # ours: boxes a fixed frame for the shape branch (paper: not)
  num_proposals: 5                       # paper 10
  group_points: 512                      # paper 1024
  code_dim: 256                          # paper 512
  encoder_hidden: 128                    # reference 512 (the paper's figure gives none)
  decoder_width: 128                     # paper 256
  num_queries: 1024                      # paper 2048 (half inside, half outside)
# Test-time settings (training does not read them). Mesh iso-levels chosen on validation for earlier
# weights of this network (the paper's: 0.5 for all): balanced training queries make thin furniture
# thick at 0.5. The shipped weights carry their own (recipes/rfdnet-synth/completion-mixed3000.yaml).
inference:
  mesh_threshold: 0.65
  mesh_class_thresholds: [0.85, 0.65, 0.4, 0.6, 0.65, 0.5, 0.65, 0.65]   # table chair bookshelf sofa trash_bin cabinet display bathtub
