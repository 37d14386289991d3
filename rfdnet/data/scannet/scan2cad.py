"""Scan2CAD annotations: which ShapeNet model sits where in each ScanNet scan, and its upright box.

`full_annotations.json` is a list with one entry per scan: `id_scan`, `trs` (the scan's pose in the
CAD "world" frame) and `aligned_models`, each with `catid_cad`, `id_cad` and its own `trs` placing the
model in that world. A `trs` is {translation, rotation (quaternion w, x, y, z), scale} and means
M = T @ R @ S. A model vertex v lands in the axis-aligned ScanNet scene at
axisAlignment @ inv(M_scan) @ M_model @ v.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from rfdnet.data.shapes.shapenet import SYNSET_CLASSES
from rfdnet.errors import InputError
from rfdnet.fileio import read_json
from rfdnet.geometry.transforms import wrap_angle


@dataclass
class CadModel:
    """One aligned ShapeNet model. to_world: (4, 4) its `trs` matrix, model -> Scan2CAD world."""

    catid: str
    id_cad: str
    to_world: np.ndarray

    @property
    def key(self) -> str:
        """`<synset>/<model id>`, the model's folder in ShapeNetCore v2."""
        return f"{self.catid}/{self.id_cad}"

    @property
    def class_id(self) -> int:
        """Class of the model's synset, -1 outside the 8 classes."""
        return SYNSET_CLASSES.get(self.catid, -1)


@dataclass
class ScanAnnotation:
    """A scan's Scan2CAD entry. scan_to_world: (4, 4) the scan's `trs` matrix."""

    scan_id: str
    scan_to_world: np.ndarray
    models: list[CadModel]


def trs_matrix(trs: dict) -> np.ndarray:
    """(4, 4) M = T @ R @ S of a Scan2CAD `trs` {translation (3,), rotation (w, x, y, z), scale (3,)}."""
    t = np.asarray(trs["translation"], dtype=np.float64).reshape(3)
    q = np.asarray(trs["rotation"], dtype=np.float64).reshape(4)
    s = np.asarray(trs["scale"], dtype=np.float64).reshape(3)
    if not np.all(np.isfinite(np.concatenate([t, q, s]))) or np.linalg.norm(q) == 0:
        raise ValueError(f"degenerate trs {trs}")
    matrix = np.eye(4)
    matrix[:3, :3] = Rotation.from_quat(q, scalar_first=True).as_matrix() * s
    matrix[:3, 3] = t
    return matrix


def load_annotations(path: str | os.PathLike) -> dict[str, ScanAnnotation]:
    """Read `full_annotations.json` -> {scan id: ScanAnnotation}; a missing or malformed file raises InputError."""
    path = Path(path)
    entries = read_json(path, missing="no such file (Scan2CAD full_annotations.json)")
    try:
        annotations = {}
        for entry in entries:
            models = [
                CadModel(catid=str(m["catid_cad"]), id_cad=str(m["id_cad"]), to_world=trs_matrix(m["trs"]))
                for m in entry["aligned_models"]
            ]
            annotations[entry["id_scan"]] = ScanAnnotation(entry["id_scan"], trs_matrix(entry["trs"]), models)
    except (ValueError, KeyError, TypeError) as exc:
        raise InputError(f"{path}: not a Scan2CAD annotation file ({exc.__class__.__name__}: {exc})") from None
    return annotations


@dataclass
class CadFrame:
    """Where a model's canonical box sits in its own model space.

    axes: (3, 3) rows = the model-space forward, left and up unit vectors (a rotation);
    center: (3,) the model's bounding-box centre; lengths: (3,) its extents along the three axes.
    """

    axes: np.ndarray
    center: np.ndarray
    lengths: np.ndarray


def cad_frame(vertices: np.ndarray, axes: np.ndarray) -> CadFrame:
    """The box frame of a model mesh: vertices (V, 3) in model space; axes (3, 3) as in CadFrame."""
    local = np.asarray(vertices, dtype=np.float64) @ np.asarray(axes, dtype=np.float64).T
    lo, hi = local.min(axis=0), local.max(axis=0)
    return CadFrame(axes=np.asarray(axes, dtype=np.float64), center=((lo + hi) / 2) @ axes, lengths=hi - lo)


def cad_box(model_to_scene: np.ndarray, frame: CadFrame) -> tuple[np.ndarray, float]:
    """The upright scene box of a placed model, and how far its up axis tilts from +Z.

    model_to_scene: (4, 4); frame: the model's CadFrame -> box (7,) `[cx, cy, cz, dx, dy, dz, heading]`,
    tilt in degrees. The box is exact when the tilt is 0; the heading is the yaw of the model's
    forward axis mapped into the scene, the lengths are the model's extents times the scales the
    transform applies along its forward, left and up axes.
    """
    linear = model_to_scene[:3, :3]
    center = linear @ frame.center + model_to_scene[:3, 3]
    mapped = frame.axes @ linear.T  # rows: forward, left, up in the scene, scaled
    scales = np.linalg.norm(mapped, axis=1)
    forward, up = mapped[0], mapped[2] / scales[2]
    heading = float(wrap_angle(np.arctan2(forward[1], forward[0])))
    tilt = float(np.degrees(np.arccos(np.clip(up[2], -1.0, 1.0))))
    return np.concatenate([center, frame.lengths * scales, [heading]]), tilt
