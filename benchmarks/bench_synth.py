"""Speed and statistics of `rfdnet synth`: time to generate a dataset, and what is in it.

Usage: .venv/bin/python benchmarks/bench_synth.py [--scenes 200] [--points 80000] [--workers 2]
       [--out DIR] [--report docs/results/synth.md]
Generates a fresh dataset (in a temporary folder unless --out is given, which must not hold
scenes yet), times it, and writes the report: seconds per scene, size on disk, and per class the
objects, their scanned points, the share of their surface the scan observed, and their kinds.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import sys
import tempfile
import time
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from rfdnet.classes import CLASS_NAMES
from rfdnet.data.scene import load_scene, load_shape, scene_path
from rfdnet.data.synth.dataset import SynthConfig, generate_dataset
from rfdnet.errors import ArgumentParser, run_script
from rfdnet.fileio import write_text
from rfdnet.geometry.transforms import canonical_to_scene

REPORT = Path(__file__).resolve().parents[1] / "docs" / "results" / "synth.md"
OBSERVED_RADIUS = 0.025  # a surface sample counts as observed with a scan point this close, metres


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def folder_bytes(root: Path) -> int:
    return sum(p.stat().st_size for p in root.rglob("*") if p.is_file())


def dataset_stats(root: Path, scene_ids: list[str]) -> dict:
    """Per class: point counts and observed surface share of every object; kinds, sources, distractors."""
    points = defaultdict(list)
    observed = defaultdict(list)
    kinds = defaultdict(Counter)
    sources = Counter()
    distractors = Counter()
    unlabelled = Counter()
    background = []
    for sid in scene_ids:
        scene = load_scene(scene_path(root, sid))
        layout = json.loads((root / "layouts" / f"{sid}.json").read_text())
        background.append(float(np.mean(scene.instance_ids < 0)))
        for k, entry in enumerate(layout["objects"]):
            name = entry["class"]
            mine = scene.points[scene.instance_ids == k]
            points[name].append(len(mine))
            surface = canonical_to_scene(load_shape(root, entry["shape_id"]).surface, scene.boxes[k])
            near = cKDTree(mine).query(surface, distance_upper_bound=OBSERVED_RADIUS)[0]
            observed[name].append(float(np.mean(np.isfinite(near))))
            kinds[name][entry["kind"]] += 1
            sources[entry["source"].split(":")[0]] += 1
        for entry in layout["unlabelled"]:
            unlabelled[entry["class"]] += 1
        for entry in layout["distractors"]:
            distractors[entry["kind"]] += 1
    return dict(points=points, observed=observed, kinds=kinds, sources=sources, distractors=distractors,
                unlabelled=unlabelled, background=background)


def report(args: argparse.Namespace, seconds: float, load: tuple[float, float], size: int, stats: dict) -> str:
    command = " ".join(["python", "benchmarks/bench_synth.py", *sys.argv[1:]])
    num_scenes = args.scenes
    per_scene = seconds / num_scenes
    total_objects = sum(len(v) for v in stats["points"].values())
    lines = [
        "# `rfdnet synth`: generation speed and dataset statistics",
        "",
        f"Command: `{command}`",
        "",
        f"Machine: {os.cpu_count()} CPUs ({cpu_model()}), Python {platform.python_version()}, "
        f"numpy {np.__version__}; load average {load[0]:.1f} at the start, {load[1]:.1f} at the end "
        "(other jobs on the machine slow the timings down).",
        "",
        f"Dataset: {num_scenes} scenes of {args.points} points, seed {args.seed}, {args.workers} worker(s).",
        "",
        "| measure | value |",
        "| --- | ---: |",
        f"| total wall time | {seconds:.1f} s |",
        f"| wall seconds per scene | {per_scene:.2f} s |",
        f"| CPU-core seconds per scene (wall x workers / scenes) | {per_scene * args.workers:.2f} s |",
        f"| size on disk | {size / 2**20:.1f} MiB ({size / 2**20 / num_scenes:.2f} MiB per scene) |",
        f"| labelled objects | {total_objects} ({total_objects / num_scenes:.1f} per scene) |",
        f"| distractors | {sum(stats['distractors'].values())} |",
        f"| objects left unlabelled (too few points) | {sum(stats['unlabelled'].values())} |",
        f"| background share of the points (walls, floor, distractors, outliers) | "
        f"{np.mean(stats['background']):.1%} |",
        "",
        f"Per class. Observed surface: the share of an object's surface samples (its shape file, placed "
        f"by its box) with a scan point of that object within {OBSERVED_RADIUS * 100:.1f} cm.",
        "",
        "| class | objects | share | points per object, mean | median | observed surface, mean | median |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for name in CLASS_NAMES:
        pts, obs = stats["points"].get(name, []), stats["observed"].get(name, [])
        if not pts:
            lines.append(f"| {name} | 0 | 0% | - | - | - | - |")
            continue
        lines.append(f"| {name} | {len(pts)} | {len(pts) / total_objects:.1%} | {np.mean(pts):.0f} | "
                     f"{np.median(pts):.0f} | {np.mean(obs):.1%} | {np.median(obs):.1%} |")
    lines += ["", "Kinds per class (count):", ""]
    for name in CLASS_NAMES:
        kinds = stats["kinds"].get(name, Counter())
        lines.append(f"- {name}: " + ", ".join(f"{k} {n}" for k, n in sorted(kinds.items())))
    lines += [
        "",
        "Distractors (count): " + ", ".join(f"{k} {n}" for k, n in sorted(stats["distractors"].items())),
        "",
        "Object sources (count): " + ", ".join(f"{k} {n}" for k, n in sorted(stats["sources"].items())),
        "",
        "Unlabelled for too few points (count): "
        + (", ".join(f"{k} {n}" for k, n in sorted(stats["unlabelled"].items())) or "none"),
        "",
    ]
    return "\n".join(lines)


def main() -> None:
    parser = ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=200)
    parser.add_argument("--points", type=int, default=80_000)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=None, help="dataset folder to keep (default: temporary)")
    parser.add_argument("--report", type=Path, default=REPORT)
    args = parser.parse_args()

    out = args.out or Path(tempfile.mkdtemp(prefix="bench_synth_")) / "data"
    if (out / "scenes").exists() and any((out / "scenes").iterdir()):
        sys.exit(f"{out} already holds scenes; a resumed run would not time the generation")
    config = SynthConfig(num_scenes=args.scenes, seed=args.seed, num_points=args.points)
    load_before = os.getloadavg()[0]
    start = time.perf_counter()
    scene_ids = generate_dataset(out, config, workers=args.workers)
    seconds = time.perf_counter() - start
    load = (load_before, os.getloadavg()[0])
    text = report(args, seconds, load, folder_bytes(out), dataset_stats(out, scene_ids))
    write_text(args.report, text)
    print(text)
    if args.out is None:
        shutil.rmtree(out.parent)


if __name__ == "__main__":
    run_script(main)
