"""How well a placed mesh explains the scan points it was reconstructed from (not part of RfD-Net).

The paper scores an object by its detection alone (objectness x class probability), so a detection
whose mesh misses its own points ranks as high as one whose mesh lies on them. At completion AP's
mesh-IoU thresholds the first is a false positive. `mean_point_distance` measures how far the
points the denoiser calls the object's lie from the placed mesh, and `agreement` turns that into a
factor in (0, 1] on the score.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

DISTANCE_CLIP = 0.2  # metres: a stray point counts as this far, however far it is


def mean_point_distance(vertices: np.ndarray, points: np.ndarray, clip: float = DISTANCE_CLIP) -> float:
    """Mean distance from each point to the nearest vertex of a mesh, each clipped at `clip`.

    vertices: (V, 3) of the placed mesh; points: (M, 3), same frame -> metres; `clip` when either
    is empty (nothing explains nothing). A vertex stands in for the surface: at the mesh grids of
    MISE (1/64 or 1/128 of the box) the nearest vertex is within a few millimetres of the nearest
    surface point, and the tree costs milliseconds where exact point-to-triangle distances cost a
    second per object.
    """
    if len(vertices) == 0 or len(points) == 0:
        return clip
    distance, _ = cKDTree(np.asarray(vertices, dtype=np.float64)).query(np.asarray(points, dtype=np.float64))
    return float(np.minimum(distance, clip).mean())


def agreement(distance: np.ndarray | float, scale: float) -> np.ndarray | float:
    """exp(-distance / scale): 1 for a mesh through every point, -> 0 as it misses them.

    distance: mean_point_distance's (any shape), metres; scale: metres (> 0) -> in (0, 1], same shape.
    """
    return np.exp(-np.asarray(distance) / scale)
