"""`rfdnet tune`: each subcommand on a tiny dataset with tiny weights, its choice, its weights file,
and bad input as one line with exit code 2."""

import dataclasses

import numpy as np
import pytest
import trimesh

from rfdnet.api import load_model
from rfdnet.cli import main
from rfdnet.data.scene import load_scene, load_shape_mesh, scene_path
from rfdnet.detections import Detections
from rfdnet.eval.completion import scene_voxel_size
from rfdnet.eval.protocol import ScenePrediction
from rfdnet.eval.tuning import predicted_meshes
from rfdnet.geometry.transforms import place_mesh
from rfdnet.pipeline import at_resolution
from rfdnet.weights import load_weights
from tests.api.test_api import write_dataset, write_tiny_weights


@pytest.fixture
def dataset(tmp_path):
    """Two validation rooms (a table and a chair each), an empty test split, tiny weights."""
    scenes = write_dataset(tmp_path / "data", num_scenes=2, split="val")
    write_tiny_weights(tmp_path / "w.safetensors")
    return tmp_path / "data", tmp_path / "w.safetensors", scenes


def run(argv: list[str]) -> int:
    """main's exit code, argparse's own exits included."""
    try:
        return main(argv)
    except SystemExit as exc:
        return exc.code


def _tune(command, data, weights, out, *extra):
    return run(["tune", command, "--data", str(data), "--weights", str(weights), "--resolution", "32",
                "--out", str(out), *extra])


def _chosen(printed: str) -> float:
    """The value of the "chosen X; wrote PAGE" line."""
    line = next(line for line in printed.splitlines() if line.startswith("chosen "))
    return float(line.split()[1].rstrip(",;"))


@pytest.mark.parametrize("command, flag, values, field", [
    ("score-distance", "--scales", "0.05,0", "mesh_score_distance"),
    ("floor-snap", "--distances", "0.1,0", "floor_snap_distance"),
])
def test_a_choice_runs_on_tiny_weights_and_writes_its_page_and_weights(tmp_path, dataset, capsys, one_thread,
                                                                       command, flag, values, field):
    data, weights, _ = dataset
    out, written = tmp_path / "page.md", tmp_path / "tuned.safetensors"
    assert _tune(command, data, weights, out, flag, values, "--choose-scenes", "1",
                 "--write-weights", str(written)) == 0
    printed = capsys.readouterr().out
    assert "1/2 room0" in printed and "2/2 room1" in printed
    page = out.read_text()
    assert page.startswith("# The ") and f"`rfdnet tune {command} --weights {weights} --data {data} --split val " \
                                           f"--max-scenes 60 --choose-scenes 1 --resolution 32 {flag} {values} --out {out}`" in page
    assert "| rooms 1-1 | rooms 2-2 | all 2 |" in page and "(chosen)" in page
    chosen = _chosen(printed)
    assert f"--{field.replace('_', '-')} {chosen:g}`" in page
    tuned, original = load_weights(written), load_weights(weights)
    assert tuned.config.inference == dataclasses.replace(original.config.inference, **{field: chosen})
    assert all(np.array_equal(v, original.state_dict()[k]) for k, v in tuned.state_dict().items())
    # Once written, an output stays unless --force.
    assert _tune(command, data, weights, out, flag, values, "--choose-scenes", "1") == 2
    assert "exists; pass --force" in capsys.readouterr().err


def _placed_truth(data, scene, factors: dict[int, float]) -> Detections:
    """The scene's ground truth as a prediction, each canonical mesh scaled by its class's factor."""
    meshes = []
    for sid, box, class_id in zip(scene.shape_ids, scene.boxes, scene.box_classes):
        mesh = load_shape_mesh(data, sid)
        scaled = trimesh.Trimesh(mesh.vertices * factors[int(class_id)], mesh.faces, process=False)
        meshes.append(place_mesh(scaled, box))
    n = scene.num_objects
    return Detections(np.asarray(scene.boxes, np.float64), scene.box_classes.astype(np.int64), np.ones(n), np.ones(n),
                      np.arange(n), meshes)


