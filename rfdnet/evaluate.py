"""`rfdnet evaluate`: the paper's three tables for a weights file on a split of a dataset root.

- detection (Table 2 style): VoteNet's evaluation detections (every proposal surviving 3D NMS once
  per class, scored objectness x class probability) against the GT boxes, mAP at box IoU 0.25 / 0.5;
- completion (Table 1): the same detections scoring >= MESH_SCORE_FLOOR with their meshes, ranked by
  RfDNet.reconstruct's scores (times the mesh agreement when the weights set
  ShapeConfig.mesh_score_distance), mAP at mesh IoU 0.25 / 0.5, meshes voxelised at 4.7 cm (GT
  meshes: shapes/<id>.ply placed by the GT boxes);
- reconstruction (Table 3): every GT object with a same-class detection at box IoU >= 0.5 takes the
  highest-scoring one (by the completion ranking's scores); its mesh, brought into the predicted
  box's canonical frame, is compared with the GT canonical mesh (voxel IoU at 16/32/64^3,
  Chamfer-L1 and F-scores relative to the GT box diagonal, `fscore` = F-score at 1%,
  `occupancy_iou` on the GT shape's stored occupancy samples).
  Averages over matched objects; null when none matched.

Points per scene: the config's num_points, drawn with a fixed seed.
"""

from __future__ import annotations

import gc
import json
import os
import time
from dataclasses import dataclass

import numpy as np
import torch
import trimesh
from tqdm import tqdm

from rfdnet.api import DetectedObject, Predictor, load_model, prepare_points, upsampling_steps
from rfdnet.classes import CLASS_NAMES
from rfdnet.data.scene import Scene, load_scene, load_shape, load_shape_mesh, read_split, scene_path
from rfdnet.data.shape_sampling import surface_points
from rfdnet.errors import InputError
from rfdnet.eval.ap import AP_MODES
from rfdnet.eval.completion import completion_ap, completion_overlaps
from rfdnet.eval.detection import evaluate_detections
from rfdnet.eval.reconstruction import occupancy_iou, reconstruction_metrics
from rfdnet.eval.voxelize import solid_occupancy
from rfdnet.fileio import check_output_file, write_text
from rfdnet.geometry.boxes import iou_3d
from rfdnet.geometry.transforms import scene_to_canonical
from rfdnet.model.detector import postprocess
from rfdnet.model.rfdnet import RfDNet, place_mesh
from rfdnet.weights import DEFAULT_WEIGHTS

IOU_THRESHOLDS = (0.25, 0.5)
RECONSTRUCTION_MIN_IOU = 0.5
PER_CLASS_KEYS = ("iou_32", "chamfer_l1", "fscore")
RECONSTRUCTION_KEYS = ("iou_16", "iou_32", "iou_64", "chamfer_l1", "fscore", "fscore@0.01", "fscore@0.02",
                       "occupancy_iou")
RECONSTRUCTION_RULE = ("each GT object with a same-class detection at box IoU >= 0.5 takes the highest-scoring "
                       "one; meshes compared in the canonical frames of their own boxes")
FSCORE_RULE = "fscore = F-score at 1% of the GT box diagonal (fscore@0.02: at 2%)"


def evaluate_model(
    data_root: str | os.PathLike,
    split: str,
    weights: str | os.PathLike | None = None,
    out: str | os.PathLike | None = None,
    resolution: int | None = None,
    ap_mode: str = "voc07",
    max_scenes: int | None = None,
    device: str = "cpu",
    force: bool = False,
    precision: str = "auto",
) -> dict:
    """Evaluate weights file `weights` (default: the shipped weights) on `split` of `data_root`;
    write JSON to `out` (if given) atomically, print the table; -> the metrics document.

    precision: the occupancy decoder's (`rfdnet.model.precision`); the document records the one used.
    """
    start = time.perf_counter()
    if ap_mode not in AP_MODES:
        raise InputError(f"unknown ap mode {ap_mode!r}; use one of {', '.join(AP_MODES)}")
    if out is not None:
        check_output_file(out, force)
    model = load_model(weights, device, precision)
    network = model.network
    steps = upsampling_steps(network.config, resolution)
    scores = score_split(network, data_root, split, steps, max_scenes, model.decoder_dtype)
    metrics = assemble_metrics(scores, ap_mode)
    metrics.update(run_fields(model, split, weights, steps))
    if out is not None:
        write_text(out, json.dumps(metrics, indent=2) + "\n")
    print(format_metrics(metrics))
    where = f"; wrote {out}" if out is not None else ""
    print(f"{metrics['counts']['scenes']} scenes of {split} in {time.perf_counter() - start:.1f} s{where}")
    return metrics


