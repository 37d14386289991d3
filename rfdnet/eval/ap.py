"""Average precision of instances matched to ground truth, by VoteNet's (PASCAL VOC) rules.

Detection mAP (box IoU) and semantic instance completion mAP (mesh IoU) differ only in how a
prediction overlaps a ground-truth object; both hand that overlap to `evaluate_instances`.
"""

from __future__ import annotations

from typing import Callable, Sequence

import numpy as np

from rfdnet.classes import CLASS_NAMES, NUM_CLASSES

AP_MODES = ("voc07", "area")
IOU_THRESHOLDS = (0.25, 0.5)  # the paper's tables: mAP at IoU 0.25 and 0.5

# overlap(scene, prediction_indices (D,), ground_truth_indices (G,)) -> (D, G) overlaps in [0, 1]
Overlap = Callable[[int, np.ndarray, np.ndarray], np.ndarray]


def evaluate_instances(
    pred_classes: Sequence[np.ndarray],
    pred_scores: Sequence[np.ndarray],
    gt_classes: Sequence[np.ndarray],
    overlap: Overlap,
    iou_thresholds: Sequence[float] = (0.25, 0.5),
    ap_mode: str = "voc07",
) -> dict[float, dict]:
    """Per-class AP and recall, and their mean, at each overlap threshold.

    Per scene s: pred_classes[s] (P_s,) and pred_scores[s] (P_s,), gt_classes[s] (G_s,); `overlap`
    is asked once per scene and class, for that class's predictions against its ground truth.
    -> {threshold: {"mAP": float, "AP": {class_name: float}, "AR": {class_name: float}}}. A class
    without ground truth in any scene is left out; one with ground truth and no predictions scores 0.
    """
    if len(pred_classes) != len(gt_classes) or len(pred_scores) != len(gt_classes):
        raise ValueError(
            f"need one prediction and one ground-truth entry per scene, got {len(pred_classes)} "
            f"predictions, {len(pred_scores)} score arrays and {len(gt_classes)} ground truths"
        )
    if ap_mode not in AP_MODES:
        raise ValueError(f"unknown ap_mode {ap_mode!r}; expected one of {', '.join(AP_MODES)}")
    thresholds = [float(t) for t in iou_thresholds]
    if not thresholds or any(not 0.0 <= t < 1.0 for t in thresholds):
        raise ValueError(f"IoU thresholds must be in [0, 1), got {list(iou_thresholds)}")
    pred_classes, gt_classes = [np.asarray(c) for c in pred_classes], [np.asarray(c) for c in gt_classes]
    pred_scores = [np.asarray(s, dtype=np.float64) for s in pred_scores]
    for s, (classes, scores) in enumerate(zip(pred_classes, pred_scores)):
        if classes.shape != scores.shape:
            raise ValueError(f"scene {s}: predicted classes {classes.shape} and scores {scores.shape} differ")
    for name, per_scene in (("predicted", pred_classes), ("ground-truth", gt_classes)):
        for s, ids in enumerate(per_scene):
            if np.any((ids < 0) | (ids >= NUM_CLASSES)):
                raise ValueError(f"scene {s}: {name} class ids must be in [0, {NUM_CLASSES})")

    results = {t: {"AP": {}, "AR": {}} for t in thresholds}
    for c, name in enumerate(CLASS_NAMES):
        scores, overlaps, num_gt = [], [], 0
        for s in range(len(gt_classes)):
            preds, gts = np.flatnonzero(pred_classes[s] == c), np.flatnonzero(gt_classes[s] == c)
            num_gt += len(gts)
            scores.append(pred_scores[s][preds])
            overlaps.append(
                np.asarray(overlap(s, preds, gts), dtype=np.float64)
                if len(preds) and len(gts)
                else np.zeros((len(preds), len(gts)))
            )
        if num_gt == 0:
            continue
        for t in thresholds:
            ranked_scores, tp = match_detections(scores, overlaps, t)
            results[t]["AP"][name] = average_precision(ranked_scores, tp, num_gt, ap_mode)
            results[t]["AR"][name] = float(tp.sum() / num_gt)
    if not results[thresholds[0]]["AP"]:
        raise ValueError("no ground-truth objects in any scene: nothing to evaluate")
    for result in results.values():
        result["mAP"] = float(np.mean(list(result["AP"].values())))
    return {t: {"mAP": r["mAP"], "AP": r["AP"], "AR": r["AR"]} for t, r in results.items()}