def test_mesh_threshold_chooses_the_level_of_the_best_iou_overall_and_per_class(tmp_path, dataset, monkeypatch,
                                                                                  capsys):
    """Meshes whose size follows the iso-level: tables exact at 0.7, chairs at 0.5 and worse away from it."""
    data, weights, _ = dataset
    levels = []

    def predict(network, inference, scene, score_threshold, decoder_dtype):
        assert inference.mesh_class_thresholds == () and score_threshold == 0.5
        t = inference.mesh_threshold
        levels.append(t)
        return _placed_truth(data, scene, {0: 1 - 0.25 * abs(t - 0.7), 1: 1 - 1.5 * abs(t - 0.5)})

    monkeypatch.setattr("rfdnet.eval.tuning.predicted_meshes", predict)
    out, written = tmp_path / "mesh_threshold.md", tmp_path / "tuned.safetensors"
    assert _tune("mesh-threshold", data, weights, out, "--thresholds", "0.3,0.5,0.7", "--write-weights",
                 str(written)) == 0
    assert levels == [0.3, 0.3, 0.5, 0.5, 0.7, 0.7]  # every room at every level
    per_class = [0.7, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5]
    assert f"chosen 0.5, per class {per_class}; wrote {out}" in capsys.readouterr().out
    page = out.read_text()
    assert page.startswith("# The mesh threshold, chosen on validation\n\n`rfdnet tune mesh-threshold --weights ")
    assert f"--resolution 32 --thresholds 0.3,0.5,0.7 --out {out}` (" in page
    assert "| threshold | IoU 32³ | matched | table (2) | chair (2) |" in page and "| 0.5 (chosen) |" in page
    assert "--mesh-threshold 0.5 --class-mesh-thresholds 0.7,0.5,0.5,0.5,0.5,0.5,0.5,0.5`" in page
    inference = load_weights(written).config.inference
    assert inference.mesh_threshold == 0.5 and inference.class_thresholds() == tuple(per_class)


def test_score_distance_weighs_a_far_false_positive_down(tmp_path, dataset, monkeypatch, capsys):
    """A confident detection far from its points loses to the true ones once scores are weighed."""
    data, weights, _ = dataset

    def predict(network, inference, scene, index, decoder_dtype):
        assert inference.mesh_score_distance == 0.0  # one pass, detection scores unweighed
        truth = _placed_truth(data, scene, {0: 1.0, 1: 1.0})
        ghost = truth.meshes[0].copy()
        ghost.apply_translation([5.0, 0.0, 0.0])
        meshed = Detections(np.vstack([truth.boxes, truth.boxes[:1]]), np.append(truth.classes, truth.classes[0]),
                            np.array([0.6, 0.6, 0.9]), np.array([0.6, 0.6, 0.9]), np.arange(3),
                            [*truth.meshes, ghost], np.array([0.01, 0.01, 0.5], np.float32))
        return ScenePrediction(meshed, meshed, meshed.boxes, scene_voxel_size(scene.points))

    monkeypatch.setattr("rfdnet.eval.tuning.predict_scene", predict)
    out, written = tmp_path / "page.md", tmp_path / "tuned.safetensors"
    assert _tune("score-distance", data, weights, out, "--scales", "0,0.05", "--write-weights", str(written)) == 0
    assert _chosen(capsys.readouterr().out) == 0.05
    page = out.read_text()
    # The 2 rooms all choose (--choose-scenes 24): none is left to check.
    assert "| scale (m) | rooms 1-2 | no rooms left | all 2 |" in page
    assert "| 0 (detection scores) | 0.750 / 0.750 |  | 0.750 / 0.750 |" in page
    assert "| 0.05 (chosen) | 1.000 / 1.000 |  | 1.000 / 1.000 |" in page
    assert load_weights(written).config.inference.mesh_score_distance == 0.05


