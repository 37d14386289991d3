"""A placed mesh fitted to the scan points it was reconstructed from (not part of RfD-Net).

The paper places each canonical mesh by its box. At the 4.7 cm voxels of completion AP a box a few
centimetres off costs a table or a chair most of its overlap with the ground truth
(docs/experiments.md). The mesh knows where its surfaces are, and the scan points the denoiser
calls the object's should lie on them. `fit_box` moves the box so that they do: trimmed ICP in the
box's own frame, over the heading, the centre and a per-axis scale drawn towards 1 (a partial scan
sees one side, where a shift and a growth look alike). The canonical mesh does not change, only
where it goes.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from rfdnet.geometry.transforms import rotz, wrap_angle

MIN_MATCHES = 10  # fewer matched points than this: the box is kept as it is
SCALE_RANGE = (0.8, 1.25)  # the most the fit may shrink or grow the box along an axis


def _rot2(angle: float) -> np.ndarray:
    """The floor-plane block of rotz."""
    return rotz(angle)[:2, :2]


def fit_box(vertices: np.ndarray, box: np.ndarray, points: np.ndarray, iterations: int = 15,
            trim: tuple[float, float] = (0.08, 0.03), scale_prior: float = 0.3, max_shift: float = 0.2,
            max_turn: float = 0.2) -> np.ndarray:
    """The box that places a canonical mesh onto the points.

    vertices: (V, 3) of the mesh in the canonical unit frame; box: (7,) where it is placed now;
    points: (M, 3) scene-frame points of the object -> the fitted box (7,), same dtype.

    Each iteration matches every point to its nearest vertex of the placed mesh, keeps the pairs closer than
    a distance that shrinks linearly from trim[0] to trim[1] metres, and solves in closed form for
    the heading change and the centre (2D Procrustes in the floor plane, the mean offset in z),
    then for the scale along each box axis, least squares with a ridge of `scale_prior` times the
    data term towards 1 (0: free). It stops early when fewer than MIN_MATCHES points match. The
    input box comes back when that happens at the first iteration, or when the fit would move the
    centre more than max_shift metres or turn the box more than max_turn radians: such a fit has
    found another surface, not this one's.
    """
    box = np.asarray(box)
    if len(points) < MIN_MATCHES or len(vertices) < MIN_MATCHES:
        return box
    size = box[3:6].astype(np.float64)
    rest = np.asarray(vertices, dtype=np.float64) * size  # the mesh in the box's frame, unscaled
    rot = rotz(float(box[6]))
    local = (np.asarray(points, dtype=np.float64) - box[:3]) @ rot  # R^T (p - c), row-wise
    turn, shift, scale = 0.0, np.zeros(3), np.ones(3)
    tree = cKDTree(rest)  # built once: the points are moved into the mesh's rest frame instead
    matched = False
    for tau in np.linspace(trim[0], trim[1], max(iterations, 1)):
        # Nearest vertices found in the rest frame (the scale stays within SCALE_RANGE, so they are
        # nearly those of the placed mesh), distances measured in metres on the placed one.
        back = local - shift
        back[:, :2] = back[:, :2] @ _rot2(turn)
        _, index = tree.query(back / scale)
        placed = rest[index] * scale
        placed[:, :2] = placed[:, :2] @ _rot2(turn).T
        keep = np.linalg.norm(placed + shift - local, axis=1) < tau
        if keep.sum() < MIN_MATCHES:
            break
        matched = True
        target, source = local[keep], rest[index[keep]]
        scaled = source * scale
        # Heading and centre for the current scale.
        source_mean, target_mean = scaled.mean(0), target.mean(0)
        a, b = scaled[:, :2] - source_mean[:2], target[:, :2] - target_mean[:2]
        turn = float(np.arctan2((a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]).sum(), (a * b).sum()))
        shift = target_mean.copy()
        shift[:2] -= _rot2(turn) @ source_mean[:2]
        shift[2] -= source_mean[2]
        if abs(turn) > max_turn or np.linalg.norm(shift) > max_shift:
            return box
        # Scale per axis for that heading and centre: argmin sum (s x - y)^2 + prior sum x^2 (s - 1)^2.
        unturned = target - shift
        unturned[:, :2] = unturned[:, :2] @ _rot2(turn)
        energy = (source * source).sum(0)
        scale = np.clip(((source * unturned).sum(0) + scale_prior * energy) / ((1 + scale_prior) * energy + 1e-12),
                        *SCALE_RANGE)
    if not matched:
        return box
    fitted = box.astype(np.float64).copy()
    fitted[:3] = box[:3] + rot @ shift
    fitted[3:6] = size * scale
    fitted[6] = wrap_angle(box[6] + turn)
    return fitted.astype(box.dtype)
