"""The weights that ship with the package: present, small, loadable offline, and working."""

from pathlib import Path

import numpy as np

from rfdnet.config import config_from_stored, load_config
from rfdnet.weights import DEFAULT_WEIGHTS, read_metadata


def test_the_shipped_weights_are_a_small_safetensors_file_with_a_model_card():
    assert DEFAULT_WEIGHTS.is_file(), "rfdnet/weights/rfdnet-synth.safetensors must ship with the package"
    assert DEFAULT_WEIGHTS.stat().st_size < 10 * 2**20
    assert DEFAULT_WEIGHTS.with_suffix(".md").is_file(), "the model card sits beside the weights"
    meta = read_metadata(DEFAULT_WEIGHTS)
    # A trained detector and a trained shape branch (the last stage is a shape stage).
    assert meta["stages"][0] == "detection" and meta["stages"][-1] in ("completion", "joint", "refine")
    # The network of configs/cpu-small.yaml, as its last stage's config sets it.
    recipe = Path(__file__).resolve().parents[2] / "recipes" / "rfdnet-synth"
    last_stage = load_config(recipe / "completion-mixed3000.yaml")
    shipped = config_from_stored(meta["config"])
    assert shipped.detector == last_stage.detector and shipped.shape == last_stage.shape


def test_the_shipped_model_finds_furniture_in_a_fresh_room(one_thread):
    from rfdnet import load_model
    from rfdnet.data.synth.dataset import SynthConfig, generate_scene
    from rfdnet.data.synth.furniture import ProceduralSource
    from rfdnet.geometry.boxes import iou_3d

    scene, _, _ = generate_scene(0, SynthConfig(num_scenes=1, seed=424_242, num_points=40_000), ProceduralSource())
    objects = load_model().predict(scene.points, resolution=32)
    assert objects, "no object found in a furnished room"
    boxes = np.array([o.box for o in objects])
    overlaps = iou_3d(boxes, scene.boxes.astype(np.float64))
    same = (np.array([o.class_id for o in objects])[:, None] == scene.box_classes[None]) & (overlaps > 0.25)
    # Most objects are found with their class, and the most confident detections are right.
    assert same.any(axis=0).mean() >= 0.5, same.any(axis=0)
    assert same[:5].any(axis=1).mean() >= 0.6, same[:5].any(axis=1)
    assert all(o.mesh is None or (o.mesh.is_watertight and len(o.mesh.faces) > 100) for o in objects)
