"""Greedy 3D non-maximum suppression on exact oriented-box IoU, and VoteNet's per-class proposals."""

from __future__ import annotations

import numpy as np

from rfdnet.geometry.boxes import iou_3d


def nms_3d(
    boxes: np.ndarray,
    scores: np.ndarray,
    iou_threshold: float = 0.25,
    classes: np.ndarray | None = None,
) -> np.ndarray:
    """Greedy NMS: keep the best box, drop every box whose IoU with it exceeds the threshold, repeat.

    boxes: (P, 7), scores: (P,), classes: (P,) int or None -> kept indices (K,) int64, by descending
    score (ties in index order). With `classes`, boxes of different classes never suppress each other.
    """
    boxes = _boxes(boxes)
    scores = _vector(scores, len(boxes), "scores", np.float64)
    if classes is None:
        return _greedy_nms(boxes, scores, iou_threshold)
    classes = _vector(classes, len(boxes), "classes", np.int64)
    kept = [
        members[_greedy_nms(boxes[members], scores[members], iou_threshold)]
        for members in (np.flatnonzero(classes == c) for c in np.unique(classes))
    ]
    kept = np.sort(np.concatenate(kept)) if kept else np.zeros(0, dtype=np.int64)
    return kept[_descending(scores[kept])]


def per_class_proposals(
    boxes: np.ndarray,
    objectness: np.ndarray,
    class_probs: np.ndarray,
    iou_threshold: float = 0.25,
    min_objectness: float = 0.05,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Detections as the VoteNet / RfD-Net evaluation makes them (`cls_nms` + `per_class_proposal`).

    Proposals with objectness <= `min_objectness` (the reference `conf_thresh`) are dropped; the rest
    go through NMS that is class-aware on each proposal's most likely class, ranked by objectness;
    every survivor is then output once per class, scored objectness * class probability.
    boxes: (P, 7), objectness: (P,), class_probs: (P, C) -> boxes (K*C, 7), classes (K*C,) int64,
    scores (K*C,), by descending score.
    """
    boxes, out_classes, out_scores, _ = per_class_proposals_with_sources(
        boxes, objectness, class_probs, iou_threshold, min_objectness
    )
    return boxes, out_classes, out_scores


def per_class_proposals_with_sources(
    boxes: np.ndarray,
    objectness: np.ndarray,
    class_probs: np.ndarray,
    iou_threshold: float = 0.25,
    min_objectness: float = 0.05,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """per_class_proposals, plus the proposal each output row came from: sources (K*C,) int64.

    The shape branch needs the source: one mesh per surviving proposal serves all its class rows.
    """
    boxes = _boxes(boxes)
    objectness = _vector(objectness, len(boxes), "objectness", np.float64)
    class_probs = np.asarray(class_probs, dtype=np.float64)
    if class_probs.ndim != 2 or len(class_probs) != len(boxes):
        raise ValueError(f"class_probs: expected shape ({len(boxes)}, C), got {class_probs.shape}")
    confident = np.flatnonzero(objectness > min_objectness)
    kept = confident[
        nms_3d(boxes[confident], objectness[confident], iou_threshold, np.argmax(class_probs[confident], axis=1))
    ]
    num_classes = class_probs.shape[1]
    sources = np.repeat(kept, num_classes).astype(np.int64)
    out_classes = np.tile(np.arange(num_classes), len(kept))
    out_scores = (objectness[kept, None] * class_probs[kept]).reshape(-1)
    order = _descending(out_scores)
    return boxes[sources[order]], out_classes[order], out_scores[order], sources[order]


def _greedy_nms(boxes: np.ndarray, scores: np.ndarray, iou_threshold: float) -> np.ndarray:
    order = _descending(scores)
    overlaps = iou_3d(boxes[order], boxes[order])
    suppressed = np.zeros(len(order), dtype=bool)
    keep = []
    for i in range(len(order)):
        if not suppressed[i]:
            keep.append(i)
            suppressed |= overlaps[i] > iou_threshold
    return order[np.asarray(keep, dtype=np.int64)]


def _descending(scores: np.ndarray) -> np.ndarray:
    """Indices by descending score; a stable sort keeps ties in index order."""
    return np.argsort(-scores, kind="stable")


def _boxes(boxes: np.ndarray) -> np.ndarray:
    boxes = np.asarray(boxes, dtype=np.float64)
    if boxes.ndim != 2 or boxes.shape[1] != 7:
        raise ValueError(f"boxes: expected shape (P, 7), got {boxes.shape}")
    return boxes


def _vector(values: np.ndarray, length: int, name: str, dtype: type) -> np.ndarray:
    values = np.asarray(values)
    if values.shape != (length,):
        raise ValueError(f"{name}: expected shape ({length},), got {values.shape}")
    return values.astype(dtype, copy=False)
