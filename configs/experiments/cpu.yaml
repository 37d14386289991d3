# `rfdnet experiments paper --scale cpu`: the whole grid (36 runs, 30 scored cells over 2 seeds),
# sized for about a day of 2 CPU cores in the background (`--estimate` prints the projection on the
# machine at hand): cpu-network.yaml (a quarter of the paper's points, half-width layers), 192 / 16 /
# 24 rooms, Table 5 at a quarter of the paper's counts.
network: cpu-network.yaml
rooms: [192, 16, 24]
points: [5000, 10000, 20000]
seeds: [0, 1]
detection_epochs: 60
shape_epochs: 20
lr_step_epochs: 25
batch_size: 8
num_workers: 1
resolution: 32
