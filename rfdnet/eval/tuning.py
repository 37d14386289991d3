"""Test-time settings chosen on a validation split: what `rfdnet tune` measures and the pages it writes.

Three InferenceConfig fields are not learned but chosen on validation rooms with the weights' network:
- mesh_threshold, mesh_class_thresholds (threshold_results): reconstruction IoU at 32^3 of the
  matched objects (the rule of rfdnet.eval.matching) per iso-level, overall and per class; the
  meshes are those of a prediction (one class per object, detections above a score threshold);
- mesh_score_distance (score_distance_rooms) and floor_snap_distance (floor_snap_rooms): completion
  mAP (VOC07) of the evaluation's meshed detections (rfdnet.eval.protocol) per setting; the first
  rooms choose the setting (the best mean of mAP@0.25 and mAP@0.5), the rooms after them check it.
Each setting is tried with the weights' other inference settings.
"""

from __future__ import annotations

import dataclasses
import gc
import math
import os
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
import torch
import trimesh

from rfdnet.classes import CLASS_NAMES
from rfdnet.config import InferenceConfig
from rfdnet.data.dataset import prepare_points
from rfdnet.data.scene import Scene, load_scene, load_shape_mesh, read_split, scene_path
from rfdnet.detections import Detections
from rfdnet.errors import InputError
from rfdnet.eval.completion import completion_ap, completion_overlaps, mesh_iou
from rfdnet.eval.matching import GroundTruth, matched_reconstructions
from rfdnet.eval.protocol import MESH_SCORE_FLOOR, predict_scene
from rfdnet.eval.reconstruction import voxel_iou
from rfdnet.mesh.agreement import agreement
from rfdnet.model.rfdnet import RfDNet
from rfdnet.pipeline import reconstruct

Progress = Callable[[str], None]


def _quiet(_: str) -> None:
    pass


def split_scenes(data_root: str | os.PathLike, split: str, max_scenes: int | None) -> list[str]:
    """The first `max_scenes` scene ids of a split; none is an InputError."""
    scene_ids = read_split(data_root, split)[:max_scenes]
    if not scene_ids:
        raise InputError(f"{data_root}: split {split!r} has no scenes")
    return scene_ids


def _device(network: RfDNet) -> torch.device:
    return next(network.parameters()).device


# --- the mesh threshold: reconstruction IoU at 32^3 per iso-level ---------------------------------

def predicted_meshes(network: RfDNet, inference: InferenceConfig, scene: Scene, score_threshold: float,
                     decoder_dtype: torch.dtype = torch.float32) -> Detections:
    """A prediction of one scan as rfdnet.api's Predictor.predict makes it (one class per object,
    detection scores above score_threshold, the scan drawn with its sampling seed), kept to the
    objects with a mesh, as the evaluation takes a prediction (float64 boxes and scores)."""
    points = prepare_points(scene.points, network.config).to(_device(network))
    detections = reconstruct(network, points, inference, per_class=False, score_threshold=score_threshold,
                             decoder_dtype=decoder_dtype)[0]
    return Detections.from_objects([o for o in detections.objects() if o.mesh is not None])


