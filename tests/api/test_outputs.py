"""Every command that writes leaves what a user already has at its output path (#33, item 6).

One table: each command, pointed at a file or a folder of the user's, exits 2 with one line that
names the path, and the user's bytes are as they were; nothing else appears beside them.
"""

import json

import numpy as np
import pytest
import trimesh

from rfdnet.cli import main
from tests.conftest import write_rooms

WEIGHTS = "rfdnet/weights/rfdnet-synth.safetensors"


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    root = tmp_path_factory.mktemp("inputs")
    write_rooms(root / "data", ["room", "room2", "room3"], ["train", "val", "test"])
    np.save(root / "scan.npy", np.random.default_rng(0).uniform(0, 2, (500, 3)))
    (root / "meshes").mkdir()
    trimesh.creation.box().export(root / "meshes" / "box.off")
    (root / "map.json").write_text(json.dumps({"classes": {"*": "cabinet"}}))
    for name in ("scans", "shapenet"):
        (root / name).mkdir()
    (root / "scan2cad.json").write_text("[]")
    (root / "last.pt").write_bytes(b"not read before the output is checked")
    return root


# command -> (arguments with {out} and {in} to fill in, whether the output is a folder)
COMMANDS = {
    "synth": (["synth", "--out", "{out}", "--scenes", "1", "--points", "500"], True),
    "show": (["show", "{in}/data/scenes/room.npz", "--out", "{out}"], False),
    "demo": (["demo", "--out", "{out}", "--resolution", "32"], True),
    "bench": (["bench", "--out", "{out}", "--resolutions", "32", "--repeats", "1"], True),
    "infer": (["infer", "{in}/scan.npy", "--out", "{out}", "--resolution", "32"], True),
    "evaluate": (["evaluate", "--data", "{in}/data", "--split", "test", "--out", "{out}", "--resolution", "32"],
                 False),
    "train": (["train", "--config", "configs/cpu-small.yaml", "--stage", "detection", "--data", "{in}/data",
               "--out", "{out}"], True),
    "export-weights": (["export-weights", "{in}/last.pt", "--out", "{out}"], False),
    "tune mesh-threshold": (["tune", "mesh-threshold", "--weights", WEIGHTS, "--data", "{in}/data", "--split",
                             "test", "--out", "{out}"], False),
    "tune --write-weights": (["tune", "mesh-threshold", "--weights", WEIGHTS, "--data", "{in}/data", "--split",
                              "test", "--out", "{out}.md", "--write-weights", "{out}"], False),
    "prepare scannet": (["prepare", "scannet", "--scannet", "{in}/scans", "--scan2cad", "{in}/scan2cad.json",
                         "--shapenet", "{in}/shapenet", "--out", "{out}"], True),
    "experiments": (["experiments", "paper", "--scale", "tiny", "--out", "{out}", "--only", "det-boxnet-2k-s0"], True),
    "experiments --page": (["experiments", "paper", "--scale", "tiny", "--out", "{out}.grid", "--page", "{out}"], False),
    "shapes import": (["shapes", "import", "--source", "meshes", "--root", "{in}/meshes", "--class-map",
                       "{in}/map.json", "--out", "{out}"], True),
}


@pytest.mark.parametrize("command", COMMANDS)
def test_a_command_keeps_what_a_user_has_at_its_output(command, inputs, tmp_path, capsys, one_thread):
    template, is_folder = COMMANDS[command]
    out = tmp_path / "out"
    mine = out / "notes.txt" if is_folder else out
    mine.parent.mkdir(parents=True, exist_ok=True)
    mine.write_bytes(b"the user's own bytes")
    before = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*"))

    args = [a.replace("{out}", str(out)).replace("{in}", str(inputs)) for a in template]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(out) in err and "Traceback" not in err, err
    assert mine.read_bytes() == b"the user's own bytes"
    assert sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*")) == before


@pytest.mark.parametrize("command, kind", [("prepare scannet", "dataset"), ("shapes import", "dataset"),
                                           ("prepare scannet", "library")])
def test_a_folder_of_another_kind_is_no_place_to_resume(command, kind, inputs, tmp_path, capsys):
    import shutil

    out = tmp_path / "out"
    if kind == "dataset":
        shutil.copytree(inputs / "data", out)  # a synthetic dataset root: meta.json, scenes/, shapes/
    else:  # a shape library of the user's
        (out / "shapes").mkdir(parents=True)
        (out / "index.json").write_text('{"version": 1, "shapes": []}')
        (out / "import_log.jsonl").write_text("")
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    args = [a.replace("{out}", str(out)).replace("{in}", str(inputs)) for a in COMMANDS[command][0]]
    assert main(args) == 2
    assert str(out) in capsys.readouterr().err
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before
