import json
import zipfile

import numpy as np
import pytest
import trimesh

from rfdnet.classes import CLASS_IDS
from rfdnet.data.scene import load_shape, load_shape_mesh
from rfdnet.data.shapes.library import ImportConfig, LibrarySource, import_library, read_index
from rfdnet.data.shapes.meshes import mesh_items
from rfdnet.data.shapes.shapenet import shapenet_items
from rfdnet.data.shapes.sweethome3d import catalog_items
from rfdnet.data.shapes.watertight import WatertightConfig
from rfdnet.errors import InputError

FAST = ImportConfig(watertight=WatertightConfig(resolution=48), num_uniform=1024, num_near=1024, num_surface=512)


def chair(up_axis: int, back_sign: float) -> trimesh.Trimesh:
    """Seat, pedestal and a back rest, `up_axis` up, the back rest toward `back_sign` along the
    remaining horizontal axis that is not x (y for Z-up files, z for Y-up files)."""
    boxes = [((0.5, 0.5, 0.1), (0, 0, 0.45)), ((0.2, 0.2, 0.4), (0, 0, 0.2)), ((0.5, 0.08, 0.6), (0, 0.21 * back_sign, 0.7))]
    parts = []
    for extents, center in boxes:
        part = trimesh.creation.box(extents)
        part.apply_translation(center)
        parts.append(part)
    mesh = trimesh.util.concatenate(parts)
    if up_axis == 1:  # z up -> y up, y -> z
        mesh.vertices = mesh.vertices[:, [0, 2, 1]]
        mesh.invert()
    return mesh


def obj_text(mesh: trimesh.Trimesh) -> str:
    return trimesh.exchange.obj.export_obj(mesh, include_normals=False, include_texture=False)


@pytest.fixture
def catalogue(tmp_path):
    """A .sh3f with a chair, a lamp (distractor), a garbage OBJ and a piece whose model is missing."""
    lamp = trimesh.creation.cylinder(radius=0.1, height=0.4)
    pieces = [
        ("chair", "Chair", "Living room", obj_text(chair(up_axis=1, back_sign=-1))),  # front +z
        ("lamp", "Desk lamp", "Lights", obj_text(lamp)),
        ("broken", "Table", "Living room", "v 0 0 0\nthis is not an obj\nf 1 7 9\n"),
        ("missing", "Sofa", "Living room", None),
    ]
    lines = ["id=Test", "license=Public domain"]
    models = {}
    for n, (key, name, category, data) in enumerate(pieces, start=1):
        lines += [f"id#{n}=Test#{key}", f"name#{n}={name}", f"category#{n}={category}",
                  f"model#{n}=/m/{key}.obj", f"width#{n}=50", f"depth#{n}=40", f"height#{n}=90",
                  f"creator#{n}=Author {n}"]
        if data is not None:
            models[f"m/{key}.obj"] = data
    path = tmp_path / "Test.sh3f"
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr("PluginFurnitureCatalog.properties", "\n".join(lines))
        for name, data in models.items():
            archive.writestr(name, data)
    return path


