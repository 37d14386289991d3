"""Farthest point sampling (PointNet++): a spread-out subset of a cloud, starting at index 0."""

from __future__ import annotations

import fpsample
import numpy as np
import torch
from torch import Tensor

# QuickFPS bucket height (bucket = 2**h points). Measured on rooms: h = floor(log2 N) - 9 is the
# fastest at 80K (h = 7) and at 2K-20K, clamped to the 3..9 the QuickFPS paper recommends.
_MIN_HEIGHT, _MAX_HEIGHT = 3, 9


def furthest_point_sample(points: Tensor, num: int, exact: bool = False) -> Tensor:
    """Indices of `num` points, each the farthest from those picked before it; the first is index 0.

    points: (B, N, 3) -> (B, num) int64 on the points' device. On CPU this runs fpsample: with
    `exact` the plain greedy algorithm, equal index for index to the reference on float32 input;
    otherwise QuickFPS (bucketed KD-tree), an approximation that covers the cloud as well as
    exact FPS (largest point-to-sample distance within a few per cent) and runs 15-30x faster
    at 80K -> 2048 (docs/results/ops.md). Other devices run the reference. Indices are distinct
    when the cloud has `num` distinct points.
    """
    batch, count = points.shape[0], points.shape[1]
    if not 1 <= num <= count:
        raise ValueError(f"cannot sample {num} of {count} points")
    if points.device.type != "cpu":
        return furthest_point_sample_reference(points, num)
    sample = _fps_exact if exact or count < 2**_MIN_HEIGHT else _fps_buckets
    clouds = points.detach().to(torch.float32).numpy()
    return torch.from_numpy(np.stack([sample(clouds[b], num) for b in range(batch)]))


@torch.no_grad()
def furthest_point_sample_reference(points: Tensor, num: int) -> Tensor:
    """Plain torch, any device; the oracle the fast paths are tested against.

    points: (B, N, 3) -> (B, num) int64. Exact ties (grids, duplicates) go to the highest index,
    as in fpsample, so the exact CPU path matches on any cloud.
    """
    batch, count = torch.arange(points.shape[0], device=points.device), points.shape[1]
    coords = points.transpose(1, 2).contiguous()  # (B, 3, N): the distance sum runs 2x faster on CPU
    picked = torch.zeros(points.shape[0], num, dtype=torch.int64, device=points.device)
    nearest = torch.full(points.shape[:2], torch.inf, dtype=points.dtype, device=points.device)
    last = picked[:, 0]
    for i in range(1, num):
        nearest = torch.minimum(nearest, (coords - coords[batch, :, last, None]).square().sum(1))
        last = count - 1 - nearest.flip(-1).argmax(-1)  # argmax returns the first maximum
        picked[:, i] = last
    return picked


def _fps_exact(cloud: np.ndarray, num: int) -> np.ndarray:
    """cloud: (N, 3) float32 -> (num,) int64."""
    return fpsample.fps_sampling(cloud, num, start_idx=0).astype(np.int64)


def _fps_buckets(cloud: np.ndarray, num: int) -> np.ndarray:
    """cloud: (N, 3) float32 -> (num,) int64, QuickFPS."""
    height = min(max(len(cloud).bit_length() - 10, _MIN_HEIGHT), _MAX_HEIGHT)
    picked = fpsample.bucket_fps_kdline_sampling(cloud, num, height, start_idx=0).astype(np.int64)
    # fpsample issue #2 reports repeated picks; exact FPS repeats only when the cloud is too small.
    if len(np.unique(picked)) < num:
        return _fps_exact(cloud, num)
    return _start_at_zero(picked)


def _start_at_zero(picked: np.ndarray) -> np.ndarray:
    """Put index 0 first in a QuickFPS sample. picked: (num,) -> (num,).

    fpsample 1.0.2's bucket samplers read `start_idx` after their KD-tree build has reordered the
    points, so they start from some other point. Index 0 goes in front, the rest keep their order,
    and if 0 was not picked the last pick makes room: FPS picks in order of shrinking distance to
    the sample, so the last pick adds the least coverage.
    """
    zeros = np.flatnonzero(picked == 0)
    return np.concatenate([[0], np.delete(picked, zeros[0] if zeros.size else len(picked) - 1)])
