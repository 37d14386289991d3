"""`rfdnet infer` end to end: a synthetic scan and a tiny weights file in, the result folder out."""

import json

import numpy as np
import pytest
import torch
import trimesh

from rfdnet.cli import main
from rfdnet.classes import CLASS_NAMES
from tests.api.test_api import CONFIDENT_CLASS, write_dataset, write_tiny_weights


@pytest.fixture
def scan(tmp_path):
    """A PLY scan of a synthetic room, and a tiny weights file."""
    scene = write_dataset(tmp_path / "data", num_scenes=1)[0]
    trimesh.PointCloud(scene.points).export(tmp_path / "room.ply")
    write_tiny_weights(tmp_path / "w.safetensors")
    return tmp_path / "room.ply", tmp_path / "w.safetensors"


def test_infer_writes_every_output(tmp_path, scan, capsys, one_thread):
    ply, weights = scan
    out = tmp_path / "result"
    assert main(["infer", str(ply), "--out", str(out), "--weights", str(weights), "--resolution", "32"]) == 0
    for name in ("detections.json", "scene.glb", "render.png", "viewer.html"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    doc = json.loads((out / "detections.json").read_text())
    assert doc["version"] == 1 and doc["input"] == str(ply) and doc["objects"]
    for entry in doc["objects"]:
        assert set(entry) == {"class", "class_id", "score", "box", "mesh"}
        assert entry["class_id"] == CONFIDENT_CLASS and entry["class"] == CLASS_NAMES[CONFIDENT_CLASS]
        assert set(entry["box"]) == {"center", "size", "heading"} and 0.5 < entry["score"] <= 1.0
        mesh = trimesh.load(out / entry["mesh"], force="mesh")
        # Scene frame: the mesh surrounds its box's centre.
        np.testing.assert_allclose(mesh.bounds.mean(0), entry["box"]["center"], atol=0.06)
    assert sorted(p.name for p in (out / "meshes").iterdir()) == sorted(
        e["mesh"].split("/")[1] for e in doc["objects"])
    glb = trimesh.load(out / "scene.glb")
    assert "points" in glb.graph.nodes and len(glb.geometry) == 1 + len(doc["objects"])
    printed = capsys.readouterr().out
    assert printed.count(CLASS_NAMES[CONFIDENT_CLASS]) >= len(doc["objects"]) and str(out) in printed

    # An existing result stays unless --force; with it, the folder is replaced.
    (out / "marker").write_text("old")
    assert main(["infer", str(ply), "--out", str(out), "--weights", str(weights), "--resolution", "32"]) == 2
    assert "exists; pass --force" in capsys.readouterr().err and (out / "marker").exists()
    assert main(["infer", str(ply), "--out", str(out), "--weights", str(weights), "--resolution", "32",
                 "--score-threshold", "1", "--force"]) == 0
    assert not (out / "marker").exists()
    assert json.loads((out / "detections.json").read_text())["objects"] == []


@pytest.mark.parametrize("case, message", [
    ("missing", "no such file"),
    ("extension", "room.foo"),
    ("weights", "no such weights file"),
    ("no_weights", "no shipped weights in this build"),
    ("cuda", "no CUDA GPU"),
    ("claims_100m", "truncated PLY"),
    ("nan", "have NaN or infinite coordinates"),
])
def test_infer_bad_input_is_one_line_and_exit_2(tmp_path, scan, capsys, monkeypatch, case, message):
    ply, weights = scan
    # A build without shipped weights, whatever this checkout ships.
    monkeypatch.setattr("rfdnet.api.DEFAULT_WEIGHTS", tmp_path / "absent.safetensors")
    if case == "cuda" and torch.cuda.is_available():
        pytest.skip("needs a machine without CUDA")
    (tmp_path / "room.foo").write_text("1 2 3\n")
    # A header that claims 100M points over 1,000: refused before anything is allocated for them.
    head = ("ply\nformat binary_little_endian 1.0\nelement vertex 100000000\nproperty float x\nproperty float y\n"
            "property float z\nend_header\n").encode()
    (tmp_path / "claims.ply").write_bytes(head + np.zeros((1000, 3), "<f4").tobytes())
    rows = np.random.default_rng(0).uniform(-2, 2, (300, 3))
    rows[7, 1] = np.nan
    np.savetxt(tmp_path / "nan.xyz", rows)
    args = {
        "missing": [str(tmp_path / "nope.ply"), "--weights", str(weights)],
        "extension": [str(tmp_path / "room.foo"), "--weights", str(weights)],
        "weights": [str(ply), "--weights", str(tmp_path / "nope.safetensors")],
        "no_weights": [str(ply)],
        "cuda": [str(ply), "--weights", str(weights), "--device", "cuda"],
        "claims_100m": [str(tmp_path / "claims.ply"), "--weights", str(weights)],
        "nan": [str(tmp_path / "nan.xyz"), "--weights", str(weights)],
    }[case]
    assert main(["infer", *args, "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("rfdnet infer: error:") and message in err and err.count("\n") == 1
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("flags, message", [
    (["--mesh-error-mm", "-1"], "argument --mesh-error-mm: expected a finite number > 0, got -1.0"),
    (["--mesh-error-mm", "nan"], "argument --mesh-error-mm: expected a finite number > 0, got nan"),
    (["--mesh-error-mm", "3", "--full-meshes"], "not allowed with argument"),
])
@pytest.mark.parametrize("command", ["infer", "demo"])
def test_mesh_error_flags_are_checked_in_one_line(tmp_path, capsys, command, flags, message):
    args = [command, str(tmp_path / "room.ply")] if command == "infer" else [command]
    with pytest.raises(SystemExit) as exit_info:
        main([*args, "--out", str(tmp_path / "out"), *flags])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith(f"rfdnet {command}: error:") and message in err and err.count("\n") == 1
    assert not (tmp_path / "out").exists()


def test_negative_mesh_error_of_the_api_is_an_input_error(scan):
    from rfdnet.api import load_model
    from rfdnet.errors import InputError

    with pytest.raises(InputError, match="mesh error must be a finite number of millimetres >= 0"):
        load_model(scan[1]).predict(np.zeros((500, 3)), mesh_error_mm=-2.0)


def test_meshes_are_simplified_unless_full_meshes(tmp_path, scan, one_thread):
    """--mesh-error-mm writes simplified meshes, watertight and within the bound of the full ones
    that --full-meshes writes (the same as predict's with mesh_error_mm=0). The tiny network's boxy
    meshes at 32^3 have chamfered edges a third of a 2.6 cm cell deep: 20 mm lets them simplify."""
    from rfdnet.api import load_model
    from rfdnet.mesh.simplify import surface_gap

    ply, weights = scan
    runs = {}
    for name, flags in (("simplified", ["--mesh-error-mm", "20"]), ("full", ["--full-meshes"])):
        assert main(["infer", str(ply), "--out", str(tmp_path / name), "--weights", str(weights),
                     "--resolution", "32", *flags]) == 0
        doc = json.loads((tmp_path / name / "detections.json").read_text())
        runs[name] = [trimesh.load(tmp_path / name / e["mesh"], force="mesh", process=False) for e in doc["objects"]]
    full = [o.mesh for o in load_model(weights).predict(trimesh.load(ply).vertices, resolution=32, mesh_error_mm=0)]
    assert [len(m.faces) for m in runs["full"]] == [len(m.faces) for m in full] and full
    for small, whole in zip(runs["simplified"], runs["full"]):
        assert small.is_watertight and len(small.faces) < len(whole.faces) / 2
        assert surface_gap(whole.vertices, whole.faces, small.vertices, small.faces, spacing=0.002) <= 0.02


def test_infer_shape_samples_write_each_objects_uncertainty(tmp_path, scan, capsys, one_thread):
    ply, weights = scan
    out = tmp_path / "result"
    assert main(["infer", str(ply), "--out", str(out), "--weights", str(weights), "--resolution", "32",
                 "--full-meshes", "--shape-samples", "3"]) == 0
    doc = json.loads((out / "detections.json").read_text())
    assert doc["objects"]
    for entry in doc["objects"]:
        assert set(entry) == {"class", "class_id", "score", "box", "mesh", "shape_uncertainty"}
        assert entry["shape_uncertainty"] == 0.0  # the tiny network's field is full whatever z is
    assert "unc." in capsys.readouterr().out
    assert '"shape hypotheses"' in (out / "viewer.html").read_text()
    with pytest.raises(SystemExit) as exit_info:
        main(["infer", str(ply), "--out", str(tmp_path / "other"), "--shape-samples", "1"])
    assert exit_info.value.code == 2
    assert "needs 0 (off) or at least 2 samples" in capsys.readouterr().err
