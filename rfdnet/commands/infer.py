"""`rfdnet infer`: one scan in, its objects out, as files a user opens (contract).

The output folder holds `detections.json` (rfdnet.viz.export layout, `"input"` = the scan's path),
`meshes/<k>_<class>.ply` in the scene frame, `scene.glb` (scan + meshes), `render.png` (oblique
and top views) and `viewer.html` (offline, interactive). It appears whole or not at all.
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Callable

import numpy as np

from rfdnet.api import (DEFAULT_MESH_ERROR_MM, DEFAULT_SCORE_THRESHOLD, DetectedObject, check_mesh_error, load_model,
                        resolve_device)
from rfdnet.data.io import read_points
from rfdnet.fileio import atomic_output_dir, check_output_dir
from rfdnet.pipeline import check_method
from rfdnet.viz.export import write_detections_json, write_scene_glb
from rfdnet.viz.render import render_prediction
from rfdnet.viz.viewer import write_viewer

OUTPUT_FILES = ("detections.json", "scene.glb", "render.png", "viewer.html")


def run_infer(
    input_path: str | os.PathLike,
    out: str | os.PathLike,
    weights: str | os.PathLike | None = None,
    resolution: int | None = None,
    score_threshold: float = DEFAULT_SCORE_THRESHOLD,
    up: str = "z",
    scale: float | None = None,
    device: str = "cpu",
    force: bool = False,
    precision: str = "auto",
    voxel_size: float | None = None,
    mesh_error_mm: float = DEFAULT_MESH_ERROR_MM,
    shape_samples: int = 0,
    method: str = "weights",
) -> list[DetectedObject]:
    """Detect and reconstruct the objects of the scan at `input_path` into folder `out`.

    Everything a user can get wrong (output folder, device, scan file, weights) is checked before
    the network runs, and raises InputError. mesh_error_mm: as Predictor.predict's (0: full meshes);
    shape_samples: as Predictor.predict's (0: off), each object's `shape_uncertainty` in detections.json.
    method: as Predictor.predict's ("paper": the paper's test-time steps only).
    -> the objects, by descending score.
    """
    start = time.perf_counter()
    check_output_dir(out, force)
    resolve_device(device)
    check_mesh_error(mesh_error_mm)
    check_method(method)
    points = read_points(input_path, up=up, scale=scale)
    model = load_model(weights, device, precision)
    objects = model.predict(points, resolution=resolution, score_threshold=score_threshold, voxel_size=voxel_size,
                            mesh_error_mm=mesh_error_mm, shape_samples=shape_samples, method=method)
    title = f"{Path(input_path).name}: {len(objects)} objects (detection score > {score_threshold:g})"
    write_outputs(out, force, str(input_path), points, objects, title)
    print(format_objects(objects))
    print(f"{len(points)} points, {len(objects)} objects; wrote {out}/ "
          f"({', '.join(OUTPUT_FILES)}, meshes/) in {time.perf_counter() - start:.1f} s")
    return objects


def write_outputs(out: str | os.PathLike, force: bool, input_name: str, points: np.ndarray,
                  objects: list[DetectedObject], title: str, extra: Callable[[Path], None] | None = None) -> None:
    """The output folder of a prediction (OUTPUT_FILES and meshes/), written whole or not at all.

    extra: writes more files into the folder being built (its temporary path) before it appears.
    """
    with atomic_output_dir(out, force) as tmp:
        write_detections_json(tmp / "detections.json", input_name, objects)
        write_scene_glb(tmp / "scene.glb", points, [o.mesh for o in objects], [o.class_id for o in objects])
        render_prediction(points, np.array([o.box for o in objects]).reshape(-1, 7),
                          np.array([o.class_id for o in objects], dtype=np.int64), [o.mesh for o in objects],
                          tmp / "render.png", title=title)
        write_viewer(tmp / "viewer.html", points, objects, title=title)
        if extra is not None:
            extra(tmp)


def format_objects(objects: list[DetectedObject]) -> str:
    """The terminal table of a prediction: one row per object, its score and its detection score
    (and its shape uncertainty, when sampled)."""
    uncertain = any(obj.shape_uncertainty is not None for obj in objects)
    lines = [f"{'#':>3}  {'class':<10} {'score':>5} {'det.':>5}  {'centre (m)':<22} {'size (m)':<20} heading  "
             + ("unc.   " if uncertain else "") + "mesh"]
    for k, obj in enumerate(objects):
        centre = ", ".join(f"{v:5.2f}" for v in obj.box[:3])
        size = ", ".join(f"{v:4.2f}" for v in obj.box[3:6])
        faces = f"{len(obj.mesh.faces)} faces" if obj.mesh is not None else "none"
        spread = "" if not uncertain else ("  -    " if obj.shape_uncertainty is None else f"{obj.shape_uncertainty:5.2f}  ")
        lines.append(f"{k:>3}  {obj.class_name:<10} {obj.score:5.2f} {obj.detection_score:5.2f}  {centre:<22} {size:<20} "
                     f"{obj.box[6]:+.2f}    {spread}{faces}")
    return "\n".join(lines)
