"""Occupancy and surface samples of a watertight canonical-frame shape (Occupancy Networks practice)."""

from __future__ import annotations

from typing import Callable

import numpy as np
import trimesh

from rfdnet.data.scene import ShapeSamples
from rfdnet.geometry.transforms import QUERY_BOUND


def sample_shape(
    mesh: trimesh.Trimesh,
    rng: np.random.Generator,
    inside: Callable[[np.ndarray], np.ndarray] | None = None,
    num_uniform: int = 8192,
    num_near: int = 8192,
    num_surface: int = 4096,
    near_sigma: float = 0.015,
) -> ShapeSamples:
    """Sample occupancy queries and surface points of `mesh`.

    mesh: watertight, canonical frame; inside: (M, 3) -> (M,) bool containment, exact for the mesh
    (defaults to ray-parity `mesh.contains`); near-surface queries are surface samples displaced by
    N(0, near_sigma^2) in the canonical frame.
    """
    uniform = rng.uniform(-QUERY_BOUND, QUERY_BOUND, size=(num_uniform, 3))
    near = surface_points(mesh, num_near, rng) + rng.normal(0.0, near_sigma, size=(num_near, 3))
    queries = np.clip(np.concatenate([uniform, near]), -QUERY_BOUND, QUERY_BOUND)
    labels = (inside or mesh.contains)(queries)
    return ShapeSamples(
        points=queries.astype(np.float32),
        occupancies=np.asarray(labels, dtype=bool),
        surface=surface_points(mesh, num_surface, rng).astype(np.float32),
    )


def surface_points(mesh: trimesh.Trimesh, count: int, rng: np.random.Generator) -> np.ndarray:
    """Area-uniform points on the mesh surface, reproducible from `rng`. -> (count, 3) float64."""
    areas = mesh.area_faces
    faces = rng.choice(len(areas), size=count, p=areas / areas.sum())
    u, v = rng.random((2, count))
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    tri = mesh.triangles[faces]
    return tri[:, 0] + u[:, None] * (tri[:, 1] - tri[:, 0]) + v[:, None] * (tri[:, 2] - tri[:, 0])
