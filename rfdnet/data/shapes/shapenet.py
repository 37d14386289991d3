"""ShapeNetCore v2 as a CAD shape source: `<root>/<synset>/<model>/models/model_normalized.obj`.

Orientation: ShapeNet documents the v2 OBJ files as pre-aligned with up +Y and the front along -Z,
and the RfD-Net reference code builds its Scan2CAD boxes from exactly that (forward = -Z,
left = -X, up = +Y), so the canonical frame here matches the boxes of the ScanNet benchmark.
ShapeNet gives no physical size; the library scales each model to its class's mean box volume.
"""

from __future__ import annotations

from functools import partial
from pathlib import Path

import trimesh

from rfdnet.classes import CLASS_IDS
from rfdnet.data.shapes.canonical import apply_rotation, axes_rotation
from rfdnet.data.shapes.library import ModelItem
from rfdnet.errors import InputError

MODEL_AXES = axes_rotation(up="+y", front="-z")
LICENCE = "ShapeNet terms of use (non-commercial research and education)"
SYNSET_CLASSES: dict[str, int] = {
    "04379243": CLASS_IDS["table"],
    "03001627": CLASS_IDS["chair"],
    "02871439": CLASS_IDS["bookshelf"],
    "04256520": CLASS_IDS["sofa"],
    "02747177": CLASS_IDS["trash_bin"],
    "02933112": CLASS_IDS["cabinet"],
    "03211117": CLASS_IDS["display"],
    "02808440": CLASS_IDS["bathtub"],
}
MODEL_FILE = Path("models") / "model_normalized.obj"


def shapenet_items(root: str | Path, synsets: list[str] | None = None) -> list[ModelItem]:
    """One import item per model of the chosen synsets (default: the 8 classes') found under `root`."""
    root = Path(root)
    if not root.is_dir():
        raise InputError(f"{root}: no such ShapeNetCore folder")
    synsets = list(synsets) if synsets else list(SYNSET_CLASSES)
    unknown = [s for s in synsets if s not in SYNSET_CLASSES]
    if unknown:
        raise InputError(f"synsets {', '.join(unknown)} are not among the 8 classes' ({', '.join(SYNSET_CLASSES)})")
    items = []
    for synset in synsets:
        for model_dir in sorted(p for p in (root / synset).glob("*") if p.is_dir()):
            path = model_dir / MODEL_FILE
            if not path.is_file():
                continue
            items.append(ModelItem(
                shape_id=f"shapenet-{synset}-{model_dir.name}",
                class_id=SYNSET_CLASSES[synset],
                source="shapenet",
                name=f"{synset}/{model_dir.name}",
                licence=LICENCE,
                author="",
                origin=str(path.relative_to(root)),
                load=partial(load_shapenet_mesh, str(path)),
            ))
    if not items:
        raise InputError(f"{root}: no <synset>/<model>/{MODEL_FILE.as_posix()} for synsets {', '.join(synsets)}")
    return items


def load_shapenet_mesh(path: str) -> trimesh.Trimesh:
    """A ShapeNetCore v2 model in canonical axes (not yet scaled); materials are skipped."""
    mesh = trimesh.load(path, file_type="obj", force="mesh", skip_materials=True, process=False)
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise ValueError("the model has no triangles")
    return apply_rotation(mesh, MODEL_AXES)
