"""Any folder of OBJ / OFF / PLY / GLB meshes as a CAD shape source, classed by a JSON map.

MAP.json:
```
{"classes": {"chairs/*": "chair", "*desk*": "table", "lamps/*": "other"},
 "up": "+z", "front": "+x", "unit_m": 1.0, "licence": "CC-BY 4.0", "author": "..."}
```
`classes` maps glob patterns on the path relative to the root (first match wins) to one of the 8
class names or "other" (a distractor); files that match no pattern are not imported. `up` and
`front` name the model axes (default: already canonical, Z-up facing +x; glTF files are usually
"+y" / "+z"); `unit_m` is metres per model unit (default 1; null: unknown, the class's mean size
sets the scale); `licence` and `author` go to the index.
"""

from __future__ import annotations

import fnmatch
from functools import partial
from pathlib import Path

import numpy as np
import trimesh

from rfdnet.classes import BACKGROUND_ID, CLASS_IDS
from rfdnet.data.shapes.canonical import apply_rotation, axes_rotation
from rfdnet.data.shapes.library import ModelItem, slug
from rfdnet.errors import InputError
from rfdnet.fileio import read_json

MESH_SUFFIXES = (".obj", ".off", ".ply", ".glb")
OTHER = "other"


def read_class_map(path: str | Path) -> dict:
    """The parsed MAP.json with defaults filled in; anything malformed raises InputError."""
    doc = read_json(path, missing="no such class map")
    classes = doc.get("classes") if isinstance(doc, dict) else None
    if not isinstance(classes, dict) or not classes:
        raise InputError(f'{path}: needs a "classes" object mapping path patterns to class names')
    bad = sorted({str(v) for v in classes.values() if v not in CLASS_IDS and v != OTHER})
    if bad:
        raise InputError(f"{path}: unknown class names {', '.join(bad)}; use {', '.join(CLASS_IDS)} or {OTHER}")
    unit = doc.get("unit_m", 1.0)
    if unit is not None and not (isinstance(unit, (int, float)) and unit > 0):
        raise InputError(f"{path}: unit_m must be a positive number or null, got {unit!r}")
    return {
        "classes": classes,
        "rotation": axes_rotation(doc.get("up", "+z"), doc.get("front", "+x")),
        "unit_m": None if unit is None else float(unit),
        "licence": str(doc.get("licence", "")),
        "author": str(doc.get("author", "")),
    }


def mesh_items(root: str | Path, class_map: str | Path) -> list[ModelItem]:
    """One import item per mesh file under `root` that a pattern of the class map matches."""
    root = Path(root)
    if not root.is_dir():
        raise InputError(f"{root}: no such folder")
    spec = read_class_map(class_map)
    items = []
    for path in sorted(p for p in root.rglob("*") if p.suffix.lower() in MESH_SUFFIXES and p.is_file()):
        rel = path.relative_to(root).as_posix()
        name = next((c for pattern, c in spec["classes"].items() if fnmatch.fnmatch(rel, pattern)), None)
        if name is None:
            continue
        items.append(ModelItem(
            shape_id=f"meshes-{slug(rel.rsplit('.', 1)[0])}",
            class_id=BACKGROUND_ID if name == OTHER else CLASS_IDS[name],
            source="meshes",
            name=path.stem,
            licence=spec["licence"],
            author=spec["author"],
            origin=rel,
            load=partial(load_mesh_file, str(path), tuple(spec["rotation"].ravel())),
            unit_m=spec["unit_m"],
        ))
    if not items:
        raise InputError(f"{root}: no {'/'.join(s[1:].upper() for s in MESH_SUFFIXES)} file matches the class map")
    return items


def load_mesh_file(path: str, rotation: tuple[float, ...]) -> trimesh.Trimesh:
    """A mesh file (scenes flattened, materials skipped) rotated into canonical axes."""
    mesh = trimesh.load(path, force="mesh", process=False, skip_materials=True)
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise ValueError("the file holds no triangles")
    return apply_rotation(mesh, np.asarray(rotation).reshape(3, 3))
