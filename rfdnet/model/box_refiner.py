"""Box refinement: each proposal's box corrected from the points around it.

Not part of RfD-Net. The paper places every canonical mesh with the detector's box, and on our
validation rooms it is the box, more than the shape, that keeps a mesh from IoU 0.5 with its
ground truth: with the ground-truth box the predicted meshes reach 0.5 for 73% of the matched
objects, with the predicted box 40% (docs/experiments.md).

A PointNet reads the cluster of group & align in the proposal's unit box frame (without the
learned ΔR, Δc, so that the frame is the one the residual is in) with the denoiser's foreground
probability per point, max-pools over the foreground, joins the proposal feature and regresses
the residual of the ground-truth box relative to the proposal: the centre offset in the proposal's frame over its
size, the log size ratio, and a small heading correction (at most HEADING_LIMIT). Larger heading
errors (half and quarter turns of symmetric furniture) stay the detector's: correcting them would
turn the canonical mesh with the box.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from rfdnet.model.shape import masked_max
from rfdnet.model.group_align import rotation_z

HEADING_LIMIT = math.pi / 8  # radians; the largest heading correction, and the largest supervised
SMOOTH_L1_BETA = 0.05  # the residuals are fractions of the box size: quadratic below 5%


class BoxRefiner(nn.Module):
    """(cluster points (B, M, 3) in the proposal's unit frame, foreground probability (B, M),
    proposal feature (B, D_p)) -> residual (B, 7): centre (3), log size (3), heading (1).

    The last layer starts at zero, so an untrained refiner returns the proposals unchanged.
    """

    def __init__(self, feature_dim: int, hidden: int = 128):
        super().__init__()
        self.points = nn.Sequential(nn.Linear(4, 64), nn.ReLU(), nn.Linear(64, hidden), nn.ReLU(),
                                    nn.Linear(hidden, 2 * hidden), nn.ReLU())
        self.head = nn.Sequential(nn.Linear(2 * hidden + feature_dim, 2 * hidden), nn.ReLU(),
                                  nn.Linear(2 * hidden, hidden), nn.ReLU(), nn.Linear(hidden, 7))
        nn.init.zeros_(self.head[-1].weight)
        nn.init.zeros_(self.head[-1].bias)

    def forward(self, points: Tensor, foreground: Tensor, feature: Tensor) -> Tensor:
        # Pooled over the points the denoiser calls the object's: with the floor, walls and
        # neighbours in, a probe on frozen features gained about half as much held-out box IoU.
        per_point = self.points(torch.cat([points, foreground.unsqueeze(-1)], dim=-1))
        pooled = masked_max(per_point, foreground > 0.5)
        out = self.head(torch.cat([pooled, feature], dim=-1))
        return torch.cat([out[..., :6], HEADING_LIMIT * torch.tanh(out[..., 6:])], dim=-1)


def box_frame(points: Tensor, boxes: Tensor) -> Tensor:
    """Scene points in each box's unit frame. points: (B, P, M, 3), boxes: (B, P, 7) -> (B, P, M, 3)."""
    local = torch.einsum("bpmi,bpij->bpmj", points - boxes[..., None, :3], rotation_z(boxes[..., 6]))
    return local / boxes[..., None, 3:6].clamp_min(1e-3)


def refinement_targets(boxes: Tensor, gt_boxes: Tensor) -> tuple[Tensor, Tensor]:
    """The residual that turns `boxes` into `gt_boxes`. boxes, gt_boxes: (..., 7) ->
    (residual (..., 7), heading_valid (...) float: 1 where the heading error is within HEADING_LIMIT)."""
    rot = rotation_z(boxes[..., 6])
    size = boxes[..., 3:6].clamp_min(1e-3)
    offset = torch.einsum("...ji,...j->...i", rot, gt_boxes[..., :3] - boxes[..., :3]) / size  # R^-1 (c_gt - c)
    log_size = torch.log(gt_boxes[..., 3:6].clamp_min(1e-3) / size)
    heading = torch.remainder(gt_boxes[..., 6] - boxes[..., 6] + math.pi, 2 * math.pi) - math.pi
    valid = (heading.abs() < HEADING_LIMIT).float()
    return torch.cat([offset, log_size, (heading * valid).unsqueeze(-1)], dim=-1), valid


def apply_refinement(boxes: Tensor, residual: Tensor) -> Tensor:
    """boxes (..., 7), residual (..., 7) as BoxRefiner gives it -> refined boxes (..., 7)."""
    rot = rotation_z(boxes[..., 6])
    size = boxes[..., 3:6]
    center = boxes[..., :3] + torch.einsum("...ij,...j->...i", rot, residual[..., :3] * size)
    return torch.cat([center, size * torch.exp(residual[..., 3:6]), (boxes[..., 6] + residual[..., 6]).unsqueeze(-1)],
                     dim=-1)


def refinement_loss(residual: Tensor, target: Tensor, heading_valid: Tensor) -> Tensor:
    """Smooth L1 over the centre and size terms, and the heading where it is supervised.

    residual, target: (..., 7); heading_valid: (...) -> (...) per box.
    """
    per_term = F.smooth_l1_loss(residual, target, beta=SMOOTH_L1_BETA, reduction="none")
    return per_term[..., :6].sum(-1) + per_term[..., 6] * heading_valid
