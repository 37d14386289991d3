# `rfdnet experiments paper --scale tiny`: the grid's plumbing in seconds (make test, and the
# torchrun dry run with 2 gloo ranks); its figures mean nothing.
network: tiny-network.yaml
rooms: [4, 2, 2]
points: [500, 1000, 2000]
seeds: [0, 1]
detection_epochs: 1
shape_epochs: 1
batch_size: 2
num_workers: 0
resolution: 32
