"""Solid voxelisation of watertight meshes on a shared grid (for volumetric IoU)."""

from __future__ import annotations

import numpy as np
import trimesh


def voxel_centers(lo: np.ndarray, hi: np.ndarray, voxel_size: float) -> np.ndarray:
    """Centres of the voxels of size `voxel_size` covering the box [lo, hi]. -> (V, 3)."""
    counts = np.maximum(np.ceil((np.asarray(hi) - np.asarray(lo)) / voxel_size).astype(int), 1)
    axes = [lo[d] + (np.arange(counts[d]) + 0.5) * voxel_size for d in range(3)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)


def solid_occupancy(mesh: trimesh.Trimesh, points: np.ndarray) -> np.ndarray:
    """Which points lie inside the solid bounded by `mesh` (ray parity). points: (V, 3) -> (V,) bool.

    Points outside the mesh's bounding box are skipped: they cannot be inside.
    """
    inside = np.zeros(len(points), dtype=bool)
    if mesh.is_empty or len(mesh.faces) == 0:
        return inside
    lo, hi = mesh.bounds
    near = np.all((points >= lo) & (points <= hi), axis=1)
    if near.any():
        inside[near] = mesh.contains(points[near])
    return inside
