"""`rfdnet synth` with a CAD shape library that lacks classes: procedural stand-ins, or a refusal."""

import json
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import trimesh

from rfdnet.classes import CLASS_IDS, CLASS_NAMES, REFERENCE_MEAN_SIZES
from rfdnet.cli import main
from rfdnet.data.scene import read_meta
from rfdnet.data.shapes.library import import_library
from rfdnet.data.shapes.meshes import mesh_items
from rfdnet.data.shapes.watertight import WatertightConfig
from rfdnet.data.synth.dataset import MixedSource, SynthConfig, generate_dataset
from rfdnet.data.synth.scanner import ScannerConfig
from rfdnet.errors import InputError
from tests.data.shapes.test_library import FAST
from tests.data.synth.test_dataset import _files
from tests.data.synth.test_room import BoxSource

SMALL = SynthConfig(num_scenes=2, seed=3, num_points=4000, scanner=ScannerConfig(views=12, width=80, height=60))
BOXES = replace(FAST, watertight=WatertightConfig(resolution=24))  # boxes need no finer grid
ONLY = ("table", "chair", "cabinet")  # the classes of the partial library; it has no distractors either


@pytest.fixture(scope="module")
def full_library(tmp_path_factory) -> Path:
    """Boxes of the reference sizes for the 8 classes and one distractor, through `shapes import`."""
    root = tmp_path_factory.mktemp("meshes")
    classes = {}
    for name, size in [*zip(CLASS_NAMES, REFERENCE_MEAN_SIZES), ("other", (0.3, 0.3, 0.3))]:
        (root / name).mkdir()
        trimesh.creation.box(size).export(root / name / "box.obj")
        classes[f"{name}/*"] = name
    (root / "map.json").write_text(json.dumps({"classes": classes}))
    lib = root / "lib"
    import_library(lib, mesh_items(root, root / "map.json"), config=BOXES, log=lambda line: None)
    return lib


@pytest.fixture(scope="module")
def partial_library(full_library, tmp_path_factory) -> Path:
    lib = tmp_path_factory.mktemp("partial") / "lib"
    shutil.copytree(full_library, lib)
    doc = json.loads((lib / "index.json").read_text())
    doc["shapes"] = [e for e in doc["shapes"] if e["class"] in ONLY]
    (lib / "index.json").write_text(json.dumps(doc))
    return lib


def _objects(root: Path) -> tuple[list[dict], list[dict]]:
    """Objects and distractors of every scene's layout record."""
    layouts = [json.loads(p.read_text()) for p in sorted((root / "layouts").glob("*.json"))]
    return [o for r in layouts for o in r["objects"]], [o for r in layouts for o in r["distractors"]]


def test_missing_classes_come_from_the_procedural_source(partial_library, tmp_path, capsys):
    root = tmp_path / "data"
    config = replace(SMALL, shape_library=str(partial_library), cad_fraction=0.999)
    generate_dataset(root, config)
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "procedural shapes stand in" in err
    missing = [c for c in CLASS_NAMES if c not in ONLY]
    assert all(c in err for c in missing) and "distractors" in err
    assert read_meta(root)["params"]["procedural_fallback"] == [*missing, "distractors"]
    objects, distractors = _objects(root)
    assert {o["class"] for o in objects} - set(ONLY), "no object of a missing class to check"
    for obj in objects:
        assert obj["source"].startswith("meshes:" if obj["class"] in ONLY else "procedural"), obj
    assert distractors and all(o["source"].startswith("procedural") for o in distractors)