def threshold_scores(network: RfDNet, inference: InferenceConfig, scenes: list[Scene], truths: list[GroundTruth],
                     gt_meshes: dict[str, trimesh.Trimesh], threshold: float, score_threshold: float,
                     decoder_dtype: torch.dtype = torch.float32) -> dict:
    """The scenes meshed at one iso-level for every class -> {"iou_32", "per_class", "objects",
    "matched", "scene_share", "scene_share_per_class"}.

    truths: each scene's GroundTruth; gt_meshes: the canonical GT mesh of each shape id. iou_32:
    mean IoU at 32^3 of the matched objects in the canonical frame (per class: per_class, objects
    the matched count); scene_share: the share of them whose scene-frame mesh reaches the mesh IoU
    0.5 of a completion AP@0.5 true positive.
    """
    # One level for every class, whatever levels the weights carry.
    inference = dataclasses.replace(inference, mesh_threshold=threshold, mesh_class_thresholds=())
    ious, scene_ious = [], []
    for scene, truth in zip(scenes, truths):
        pred = predicted_meshes(network, inference, scene, score_threshold, decoder_dtype)
        for g, best, canonical in matched_reconstructions(pred, truth):
            class_id = int(truth.classes[g])
            ious.append((class_id, voxel_iou(canonical, gt_meshes[truth.shape_ids[g]], 32)))
            # The same object in the scene frame, as completion AP scores it (4.7 cm voxels, IoU >= 0.5).
            scene_ious.append((class_id, mesh_iou(pred.meshes[best], truth.meshes[g])))
    if not ious:
        return {"iou_32": math.nan, "per_class": {}, "objects": {}, "matched": 0, "scene_share": math.nan,
                "scene_share_per_class": {}}
    present = sorted({k for k, _ in ious})
    per_class = {CLASS_NAMES[c]: float(np.mean([v for k, v in ious if k == c])) for c in present}
    scene_share = {CLASS_NAMES[c]: float(np.mean([v >= 0.5 for k, v in scene_ious if k == c])) for c in present}
    objects = {CLASS_NAMES[c]: sum(k == c for k, _ in ious) for c in present}
    return {"iou_32": float(np.mean([v for _, v in ious])), "per_class": per_class, "objects": objects,
            "matched": len(ious), "scene_share": float(np.mean([v >= 0.5 for _, v in scene_ious])),
            "scene_share_per_class": scene_share}


def threshold_results(network: RfDNet, inference: InferenceConfig, data_root: str | os.PathLike,
                      scene_ids: list[str], thresholds: Sequence[float], score_threshold: float,
                      decoder_dtype: torch.dtype = torch.float32, progress: Progress = _quiet) -> dict[float, dict]:
    """threshold_scores of each threshold on the scenes `scene_ids` of data_root, read once for all.
    progress gets a line per threshold. No object matched at any threshold is an InputError."""
    scenes = [load_scene(scene_path(data_root, scene_id)) for scene_id in scene_ids]
    truths = [GroundTruth.of_scene(data_root, scene) for scene in scenes]
    gt_meshes = {sid: load_shape_mesh(data_root, sid) for scene in scenes for sid in scene.shape_ids}
    results = {}
    for threshold in thresholds:
        results[threshold] = threshold_scores(network, inference, scenes, truths, gt_meshes, threshold,
                                              score_threshold, decoder_dtype)
        progress(f"{threshold} {results[threshold]}")
    if not any(r["matched"] for r in results.values()):
        raise InputError(f"{data_root}: no ground-truth object of these {len(scene_ids)} scenes was matched by a "
                         f"detection scoring above {score_threshold} at any threshold; nothing to choose on")
    return results


@dataclass
class ThresholdChoice:
    """The levels threshold_results chooses: best, one level for all classes (the best IoU at 32^3);
    per_class, the level of each class's best IoU (the global one for a class never matched);
    iou_per_class, the IoU at 32^3 of the matched objects at their class's level."""

    best: float
    per_class: list[float]
    iou_per_class: float


def choose_thresholds(results: dict[float, dict]) -> ThresholdChoice:
    thresholds = list(results)
    # A threshold that matched nothing has no IoU; it cannot be chosen.
    best = max(thresholds, key=lambda t: -math.inf if math.isnan(results[t]["iou_32"]) else results[t]["iou_32"])
    classes = _matched_classes(results)
    per_class = [max((t for t in thresholds if name in results[t]["per_class"]),
                     key=lambda t: results[t]["per_class"][name]) if name in classes else best
                 for name in CLASS_NAMES]
    counts = {name: results[best]["objects"][name] for name in classes if name in results[best]["objects"]}
    with_levels = float(np.sum([results[t]["per_class"][n] * counts[n] for n, t in zip(CLASS_NAMES, per_class)
                                if n in counts]) / sum(counts.values()))
    return ThresholdChoice(best, per_class, with_levels)


