"""Semantic instance completion (paper Table 1): mesh IoU of placed object meshes in the scene."""

from __future__ import annotations

import numpy as np
import trimesh

from rfdnet.eval.ap import evaluate_instances
from rfdnet.eval.voxelize import solid_occupancy, voxel_centers

COMPLETION_VOXEL_SIZE = 0.047  # metres; the voxel size of RfD-Net's completion evaluation


def mesh_iou(mesh_a: trimesh.Trimesh, mesh_b: trimesh.Trimesh, voxel_size: float = COMPLETION_VOXEL_SIZE) -> float:
    """Volumetric IoU of two meshes' solids voxelised on one grid in the scene frame (contract).

    Both meshes are trimesh meshes in the scene frame (metres); a voxel is occupied when its centre
    lies inside the solid. Returns a float in [0, 1]; 0 when the solids do not overlap.
    """
    if mesh_a.is_empty or mesh_b.is_empty:
        return 0.0
    (lo_a, hi_a), (lo_b, hi_b) = mesh_a.bounds, mesh_b.bounds
    if np.any(np.maximum(lo_a, lo_b) >= np.minimum(hi_a, hi_b)):
        return 0.0
    # Anchor the grid to multiples of the voxel size so the result does not depend on argument order.
    lo = np.floor(np.minimum(lo_a, lo_b) / voxel_size) * voxel_size
    hi = np.maximum(hi_a, hi_b)
    centers = voxel_centers(lo, hi, voxel_size)
    a, b = solid_occupancy(mesh_a, centers), solid_occupancy(mesh_b, centers)
    union = np.count_nonzero(a | b)
    return float(np.count_nonzero(a & b) / union) if union else 0.0


def evaluate_completion(
    predictions: list[dict],
    ground_truths: list[dict],
    iou_thresholds: tuple[float, ...] = (0.25, 0.5),
    ap_mode: str = "voc07",
    voxel_size: float = COMPLETION_VOXEL_SIZE,
) -> dict[float, dict]:
    """Semantic instance completion mAP: detections matched to ground truth by mesh IoU.

    predictions: per scene {"meshes": [trimesh in the scene frame], "classes": (P,), "scores": (P,)};
    ground_truths: per scene {"meshes": [...], "classes": (G,)}. Same matching and AP as detection
    (rfdnet.eval.ap): each prediction takes its best same-class ground-truth mesh by IoU.
    -> {threshold: {"mAP", "AP", "AR"}}.
    """
    def overlap(scene: int, pred_idx: np.ndarray, gt_idx: np.ndarray) -> np.ndarray:
        pred_meshes, gt_meshes = predictions[scene]["meshes"], ground_truths[scene]["meshes"]
        return np.array([[mesh_iou(pred_meshes[p], gt_meshes[g], voxel_size) for g in gt_idx] for p in pred_idx]).reshape(len(pred_idx), len(gt_idx))

    return evaluate_instances(
        [np.asarray(p["classes"], dtype=np.int64) for p in predictions],
        [np.asarray(p["scores"], dtype=np.float64) for p in predictions],
        [np.asarray(g["classes"], dtype=np.int64) for g in ground_truths],
        overlap,
        iou_thresholds,
        ap_mode,
    )
