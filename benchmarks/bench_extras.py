"""What each test-time extra of ours buys over the paper's method, added one at a time, same rooms.

    python benchmarks/bench_extras.py --lib data/cad_lib [--weights W] [--scenes 12] \
        [--resolution 64] [--out docs/results/extras.md]

The first row is `rfdnet evaluate --method paper` (rfdnet.pipeline.with_method: the detector's
boxes, unbounded ΔR, iso-level 0.5, no mesh fit, floor snap or score weighting); each later row
turns on one more of the weights file's own test-time steps, in the order the pipeline runs them,
and the last row is `--method weights`, all of them. Every row scores the same rooms by the
protocol of `rfdnet evaluate` (VOC07 11-point AP, fp32): mixed furniture of both BlendSwap
catalogues and procedural shapes, walking camera, furnished rooms, from seeds ROOM_SEED+ that no
training, tuning or other benchmark uses. Scores are cached per row in runs/extras/ by the weights'
digest; --fresh recomputes them.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import platform
import sys
import time
from pathlib import Path

import torch

from _common import publish

from rfdnet.api import load_model
from rfdnet.config import InferenceConfig
from rfdnet.data.synth.dataset import SynthConfig, generate_dataset
from rfdnet.errors import ArgumentParser, InputError, run_script
from rfdnet.eval.protocol import assemble_metrics, score_split
from rfdnet.fileio import write_text
from rfdnet.model.precision import cpu_description
from rfdnet.pipeline import at_resolution, with_method

ROOM_SEED = 9_200_000
CACHE = Path("runs/extras")
# The extras in the pipeline's order: (row name, what it adds, the InferenceConfig fields it takes
# from the weights file).
EXTRAS = [
    ("+ box refiner", "each detected box corrected by the network's box refiner before meshing",
     ("refine_boxes",)),
    ("+ ΔR bound", "ΔR soft-clipped as in training (ShapeConfig.align_max_delta)", ("clip_align_delta",)),
    ("+ iso-levels", "the weights' mesh iso-levels per class instead of 0.5", ("mesh_threshold", "mesh_class_thresholds")),
    ("+ tracked extraction", "MISE from 16³ evaluating only the points the surface needs, near-level cells looked into",
     ("mesh_extraction",)),
    ("+ mesh fit", "trimmed ICP of each mesh to its object's points, moving its box", ("mesh_fit_iterations",)),
    ("+ floor snap", "box bottoms within reach of the scan's floor put on it", ("floor_snap_distance",)),
    ("+ score weighting", "scores times exp(-d / s), d the points-to-mesh distance", ("mesh_score_distance",)),
    ("+ empty-box removal", "the reference code's: boxes over fewer than min_box_points points dropped before NMS",
     ("min_box_points",)),
]


def rows(weights: InferenceConfig) -> list[tuple[str, str, InferenceConfig]]:
    """The paper's method, then each extra the weights use added to the previous row (extras they
    leave off get no row); the last row is `weights`."""
    current = with_method(weights, "paper")
    out = [("paper", "`--method paper`: the paper's test-time steps only (ΔR unbounded even where the "
            "network was trained with a bound)", current)]
    for name, what, fields in EXTRAS:
        added = dataclasses.replace(current, **{f: getattr(weights, f) for f in fields})
        if added != current:
            current = added
            out.append((name, what, current))
    if current != weights:
        raise AssertionError("the extras added one at a time do not rebuild the weights' own settings")
    return out


def build_rooms(lib: str, root: Path, scenes: int) -> Path:
    config = SynthConfig(num_scenes=scenes, seed=ROOM_SEED, split_fractions=(0.0, 0.0, 1.0), shape_library=lib,
                         cad_fraction=0.5)
    generate_dataset(root, config, workers=1)
    return root


def score_row(name: str, model, inference: InferenceConfig, data: Path, digest: str, fresh: bool) -> dict:
    cache = CACHE / f"{hashlib.sha256(name.encode()).hexdigest()[:8]}.json"
    key = {"weights": digest, "data": str(data), "inference": json.loads(json.dumps(dataclasses.asdict(inference)))}
    if cache.is_file() and not fresh:
        cached = json.loads(cache.read_text())
        if cached.get("key") == key:
            return cached
    start = time.perf_counter()
    scores = score_split(model.network, inference, data, "test", None, model.decoder_dtype)
    metrics = assemble_metrics(scores, "voc07")
    row = {"key": key, "seconds": round(time.perf_counter() - start, 1), "counts": metrics["counts"],
           "det": metrics["detection"]["mAP@0.5"], "det25": metrics["detection"]["mAP@0.25"],
           "det_final": metrics["detection_by_step"]["mesh fit and floor snap"]["mAP@0.5"],
           "comp25": metrics["completion"]["mAP@0.25"], "comp": metrics["completion"]["mAP@0.5"],
           "iou32": (metrics["reconstruction"] or {}).get("iou_32")}
    write_text(cache, json.dumps(row, indent=1) + "\n")
    return row


def _fmt(value: float | None) -> str:
    return "—" if value is None else f"{value:.3f}"


def report(table: list[tuple[str, str, dict]], command: str, weights: str, resolution: int) -> str:
    counts = table[0][2]["counts"]
    lines = [
        "# What each test-time extra buys", "",
        f"`{command}`", "",
        f"{cpu_description()}, torch {torch.__version__}, Python {platform.python_version()}; "
        f"{sum(r['seconds'] for _, _, r in table):.0f} s of scoring over the rows. Weights `{weights}`; "
        f"{counts['scenes']} rooms ({counts['gt_objects']} ground-truth objects) of 80K points from seed {ROOM_SEED} "
        "(mixed furniture, walking camera, furnished rooms), used by nothing else. Every row: `rfdnet evaluate`'s "
        f"protocol at {resolution}³, fp32, **VOC07 11-point AP**; each row adds one extra to the row above, "
        "so a Δ is what that extra adds given the ones before it.", "",
        "Detection mAP is read on the boxes the evaluation ranks (after the box refiner, before the mesh fit and "
        "floor snap, which move boxes after meshing); *det, final boxes* reads it on the boxes after them, "
        "as the reference code scores its own fitted boxes.", "",
        "| row | what it adds | det mAP@0.5 | det, final boxes | completion mAP@0.25 | completion mAP@0.5 "
        "| Δ completion @0.5 | IoU@32 |",
        "|---|---|---:|---:|---:|---:|---:|---:|",
    ]
    previous = None
    for name, what, row in table:
        delta = "" if previous is None or row["comp"] is None else f"{row['comp'] - previous['comp']:+.3f}"
        lines.append(f"| {name} | {what} | {_fmt(row['det'])} | {_fmt(row['det_final'])} | {_fmt(row['comp25'])} "
                     f"| {_fmt(row['comp'])} | {delta} | {_fmt(row['iou32'])} |")
        previous = row
    first, last = table[0][2], table[-1][2]
    lines += ["", f"All extras together: detection mAP@0.5 {_fmt(first['det'])} → {_fmt(last['det'])}, completion "
              f"mAP@0.5 {_fmt(first['comp'])} → {_fmt(last['comp'])}, IoU@32 {_fmt(first['iou32'])} → "
              f"{_fmt(last['iou32'])}. {counts['scenes']} rooms: the spread between draws of rooms was not "
              "measured, so read a Δ of a few hundredths as possibly noise."]
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--lib", required=True, help="the CAD library of both BlendSwap catalogues")
    parser.add_argument("--weights", default="rfdnet/weights/rfdnet-synth.safetensors")
    parser.add_argument("--scenes", type=int, default=12)
    parser.add_argument("--resolution", type=int, default=64)
    parser.add_argument("--data", default="data/extras", help="where the rooms are built")
    parser.add_argument("--fresh", action="store_true", help="recompute cached rows")
    parser.add_argument("--out", default=None, help="the page to write (default: print it)")
    args = parser.parse_args()
    if not Path(args.weights).is_file():
        raise InputError(f"{args.weights}: no such weights file")
    data = build_rooms(args.lib, Path(args.data), args.scenes)
    model = load_model(args.weights, precision="fp32")
    digest = hashlib.sha256(Path(args.weights).read_bytes()).hexdigest()[:16]
    table = []
    for name, what, inference in rows(at_resolution(model.inference, args.resolution)):
        row = score_row(name, model, inference, data, digest, args.fresh)
        print(f"{name}: det {_fmt(row['det'])} comp {_fmt(row['comp'])} iou32 {_fmt(row['iou32'])} "
              f"({row['seconds']} s)", flush=True)
        table.append((name, what, row))
    command = "python " + " ".join(["benchmarks/bench_extras.py", *sys.argv[1:]])
    publish(report(table, command, args.weights, args.resolution), args.out)


if __name__ == "__main__":
    run_script(main)