def _matched_classes(results: dict[float, dict]) -> list[str]:
    return sorted({name for r in results.values() for name in r["per_class"]}, key=CLASS_NAMES.index)


def threshold_report(results: dict[float, dict], choice: ThresholdChoice, command: str, split: str,
                     resolution: int, num_scenes: int, seconds: float, precision: str) -> list[str]:
    """The mesh threshold page: its command, the IoU table, the scene-frame table and the choice."""
    best = choice.best
    classes = _matched_classes(results)

    def count(name: str) -> int:
        return results[best]["objects"].get(name, 0)

    lines = [
        "# The mesh threshold, chosen on validation",
        "",
        f"`{command}` ({seconds:.0f} s, decoder {precision}).",
        "",
        f"The first {num_scenes} scenes of the {split} split, meshes at {resolution}³ of the "
        "detections scoring above 0.5 (`predict`). IoU at 32³: mean over the ground-truth objects matched by a "
        "same-class detection at box IoU >= 0.5 (the reconstruction rule of `rfdnet evaluate`), in the "
        "canonical frame; per class to the right.",
        "",
        "| threshold | IoU 32³ | matched | " + " | ".join(f"{c} ({count(c)})" for c in classes) + " |",
        "|---:|---:|---:|" + "---:|" * len(classes),
    ]
    for t, r in results.items():
        cells = " | ".join(f"{r['per_class'][c]:.3f}" if c in r["per_class"] else "" for c in classes)
        mark = " (chosen)" if t == best else ""
        lines.append(f"| {t}{mark} | {r['iou_32']:.3f} | {r['matched']} | {cells} |")
    lines += [
        "",
        "The same objects in the scene frame: the share whose mesh reaches IoU 0.5 with 4.7 cm voxels, which is "
        "what a completion AP@0.5 true positive needs (shown, not used for the choice).",
        "",
        "| threshold | all | " + " | ".join(classes) + " |",
        "|---:|---:|" + "---:|" * len(classes),
    ]
    for t, r in results.items():
        cells = " | ".join(f"{r['scene_share_per_class'][c]:.2f}" if c in r["scene_share_per_class"] else ""
                           for c in classes)
        lines.append(f"| {t} | {r['scene_share']:.2f} | {cells} |")
    lines += [
        "",
        f"One level for all classes: {best}, the best IoU at 32³. One level per class (its best column): "
        + ", ".join(f"{n} {t}" for n, t in zip(CLASS_NAMES, choice.per_class))
        + f"; on these objects IoU at 32³ {choice.iou_per_class:.3f} (chosen and scored on the same objects, "
          "so optimistic).",
        "",
        "As weights: `rfdnet export-weights CHECKPOINT --out W.safetensors "
        f"--mesh-threshold {best} --class-mesh-thresholds {','.join(str(t) for t in choice.per_class)}`.",
    ]
    return lines


# --- the mesh score distance and the floor snap: completion mAP per setting ------------------------

@dataclass
class RoomRecord:
    """What completion mAP needs of one room's meshed detections: classes (P,), scores (P,) float64,
    overlaps (P, G) their completion mesh IoU with the ground truth, gt_classes (G,), and
    distances (P,) float64 metres from each object's points to its mesh (None when not kept)."""

    classes: np.ndarray
    scores: np.ndarray
    overlaps: np.ndarray
    gt_classes: np.ndarray
    distances: np.ndarray | None = None

    @classmethod
    def of(cls, meshed: Detections, truth: GroundTruth, distances: bool = False) -> "RoomRecord":
        return cls(np.asarray(meshed.classes), np.asarray(meshed.scores, np.float64),
                   completion_overlaps(meshed, truth), np.asarray(truth.classes),
                   np.asarray(meshed.mesh_distances, np.float64) if distances else None)


