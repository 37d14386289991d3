"""Feature propagation (PointNet++): carry features from a coarse set to a fine one by its 3 nearest."""

from __future__ import annotations

import torch
from scipy.spatial import cKDTree
from torch import Tensor

from rfdnet.ops.grouping import gather_points

# Unknown-known distances the reference holds at once (B * n * m).
_CHUNK_ELEMENTS = 1 << 23


def three_nn(unknown: Tensor, known: Tensor) -> tuple[Tensor, Tensor]:
    """The 3 nearest known points of each unknown point, nearest first.

    unknown: (B, n, 3), known: (B, m, 3) with m >= 3 -> dist (B, n, 3) Euclidean, in the
    unknowns' dtype, and idx (B, n, 3) int64. Neither output carries gradients (as in PointNet++).
    CPU: a scipy KD-tree; other devices: the reference.
    """
    _check_known(known)
    if unknown.device.type != "cpu":
        return three_nn_reference(unknown, known)
    unknown, known = unknown.detach(), known.detach()
    dists, idxs = [], []
    for b in range(unknown.shape[0]):
        dist, idx = cKDTree(known[b].numpy()).query(unknown[b].numpy(), k=3)
        dists.append(torch.from_numpy(dist).to(unknown.dtype))
        idxs.append(torch.from_numpy(idx).to(torch.int64))
    return torch.stack(dists), torch.stack(idxs)


@torch.no_grad()
def three_nn_reference(unknown: Tensor, known: Tensor) -> tuple[Tensor, Tensor]:
    """Plain torch (cdist + topk, chunked over unknowns), any device; the oracle for `three_nn`."""
    _check_known(known)
    step = max(1, _CHUNK_ELEMENTS // max(1, unknown.shape[0] * known.shape[1]))
    dists, idxs = [], []
    for start in range(0, unknown.shape[1], step):
        # The direct formula: the matrix-product shortcut loses digits at scene scale.
        chunk = unknown[:, start : start + step]
        dist = torch.cdist(chunk, known, compute_mode="donot_use_mm_for_euclid_dist")
        nearest = dist.topk(3, dim=-1, largest=False, sorted=True)
        dists.append(nearest.values)
        idxs.append(nearest.indices)
    return torch.cat(dists, dim=1), torch.cat(idxs, dim=1)


def interpolation_weights(dist: Tensor) -> Tensor:
    """Inverse-distance weights, normalised over the neighbours. dist: (B, n, 3) -> (B, n, 3)."""
    inverse = 1.0 / (dist + 1e-8)
    return inverse / inverse.sum(-1, keepdim=True)


def three_interpolate(features: Tensor, idx: Tensor, weight: Tensor) -> Tensor:
    """Weighted sum of each unknown point's neighbours' features.

    features: (B, C, m), idx: (B, n, 3) int64, weight: (B, n, 3) -> (B, C, n). Differentiable in
    `features` and `weight`; any device.
    """
    # Three (B, C, n) gathers: about 2x faster on CPU than one (B, C, n, 3) gather summed over 3.
    return sum(gather_points(features, idx[..., j]) * weight[:, None, :, j] for j in range(3))


def three_interpolate_reference(features: Tensor, idx: Tensor, weight: Tensor) -> Tensor:
    """A dense (n, m) interpolation matrix times the features; the oracle for `three_interpolate`.

    Holds B * n * m numbers: for tests and small sizes.
    """
    batch, count = idx.shape[:2]
    matrix = torch.zeros(batch, count, features.shape[2], dtype=features.dtype, device=features.device)
    matrix = matrix.scatter_add(2, idx, weight.to(features.dtype))
    return features @ matrix.transpose(1, 2)


def _check_known(known: Tensor) -> None:
    if known.shape[1] < 3:
        raise ValueError(f"three_nn needs at least 3 known points, got {known.shape[1]}")
