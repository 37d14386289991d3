import zipfile

import numpy as np
import pytest
import trimesh

from rfdnet.classes import CLASS_IDS
from rfdnet.data.shapes.canonical import apply_rotation, axes_rotation, fit_unit_box
from rfdnet.data.shapes.sweethome3d import (
    CatalogPiece,
    catalog_items,
    piece_class,
    read_catalog,
    read_properties,
)
from rfdnet.errors import InputError
from rfdnet.geometry.transforms import canonical_to_scene

# Blender-style files: Z-up with the front facing -y; modelRotation turns them Y-up, front +z.
BLENDER_TO_SH3D = np.array([[1, 0, 0], [0, 0, 1], [0, -1, 0]], dtype=float)


def sh3d_chair() -> trimesh.Trimesh:
    """A chair in Sweet Home 3D model space (Y-up, front +z): seat, pedestal, back rest at -z."""
    seat = trimesh.creation.box((0.5, 0.1, 0.5))
    seat.apply_translation((0, 0.45, 0))
    pedestal = trimesh.creation.box((0.2, 0.4, 0.2))
    pedestal.apply_translation((0, 0.2, 0))
    back = trimesh.creation.box((0.5, 0.6, 0.08))
    back.apply_translation((0, 0.7, -0.21))
    return trimesh.util.concatenate([seat, pedestal, back])


def write_catalog(path, pieces: list[dict], models: dict[str, str | bytes]) -> None:
    """A .sh3f zip: a properties file listing `pieces` (keys without #N) and the model files."""
    lines = ["# test catalogue", "id=Test", "license=CC-BY 4.0 \\", "  test licence", ""]
    for n, piece in enumerate(pieces, start=1):
        lines += [f"{k}#{n}={v}" for k, v in piece.items()] + [""]
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr("PluginFurnitureCatalog.properties", "\n".join(lines).encode("latin-1"))
        for name, data in models.items():
            archive.writestr(name, data)


def obj_text(mesh: trimesh.Trimesh) -> str:
    return trimesh.exchange.obj.export_obj(mesh, include_normals=False, include_texture=False)


def piece(name: str, model: str, category: str = "Living room", rotation: str | None = None, **extra) -> dict:
    out = {"id": f"Test#{model.split('/')[1]}", "name": name, "category": category, "tags": "Test",
           "model": f"/{model}", "width": "50", "depth": "60", "height": "90", "creator": "Someone"}
    if rotation:
        out["modelRotation"] = rotation
    return out | extra


def test_read_properties_handles_java_syntax():
    text = "# c\n! c\nkey = a \\\n   b\nother:caf\\u00e9\nspaced value\nesc=x\\=y\\\\\n"
    assert read_properties(text) == {"key": "a b", "other": "café", "spaced": "value", "esc": "x=y\\"}


def test_catalogue_rotation_brings_the_front_to_plus_x(tmp_path):
    chair = sh3d_chair()
    stored = apply_rotation(chair, BLENDER_TO_SH3D.T)  # what a Z-up authoring tool would save
    rotation = " ".join(f"{v:g}" for v in BLENDER_TO_SH3D.ravel())
    write_catalog(tmp_path / "c.sh3f",
                  [piece("Chair", "m/plain.obj"), piece("Chair", "m/rotated.obj", rotation=rotation)],
                  {"m/plain.obj": obj_text(chair), "m/rotated.obj": obj_text(stored)})
    plain, rotated = [fit_unit_box(item.load())[0] for item in catalog_items(tmp_path / "c.sh3f")]
    np.testing.assert_allclose(np.sort(rotated.vertices, axis=0), np.sort(plain.vertices, axis=0), atol=1e-6)
    # Forward +x: the back rest (everything above the seat) sits at the back, -x; up is +z.
    high = rotated.vertices[:, 2] > 0.1
    assert rotated.vertices[high, 0].max() < -0.3
    assert rotated.vertices[:, 2].min() == pytest.approx(-0.5)


def test_unit_box_and_size_round_trip_to_the_catalogue_model(tmp_path):
    chair = sh3d_chair()
    write_catalog(tmp_path / "c.sh3f", [piece("Chair", "m/plain.obj")], {"m/plain.obj": obj_text(chair)})
    (item,) = catalog_items(tmp_path / "c.sh3f")
    assert item.size_m == pytest.approx((0.60, 0.50, 0.90))  # forward = depth, left = width, up = height
    unit, extents = fit_unit_box(item.load())
    assert unit.bounds == pytest.approx(np.array([[-0.5] * 3, [0.5] * 3]))
    # Scaling the unit box by the model's extents and placing it gives the model back (in canonical axes).
    canonical = apply_rotation(chair, axes_rotation(up="+y", front="+z"))
    center = canonical.bounds.mean(axis=0)
    box = np.r_[center, extents, 0.0]
    np.testing.assert_allclose(canonical_to_scene(unit.vertices, box), canonical.vertices, atol=1e-9)