def _check_ground_truth(data_root: str | os.PathLike, rooms: list[RoomRecord]) -> None:
    if not any(len(r.gt_classes) for r in rooms):
        raise InputError(f"{data_root}: these {len(rooms)} scenes have no ground-truth objects to choose on")


def score_distance_rooms(network: RfDNet, inference: InferenceConfig, data_root: str | os.PathLike,
                         scene_ids: list[str], decoder_dtype: torch.dtype = torch.float32,
                         progress: Progress = _quiet) -> list[RoomRecord]:
    """One pass of the evaluation's pipeline (rfdnet.eval.protocol.predict_scene) over the scenes,
    detection scores unweighted (mesh_score_distance 0): each room's RoomRecord with distances, which
    completion_maps then weighs at any scale. progress gets a line per scene."""
    inference = dataclasses.replace(inference, mesh_score_distance=0.0)
    rooms = []
    for index, scene_id in enumerate(scene_ids):
        scene = load_scene(scene_path(data_root, scene_id))
        meshed = predict_scene(network, inference, scene, index, decoder_dtype).meshed
        rooms.append(RoomRecord.of(meshed, GroundTruth.of_scene(data_root, scene), distances=True))
        del meshed
        gc.collect()  # a room's meshes sit in reference cycles (rfdnet.eval.protocol.score_split)
        progress(f"{index + 1}/{len(scene_ids)} {scene_id}")
    _check_ground_truth(data_root, rooms)
    return rooms


def floor_snap_rooms(network: RfDNet, inference: InferenceConfig, data_root: str | os.PathLike,
                     scene_ids: list[str], distances: Sequence[float], decoder_dtype: torch.dtype = torch.float32,
                     progress: Progress = _quiet) -> dict[float, list[RoomRecord]]:
    """The evaluation's meshed detections (scoring >= MESH_SCORE_FLOOR, per class) of each scene at
    each floor snap distance: the detector runs once per room, the rest of the pipeline once per
    distance (the snap moves the boxes, and with them the meshes, their distances and so the
    weighed scores). -> {distance: each room's RoomRecord}. progress gets a line per scene."""
    rooms: dict[float, list[RoomRecord]] = {t: [] for t in distances}
    for index, scene_id in enumerate(scene_ids):
        scene = load_scene(scene_path(data_root, scene_id))
        truth = GroundTruth.of_scene(data_root, scene)
        # The points as the evaluation draws them (rfdnet.eval.protocol.predict_scene).
        points = prepare_points(scene.points, network.config, seed=index).to(_device(network))
        with torch.no_grad():
            outputs = network.detector(points)
        for t in distances:
            snapped = dataclasses.replace(inference, floor_snap_distance=t)
            meshed = reconstruct(network, points, snapped, per_class=True, score_threshold=MESH_SCORE_FLOOR,
                                 outputs=outputs, decoder_dtype=decoder_dtype)[0]
            rooms[t].append(RoomRecord.of(meshed, truth))
            del meshed
        del truth
        gc.collect()  # a room's meshes sit in reference cycles (rfdnet.eval.protocol.score_split)
        progress(f"{index + 1}/{len(scene_ids)} {scene_id}")
    _check_ground_truth(data_root, next(iter(rooms.values())))
    return rooms


def completion_maps(rooms: list[RoomRecord], scale: float) -> dict:
    """Completion AP (VOC07) of the rooms' meshed detections, scores weighed by the mesh agreement
    at `scale` metres (0: as they are) -> {"mAP@0.25", "mAP@0.5", "AP@0.5": {class name: AP}, "rooms"}."""
    scores = [r.scores * agreement(r.distances, scale) if scale > 0 else r.scores for r in rooms]
    result = completion_ap([r.classes for r in rooms], scores, [r.gt_classes for r in rooms],
                           [r.overlaps for r in rooms])
    return {"mAP@0.25": result[0.25]["mAP"], "mAP@0.5": result[0.5]["mAP"], "AP@0.5": result[0.5]["AP"],
            "rooms": len(rooms)}


