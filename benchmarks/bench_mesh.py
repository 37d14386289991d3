"""Mesh extraction per object at 32 / 64 / 128^3: MISE against the dense grid.

    python benchmarks/bench_mesh.py --weights W --data DIR [--scenes 2] [--report docs/results/mesh.md]

The objects are a trained model's detections (score > 0.5) in the first test scenes of DIR, so the
occupancy fields are real ones, not analytic stand-ins. Per resolution: seconds per object and
occupancy queries per object of MISE (from 32^3) and of evaluating every grid point, and the IoU
of the two occupancy grids the meshes are cut from (grid points with p > 0.5). Then the decoder in
bfloat16 (`rfdnet.model.precision`) against float32, both by MISE: seconds, the grid IoU, and how
far apart the two meshes are.
"""

from __future__ import annotations

import os
import platform
import time

import numpy as np
import torch
from scipy.spatial import cKDTree

from rfdnet.api import DEFAULT_SCORE_THRESHOLD
from rfdnet.classes import CLASS_NAMES
from rfdnet.data.dataset import prepare_points
from rfdnet.data.scene import load_scene, read_split, scene_path
from rfdnet.errors import ArgumentParser, InputError, run_script
from rfdnet.fileio import write_text
from rfdnet.geometry.transforms import QUERY_BOUND
from rfdnet.mesh.mise import dense_grid, grid_to_mesh, mise_grid
from rfdnet.pipeline import detect, mesh_levels, shape_codes
from rfdnet.weights import load_weights

SURFACE_SAMPLES = 20_000

def grid_ious(a: torch.Tensor, b: torch.Tensor) -> list[float]:
    """Per object, IoU of the occupied points (logit > 0: above the object's iso-level, the fields
    being shifted by it) of two (n, R+1, R+1, R+1) grids."""
    a, b = a.flatten(1) > 0, b.flatten(1) > 0
    inter, union = (a & b).sum(1).float(), (a | b).sum(1).float()
    return [float(i / u) for i, u in zip(inter, union) if u > 0]


def surface_gap(a, b, seed: int = 0) -> float:
    """Mean symmetric distance between samples of two canonical meshes' surfaces (Chamfer-L1 / 2),
    box units. Of a mesh against itself with another seed, it is the sampling's own noise."""
    if a.is_empty or b.is_empty:
        return float("nan")
    pa, pb = a.sample(SURFACE_SAMPLES, seed=seed), b.sample(SURFACE_SAMPLES, seed=seed + 1)
    return 0.5 * float(cKDTree(pb).query(pa)[0].mean() + cKDTree(pa).query(pb)[0].mean())


def timed(fn):
    start = time.perf_counter()
    value = fn()
    return value, time.perf_counter() - start


