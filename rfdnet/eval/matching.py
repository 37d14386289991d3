"""Ground truth of a scene and the matching of detections to it for the reconstruction table.

Table 3 (reconstruction) compares shapes, not rankings: each GT object with a same-class detection
at box IoU >= RECONSTRUCTION_MIN_IOU takes the highest-scoring one, and the two meshes are compared
in the canonical frames of their own boxes.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np
import trimesh

from rfdnet.data.scene import Scene, load_shape_mesh
from rfdnet.detections import Detections
from rfdnet.geometry.boxes import iou_3d
from rfdnet.geometry.transforms import canonical_mesh, place_mesh

RECONSTRUCTION_MIN_IOU = 0.5
RECONSTRUCTION_RULE = ("each GT object with a same-class detection at box IoU >= 0.5 takes the highest-scoring "
                       "one; meshes compared in the canonical frames of their own boxes")


@dataclass
class GroundTruth:
    """The G labelled objects of one scene: boxes (G, 7), classes (G,), their shapes' meshes placed in
    the scene by the boxes, and the shape ids (None where the shapes are not in a dataset root)."""

    boxes: np.ndarray
    classes: np.ndarray
    meshes: list[trimesh.Trimesh]
    shape_ids: list[str] | None = None

    @classmethod
    def of_scene(cls, data_root: str | os.PathLike, scene: Scene) -> "GroundTruth":
        """A scene file's ground truth, each shape of `data_root` placed by its box."""
        meshes = [place_mesh(load_shape_mesh(data_root, sid), box) for sid, box in zip(scene.shape_ids, scene.boxes)]
        return cls(scene.boxes, scene.box_classes, meshes, list(scene.shape_ids))

    @classmethod
    def of_canonical(cls, boxes: np.ndarray, classes: np.ndarray, canonical_meshes: list[trimesh.Trimesh]
                     ) -> "GroundTruth":
        """Objects given as canonical-frame meshes (G,) and their boxes (G, 7)."""
        return cls(boxes, classes, [place_mesh(mesh, box) for mesh, box in zip(canonical_meshes, boxes)])


def best_detections(prediction: Detections, truth: GroundTruth, min_iou: float) -> list[tuple[int, int, float]]:
    """For each GT object of one scene, the highest-scoring same-class detection at box IoU >= min_iou.

    -> [(GT index, detection index, their box IoU)] over the GT objects that have one.
    """
    if len(prediction.boxes) == 0 or len(truth.boxes) == 0:
        return []
    overlaps = iou_3d(np.asarray(prediction.boxes, np.float64), np.asarray(truth.boxes, np.float64))
    matches = []
    for g, class_id in enumerate(truth.classes):
        candidates = np.flatnonzero((np.asarray(prediction.classes) == class_id) & (overlaps[:, g] >= min_iou))
        if len(candidates) == 0:
            continue
        best = int(candidates[np.argmax(np.asarray(prediction.scores)[candidates])])
        matches.append((g, best, float(overlaps[best, g])))
    return matches


def matched_reconstructions(prediction: Detections, truth: GroundTruth) -> list[tuple[int, int, trimesh.Trimesh]]:
    """The reconstruction matching (RECONSTRUCTION_RULE) in one scene: -> [(GT index, detection index,
    the detection's mesh in its box's canonical frame)] over the matched GT objects."""
    return [(g, best, canonical_mesh(prediction.meshes[best], prediction.boxes[best]))
            for g, best, _ in best_detections(prediction, truth, RECONSTRUCTION_MIN_IOU)]