def run_fields(model: Predictor, split: str, weights: str | os.PathLike | None, steps: int) -> dict:
    """What the metrics document records of the run: split, weights file, mesh grid, decoder
    precision and the mesh iso-level of each class."""
    shape = model.config.shape
    return {"split": split, "weights": str(DEFAULT_WEIGHTS if weights is None else weights),
            "resolution": shape.mesh_resolution0 * 2**steps, "precision": model.precision,
            "mesh_thresholds": dict(zip(CLASS_NAMES, shape.class_thresholds()))}


@dataclass
class SceneScores:
    """What the metrics take from one evaluated scene, so that its meshes can go: the evaluation
    holds no more than one scene's meshes, whatever the size of the split.

    detections: every detection, {"boxes" (D, 7), "classes" (D,), "scores" (D,)}; truth: {"boxes"
    (G, 7), "classes" (G,)}; meshed_classes, meshed_scores (P,) the detections with meshes;
    completion_overlaps (P, G) their mesh IoU with the ground truth (completion_overlaps);
    reconstruction: (class id, Table-3 metrics) of each matched GT object (RECONSTRUCTION_RULE);
    seconds: the network's time on the scene, meshes included.
    """

    detections: dict
    truth: dict
    meshed_classes: np.ndarray
    meshed_scores: np.ndarray
    completion_overlaps: np.ndarray
    reconstruction: list[tuple[int, dict]]
    seconds: float


def score_split(network: RfDNet, data_root: str | os.PathLike, split: str, steps: int,
                max_scenes: int | None = None, decoder_dtype: torch.dtype = torch.float32) -> list[SceneScores]:
    """Run the network over (the first `max_scenes` of) a split and score each scene as it comes.
    -> per scene its SceneScores, what assemble_metrics takes, in any AP mode."""
    scene_ids = read_split(data_root, split)[:max_scenes]
    if not scene_ids:
        raise InputError(f"{data_root}: split {split!r} has no scenes")
    rng = np.random.default_rng(0)  # surface samples of Chamfer and F-score, drawn scene after scene
    scores = []
    for index, scene_id in enumerate(tqdm(scene_ids, desc="evaluate", unit="scene", leave=False)):
        scene = load_scene(scene_path(data_root, scene_id))
        if len(scene.points) == 0:
            raise InputError(f"{scene_id}: no points")
        scores.append(_predict_and_score(network, data_root, scene, index, steps, decoder_dtype, rng))
        # A trimesh mesh sits in reference cycles (its caches point back at it), so only the cyclic
        # collector frees it; that runs by object counts, not bytes, and a room's meshes are few
        # objects holding much memory.
        gc.collect()
    if not any(len(s.truth["boxes"]) for s in scores):
        raise InputError(f"{data_root}: split {split!r} has no ground-truth objects to evaluate against")
    return scores


def _predict_and_score(network: RfDNet, data_root: str | os.PathLike, scene: Scene, index: int, steps: int,
                       decoder_dtype: torch.dtype, rng: np.random.Generator) -> SceneScores:
    """predict_scene then score_scene; the scene's meshes go when this returns."""
    start = time.perf_counter()
    boxes_only, meshed = predict_scene(network, scene, index, steps, decoder_dtype)
    seconds = time.perf_counter() - start
    return score_scene(data_root, boxes_only, meshed, ground_truth(data_root, scene), rng, seconds)


def score_scene(data_root: str | os.PathLike, detections: dict, prediction: dict, truth: dict,
                rng: np.random.Generator, seconds: float = 0.0) -> SceneScores:
    """One scene's SceneScores from its detections (boxes), its prediction (reconstruct's dict, with
    meshes) and its ground_truth dict; rng draws the reconstruction's surface samples."""
    return SceneScores(
        detections={key: detections[key] for key in ("boxes", "classes", "scores")},
        truth={"boxes": truth["boxes"], "classes": truth["classes"]},
        meshed_classes=np.asarray(prediction["classes"]),
        meshed_scores=np.asarray(prediction["scores"]),
        completion_overlaps=completion_overlaps(prediction, truth),
        reconstruction=[(int(truth["classes"][g]),
                         reconstruction_row(data_root, canonical, truth["boxes"][g], truth["shape_ids"][g], rng))
                        for g, _, canonical in matched_reconstructions(prediction, truth)],
        seconds=seconds,
    )


# Completion and reconstruction mesh the detections scoring at least this: the ranking below it only
# extends the precision-recall tail, and meshing every per-class proposal costs minutes per scene.
# Detection AP ranks every detection (threshold 0), as VoteNet's evaluation does.
MESH_SCORE_FLOOR = 0.05


