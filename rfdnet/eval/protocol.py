"""The evaluation protocol of `rfdnet evaluate`: the paper's three tables for a network on a split.

- detection (Table 2 style): VoteNet's evaluation detections (every proposal surviving 3D NMS once
  per class, scored objectness x class probability, boxes after the box refiner) against the GT
  boxes, mAP at box IoU 0.25 / 0.5;
- completion (Table 1): the same detections scoring >= MESH_SCORE_FLOOR with their meshes, ranked by
  the pipeline's scores (times the mesh agreement when the inference settings re-score), mAP at
  mesh IoU 0.25 / 0.5, meshes voxelised at 4.7 cm (protocol "paper", its text) or at the z-extent / 46
  of the points fed to the network (protocol "reference", its code's ISCNet.generate); the IoU of two
  voxelised meshes is ours either way (GT meshes: shapes/<id>.ply placed by the GT boxes);
- reconstruction (Table 3): each matched GT object (rfdnet.eval.matching) compared in its canonical
  frame with the detection's mesh (voxel IoU at 16/32/64^3, Chamfer-L1 and F-scores relative to the
  GT box diagonal, `fscore` = F-score at 1%, `occupancy_iou` on the GT shape's occupancy samples),
  averaged over matched objects; null when none matched.

Points per scene: the config's num_points, drawn with the scene's index as seed.
"""

from __future__ import annotations

import dataclasses
import gc
import os
import time
from dataclasses import dataclass

import numpy as np
import torch
from tqdm import tqdm

from rfdnet.classes import CLASS_NAMES
from rfdnet.config import InferenceConfig
from rfdnet.data.dataset import prepare_points
from rfdnet.data.scene import Scene, load_scene, read_split, scene_path
from rfdnet.detections import Detections
from rfdnet.errors import InputError
from rfdnet.eval.ap import IOU_THRESHOLDS
from rfdnet.eval.completion import (COMPLETION_VOXEL_SIZE, SCENE_VOXEL_DIVISOR, completion_ap, completion_overlaps,
                                    scene_voxel_size)
from rfdnet.eval.detection import evaluate_detections
from rfdnet.eval.matching import RECONSTRUCTION_RULE, GroundTruth, matched_reconstructions
from rfdnet.eval.reconstruction import FSCORE_RULE, reconstruction_row, reconstruction_summary
from rfdnet.eval.report import map_section
from rfdnet.model.rfdnet import RfDNet
from rfdnet.pipeline import detect, reconstruct, refine_boxes
from rfdnet.weights import DEFAULT_WEIGHTS

# Completion and reconstruction mesh the detections scoring at least this: the ranking below it only
# extends the precision-recall tail, and meshing every per-class proposal costs minutes per scene.
# Detection AP ranks every detection (threshold 0), as VoteNet's evaluation does.
MESH_SCORE_FLOOR = 0.05


@dataclass
class ScenePrediction:
    """The evaluation's view of one scene's prediction.

    detections: every detection (per-class rows after 3D NMS, threshold 0, no meshes), boxes after
    the box refiner; meshed: the rows scoring >= MESH_SCORE_FLOOR through the whole pipeline (meshes,
    boxes after the mesh fit and the floor snap); detector_boxes: (D, 7) the detections' boxes as
    the detector gave them, before the refiner; reference_voxel_size: the z-extent / 46 of the points
    fed to the network, metres (the reference protocol's completion voxel).
    """

    detections: Detections
    meshed: Detections
    detector_boxes: np.ndarray
    reference_voxel_size: float


# The test-time steps that move boxes, in order: detection mAP is read after each (detection_by_step).
# The reference scores boxes after its mesh fit, the last one.
BOX_STEPS = ("detector", "box refiner", "mesh fit and floor snap")
# Evaluation protocols: completion voxels of the paper's text, or of the reference code.
PROTOCOLS = ("paper", "reference")


@dataclass
class SceneScores:
    """What the metrics take from one evaluated scene, so that its meshes can go: the evaluation
    holds no more than one scene's meshes, whatever the size of the split.

    detections: every detection (boxes, classes, scores; no meshes); truth: the GT boxes and classes
    (no meshes); meshed_classes, meshed_scores (P,) the detections with meshes; completion_overlaps
    (P, G) their mesh IoU with the ground truth; reconstruction: (class id, Table-3 metrics) of each
    matched GT object; seconds: the network's time on the scene, meshes included; voxel_size: the
    completion voxel it was scored with, metres; step_boxes: the detections' boxes after each of
    BOX_STEPS (the last: meshed rows' final boxes, the others' refined ones).
    """

    detections: Detections
    truth: GroundTruth
    meshed_classes: np.ndarray
    meshed_scores: np.ndarray
    completion_overlaps: np.ndarray
    reconstruction: list[tuple[int, dict]]
    seconds: float
    step_boxes: dict[str, np.ndarray]
    voxel_size: float = COMPLETION_VOXEL_SIZE


