# The box refiner (rfdnet.model.box_refiner, not in the paper) trained alone on the shipped,
# jointly trained model (rfdnet train --stage refine --init rfdnet/weights/rfdnet-synth.safetensors
# --data data/mixed600): detector and shape branch fixed, no occupancy decoder in the loop, so a
# step of 8 scenes costs the detector and the encoder only.
base: cpu-small-joint-40k.yaml
shape:
  box_refinement: true
  refiner_lr: 1.0e-3
  num_proposals: 10                      # N_d of the paper: twice the boxes per step, at the encoder's cost only
train:
  epochs: 30
  lr_step_epochs: 20
  val_every: 5
