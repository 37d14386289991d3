"""Single-object reconstruction metrics (paper Table 3), in the object's canonical frame.

- voxel IoU of the predicted and ground-truth solids on grids of 16^3, 32^3 and 64^3 over the unit
  box [-0.5, 0.5]^3 (surface cells and cells with their centre inside, as binvox voxelises);
- occupancy IoU on the stored occupancy samples of the ground-truth shape;
- Chamfer-L1 and F-score between surface samples, measured in the object's own metric frame
  (canonical points scaled by the box size) and expressed relative to the box diagonal, so that
  large and small objects count alike; F-score thresholds are 1% and 2% of the diagonal.
"""

from __future__ import annotations

import os

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from rfdnet.classes import CLASS_NAMES
from rfdnet.data.scene import load_shape, load_shape_mesh
from rfdnet.data.shape_sampling import surface_points
from rfdnet.eval.voxelize import solid_occupancy, solid_voxels, voxel_set_iou

VOXEL_RESOLUTIONS = (16, 32, 64)
FSCORE_THRESHOLDS = (0.01, 0.02)  # fractions of the box diagonal
SURFACE_SAMPLES = 30_000  # per mesh, for Chamfer and F-score of reconstruction_row
RECONSTRUCTION_KEYS = ("iou_16", "iou_32", "iou_64", "chamfer_l1", "fscore", "fscore@0.01", "fscore@0.02",
                       "occupancy_iou")
PER_CLASS_KEYS = ("iou_32", "chamfer_l1", "fscore")
FSCORE_RULE = "fscore = F-score at 1% of the GT box diagonal (fscore@0.02: at 2%)"


def voxel_iou(pred: trimesh.Trimesh, gt: trimesh.Trimesh, resolution: int) -> float:
    """IoU of two canonical-frame solids voxelised at `resolution`^3 cells over [-0.5, 0.5]^3
    (rfdnet.eval.voxelize.solid_voxels: surface cells and cells with their centre inside)."""
    return voxel_set_iou(solid_voxels(pred, 1.0 / resolution), solid_voxels(gt, 1.0 / resolution))


def occupancy_iou(pred_occupancy: np.ndarray, gt_occupancy: np.ndarray) -> float:
    """IoU of two boolean occupancy vectors over the same query points. (M,), (M,) -> float."""
    pred, gt = np.asarray(pred_occupancy, bool), np.asarray(gt_occupancy, bool)
    union = np.count_nonzero(pred | gt)
    return float(np.count_nonzero(pred & gt) / union) if union else 1.0


def chamfer_and_fscore(
    pred_surface: np.ndarray, gt_surface: np.ndarray, size: np.ndarray
) -> tuple[float, dict[float, float]]:
    """Chamfer-L1 and F-scores of two canonical surface samplings of one object.

    pred_surface: (P, 3), gt_surface: (G, 3) canonical; size: (3,) box lengths in metres.
    Returns (chamfer / diagonal, {threshold_fraction: F-score}).
    """
    size = np.asarray(size, dtype=np.float64)
    diagonal = float(np.linalg.norm(size))
    if len(pred_surface) == 0:
        return 1.0, {t: 0.0 for t in FSCORE_THRESHOLDS}
    pred, gt = pred_surface * size / diagonal, gt_surface * size / diagonal
    to_gt, _ = cKDTree(gt).query(pred)
    to_pred, _ = cKDTree(pred).query(gt)
    chamfer = 0.5 * (to_gt.mean() + to_pred.mean())
    fscores = {}
    for t in FSCORE_THRESHOLDS:
        precision, recall = np.mean(to_gt < t), np.mean(to_pred < t)
        fscores[t] = float(2 * precision * recall / (precision + recall)) if precision + recall > 0 else 0.0
    return float(chamfer), fscores


def reconstruction_metrics(
    pred: trimesh.Trimesh,
    gt: trimesh.Trimesh,
    size: np.ndarray,
    gt_surface: np.ndarray,
    rng: np.random.Generator,
    num_surface: int = 10_000,
) -> dict[str, float]:
    """All Table-3 metrics of one object; meshes in the canonical frame, size (3,) metres."""
    metrics = {f"iou_{r}": voxel_iou(pred, gt, r) for r in VOXEL_RESOLUTIONS}
    pred_surface = surface_points(pred, num_surface, rng) if not pred.is_empty else np.zeros((0, 3))
    chamfer, fscores = chamfer_and_fscore(pred_surface, gt_surface, size)
    metrics["chamfer_l1"] = chamfer
    for t, f in fscores.items():
        metrics[f"fscore@{t:g}"] = f
    return metrics


def reconstruction_row(data_root: str | os.PathLike, canonical: trimesh.Trimesh, gt_box: np.ndarray, shape_id: str,
                       rng: np.random.Generator) -> dict[str, float]:
    """Table-3 metrics of one matched object: its mesh in its box's canonical frame against the GT
    shape `shape_id` of `data_root` (GT box (7,) for the diagonal) -> RECONSTRUCTION_KEYS."""
    gt_mesh = load_shape_mesh(data_root, shape_id)
    # Both surfaces sampled densely from their meshes: the 4096 stored surface points are too
    # sparse for a 1%-of-diagonal F-score (a perfect mesh scored 0.80 against them).
    gt_surface = surface_points(gt_mesh, SURFACE_SAMPLES, rng)
    metrics = reconstruction_metrics(canonical, gt_mesh, gt_box[3:6], gt_surface, rng, SURFACE_SAMPLES)
    metrics["fscore"] = metrics["fscore@0.01"]
    samples = load_shape(data_root, shape_id)
    metrics["occupancy_iou"] = occupancy_iou(solid_occupancy(canonical, samples.points), samples.occupancies)
    return metrics


def reconstruction_summary(rows: list[tuple[int, dict[str, float]]]) -> tuple[dict, dict]:
    """Table-3 metrics averaged over the matched GT objects' rows (class id, reconstruction_row).

    -> (metrics, per class {name: {"objects", "iou_32", "chamfer_l1", "fscore"}} over the classes
    with matched objects); metrics null when none matched.
    """
    if not rows:
        return {key: None for key in RECONSTRUCTION_KEYS}, {}
    per_class = {}
    for class_id in sorted({c for c, _ in rows}):
        of_class = [m for c, m in rows if c == class_id]
        per_class[CLASS_NAMES[class_id]] = {"objects": len(of_class), **{
            key: float(np.mean([m[key] for m in of_class])) for key in PER_CLASS_KEYS}}
    return {key: float(np.mean([m[key] for _, m in rows])) for key in RECONSTRUCTION_KEYS}, per_class
