"""Rotations about +Z and the box <-> canonical-frame transforms of DESIGN.md (contract)."""

from __future__ import annotations

import numpy as np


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
