"""Seconds and peak memory of `model.predict` per scene at 20K / 40K / 80K points and 32 / 64 / 128^3.

    python benchmarks/bench_speed.py [--weights W] [--repeats 3] [--precisions fp32,auto] [--report docs/results/speed.md]

One synthetic room (a seed no training run used, scanned at 80K points) is subsampled to each
point count and fed to the network as it is (`max_points` = that count, not the config's
num_points). Each setting runs in its own process, so that its peak RSS is its own: weights,
network, meshes, everything of one prediction. Detector time is the detector's forward pass;
mesh time is the rest of `predict` (3D NMS, shape codes, mesh extraction, marching cubes, placement). Each
decoder precision of --precisions is measured (`auto`, the default of `predict`, is bf16 on CPUs
with AMX and fp32 elsewhere).

Mesh time grows with the number of objects, so a second table times ROOMS further rooms of 4 to
15 ground-truth objects at 80K points with the default precision, each with MISE and with tracked
MISE (EXTRACTIONS), and a least-squares line seconds = a + b * objects judges the issue's targets
at 10 objects.
Run it on a quiet machine: other jobs inflate the times.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import resource
import subprocess
import sys
import tempfile

import numpy as np
import torch
from _common import median_seconds

from rfdnet.api import DEFAULT_SCORE_THRESHOLD, load_model
from rfdnet.data.dataset import prepare_points
from rfdnet.data.synth.dataset import SynthConfig, generate_scene
from rfdnet.data.synth.furniture import ProceduralSource
from rfdnet.errors import ArgumentParser, run_script
from rfdnet.fileio import write_text
from rfdnet.model.precision import PRECISIONS, cpu_description
from rfdnet.weights import DEFAULT_WEIGHTS

ROOM_SEED = 7_000_001  # not a training seed
ROOMS = range(7_000_001, 7_000_011)  # the rooms table: these seeds give 4 to 15 ground-truth objects
POINT_COUNTS = (20_000, 40_000, 80_000)
RESOLUTIONS = (32, 64, 128)
EXTRACTIONS = ("mise", "tracked")  # InferenceConfig.mesh_extraction: the path before, and the shipped one


def measure(points_file: str, weights: str, count: int, resolution: int, precision: str, repeats: int) -> dict:
    """One setting, in this process: median seconds of detector and predict, objects, peak RSS."""
    model = load_model(weights, precision=precision)
    points = np.load(points_file)[:count]
    batch = prepare_points(points, model.config, max_points=count)
    with torch.no_grad():
        detector = median_seconds(lambda: model.network.detector(batch), repeats)
    objects = []

    def predict() -> None:
        objects[:] = model.predict(points, resolution=resolution, max_points=count)

    total = median_seconds(predict, repeats)
    return {"points": count, "resolution": resolution, "precision": model.precision, "requested": precision,
            "detector_s": detector, "total_s": total,
            "mesh_s": max(total - detector, 0.0), "objects": len(objects),
            "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}


def measure_rooms(weights: str, repeats: int) -> list[dict]:
    """The rooms table, in this process: per room, grid and mesh extraction (MISE, the path before
    tracked MISE, and tracked), median seconds of predict at 80K points (default precision) and the
    objects meshed. The two extractions alternate room by room, so that a slower spell of a shared
    machine falls on both."""
    model = load_model(weights)
    stored = model.inference
    rows = []
    for seed in ROOMS:
        scene, _, _ = generate_scene(0, SynthConfig(num_scenes=1, seed=seed, num_points=max(POINT_COUNTS)),
                                     ProceduralSource())
        for resolution in RESOLUTIONS[1:]:
            for extraction in EXTRACTIONS:
                model.network.config.inference = dataclasses.replace(stored, mesh_extraction=extraction)
                objects = []

                def predict() -> None:
                    objects[:] = model.predict(scene.points, resolution=resolution, max_points=max(POINT_COUNTS))

                seconds = median_seconds(predict, repeats)
                rows.append({"seed": seed, "ground_truth": scene.num_objects, "resolution": resolution,
                             "extraction": extraction, "precision": model.precision, "objects": len(objects),
                             "total_s": seconds})
    model.network.config.inference = stored
    return rows


def fit_line(rows: list[dict]) -> tuple[float, float]:
    """Least squares seconds = a + b * objects -> (a, b)."""
    b, a = np.polyfit([r["objects"] for r in rows], [r["total_s"] for r in rows], 1)
    return float(a), float(b)


def main() -> None:
    parser = ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--weights", default=str(DEFAULT_WEIGHTS))
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--precisions", default="fp32,auto", help="comma-separated decoder precisions")
    parser.add_argument("--report", default="docs/results/speed.md")
    parser.add_argument("--rooms", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--one", nargs=4, metavar=("POINTS_FILE", "COUNT", "RESOLUTION", "PRECISION"),
                        help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.rooms:
        print(json.dumps(measure_rooms(args.weights, args.repeats)))
        return
    if args.one:
        print(json.dumps(measure(args.one[0], args.weights, int(args.one[1]), int(args.one[2]), args.one[3],
                                 args.repeats)))
        return
    precisions = args.precisions.split(",")
    num_points = load_model(args.weights).config.data.num_points
    if not set(precisions) <= set(PRECISIONS):
        parser.error(f"--precisions: each of {', '.join(PRECISIONS)}")

    scene, _, _ = generate_scene(0, SynthConfig(num_scenes=1, seed=ROOM_SEED, num_points=max(POINT_COUNTS)),
                                 ProceduralSource())
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        points_file = os.path.join(tmp, "points.npy")
        # A random order, so that every prefix is a uniform subsample of the scan.
        np.save(points_file, np.random.default_rng(0).permutation(scene.points))
        for precision in precisions:
            for count in POINT_COUNTS:
                for resolution in RESOLUTIONS:
                    result = subprocess.run(
                        [sys.executable, __file__, "--weights", args.weights, "--repeats", str(args.repeats),
                         "--one", points_file, str(count), str(resolution), precision],
                        check=True, capture_output=True, text=True,
                    )
                    rows.append(json.loads(result.stdout.strip().splitlines()[-1]))
                    print(rows[-1], flush=True)
        result = subprocess.run([sys.executable, __file__, "--weights", args.weights, "--repeats", str(args.repeats),
                                 "--rooms"], check=True, capture_output=True, text=True)
        rooms = json.loads(result.stdout.strip().splitlines()[-1])
        for room in rooms:
            print(room, flush=True)

    lines = [
        "# Inference speed and memory (CPU)",
        "",
        f"`python benchmarks/bench_speed.py --weights {args.weights} --repeats {args.repeats} "
        f"--precisions {args.precisions}` on "
        f"{cpu_description()}, {os.cpu_count()} cores, torch {torch.__version__} "
        f"({torch.get_num_threads()} threads).",
        "",
        f"One synthetic room (seed {ROOM_SEED}, {scene.num_objects} ground-truth objects), its 80K-point scan "
        "subsampled to each count and fed to the network at that count. Median of "
        f"{args.repeats} runs after a warm-up; objects = detections scoring above {DEFAULT_SCORE_THRESHOLD} "
        "(each gets a mesh). Peak RSS is the whole process (Python, torch, weights, one prediction). "
        f"`predict` and `rfdnet infer` feed the config's num_points by default ({num_points // 1000}K for "
        f"these weights), so an 80K-point scan runs at the {num_points // 1000}K rows unless max_points says "
        "otherwise. "
        "Decoder: the precision the occupancy decoder computed in (requested one in brackets).",
        "",
        "| decoder | points | mesh grid | detector s | meshes s | total s per scene | objects | peak RSS MB |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(f"| {r['precision']} ({r['requested']}) | {r['points']:,} | {r['resolution']}³ | "
                     f"{r['detector_s']:.3f} | {r['mesh_s']:.3f} | {r['total_s']:.3f} | {r['objects']} | "
                     f"{r['peak_rss_mb']:.0f} |")
    lines += [
        "",
        f"## Rooms of {min(r['ground_truth'] for r in rooms)} to {max(r['ground_truth'] for r in rooms)} objects",
        "",
        f"{len(ROOMS)} synthetic rooms (seeds {ROOMS[0]}-{ROOMS[-1]}), each scanned at 80K points and fed whole, "
        f"decoder {rooms[0]['precision']} (the default, `auto`); median of {args.repeats} runs of `predict`, "
        "the first room after a warm-up. Objects: those meshed (detections scoring above "
        f"{DEFAULT_SCORE_THRESHOLD}), which is what the time follows.",
        "",
        "Each room runs with MISE from 32³ (Occupancy Networks', the paper's and the path before tracked MISE) and "
        "with tracked MISE from 16³ (`rfdnet.mesh.mise.tracked_grid`, ours, `mesh_extraction: tracked`), alternately.",
        "",
        "| room seed | ground-truth objects | objects meshed | 64³ MISE s | 64³ tracked s | speed-up "
        "| 128³ MISE s | 128³ tracked s | speed-up |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    cell = {(r["seed"], r["resolution"], r["extraction"]): r for r in rooms}
    for seed in ROOMS:
        first = cell[seed, 64, "mise"]
        line = f"| {seed} | {first['ground_truth']} | {first['objects']} |"
        for res in RESOLUTIONS[1:]:
            mise, tracked = cell[seed, res, "mise"]["total_s"], cell[seed, res, "tracked"]["total_s"]
            line += f" {mise:.2f} | {tracked:.2f} | {mise / tracked:.2f}× |"
        lines.append(line)
    fits = {(res, ex): fit_line([r for r in rooms if r["resolution"] == res and r["extraction"] == ex])
            for res in RESOLUTIONS[1:] for ex in EXTRACTIONS}
    lines += [""] + [f"- {res}³, {ex}: seconds = {a:.3f} + {b:.3f} x objects (least squares over the {len(ROOMS)} "
                     f"rooms); {a + 10 * b:.2f} s at 10 objects." for (res, ex), (a, b) in fits.items()]
    for res in RESOLUTIONS[1:]:
        total = {ex: sum(r["total_s"] for r in rooms if r["resolution"] == res and r["extraction"] == ex)
                 for ex in EXTRACTIONS}
        lines.append(f"- {res}³: the {len(ROOMS)} rooms take {total['mise']:.1f} s with MISE and {total['tracked']:.1f} s "
                     f"tracked: speed-up {total['mise'] / total['tracked']:.2f}×.")

    lines += ["", "Targets of the product issue, at 80K points:"]
    for precision in precisions:
        for resolution, limit in ((64, 1.0), (128, 3.0)):
            row = next(r for r in rows if r["points"] == max(POINT_COUNTS) and r["resolution"] == resolution
                       and r["requested"] == precision)
            verdict = "met" if row["total_s"] <= limit else "not met"
            lines.append(f"- {row['precision']} ({precision}), {resolution}³, room {ROOM_SEED} ({row['objects']} "
                         f"objects): {row['total_s']:.2f} s per scene against <= {limit} s: {verdict}.")
    for resolution, limit in ((64, 1.0), (128, 3.0)):
        a, b = fits[resolution, "tracked"]
        at_ten = a + 10 * b
        lines.append(f"- {rooms[0]['precision']} (auto), tracked, {resolution}³, 10 objects by the rooms line: "
                     f"{at_ten:.2f} s per scene against <= {limit} s: {'met' if at_ten <= limit else 'not met'}.")
    peak = max(r["peak_rss_mb"] for r in rows)
    lines.append(f"- Peak RSS: {peak:.0f} MB at most against <= 1500 MB: {'met' if peak <= 1500 else 'not met'}.")
    write_text(args.report, "\n".join(lines) + "\n")
    print(f"wrote {args.report}")


if __name__ == "__main__":
    run_script(main)