def predict_scene(network: RfDNet, scene: Scene, index: int, steps: int,
                  decoder_dtype: torch.dtype = torch.float32) -> tuple[dict, dict]:
    """The evaluation detections of one scene: per-class proposals after 3D NMS.

    -> (every detection, threshold 0, without meshes; those scoring >= MESH_SCORE_FLOOR with meshes,
    whose boxes the mesh fit has moved when the config fits them, ShapeConfig.mesh_fit_iterations).
    Points: num_points of the scan, drawn with seed `index` (the same on every run).
    """
    points = prepare_points(scene.points, network.config, seed=index).to(next(network.parameters()).device)
    with torch.no_grad():
        outputs = network.detector(points)
    detections = network.refine_detections(
        points, outputs, postprocess(outputs, nms_iou=network.config.detector.nms_iou, per_class=True))[0]
    meshed = network.reconstruct(points, per_class=True, score_threshold=MESH_SCORE_FLOOR, upsampling_steps=steps,
                                 detector_outputs=outputs, decoder_dtype=decoder_dtype)[0]
    return detections, meshed


def ground_truth(data_root: str | os.PathLike, scene: Scene) -> dict:
    """GT of one scene: boxes (G, 7), classes (G,), shape_ids (G,), meshes placed by the boxes."""
    meshes = [place_mesh(load_shape_mesh(data_root, sid), box) for sid, box in zip(scene.shape_ids, scene.boxes)]
    return {"boxes": scene.boxes, "classes": scene.box_classes, "shape_ids": list(scene.shape_ids),
            "meshes": meshes}


def assemble_metrics(scores: list[SceneScores], ap_mode: str) -> dict:
    """The metrics document from the SceneScores of a split's scenes."""
    truths = [s.truth for s in scores]
    detection = evaluate_detections([s.detections for s in scores], truths, IOU_THRESHOLDS, ap_mode)
    completion = completion_ap([s.meshed_classes for s in scores], [s.meshed_scores for s in scores],
                               [t["classes"] for t in truths], [s.completion_overlaps for s in scores],
                               IOU_THRESHOLDS, ap_mode)
    reconstruction, per_class = reconstruction_summary([row for s in scores for row in s.reconstruction])
    return {
        "ap_mode": ap_mode,
        "detection": _map_section(detection),
        "completion": _map_section(completion),
        "reconstruction": reconstruction,
        "reconstruction_per_class": per_class,
        "counts": {"scenes": len(scores), "gt_objects": sum(len(t["boxes"]) for t in truths),
                   "reconstructed_objects": sum(len(s.reconstruction) for s in scores)},
        "rules": {"reconstruction_matching": RECONSTRUCTION_RULE, "fscore": FSCORE_RULE,
                  "completion_voxel_size_m": 0.047, "meshed_score_floor": MESH_SCORE_FLOOR},
    }


SURFACE_SAMPLES = 30_000  # per mesh, for Chamfer and F-score


def reconstruction_row(data_root: str | os.PathLike, canonical: trimesh.Trimesh, gt_box: np.ndarray, shape_id: str,
                       rng: np.random.Generator) -> dict:
    """Table-3 metrics of one matched object: its mesh in its box's canonical frame against the GT
    shape `shape_id` (GT box (7,) for the diagonal)."""
    gt_mesh = load_shape_mesh(data_root, shape_id)
    # Both surfaces sampled densely from their meshes: the 4096 stored surface points are too
    # sparse for a 1%-of-diagonal F-score (a perfect mesh scored 0.80 against them).
    gt_surface = surface_points(gt_mesh, SURFACE_SAMPLES, rng)
    metrics = reconstruction_metrics(canonical, gt_mesh, gt_box[3:6], gt_surface, rng, SURFACE_SAMPLES)
    metrics["fscore"] = metrics["fscore@0.01"]
    samples = load_shape(data_root, shape_id)
    metrics["occupancy_iou"] = occupancy_iou(solid_occupancy(canonical, samples.points), samples.occupancies)
    return metrics


def reconstruction_summary(rows: list[tuple[int, dict]]) -> tuple[dict, dict]:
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


def matched_reconstructions(prediction: dict, truth: dict) -> list[tuple[int, int, trimesh.Trimesh]]:
    """The reconstruction matching (RECONSTRUCTION_RULE) in one scene: -> [(GT index, detection index,
    the detection's mesh in its box's canonical frame)] over the matched GT objects."""
    return [(g, best, canonical_mesh(prediction["meshes"][best], prediction["boxes"][best]))
            for g, best, _ in best_detections(prediction, truth, RECONSTRUCTION_MIN_IOU)]