def predict_scene(network: RfDNet, inference: InferenceConfig, scene: Scene, index: int,
                  decoder_dtype: torch.dtype = torch.float32) -> ScenePrediction:
    """The evaluation detections of one scene: per-class proposals after 3D NMS (ScenePrediction).
    Points: num_points of the scan, drawn with seed `index`."""
    points = prepare_points(scene.points, network.config, seed=index).to(next(network.parameters()).device)
    with torch.no_grad():
        outputs = network.detector(points)
    detections = detect(outputs, nms_iou=network.config.detector.nms_iou, per_class=True, points=points,
                        min_box_points=inference.min_box_points)
    detector_boxes = detections[0].boxes
    if inference.refine_boxes:
        detections = refine_boxes(network, points, outputs, detections, inference.clip_align_delta)
    meshed = reconstruct(network, points, inference, per_class=True, score_threshold=MESH_SCORE_FLOOR,
                         outputs=outputs, decoder_dtype=decoder_dtype)
    return ScenePrediction(detections[0], meshed[0], detector_boxes, scene_voxel_size(points[0].cpu().numpy()))


def final_boxes(detections: Detections, meshed: Detections) -> np.ndarray:
    """The detections' boxes after every box-moving step: a meshed row's box (after the mesh fit and
    the floor snap) for each row of its proposal, the detections' own for proposals not meshed.
    -> (D, 7)."""
    boxes = np.array(detections.boxes, dtype=np.float64, copy=True)
    moved = dict(zip(np.asarray(meshed.proposals).tolist(), np.asarray(meshed.boxes)))
    for i, proposal in enumerate(np.asarray(detections.proposals).tolist()):
        if proposal in moved:
            boxes[i] = moved[proposal]
    return boxes


def score_scene(data_root: str | os.PathLike, detections: Detections, prediction: Detections, truth: GroundTruth,
                rng: np.random.Generator, detector_boxes: np.ndarray, seconds: float = 0.0,
                voxel_size: float = COMPLETION_VOXEL_SIZE) -> SceneScores:
    """One scene's SceneScores from its detections (boxes), its prediction (with meshes) and its
    ground truth; rng draws the reconstruction's surface samples; detector_boxes: the detections'
    boxes before the refiner; voxel_size: completion's, metres."""
    step_boxes = dict(zip(BOX_STEPS, (detector_boxes, detections.boxes, final_boxes(detections, prediction))))
    return SceneScores(
        detections=Detections(detections.boxes, detections.classes, detections.scores, detections.detection_scores,
                              detections.proposals),
        truth=GroundTruth(truth.boxes, truth.classes, [], truth.shape_ids),
        meshed_classes=np.asarray(prediction.classes),
        meshed_scores=np.asarray(prediction.scores),
        completion_overlaps=completion_overlaps(prediction, truth, voxel_size),
        reconstruction=[(int(truth.classes[g]),
                         reconstruction_row(data_root, canonical, truth.boxes[g], truth.shape_ids[g], rng))
                        for g, _, canonical in matched_reconstructions(prediction, truth)],
        seconds=seconds,
        voxel_size=voxel_size,
        step_boxes=step_boxes,
    )


