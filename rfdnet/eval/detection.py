"""3D detection mAP on exact oriented-box IoU (contract entry point)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Sequence

import numpy as np

from rfdnet.eval.ap import evaluate_instances
from rfdnet.geometry.boxes import iou_3d


def evaluate_detections(
    predictions: Sequence[Any],
    ground_truths: Sequence[Any],
    iou_thresholds: Sequence[float] = (0.25, 0.5),
    ap_mode: str = "voc07",
) -> dict[float, dict]:
    """Per-class AP and recall, and mAP, of detections over many scenes, VoteNet's matching rules.

    predictions: one per scene, a dict {"boxes": (P, 7), "classes": (P,), "scores": (P,)} or an
    object with those attributes (rfdnet.detections.Detections); ground_truths: one per scene, the
    same with {"boxes": (G, 7), "classes": (G,)} (or rfdnet.eval.matching.GroundTruth); ap_mode "voc07"
    (11-point, RfD-Net's tables) or "area" (VoteNet, mmdetection3d).
    -> {threshold: {"mAP": float, "AP": {class_name: float}, "AR": {class_name: float}}}, values in
    [0, 1]; classes without ground truth in any scene are left out. Bad input raises ValueError.
    """
    if len(predictions) != len(ground_truths):
        raise ValueError(f"{len(predictions)} prediction scenes for {len(ground_truths)} ground-truth scenes")
    preds = [_scene_arrays(p, ("boxes", "classes", "scores"), f"predictions[{s}]") for s, p in enumerate(predictions)]
    gts = [_scene_arrays(g, ("boxes", "classes"), f"ground_truths[{s}]") for s, g in enumerate(ground_truths)]

    def box_iou(scene: int, pred_indices: np.ndarray, gt_indices: np.ndarray) -> np.ndarray:
        return iou_3d(preds[scene]["boxes"][pred_indices], gts[scene]["boxes"][gt_indices])

    return evaluate_instances(
        [p["classes"] for p in preds], [p["scores"] for p in preds], [g["classes"] for g in gts],
        box_iou, iou_thresholds, ap_mode,
    )


def scene_field(scene: Any, key: str) -> Any:
    """Field `key` of one scene's predictions or ground truth: a dict's item or an object's attribute."""
    return scene[key] if isinstance(scene, Mapping) else getattr(scene, key)


def _scene_arrays(scene: Any, keys: tuple[str, ...], where: str) -> dict[str, np.ndarray]:
    """The arrays of one scene's dict or object, shapes checked: boxes (N, 7), the others (N,)."""
    has = (lambda k: k in scene) if isinstance(scene, Mapping) else (lambda k: hasattr(scene, k))
    missing = [k for k in keys if not has(k)]
    if missing:
        raise ValueError(f"{where}: missing {', '.join(repr(k) for k in missing)}")
    boxes = np.asarray(scene_field(scene, "boxes"), dtype=np.float64)
    if boxes.ndim != 2 or boxes.shape[1] != 7:
        raise ValueError(f"{where}: boxes must have shape (N, 7), got {boxes.shape}")
    arrays = {"boxes": boxes}
    for key in keys[1:]:
        values = np.asarray(scene_field(scene, key))
        if values.shape != (len(boxes),):
            raise ValueError(f"{where}: {key} must have shape ({len(boxes)},), got {values.shape}")
        if key == "classes" and not (np.issubdtype(values.dtype, np.integer) or len(values) == 0):
            raise ValueError(f"{where}: classes must be integer class ids, got {values.dtype}")
        arrays[key] = values.astype(np.int64 if key == "classes" else np.float64)
    return arrays
