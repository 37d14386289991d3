"""PointNet++ set abstraction and feature propagation (Qi et al. 2017), VoteNet's backbone."""

from __future__ import annotations

from typing import Sequence

import torch
from torch import Tensor, nn

from rfdnet.config import DetectorConfig
from rfdnet.ops import (
    ball_query,
    furthest_point_sample,
    gather_points,
    group_points,
    interpolation_weights,
    three_interpolate,
    three_nn,
)


def shared_mlp(in_channels: int, widths: Sequence[int], dim: int = 1) -> nn.Sequential:
    """1x1 convolutions, each followed by BatchNorm and ReLU. dim 1: (B, C, N); dim 2: (B, C, M, k)."""
    conv, norm = (nn.Conv1d, nn.BatchNorm1d) if dim == 1 else (nn.Conv2d, nn.BatchNorm2d)
    layers: list[nn.Module] = []
    for width in widths:
        layers += [conv(in_channels, width, 1, bias=False), norm(width), nn.ReLU(inplace=True)]
        in_channels = width
    return nn.Sequential(*layers)


class SetAbstraction(nn.Module):
    """FPS centres -> ball query -> group (xyz relative to the centre / radius, + features)
    -> shared MLP -> max pool over each ball."""

    def __init__(self, in_channels: int, num_centers: int, radius: float, num_samples: int, mlp: Sequence[int],
                 exact_fps: bool = True):
        super().__init__()
        self.num_centers, self.radius, self.num_samples = num_centers, radius, num_samples
        self.exact_fps = exact_fps  # False: QuickFPS on the CPU (rfdnet.ops.sampling)
        self.mlp = shared_mlp(in_channels + 3, mlp, dim=2)
        self.out_channels = mlp[-1]

    def forward(self, xyz: Tensor, features: Tensor | None) -> tuple[Tensor, Tensor, Tensor]:
        """xyz: (B, N, 3), features: (B, C, N) or None
        -> centres (B, M, 3), features (B, C', M), centre indices into xyz (B, M) int64."""
        xyz_t = xyz.transpose(1, 2).contiguous()
        inds = furthest_point_sample(xyz.detach(), self.num_centers, exact=self.exact_fps)
        centers = gather_points(xyz_t, inds).transpose(1, 2).contiguous()
        neighbours = ball_query(xyz.detach(), centers.detach(), self.radius, self.num_samples)
        grouped = group_points(xyz_t, neighbours)  # (B, 3, M, k)
        grouped = (grouped - centers.transpose(1, 2).unsqueeze(-1)) / self.radius
        if features is not None:
            grouped = torch.cat([grouped, group_points(features, neighbours)], dim=1)
        new_features = self.mlp(grouped).amax(dim=-1)
        return centers, new_features, inds


class FeaturePropagation(nn.Module):
    """Inverse-distance interpolation from the 3 nearest coarse points, skip concat, shared MLP."""

    def __init__(self, in_channels: int, mlp: Sequence[int]):
        super().__init__()
        self.mlp = shared_mlp(in_channels, mlp, dim=1)
        self.out_channels = mlp[-1]

    def forward(self, xyz: Tensor, coarse_xyz: Tensor, skip: Tensor, coarse_features: Tensor) -> Tensor:
        """xyz: (B, n, 3), coarse_xyz: (B, m, 3), skip: (B, C1, n), coarse_features: (B, C2, m)
        -> (B, C', n)."""
        # Interpolation weights are constants, as in PointNet++.
        with torch.no_grad():
            dist, idx = three_nn(xyz, coarse_xyz)
            weight = interpolation_weights(dist)
        interpolated = three_interpolate(coarse_features, idx, weight)
        return self.mlp(torch.cat([interpolated, skip], dim=1))


class PointNet2Backbone(nn.Module):
    """4 SA layers and 2 FP layers back up to SA2: its centres are the seeds (paper: 1024 x 256)."""

    def __init__(self, config: DetectorConfig):
        super().__init__()
        layers, in_channels = [], config.num_input_features
        for centers, radius, samples, mlp in zip(config.sa_centers, config.sa_radii, config.sa_samples, config.sa_mlps):
            layers.append(SetAbstraction(in_channels, centers, radius, samples, mlp, config.fps == "exact"))
            in_channels = mlp[-1]
        self.sa = nn.ModuleList(layers)
        sa_out = [layer.out_channels for layer in layers]
        self.fp1 = FeaturePropagation(sa_out[2] + sa_out[3], config.fp_mlps[0])
        self.fp2 = FeaturePropagation(sa_out[1] + self.fp1.out_channels, config.fp_mlps[1])
        self.out_channels = self.fp2.out_channels

    def forward(self, points: Tensor) -> dict[str, Tensor]:
        """points: (B, N, 3 + F) -> seed_xyz (B, S, 3), seed_features (B, D, S),
        seed_inds (B, S) int64 indices into the N input points."""
        xyz = points[..., :3].contiguous()
        features = points[..., 3:].transpose(1, 2).contiguous() if points.shape[-1] > 3 else None
        levels, inds = [(xyz, features)], []
        for layer in self.sa:
            xyz, features, idx = layer(xyz, features)
            levels.append((xyz, features))
            inds.append(idx)
        (_, _), (_, _), (xyz2, f2), (xyz3, f3), (xyz4, f4) = levels
        f3 = self.fp1(xyz3, xyz4, f3, f4)
        seeds = self.fp2(xyz2, xyz3, f2, f3)
        seed_inds = torch.gather(inds[0], 1, inds[1])  # SA2 centres index SA1 centres
        return {"seed_xyz": xyz2, "seed_features": seeds, "seed_inds": seed_inds}
