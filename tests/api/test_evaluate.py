"""`rfdnet evaluate`: the metrics JSON of a tiny weights file, and a perfect prediction scoring 1."""

import json

import numpy as np
import pytest

from rfdnet.cli import main
from rfdnet.data.scene import load_shape_mesh
from rfdnet.detections import Detections
from rfdnet.eval.completion import scene_voxel_size
from rfdnet.eval.protocol import ScenePrediction
from rfdnet.geometry.transforms import place_mesh
from tests.api.test_api import write_dataset, write_tiny_weights

SECTIONS = {
    "detection": {"mAP@0.25", "mAP@0.5", "per_class"},
    "completion": {"mAP@0.25", "mAP@0.5", "per_class"},
    "reconstruction": {"iou_16", "iou_32", "iou_64", "chamfer_l1", "fscore"},
}


@pytest.fixture
def dataset(tmp_path):
    scenes = write_dataset(tmp_path / "data", num_scenes=2)
    write_tiny_weights(tmp_path / "w.safetensors")
    return tmp_path / "data", tmp_path / "w.safetensors", scenes


def _evaluate(tmp_path, data, weights, *extra):
    return main(["evaluate", "--data", str(data), "--weights", str(weights), "--resolution", "32",
                 "--out", str(tmp_path / "metrics.json"), *extra])


def _check_layout(metrics):
    for section, keys in SECTIONS.items():
        assert keys <= set(metrics[section]), section
        for key in keys - {"per_class"}:
            assert metrics[section][key] is None or 0.0 <= metrics[section][key] <= 1.0, (section, key)
        for per_class in metrics[section].get("per_class", {}).values():
            assert all(0.0 <= v <= 1.0 for v in per_class.values())
    for section in ("detection", "completion"):
        assert set(metrics[section]["per_class"]) == {"table", "chair"}


def test_evaluate_writes_every_metric(tmp_path, dataset, capsys, one_thread):
    data, weights, _ = dataset
    assert _evaluate(tmp_path, data, weights, "--ap-mode", "area") == 0
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["ap_mode"] == "area" and metrics["counts"]["scenes"] == 2
    assert metrics["protocol"] == "paper" and metrics["rules"]["completion_voxel_size_m"] == 0.047
    assert metrics["rules"]["completion_voxel_rule"] == "fixed 0.047 m"
    assert metrics["counts"]["gt_objects"] == 4
    _check_layout(metrics)
    printed = capsys.readouterr().out
    assert "mAP" in printed and "chair" in printed and "reconstruction" in printed and "F-score at 1%" in printed

    assert _evaluate(tmp_path, data, weights) == 2
    assert "exists; pass --force" in capsys.readouterr().err
    assert _evaluate(tmp_path, data, weights, "--max-scenes", "1", "--force", "--precision", "bf16") == 0
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["counts"]["scenes"] == 1 and metrics["precision"] == "bf16" and metrics["method"] == "weights"
    assert _evaluate(tmp_path, data, weights, "--max-scenes", "1", "--force", "--method", "paper") == 0
    assert json.loads((tmp_path / "metrics.json").read_text())["method"] == "paper"
    assert metrics["mesh_thresholds"] == {"table": 0.5, "chair": 0.5, "bookshelf": 0.5, "sofa": 0.5,
                                          "trash_bin": 0.5, "cabinet": 0.5, "display": 0.5, "bathtub": 0.5}
    _check_layout(metrics)


def _ground_truth_rows(data, scenes):
    """Per scene, Detections equal to its ground truth (placed GT meshes, score 1), one after another."""
    return iter([Detections(
        boxes=s.boxes, classes=s.box_classes.astype(np.int64), scores=np.ones(s.num_objects),
        detection_scores=np.ones(s.num_objects), proposals=np.arange(s.num_objects),
        meshes=[place_mesh(load_shape_mesh(data, sid), box) for sid, box in zip(s.shape_ids, s.boxes)],
    ) for s in scenes])


