"""Shape hypotheses: K shapes of one object decoded from latent codes z ~ N(0, I), and how much they
disagree (not part of RfD-Net's test time, which decodes z = 0 only).

The decoder is probabilistic (a latent z, trained with a KL term towards N(0, I)), so the shapes it
gives for samples of z are the shapes it holds possible for one object's evidence. An object's
shape uncertainty is 1 - the mean IoU of its hypotheses over all pairs, on a dense 16^3 grid of the
canonical cube: 0 when every sample decodes the same solid, towards 1 when they share nothing.
"""

from __future__ import annotations

import itertools

import torch

from rfdnet.mesh.mise import OccupancyFn, dense_grid

# Cells per side of the grid the hypotheses are compared and meshed on: a sample then costs an
# eighth of a 32^3 mesh's queries.
UNCERTAINTY_RESOLUTION = 16


def mean_pairwise_iou(inside: torch.Tensor) -> torch.Tensor:
    """Mean IoU over the K(K-1)/2 pairs of each object's K occupancy samples.

    inside: (P, K, Q) bool, K >= 2 -> (P,) float32. A pair of two empty samples counts as IoU 1 (they
    agree).
    """
    if inside.shape[1] < 2:
        raise ValueError(f"need at least 2 samples per object, got {inside.shape[1]}")
    occupied = inside.to(torch.float32)
    intersection = occupied @ occupied.transpose(1, 2)  # (P, K, K)
    volume = occupied.sum(dim=2)
    union = volume.unsqueeze(2) + volume.unsqueeze(1) - intersection
    iou = torch.where(union > 0, intersection / union.clamp_min(1.0), torch.ones_like(union))
    k = inside.shape[1]
    upper = torch.triu(torch.ones(k, k, dtype=torch.bool), diagonal=1)
    return iou[:, upper].mean(dim=1)


def mean_pairwise_iou_reference(inside: torch.Tensor) -> torch.Tensor:
    """mean_pairwise_iou by a loop over the pairs, for its tests. inside: (P, K, Q) bool -> (P,)."""
    out = []
    for samples in inside:
        ious = []
        for a, b in itertools.combinations(samples, 2):
            union = (a | b).sum().item()
            ious.append(1.0 if union == 0 else (a & b).sum().item() / union)
        out.append(sum(ious) / len(ious))
    return torch.tensor(out, dtype=torch.float32)


def hypothesis_grids(fn: OccupancyFn, num_objects: int, num_samples: int) -> tuple[torch.Tensor, torch.Tensor]:
    """The hypotheses' logit grids (dense, 16^3 cells) and each object's shape uncertainty.

    fn(points (Q, 3), hypothesis (Q,)) -> (Q,) logits relative to the iso-level (> 0 inside), for
    hypotheses 0..num_objects * num_samples - 1, object p's samples at p * K .. p * K + K - 1 ->
    (grids (P, K, 17, 17, 17) float32, uncertainty (P,) float32 in [0, 1]).
    """
    values, _ = dense_grid(fn, num_objects * num_samples, UNCERTAINTY_RESOLUTION)
    grids = values.reshape(num_objects, num_samples, *values.shape[1:])
    uncertainty = 1.0 - mean_pairwise_iou((grids > 0).reshape(num_objects, num_samples, -1))
    return grids, uncertainty.clamp(0.0, 1.0)
