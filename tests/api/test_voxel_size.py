import numpy as np
import pytest

from rfdnet import pipeline
from rfdnet.cli import main
from rfdnet.config import InferenceConfig
from rfdnet.errors import InputError
from rfdnet.pipeline import upsampling_steps
from tests.api.test_api import write_dataset, write_tiny_weights


def test_upsampling_steps_give_each_object_the_grid_its_size_needs():
    boxes = np.zeros((3, 7))
    boxes[:, 3:6] = [[0.3, 0.2, 0.25], [2.0, 0.9, 0.8], [0.5, 1.2, 0.4]]  # a bin, a sofa, a chair
    full = InferenceConfig(mesh_resolution0=32, mesh_upsampling_steps=2)
    assert upsampling_steps(boxes, full).tolist() == [2, 2, 2]
    # 1 cm: the bin's 0.33 m of padded cube wants 33 cells (64^3), the others more than 128 (kept at 128^3).
    assert upsampling_steps(boxes, InferenceConfig(mesh_voxel_size=0.01)).tolist() == [1, 2, 2]
    # 2 cm: bin 16.5 cells (32^3), sofa 110 (128^3), chair 66 (128^3); 5 cm: 6.6, 44, 26.4 cells.
    assert upsampling_steps(boxes, InferenceConfig(mesh_voxel_size=0.02)).tolist() == [0, 2, 2]
    assert upsampling_steps(boxes, InferenceConfig(mesh_voxel_size=0.05)).tolist() == [0, 1, 0]
    with pytest.raises(InputError, match="mesh_voxel_size"):
        InferenceConfig(mesh_voxel_size=-0.01)


@pytest.fixture(scope="module")
def model_and_scan(tmp_path_factory):
    from rfdnet import load_model

    root = tmp_path_factory.mktemp("voxel")
    scene = write_dataset(root / "data", num_scenes=1)[0]
    write_tiny_weights(root / "w.safetensors")
    return load_model(root / "w.safetensors"), scene.points


def _faces(objects):
    return [len(o.mesh.faces) for o in objects]


def test_voxel_size_picks_between_the_grids_and_keeps_object_order(model_and_scan, monkeypatch, one_thread):
    model, points = model_and_scan
    coarse, fine = model.predict(points, resolution=32), model.predict(points, resolution=64)
    assert len(coarse) >= 2 and _faces(coarse) != _faces(fine)
    # A voxel larger than any object gives every object the first grid; a tiny one the finest allowed.
    assert _faces(model.predict(points, resolution=64, voxel_size=100.0)) == _faces(coarse)
    tiny = model.predict(points, resolution=64, voxel_size=1e-4)
    assert _faces(tiny) == _faces(fine)
    assert [o.box.tolist() for o in tiny] == [o.box.tolist() for o in fine]
    # Objects on different grids go through MISE in groups and come back in their own rows.
    monkeypatch.setattr(pipeline, "upsampling_steps", lambda boxes, inference: np.arange(len(boxes)) % 2)
    mixed = model.predict(points, resolution=64, voxel_size=0.01)
    by_box = {tuple(o.box.round(6)): len(o.mesh.faces) for o in mixed}
    first = {tuple(o.box.round(6)): n for o, n in zip(coarse, _faces(coarse))}
    second = {tuple(o.box.round(6)): n for o, n in zip(fine, _faces(fine))}
    assert set(by_box) == set(first) == set(second)
    assert all(n in (first[b], second[b]) for b, n in by_box.items())
    assert {n == first[b] for b, n in by_box.items()} == {True, False}
    for obj in mixed:  # each mesh sits in its own object's box
        np.testing.assert_allclose(obj.mesh.bounds.mean(0)[:2], obj.box[:2], atol=0.06)


def test_predict_extracts_meshes_as_the_weights_say(model_and_scan, monkeypatch, one_thread):
    """InferenceConfig.mesh_extraction reaches extract_meshes; --method paper gives MISE."""
    import dataclasses

    model, points = model_and_scan
    asked = []
    real = pipeline.extract_meshes
    monkeypatch.setattr(pipeline, "extract_meshes", lambda *a, **k: asked.append(k["method"]) or real(*a, **k))
    stored = model.network.config.inference
    try:
        model.network.config.inference = dataclasses.replace(stored, mesh_extraction="tracked")
        tracked = model.predict(points, resolution=64)
        model.predict(points, resolution=64, method="paper")
    finally:
        model.network.config.inference = stored
    assert asked == ["tracked", "mise"]
    assert tracked and all(o.mesh.is_watertight for o in tracked if o.mesh is not None)


@pytest.mark.parametrize("value", ["0", "-0.01", "nan", "inf", "fine"])
def test_infer_refuses_a_bad_voxel_size_in_one_line(tmp_path, capsys, value):
    with pytest.raises(SystemExit) as exit_info:
        main(["infer", str(tmp_path / "scan.ply"), "--out", str(tmp_path / "out"), "--voxel-size", value])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "voxel-size" in err
