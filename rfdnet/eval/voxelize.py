"""Solid voxelisation of watertight meshes on a shared grid (for volumetric IoU)."""

from __future__ import annotations

import numpy as np
import trimesh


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
        # A throwaway intersector, freed on return. The mesh's own (mesh.ray) points back at the mesh,
        # so its embree scene lives until the garbage collector breaks the cycle, and embree crashes
        # once about a thousand scenes are alive (trimesh issue #2410): a long evaluation got there.
        inside[near] = type(mesh.ray)(mesh).contains_points(points[near])
    return inside


_KEY_OFFSET = 1 << 20  # cell indices within +-2^20 voxels of the origin pack into one int64
SURFACE_SAMPLES_PER_CELL = 20


def solid_voxels(mesh: trimesh.Trimesh, voxel_size: float) -> np.ndarray:
    """The cells of the lattice of pitch `voxel_size` anchored at the origin that the solid of
    `mesh` occupies: those its surface passes through and those whose centres lie inside it, as
    sorted int64 keys (one per cell). -> (V,) int64.

    Counting the surface cells is what binvox-style voxelisation (RfD-Net's evaluation) does; it
    keeps thin parts (a 2 cm table top, chair legs) that no cell centre lies inside. Two meshes
    voxelised this way share one grid, so their IoU needs each mesh voxelised once.
    """
    if mesh.is_empty or len(mesh.faces) == 0:
        return np.zeros(0, dtype=np.int64)
    lo, hi = mesh.bounds
    first = np.floor(lo / voxel_size).astype(np.int64)
    counts = np.maximum(np.ceil(hi / voxel_size).astype(np.int64) - first, 1)
    axes = [first[d] + np.arange(counts[d]) for d in range(3)]
    cells = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    inside = cells[solid_occupancy(mesh, (cells + 0.5) * voxel_size)]
    # The surface sampled at ~20 points per cell-sized patch, so that every cell it crosses gets
    # some (a fixed seed: the same mesh, the same cells). Each point moves a hair inwards, so that a
    # face lying on a cell boundary (the flat sides of a box) belongs to the cell on the solid's
    # side, however it rounds.
    count = int(np.ceil(SURFACE_SAMPLES_PER_CELL * mesh.area / voxel_size**2))
    points, face_index = trimesh.sample.sample_surface(mesh, count, seed=0)
    points = points - 1e-3 * voxel_size * mesh.face_normals[face_index]
    surface = np.floor(points / voxel_size).astype(np.int64)
    cells = np.concatenate([inside, surface]) + _KEY_OFFSET
    return np.unique((cells[:, 0] << 42) | (cells[:, 1] << 21) | cells[:, 2])


def voxel_set_iou(a: np.ndarray, b: np.ndarray) -> float:
    """IoU of two cell sets from solid_voxels. a: (V_a,), b: (V_b,) -> float in [0, 1]."""
    inter = len(np.intersect1d(a, b, assume_unique=True))
    union = len(a) + len(b) - inter
    return inter / union if union else 0.0
