"""ScanNet v2 + Scan2CAD + ShapeNet -> rfdnet scene and shape files (DESIGN.md), RfD-Net's protocol.

Per scene: the `_vh_clean_2.ply` vertices, axis-aligned by the scene's `axisAlignment`, are the
points; every Scan2CAD model of the 8 classes becomes an upright box (its ShapeNet model, imported
once into `shapes/`, is the shape) and claims the ScanNet instance whose points' box overlaps its
box most, whose points then carry the object's instance and class. Models that claim no instance
stay ground truth; their points are background. Splits come from the lists shipped in
`rfdnet/resources/scannet_splits/` (RfD-Net's 1181 / 311 / 311, or the official ScanNet v2 lists).
"""

from __future__ import annotations

import json
import multiprocessing
import os
import sys
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
from importlib import resources
from pathlib import Path
from typing import Callable, Iterable, Iterator, TypeVar

import numpy as np
from tqdm import tqdm

from rfdnet.classes import CLASS_NAMES
from rfdnet.data.scannet.ply import read_ply
from rfdnet.data.scannet.scan2cad import CadFrame, CadModel, ScanAnnotation, cad_box, cad_frame, load_annotations
from rfdnet.data.scene import SPLITS, Scene, read_meta, save_scene, scene_path, write_meta, write_split
from rfdnet.data.shapes.library import ImportConfig, ModelItem, import_library
from rfdnet.data.shapes.shapenet import MODEL_AXES, shapenet_items
from rfdnet.errors import InputError
from rfdnet.fileio import read_json, resumable_dir, write_text
from rfdnet.geometry.transforms import rotz

SPLIT_LISTS = {
    "rfdnet": {"train": "rfdnet_train.txt", "val": "rfdnet_val.txt", "test": "rfdnet_test.txt"},
    # ScanNet's own test scans carry no labels, so the official val list is the test split too.
    "scannetv2": {"train": "scannetv2_train.txt", "val": "scannetv2_val.txt", "test": "scannetv2_val.txt"},
}
STRUCTURE_LABELS = frozenset({"wall", "floor", "ceiling"})  # never an object's instance
REPORT_NAME = "prepare_report.json"
SOURCE = "scannet+scan2cad"  # meta.json's source
FRAMES_NAME = "cad_frames.json"


@dataclass
class ScanNetConfig:
    split_list: str = "rfdnet"   # "rfdnet" (the paper's evaluation lists) or "scannetv2"
    min_match_iou: float = 0.1   # a CAD box overlapping no instance box this much claims no points
    max_tilt_deg: float = 30.0   # a model whose up axis tilts further has no upright box: dropped
    shapes: ImportConfig = field(default_factory=ImportConfig)  # watertight meshes and samples


@dataclass
class ScanFiles:
    """The four files of `scans/<scene>/` that a conversion reads."""

    mesh: Path
    aggregation: Path
    segments: Path
    meta: Path

    @classmethod
    def of(cls, scans_dir: Path, scene_id: str) -> "ScanFiles":
        d = scans_dir / scene_id
        return cls(
            mesh=d / f"{scene_id}_vh_clean_2.ply",
            aggregation=d / f"{scene_id}.aggregation.json",
            segments=d / f"{scene_id}_vh_clean_2.0.010000.segs.json",
            meta=d / f"{scene_id}.txt",
        )


def split_lists(name: str) -> dict[str, list[str]]:
    """Scene ids of train / val / test in one of the shipped lists ("rfdnet" or "scannetv2")."""
    if name not in SPLIT_LISTS:
        raise InputError(f"unknown split list {name!r}; choose one of {', '.join(SPLIT_LISTS)}")
    folder = resources.files("rfdnet") / "resources" / "scannet_splits"
    return {
        split: [s.strip() for s in (folder / file).read_text().splitlines() if s.strip()]
        for split, file in SPLIT_LISTS[name].items()
    }


