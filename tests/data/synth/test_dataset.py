import hashlib
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from rfdnet.cli import build_parser, main
from rfdnet.data.scene import load_shape, load_shape_mesh, load_scene, read_meta, read_split, scene_path
from rfdnet.data.synth.dataset import SynthConfig, generate_dataset, split_scenes
from rfdnet.data.synth.fusion import FusedConfig
from rfdnet.data.synth.scanner import ScannerConfig
from rfdnet.data.synth.tripod import TripodConfig
from rfdnet.errors import InputError
from tests.data.synth.test_room import BoxSource

SMALL = SynthConfig(num_scenes=2, seed=5, num_points=5000, scanner=ScannerConfig(views=12, width=80, height=60))


def _files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("synth") / "data"
    generate_dataset(root, SMALL, workers=1, source=BoxSource)
    return root


def test_writes_the_dataset_root(dataset):
    meta = read_meta(dataset)
    assert meta["source"] == "synth" and meta["params"]["seed"] == 5 and meta["params"]["num_points"] == 5000
    assert meta["params"]["scanner"]["views"] == 12 and "room" in meta["params"]
    ids = sorted(sum((read_split(dataset, s) for s in ("train", "val", "test")), []))
    assert ids == ["synth_00000", "synth_00001"]
    for sid in ids:
        scene = load_scene(scene_path(dataset, sid))
        assert len(scene.points) == 5000 and scene.num_objects >= 1
        assert np.array_equal(scene.semantic_ids[scene.instance_ids >= 0],
                              scene.box_classes[scene.instance_ids[scene.instance_ids >= 0]])
        assert np.all(scene.semantic_ids[scene.instance_ids < 0] == -1)
        assert set(np.unique(scene.instance_ids[scene.instance_ids >= 0])) == set(range(scene.num_objects))
        for k, shape_id in enumerate(scene.shape_ids):
            assert shape_id == f"{sid}_{k:02d}"
            samples = load_shape(dataset, shape_id)
            assert len(samples.points) == len(samples.occupancies) > 0
            assert load_shape_mesh(dataset, shape_id).is_watertight
        layout = json.loads((dataset / "layouts" / f"{sid}.json").read_text())
        assert [o["shape_id"] for o in layout["objects"]] == list(scene.shape_ids)
        assert np.allclose([o["box"] for o in layout["objects"]], scene.boxes, atol=1e-4)


# meta.json of SMALL as written before the sensor choice (commit be50c27): a default walk keeps it.
SMALL_META_SHA256 = "f199f8f01c0a4771ac36bf0006467af4c17d148a78914848787c4b5c7917bcb6"


def test_the_default_walk_records_no_sensor(dataset):
    params = read_meta(dataset)["params"]
    assert not {"sensor", "tripod", "fused"} & set(params)
    assert hashlib.sha256((dataset / "meta.json").read_bytes()).hexdigest() == SMALL_META_SHA256


@pytest.mark.parametrize("sensor, config", [
    ("tripod", {"tripod": TripodConfig(step=1.5, voxel=0.03)}),
    ("fused", {"fused": FusedConfig(voxel=0.05)}),
])
def test_other_sensors_record_themselves_and_repeat_their_bytes(tmp_path, sensor, config):
    small = replace(SMALL, sensor=sensor, **config)
    a, b = tmp_path / "a", tmp_path / "b"
    generate_dataset(a, small, workers=1, source=BoxSource)
    generate_dataset(b, small, workers=1, source=BoxSource)
    assert _files(a) == _files(b)
    params = read_meta(a)["params"]
    assert params["sensor"] == sensor and sensor in params
    assert not ({"tripod", "fused"} - {sensor}) & set(params)
    assert ("scanner" in params) == (sensor == "fused")  # the fused frames are the walk's
    scene = load_scene(scene_path(a, "synth_00000"))
    assert len(scene.points) == 5000 and scene.num_objects >= 1
    with pytest.raises(InputError, match="sensor"):  # another sensor is another dataset
        generate_dataset(a, replace(small, sensor="walk"), workers=1, source=BoxSource)


def test_an_unknown_sensor_is_refused(tmp_path):
    with pytest.raises(InputError, match="unknown sensor 'lidar'; choose one of walk, tripod, fused"):
        generate_dataset(tmp_path / "x", replace(SMALL, sensor="lidar"), workers=1, source=BoxSource)
    assert not (tmp_path / "x").exists()