def as_prediction(objects: list[DetectedObject]) -> dict:
    """predict()'s objects of one scan as the evaluation takes a scene's prediction: {"boxes" (P, 7),
    "classes" (P,), "scores" (P,), "meshes" (P,) in the scene frame, empty where an object has none}."""
    return {
        "boxes": np.array([o.box for o in objects], dtype=np.float64).reshape(-1, 7),
        "classes": np.array([o.class_id for o in objects], dtype=np.int64),
        "scores": np.array([o.score for o in objects], dtype=np.float64),
        "meshes": [trimesh.Trimesh() if o.mesh is None else o.mesh for o in objects],
    }


def best_detections(pred: dict, gt: dict, min_iou: float) -> list[tuple[int, int, float]]:
    """For each GT object of one scene, the highest-scoring same-class detection at box IoU >=
    min_iou. pred: {"boxes" (P, 7), "classes" (P,), "scores" (P,)}; gt: {"boxes" (G, 7), "classes"
    (G,)} -> [(GT index, detection index, their box IoU)] over the GT objects that have one."""
    if len(pred["boxes"]) == 0 or len(gt["boxes"]) == 0:
        return []
    overlaps = iou_3d(np.asarray(pred["boxes"], np.float64), np.asarray(gt["boxes"], np.float64))
    matches = []
    for g, class_id in enumerate(gt["classes"]):
        candidates = np.flatnonzero((np.asarray(pred["classes"]) == class_id) & (overlaps[:, g] >= min_iou))
        if len(candidates) == 0:
            continue
        best = int(candidates[np.argmax(np.asarray(pred["scores"])[candidates])])
        matches.append((g, best, float(overlaps[best, g])))
    return matches


def canonical_mesh(mesh: trimesh.Trimesh, box: np.ndarray) -> trimesh.Trimesh:
    """Undo place_mesh: a scene-frame mesh in the canonical frame of `box`."""
    if mesh.is_empty:
        return mesh
    return trimesh.Trimesh(scene_to_canonical(mesh.vertices, box), mesh.faces, process=False)


def _map_section(result: dict[float, dict]) -> dict:
    """{threshold: {"mAP", "AP", "AR"}} -> {"mAP@0.25", "mAP@0.5", "per_class": {name: {"AP@0.25", ...}}}."""
    section = {f"mAP@{t:g}": float(result[t]["mAP"]) for t in IOU_THRESHOLDS}
    names = [n for n in CLASS_NAMES if n in result[IOU_THRESHOLDS[0]]["AP"]]
    section["per_class"] = {
        name: {f"{kind}@{t:g}": float(result[t][kind][name]) for kind in ("AP", "AR") for t in IOU_THRESHOLDS}
        for name in names
    }
    return section


def format_metrics(metrics: dict) -> str:
    """The terminal table: per-class AP of detection and completion, then mAP and Table-3 values."""
    det, comp = metrics["detection"], metrics["completion"]
    lines = [f"AP ({metrics['ap_mode']})   detection @0.25  @0.5   completion @0.25  @0.5"]
    for name in CLASS_NAMES:
        if name in det["per_class"]:
            d, c = det["per_class"][name], comp["per_class"].get(name, {})
            lines.append(f"{name:<12} {d['AP@0.25']:>15.4f} {d['AP@0.5']:>6.4f} "
                         f"{c.get('AP@0.25', 0.0):>16.4f} {c.get('AP@0.5', 0.0):>6.4f}")
    lines.append(f"{'mAP':<12} {det['mAP@0.25']:>15.4f} {det['mAP@0.5']:>6.4f} "
                 f"{comp['mAP@0.25']:>16.4f} {comp['mAP@0.5']:>6.4f}")
    rec, counts = metrics["reconstruction"], metrics["counts"]
    values = "  ".join(f"{k} {'n/a' if rec[k] is None else f'{rec[k]:.4f}'}" for k in RECONSTRUCTION_KEYS[:5] + ("occupancy_iou",))
    lines.append(f"reconstruction ({counts['reconstructed_objects']} of {counts['gt_objects']} GT objects "
                 f"matched at box IoU >= 0.5): {values}")
    per_class = metrics.get("reconstruction_per_class", {})
    if per_class:
        lines.append("  iou_32 per class: " + ", ".join(
            f"{name} {v['iou_32']:.3f} ({v['objects']})" for name, v in per_class.items()))
    lines.append(f"  {FSCORE_RULE}")
    return "\n".join(lines)
