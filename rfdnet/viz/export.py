"""Result files of `rfdnet infer`: detections.json, one PLY mesh per object, and scene.glb.

A prediction is a list of objects (DESIGN.md, contract): rfdnet.detections.DetectedObject, or a
mapping or an object with attributes `class_id`, `score`, `box` (7,) and `mesh`, a trimesh.Trimesh
or (vertices, faces) in the scene frame, or None (DetectedObject.coerce).
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import trimesh

from rfdnet.classes import CLASS_COLORS, CLASS_NAMES
from rfdnet.detections import DetectedObject, as_mesh, check_class_id
from rfdnet.fileio import atomic_path, write_text
from rfdnet.geometry.transforms import wrap_angle

DETECTIONS_VERSION = 1
MAX_GLB_POINTS = 200_000  # a GLB viewer stays responsive; the scan's look does not change
MESH_DIR = "meshes"

# glTF is Y up (spec, "Coordinate system and units"); the scene frame is Z up. The node transform
# (x, y, z) -> (x, z, -y) makes glTF viewers show the floor as the floor, while the stored vertices
# stay in scene coordinates.
Z_UP_TO_Y_UP = np.array([[1, 0, 0, 0], [0, 0, 1, 0], [0, -1, 0, 0], [0, 0, 0, 1]], dtype=np.float64)


def mesh_filename(index: int, class_id: int) -> str:
    """Mesh file of the `index`-th object, relative to the output folder: meshes/<k:02d>_<class>.ply."""
    return f"{MESH_DIR}/{index:02d}_{CLASS_NAMES[class_id]}.ply"


def class_colored(mesh: trimesh.Trimesh, class_id: int) -> trimesh.Trimesh:
    """A copy of `mesh` with every vertex in its class colour (RGBA uint8)."""
    rgba = np.append(np.round(CLASS_COLORS[class_id] * 255), 255).astype(np.uint8)
    return trimesh.Trimesh(
        mesh.vertices, mesh.faces, vertex_colors=np.tile(rgba, (len(mesh.vertices), 1)), process=False
    )


def write_detections_json(path: str | os.PathLike, input_name: str, objects: Sequence[Any]) -> dict:
    """Write detections.json at `path` and each object's mesh under `path`'s folder; -> the document.

    Layout (contract): {"version": 1, "input": input_name, "objects": [{"class": "chair",
    "class_id": 1, "score": 0.93, "box": {"center": [x, y, z], "size": [dx, dy, dz], "heading": h},
    "mesh": "meshes/00_chair.ply" or null}]}, in the order of `objects`; with shape samples each
    object also has "shape_uncertainty" (contract), a number in [0, 1]. Meshes are binary PLY in
    the scene frame, vertices coloured by class.
    """
    path = Path(path)
    entries = []
    for k, obj in enumerate(DetectedObject.coerce(o) for o in objects):
        mesh_name = None
        if obj.mesh is not None:
            mesh_name = mesh_filename(k, obj.class_id)
            with atomic_path(path.parent / mesh_name) as tmp:
                class_colored(obj.mesh, obj.class_id).export(tmp, file_type="ply")
        entries.append({
            "class": obj.class_name,
            "class_id": obj.class_id,
            "score": round(obj.score, 4),
            "box": {
                "center": [round(float(v), 4) for v in obj.box[:3]],
                "size": [round(float(v), 4) for v in obj.box[3:6]],
                "heading": round(float(wrap_angle(obj.box[6])), 4),
            },
            "mesh": mesh_name,
        })
        if obj.shape_uncertainty is not None:
            entries[-1]["shape_uncertainty"] = round(obj.shape_uncertainty, 4)
    document = {"version": DETECTIONS_VERSION, "input": str(input_name), "objects": entries}
    write_text(path, json.dumps(document, indent=2) + "\n")
    return document


def subsample(points: np.ndarray, max_points: int, seed: int = 0) -> np.ndarray:
    """At most `max_points` of `points`, drawn without replacement, in their original order.

    points: (N, C) -> (min(N, max_points), C). The same seed draws the same points.
    """
    if len(points) <= max_points:
        return points
    keep = np.random.default_rng(seed).choice(len(points), max_points, replace=False)
    return points[np.sort(keep)]


def thin(points: np.ndarray, cell: float, max_points: int, seed: int = 0) -> np.ndarray:
    """The first point of each `cell`-sized voxel of a scan, then at most `max_points` of those
    (subsample), in their original order: a scanner's dense near parts no longer crowd out the rest.

    points: (N, C), the first three columns in the unit of `cell` -> (M <= min(N, max_points), C).
    """
    keys = np.floor(np.asarray(points[:, :3], dtype=np.float64) / cell).astype(np.int64)
    _, first = np.unique(keys, axis=0, return_index=True)
    return subsample(points[np.sort(first)], max_points, seed)


def height_colors(points: np.ndarray) -> np.ndarray:
    """Grey by height, dark at the floor and light at the top. points: (N, 3) -> (N, 3) uint8."""
    z = points[:, 2]
    t = (z - z.min()) / max(float(np.ptp(z)), 1e-6)
    return np.repeat((255 * (0.35 + 0.5 * t))[:, None], 3, axis=1).astype(np.uint8)


def write_scene_glb(
    path: str | os.PathLike,
    points: np.ndarray,
    meshes: Sequence[trimesh.Trimesh | None],
    class_ids: Sequence[int],
) -> None:
    """One GLB of the input scan (grey points, subsampled to MAX_GLB_POINTS) and the object meshes
    coloured by class (None entries skipped).

    points: (N, 3) scene frame; meshes[i] in the scene frame has class class_ids[i]. Nodes are
    named "points" and "mesh:<k:02d>_<class>" and carry the Z-up -> Y-up transform of glTF.
    """
    if len(meshes) != len(class_ids):
        raise ValueError(f"{len(meshes)} meshes but {len(class_ids)} class ids")
    scene = trimesh.Scene()
    cloud = subsample(np.asarray(points, dtype=np.float32)[:, :3], MAX_GLB_POINTS)
    if len(cloud):
        scene.add_geometry(
            trimesh.PointCloud(cloud, colors=height_colors(cloud)), node_name="points", geom_name="points",
            transform=Z_UP_TO_Y_UP,
        )
    for k, (mesh, class_id) in enumerate(zip(meshes, class_ids)):
        mesh, class_id = as_mesh(mesh), check_class_id(class_id)
        if mesh is None:
            continue
        name = f"mesh:{k:02d}_{CLASS_NAMES[class_id]}"
        scene.add_geometry(class_colored(mesh, class_id), node_name=name, geom_name=name, transform=Z_UP_TO_Y_UP)
    with atomic_path(path) as tmp:
        tmp.write_bytes(scene.export(file_type="glb"))