def score_split(network: RfDNet, inference: InferenceConfig, data_root: str | os.PathLike, split: str,
                max_scenes: int | None = None, decoder_dtype: torch.dtype = torch.float32,
                protocol: str = "paper") -> list[SceneScores]:
    """Run the pipeline over (the first `max_scenes` of) a split and score each scene as it comes.
    protocol: one of PROTOCOLS (the module docstring). -> per scene its SceneScores, what
    assemble_metrics takes, in any AP mode."""
    if protocol not in PROTOCOLS:
        raise InputError(f"unknown protocol {protocol!r}; use one of {', '.join(PROTOCOLS)}")
    scene_ids = read_split(data_root, split)[:max_scenes]
    if not scene_ids:
        raise InputError(f"{data_root}: split {split!r} has no scenes")
    rng = np.random.default_rng(0)  # surface samples of Chamfer and F-score, drawn scene after scene
    scores = []
    for index, scene_id in enumerate(tqdm(scene_ids, desc="evaluate", unit="scene", leave=False)):
        scene = load_scene(scene_path(data_root, scene_id))
        if len(scene.points) == 0:
            raise InputError(f"{scene_id}: no points")
        if protocol == "reference" and not np.ptp(scene.points[:, 2]) > 0:
            raise InputError(f"{scene_id}: a flat scan (z-extent 0) has no completion voxel of z-extent / 46")
        start = time.perf_counter()
        predicted = predict_scene(network, inference, scene, index, decoder_dtype)
        seconds = time.perf_counter() - start
        voxel_size = predicted.reference_voxel_size if protocol == "reference" else COMPLETION_VOXEL_SIZE
        scores.append(score_scene(data_root, predicted.detections, predicted.meshed,
                                  GroundTruth.of_scene(data_root, scene), rng, predicted.detector_boxes, seconds,
                                  voxel_size))
        del predicted
        # A trimesh mesh sits in reference cycles (its caches point back at it), so only the cyclic
        # collector frees it; that runs by object counts, not bytes, and a room's meshes are few
        # objects holding much memory.
        gc.collect()
    if not any(len(s.truth.boxes) for s in scores):
        raise InputError(f"{data_root}: split {split!r} has no ground-truth objects to evaluate against")
    return scores


def assemble_metrics(scores: list[SceneScores], ap_mode: str, protocol: str = "paper") -> dict:
    """The metrics document from the SceneScores of a split's scenes, scored under `protocol`."""
    truths = [s.truth for s in scores]
    detection = evaluate_detections([s.detections for s in scores], truths, IOU_THRESHOLDS, ap_mode)
    completion = completion_ap([s.meshed_classes for s in scores], [s.meshed_scores for s in scores],
                               [t.classes for t in truths], [s.completion_overlaps for s in scores],
                               IOU_THRESHOLDS, ap_mode)
    reconstruction, per_class = reconstruction_summary([row for s in scores for row in s.reconstruction])
    return {
        "ap_mode": ap_mode,
        "protocol": protocol,
        "detection": map_section(detection),
        "detection_by_step": detection_by_step(scores, ap_mode),
        "completion": map_section(completion),
        "reconstruction": reconstruction,
        "reconstruction_per_class": per_class,
        "counts": {"scenes": len(scores), "gt_objects": sum(len(t.boxes) for t in truths),
                   "reconstructed_objects": sum(len(s.reconstruction) for s in scores)},
        "rules": {"reconstruction_matching": RECONSTRUCTION_RULE, "fscore": FSCORE_RULE,
                  "completion_voxel_size_m": float(np.mean([s.voxel_size for s in scores])) if scores
                  else COMPLETION_VOXEL_SIZE,
                  "completion_voxel_rule": completion_voxel_rule([s.voxel_size for s in scores]),
                  "meshed_score_floor": MESH_SCORE_FLOOR},
    }


def detection_by_step(scores: list[SceneScores], ap_mode: str) -> dict[str, dict[str, float]]:
    """Detection mAP@0.25 / @0.5 of the same rows and scores with the boxes after each of BOX_STEPS:
    what each box-moving step of the pipeline does to detection. -> {step: {"mAP@0.25", "mAP@0.5"}}."""
    truths = [s.truth for s in scores]
    out = {}
    for step in BOX_STEPS:
        rows = [dataclasses.replace(s.detections, boxes=s.step_boxes[step]) for s in scores]
        result = evaluate_detections(rows, truths, IOU_THRESHOLDS, ap_mode)
        out[step] = {f"mAP@{t:g}": float(result[t]["mAP"]) for t in IOU_THRESHOLDS}
    return out


def completion_voxel_rule(sizes: list[float]) -> str:
    """How the completion voxels of a split's scenes were chosen, for the metrics document (its
    completion_voxel_size_m: their mean)."""
    if not sizes or set(sizes) == {COMPLETION_VOXEL_SIZE}:
        return f"fixed {COMPLETION_VOXEL_SIZE} m"
    return (f"the z-extent / {SCENE_VOXEL_DIVISOR} of the points fed to the network, per scene: "
            f"{min(sizes):.4f} to {max(sizes):.4f} m")


def run_fields(inference: InferenceConfig, split: str, weights: str | os.PathLike | None, precision: str) -> dict:
    """What the metrics document records of the run: split, weights file (None: the shipped one),
    mesh grid, decoder precision ("fp32" or "bf16") and the mesh iso-level of each class."""
    return {"split": split, "weights": str(DEFAULT_WEIGHTS if weights is None else weights),
            "resolution": inference.mesh_resolution0 * 2**inference.mesh_upsampling_steps,
            "precision": precision, "mesh_thresholds": dict(zip(CLASS_NAMES, inference.class_thresholds()))}
