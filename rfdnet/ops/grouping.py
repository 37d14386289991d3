"""Gathering features by point index: sampled centres and ball-query groups (PointNet++)."""

from __future__ import annotations

import torch
from torch import Tensor


def gather_points(x: Tensor, idx: Tensor) -> Tensor:
    """Features of the indexed points. x: (B, C, N), idx: (B, M) int64 -> (B, C, M).

    Differentiable in `x` (any device).
    """
    return torch.gather(x, 2, idx[:, None].expand(-1, x.shape[1], -1))


def group_points(x: Tensor, idx: Tensor) -> Tensor:
    """Features of each centre's group. x: (B, C, N), idx: (B, M, k) int64 -> (B, C, M, k).

    Differentiable in `x` (any device).
    """
    batch, centers, k = idx.shape
    flat = idx.reshape(batch, 1, centers * k).expand(-1, x.shape[1], -1)
    return torch.gather(x, 2, flat).reshape(batch, x.shape[1], centers, k)


def gather_points_reference(x: Tensor, idx: Tensor) -> Tensor:
    """Advanced indexing, any device; the oracle for `gather_points`. -> (B, C, M)."""
    batch = torch.arange(x.shape[0], device=x.device)[:, None]
    return x.transpose(1, 2)[batch, idx].transpose(1, 2)


def group_points_reference(x: Tensor, idx: Tensor) -> Tensor:
    """Advanced indexing, any device; the oracle for `group_points`. -> (B, C, M, k)."""
    batch = torch.arange(x.shape[0], device=x.device)[:, None, None]
    return x.transpose(1, 2)[batch, idx].permute(0, 3, 1, 2)