MapSplit = tuple[dict, dict | None, dict]  # split_maps: the choosing rooms, the rest, all


def split_maps(rooms: list[RoomRecord], choose: int, scale: float) -> MapSplit:
    """completion_maps on the first `choose` rooms, on the rest (None when there are none), on all."""
    rest = rooms[choose:]
    return (completion_maps(rooms[:choose], scale), completion_maps(rest, scale) if rest else None,
            completion_maps(rooms, scale))


def choose_setting(results: dict[float, MapSplit]) -> float:
    """The setting with the best mean of completion mAP@0.25 and mAP@0.5 on the choosing rooms."""
    return max(results, key=lambda v: results[v][0]["mAP@0.25"] + results[v][0]["mAP@0.5"])


def choice_tables(results: dict[float, MapSplit], column: str, zero: str, choose: int) -> list[str]:
    """The two tables of a choice page: mAP@0.25 / mAP@0.5 per setting on the choosing rooms, the
    rest and all, then completion AP@0.5 per class on all. results: split_maps' per setting;
    column: the settings' header; zero: what a setting of 0 means."""
    best = choose_setting(results)
    total = next(iter(results.values()))[2]["rooms"]
    chosen = min(choose, total)

    def cell(maps: dict | None) -> str:
        return "" if maps is None else f"{maps['mAP@0.25']:.3f} / {maps['mAP@0.5']:.3f}"

    def label(value: float) -> str:
        return (f"0 ({zero})" if value == 0 else f"{value:g}") + (" (chosen)" if value == best else "")

    rest = f"rooms {chosen + 1}-{total}" if total > chosen else "no rooms left"
    lines = [f"| {column} | rooms 1-{chosen} | {rest} | all {total} |", "|---:|---:|---:|---:|"]
    lines += [f"| {label(v)} | {cell(a)} | {cell(b)} | {cell(c)} |" for v, (a, b, c) in results.items()]
    lines += ["", f"Completion AP@0.5 per class, all {total} rooms:", "",
              f"| {column} | " + " | ".join(CLASS_NAMES) + " |", "|---:|" + "---:|" * len(CLASS_NAMES)]
    # A class without ground truth in these rooms has no AP.
    lines += [f"| {label(v)} | " + " | ".join(f"{c['AP@0.5'][n]:.3f}" if n in c["AP@0.5"] else "–"
                                              for n in CLASS_NAMES) + " |"
              for v, (_, _, c) in results.items()]
    return lines


def choice_report(title: str, command: str, split: str, resolution: int, choose: int, what: str,
                  results: dict[float, MapSplit], column: tuple[str, str], export_flag: str, seconds: float,
                  precision: str) -> list[str]:
    """A choice page: its command, what was varied, choice_tables and the export flag of the choice.

    what: how a setting changes the meshed detections; column: the settings' header and what 0 means.
    """
    total = next(iter(results.values()))[2]["rooms"]
    return [
        f"# {title}, chosen on validation",
        "",
        f"`{command}` ({seconds:.0f} s, decoder {precision}).",
        "",
        f"The first {total} scenes of the {split} split, meshes at {resolution}³ with the weights' other "
        f"mesh settings. Completion mAP (VOC07) at mesh IoU 0.25 / 0.5, {what}. Chosen: the best mean of "
        f"mAP@0.25 and mAP@0.5 on rooms 1-{min(choose, total)}; the rooms after them check it.",
        "",
        *choice_tables(results, *column, choose),
        "",
        f"As weights: `rfdnet export-weights W --out W2.safetensors {export_flag} {choose_setting(results):g}`.",
    ]
