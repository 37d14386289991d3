"""Sweet Home 3D furniture catalogues (.sh3f) as a CAD shape source.

A .sh3f file is a zip holding `PluginFurnitureCatalog.properties` (Java properties, one block of
`key#N=value` lines per piece: id, name, category, tags, model, width/depth/height in cm, creator,
optional modelRotation, plus a catalogue-wide `license`) and the models it names. Sweet Home 3D
applies `modelRotation` (9 numbers, a row-major 3x3 matrix acting on column vectors) to the model,
then reads it Y-up with its front facing +z, and stretches it to width (x) x height (y) x depth (z).
"""

from __future__ import annotations

import csv
import io
import re
import zipfile
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import numpy as np
import trimesh

from rfdnet.classes import BACKGROUND_ID, CLASS_IDS, CLASS_NAMES
from rfdnet.data.shapes.canonical import apply_rotation, axes_rotation
from rfdnet.data.shapes.library import ModelItem, slug
from rfdnet.errors import InputError

CATALOG_FILE = "PluginFurnitureCatalog.properties"
MODEL_AXES = axes_rotation(up="+y", front="+z")

# Whole categories that are never one of the 8 classes (cars, animals, lamps, stairs). Exterior is
# not one: a garden chair or table looks like an indoor one, and calling it background would teach
# the detector to miss chairs; the words below keep loungers and the like out.
OTHER_CATEGORIES = {"vehicles", "characters", "lights", "staircases"}
# Words that make a piece something else whatever else its name says ("Desk lamp", "Pool table",
# "Screen door", "TV remote control", "Video projector", "Chest freezer", "Deck chair").
OTHER_WORDS = (r"lamps?|lights?|lanterns?|fan|pool|football|tennis|billiard|lounge|loungers?|wheelchair|workbench"
               r"|toilets?|piano|screen doors?|folding screen|room screen|room divider|paravent|remote|antennas?|aerials?"
               r"|projectors?|freezers?|fridges?|refrigerators?|deck chair|relax chair|sun ?beds?|hammocks?")
# First match wins, so "Television cabinet" and "TV stand" are cabinets, "Upper shelves cabinet" too.
CLASS_WORDS: tuple[tuple[str, str], ...] = (
    ("cabinet", r"cabinets?|cupboards?|dressers?|chests?|sideboards?|wardrobes?|closets?|drawers|nightstands?"
                r"|bedside table|tv stand|credenza|vanity|vanities|island"),
    ("display", r"tv|televisions?|monitors?|displays?|screens?"),
    ("bathtub", r"baths?|bathtubs?|tubs?"),
    ("bookshelf", r"bookcases?|bookshel(f|ves)|shel(f|ves)"),
    ("sofa", r"sofas?|couch(es)?|settees?"),
    ("trash_bin", r"bins?|dustbins?|trash|wastebaskets?|garbage"),
    ("chair", r"chairs?|armchairs?|stools?|seat"),
    ("table", r"tables?|desks?"),
)
_OTHER_RE = re.compile(rf"\b({OTHER_WORDS})\b")
_CLASS_RES = tuple((name, re.compile(rf"\b({words})\b")) for name, words in CLASS_WORDS)


@dataclass
class CatalogPiece:
    """One piece of a catalogue. size_cm: width, depth, height; rotation: (3, 3) modelRotation."""

    index: int
    piece_id: str
    name: str
    category: str
    tags: tuple[str, ...]
    creator: str
    licence: str
    model: str
    size_cm: tuple[float, float, float]
    rotation: np.ndarray


def read_properties(text: str) -> dict[str, str]:
    """Parse Java .properties text: comments, `=`/`:`/space separators, line continuations, escapes."""
    out: dict[str, str] = {}
    logical = ""
    for raw in text.splitlines():
        line = raw.lstrip()
        if not logical and (not line or line[0] in "#!"):
            continue
        trailing = len(line) - len(line.rstrip("\\"))
        if trailing % 2:  # an odd number of backslashes continues the line
            logical += line[:-1]
            continue
        logical += line
        key, value = _split_property(logical)
        out[_unescape(key)] = _unescape(value)
        logical = ""
    if logical:
        key, value = _split_property(logical)
        out[_unescape(key)] = _unescape(value)
    return out


def _split_property(line: str) -> tuple[str, str]:
    i = 0
    while i < len(line):
        if line[i] == "\\":
            i += 2
            continue
        if line[i] in "=: \t":
            break
        i += 1
    key, rest = line[:i], line[i:].lstrip(" \t")
    if rest[:1] in ("=", ":"):
        rest = rest[1:].lstrip(" \t")
    return key, rest


def _unescape(text: str) -> str:
    def sub(match: re.Match) -> str:
        esc = match.group(1)
        if esc.startswith("u"):
            return chr(int(esc[1:], 16))
        return {"t": "\t", "n": "\n", "r": "\r", "f": "\f"}.get(esc, esc)

    return re.sub(r"\\(u[0-9a-fA-F]{4}|.)", sub, text)


