# cpu-small-completion-ft.yaml for the 40K-point detector (checkpoints/det-40k): the shape branch
# of the shipped weights re-fitted to it at the input size it was trained at.
# rfdnet train --stage completion --init rfdnet/weights/rfdnet-synth.safetensors
#   --init-detector runs/det-40k/best.pt --data data/mixed600
base: cpu-small-completion-ft.yaml
data:
  num_points: 40000