def test_catalogue_import_reports_corrupt_models_and_keeps_the_rest(tmp_path, catalogue):
    lib = tmp_path / "lib"
    report = import_library(lib, catalog_items(catalogue), workers=2, config=FAST, log=lambda line: None)
    assert sorted(report.imported) == ["sh3d-test-chair", "sh3d-test-lamp"]
    assert sorted(report.failed) == ["sh3d-test-broken", "sh3d-test-missing"]
    errors = {e["id"]: e for e in json.loads((lib / "errors.json").read_text())["errors"]}
    assert "KeyError" in errors["sh3d-test-missing"]["reason"]
    assert errors["sh3d-test-broken"]["reason"]

    entries = {e["id"]: e for e in read_index(lib)}
    chair_entry = entries["sh3d-test-chair"]
    assert chair_entry["class_id"] == CLASS_IDS["chair"] and entries["sh3d-test-lamp"]["class_id"] == -1
    assert chair_entry["licence"] == "Public domain" and chair_entry["author"] == "Author 1"
    assert chair_entry["size_m"] == [0.4, 0.5, 0.9] and chair_entry["source"] == "sweethome3d"

    mesh = load_shape_mesh(lib, "sh3d-test-chair")
    assert mesh.is_watertight
    assert mesh.bounds == pytest.approx(np.array([[-0.5] * 3, [0.5] * 3]), abs=1e-6)
    assert mesh.vertices[mesh.vertices[:, 2] > 0.2, 0].max() < -0.2  # back rest behind: forward is +x
    samples = load_shape(lib, "sh3d-test-chair")
    assert len(samples.points) == 2048 and 0.05 < samples.occupancies.mean() < 0.6
    log = [json.loads(line) for line in (lib / "import_log.jsonl").read_text().splitlines()]
    assert sorted(line["status"] for line in log) == ["error", "error", "ok", "ok"]

    # Resumable: nothing done twice, failures retried; --force redoes everything.
    again = import_library(lib, catalog_items(catalogue), config=FAST, log=lambda line: None)
    assert sorted(again.skipped) == ["sh3d-test-chair", "sh3d-test-lamp"] and not again.imported
    assert sorted(again.failed) == ["sh3d-test-broken", "sh3d-test-missing"]
    forced = import_library(lib, catalog_items(catalogue)[:1], force=True, config=FAST, log=lambda line: None)
    assert forced.imported == ["sh3d-test-chair"]
    assert sorted(e["id"] for e in read_index(lib)) == ["sh3d-test-chair", "sh3d-test-lamp"]


def test_library_source_draws_shapes_of_the_library(tmp_path, catalogue):
    lib = tmp_path / "lib"
    import_library(lib, catalog_items(catalogue), config=FAST, log=lambda line: None)
    source = LibrarySource(lib)
    assert source.classes == {CLASS_IDS["chair"]}
    rng = np.random.default_rng(0)
    obj = source.draw(CLASS_IDS["chair"], rng)
    assert obj.class_id == CLASS_IDS["chair"] and obj.source == "sweethome3d:sh3d-test-chair"
    assert obj.samples is not None and obj.mesh.is_watertight and obj.kind == "chair/chair"
    ratio = obj.size / np.array([0.4, 0.5, 0.9])
    assert np.allclose(ratio, ratio[0]) and 0.9 <= ratio[0] <= 1.1
    other = source.draw_distractor(rng)
    assert other.class_id == -1 and other.samples is None and other.kind == "desk-lamp"
    with pytest.raises(KeyError):
        source.draw(CLASS_IDS["sofa"], rng)
    with pytest.raises(KeyError):  # the 0.9 m lamp is too big a distractor for this limit
        LibrarySource(lib, max_distractor_m=0.5).draw_distractor(rng)
    with pytest.raises(InputError):
        LibrarySource(tmp_path / "nowhere")


def test_shapenet_layout_imports_with_the_right_classes(tmp_path):
    root = tmp_path / "ShapeNetCore.v2"
    # model_normalized: Y-up, front -z, so the back rest is at +z.
    layout = {"03001627": ["c1", "c2"], "04379243": ["t1"], "02691156": ["plane"]}
    for synset, models in layout.items():
        for model in models:
            path = root / synset / model / "models" / "model_normalized.obj"
            path.parent.mkdir(parents=True)
            path.write_text(obj_text(chair(up_axis=1, back_sign=+1)))
    (root / "03001627" / "empty").mkdir()
    items = shapenet_items(root)
    assert sorted(i.shape_id for i in items) == ["shapenet-03001627-c1", "shapenet-03001627-c2", "shapenet-04379243-t1"]
    lib = tmp_path / "lib"
    import_library(lib, items, config=FAST, log=lambda line: None)
    classes = {e["id"]: e["class"] for e in read_index(lib)}
    assert classes == {"shapenet-03001627-c1": "chair", "shapenet-03001627-c2": "chair", "shapenet-04379243-t1": "table"}
    entry = next(e for e in read_index(lib) if e["id"] == "shapenet-03001627-c1")
    assert entry["size_from"] == "class_mean" and entry["licence"].startswith("ShapeNet")
    mesh = load_shape_mesh(lib, "shapenet-03001627-c1")
    assert mesh.vertices[mesh.vertices[:, 2] > 0.2, 0].max() < -0.2
    assert [i.shape_id for i in shapenet_items(root, ["04379243"])] == ["shapenet-04379243-t1"]
    with pytest.raises(InputError, match="not among"):
        shapenet_items(root, ["02691156"])


