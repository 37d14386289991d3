"""Spatial transformer of RfD-Net (paper §3.2): objectness dropout, then group & align.

Training keeps the N_d proposals of highest objectness for the shape branch; at test, 3D NMS picks
the boxes instead (rfdnet.geometry.nms), and the same GroupAndAlign runs on them.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from rfdnet.ops import ball_query


def objectness_dropout(objectness: Tensor, num_keep: int) -> Tensor:
    """Top-N_d rank dropout. objectness: (B, K) positive-class probability -> (B, N_d) indices."""
    return torch.topk(objectness, k=min(num_keep, objectness.shape[1]), dim=1).indices


def rotation_z(heading: Tensor) -> Tensor:
    """R(θ) about +Z. heading: (...) -> (..., 3, 3)."""
    c, s = torch.cos(heading), torch.sin(heading)
    zero, one = torch.zeros_like(c), torch.ones_like(c)
    return torch.stack([c, -s, zero, s, c, zero, zero, zero, one], dim=-1).unflatten(-1, (3, 3))


def cluster_points(points: Tensor, index: Tensor) -> Tensor:
    """points: (B, N, 3), index: (B, K, M) into N -> (B, K, M, 3)."""
    b, k = index.shape[:2]
    return torch.gather(points.unsqueeze(1).expand(b, k, -1, 3), 2, index.unsqueeze(-1).expand(-1, -1, -1, 3))


class GroupAndAlign(nn.Module):
    """Paper Eq. 1-2: cluster points around each proposal and move them into its canonical box.

    P~ = [R^-1(θ) + ΔR] · (P - (c + Δc)), with (ΔR, Δc) = MLP2(max_p MLP1(p)) learned without
    supervision, in metres (the paper), or with unit_box divided by the box size so the object
    fills the unit cube (ours). Δc is predicted in the box frame and rotated into the scene. The last layer starts at zero: at initialisation the
    transform is exactly the box's. max_delta > 0 soft-clips every entry of ΔR to +-max_delta
    (m tanh(x / m), the identity near 0), so that ΔR stays a correction of R^-1 (0: unbounded).
    """

    def __init__(self, radius: float = 1.0, num_points: int = 1024, hidden: int = 128, max_delta: float = 0.0,
                 unit_box: bool = False):
        super().__init__()
        self.radius, self.num_points, self.max_delta, self.unit_box = radius, num_points, max_delta, unit_box
        self.mlp1 = nn.Sequential(
            nn.Conv1d(3, 64, 1), nn.BatchNorm1d(64), nn.ReLU(),
            nn.Conv1d(64, hidden, 1), nn.BatchNorm1d(hidden), nn.ReLU(),
            nn.Conv1d(hidden, 2 * hidden, 1), nn.BatchNorm1d(2 * hidden), nn.ReLU(),
        )
        self.mlp2 = nn.Sequential(nn.Linear(2 * hidden, hidden), nn.ReLU(), nn.Linear(hidden, 12))
        nn.init.zeros_(self.mlp2[-1].weight)
        nn.init.zeros_(self.mlp2[-1].bias)

    def group(self, points: Tensor, centers: Tensor) -> Tensor:
        """Indices of the cluster points. points: (B, N, 3), centers: (B, K, 3) -> (B, K, M)."""
        return ball_query(points.detach(), centers.detach(), self.radius, self.num_points)

    def correction(self, local: Tensor, clip: bool = True) -> tuple[Tensor, Tensor]:
        """The learned (ΔR, Δc) of each cluster. local: (B, K, M, 3) cluster in its box's frame,
        R^-1 (P - c) -> ΔR (B, K, 3, 3), Δc (B, K, 3) in the box frame. clip: apply max_delta
        (False: ΔR unbounded whatever max_delta is, the paper's Eq. 1)."""
        b, k = local.shape[:2]
        feat = self.mlp1(local.reshape(b * k, -1, 3).transpose(1, 2)).amax(dim=2)
        adjust = self.mlp2(feat).reshape(b, k, 12)
        delta_rot = adjust[..., :9].unflatten(-1, (3, 3))
        if clip and self.max_delta > 0:
            delta_rot = self.max_delta * torch.tanh(delta_rot / self.max_delta)
        return delta_rot, adjust[..., 9:]

    def forward(self, points: Tensor, boxes: Tensor, clip: bool = True) -> tuple[Tensor, Tensor]:
        """points: (B, N, 3) scene; boxes: (B, K, 7); clip: as in `correction`.

        -> (aligned (B, K, M, 3) in the box frame, metres or with unit_box the unit cube, cluster
        indices (B, K, M) into points).
        """
        idx = self.group(points, boxes[..., :3])
        cluster = cluster_points(points, idx)
        rot = rotation_z(boxes[..., 6])  # (B, K, 3, 3)
        centered = cluster - boxes[..., None, :3]
        local = torch.einsum("bkmi,bkij->bkmj", centered, rot)  # R^-1 (P - c), as row vectors

        delta_rot, delta_center = self.correction(local, clip)
        shifted = centered - torch.einsum("bkij,bkj->bki", rot, delta_center).unsqueeze(2)
        transform = rot.transpose(-1, -2) + delta_rot  # R^-1 + ΔR
        aligned = torch.einsum("bkij,bkmj->bkmi", transform, shifted)
        if self.unit_box:
            aligned = aligned / boxes[..., None, 3:6].clamp_min(1e-3)
        return aligned, idx
