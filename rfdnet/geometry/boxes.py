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
# Clipping a convex polygon by a half-plane adds at most one vertex: a rectangle clipped by 4 sides
# has at most 8.
_MAX_CLIPPED = 8
_PAIR_CHUNK = 1 << 15  # pairs clipped at once; bounds the temporary arrays to a few MB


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


def iou_3d(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Exact IoU of upright oriented boxes: bird's-eye overlap area times z-overlap, over the union.

    a: (A, 7), b: (B, 7) -> (A, B) float64 in [0, 1]. Boxes of zero volume score 0 against anything.
    """
    a, b = _as_boxes(a, "a"), _as_boxes(b, "b")
    z_overlap = np.clip(
        np.minimum(a[:, None, 2] + a[:, None, 5] / 2, b[None, :, 2] + b[None, :, 5] / 2)
        - np.maximum(a[:, None, 2] - a[:, None, 5] / 2, b[None, :, 2] - b[None, :, 5] / 2),
        0.0,
        None,
    )
    inter = _pairwise_bev_intersection(a, b, z_overlap > 0) * z_overlap
    volumes_a, volumes_b = np.prod(a[:, 3:6], axis=1), np.prod(b[:, 3:6], axis=1)
    union = volumes_a[:, None] + volumes_b[None, :] - inter
    return np.divide(inter, union, out=np.zeros_like(inter), where=union > 0)


def iou_bev(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Exact bird's-eye IoU of the boxes' footprints (z ignored). a: (A, 7), b: (B, 7) -> (A, B)."""
    a, b = _as_boxes(a, "a"), _as_boxes(b, "b")
    inter = _pairwise_bev_intersection(a, b, np.ones((len(a), len(b)), dtype=bool))
    areas_a, areas_b = a[:, 3] * a[:, 4], b[:, 3] * b[:, 4]
    union = areas_a[:, None] + areas_b[None, :] - inter
    return np.divide(inter, union, out=np.zeros_like(inter), where=union > 0)


def bev_intersection_area(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Overlap area of the footprints of paired boxes. a, b: (M, 7) -> (M,) float64.

    Sutherland-Hodgman: a's rectangle, written in b's frame where b is the axis-aligned rectangle
    [-dx/2, dx/2] x [-dy/2, dy/2], is clipped by b's four sides, all pairs at once.
    """
    a, b = _as_boxes(a, "a"), _as_boxes(b, "b")
    if a.shape != b.shape:
        raise ValueError(f"paired boxes need equal counts, got {len(a)} and {len(b)}")
    cos_b, sin_b = np.cos(b[:, 6]), np.sin(b[:, 6])
    offset = a[:, :2] - b[:, :2]
    centre = np.stack([cos_b * offset[:, 0] + sin_b * offset[:, 1], cos_b * offset[:, 1] - sin_b * offset[:, 0]], -1)
    rel = a[:, 6] - b[:, 6]
    cos_r, sin_r = np.cos(rel), np.sin(rel)
    local = _UNIT_CORNERS[None, :4, :2] * a[:, None, 3:5]
    corners = np.stack(
        [cos_r[:, None] * local[..., 0] - sin_r[:, None] * local[..., 1],
         sin_r[:, None] * local[..., 0] + cos_r[:, None] * local[..., 1]],
        axis=-1,
    ) + centre[:, None]

    polygon = np.concatenate([corners, np.zeros((len(a), _MAX_CLIPPED - 4, 2))], axis=1)
    count = np.full(len(a), 4)
    half = b[:, 3:5] / 2
    for axis, sign in ((0, 1.0), (0, -1.0), (1, 1.0), (1, -1.0)):
        polygon, count = _clip_half_plane(polygon, count, half[:, None, axis] - sign * polygon[..., axis])
    return _polygon_area(polygon, count)


def _as_boxes(boxes: np.ndarray, name: str) -> np.ndarray:
    boxes = np.asarray(boxes, dtype=np.float64)
    if boxes.ndim != 2 or boxes.shape[1] != 7:
        raise ValueError(f"{name}: expected boxes of shape (N, 7), got {boxes.shape}")
    if not np.all(np.isfinite(boxes)):
        raise ValueError(f"{name}: boxes contain NaN or infinite values")
    if np.any(boxes[:, 3:6] < 0):
        raise ValueError(f"{name}: box sizes must be >= 0")
    return boxes


def _pairwise_bev_intersection(a: np.ndarray, b: np.ndarray, wanted: np.ndarray) -> np.ndarray:
    """Footprint overlap areas of all pairs (A, B) where `wanted`; the rest are 0."""
    # Footprints whose circumscribed circles do not meet cannot overlap: skip them before clipping.
    radius_a, radius_b = np.hypot(a[:, 3], a[:, 4]) / 2, np.hypot(b[:, 3], b[:, 4]) / 2
    distance = np.linalg.norm(a[:, None, :2] - b[None, :, :2], axis=-1)
    rows, cols = np.nonzero(wanted & (distance < radius_a[:, None] + radius_b[None, :]))
    area = np.zeros((len(a), len(b)))
    for start in range(0, len(rows), _PAIR_CHUNK):
        r, c = rows[start:start + _PAIR_CHUNK], cols[start:start + _PAIR_CHUNK]
        area[r, c] = bev_intersection_area(a[r], b[c])
    return area


def _clip_half_plane(polygon: np.ndarray, count: np.ndarray, distance: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One Sutherland-Hodgman pass over padded polygons.

    polygon: (M, K, 2), the first `count` (M,) vertices valid, in order; distance: (M, K) signed
    distance of each vertex to the clip line, >= 0 inside -> clipped (M, K, 2), new counts (M,).
    """
    k = polygon.shape[1]
    index = np.arange(k)
    valid = index < count[:, None]
    following = np.where(index + 1 < count[:, None], index + 1, 0)
    end = np.take_along_axis(polygon, following[..., None], axis=1)
    d_start, d_end = distance, np.take_along_axis(distance, following, axis=1)
    # Strict sign change: a vertex on the line is emitted once, as itself, not again as a crossing.
    crosses = valid & (((d_start > 0) & (d_end < 0)) | ((d_start < 0) & (d_end > 0)))
    t = np.divide(d_start, d_start - d_end, out=np.zeros_like(d_start), where=crosses)
    crossing = polygon + t[..., None] * (end - polygon)
    # Each edge start -> end emits its crossing, then its end vertex if that is inside.
    emitted = np.stack([crossing, end], axis=2).reshape(len(polygon), 2 * k, 2)
    keep = np.stack([crosses, valid & (d_end >= 0)], axis=2).reshape(len(polygon), 2 * k)
    order = np.argsort(~keep, axis=1, kind="stable")[:, :k]
    return np.take_along_axis(emitted, order[..., None], axis=1), np.minimum(keep.sum(axis=1), k)


def _polygon_area(polygon: np.ndarray, count: np.ndarray) -> np.ndarray:
    """Shoelace area of padded polygons. polygon: (M, K, 2), count: (M,) -> (M,)."""
    index = np.arange(polygon.shape[1])
    following = np.where(index + 1 < count[:, None], index + 1, 0)
    end = np.take_along_axis(polygon, following[..., None], axis=1)
    cross = polygon[..., 0] * end[..., 1] - polygon[..., 1] * end[..., 0]
    return np.abs(0.5 * np.sum(np.where(index < count[:, None], cross, 0.0), axis=1))
