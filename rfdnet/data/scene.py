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

from rfdnet.classes import CLASS_NAMES
from rfdnet.errors import InputError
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
    try:
        with np.load(path, allow_pickle=False) as data:
            missing = [k for k in keys if k not in data]
            if missing:
                raise InputError(f"{path}: missing arrays {', '.join(missing)}")
            return {k: data[k] for k in keys}
    except InputError:
        raise
    except Exception as exc:  # zip and format errors from a truncated or foreign file
        raise InputError(f"{path}: not a readable npz file ({exc.__class__.__name__})") from None


def load_scene(path: str | os.PathLike) -> Scene:
    """Read a scene file; a missing or malformed file raises InputError."""
    keys = ("points", "instance_ids", "semantic_ids", "boxes", "box_classes", "shape_ids")
    return Scene(**_load_npz(path, keys))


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
    """Read `shapes/<shape_id>.npz`; points come back as float32."""
    data = _load_npz(Path(root) / "shapes" / f"{shape_id}.npz", ("points", "occupancies", "surface"))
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
