"""Seconds per detector training step and per inference pass at 20K / 40K / 80K points.

    python benchmarks/bench_detector.py --data data/synth200 [--batch 8] [--repeats 3]

Writes docs/results/detector_speed.md. Run it on a quiet machine: other jobs inflate the times.
"""

from __future__ import annotations

import os
import platform

import torch

from _common import best_seconds

from rfdnet.config import load_config
from rfdnet.data.dataset import SceneDataset, collate, mean_sizes_from_split
from rfdnet.errors import ArgumentParser, run_script
from rfdnet.fileio import write_text
from rfdnet.model.detector import VoteNetDetector
from rfdnet.model.losses import detection_loss
from rfdnet.pipeline import detect


def main() -> None:
    parser = ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", required=True)
    parser.add_argument("--batch", type=int, default=8)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--report", default="docs/results/detector_speed.md")
    args = parser.parse_args()
    mean_sizes = mean_sizes_from_split(args.data)
    rows = []
    for name in ("cpu-small", "paper"):
        config = load_config(f"configs/{name}.yaml")
        torch.manual_seed(0)
        model = VoteNetDetector(config.detector, mean_sizes)
        optimizer = torch.optim.Adam(model.parameters(), lr=1e-3)
        for points in (20_000, 40_000, 80_000):
            dataset = SceneDataset(args.data, "train", points, True, mean_sizes=mean_sizes)
            batch = collate([dataset[i] for i in range(args.batch)])

            def step() -> None:
                model.train()
                loss, _ = detection_loss(model(batch["points"]), batch, config.detector)
                optimizer.zero_grad()
                loss.backward()
                optimizer.step()

            @torch.no_grad()
            def infer() -> None:
                model.eval()
                detect(model(batch["points"][:1]), nms_iou=config.detector.nms_iou)

            rows.append((name, points, best_seconds(step, args.repeats), best_seconds(infer, args.repeats)))
            print(rows[-1])
    lines = [
        "# Detector speed",
        "",
        f"Command: `python benchmarks/bench_detector.py --data {args.data} --batch {args.batch} --repeats {args.repeats}`",
        "",
        f"Machine: {os.cpu_count()} CPUs ({platform.processor() or platform.machine()}), torch {torch.__version__}, "
        f"{torch.get_num_threads()} threads; load average {os.getloadavg()[0]:.1f} at the end. Best of {args.repeats}.",
        "",
        f"| config | points | training step, batch {args.batch} (s) | inference pass, 1 scene, with NMS (s) |",
        "| --- | ---: | ---: | ---: |",
        *[f"| {n} | {p} | {s:.2f} | {i:.2f} |" for n, p, s, i in rows],
        "",
    ]
    write_text(args.report, "\n".join(lines))
    print(f"wrote {args.report}")


if __name__ == "__main__":
    run_script(main)