def test_cli_sensor_flag():
    args = ["synth", "--out", "x", "--scenes", "1"]
    assert build_parser().parse_args(args).sensor == "walk"
    assert build_parser().parse_args([*args, "--sensor", "tripod"]).sensor == "tripod"


def test_same_seed_same_bytes_whatever_the_workers(dataset, tmp_path):
    again = tmp_path / "again"
    generate_dataset(again, SMALL, workers=2, source=BoxSource)
    assert _files(again) == _files(dataset)


def test_resume_skips_finished_scenes(dataset, tmp_path):
    root = tmp_path / "resume"
    generate_dataset(root, SMALL, workers=1, source=BoxSource)
    done, redo = scene_path(root, "synth_00000"), scene_path(root, "synth_00001")
    before = done.stat()
    redo.unlink()
    leftover = root / "shapes" / ".synth_00001_00.k2j4x9a_.tmp.npz"  # as a killed run leaves it
    leftover.write_bytes(b"half")
    generate_dataset(root, SMALL, workers=1, source=BoxSource)
    assert not leftover.exists()
    after = done.stat()  # an atomic rewrite would be a new inode
    assert (after.st_ino, after.st_mtime_ns) == (before.st_ino, before.st_mtime_ns)
    assert _files(root) == _files(dataset)


def test_other_parameters_are_refused(dataset):
    with pytest.raises(InputError, match="seed"):
        generate_dataset(dataset, replace(SMALL, seed=6), workers=1, source=BoxSource)
    with pytest.raises(InputError, match="shape_source"):
        generate_dataset(dataset, SMALL, workers=1)


def test_refuses_a_folder_that_is_not_a_dataset(tmp_path):
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(InputError, match="not empty"):
        generate_dataset(tmp_path, SMALL, workers=1, source=BoxSource)


def test_splits_partition_the_scenes():
    splits = split_scenes(20, 3, (0.7, 0.2, 0.1))
    assert [len(splits[s]) for s in ("train", "val", "test")] == [14, 4, 2]
    assert sorted(sum(splits.values(), [])) == [f"synth_{i:05d}" for i in range(20)]
    assert split_scenes(20, 3, (0.7, 0.2, 0.1)) == splits
    assert split_scenes(20, 4, (0.7, 0.2, 0.1)) != splits
    assert split_scenes(7, 0, (0.0, 0.0, 1.0)) == {"train": [], "val": [], "test": [f"synth_{i:05d}" for i in range(7)]}


def test_cli_synth_all_in_test(tmp_path):
    root = tmp_path / "cli"
    code = main(["synth", "--out", str(root), "--scenes", "2", "--points", "3000", "--split-fractions", "0,0,1"])
    assert code == 0
    assert read_split(root, "test") == ["synth_00000", "synth_00001"]
    assert read_split(root, "train") == [] and read_split(root, "val") == []
    scene = load_scene(scene_path(root, "synth_00001"))  # real procedural furniture
    assert len(scene.points) == 3000 and scene.num_objects >= 1


def _exit_code(argv: list[str]) -> int:
    """The CLI's exit code: returned for InputError, raised by argparse for bad flags."""
    try:
        return main(argv)
    except SystemExit as exc:
        return exc.code


@pytest.mark.parametrize("args", [
    ["--scenes", "0"],
    ["--scenes", "2", "--split-fractions", "1,1"],
    ["--scenes", "2", "--points", "-5"],
    ["--scenes", "2", "--cad-fraction", "2"],
    ["--scenes", "2", "--shape-library", "/nonexistent/library"],
    ["--scenes", "2", "--sensor", "lidar"],
])
def test_cli_bad_arguments_exit_2_with_one_line(tmp_path, capsys, args):
    assert _exit_code(["synth", "--out", str(tmp_path / "x"), *args]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "error" in err


@pytest.mark.parametrize("where", ["file", "under_a_file"])
def test_cli_unusable_out_exit_2_with_one_line(tmp_path, capsys, where):
    blocker = tmp_path / "plain.txt"
    blocker.write_text("not a folder")
    out = blocker if where == "file" else blocker / "data"
    assert _exit_code(["synth", "--out", str(out), "--scenes", "1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(out) in err