def main() -> None:
    parser = ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--weights", required=True)
    parser.add_argument("--data", required=True)
    parser.add_argument("--scenes", type=int, default=2)
    parser.add_argument("--report", default="docs/results/mesh.md")
    args = parser.parse_args()
    network = load_weights(args.weights).eval()
    sc, inference = network.config.shape, network.config.inference

    fields, low_fields = [], []  # (field fn, number of objects), float32 and bfloat16 decoder
    for index, scene_id in enumerate(read_split(args.data, "test")[:args.scenes]):
        points = prepare_points(load_scene(scene_path(args.data, scene_id)).points, network.config, seed=index)
        with torch.no_grad():
            out = network.detector(points)
            proposals = detect(out, nms_iou=network.config.detector.nms_iou, per_class=False,
                               score_threshold=DEFAULT_SCORE_THRESHOLD)[0].proposals
            if len(proposals):
                # As rfdnet.pipeline.reconstruct does: each object's iso-level (that of its class) moved to logit 0.
                levels = mesh_levels(out["sem_cls_scores"][0], proposals, inference)
                _, encoded = shape_codes(network, points, out, 0, proposals)
                for dtype, group in ((torch.float32, fields), (torch.bfloat16, low_fields)):
                    field = network.decoder_field(encoded["code"][0], dtype)
                    group.append((lambda p, o, field=field, levels=levels: field(p, o) - levels[o], len(proposals)))
    objects = sum(n for _, n in fields)
    if not objects:
        raise InputError("no detections above the score threshold in these scenes")

    def extract(fn, n: int, steps: int):
        """MISE, then marching cubes as extract_meshes does. -> (grid, queries, meshes), seconds."""
        def run():
            grid, queries = mise_grid(fn, n, inference.mesh_resolution0, steps)
            return grid, queries, [grid_to_mesh(v) for v in grid.numpy()]
        return timed(run)

    rows, low_rows = [], []
    for steps in range(3):
        resolution = inference.mesh_resolution0 * 2**steps
        mise_s = dense_s = mise_q = dense_q = low_s = 0.0
        ious, low_ious, gaps, floors = [], [], [], []
        for (field, n), (low_field, _) in zip(fields, low_fields):
            (mise, queries, meshes), seconds = extract(field, n, steps)
            mise_s, mise_q = mise_s + seconds, mise_q + queries
            (grid, queries), seconds = timed(lambda: dense_grid(field, n, resolution))
            _, mc_seconds = timed(lambda: [grid_to_mesh(v) for v in grid.numpy()])
            dense_s, dense_q = dense_s + seconds + mc_seconds, dense_q + queries
            ious += grid_ious(mise, grid)
            (low, _, low_meshes), seconds = extract(low_field, n, steps)
            low_s += seconds
            low_ious += grid_ious(low, mise)
            gaps += [surface_gap(a, b) for a, b in zip(low_meshes, meshes)]
            floors += [surface_gap(b, b) for b in meshes]
        rows.append((resolution, mise_s / objects, mise_q / objects, dense_s / objects, dense_q / objects,
                     float(np.mean(ious)) if ious else float("nan"), float(np.min(ious)) if ious else float("nan")))
        print(rows[-1], flush=True)
        cell = 2 * QUERY_BOUND / resolution
        low_rows.append((resolution, mise_s / objects, low_s / objects, float(np.mean(low_ious)),
                         float(np.min(low_ious)), float(np.nanmean(gaps)) / cell, float(np.nanmax(gaps)) / cell,
                         float(np.nanmean(floors)) / cell))
        print(low_rows[-1], flush=True)

    lines = [
        "# Mesh extraction: MISE against the dense grid",
        "",
        f"`python benchmarks/bench_mesh.py --weights {args.weights} --data {args.data} --scenes {args.scenes}` on "
        f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, torch {torch.__version__} "
        f"({torch.get_num_threads()} threads).",
        "",
        f"{objects} objects: the detections scoring above {DEFAULT_SCORE_THRESHOLD} in the first {args.scenes} "
        f"test scenes, all objects of a scene extracted together (decoder width {sc.decoder_width}, "
        f"{sc.decoder_blocks} CBN blocks, folded eval path), each at the weights' iso-level of its class "
        f"({', '.join(f'{n} {t}' for n, t in zip(CLASS_NAMES, inference.class_thresholds()))}). "
        "Seconds include marching cubes. IoU: the occupied points (above the level) of the MISE grid against "
        "those of the dense grid, per object.",
        "",
        "| grid | MISE s / object | MISE queries / object | dense s / object | dense queries / object "
        "| fewer queries | IoU mean | IoU min |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for resolution, ms, mq, ds, dq, iou, iou_min in rows:
        lines.append(f"| {resolution}³ | {ms:.3f} | {mq:,.0f} | {ds:.3f} | {dq:,.0f} | {dq / mq:.1f}× | {iou:.4f} | "
                     f"{iou_min:.4f} |")
    lines += [
        "",
        "## bfloat16 decoder against float32",
        "",
        "Both by MISE, marching cubes included (the float32 column is the MISE column above). Grid IoU "
        "as above, of the bfloat16 grid against the float32 "
        "one. Surface gap: the mean distance between the two meshes' surfaces (half the symmetric "
        f"Chamfer-L1 of {SURFACE_SAMPLES:,} samples each), in grid cells of that resolution, per object; "
        "sampling floor: the same measure of each float32 mesh against itself, sampled anew.",
        "",
        "| grid | float32 s / object | bfloat16 s / object | speed-up | IoU mean | IoU min | gap mean, cells "
        "| gap max, cells | sampling floor, cells |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for resolution, fs, bs, iou, iou_min, gap, gap_max, floor in low_rows:
        lines.append(f"| {resolution}³ | {fs:.3f} | {bs:.3f} | {fs / bs:.2f}× | {iou:.4f} | {iou_min:.4f} | "
                     f"{gap:.3f} | {gap_max:.3f} | {floor:.3f} |")
    write_text(args.report, "\n".join(lines) + "\n")
    print(f"wrote {args.report}")


if __name__ == "__main__":
    run_script(main)