def test_mesh_folder_imports_by_class_map(tmp_path):
    root = tmp_path / "meshes"
    (root / "chairs").mkdir(parents=True)
    (root / "misc").mkdir()
    glb_chair = chair(up_axis=1, back_sign=-1)  # glTF convention: Y-up, front +z
    glb_chair.export(root / "chairs" / "a.glb")
    trimesh.creation.box((0.3, 0.3, 0.3)).export(root / "misc" / "box.off")
    trimesh.creation.box((0.3, 0.3, 0.3)).export(root / "misc" / "ignored.ply")
    class_map = tmp_path / "map.json"
    class_map.write_text(json.dumps({"classes": {"chairs/*": "chair", "misc/box.*": "other"},
                                     "up": "+y", "front": "+z", "unit_m": 0.01, "licence": "CC-0"}))
    items = mesh_items(root, class_map)
    assert [(i.shape_id, i.class_id) for i in items] == [("meshes-chairs-a", 1), ("meshes-misc-box", -1)]
    lib = tmp_path / "lib"
    import_library(lib, items, config=FAST, log=lambda line: None)
    entry = next(e for e in read_index(lib) if e["id"] == "meshes-chairs-a")
    assert entry["size_m"] == pytest.approx([0.005, 0.005, 0.010], abs=1e-6) and entry["size_from"] == "units"
    mesh = load_shape_mesh(lib, "meshes-chairs-a")
    assert mesh.vertices[mesh.vertices[:, 2] > 0.2, 0].max() < -0.2

    class_map.write_text(json.dumps({"classes": {"*": "lamp"}}))
    with pytest.raises(InputError, match="unknown class names lamp"):
        mesh_items(root, class_map)


KILLABLE_IMPORT = """
import sys
from rfdnet.data.shapes.library import ImportConfig, import_library
from rfdnet.data.shapes.meshes import mesh_items
from rfdnet.data.shapes.watertight import WatertightConfig
config = ImportConfig(watertight=WatertightConfig(resolution=48), num_uniform=1024, num_near=1024, num_surface=512)
import_library(sys.argv[1], mesh_items(sys.argv[2], sys.argv[3]), config=config, log=lambda line: None)
"""


def _library_files(root) -> dict[str, bytes]:
    """Every file but the log of attempts (its time stamps are the one thing a re-run may change)."""
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file() and p.name != "import_log.jsonl"}


@pytest.mark.parametrize("kill_after_shapes", [1, 3])
def test_import_killed_and_run_again_gives_the_same_bytes(tmp_path, kill_after_shapes):
    import os
    import signal
    import subprocess
    import sys
    import time

    root = tmp_path / "meshes"
    root.mkdir()
    for n in range(6):
        chair(up_axis=2, back_sign=1 if n % 2 else -1).apply_scale((1, 1 + 0.1 * n, 1)).export(root / f"c{n}.off")
    class_map = tmp_path / "map.json"
    class_map.write_text(json.dumps({"classes": {"*": "chair"}, "up": "+z", "front": "+x"}))
    whole = tmp_path / "whole"
    import_library(whole, mesh_items(root, class_map), config=FAST, log=lambda line: None)

    cut = tmp_path / "cut"
    child = subprocess.Popen([sys.executable, "-c", KILLABLE_IMPORT, str(cut), str(root), str(class_map)],
                             start_new_session=True)  # its worker processes die with it
    deadline = time.monotonic() + 120
    while len(list((cut / "shapes").glob("[!.]*.ply"))) < kill_after_shapes and child.poll() is None:  # not temporaries
        assert time.monotonic() < deadline
        time.sleep(0.02)
    os.killpg(child.pid, signal.SIGKILL)
    child.wait()
    assert child.returncode == -signal.SIGKILL

    report = import_library(cut, mesh_items(root, class_map), config=FAST, log=lambda line: None)
    # A shape whose files were written but not yet indexed when the kill came is done again.
    assert len(report.skipped) >= kill_after_shapes - 1
    assert _library_files(cut) == _library_files(whole)


