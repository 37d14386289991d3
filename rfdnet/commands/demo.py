"""`rfdnet demo`: a fresh synthetic room through the shipped RfD-Net, scored against its ground truth.

The room is built and scanned on the spot (a seed no training run used), so nothing is downloaded.
The outputs are those of `rfdnet infer` (detections.json, meshes/, scene.glb, render.png,
viewer.html) plus `scene.npz`, the room with its ground truth. The terminal gets the objects
found and the room's detection and completion AP (VOC07) against its ground-truth boxes and meshes.
"""

from __future__ import annotations

import dataclasses
import os
import time

import numpy as np

from rfdnet.api import DEFAULT_MESH_ERROR_MM, DEFAULT_SCORE_THRESHOLD, DetectedObject, check_mesh_error, load_model
from rfdnet.commands.infer import format_objects, write_outputs
from rfdnet.data.scene import Scene, save_scene
from rfdnet.data.synth.dataset import SynthConfig, generate_scene
from rfdnet.data.synth.furniture import ProceduralSource
from rfdnet.data.synth.sources import ObjectShape
from rfdnet.detections import Detections
from rfdnet.eval.ap import IOU_THRESHOLDS
from rfdnet.eval.completion import evaluate_completion
from rfdnet.eval.detection import evaluate_detections
from rfdnet.eval.matching import GroundTruth
from rfdnet.fileio import check_output_dir
from rfdnet.pipeline import simplified

DEMO_SEED = 20_261_214  # not a training seed: the demo room is one no model has seen (cli default)
DEMO_POINTS = 80_000  # a room scan as the paper's, subsampled by the model to its num_points
# The room is scored on every object above this score, as an evaluation would rank them; the low
# tail below it only extends the precision-recall curve past where the table stops.
SCORING_THRESHOLD = 0.05


def demo_room(seed: int = DEMO_SEED) -> tuple[Scene, list[ObjectShape]]:
    """The demo's synthetic room `seed`, procedural furniture, DEMO_POINTS points: -> (Scene, its
    shapes), as generate_scene gives them."""
    scene, shapes, _ = generate_scene(0, SynthConfig(num_scenes=1, seed=seed, num_points=DEMO_POINTS),
                                      ProceduralSource())
    return scene, shapes


def run_demo(out: str | os.PathLike, seed: int = DEMO_SEED, weights: str | os.PathLike | None = None,
             resolution: int | None = None, score_threshold: float = DEFAULT_SCORE_THRESHOLD,
             device: str = "cpu", force: bool = False, precision: str = "auto",
             mesh_error_mm: float = DEFAULT_MESH_ERROR_MM) -> dict:
    """Build and scan room `seed`, run the model (default: the shipped weights), write the outputs
    into `out` and print the objects and scores. -> {"objects": [DetectedObject], "scores": {...}}.

    scores: {"detection" | "completion": {"mAP@0.25", "mAP@0.5"}} (VOC07, this room only), on the
    full meshes. mesh_error_mm: the written meshes', as Predictor.predict's (0: full meshes).
    """
    start = time.perf_counter()
    check_output_dir(out, force)
    max_error = check_mesh_error(mesh_error_mm)
    model = load_model(weights, device, precision)
    scene, shapes = demo_room(seed)
    built = time.perf_counter()
    ranked = model.predict(scene.points, resolution=resolution, score_threshold=min(score_threshold, SCORING_THRESHOLD),
                           mesh_error_mm=0.0)
    predicted = time.perf_counter()
    scores = score_room(ranked, scene.boxes, scene.box_classes, [s.mesh for s in shapes])
    # Only the objects written are simplified, not the low tail that the scores rank.
    objects = [o for o in ranked if o.detection_score > score_threshold]
    if max_error > 0:
        objects = [o if o.mesh is None else dataclasses.replace(o, mesh=simplified(o.mesh, max_error)) for o in objects]
    finished = time.perf_counter()

    title = f"demo room (seed {seed}): {len(objects)} objects (detection score > {score_threshold:g})"
    write_outputs(out, force, f"synthetic room, seed {seed}", scene.points, objects, title,
                  extra=lambda folder: save_scene(folder / "scene.npz", scene))
    print(format_objects(objects))
    print(f"ground truth: {scene.num_objects} objects.  This room, AP VOC07 (11-point) over the objects "
          f"with detection scores > {SCORING_THRESHOLD:g}:")
    for task in ("detection", "completion"):
        print(f"  {task:<10}  mAP@0.25 {scores[task]['mAP@0.25']:.3f}  mAP@0.5 {scores[task]['mAP@0.5']:.3f}")
    print(f"room built and scanned in {built - start:.1f} s, network + meshes {predicted - built:.1f} s, "
          f"mesh simplification {finished - predicted:.1f} s; wrote {out}/ in {time.perf_counter() - start:.1f} s")
    return {"objects": objects, "scores": scores}


def score_room(objects: list[DetectedObject], boxes: np.ndarray, classes: np.ndarray, canonical_meshes: list
               ) -> dict[str, dict[str, float]]:
    """Detection and completion mAP (VOC07) of one room's objects against its ground truth, ranked by
    their detection scores and their scores.

    boxes: (G, 7), classes: (G,), canonical_meshes: the G ground-truth shapes in their unit boxes.
    """
    prediction = Detections.from_objects(objects)
    truth = GroundTruth.of_canonical(boxes, classes, canonical_meshes)
    # Detection ranks the detection scores, as rfdnet evaluate does; completion the objects' scores.
    boxes_only = dataclasses.replace(prediction, scores=prediction.detection_scores)
    detection = evaluate_detections([boxes_only], [truth], IOU_THRESHOLDS, "voc07")
    completion = evaluate_completion([prediction], [truth], IOU_THRESHOLDS, "voc07")
    return {name: {f"mAP@{t:g}": float(result[t]["mAP"]) for t in IOU_THRESHOLDS}
            for name, result in (("detection", detection), ("completion", completion))}

