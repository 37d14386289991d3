# Joint stage 1: end to end, L_box + λ L_shape (paper Eq. 3), at the paper's 1e-4, from
# completion.yaml's last.pt, on data/mixed150 (procedural and CAD furniture).
base: ../../configs/cpu-small.yaml
train:
  lr_step_epochs: 20
  epochs: 30
