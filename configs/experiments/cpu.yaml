# `rfdnet experiments paper --scale cpu`: the whole grid (36 runs, 30 scored cells over 2 seeds),
# sized for about a day of 2 CPU cores in the background: cpu-network.yaml (a quarter of the paper's
# points, half-width layers), 192 / 16 / 24 rooms, Table 5 at a quarter of the paper's counts.
# `--estimate` (AMD EPYC, 2 cores, no AMX) at 20 shape epochs: 17.0 h of training a seed, the N_d = 30
# run alone 3.9 h; at 12, projected from the same step times, 11.6 h a seed, 23 h for both (scoring
# and validation extra).
network: cpu-network.yaml
rooms: [192, 16, 24]
points: [5000, 10000, 20000]
seeds: [0, 1]
detection_epochs: 60
shape_epochs: 12
batch_size: 8
num_workers: 1
resolution: 32
