"""Ball query (PointNet++): the first `k` points, in index order, within a radius of each centre."""

from __future__ import annotations

import numpy as np
import torch
from scipy.spatial import cKDTree
from torch import Tensor

# The KD-tree finds candidates in float64 with a slightly larger radius; the exact float32 test of
# `_square_distance` then decides, so the fast path agrees with the reference on boundary points.
_CANDIDATE_MARGIN = 1e-5
# Sliding-midpoint trees build about 2x faster than median-balanced ones and query as fast.
_TREE = dict(balanced_tree=False, compact_nodes=False)
# Centre-point pairs the reference holds at once (B * centres * N): a few 32 MB temporaries.
_CHUNK_ELEMENTS = 1 << 23


def ball_query(points: Tensor, centers: Tensor, radius: float, k: int) -> Tensor:
    """Indices of up to `k` points within `radius` (strictly) of each centre, PointNet++ style.

    points: (B, N, 3), centers: (B, M, 3) -> (B, M, k) int64. Neighbours come in index order;
    missing slots repeat the first (lowest-index) neighbour. A centre with no point in its ball
    gets index 0 in every slot, as in PointNet++, so its group is point 0 repeated (its offsets
    from the centre exceed the radius). CPU: a scipy KD-tree; other devices: the reference.
    """
    if points.device.type != "cpu":
        return ball_query_reference(points, centers, radius, k)
    points, centers = points.detach(), centers.detach()
    return torch.stack(
        [_ball_query_kdtree(points[b], centers[b], radius, k) for b in range(points.shape[0])]
    )


@torch.no_grad()
def ball_query_reference(points: Tensor, centers: Tensor, radius: float, k: int) -> Tensor:
    """Plain torch, any device, chunked over centres; the oracle the fast paths are tested against.

    points: (B, N, 3), centers: (B, M, 3) -> (B, M, k) int64.
    """
    batch, count = points.shape[0], points.shape[1]
    step = max(1, _CHUNK_ELEMENTS // max(1, batch * count))
    order = torch.arange(count, device=points.device)
    chunks = []
    for start in range(0, centers.shape[1], step):
        inside = _square_distance(points[:, None], centers[:, start : start + step, None]) < radius**2
        rank = inside.cumsum(-1)  # 1-based position among the in-ball points of the row
        slot = torch.where(inside & (rank <= k), rank - 1, k)  # slot k collects the rest
        found = torch.zeros(*inside.shape[:2], k + 1, dtype=torch.int64, device=points.device)
        found.scatter_(-1, slot, order.expand_as(slot))
        chunks.append(_fill_missing(found[..., :k], rank[..., -1]))
    return torch.cat(chunks, dim=1)


def _ball_query_kdtree(points: Tensor, centers: Tensor, radius: float, k: int) -> Tensor:
    """points: (N, 3), centers: (M, 3) CPU tensors -> (M, k) int64."""
    count, num_centers = points.shape[0], centers.shape[0]
    pairs = cKDTree(centers.numpy(), **_TREE).sparse_distance_matrix(
        cKDTree(points.numpy(), **_TREE), radius * (1 + _CANDIDATE_MARGIN), output_type="ndarray"
    )
    centre_of, point_of = pairs["i"].astype(np.int64), pairs["j"].astype(np.int64)
    candidates = points[torch.from_numpy(point_of)], centers[torch.from_numpy(centre_of)]
    inside = _square_distance(*candidates) < radius**2
    # Sorting by centre, then point index, lines up each centre's neighbours in index order.
    centre_of, point_of = np.divmod(np.sort((centre_of * count + point_of)[inside.numpy()]), count)
    found_count = np.bincount(centre_of, minlength=num_centers)
    rank = np.arange(len(centre_of)) - (np.cumsum(found_count) - found_count)[centre_of]
    keep = rank < k
    found = np.zeros((num_centers, k), dtype=np.int64)
    found[centre_of[keep], rank[keep]] = point_of[keep]
    return _fill_missing(torch.from_numpy(found), torch.from_numpy(found_count))


def _square_distance(points: Tensor, centers: Tensor) -> Tensor:
    """(..., 3), (..., 3) broadcast -> (...). Summed in a fixed order so every path rounds alike."""
    dx, dy, dz = (points[..., i] - centers[..., i] for i in range(3))
    return dx * dx + dy * dy + dz * dz


def _fill_missing(found: Tensor, found_count: Tensor) -> Tensor:
    """found: (..., k) with the first `found_count` (...) slots set -> the rest repeat slot 0.

    Rows with no neighbour keep slot 0 = index 0.
    """
    slots = torch.arange(found.shape[-1], device=found.device)
    return torch.where(slots < found_count[..., None], found, found[..., :1])
