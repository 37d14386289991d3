"""Scene and shape files of a dataset root (DESIGN.md, contract).

A dataset root holds `meta.json`, `splits/{train,val,test}.txt`, `scenes/<scene_id>.npz` and
`shapes/<shape_id>.npz` + `shapes/<shape_id>.ply`. Every data source (synthetic rooms, ScanNet)
writes exactly these files, and training and evaluation read only these.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from rfdnet.classes import CLASS_NAMES, NUM_CLASSES
from rfdnet.data.formats.npy import load_npz
from rfdnet.errors import InputError, first_line
from rfdnet.fileio import atomic_path, read_json, save_npz, write_text

FORMAT_VERSION = 1
SPLITS = ("train", "val", "test")


@dataclass
class Scene:
    """One scan with its ground truth.

    points: (N, 3) float32 scene frame; instance_ids: (N,) int32 row of `boxes` or -1;
    semantic_ids: (N,) int32 class id or -1; boxes: (K, 7) float32; box_classes: (K,) int32;
    shape_ids: (K,) str, the shape file of each object.
    """

    points: np.ndarray
    instance_ids: np.ndarray
    semantic_ids: np.ndarray
    boxes: np.ndarray
    box_classes: np.ndarray
    shape_ids: np.ndarray

    def __post_init__(self) -> None:
        self.points = np.asarray(self.points, dtype=np.float32).reshape(-1, 3)
        self.instance_ids = np.asarray(self.instance_ids, dtype=np.int32).reshape(-1)
        self.semantic_ids = np.asarray(self.semantic_ids, dtype=np.int32).reshape(-1)
        self.boxes = np.asarray(self.boxes, dtype=np.float32).reshape(-1, 7)
        self.box_classes = np.asarray(self.box_classes, dtype=np.int32).reshape(-1)
        self.shape_ids = np.asarray(self.shape_ids, dtype=str).reshape(-1)
        n, k = len(self.points), len(self.boxes)
        if not (len(self.instance_ids) == len(self.semantic_ids) == n):
            raise ValueError("points, instance_ids and semantic_ids differ in length")
        if not (len(self.box_classes) == len(self.shape_ids) == k):
            raise ValueError("boxes, box_classes and shape_ids differ in length")
        if k and self.instance_ids.max(initial=-1) >= k:
            raise ValueError("instance_ids index past the boxes")

    @property
    def num_objects(self) -> int:
        return len(self.boxes)


def save_scene(path: str | os.PathLike, scene: Scene) -> None:
    """Write `scenes/<id>.npz` atomically."""
    save_npz(
        path,
        points=scene.points,
        instance_ids=scene.instance_ids,
        semantic_ids=scene.semantic_ids,
        boxes=scene.boxes,
        box_classes=scene.box_classes,
        shape_ids=scene.shape_ids,
    )


def _load_npz(path: str | os.PathLike, keys: tuple[str, ...]) -> dict[str, np.ndarray]:
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such file")
    return load_npz(path, keys, "npz file")


# Per array of a scene or shape file: the numpy kinds it may have and its number of dimensions.
_SCENE_ARRAYS = {"points": ("fiu", 2), "instance_ids": ("iu", 1), "semantic_ids": ("iu", 1), "boxes": ("fiu", 2),
                 "box_classes": ("iu", 1), "shape_ids": ("US", 1)}
_SHAPE_ARRAYS = {"points": ("fiu", 2), "occupancies": ("biu", 1), "surface": ("fiu", 2)}


def _check_arrays(path: str | os.PathLike, data: dict[str, np.ndarray], spec: dict[str, tuple[str, int]]) -> None:
    """InputError for an array of the wrong kind or number of dimensions, or non-finite numbers."""
    for key, (kinds, ndim) in spec.items():
        array = data[key]
        if array.dtype.kind not in kinds or array.ndim != ndim:
            raise InputError(f"{path}: array {key} of {array.dtype} and shape {array.shape} is not what a "
                             f"{'scene' if 'boxes' in spec else 'shape'} file holds")
        if array.dtype.kind == "f" and not np.isfinite(array).all():
            raise InputError(f"{path}: array {key} holds NaN or infinite values")


def load_scene(path: str | os.PathLike) -> Scene:
    """Read a scene file; a missing or malformed file (arrays of the wrong type, shape or range)
    raises InputError."""
    data = _load_npz(path, tuple(_SCENE_ARRAYS))
    _check_arrays(path, data, _SCENE_ARRAYS)
    if data["points"].shape[1] != 3 or data["boxes"].shape[1] != 7:
        raise InputError(f"{path}: points of shape {data['points'].shape} and boxes of shape "
                         f"{data['boxes'].shape}; expected (N, 3) and (K, 7)")
    k = len(data["boxes"])
    for key, low, high in (("instance_ids", -1, k), ("semantic_ids", -1, NUM_CLASSES), ("box_classes", 0, NUM_CLASSES)):
        values = data[key]
        if len(values) and (values.min() < low or values.max() >= high):
            raise InputError(f"{path}: {key} outside [{low}, {high})")
    try:
        return Scene(**data)
    except (ValueError, TypeError) as exc:  # lengths that disagree, text that is not UTF-8
        raise InputError(f"{path}: {first_line(exc)}") from None


@dataclass
class ShapeSamples:
    """An object shape in its canonical frame (the unit box, DESIGN.md).

    points: (M, 3) occupancy queries in [-0.55, 0.55]^3; occupancies: (M,) bool;
    surface: (S, 3) float32 points on the surface.
    """

    points: np.ndarray
    occupancies: np.ndarray
    surface: np.ndarray


def save_shape(root: str | os.PathLike, shape_id: str, samples: ShapeSamples, mesh: trimesh.Trimesh) -> None:
    """Write `shapes/<shape_id>.npz` (float16 queries, bool labels) and `shapes/<shape_id>.ply`."""
    shapes = Path(root) / "shapes"
    with atomic_path(shapes / f"{shape_id}.ply") as tmp:
        mesh.export(tmp)
    save_npz(
        shapes / f"{shape_id}.npz",
        points=np.asarray(samples.points, dtype=np.float16),
        occupancies=np.asarray(samples.occupancies, dtype=bool),
        surface=np.asarray(samples.surface, dtype=np.float32),
    )


def load_shape(root: str | os.PathLike, shape_id: str) -> ShapeSamples:
    """Read `shapes/<shape_id>.npz`; points come back as float32. A missing or malformed file raises
    InputError."""
    path = Path(root) / "shapes" / f"{shape_id}.npz"
    data = _load_npz(path, tuple(_SHAPE_ARRAYS))
    _check_arrays(path, data, _SHAPE_ARRAYS)
    if data["points"].shape[1] != 3 or data["surface"].shape[1] != 3 or len(data["occupancies"]) != len(data["points"]):
        raise InputError(f"{path}: points {data['points'].shape}, occupancies {data['occupancies'].shape} and "
                         f"surface {data['surface'].shape}; expected (M, 3), (M,) and (S, 3)")
    return ShapeSamples(
        points=data["points"].astype(np.float32),
        occupancies=data["occupancies"].astype(bool),
        surface=data["surface"].astype(np.float32),
    )


def load_shape_mesh(root: str | os.PathLike, shape_id: str) -> trimesh.Trimesh:
    """The watertight canonical-frame mesh `shapes/<shape_id>.ply`."""
    path = Path(root) / "shapes" / f"{shape_id}.ply"
    if not path.is_file():
        raise InputError(f"{path}: no such file")
    return trimesh.load(path, force="mesh", process=False)


def write_meta(root: str | os.PathLike, source: str, params: dict) -> None:
    """Write `meta.json`: format version, class list and the generator / converter parameters."""
    meta = {"format_version": FORMAT_VERSION, "classes": list(CLASS_NAMES), "source": source, "params": params}
    write_text(Path(root) / "meta.json", json.dumps(meta, indent=2, sort_keys=True) + "\n")


def read_meta(root: str | os.PathLike) -> dict:
    path = Path(root) / "meta.json"
    if not path.is_file():
        raise InputError(f"{root}: not a dataset root (no meta.json)")
    return read_json(path)


def write_split(root: str | os.PathLike, split: str, scene_ids: list[str]) -> None:
    write_text(Path(root) / "splits" / f"{split}.txt", "".join(f"{s}\n" for s in scene_ids))


def read_split(root: str | os.PathLike, split: str) -> list[str]:
    """Scene ids of a split; an unknown split or a missing file raises InputError."""
    if split not in SPLITS:
        raise InputError(f"unknown split {split!r}; choose one of {', '.join(SPLITS)}")
    path = Path(root) / "splits" / f"{split}.txt"
    if not path.is_file():
        raise InputError(f"{path}: no such file")
    return [line.strip() for line in path.read_text().splitlines() if line.strip()]


def scene_path(root: str | os.PathLike, scene_id: str) -> Path:
    return Path(root) / "scenes" / f"{scene_id}.npz"