def read_axis_alignment(path: str | os.PathLike) -> np.ndarray:
    """The (4, 4) `axisAlignment = m00 m01 ... m33` (row-major) of a ScanNet `<scene>.txt`."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such file")
    for line in path.read_text(errors="replace").splitlines():
        key, _, value = line.partition("=")
        if key.strip() == "axisAlignment":
            try:
                matrix = np.array([float(v) for v in value.split()], dtype=np.float64)
            except ValueError:
                raise InputError(f"{path}: axisAlignment is not 16 numbers") from None
            if matrix.shape != (16,) or not np.all(np.isfinite(matrix)):
                raise InputError(f"{path}: axisAlignment is not 16 numbers")
            return matrix.reshape(4, 4)
    raise InputError(f"{path}: no axisAlignment line")


def read_instances(
    aggregation: str | os.PathLike, segments: str | os.PathLike, num_vertices: int
) -> tuple[np.ndarray, list[str]]:
    """ScanNet's instance of every mesh vertex -> ((N,) int64 index into the labels or -1, labels).

    aggregation: `<scene>.aggregation.json` (`segGroups`: objectId, label, segments);
    segments: `<scene>_vh_clean_2.0.010000.segs.json` (`segIndices`, one per vertex).
    """
    agg, segs = _read_json(aggregation), _read_json(segments)
    try:
        groups = sorted(agg["segGroups"], key=lambda g: int(g["objectId"]))
        labels = [str(g["label"]) for g in groups]
        seg_of_vertex = np.asarray(segs["segIndices"], dtype=np.int64)
        group_segs = [np.asarray(g["segments"], dtype=np.int64).reshape(-1) for g in groups]
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"{aggregation}: malformed aggregation or segments ({exc.__class__.__name__}: {exc})") from None
    if seg_of_vertex.shape != (num_vertices,):
        raise InputError(f"{segments}: {seg_of_vertex.size} segIndices for {num_vertices} mesh vertices")
    owned = np.concatenate(group_segs + [np.zeros(0, np.int64)])
    owner = np.repeat(np.arange(len(groups)), [len(s) for s in group_segs])
    order = np.argsort(owned, kind="stable")
    owned, owner = owned[order], owner[order]
    instance = np.full(num_vertices, -1, dtype=np.int64)
    if len(owned):
        pos = np.clip(np.searchsorted(owned, seg_of_vertex), 0, len(owned) - 1)
        hit = owned[pos] == seg_of_vertex
        instance[hit] = owner[pos[hit]]
    return instance, labels


def _read_json(path: str | os.PathLike) -> dict:
    return read_json(path)


def match_instances(
    points: np.ndarray, vertex_instance: np.ndarray, candidates: np.ndarray, boxes: np.ndarray, min_iou: float
) -> np.ndarray:
    """One ScanNet instance per CAD box, greedily by IoU of the box with the instance points' box.

    points: (N, 3) scene frame; vertex_instance: (N,) instance index or -1; candidates: (I,) bool,
    the instances a box may claim; boxes: (K, 7) -> (K,) int64 instance index or -1. The points'
    box is taken in each CAD box's own heading frame, so the two boxes are axis-aligned there and
    their IoU is exact. Each instance goes to at most one box.
    """
    keep = (vertex_instance >= 0) & candidates[np.clip(vertex_instance, 0, None)]
    ids, pts = vertex_instance[keep], np.asarray(points, dtype=np.float64)[keep]
    order = np.argsort(ids, kind="stable")
    ids, pts = ids[order], pts[order]
    instances, starts = np.unique(ids, return_index=True)
    result = np.full(len(boxes), -1, dtype=np.int64)
    if not len(instances) or not len(boxes):
        return result
    iou = np.zeros((len(boxes), len(instances)))
    for k, box in enumerate(np.asarray(boxes, dtype=np.float64)):
        local = (pts - box[:3]) @ rotz(box[6])
        lo, hi = np.minimum.reduceat(local, starts), np.maximum.reduceat(local, starts)
        half = box[3:6] / 2
        inter = np.prod(np.clip(np.minimum(hi, half) - np.maximum(lo, -half), 0, None), axis=1)
        union = np.prod(box[3:6]) + np.prod(hi - lo, axis=1) - inter
        iou[k] = np.where(union > 0, inter / np.maximum(union, 1e-12), 0.0)
    taken_box, taken_inst = np.zeros(len(boxes), bool), np.zeros(len(instances), bool)
    for flat in np.argsort(-iou, axis=None, kind="stable"):
        k, j = divmod(int(flat), len(instances))
        if iou[k, j] < min_iou or iou[k, j] <= 0:
            break
        if not taken_box[k] and not taken_inst[j]:
            result[k], taken_box[k], taken_inst[j] = instances[j], True, True
    return result


@dataclass
class ModelShape:
    """A Scan2CAD model's imported shape: its file id and where its box sits in model space."""

    shape_id: str
    frame: CadFrame


