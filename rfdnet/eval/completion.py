"""Semantic instance completion (paper Table 1): mesh IoU of placed object meshes in the scene."""

from __future__ import annotations

from typing import Any, Callable

import numpy as np
import trimesh

from rfdnet.eval.ap import evaluate_instances
from rfdnet.eval.detection import scene_field
from rfdnet.eval.voxelize import solid_voxels, voxel_set_iou

COMPLETION_VOXEL_SIZE = 0.047  # metres; the voxel size of the paper's completion evaluation (§4)
# The reference code's instead: each scene's z-extent over this (ISCNet.generate), about 4.7 cm for a
# ScanNet room of 2.2 m.
SCENE_VOXEL_DIVISOR = 46


def scene_voxel_size(points: np.ndarray) -> float:
    """The reference's completion voxel: the z-extent of the points fed to the network /
    SCENE_VOXEL_DIVISOR, metres. points: (N, >=3), N >= 1."""
    z = np.asarray(points)[:, 2]
    return float(z.max() - z.min()) / SCENE_VOXEL_DIVISOR


def mesh_iou(mesh_a: trimesh.Trimesh, mesh_b: trimesh.Trimesh, voxel_size: float = COMPLETION_VOXEL_SIZE) -> float:
    """Volumetric IoU of two meshes' solids voxelised on one grid in the scene frame (contract).

    Both meshes are trimesh meshes in the scene frame (metres); a voxel is occupied when its centre
    lies inside the solid or the surface passes through it (`solid_voxels`). Returns a float in
    [0, 1]; 0 when the solids do not overlap.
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


def completion_overlaps(prediction: Any, ground_truth: Any, voxel_size: float = COMPLETION_VOXEL_SIZE
                        ) -> np.ndarray:
    """Mesh IoU of each prediction of one scene with each same-class ground-truth mesh.

    prediction: {"meshes": [trimesh in the scene frame] (P,), "classes": (P,)}, or Detections;
    ground_truth: the same with (G,), or a GroundTruth. -> (P, G) float64, 0 across classes (never compared). Each mesh is voxelised
    once, however many pairs it is in: the rows of one proposal's per-class detections share a mesh.
    """
    pred_classes = np.asarray(scene_field(prediction, "classes"))
    gt_classes = np.asarray(scene_field(ground_truth, "classes"))
    pred_meshes, gt_meshes = scene_field(prediction, "meshes"), scene_field(ground_truth, "meshes")
    overlaps = np.zeros((len(pred_classes), len(gt_classes)))
    voxels: dict[int, np.ndarray] = {}

    def solid(mesh: trimesh.Trimesh) -> np.ndarray:
        if id(mesh) not in voxels:
            voxels[id(mesh)] = solid_voxels(mesh, voxel_size)
        return voxels[id(mesh)]

    for p, g in zip(*np.nonzero(pred_classes[:, None] == gt_classes[None, :])):
        overlaps[p, g] = _solid_iou(pred_meshes[p], gt_meshes[g], solid)
    return overlaps


def completion_ap(pred_classes: list[np.ndarray], pred_scores: list[np.ndarray], gt_classes: list[np.ndarray],
                  overlaps: list[np.ndarray], iou_thresholds: tuple[float, ...] = (0.25, 0.5), ap_mode: str = "voc07"
                  ) -> dict[float, dict]:
    """Completion mAP from each scene's completion_overlaps, so that a split's meshes need not be
    held until all its scenes are ranked. Per scene: (P,), (P,), (G,), (P, G). -> as evaluate_completion."""
    return evaluate_instances(
        [np.asarray(c, dtype=np.int64) for c in pred_classes],
        [np.asarray(s, dtype=np.float64) for s in pred_scores],
        [np.asarray(c, dtype=np.int64) for c in gt_classes],
        lambda scene, pred_idx, gt_idx: overlaps[scene][np.ix_(pred_idx, gt_idx)],
        iou_thresholds,
        ap_mode,
    )


def evaluate_completion(
    predictions: list[Any],
    ground_truths: list[Any],
    iou_thresholds: tuple[float, ...] = (0.25, 0.5),
    ap_mode: str = "voc07",
    voxel_size: float = COMPLETION_VOXEL_SIZE,
) -> dict[float, dict]:
    """Semantic instance completion mAP: detections matched to ground truth by mesh IoU.

    predictions: per scene {"meshes": [trimesh in the scene frame], "classes": (P,), "scores": (P,)}
    or Detections; ground_truths: per scene {"meshes": [...], "classes": (G,)} or a GroundTruth. Same matching and AP as detection
    (rfdnet.eval.ap): each prediction takes its best same-class ground-truth mesh by IoU.
    -> {threshold: {"mAP", "AP", "AR"}}.
    """
    return completion_ap(
        [scene_field(p, "classes") for p in predictions], [scene_field(p, "scores") for p in predictions],
        [scene_field(g, "classes") for g in ground_truths],
        [completion_overlaps(p, g, voxel_size) for p, g in zip(predictions, ground_truths)],
        iou_thresholds, ap_mode,
    )
