"""Seconds per completion-stage training step at cpu-small's shape-branch sizes and at the paper's.

    python benchmarks/bench_shape_step.py --data DIR [--config recipes/rfdnet-synth/completion-mixed3000.yaml] [--steps 4]

The same config twice: as it is, and with the shape branch at the paper's sizes (N_d 10 proposals,
1024 grouped points, 512-d code, encoder and decoder width 256, 2048 queries per object). Each
steps through the first `steps` batches of the split's training rooms (forward, loss, backward,
Adam) with the detector frozen, as `rfdnet train --stage completion` does, after building the
batches, so that the times are the network's. Run it on a quiet machine.
"""

from __future__ import annotations

import dataclasses
import statistics

import torch

from _common import time_calls

from rfdnet.config import load_config
from rfdnet.data.dataset import SceneDataset, collate, mean_sizes_from_split
from rfdnet.errors import ArgumentParser, InputError, run_script
from rfdnet.train.trainer import Stage, build_model, parameter_groups, scene_dataset_args, train_step

PAPER_SHAPE = dict(num_proposals=10, group_points=1024, code_dim=512, encoder_hidden=256, decoder_width=256,
                   num_queries=2048)


def step_seconds(config, data: str, steps: int) -> tuple[list[float], int]:
    """-> (seconds of each training step, trainable parameters) of a completion-stage model."""
    stage = Stage.COMPLETION
    mean_sizes = mean_sizes_from_split(data, "train")
    model = build_model(stage, config, mean_sizes)
    optimizer = torch.optim.Adam(parameter_groups(model, stage, config))
    dataset = SceneDataset(data, "train", augment=True, **scene_dataset_args(config, stage, mean_sizes))
    size = config.train.batch_size
    if len(dataset) < steps * size:
        raise InputError(f"{data}: {len(dataset)} training rooms, {steps * size} needed for {steps} steps")
    batches = iter([collate([dataset[i * size + j] for j in range(size)]) for i in range(steps)])
    model.train()
    seconds = time_calls(lambda: train_step(model, next(batches), optimizer, stage, config), steps, warmup=0)
    return seconds, sum(p.numel() for p in model.parameters() if p.requires_grad)


def main() -> None:
    parser = ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", required=True)
    parser.add_argument("--config", default="recipes/rfdnet-synth/completion-mixed3000.yaml")
    parser.add_argument("--steps", type=int, default=4)
    args = parser.parse_args()
    torch.manual_seed(0)
    base = load_config(args.config)
    for name, config in (("config", base),
                         ("paper shape", dataclasses.replace(base, shape=dataclasses.replace(base.shape, **PAPER_SHAPE)))):
        seconds, parameters = step_seconds(config, args.data, args.steps)
        print(f"{name}: {parameters} trainable parameters, step seconds "
              f"{', '.join(f'{s:.2f}' for s in seconds)} (median {statistics.median(seconds):.2f})", flush=True)


if __name__ == "__main__":
    run_script(main)