def convert_scene(
    files: ScanFiles, annotation: ScanAnnotation, shapes: dict[str, ModelShape], config: ScanNetConfig
) -> tuple[Scene, dict]:
    """One ScanNet scan -> (Scene, statistics). shapes: the imported shape of each model key.

    Models outside the 8 classes are ignored; models without an imported shape or that are not
    upright are dropped (counted in the statistics). Raises InputError for missing or corrupt files
    and for a scene left with no object.
    """
    align = read_axis_alignment(files.meta)
    mesh = read_ply(files.mesh)
    points = mesh.points @ align[:3, :3].T + align[:3, 3]
    vertex_instance, labels = read_instances(files.aggregation, files.segments, len(points))

    scan_to_scene = align @ np.linalg.inv(annotation.scan_to_world)
    stats = {"models": 0, "objects": 0, "matched": 0, "no_shape": 0, "not_upright": 0}
    boxes, classes, shape_ids = [], [], []
    for model in annotation.models:
        if model.class_id < 0:
            continue
        stats["models"] += 1
        shape = shapes.get(model.key)
        if shape is None:
            stats["no_shape"] += 1
            continue
        box, tilt = cad_box(scan_to_scene @ model.to_world, shape.frame)
        if tilt > config.max_tilt_deg:
            stats["not_upright"] += 1
            continue
        boxes.append(box)
        classes.append(model.class_id)
        shape_ids.append(shape.shape_id)
    if not boxes:
        raise InputError(f"no usable Scan2CAD object of the 8 classes ({_describe(stats)})")

    boxes, classes = np.asarray(boxes), np.asarray(classes)
    candidates = np.array([label.strip().lower() not in STRUCTURE_LABELS for label in labels], dtype=bool)
    claimed = match_instances(points, vertex_instance, candidates, boxes, config.min_match_iou)
    object_of_instance = np.full(len(labels) + 1, -1, dtype=np.int64)  # last slot: vertices in no instance
    object_of_instance[claimed[claimed >= 0]] = np.flatnonzero(claimed >= 0)
    instance_ids = object_of_instance[vertex_instance]
    semantic_ids = np.where(instance_ids >= 0, classes[np.clip(instance_ids, 0, None)], -1)
    stats["objects"], stats["matched"] = len(boxes), int((claimed >= 0).sum())
    stats["classes"] = {CLASS_NAMES[c]: int((classes == c).sum()) for c in np.unique(classes)}
    stats["points"] = len(points)
    scene = Scene(points, instance_ids, semantic_ids, boxes, classes, np.asarray(shape_ids))
    return scene, stats


def _describe(stats: dict) -> str:
    return f"{stats['models']} models, {stats['no_shape']} without shape, {stats['not_upright']} not upright"


