"""Semantic instance completion (paper Table 1): mesh IoU of placed object meshes in the scene."""

from __future__ import annotations

import numpy as np
import trimesh

from rfdnet.eval.voxelize import solid_occupancy, voxel_centers

COMPLETION_VOXEL_SIZE = 0.047  # metres; the voxel size of RfD-Net's completion evaluation


def mesh_iou(mesh_a: trimesh.Trimesh, mesh_b: trimesh.Trimesh, voxel_size: float = COMPLETION_VOXEL_SIZE) -> float:
    """Volumetric IoU of two meshes' solids voxelised on one grid in the scene frame (contract).

    Both meshes are trimesh meshes in the scene frame (metres); a voxel is occupied when its centre
    lies inside the solid. Returns a float in [0, 1]; 0 when the solids do not overlap.
    """
    if mesh_a.is_empty or mesh_b.is_empty:
        return 0.0
    (lo_a, hi_a), (lo_b, hi_b) = mesh_a.bounds, mesh_b.bounds
    if np.any(np.maximum(lo_a, lo_b) >= np.minimum(hi_a, hi_b)):
        return 0.0
    # Anchor the grid to multiples of the voxel size so the result does not depend on argument order.
    lo = np.floor(np.minimum(lo_a, lo_b) / voxel_size) * voxel_size
    hi = np.maximum(hi_a, hi_b)
    centers = voxel_centers(lo, hi, voxel_size)
    a, b = solid_occupancy(mesh_a, centers), solid_occupancy(mesh_b, centers)
    union = np.count_nonzero(a | b)
    return float(np.count_nonzero(a & b) / union) if union else 0.0
