"""Rotations about +Z and the box <-> canonical-frame transforms of DESIGN.md (contract), for
points and for meshes."""

from __future__ import annotations

import numpy as np
import trimesh

QUERY_BOUND = 0.55  # occupancy queries live in the unit box padded by 0.1, [-0.55, 0.55]^3 (DESIGN.md)


def wrap_angle(theta: np.ndarray | float) -> np.ndarray | float:
    """Wrap radians to [-pi, pi)."""
    return (np.asarray(theta) + np.pi) % (2 * np.pi) - np.pi


def rotz(theta: float | np.ndarray) -> np.ndarray:
    """Rotation matrix about +Z. theta: () or (K,) -> (3, 3) or (K, 3, 3)."""
    theta = np.asarray(theta, dtype=np.float64)
    c, s = np.cos(theta), np.sin(theta)
    zero, one = np.zeros_like(c), np.ones_like(c)
    rot = np.stack([c, -s, zero, s, c, zero, zero, zero, one], axis=-1)
    return rot.reshape(theta.shape + (3, 3))


def canonical_to_scene(points: np.ndarray, box: np.ndarray) -> np.ndarray:
    """Place canonical-frame points in the scene: scale -> rotate(heading) -> translate(centre).

    points: (M, 3) in the unit box [-0.5, 0.5]^3; box: (7,) -> (M, 3) scene frame.
    """
    box = np.asarray(box, dtype=np.float64)
    scaled = np.asarray(points, dtype=np.float64) * box[3:6]
    return scaled @ rotz(box[6]).T + box[:3]


def scene_to_canonical(points: np.ndarray, box: np.ndarray) -> np.ndarray:
    """Inverse of canonical_to_scene. points: (M, 3) scene frame; box: (7,) -> (M, 3)."""
    box = np.asarray(box, dtype=np.float64)
    local = (np.asarray(points, dtype=np.float64) - box[:3]) @ rotz(box[6])
    return local / box[3:6]


def place_mesh(mesh: trimesh.Trimesh, box: np.ndarray) -> trimesh.Trimesh:
    """A canonical-frame mesh in the scene, placed by `box` (7,) as canonical_to_scene places points."""
    if mesh.is_empty:
        return mesh
    return trimesh.Trimesh(canonical_to_scene(mesh.vertices, box), mesh.faces, process=False)


def canonical_mesh(mesh: trimesh.Trimesh, box: np.ndarray) -> trimesh.Trimesh:
    """Undo place_mesh: a scene-frame mesh in the canonical frame of `box` (7,)."""
    if mesh.is_empty:
        return mesh
    return trimesh.Trimesh(scene_to_canonical(mesh.vertices, box), mesh.faces, process=False)