def import_shapes(
    models: list[CadModel], shapenet: Path, out: Path, workers: int, config: ImportConfig = ImportConfig()
) -> tuple[dict[str, ModelShape], dict]:
    """Import each distinct model once into `out/shapes/` with the ShapeNet importer of
    rfdnet.data.shapes, and find its model-space box -> ({model key: ModelShape}, report).

    Shapes already imported are kept (the library's own resume); their boxes are cached in
    `out/cad_frames.json`. A model missing from ShapeNet or failing to import is in the report.
    """
    keys = sorted({m.key for m in models})
    if not keys:
        return {}, {"imported": 0, "existing": 0, "failed": {}}
    catalog = {item.name: item for item in shapenet_items(shapenet, sorted({k.split("/")[0] for k in keys}))}
    failed = {k: f"not in {shapenet}" for k in keys if k not in catalog}
    items = [catalog[k] for k in keys if k in catalog]
    result = import_library(out, items, workers=workers, config=config)
    failed.update({item.name: result.failed[item.shape_id] for item in items if item.shape_id in result.failed})

    cache_path = out / FRAMES_NAME
    cache = _read_json_dict(cache_path)
    todo = [item for item in items if item.name not in failed and item.shape_id not in cache]
    for item, frame, reason in parallel_map(_frame_task, todo, workers, "model boxes"):
        if reason is None:
            cache[item.shape_id] = {"center": frame.center.tolist(), "lengths": frame.lengths.tolist()}
        else:
            failed[item.name] = reason
    write_text(cache_path, json.dumps(dict(sorted(cache.items())), indent=1) + "\n")

    shapes = {
        item.name: ModelShape(item.shape_id, CadFrame(MODEL_AXES, np.asarray(cache[item.shape_id]["center"]),
                                                      np.asarray(cache[item.shape_id]["lengths"])))
        for item in items if item.name not in failed
    }
    report = {"imported": len(result.imported), "existing": len(result.skipped), "failed": dict(sorted(failed.items()))}
    return shapes, report


def _frame_task(item: ModelItem) -> tuple[ModelItem, CadFrame | None, str | None]:
    """Worker: the model-space box of a ShapeNet model, from the faces' vertices as the importer
    fits its unit box (the loader returns the mesh in canonical axes: back to model space first)."""
    try:
        mesh = item.load()
        return item, cad_frame(mesh.vertices[mesh.referenced_vertices] @ MODEL_AXES, MODEL_AXES), None
    except Exception as exc:  # the importer read it a moment ago; anything now is this model's fault
        return item, None, f"{exc.__class__.__name__}: {exc}"


def _read_json_dict(path: Path) -> dict:
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


@dataclass
class _SceneTask:
    scene_id: str
    files: ScanFiles
    annotation: ScanAnnotation
    shapes: dict[str, ModelShape]
    config: ScanNetConfig
    out: Path


def _convert_task(task: _SceneTask) -> tuple[str, dict | None, str | None]:
    """Worker: convert and save one scene -> (scene id, statistics, None) or (scene id, None, reason)."""
    try:
        scene, stats = convert_scene(task.files, task.annotation, task.shapes, task.config)
        save_scene(scene_path(task.out, task.scene_id), scene)
        return task.scene_id, stats, None
    except InputError as exc:
        return task.scene_id, None, str(exc)
    except Exception as exc:  # a scene that breaks in an unforeseen way must not stop the others
        return task.scene_id, None, f"{exc.__class__.__name__}: {exc}"


T = TypeVar("T")
R = TypeVar("R")


def parallel_map(fn: Callable[[T], R], tasks: list[T], workers: int, desc: str) -> Iterator[R]:
    """fn over tasks in `workers` processes (in this one when 1), results in task order, with a bar."""
    if workers == 1 or len(tasks) <= 1:
        results: Iterable[R] = map(fn, tasks)
        yield from tqdm(results, total=len(tasks), desc=desc, disable=None)
        return
    # Spawned, not forked: no copies of the parent's native thread pools (torch, BLAS) in the workers.
    with ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        yield from tqdm(pool.map(fn, tasks), total=len(tasks), desc=desc, disable=None)


