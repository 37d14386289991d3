"""The typed results of a prediction: `Detections` for a scene's rows, `DetectedObject` for one object.

The test-time pipeline (rfdnet.pipeline) makes Detections; the evaluation (rfdnet.eval), the API and
the viewer and exporters (rfdnet.viz) read them. Boxes are DESIGN.md's 7 numbers in the scene frame.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import trimesh

from rfdnet.classes import CLASS_NAMES, NUM_CLASSES


@dataclass
class DetectedObject:
    """One object of a prediction: class, score in [0, 1], box (7,) and mesh, both in the scene frame.

    mesh is None when the occupancy field of the object has no surface (nothing above its level).
    detection_score: objectness x class probability, what a score threshold applies to; score is
    the same, times the mesh's agreement with the object's points when the weights re-score
    (InferenceConfig.mesh_score_distance), and objects rank by it. box is the box that places the
    mesh: refined, fitted to the points and ended on the floor as the weights' InferenceConfig says.
    With shape samples (predict's shape_samples=K): shape_uncertainty in [0, 1], 1 - the mean
    pairwise IoU of K shapes decoded from the latent prior (rfdnet.mesh.hypotheses), and hypotheses,
    the meshes of those with a surface, placed like `mesh`; else None and [].
    """

    class_name: str
    class_id: int
    score: float
    box: np.ndarray
    mesh: trimesh.Trimesh | None
    detection_score: float
    shape_uncertainty: float | None = None
    hypotheses: list[trimesh.Trimesh] = field(default_factory=list)

    @classmethod
    def coerce(cls, obj: Any) -> "DetectedObject":
        """A DetectedObject from a mapping or an object (a DetectedObject too) with `class_id`,
        `score`, `box` (7,) and `mesh` (a Trimesh, (vertices, faces) or None), the prediction
        objects of DESIGN.md (contract): box float64, a mesh without faces None, `detection_score`
        `score` where not given. A bad box or class id raises ValueError."""
        get = obj.get if isinstance(obj, Mapping) else lambda key, default=None: getattr(obj, key, default)
        box = np.asarray(get("box"), dtype=np.float64).reshape(-1)
        if box.shape != (7,):
            raise ValueError(f"box must have 7 numbers, got {box.shape}")
        class_id = check_class_id(get("class_id"))
        score = float(get("score"))
        detection_score = get("detection_score")
        uncertainty = get("shape_uncertainty")
        return cls(CLASS_NAMES[class_id], class_id, score, box, as_mesh(get("mesh")),
                   score if detection_score is None else float(detection_score),
                   None if uncertainty is None else float(uncertainty),
                   [m for m in map(as_mesh, get("hypotheses") or []) if m is not None])


def check_class_id(value: Any) -> int:
    """`value` as a class id; ValueError outside 0..NUM_CLASSES-1."""
    class_id = int(value)
    if not 0 <= class_id < NUM_CLASSES:
        raise ValueError(f"class_id {class_id} outside 0..{NUM_CLASSES - 1}")
    return class_id


def as_mesh(mesh: trimesh.Trimesh | tuple[np.ndarray, np.ndarray] | None) -> trimesh.Trimesh | None:
    """A Trimesh, or (vertices (V, 3), faces (F, 3)), as a Trimesh; None or no faces -> None."""
    if mesh is not None and not isinstance(mesh, trimesh.Trimesh):
        vertices, faces = mesh
        mesh = trimesh.Trimesh(np.asarray(vertices), np.asarray(faces), process=False)
    return mesh if mesh is not None and len(mesh.faces) else None


@dataclass
class Detections:
    """One scene's detections, M rows.

    boxes (M, 7) float32; classes (M,) int64; scores (M,) float32, what rows rank by;
    detection_scores (M,) float32, objectness x class probability (equal to scores unless the
    pipeline re-scores by mesh agreement); proposals (M,) int64, the detector proposal of each row
    (per-class rows of one proposal share it, and its mesh). After meshing, meshes: M canonical
    meshes placed in the scene (an empty Trimesh where the field has no surface) and
    mesh_distances (M,) float32 metres, the mean distance from the object's points to its mesh
    (rfdnet.mesh.agreement); None before. With shape samples: shape_uncertainty (M,) float32 and
    hypotheses, per row its K placed sample meshes (DetectedObject); else None.
    """

    boxes: np.ndarray
    classes: np.ndarray
    scores: np.ndarray
    detection_scores: np.ndarray
    proposals: np.ndarray
    meshes: list[trimesh.Trimesh] | None = None
    mesh_distances: np.ndarray | None = field(default=None)
    shape_uncertainty: np.ndarray | None = None
    hypotheses: list[list[trimesh.Trimesh]] | None = None

    def __len__(self) -> int:
        return len(self.boxes)

    def select(self, index: np.ndarray) -> "Detections":
        """The rows `index` (ints in order, or a boolean mask) as new Detections."""
        index = np.flatnonzero(index) if np.asarray(index).dtype == bool else np.asarray(index, dtype=np.int64)
        return Detections(
            self.boxes[index], self.classes[index], self.scores[index], self.detection_scores[index],
            self.proposals[index], None if self.meshes is None else [self.meshes[i] for i in index],
            None if self.mesh_distances is None else self.mesh_distances[index],
            None if self.shape_uncertainty is None else self.shape_uncertainty[index],
            None if self.hypotheses is None else [self.hypotheses[i] for i in index],
        )

    def sorted_by_score(self) -> "Detections":
        """The rows by descending score, ties in their present order."""
        return self.select(np.argsort(-self.scores, kind="stable"))

    def with_boxes(self, boxes: np.ndarray) -> "Detections":
        """The same rows with other boxes (M, 7), stored as float32."""
        return replace(self, boxes=np.asarray(boxes, dtype=np.float32))

    def objects(self) -> list[DetectedObject]:
        """The rows as DetectedObjects, in order; an empty mesh (or none yet) is None."""
        meshes = self.meshes if self.meshes is not None else [None] * len(self)
        uncertainty = [None] * len(self) if self.shape_uncertainty is None else self.shape_uncertainty.tolist()
        hypotheses = [[]] * len(self) if self.hypotheses is None else self.hypotheses
        return [
            DetectedObject(CLASS_NAMES[int(c)], int(c), float(s), np.asarray(b, dtype=np.float64),
                           None if m is None or m.is_empty else m, float(d), u, [h for h in hs if not h.is_empty])
            for b, c, s, m, d, u, hs in zip(self.boxes, self.classes, self.scores, meshes, self.detection_scores,
                                            uncertainty, hypotheses)
        ]

    @classmethod
    def from_objects(cls, objects: list[DetectedObject]) -> "Detections":
        """DetectedObjects of one scan as Detections (float64 boxes and scores, as given); an object
        without a mesh gets an empty one, and proposals are the row numbers."""
        return cls(
            boxes=np.array([o.box for o in objects], dtype=np.float64).reshape(-1, 7),
            classes=np.array([o.class_id for o in objects], dtype=np.int64),
            scores=np.array([o.score for o in objects], dtype=np.float64),
            detection_scores=np.array([o.detection_score for o in objects], dtype=np.float64),
            proposals=np.arange(len(objects), dtype=np.int64),
            meshes=[trimesh.Trimesh() if o.mesh is None else o.mesh for o in objects],
        )