def test_cad_only_from_a_library_that_lacks_classes_writes_nothing(partial_library, tmp_path, capsys):
    out = tmp_path / "new" / "data"
    argv = ["synth", "--out", str(out), "--scenes", "2", "--shape-library", str(partial_library),
            "--cad-fraction", "1.0"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "rfdnet synth: error:" in err and "trash_bin" in err
    assert not (tmp_path / "new").exists()

    existing = tmp_path / "existing"  # a dataset to resume is left as it was
    generate_dataset(existing, SMALL, source=BoxSource)
    before = _files(existing)
    argv[2] = str(existing)
    assert main(argv) == 2
    assert _files(existing) == before


def test_a_full_library_is_drawn_from_and_not_reported(full_library, tmp_path, capsys):
    root = tmp_path / "data"
    generate_dataset(root, replace(SMALL, num_scenes=1, shape_library=str(full_library), cad_fraction=1.0))
    assert capsys.readouterr().err == ""
    assert "procedural_fallback" not in read_meta(root)["params"]
    objects, distractors = _objects(root)
    assert objects and all(o["source"].startswith("meshes:") for o in objects + distractors)


class _Library(BoxSource):
    """A library of some classes that marks what it draws."""

    def __init__(self, classes: set[int], has_distractors: bool):
        self.classes, self.has_distractors = classes, has_distractors

    def draw(self, class_id, rng):
        return replace(super().draw(class_id, rng), source="cad")

    def draw_distractor(self, rng):
        return replace(super().draw_distractor(rng), source="cad")


@pytest.mark.parametrize("classes, has_distractors", [(set(range(8)), True), ({CLASS_IDS["chair"]}, False)])
def test_mixed_source_draws_its_coin_whatever_the_library_has(classes, has_distractors):
    """One uniform per object, library or not: a full library gives the rooms it always gave."""
    source = MixedSource(BoxSource(), _Library(classes, has_distractors), cad_fraction=0.5)
    rng, reference = np.random.default_rng(0), np.random.default_rng(0)
    for class_id in [0, 1, 4, -1, 1, 7, 4, -1, 0, 1]:
        obj = source.draw(class_id, rng) if class_id >= 0 else source.draw_distractor(rng)
        cad = reference.random() < 0.5
        in_library = class_id in classes if class_id >= 0 else has_distractors
        assert obj.source == ("cad" if cad and in_library else "test-box")
        if class_id >= 0:  # replay the draw on the reference stream
            BoxSource().draw(class_id, reference)
        else:
            BoxSource().draw_distractor(reference)
    assert rng.random() == reference.random()


def test_library_selection_keeps_and_drops_by_field(full_library):
    from rfdnet.data.shapes.library import LibrarySource, entry_field, read_index, select_entries

    entries = read_index(full_library)
    chairs = select_entries(entries, keep=["class=chair"])
    assert [e["class"] for e in chairs] == ["chair"]
    both = select_entries(entries, keep=["class=chair", "class=table"])
    assert sorted(e["class"] for e in both) == ["chair", "table"]
    rest = select_entries(entries, drop=["class=chair"])
    assert len(rest) == len(entries) - 1 and "chair" not in {e["class"] for e in rest}
    catalog = entry_field(entries[0], "catalog")
    assert catalog and len(select_entries(entries, keep=[f"catalog={catalog}"])) >= 1
    halves = [select_entries(entries, keep=[f"author_half={h}"]) for h in "01"]
    assert sum(map(len, halves)) == len(entries)
    assert len(LibrarySource(full_library, drop=["class=chair"])) == len(LibrarySource(full_library)) - 1
    with pytest.raises(InputError, match="FIELD=VALUE"):
        select_entries(entries, keep=["chair"])
    with pytest.raises(InputError, match="no field catalgo"):  # a typo must not let a held-out set in
        select_entries(entries, drop=["catalgo=BlendSwap-CC-BY"])


def test_synth_draws_only_the_selected_shapes(full_library, tmp_path, capsys):
    out = tmp_path / "rooms"
    code = main(["synth", "--out", str(out), "--scenes", "2", "--seed", "3", "--points", "3000",
                 "--shape-library", str(full_library), "--cad-fraction", "0.9", "--library-drop", "class=chair"])
    assert code in (0, None)
    objects, _ = _objects(out)
    chairs = [o for o in objects if o["class"] == "chair"]
    assert chairs and all(o["source"] == "procedural" for o in chairs)
    assert any(o["source"] != "procedural" for o in objects)
    assert read_meta(out)["params"]["library_drop"] == ["class=chair"]
    assert main(["synth", "--out", str(tmp_path / "none"), "--scenes", "1", "--shape-library", str(full_library),
                 "--library-keep", "class=nothing"]) == 2
    assert "no shape is left" in capsys.readouterr().err
    assert not (tmp_path / "none").exists()
    assert main(["synth", "--out", str(tmp_path / "nolib"), "--scenes", "1", "--library-drop", "class=chair"]) == 2
    assert "needs a shape library" in capsys.readouterr().err
    assert not (tmp_path / "nolib").exists()