def prepare_scannet(
    scans_dir: str | os.PathLike,
    scan2cad: str | os.PathLike,
    shapenet: str | os.PathLike,
    out: str | os.PathLike,
    workers: int = 1,
    config: ScanNetConfig = ScanNetConfig(),
) -> dict:
    """Convert ScanNet scans + Scan2CAD + ShapeNet into a dataset root `out`; returns the report.

    Resumable: existing shapes and scene files are kept. Scenes of the split list missing from
    `scans_dir` are absent from the splits; a scene with a missing or corrupt file is skipped with
    its reason in `out/prepare_report.json`, and so is a model whose shape fails to import.
    """
    scans_dir, shapenet, out = Path(scans_dir), Path(shapenet), Path(out)
    if not scans_dir.is_dir():
        raise InputError(f"{scans_dir}: no such directory (ScanNet scans/)")
    if not shapenet.is_dir():
        raise InputError(f"{shapenet}: no such directory (ShapeNetCore v2)")
    if workers < 1:
        raise InputError(f"workers must be >= 1, got {workers}")
    annotations = load_annotations(scan2cad)
    lists = split_lists(config.split_list)
    resumable_dir(out, ("meta.json", REPORT_NAME), "a converted ScanNet root")
    meta = read_meta(out) if (out / "meta.json").is_file() else {"source": SOURCE}
    if not isinstance(meta, dict) or meta.get("source") != SOURCE:
        raise InputError(f"{out}: a dataset root of another source; choose a new folder")
    params = {"scannet": str(scans_dir), "scan2cad": str(scan2cad), "shapenet": str(shapenet), **asdict(config)}
    write_meta(out, SOURCE, params)  # first: from here on the folder is this conversion's, to resume
    wanted = list(dict.fromkeys(s for split in SPLITS for s in lists[split]))
    present = [s for s in wanted if (scans_dir / s).is_dir()]
    outside = sorted(set(p.name for p in scans_dir.iterdir() if p.is_dir()) - set(wanted))
    skipped: dict[str, str] = {s: "no Scan2CAD annotation" for s in present if s not in annotations}
    scenes = [s for s in present if s in annotations]

    models = [m for s in scenes for m in annotations[s].models if m.class_id >= 0]
    shapes, shape_report = import_shapes(models, shapenet, out, workers, config.shapes)

    previous = _read_previous_report(out)
    details: dict[str, dict] = {}
    tasks = []
    for scene_id in scenes:
        if scene_path(out, scene_id).is_file():
            details[scene_id] = previous.get(scene_id, {})
            continue
        needed = {m.key: shapes[m.key] for m in annotations[scene_id].models if m.key in shapes}
        tasks.append(_SceneTask(scene_id, ScanFiles.of(scans_dir, scene_id), annotations[scene_id], needed, config, out))
    existing = len(details)
    for scene_id, stats, reason in parallel_map(_convert_task, tasks, workers, "scenes"):
        if reason is None:
            details[scene_id] = stats
        else:
            skipped[scene_id] = reason

    for split in SPLITS:
        write_split(out, split, [s for s in lists[split] if s in details])
    report = {
        "split_list": config.split_list,
        "splits": {split: sum(s in details for s in lists[split]) for split in SPLITS},
        "scenes": {"converted": len(details) - existing, "existing": existing, "skipped": len(skipped)},
        "objects": _object_totals(details.values()),
        "shapes": shape_report,
        "skipped": dict(sorted(skipped.items())),
        "absent": {split: [s for s in lists[split] if s not in present] for split in SPLITS},
        "outside_split_list": outside,
        "scene_details": dict(sorted(details.items())),
    }
    write_text(out / REPORT_NAME, json.dumps(report, indent=2) + "\n")
    print(summary_line(report, out), file=sys.stderr)
    return report


def _read_previous_report(out: Path) -> dict[str, dict]:
    details = _read_json_dict(out / REPORT_NAME).get("scene_details", {})
    return details if isinstance(details, dict) else {}


def _object_totals(details: Iterable[dict]) -> dict:
    totals = {"objects": 0, "matched": 0, "no_shape": 0, "not_upright": 0}
    classes = dict.fromkeys(CLASS_NAMES, 0)
    for stats in details:
        for key in totals:
            totals[key] += stats.get(key, 0)
        for name, count in stats.get("classes", {}).items():
            classes[name] += count
    return {**totals, "unmatched": totals["objects"] - totals["matched"], "classes": classes}


def summary_line(report: dict, out: Path) -> str:
    s, o, sh = report["scenes"], report["objects"], report["shapes"]
    absent = len({x for ids in report["absent"].values() for x in ids})
    return (
        f"prepare scannet: {s['converted']} scenes converted, {s['existing']} existing, "
        f"{s['skipped']} skipped, {absent} absent; {o['objects']} objects ({o['unmatched']} without "
        f"ScanNet instance); shapes {sh['imported']} imported, {sh['existing']} existing, "
        f"{len(sh['failed'])} failed; report {out / REPORT_NAME}"
    )
