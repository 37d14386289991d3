"""Semantic instance completion (paper Table 1): mesh IoU of placed object meshes in the scene."""

from __future__ import annotations

from typing import Callable

import numpy as np
import trimesh

from rfdnet.eval.ap import evaluate_instances
from rfdnet.eval.voxelize import solid_voxels, voxel_set_iou

COMPLETION_VOXEL_SIZE = 0.047  # metres; the voxel size of RfD-Net's completion evaluation


def mesh_iou(mesh_a: trimesh.Trimesh, mesh_b: trimesh.Trimesh, voxel_size: float = COMPLETION_VOXEL_SIZE) -> float:
    """Volumetric IoU of two meshes' solids voxelised on one grid in the scene frame (contract).

    Both meshes are trimesh meshes in the scene frame (metres); a voxel is occupied when its centre
    lies inside the solid. Returns a float in [0, 1]; 0 when the solids do not overlap.
    """
    return _solid_iou(mesh_a, mesh_b, lambda mesh: solid_voxels(mesh, voxel_size))


def _solid_iou(mesh_a: trimesh.Trimesh, mesh_b: trimesh.Trimesh, solid: Callable[[trimesh.Trimesh], np.ndarray]
               ) -> float:
    """mesh_iou with `solid` giving each mesh's voxel keys (solid_voxels, or a cache of it)."""
    if mesh_a.is_empty or mesh_b.is_empty:
        return 0.0
    (lo_a, hi_a), (lo_b, hi_b) = mesh_a.bounds, mesh_b.bounds
    if np.any(np.maximum(lo_a, lo_b) >= np.minimum(hi_a, hi_b)):
        return 0.0
    # One lattice anchored at the origin, so the result does not depend on argument order.
    return voxel_set_iou(solid(mesh_a), solid(mesh_b))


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
    voxels: dict[int, np.ndarray] = {}  # each mesh voxelised once, however many pairs it is in

    def solid(mesh: trimesh.Trimesh) -> np.ndarray:
        if id(mesh) not in voxels:
            voxels[id(mesh)] = solid_voxels(mesh, voxel_size)
        return voxels[id(mesh)]

    def overlap(scene: int, pred_idx: np.ndarray, gt_idx: np.ndarray) -> np.ndarray:
        pred_meshes, gt_meshes = predictions[scene]["meshes"], ground_truths[scene]["meshes"]
        return np.array([[_solid_iou(pred_meshes[p], gt_meshes[g], solid) for g in gt_idx] for p in pred_idx]
                        ).reshape(len(pred_idx), len(gt_idx))

    return evaluate_instances(
        [np.asarray(p["classes"], dtype=np.int64) for p in predictions],
        [np.asarray(p["scores"], dtype=np.float64) for p in predictions],
        [np.asarray(g["classes"], dtype=np.int64) for g in ground_truths],
        overlap,
        iou_thresholds,
        ap_mode,
    )
