"""Model axes -> the object canonical frame of DESIGN.md (forward +x, left +y, up +z, unit box)."""

from __future__ import annotations

import numpy as np
import trimesh

from rfdnet.errors import InputError

_AXES = {"x": 0, "y": 1, "z": 2}


def axis_vector(name: str) -> np.ndarray:
    """'+x', '-y', 'z' ... -> (3,) unit vector; anything else raises InputError."""
    text = name.strip().lower()
    sign = -1.0 if text.startswith("-") else 1.0
    axis = text.lstrip("+-")
    if axis not in _AXES or len(text) - len(axis) > 1:
        raise InputError(f"{name!r} is not an axis; use one of +x -x +y -y +z -z")
    vec = np.zeros(3)
    vec[_AXES[axis]] = sign
    return vec


def axes_rotation(up: str, front: str) -> np.ndarray:
    """Rotation taking model coordinates to canonical ones, given the model's up axis and the
    direction its front faces (e.g. Y-up, front +z for Sweet Home 3D). -> (3, 3), p_canon = R @ p.
    """
    up_vec, front_vec = axis_vector(up), axis_vector(front)
    if abs(up_vec @ front_vec) > 0:
        raise InputError(f"up {up!r} and front {front!r} must be different axes")
    left_vec = np.cross(up_vec, front_vec)  # forward x left = up, so left = up x forward
    return np.stack([front_vec, left_vec, up_vec])


def apply_rotation(mesh: trimesh.Trimesh, rotation: np.ndarray) -> trimesh.Trimesh:
    """A copy of `mesh` with vertices p -> rotation @ p. rotation: (3, 3); a reflection flips faces."""
    rotation = np.asarray(rotation, dtype=np.float64)
    faces = np.asarray(mesh.faces)
    if np.linalg.det(rotation) < 0:
        faces = faces[:, ::-1]
    return trimesh.Trimesh(np.asarray(mesh.vertices) @ rotation.T, faces, process=False)


def fit_unit_box(mesh: trimesh.Trimesh) -> tuple[trimesh.Trimesh, np.ndarray]:
    """Centre the bounding box at the origin and scale each axis to length 1.

    -> (mesh filling [-0.5, 0.5]^3, (3,) extents before scaling). A model flat along an axis
    (extent under a millionth of the largest) has no canonical frame and raises ValueError.
    """
    lo, hi = mesh.bounds
    extents = hi - lo
    if not np.all(extents > 1e-6 * extents.max(initial=0.0)) or extents.max(initial=0.0) <= 0:
        raise ValueError(f"the model is flat (extents {np.round(extents, 6).tolist()})")
    vertices = (np.asarray(mesh.vertices) - (lo + hi) / 2) / extents
    return trimesh.Trimesh(vertices, np.asarray(mesh.faces), process=False), extents