def test_mesh_threshold_meshes_as_predict_does(dataset, one_thread):
    data, weights, scenes = dataset
    model = load_model(weights)
    scene = load_scene(scene_path(data, "room0"))
    meshed = predicted_meshes(model.network, at_resolution(model.inference, 32), scene, 0.5, model.decoder_dtype)
    objects = [o for o in model.predict(scene.points, resolution=32) if o.mesh is not None]
    assert len(meshed) == len(objects) > 0
    np.testing.assert_array_equal(meshed.boxes, [o.box for o in objects])
    np.testing.assert_array_equal(meshed.scores, [o.score for o in objects])
    assert all(np.array_equal(m.vertices, o.mesh.vertices) for m, o in zip(meshed.meshes, objects))


def test_mesh_threshold_on_weights_that_match_nothing_is_one_line(tmp_path, dataset, capsys, one_thread):
    data, weights, _ = dataset
    out = tmp_path / "page.md"
    assert _tune("mesh-threshold", data, weights, out, "--thresholds", "0.5", "--max-scenes", "1") == 2
    err = capsys.readouterr().err
    assert err.startswith("rfdnet tune mesh-threshold: error: ") and "was matched" in err and err.count("\n") == 1
    assert not out.exists()


@pytest.mark.parametrize("command, extra, message", [
    ("mesh-threshold", ["--weights", "missing.safetensors"], "no such weights file"),
    ("score-distance", ["--weights", "missing.safetensors"], "no such weights file"),
    ("floor-snap", ["--weights", "missing.safetensors"], "no such weights file"),
    ("floor-snap", ["--data", "nowhere"], "no such file"),
    ("score-distance", ["--split", "test"], "has no scenes"),
    ("floor-snap", ["--distances", "0,-1"], "--distances: each must be a finite number >= 0"),
    ("score-distance", ["--scales", "0,far"], "--scales: expected comma-separated numbers"),
    ("mesh-threshold", ["--thresholds", "0.5,1"], "--thresholds: each must be in (0, 1)"),
    ("mesh-threshold", ["--thresholds", "0.5,nan"], "--thresholds: each must be in (0, 1)"),
    # flags argparse itself refuses: one line too, not its usage block
    ("floor-snap", ["--max-scenes", "many"], "expected a positive integer"),
    ("score-distance", ["--choose-scenes", "0"], "expected a positive integer"),
    ("mesh-threshold", ["--resolution", "48"], "invalid choice"),
    ("floor-snap", ["--split", "everything"], "invalid choice"),
])
def test_bad_input_is_one_line_and_exit_2(tmp_path, dataset, capsys, command, extra, message):
    data, weights, _ = dataset
    argv = ["tune", command, "--data", str(data), "--weights", str(weights), "--out", str(tmp_path / "page.md")]
    assert run(argv + extra) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"rfdnet tune {command}: error: ") and message in err, err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert not (tmp_path / "page.md").exists()


def test_outputs_are_refused_before_any_work(tmp_path, dataset, capsys):
    data, weights, _ = dataset
    page, written = tmp_path / "page.md", tmp_path / "tuned.safetensors"
    for existing in (page, written):
        existing.write_text("mine")
        assert _tune("floor-snap", data, weights, page, "--write-weights", str(written)) == 2
        err = capsys.readouterr().err
        assert err == f"rfdnet tune floor-snap: error: {existing}: exists; pass --force to overwrite\n"
        assert existing.read_text() == "mine"
        existing.unlink()
    assert _tune("score-distance", data, weights, page, "--write-weights", str(page)) == 2
    assert "named by both --out and --write-weights" in capsys.readouterr().err
    assert _tune("mesh-threshold", data, weights, page, "--write-weights", str(tmp_path)) == 2
    assert "is a folder" in capsys.readouterr().err
    assert not page.exists() and not written.exists()
