import json
import zipfile

import pytest
import trimesh

from rfdnet.cli import main


def run(argv, capsys) -> tuple[int, str, str]:
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse errors
        code = exc.code
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.mark.parametrize("argv, message", [
    (["--source", "sweethome3d", "--catalog", "missing.sh3f"], "missing.sh3f: no such catalogue file"),
    (["--source", "sweethome3d"], "needs --catalog"),
    (["--source", "blender", "--catalog", "x.sh3f"], "invalid choice: 'blender'"),
    (["--source", "shapenet"], "needs --root"),
    (["--source", "meshes", "--root", "."], "needs --root DIR and --class-map"),
    (["--source", "sweethome3d", "--catalog", "x.sh3f", "--workers", "0"], "expected a positive integer"),
])
def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys, argv, message):
    code, _, err = run(["shapes", "import", "--out", str(tmp_path / "lib"), *argv], capsys)
    assert code == 2
    assert message in err and err.count("\n") == 1


def test_import_command_writes_a_library(tmp_path, capsys):
    catalogue = tmp_path / "One.sh3f"
    box = trimesh.creation.box((0.4, 0.7, 0.4))
    props = "\n".join(["id=One", "license=CC-0", "id#1=One#bin", "name#1=Dustbin", "category#1=Office",
                       "model#1=/m/bin.obj", "width#1=30", "depth#1=30", "height#1=50", "creator#1=Me"])
    with zipfile.ZipFile(catalogue, "w") as archive:
        archive.writestr("PluginFurnitureCatalog.properties", props)
        archive.writestr("m/bin.obj", trimesh.exchange.obj.export_obj(box, include_normals=False))
    lib = tmp_path / "lib"
    code, out, _ = run(["shapes", "import", "--source", "sweethome3d", "--catalog", str(catalogue),
                        "--out", str(lib)], capsys)
    assert code == 0
    assert out.strip().splitlines()[-1] == "shapes import: imported 1, skipped 0 already in the library, failed 0"
    (entry,) = json.loads((lib / "index.json").read_text())["shapes"]
    assert entry["id"] == "sh3d-one-bin" and entry["class"] == "trash_bin" and entry["size_m"] == [0.3, 0.3, 0.5]
    assert (lib / "shapes" / "sh3d-one-bin.ply").is_file()


def test_max_distractors_keeps_every_class_model_and_the_first_others(tmp_path, capsys):
    catalogue = tmp_path / "Three.sh3f"
    box = trimesh.creation.box((0.4, 0.7, 0.4))
    entries = [("bin", "Dustbin", "Office"), ("lamp", "Floor lamp", "Lights"), ("plant", "Plant", "Miscellaneous")]
    props = ["id=Three", "license=CC-0"]
    for k, (key, name, category) in enumerate(entries, start=1):
        props += [f"id#{k}=Three#{key}", f"name#{k}={name}", f"category#{k}={category}", f"model#{k}=/m/{key}.obj",
                  f"width#{k}=30", f"depth#{k}=30", f"height#{k}=50", f"creator#{k}=Me"]
    with zipfile.ZipFile(catalogue, "w") as archive:
        archive.writestr("PluginFurnitureCatalog.properties", "\n".join(props))
        for key, _, _ in entries:
            archive.writestr(f"m/{key}.obj", trimesh.exchange.obj.export_obj(box, include_normals=False))
    lib = tmp_path / "lib"
    code, _, _ = run(["shapes", "import", "--source", "sweethome3d", "--catalog", str(catalogue), "--out", str(lib),
                      "--max-distractors", "1"], capsys)
    assert code == 0
    shapes = json.loads((lib / "index.json").read_text())["shapes"]
    assert sorted((e["id"], e["class"]) for e in shapes) == [("sh3d-three-bin", "trash_bin"), ("sh3d-three-lamp", "other")]
