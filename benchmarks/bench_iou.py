"""Timings of exact oriented-box IoU, 3D NMS and detection mAP on random room-sized boxes (CPU).

Usage: .venv/bin/python benchmarks/bench_iou.py   -> a markdown table on stdout.
"""

from __future__ import annotations

import numpy as np
from _common import best_seconds

from rfdnet.classes import NUM_CLASSES
from rfdnet.errors import run_script
from rfdnet.eval.detection import evaluate_detections
from rfdnet.geometry.boxes import iou_3d
from rfdnet.geometry.nms import nms_3d, per_class_proposals


def random_boxes(rng: np.random.Generator, n: int) -> np.ndarray:
    """n boxes in a 6 x 6 x 2 m room. -> (n, 7)"""
    return np.concatenate(
        [rng.uniform([0, 0, 0], [6, 6, 2], (n, 3)), rng.uniform(0.2, 1.5, (n, 3)), rng.uniform(-np.pi, np.pi, (n, 1))],
        axis=1,
    )


def best_ms(fn, repeats: int = 5) -> float:
    return 1e3 * best_seconds(fn, repeats, warmup=0)


def main() -> None:
    rng = np.random.default_rng(0)
    proposals, gt = random_boxes(rng, 256), random_boxes(rng, 64)
    objectness, probs = rng.random(256), rng.dirichlet(np.ones(NUM_CLASSES), 256)
    scenes = 100
    gts = [{"boxes": random_boxes(rng, 20), "classes": rng.integers(0, NUM_CLASSES, 20)} for _ in range(scenes)]
    preds = []
    for g in gts:
        boxes = np.repeat(g["boxes"], 5, axis=0) + rng.normal(0, 0.1, (100, 7))
        boxes[:, 3:6] = np.abs(boxes[:, 3:6])
        preds.append({"boxes": boxes, "classes": np.repeat(g["classes"], 5), "scores": rng.random(100)})

    rows = [
        ("iou_3d 256 x 64", best_ms(lambda: iou_3d(proposals, gt))),
        ("iou_3d 256 x 256", best_ms(lambda: iou_3d(proposals, proposals))),
        ("nms_3d 256 boxes, class-aware", best_ms(lambda: nms_3d(proposals, objectness, 0.25, probs.argmax(1)))),
        ("per_class_proposals 256 x 8", best_ms(lambda: per_class_proposals(proposals, objectness, probs))),
        (f"evaluate_detections {scenes} scenes x 100 boxes, 2 thresholds",
         best_ms(lambda: evaluate_detections(preds, gts), repeats=2)),
    ]
    print("| operation (numpy, CPU) | best of runs, ms |\n| --- | --- |")
    for name, ms in rows:
        print(f"| {name} | {ms:.1f} |")


if __name__ == "__main__":
    run_script(main)
