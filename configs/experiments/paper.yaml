# `rfdnet experiments paper --scale paper`: the grid at the paper's sizes (configs/paper.yaml: 80K
# points, its widths, 240 epochs, batch 8, lr halved every 80 epochs), for a GPU cluster
# (--nproc-per-node G --device cuda). The rooms are ours (`rfdnet synth`), not ScanNet's.
network: ../paper.yaml
rooms: [1200, 100, 150]
points: [20000, 40000, 80000]
seeds: [0, 1]
detection_epochs: 240
shape_epochs: 240
batch_size: 8
num_workers: 4
resolution: 128
