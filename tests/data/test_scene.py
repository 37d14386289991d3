import numpy as np
import pytest
import trimesh

from rfdnet.data.scene import (
    Scene, ShapeSamples, load_scene, load_shape, load_shape_mesh, read_split, save_scene, save_shape,
    write_split,
)
from rfdnet.errors import InputError


def _scene(rng):
    n, k = 500, 3
    return Scene(
        points=rng.normal(size=(n, 3)),
        instance_ids=rng.integers(-1, k, size=n),
        semantic_ids=rng.integers(-1, 8, size=n),
        boxes=rng.uniform(0.2, 1.0, size=(k, 7)),
        box_classes=[0, 3, 7],
        shape_ids=["a_00", "a_01", "a_02"],
    )


def test_scene_round_trip_keeps_contract_dtypes(tmp_path):
    scene = _scene(np.random.default_rng(0))
    save_scene(tmp_path / "s.npz", scene)
    back = load_scene(tmp_path / "s.npz")
    assert back.points.dtype == np.float32 and back.boxes.dtype == np.float32
    assert back.instance_ids.dtype == np.int32 and back.box_classes.dtype == np.int32
    np.testing.assert_array_equal(back.points, scene.points)
    np.testing.assert_array_equal(back.shape_ids, scene.shape_ids)
    assert not list(tmp_path.glob(".*tmp*")), "temporary files left behind"


def test_scene_rejects_inconsistent_arrays():
    with pytest.raises(ValueError):
        Scene(np.zeros((3, 3)), [0, 0], [0, 0, 0], np.zeros((1, 7)), [0], ["x"])
    with pytest.raises(ValueError):
        Scene(np.zeros((2, 3)), [0, 5], [0, 0], np.zeros((1, 7)), [0], ["x"])


def test_truncated_or_missing_scene_is_an_input_error(tmp_path):
    save_scene(tmp_path / "s.npz", _scene(np.random.default_rng(1)))
    data = (tmp_path / "s.npz").read_bytes()
    (tmp_path / "t.npz").write_bytes(data[: len(data) // 2])
    with pytest.raises(InputError, match="not a readable npz"):
        load_scene(tmp_path / "t.npz")
    with pytest.raises(InputError, match="no such file"):
        load_scene(tmp_path / "missing.npz")


def test_shape_round_trip(tmp_path):
    mesh = trimesh.creation.box((1, 1, 1))
    pts = np.random.default_rng(2).uniform(-0.55, 0.55, size=(100, 3))
    samples = ShapeSamples(pts, np.all(np.abs(pts) <= 0.5, axis=1), pts[:10])
    save_shape(tmp_path, "s0", samples, mesh)
    back = load_shape(tmp_path, "s0")
    np.testing.assert_allclose(back.points, pts, atol=1e-3)  # float16 storage
    np.testing.assert_array_equal(back.occupancies, samples.occupancies)
    assert load_shape_mesh(tmp_path, "s0").is_watertight


def test_splits(tmp_path):
    write_split(tmp_path, "val", ["b", "a"])
    assert read_split(tmp_path, "val") == ["b", "a"]
    with pytest.raises(InputError):
        read_split(tmp_path, "holdout")


def test_corrupt_meta_json_is_an_input_error(tmp_path):
    from rfdnet.data.scene import read_meta

    (tmp_path / "meta.json").write_text("{not json")
    with pytest.raises(InputError, match="not valid JSON"):
        read_meta(tmp_path)