def test_a_label_table_overrides_the_name_rule(tmp_path, catalogue):
    from rfdnet.cli import main
    from rfdnet.data.shapes.sweethome3d import read_label_table

    table = tmp_path / "labels.csv"
    # As a spreadsheet saves it: a byte-order mark first, rows of another catalogue too.
    table.write_text("\ufeffcatalog,index,name,label\nTest,2,Desk lamp,trash_bin\nOther,7,Elsewhere,chair\n",
                     encoding="utf-8")
    labels = read_label_table(table)
    items = {i.name: i.class_id for i in catalog_items(catalogue, labels)}
    assert items["Desk lamp"] == CLASS_IDS["trash_bin"]  # the table's word
    assert items["Chair"] == CLASS_IDS["chair"]  # not in the table: the rule's
    table.write_text("catalog,index,name,label\nTest,2,Desk lamp,trash_bin\n")
    # Through the command: the library's index carries the table's label.
    lib = tmp_path / "lib"
    assert main(["shapes", "import", "--source", "sweethome3d", "--catalog", str(catalogue), "--labels", str(table),
                 "--out", str(lib)]) == 0
    assert {e["name"]: e["class"] for e in read_index(lib)}["Desk lamp"] == "trash_bin"


@pytest.mark.parametrize("text, message", [
    ("catalog,index,label\nTest,2,lamp\n", "unknown label 'lamp'"),
    ("catalog,index,label\nTest,two,chair\n", "not a piece number"),
    ("catalog,label\nTest,chair\n", "needs the columns"),
    ("catalog,index,label\nTest,99,chair\n", "#99 that Test.sh3f does not have"),
    ("catalog,index,label\nTest,\u00b2,chair\n", "not a piece number"),
    ("catalog,index,label\nTest,2,chair\n\nTest,2,other\n", "labels.csv:4: Test #2 is labelled twice"),
    ("catalog,index,label\nTset,2,chair\n", "labels pieces of Tset, which no --catalog is"),
    ("catalog,index,label\n", "has no rows"),
])
def test_a_bad_label_table_gets_one_line(tmp_path, catalogue, capsys, text, message):
    from rfdnet.cli import main

    table = tmp_path / "labels.csv"
    table.write_text(text, encoding="utf-8")
    code = main(["shapes", "import", "--source", "sweethome3d", "--catalog", str(catalogue), "--labels", str(table),
                 "--out", str(tmp_path / "lib")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and message in err and len(err.splitlines()) == 1
    assert not (tmp_path / "lib").exists()  # refused before writing anything


def test_a_label_table_needs_the_sweet_home_3d_source(tmp_path, capsys):
    from rfdnet.cli import main

    (tmp_path / "labels.csv").write_text("catalog,index,label\n")
    code = main(["shapes", "import", "--source", "meshes", "--root", str(tmp_path), "--class-map", "map.json",
                 "--labels", str(tmp_path / "labels.csv"), "--out", str(tmp_path / "lib")])
    assert code == 2 and "--labels is a table of Sweet Home 3D pieces" in capsys.readouterr().err


def test_a_second_import_into_a_library_in_use_is_refused(tmp_path):
    import fcntl

    from rfdnet.data.shapes.library import LOCK_FILE

    root = tmp_path / "meshes"
    root.mkdir()
    chair(up_axis=2, back_sign=1).export(root / "c.off")
    class_map = tmp_path / "map.json"
    class_map.write_text(json.dumps({"classes": {"*": "chair"}, "up": "+z", "front": "+x"}))
    lib = tmp_path / "lib"
    lib.mkdir()
    with open(lib / LOCK_FILE, "a") as running:  # as an import in another process holds it
        fcntl.flock(running, fcntl.LOCK_EX)
        with pytest.raises(InputError, match="another shapes import is running"):
            import_library(lib, mesh_items(root, class_map), config=FAST, log=lambda line: None)
    assert not (lib / "shapes").exists()
    assert import_library(lib, mesh_items(root, class_map), config=FAST, log=lambda line: None).imported