def match_detections(
    scores: Sequence[np.ndarray], overlaps: Sequence[np.ndarray], threshold: float
) -> tuple[np.ndarray, np.ndarray]:
    """Greedy matching of one class's detections against its ground truth, over many scenes.

    scores: per scene (D_s,); overlaps: per scene (D_s, G_s) -> scores (D,) of all scenes by
    descending score, tp (D,) bool in the same order. Ties are broken as the reference's eval_det
    breaks them, by numpy's default (unstable) argsort of the negated scores of the scenes
    concatenated in order; which of two tied rows goes first then depends on numpy's sort and on the
    order the rows come in (the reference's: proposal order).
    Each detection takes its highest-overlap ground truth in its own scene and is a true positive
    when that overlap exceeds `threshold` and no higher-ranked detection took it already; a
    detection whose best ground truth is taken is a false positive even if another one is free.
    """
    if len(scores) != len(overlaps):
        raise ValueError(f"{len(scores)} score arrays for {len(overlaps)} overlap matrices")
    best_gt, best_overlap, first_gt = [], [], 0
    for s, (score, overlap) in enumerate(zip(scores, overlaps)):
        if overlap.shape[0] != len(score):
            raise ValueError(f"scene {s}: {len(score)} scores for {overlap.shape[0]} overlap rows")
        if overlap.shape[1]:
            best_gt.append(first_gt + np.argmax(overlap, axis=1))
            best_overlap.append(np.max(overlap, axis=1))
        else:
            best_gt.append(np.full(len(score), -1))
            best_overlap.append(np.full(len(score), -np.inf))
        first_gt += overlap.shape[1]
    if not scores:
        return np.zeros(0), np.zeros(0, dtype=bool)
    all_scores = np.concatenate([np.asarray(s, dtype=np.float64) for s in scores])
    order = np.argsort(-all_scores)  # not kind="stable": the reference's tie order, for its exact AP
    best_gt = np.concatenate(best_gt).astype(np.int64)[order]
    best_overlap = np.concatenate(best_overlap)[order]

    # A ground truth is taken only by detections whose best match it is, so the true positive for
    # it is the first such detection above the threshold; the later ones are duplicates.
    candidates = np.flatnonzero(best_overlap > threshold)
    _, first = np.unique(best_gt[candidates], return_index=True)
    tp = np.zeros(len(order), dtype=bool)
    tp[candidates[first]] = True
    return all_scores[order], tp


def precision_recall(scores: np.ndarray, tp: np.ndarray, num_gt: int) -> tuple[np.ndarray, np.ndarray]:
    """Precision and recall after each detection, by descending score.

    scores: (D,), tp: (D,) bool, num_gt > 0 -> precision (D,), recall (D,).
    """
    if num_gt <= 0:
        raise ValueError(f"precision and recall need at least one ground-truth object, got {num_gt}")
    scores, tp = np.asarray(scores, dtype=np.float64), np.asarray(tp, dtype=bool)
    if scores.shape != tp.shape or scores.ndim != 1:
        raise ValueError(f"scores {scores.shape} and tp {tp.shape} must be equal-length vectors")
    hits = np.cumsum(tp[np.argsort(-scores, kind="stable")])
    return hits / np.arange(1, len(hits) + 1), hits / num_gt


def average_precision(scores: np.ndarray, tp: np.ndarray, num_gt: int, mode: str = "voc07") -> float:
    """AP of a ranked list. scores: (D,), tp: (D,) bool, num_gt > 0 -> float in [0, 1].

    "voc07": mean over the 11 recall levels r of `np.arange(0, 1.1, 0.1)` of the best precision at
    recall >= r (PASCAL VOC 2007 11-point; RfD-Net's tables). The levels are the floating-point
    ones of the PASCAL devkit and VoteNet's eval_det, as the reference takes them, so a recall of
    exactly 3/10, 6/10 or 7/10 falls short of its level (0.30000000000000004, ...), and a class's AP
    is the reference's to rounding. (Its mAP also averages classes predicted but absent from the
    ground truth, at AP 0; evaluate_instances leaves them out.) "area": area under the monotone precision envelope (VOC 2010+,
    VoteNet and mmdetection3d).
    """
    if mode not in AP_MODES:
        raise ValueError(f"unknown ap_mode {mode!r}; expected one of {', '.join(AP_MODES)}")
    precision, recall = precision_recall(scores, tp, num_gt)
    if mode == "voc07":
        levels = np.arange(0.0, 1.1, 0.1)
        reached = recall[None, :] >= levels[:, None]
        return float(np.mean(np.max(np.where(reached, precision[None, :], 0.0), axis=1, initial=0.0)))
    envelope = np.maximum.accumulate(np.concatenate([precision, [0.0]])[::-1])[::-1]
    steps = np.diff(np.concatenate([[0.0], recall]))
    return float(np.sum(steps * envelope[:-1]))
