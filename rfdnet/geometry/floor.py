"""The floor of a scan and the boxes that stand on it (not part of RfD-Net).

Furniture stands on the floor, and a scan sees the floor better than any box bottom: it is the
largest horizontal surface and the lowest. A predicted box is a few centimetres off at its bottom
(docs/experiments.md), which at the 4.7 cm voxels of completion AP costs a chair or a cabinet a
layer of its mesh, while its top is better placed. `snap_to_floor` puts the bottom of each box that
ends near the floor onto it and keeps its top; boxes that end higher (a display on a table) stay.
"""

from __future__ import annotations

import numpy as np

FLOOR_BIN = 0.01  # metres: the z histogram whose fullest bin near the bottom is the floor
FLOOR_SEARCH = 0.3  # metres above the lowest points (their 0.5th percentile) where the floor is sought
FLOOR_BAND = 0.02  # metres either side of that bin whose points' median is the floor height


def floor_height(points: np.ndarray) -> float:
    """The height of the floor of a scan (Z up).

    points: (N, >=3) scene frame -> z of the floor: the median z of the points within FLOOR_BAND of
    the fullest FLOOR_BIN-high slice in the lowest FLOOR_SEARCH metres. Percentiles alone sit below
    the floor by the sensor noise (the 1st percentile lies about 1 cm under it in the synthetic scans).
    """
    z = np.asarray(points, dtype=np.float64)[:, 2]
    low = np.percentile(z, 0.5)
    counts, edges = np.histogram(z, bins=np.arange(low - FLOOR_BIN, low + FLOOR_SEARCH + FLOOR_BIN, FLOOR_BIN))
    peak = edges[counts.argmax()] + FLOOR_BIN / 2
    return float(np.median(z[np.abs(z - peak) <= FLOOR_BAND]))


def snap_to_floor(boxes: np.ndarray, floor: float, distance: float) -> np.ndarray:
    """Boxes whose bottom lies within `distance` metres of the floor, stretched or shrunk in z to end
    on it, their tops kept.

    boxes: (P, 7) [cx, cy, cz, dx, dy, dz, heading]; floor: z of the floor -> (P, 7), same dtype.
    """
    boxes = np.asarray(boxes)
    snapped = boxes.astype(np.float64)
    top = snapped[:, 2] + snapped[:, 5] / 2
    near = (np.abs(snapped[:, 2] - snapped[:, 5] / 2 - floor) <= distance) & (top > floor)
    snapped[near, 5] = top[near] - floor
    snapped[near, 2] = (top[near] + floor) / 2
    return snapped.astype(boxes.dtype)