def test_yaw_rotation_in_the_catalogue_is_applied(tmp_path):
    chair = sh3d_chair()
    yaw = np.array([[0, 0, 1], [0, 1, 0], [-1, 0, 0]], dtype=float)  # 90 degrees about +y
    stored = apply_rotation(chair, yaw.T)
    write_catalog(tmp_path / "c.sh3f", [piece("Chair", "m/r.obj", rotation=" ".join(map(str, yaw.ravel().astype(int))))],
                  {"m/r.obj": obj_text(stored)})
    unit = fit_unit_box(catalog_items(tmp_path / "c.sh3f")[0].load())[0]
    assert unit.vertices[unit.vertices[:, 2] > 0.1, 0].max() < -0.3


@pytest.mark.parametrize("name, category, tags, expected", [
    ("Oak chair", "Living room", "Seat", "chair"),
    ("Stool", "Kitchen", "Chair", "chair"),
    ("Winchester armchair", "Living room", "Seat", "chair"),
    ("Desk", "Office", "Table", "table"),
    ("Coffee table", "Living room", "", "table"),
    ("Bookcase", "Living room", "", "bookshelf"),
    ("Corner sofa", "Living room", "Couch, Seat", "sofa"),
    ("Dustbin", "Office", "Trash", "trash_bin"),
    ("Dresser with drawers", "Bedroom", "", "cabinet"),
    ("Television cabinet", "Living room", "TV", "cabinet"),
    ("TV stand", "Living room", "Cabinet", "cabinet"),
    ("Island", "Kitchen", "Cabinet, Cupboard", "cabinet"),
    ("Bedside table", "Bedroom", "Nightstand", "cabinet"),
    ("TV", "Living room", "Television", "display"),
    ("Bath", "Bathroom", "", "bathtub"),
    ("Desk lamp", "Lights", "", None),
    ("Pool table", "Miscellaneous", "Billiard", None),
    ("Table fan", "Miscellaneous", "", None),
    ("Deck chair", "Exterior", "Seat", None),
    ("Wheelchair", "Miscellaneous", "", None),
    ("Bed", "Bedroom", "", None),
    # Outdoor chairs and tables are chairs and tables; loungers are not.
    ("Folding chair", "Exterior", "", "chair"),
    ("Garden table", "Exterior", "Table", "table"),
    ("Relax chair", "Exterior", "", None),
    ("Sun lounger", "Exterior", "Chair", None),
    ("Vanity", "Bathroom", "", "cabinet"),
    ("Island extension", "Kitchen", "", "cabinet"),
    # Names that hold a class word but are something else (issue 33 item 7).
    ("Screen door", "Exterior", "Door", None),
    ("Folding screen", "Living room", "Screen", None),
    ("Room screen", "Bedroom", "", None),
    ("TV remote control", "Living room", "TV", None),
    ("Roof antennas", "Exterior", "TV", None),
    ("Video projector", "Office", "Display", None),
    ("Chest freezer", "Kitchen", "Chest", None),
    ("Computer screen", "Office", "", "display"),
    ("Glass door cabinet", "Kitchen", "", "cabinet"),
    ("Monitor", "Office", "Screen", "display"),
])
def test_piece_class_by_category_name_and_tags(name, category, tags, expected):
    p = CatalogPiece(1, "x", name, category, tuple(t.strip() for t in tags.split(",") if t), "", "", "m.obj",
                     (1, 1, 1), np.eye(3))
    assert piece_class(p) == (CLASS_IDS[expected] if expected else -1)


def test_catalogue_fields_licence_and_author(tmp_path):
    write_catalog(tmp_path / "c.sh3f", [piece("Chair", "m/a.obj"), piece("Lamp", "m/b.obj", "Lights", license="CC-0")],
                  {"m/a.obj": "", "m/b.obj": ""})
    pieces = read_catalog(tmp_path / "c.sh3f")
    assert [p.licence for p in pieces] == ["CC-BY 4.0 test licence", "CC-0"]
    assert pieces[0].creator == "Someone" and pieces[0].model == "m/a.obj"
    items = catalog_items(tmp_path / "c.sh3f")
    assert [i.shape_id for i in items] == ["sh3d-c-a-obj", "sh3d-c-b-obj"]
    assert [(i.licence, i.author) for i in items] == [("CC-BY 4.0 test licence", "Someone"), ("CC-0", "Someone")]


def test_bad_catalogues_raise_input_error(tmp_path):
    with pytest.raises(InputError, match="no such catalogue"):
        read_catalog(tmp_path / "missing.sh3f")
    (tmp_path / "junk.sh3f").write_bytes(b"not a zip")
    with pytest.raises(InputError, match="not a Sweet Home 3D catalogue"):
        read_catalog(tmp_path / "junk.sh3f")