def test_ground_truth_predictions_score_one(tmp_path, dataset, monkeypatch, capsys):
    """The assembly itself: detections equal to the ground truth, with its placed meshes."""
    data, weights, scenes = dataset
    truths = _ground_truth_rows(data, scenes)

    def predict(network, inference, scene, index, decoder_dtype):
        truth = next(truths)
        return ScenePrediction(truth, truth, truth.boxes, scene_voxel_size(scene.points))

    monkeypatch.setattr("rfdnet.eval.protocol.predict_scene", predict)
    assert _evaluate(tmp_path, data, weights) == 0
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    _check_layout(metrics)
    for section in ("detection", "completion"):
        assert metrics[section]["mAP@0.25"] == metrics[section]["mAP@0.5"] == 1.0, section
    rec = metrics["reconstruction"]
    assert metrics["counts"]["reconstructed_objects"] == 4
    # Detection read after each box-moving step: the ground truth's boxes at every step here.
    assert list(metrics["detection_by_step"]) == ["detector", "box refiner", "mesh fit and floor snap"]
    assert all(step["mAP@0.5"] == 1.0 for step in metrics["detection_by_step"].values())
    assert min(rec["iou_16"], rec["iou_32"], rec["iou_64"]) > 0.99 and rec["fscore@0.02"] > 0.95
    assert rec["occupancy_iou"] > 0.99
    per_class = metrics["reconstruction_per_class"]
    assert set(per_class) == {"table", "chair"} and sum(v["objects"] for v in per_class.values()) == 4
    assert all(v["iou_32"] > 0.99 for v in per_class.values())
    # Two independent dense samplings of one surface: their spacing, not the mesh, keeps F@1% below 1.
    assert 0.9 < rec["fscore"] == rec["fscore@0.01"] <= 1.0
    assert rec["chamfer_l1"] < 0.01


def test_reference_protocol_voxelises_completion_by_each_scan_s_height(tmp_path, dataset, monkeypatch):
    """--protocol reference: completion voxels of each scan's z-extent / 46 (recorded), the same
    perfect score for the ground truth."""
    data, weights, scenes = dataset
    truths = _ground_truth_rows(data, scenes)

    def predict(network, inference, scene, index, decoder_dtype):
        truth = next(truths)
        return ScenePrediction(truth, truth, truth.boxes, scene_voxel_size(scene.points))  # the whole scan's

    monkeypatch.setattr("rfdnet.eval.protocol.predict_scene", predict)
    assert _evaluate(tmp_path, data, weights, "--protocol", "reference") == 0
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["protocol"] == "reference" and metrics["completion"]["mAP@0.5"] == 1.0
    expected = [scene_voxel_size(s.points) for s in scenes]
    assert metrics["rules"]["completion_voxel_size_m"] == pytest.approx(np.mean(expected))
    assert "z-extent / 46" in metrics["rules"]["completion_voxel_rule"]
    assert all(0.0 < v < 0.047 for v in expected)  # these little test rooms are lower than 2.2 m


def test_a_scene_s_meshes_are_dropped_once_it_is_scored(tmp_path, dataset, monkeypatch):
    """The evaluation holds one scene's meshes at a time, so a large split fits in memory. No
    gc.collect() here: the evaluation itself has to free the meshes' reference cycles."""
    import weakref

    data, weights, scenes = dataset
    alive = []
    truths = iter(scenes)

    def predict(network, inference, scene, index, decoder_dtype):
        alive.append(sum(ref() is not None for ref in refs))
        s = next(truths)
        meshes = [place_mesh(load_shape_mesh(data, sid), box) for sid, box in zip(s.shape_ids, s.boxes)]
        refs.extend(weakref.ref(m) for m in meshes)
        truth = Detections(s.boxes, s.box_classes.astype(np.int64), np.ones(s.num_objects), np.ones(s.num_objects),
                           np.arange(s.num_objects), meshes)
        return ScenePrediction(truth, truth, truth.boxes, scene_voxel_size(scene.points))

    refs = []
    monkeypatch.setattr("rfdnet.eval.protocol.predict_scene", predict)
    assert _evaluate(tmp_path, data, weights) == 0
    assert alive == [0, 0] and len(refs) == 4
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["completion"]["mAP@0.5"] == 1.0 and metrics["counts"]["reconstructed_objects"] == 4


def test_a_split_without_objects_is_a_one_line_error(tmp_path, dataset, capsys):
    from rfdnet.data.scene import Scene, save_scene, scene_path, write_split

    data, weights, _ = dataset
    floor = np.column_stack([np.random.default_rng(0).uniform(-2, 2, (3000, 2)), np.zeros(3000)])
    save_scene(scene_path(data, "empty"), Scene(floor, np.full(3000, -1), np.full(3000, -1), np.zeros((0, 7)), [], []))
    write_split(data, "val", ["empty"])
    assert main(["evaluate", "--data", str(data), "--split", "val", "--weights", str(weights)]) == 2
    err = capsys.readouterr().err.strip()
    assert "no ground-truth objects" in err and "\n" not in err


def test_evaluate_defaults_to_the_shipped_weights(tmp_path, dataset, monkeypatch, one_thread):
    data, weights, _ = dataset
    monkeypatch.setattr("rfdnet.api.DEFAULT_WEIGHTS", weights)
    out = tmp_path / "default.json"
    assert main(["evaluate", "--data", str(data), "--resolution", "32", "--max-scenes", "1", "--out", str(out)]) == 0
    assert json.loads(out.read_text())["counts"]["scenes"] == 1
