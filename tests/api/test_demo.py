import json

import pytest

from rfdnet.cli import main
from rfdnet.data.scene import load_scene
from rfdnet.commands.demo import run_demo, score_room
from rfdnet.errors import InputError
from tests.api.test_api import write_tiny_weights


def test_demo_runs_the_model_on_a_fresh_room_and_refuses_to_overwrite(tmp_path, capsys, one_thread):
    weights, out = tmp_path / "w.safetensors", tmp_path / "demo"
    write_tiny_weights(weights)
    result = run_demo(out, seed=3, weights=weights, resolution=32)
    scene = load_scene(out / "scene.npz")
    assert len(scene.points) == 80_000 and scene.num_objects >= 3
    document = json.loads((out / "detections.json").read_text())
    # The tiny model calls every proposal a confident chair.
    assert len(document["objects"]) == len(result["objects"]) > 0
    assert {o["class"] for o in document["objects"]} == {"chair"}
    assert all((out / o["mesh"]).is_file() for o in document["objects"])
    for name in ("render.png", "scene.glb", "viewer.html"):
        assert (out / name).stat().st_size > 1000
    for task in ("detection", "completion"):
        assert set(result["scores"][task]) == {"mAP@0.25", "mAP@0.5"}
        assert all(0.0 <= v <= 1.0 for v in result["scores"][task].values())
    printed = capsys.readouterr().out
    assert "chair" in printed and "completion" in printed and "mAP@0.5" in printed
    with pytest.raises(InputError, match="--force"):
        run_demo(out, seed=3, weights=weights)
    assert main(["demo", "--out", str(out), "--weights", str(weights)]) == 2
    assert "--force" in capsys.readouterr().err


def test_a_room_scored_against_itself_is_perfect():
    import numpy as np
    import trimesh

    from rfdnet.api import DetectedObject
    from rfdnet.geometry.transforms import place_mesh

    boxes = np.array([[0.0, 0.0, 0.4, 1.0, 0.8, 0.8, 0.3], [2.0, 1.0, 0.5, 0.5, 0.5, 1.0, -1.0]])
    classes = np.array([0, 1])
    cube = trimesh.creation.box((1.0, 1.0, 1.0))
    objects = [DetectedObject("x", int(c), 0.9, b, place_mesh(cube, b), 0.9) for b, c in zip(boxes, classes)]
    scores = score_room(objects, boxes, classes, [cube, cube])
    assert scores["detection"] == {"mAP@0.25": 1.0, "mAP@0.5": 1.0}
    assert scores["completion"] == {"mAP@0.25": 1.0, "mAP@0.5": 1.0}
    # Only one of the two objects found: the missed class scores 0, so mAP is a half.
    half = score_room(objects[:1], boxes, classes, [cube, cube])
    assert half["detection"]["mAP@0.5"] == pytest.approx(0.5)


def test_the_room_ranks_boxes_by_detection_score_and_meshes_by_score():
    """A false positive above the true one by detection score but below it by (mesh-weighed) score:
    detection AP sees it first, completion AP last."""
    import numpy as np
    import trimesh

    from rfdnet.api import DetectedObject
    from rfdnet.geometry.transforms import place_mesh

    truth = np.array([[0.0, 0.0, 0.4, 1.0, 0.8, 0.8, 0.3]])
    stray = np.array([3.0, 2.0, 0.4, 1.0, 0.8, 0.8, 0.3])
    cube = trimesh.creation.box((1.0, 1.0, 1.0))
    objects = [DetectedObject("x", 0, 0.7, truth[0], place_mesh(cube, truth[0]), 0.8),
               DetectedObject("x", 0, 0.1, stray, place_mesh(cube, stray), 0.9)]
    scores = score_room(objects, truth, np.array([0]), [cube])
    assert scores["detection"]["mAP@0.5"] == pytest.approx(0.5)
    assert scores["completion"]["mAP@0.5"] == 1.0
