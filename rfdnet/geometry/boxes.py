"""Upright oriented boxes `[cx, cy, cz, dx, dy, dz, heading]` (DESIGN.md, contract)."""

from __future__ import annotations

import numpy as np

from rfdnet.geometry.transforms import rotz

# Unit-cube corners: bottom face counter-clockwise seen from above, then the top face.
_UNIT_CORNERS = 0.5 * np.array(
    [[1, 1, -1], [-1, 1, -1], [-1, -1, -1], [1, -1, -1], [1, 1, 1], [-1, 1, 1], [-1, -1, 1], [1, -1, 1]],
    dtype=np.float64,
)
# The 12 edges of a box as corner index pairs, for wireframes.
BOX_EDGES = np.array(
    [[0, 1], [1, 2], [2, 3], [3, 0], [4, 5], [5, 6], [6, 7], [7, 4], [0, 4], [1, 5], [2, 6], [3, 7]]
)


def box_corners(boxes: np.ndarray) -> np.ndarray:
    """Corners of boxes. boxes: (..., 7) -> (..., 8, 3), order of `_UNIT_CORNERS`."""
    boxes = np.asarray(boxes, dtype=np.float64)
    local = _UNIT_CORNERS * boxes[..., None, 3:6]
    rot = rotz(boxes[..., 6])
    return np.einsum("...ij,...kj->...ki", rot, local) + boxes[..., None, :3]


def points_in_box(points: np.ndarray, box: np.ndarray, margin: float = 0.0) -> np.ndarray:
    """Which points lie inside `box` grown by `margin` metres on every side.

    points: (N, 3); box: (7,) -> (N,) bool.
    """
    box = np.asarray(box, dtype=np.float64)
    local = (np.asarray(points, dtype=np.float64) - box[:3]) @ rotz(box[6])
    return np.all(np.abs(local) <= box[3:6] / 2 + margin, axis=1)
