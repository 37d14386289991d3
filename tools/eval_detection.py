"""Detection mAP of a checkpoint's detector on a split, both AP flavours, and the run's learning curve.

    python tools/eval_detection.py --checkpoint runs/det-small/best.pt --data data/synth200 \
        --split test --run runs/det-small --report runs/detection.md

Detections are VoteNet's evaluation set (per-class proposals after 3D NMS at IoU 0.25); points are
the config's num_points drawn with seed = scene index, as `rfdnet evaluate` draws them.
"""

from __future__ import annotations

import json
import shutil
import time
from pathlib import Path

import torch

from rfdnet.classes import CLASS_NAMES
from rfdnet.config import config_from_stored
from rfdnet.data.dataset import prepare_points
from rfdnet.data.scene import load_scene, read_split, scene_path
from rfdnet.errors import ArgumentParser, run_script
from rfdnet.eval.detection import evaluate_detections
from rfdnet.fileio import write_text
from rfdnet.model.detector import VoteNetDetector
from rfdnet.pipeline import detect
from rfdnet.train.checkpoint import load_checkpoint
from rfdnet.train.metrics_log import read_records


def main() -> None:
    parser = ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", required=True)
    parser.add_argument("--data", required=True)
    parser.add_argument("--split", default="test")
    parser.add_argument("--run", required=True, help="run directory with metrics.jsonl and curves.png")
    parser.add_argument("--report", default="runs/detection.md")
    parser.add_argument("--made-with", action="append", default=[],
                        help="a command that made the data or the run, listed in the report (repeatable)")
    args = parser.parse_args()

    checkpoint = load_checkpoint(args.checkpoint)
    config = config_from_stored(checkpoint["config"])
    model = VoteNetDetector(config.detector, checkpoint["mean_sizes"].numpy())
    state = checkpoint["model"]
    if checkpoint["stage"] != "detection":  # a shape stage's checkpoint holds the whole RfD-Net
        state = {k.removeprefix("detector."): v for k, v in state.items() if k.startswith("detector.")}
    model.load_state_dict(state)
    model.eval()
    scene_ids = read_split(args.data, args.split)
    predictions, truths = [], []
    start = time.perf_counter()
    with torch.no_grad():
        for index, scene_id in enumerate(scene_ids):
            scene = load_scene(scene_path(args.data, scene_id))
            points = prepare_points(scene.points, config, seed=index)
            predictions.append(detect(model(points), nms_iou=config.detector.nms_iou, per_class=True)[0])
            truths.append({"boxes": scene.boxes, "classes": scene.box_classes})
    seconds = (time.perf_counter() - start) / len(scene_ids)
    results = {mode: evaluate_detections(predictions, truths, (0.25, 0.5), mode) for mode in ("voc07", "area")}

    records = read_records(Path(args.run) / "metrics.jsonl")
    last = records[-1]
    train_minutes = sum(r["seconds"] for r in records) / 60
    images = Path(args.report).parent.parent / "images"
    images.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(Path(args.run) / "curves.png", images / "detection_curves.png")
    lines = [
        "# Detector (VoteNet, `configs/cpu-small.yaml`) on synthetic rooms",
        "",
        f"Checkpoint `{args.checkpoint}`: epoch {checkpoint['epoch']}, {checkpoint['global_step']} steps "
        f"(the run's last logged epoch: {last['epoch']}). Data `{args.data}`, split `{args.split}` "
        f"({len(scene_ids)} scenes). Command:",
        "",
        "```",
        f"python tools/eval_detection.py --checkpoint {args.checkpoint} --data {args.data} --split {args.split} "
        f"--run {args.run} --report {args.report}",
        "```",
        "",
        "Made with:",
        "",
        "```",
        *args.made_with,
        "```",
        "",
        f"Training: {last['epoch']} epochs, {last['step']} steps of batch {config.train.batch_size}, "
        f"{train_minutes:.1f} min of wall time on this machine's 2 CPU cores (summed epoch times, validation "
        f"included). Inference {seconds:.2f} s per scene ({config.data.num_points} points, CPU).",
        "",
        "| class | AP@0.25 VOC07 | AP@0.5 VOC07 | AP@0.25 area | AP@0.5 area | AR@0.5 |",
        "| --- | ---: | ---: | ---: | ---: | ---: |",
    ]
    for name in CLASS_NAMES:
        if name in results["voc07"][0.25]["AP"]:
            v, a = results["voc07"], results["area"]
            lines.append(f"| {name} | {v[0.25]['AP'][name]:.3f} | {v[0.5]['AP'][name]:.3f} | "
                         f"{a[0.25]['AP'][name]:.3f} | {a[0.5]['AP'][name]:.3f} | {v[0.5]['AR'][name]:.3f} |")
    lines += [
        f"| **mAP** | **{results['voc07'][0.25]['mAP']:.3f}** | **{results['voc07'][0.5]['mAP']:.3f}** | "
        f"**{results['area'][0.25]['mAP']:.3f}** | **{results['area'][0.5]['mAP']:.3f}** | |",
        "",
        "Validation mAP during training (VOC07, from the run's metrics.jsonl):",
        "",
        "| epoch | step | val mAP@0.25 | val mAP@0.5 | train loss | epoch seconds |",
        "| ---: | ---: | ---: | ---: | ---: | ---: |",
        *[f"| {r['epoch']} | {r['step']} | {r['val']['voc07']['mAP@0.25']:.3f} | {r['val']['voc07']['mAP@0.5']:.3f} | "
          f"{r['train']['total']:.3f} | {r['seconds']:.0f} |" for r in records if "val" in r],
        "",
        "![learning curves](../images/detection_curves.png)",
        "",
    ]
    write_text(args.report, "\n".join(lines))
    print(json.dumps({m: {t: round(r[t]["mAP"], 4) for t in r} for m, r in results.items()}))
    print(f"wrote {args.report}")


if __name__ == "__main__":
    run_script(main)
