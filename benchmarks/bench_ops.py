"""Timings of the fast CPU ops against their plain-torch references at VoteNet and decoder sizes.

Usage: .venv/bin/python benchmarks/bench_ops.py   -> docs/results/ops.md (and the table on stdout).
One scene (batch 1) of 80K points sampled on the surfaces of a furnished 6 x 5 x 2.8 m room.
"""

from __future__ import annotations

import platform
from pathlib import Path
from typing import Callable

import numpy as np
import torch
import trimesh
from scipy.spatial import cKDTree
from _common import median_seconds

from rfdnet.errors import run_script
from rfdnet.fileio import write_text
from rfdnet.ops import (
    ball_query,
    ball_query_reference,
    furthest_point_sample,
    furthest_point_sample_reference,
    gather_points,
    gather_points_reference,
    group_points,
    group_points_reference,
    interpolation_weights,
    linear_relu,
    linear_relu_reference,
    scale_shift_relu,
    scale_shift_relu_reference,
    three_interpolate,
    three_interpolate_reference,
    three_nn,
    three_nn_reference,
)

OUT = Path(__file__).resolve().parents[1] / "docs" / "results" / "ops.md"
COMMAND = ".venv/bin/python benchmarks/bench_ops.py"


def room_cloud(count: int, seed: int = 0) -> torch.Tensor:
    """(1, count, 3) float32 points on the floor, walls and 12 box-shaped pieces of furniture."""
    rng = np.random.default_rng(seed)
    wall = 2.8
    slabs = [((3, 2.5, 0), (6, 5, 0.02))]  # (centre, size): the floor, then the four walls
    slabs += [((x, 2.5, wall / 2), (0.02, 5, wall)) for x in (0, 6)]
    slabs += [((3, y, wall / 2), (6, 0.02, wall)) for y in (0, 5)]
    for _ in range(12):
        size = rng.uniform([0.4, 0.4, 0.4], [1.8, 1.2, 1.8])
        slabs.append(((*rng.uniform([1, 1], [5, 4]), size[2] / 2), tuple(size)))
    boxes = [trimesh.creation.box(size, trimesh.transformations.translation_matrix(at)) for at, size in slabs]
    points, _ = trimesh.sample.sample_surface(trimesh.util.concatenate(boxes), count, seed=seed)
    return torch.from_numpy(rng.permutation(points).astype(np.float32))[None]


def median_ms(fn: Callable[[], object], repeats: int) -> float:
    return 1e3 * median_seconds(fn, repeats)


def coverage(points: torch.Tensor, idx: torch.Tensor) -> float:
    """Largest distance from a point to its nearest sample. points: (1, N, 3), idx: (1, M)."""
    return float(cKDTree(points[0, idx[0]].numpy()).query(points[0].numpy())[0].max())


def agreement(same: bool) -> str:
    return "identical" if same else "DIFFERS"


def markdown(rows: list[tuple[str, str, float, float, str]]) -> list[str]:
    """rows of (op, fast path, fast ms, reference ms, agreement) -> table lines."""
    lines = ["| op, size (batch 1) | fast path | fast, ms | reference, ms | speed-up | agreement |",
             "| --- | --- | ---: | ---: | ---: | --- |"]
    lines += [f"| {op} | {path} | {fast:.2f} | {ref:.2f} | {ref / fast:.1f}x | {note} |"
              for op, path, fast, ref, note in rows]
    return lines


