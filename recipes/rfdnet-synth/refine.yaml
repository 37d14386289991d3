# Refine stage 1: the box refiner (rfdnet.model.box_refiner, not in the paper) trained alone on the
# weights from joint-40k.yaml, every other weight fixed and no occupancy decoder in the loop,
# data/mixed600. N_d = 10 proposals per room: twice the boxes per step, at the encoder's cost only.
base: ../../configs/cpu-small.yaml
data:
  num_points: 40000
shape:
  num_proposals: 10
  box_refinement: true
train:
  lr_step_epochs: 20
  epochs: 30