def read_catalog(path: str | Path) -> list[CatalogPiece]:
    """The pieces of a .sh3f catalogue; a missing or malformed file raises InputError."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such catalogue file")
    try:
        with zipfile.ZipFile(path) as archive:
            text = archive.read(CATALOG_FILE).decode("latin-1")
    except (zipfile.BadZipFile, KeyError, OSError) as exc:
        raise InputError(f"{path}: not a Sweet Home 3D catalogue ({exc.__class__.__name__}: {exc})") from None
    props = read_properties(text)
    licence = props.get("license", "")
    indices = sorted({int(m.group(1)) for k in props if (m := re.fullmatch(r"id#(\d+)", k))})
    pieces = []
    for n in indices:
        get = partial(_piece_field, props, n)
        rotation = np.eye(3)
        if get("modelRotation"):
            rotation = np.array([float(x) for x in get("modelRotation").split()]).reshape(3, 3)
        pieces.append(CatalogPiece(
            index=n,
            piece_id=get("id"),
            name=get("name"),
            category=get("category"),
            tags=tuple(t.strip() for t in get("tags").split(",") if t.strip()),
            creator=get("creator"),
            licence=get("license") or licence,
            model=get("model").lstrip("/"),
            size_cm=(float(get("width") or 0), float(get("depth") or 0), float(get("height") or 0)),
            rotation=rotation,
        ))
    if not pieces:
        raise InputError(f"{path}: the catalogue lists no furniture")
    return pieces


def _piece_field(props: dict[str, str], n: int, key: str) -> str:
    return props.get(f"{key}#{n}", "").strip()


def piece_class(piece: CatalogPiece) -> int:
    """Class id of a piece from its category, name and tags; -1 for everything else.

    The name decides; tags are consulted only when the name names no class ("Laundry unit"
    tagged Cabinet). Vehicle, animal, light and staircase categories are never a class; outdoor
    pieces are, by their names (a garden chair is a chair, a deck chair is not).
    """
    if piece.category.strip().lower() in OTHER_CATEGORIES:
        return BACKGROUND_ID
    for text in (piece.name, *[t for t in piece.tags if t.lower() != "seat"]):
        text = text.lower()
        if _OTHER_RE.search(text):
            return BACKGROUND_ID
        for name, pattern in _CLASS_RES:
            if pattern.search(text):
                return CLASS_IDS[name]
    return BACKGROUND_ID


LabelTable = dict[tuple[str, int], int]  # (catalogue file stem, piece index #N) -> class id (-1: other)


def read_label_table(path: str | Path) -> LabelTable:
    """A reviewed label per piece, from a CSV with columns catalog (the .sh3f file's stem), index (the
    piece's #N) and label (a class name or "other"); further columns (name, category, ...) are for the
    reader. benchmarks/labels/blendswap.csv is one. A malformed table, or one that labels a piece
    twice, raises InputError."""
    path = Path(path)
    names = {**CLASS_IDS, "other": BACKGROUND_ID}
    table: LabelTable = {}
    try:
        with open(path, newline="", encoding="utf-8-sig") as f:  # -sig: a spreadsheet's byte-order mark
            reader = csv.DictReader(f)
            if not {"catalog", "index", "label"} <= set(reader.fieldnames or ()):
                raise InputError(f"{path}: a label table needs the columns catalog, index and label")
            for row in reader:
                where = f"{path}:{reader.line_num}"
                label, index = (row["label"] or "").strip(), (row["index"] or "").strip()
                if label not in names:
                    raise InputError(f"{where}: unknown label {label!r}; use one of {', '.join(CLASS_NAMES)}, other")
                if not (index.isascii() and index.isdigit()):
                    raise InputError(f"{where}: index {index!r} is not a piece number")
                key = ((row["catalog"] or "").strip(), int(index))
                if key in table and table[key] != names[label]:
                    raise InputError(f"{where}: {key[0]} #{key[1]} is labelled twice, differently")
                table[key] = names[label]
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise InputError(f"{path}: cannot read the label table ({exc.__class__.__name__})") from None
    if not table:
        raise InputError(f"{path}: the label table has no rows")
    return table


def catalog_items(catalog: str | Path, labels: LabelTable | None = None) -> list[ModelItem]:
    """One import item per piece of the catalogue, labelled by `labels` where the table has the piece
    and by `piece_class` elsewhere. A table that names this catalogue's pieces that it does not have
    raises InputError (a table written for another version of the file)."""
    catalog = Path(catalog).resolve()
    pieces = read_catalog(catalog)
    prefix = slug(catalog.stem)
    labels = {index: class_id for (stem, index), class_id in (labels or {}).items() if stem == catalog.stem}
    unknown = sorted(set(labels) - {piece.index for piece in pieces})
    if unknown:
        raise InputError(f"the label table names pieces {', '.join(f'#{n}' for n in unknown[:5])} that "
                         f"{catalog.name} does not have")
    items = []
    for piece in pieces:
        width, depth, height = piece.size_cm
        size = np.array([depth, width, height]) / 100.0 if min(piece.size_cm) > 0 else None
        local = piece.piece_id.split("#")[-1] or str(piece.index)
        items.append(ModelItem(
            shape_id=f"sh3d-{prefix}-{slug(local)}",
            class_id=labels.get(piece.index, piece_class(piece)),
            source="sweethome3d",
            name=piece.name,
            licence=piece.licence,
            author=piece.creator,
            size_m=None if size is None else tuple(float(s) for s in size),
            origin=f"{catalog.name}:{piece.model}",
            load=partial(load_piece_mesh, str(catalog), piece.model, tuple(piece.rotation.ravel())),
        ))
    return items


def load_piece_mesh(catalog: str, model: str, rotation: tuple[float, ...]) -> trimesh.Trimesh:
    """The piece's model from the catalogue zip, in canonical axes (not yet scaled).

    Only OBJ models are read (every BlendSwap piece is one); materials are skipped.
    """
    if not model.lower().endswith(".obj"):
        raise ValueError(f"unsupported model format {Path(model).suffix!r}")
    with zipfile.ZipFile(catalog) as archive:
        data = archive.read(model)
    mesh = trimesh.load(io.BytesIO(data), file_type="obj", force="mesh", skip_materials=True, process=False)
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise ValueError("the model has no triangles")
    rotation_matrix = np.asarray(rotation, dtype=np.float64).reshape(3, 3)
    return apply_rotation(mesh, MODEL_AXES @ rotation_matrix)