def main() -> None:
    # One thread: the fast paths are single-threaded too, and intra-op threads on a shared 2-core
    # machine turn timings into noise.
    torch.set_num_threads(1)
    torch.manual_seed(0)
    levels = {80_000: room_cloud(80_000)}
    for size in (2048, 1024, 512, 256):  # the SA layers' centres, each sampled from the level above
        above = levels[min(levels)]
        levels[size] = gather_points(above.transpose(1, 2), furthest_point_sample(above, size)).transpose(1, 2)
    rows = []

    for n, num, layer in [(80_000, 2048, "SA1"), (2048, 1024, "SA2"), (1024, 512, "SA3"), (512, 256, "SA4")]:
        points, op = levels[n], f"FPS {layer} {n} -> {num}"
        reference = furthest_point_sample_reference(points, num)
        ref_ms = median_ms(lambda: furthest_point_sample_reference(points, num), 3)
        exact = furthest_point_sample(points, num, exact=True)
        rows.append((op, "fpsample exact", median_ms(lambda: furthest_point_sample(points, num, exact=True), 5),
                     ref_ms, agreement(torch.equal(exact, reference))))
        ratio = coverage(points, furthest_point_sample(points, num)) / coverage(points, reference)
        rows.append((op, "fpsample QuickFPS", median_ms(lambda: furthest_point_sample(points, num), 5),
                     ref_ms, f"coverage radius x{ratio:.3f}"))

    for name, n, m, radius, k in [
        ("SA1", 80_000, 2048, 0.2, 64),
        ("SA2", 2048, 1024, 0.4, 32),
        ("SA3", 1024, 512, 0.8, 16),
        ("SA4", 512, 256, 1.2, 16),
        ("vote aggregation", 1024, 256, 0.3, 16),
        ("RfD-Net group, 256 proposals", 80_000, 256, 1.0, 1024),
    ]:
        points, centers = levels[n], levels[m]
        same = torch.equal(ball_query(points, centers, radius, k),
                           ball_query_reference(points, centers, radius, k))
        rows.append((f"ball query {name}: {m} centres r={radius} k={k} on {n}", "scipy cKDTree",
                     median_ms(lambda: ball_query(points, centers, radius, k), 5),
                     median_ms(lambda: ball_query_reference(points, centers, radius, k), 3), agreement(same)))

    for n, m in [(512, 256), (1024, 512), (2048, 1024), (80_000, 2048)]:
        unknown, known = levels[n], levels[m]
        err = float((three_nn(unknown, known)[0] - three_nn_reference(unknown, known)[0]).abs().max())
        rows.append((f"three_nn {n} <- {m}", "scipy cKDTree", median_ms(lambda: three_nn(unknown, known), 5),
                     median_ms(lambda: three_nn_reference(unknown, known), 3), f"max dist diff {err:.1e}"))

    for n, m, channels in [(1024, 512, 256), (2048, 1024, 256)]:
        features = torch.randn(1, channels, m)
        dist, idx = three_nn(levels[n], levels[m])
        weight = interpolation_weights(dist)
        out, ref = three_interpolate(features, idx, weight), three_interpolate_reference(features, idx, weight)
        rows.append((f"three_interpolate {channels} ch, {n} <- {m}", "torch gather",
                     median_ms(lambda: three_interpolate(features, idx, weight), 5),
                     median_ms(lambda: three_interpolate_reference(features, idx, weight), 3),
                     f"max diff {float((out - ref).abs().max()):.1e} (reference: dense matrix)"))

    for name, n, m, radius, k, channels in [("SA1", 80_000, 2048, 0.2, 64, 4), ("SA2", 2048, 1024, 0.4, 32, 131)]:
        features = torch.randn(1, channels, n)
        groups = ball_query(levels[n], levels[m], radius, k)
        same = torch.equal(group_points(features, groups), group_points_reference(features, groups))
        rows.append((f"group_points {name}: {channels} ch, {m} x {k} from {n}", "torch gather",
                     median_ms(lambda: group_points(features, groups), 5),
                     median_ms(lambda: group_points_reference(features, groups), 5),
                     f"{agreement(same)} (reference: advanced indexing)"))
    xyz = levels[80_000].transpose(1, 2)
    idx = furthest_point_sample(levels[80_000], 2048)
    same = torch.equal(gather_points(xyz, idx), gather_points_reference(xyz, idx))
    rows.append(("gather_points 3 ch, 2048 from 80000", "torch gather",
                 median_ms(lambda: gather_points(xyz, idx), 5),
                 median_ms(lambda: gather_points_reference(xyz, idx), 5), agreement(same)))
    # The occupancy decoder's fused layer at mesh-extraction sizes: one chunk of queries, width 128.
    generator = torch.Generator().manual_seed(0)
    for dtype, name in ((torch.float32, "float32"), (torch.bfloat16, "bfloat16")):
        x, weight, bias = (torch.randn(*shape, generator=generator).to(dtype) for shape in ((8192, 128), (128, 128), (128,)))
        diff = (linear_relu(x, weight, bias).float() - linear_relu_reference(x, weight, bias).float()).abs().max()
        rows.append((f"linear_relu {name} (8192, 128) x (128, 128)", "oneDNN fused bias + ReLU",
                     median_ms(lambda: linear_relu(x, weight, bias), 20),
                     median_ms(lambda: linear_relu_reference(x, weight, bias), 20), f"max diff {diff:.1e}"))
        scale, shift = bias, torch.randn(128, generator=generator).to(dtype)
        diff = (scale_shift_relu(x, scale, shift).float() - scale_shift_relu_reference(x, scale, shift).float()).abs().max()
        fast = "oneDNN product with diag(scale)" if dtype == torch.bfloat16 else "the reference"
        rows.append((f"scale_shift_relu {name} (8192, 128)", fast, median_ms(lambda: scale_shift_relu(x, scale, shift), 20),
                     median_ms(lambda: scale_shift_relu_reference(x, scale, shift), 20), f"max diff {diff:.1e}"))

    text = "\n".join(
        [
            "# Point ops: fast CPU paths against plain-torch references",
            "",
            f"Command: `{COMMAND}` (CPU, {platform.machine()}, torch {torch.__version__} with "
            f"{torch.get_num_threads()} thread, like the single-threaded fast paths; median of 3-20 runs after a",
            "warm-up; run on a quiet machine).",
            "",
            "Data: one scene of 80K points sampled on the floor, walls and 12 box-shaped pieces of furniture of a",
            "6 x 5 x 2.8 m room; the 2048/1024/512/256 levels are FPS samples of the level above, as in the",
            "backbone. The reference is the plain-torch oracle each fast path is tested against; CUDA tensors",
            "run the reference. Coverage radius: the largest point-to-nearest-sample distance, relative to",
            "exact FPS.",
            "",
            *markdown(rows),
            "",
        ]
    )
    write_text(OUT, text)
    print(text)


if __name__ == "__main__":
    run_script(main)
