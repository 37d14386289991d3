"""A CAD shape library: import runner, index, and the `LibrarySource` rooms draw objects from.

Layout of a library folder LIB:
```
index.json            one entry per imported shape: id, class, source, licence, author, size...
errors.json           one entry per model that failed, with the reason
import_log.jsonl      one line per model attempted: id, status, seconds, time stamp
.import.lock          held (flock) by the import running in the library
shapes/<id>.npz/.ply  occupancy + surface samples and the watertight mesh (DESIGN.md shape files)
```
Each model is loaded in canonical axes by its source, fitted to the unit box, made watertight
(`watertight.make_watertight`), fitted again and sampled like procedural shapes. Imports are
parallel and resumable: a shape whose files exist is skipped unless `force`; a model that fails is
recorded with its reason and the run goes on. Everything but the log is a function of the inputs:
a run killed at any point and run again leaves the same bytes as one that was never stopped.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import multiprocessing
import os
import re
import time
import zlib
from collections import Counter
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Callable, Iterable, Iterator

import numpy as np
import trimesh

from rfdnet.classes import BACKGROUND_ID, CLASS_NAMES, NUM_CLASSES, REFERENCE_MEAN_SIZES
from rfdnet.data.scene import ShapeSamples, load_shape, load_shape_mesh, save_shape
from rfdnet.data.shape_sampling import sample_shape
from rfdnet.data.shapes.canonical import fit_unit_box
from rfdnet.data.shapes.watertight import WatertightConfig, make_watertight
from rfdnet.data.synth.sources import ObjectShape
from rfdnet.errors import InputError
from rfdnet.fileio import remove_temporaries, resumable_dir, write_text

INDEX_FILE = "index.json"
ERRORS_FILE = "errors.json"
LOG_FILE = "import_log.jsonl"
LOCK_FILE = ".import.lock"
# A library (import_library writes its index first), or the dataset root that `prepare scannet` imports
# its shapes into (meta.json first); `rfdnet shapes import` refuses dataset roots itself.
LIBRARY_MARKERS = (INDEX_FILE, LOG_FILE, LOCK_FILE, "meta.json")
LIBRARY_VERSION = 1


@dataclass
class ModelItem:
    """One model to import. `load()` returns it in canonical axes (forward +x, up +z), any scale.

    size_m: its real box lengths (forward, left, up) in metres when the source knows them;
    unit_m: else metres per model unit; with neither, the class's reference mean size sets the
    scale (ShapeNet models are normalised and carry no size). origin: file (and member) it came from.
    """

    shape_id: str
    class_id: int
    source: str
    name: str
    licence: str
    author: str
    origin: str
    load: Callable[[], trimesh.Trimesh]
    size_m: tuple[float, float, float] | None = None
    unit_m: float | None = None


@dataclass
class ImportConfig:
    watertight: WatertightConfig = field(default_factory=WatertightConfig)
    num_uniform: int = 8192   # as procedural shapes (shape_sampling.sample_shape)
    num_near: int = 8192
    num_surface: int = 4096
    seed: int = 0


@dataclass
class ImportReport:
    imported: list[str]
    skipped: list[str]
    failed: dict[str, str]  # id -> reason

    def summary(self) -> str:
        line = f"imported {len(self.imported)}, skipped {len(self.skipped)} already in the library"
        return line + f", failed {len(self.failed)}" + (f" (see {ERRORS_FILE})" if self.failed else "")


def slug(text: str) -> str:
    """Lower-case letters, digits and single dashes: 'Blend Swap CC-0#oakChair' -> 'blend-swap-cc-0-oakchair'."""
    return re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-") or "model"


def kind_of(class_id: int, name: str) -> str:
    """ObjectShape.kind: 'chair/oak-chair' for the 8 classes, the plain name ('bed') for others."""
    return f"{CLASS_NAMES[class_id]}/{slug(name)}" if class_id >= 0 else slug(name)


def process_model(item: ModelItem, config: ImportConfig = ImportConfig()) -> tuple[trimesh.Trimesh, ShapeSamples, dict]:
    """Load, canonicalise, make watertight and sample one model. -> (mesh, samples, index entry)."""
    raw = item.load()
    unit, extents = fit_unit_box(raw)
    solid, solid_extents = fit_unit_box(make_watertight(unit, config.watertight))
    rng = np.random.default_rng([config.seed, zlib.crc32(item.shape_id.encode())])
    samples = sample_shape(solid, rng, num_uniform=config.num_uniform, num_near=config.num_near,
                           num_surface=config.num_surface)
    size, size_from = _real_size(item, extents)
    entry = {
        "id": item.shape_id,
        "class_id": item.class_id,
        "class": CLASS_NAMES[item.class_id] if item.class_id >= 0 else "other",
        "source": item.source,
        "name": item.name,
        "kind": kind_of(item.class_id, item.name),
        "licence": item.licence,
        "author": item.author,
        "size_m": [round(float(s), 4) for s in size],
        "size_from": size_from,
        "origin": item.origin,
        "input_faces": int(len(raw.faces)),
        "faces": int(len(solid.faces)),
        # How far the watertight solid's box strayed from the model's before the refit (sheets add
        # their thickness; lost thin parts take theirs away).
        "box_change": round(float(np.abs(solid_extents - 1.0).max()), 4),
    }
    return solid, samples, entry


def _real_size(item: ModelItem, extents: np.ndarray) -> tuple[np.ndarray, str]:
    if item.size_m is not None:
        return np.asarray(item.size_m, dtype=np.float64), "catalog"
    if item.unit_m is not None:
        return extents * item.unit_m, "units"
    # Keep the model's proportions at the volume of the class's mean box (a distractor: a 0.5 m cube's).
    mean = REFERENCE_MEAN_SIZES[item.class_id] if item.class_id >= 0 else np.full(3, 0.5)
    scale = np.cbrt(np.prod(mean) / np.prod(extents))
    return extents * scale, "class_mean"


def _import_one(item: ModelItem, root: str, config: ImportConfig) -> dict:
    """Worker: process and save one model; every exception becomes an error result."""
    start = time.perf_counter()
    try:
        solid, samples, entry = process_model(item, config)
        save_shape(root, item.shape_id, samples, solid)
        return {"id": item.shape_id, "status": "ok", "entry": entry,
                "seconds": round(time.perf_counter() - start, 2)}
    except Exception as exc:  # a broken model must never stop the run
        reason = f"{exc.__class__.__name__}: {exc}".strip().splitlines()[0][:300]
        return {"id": item.shape_id, "status": "error", "reason": reason,
                "seconds": round(time.perf_counter() - start, 2)}


def import_library(
    root: str | os.PathLike,
    items: Iterable[ModelItem],
    workers: int = 1,
    force: bool = False,
    config: ImportConfig = ImportConfig(),
    log: Callable[[str], None] | None = None,
) -> ImportReport:
    """Import `items` into the library at `root` with `workers` processes; see the module docstring."""
    root = Path(root)
    items = list(items)
    by_id = {item.shape_id: item for item in items}
    dupes = sorted(k for k, n in Counter(i.shape_id for i in items).items() if n > 1)
    if dupes:
        raise InputError(f"duplicate shape ids {', '.join(dupes[:5])}; two sources name a model the same")
    if workers < 1:
        raise InputError(f"workers must be at least 1, got {workers}")
    resumable_dir(root, LIBRARY_MARKERS, "a shape library")
    with _exclusive(root):  # two imports into one library would drop each other's index entries
        log = log or (lambda line: print(line, flush=True))
        index = {e["id"]: e for e in read_index(root, missing_ok=True)}
        errors = {e["id"]: e for e in _read_json_list(root / ERRORS_FILE, "errors")}
        shapes = root / "shapes"
        done = {i.shape_id for i in items if not force and i.shape_id in index
                and (shapes / f"{i.shape_id}.npz").is_file() and (shapes / f"{i.shape_id}.ply").is_file()}
        todo = [i for i in items if i.shape_id not in done]
        for folder in (root, shapes):  # half-written files of a killed run
            if folder.is_dir():
                remove_temporaries(folder)
        report = ImportReport(imported=[], skipped=[i.shape_id for i in items if i.shape_id in done], failed={})
        log(f"shapes import: {len(items)} models, {len(done)} already in {root}, {len(todo)} to import "
            f"with {workers} worker{'s' if workers > 1 else ''}")

        def write_reports() -> None:
            _write_index(root, index)
            doc = {"errors": sorted(errors.values(), key=lambda e: e["id"])}
            write_text(root / ERRORS_FILE, json.dumps(doc, indent=1) + "\n")

        write_reports()  # the folder is a library from here on: a run killed now resumes in it
        last_write = time.monotonic()

        def record(result: dict) -> None:
            nonlocal last_write
            item = by_id[result["id"]]
            n = len(report.imported) + len(report.failed) + 1
            if result["status"] == "ok":
                index[item.shape_id] = result["entry"]
                errors.pop(item.shape_id, None)
                report.imported.append(item.shape_id)
                log(f"[{n}/{len(todo)}] {item.shape_id} ({result['entry']['class']}): {result['seconds']:.1f} s, "
                    f"{result['entry']['faces']} faces")
            else:
                errors[item.shape_id] = {"id": item.shape_id, "source": item.source, "name": item.name,
                                         "origin": item.origin, "reason": result["reason"]}
                report.failed[item.shape_id] = result["reason"]
                log(f"[{n}/{len(todo)}] {item.shape_id}: FAILED after {result['seconds']:.1f} s: {result['reason']}")
            with open(root / LOG_FILE, "a") as f:
                f.write(json.dumps({"id": item.shape_id, "status": result["status"], "seconds": result["seconds"],
                                    "time": time.strftime("%Y-%m-%dT%H:%M:%S")}) + "\n")
            # A killed run resumes from the last index written: after every model while the index is
            # small, every half minute once it is ShapeNet-sized (megabytes).
            if len(index) < 2000 or time.monotonic() - last_write > 30:
                write_reports()
                last_write = time.monotonic()

        try:
            _run_pool(todo, str(root), config, workers, record)
        finally:  # an interrupted run keeps what it finished
            write_reports()
        log(f"shapes import: {report.summary()}")
        return report


@contextlib.contextmanager
def _exclusive(root: Path) -> Iterator[None]:
    """Hold the library's lock file (fcntl.flock, released with the process) while importing."""
    with open(root / LOCK_FILE, "a") as handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise InputError(f"{root}: another shapes import is running in it") from None
        yield


def _run_pool(todo: list[ModelItem], root: str, config: ImportConfig, workers: int,
              record: Callable[[dict], None]) -> None:
    """Run `_import_one` over `todo` in worker processes.

    A worker that dies outright (a crash in native code, the out-of-memory killer) breaks the
    pool; the models not finished then run one per fresh process, so only the culprit fails.
    """
    if not todo:
        return
    context = multiprocessing.get_context("spawn")  # no forked copies of native library threads
    done: set[str] = set()
    try:
        with ProcessPoolExecutor(max_workers=min(workers, len(todo)), mp_context=context) as pool:
            futures = [pool.submit(_import_one, item, root, config) for item in todo]
            for future in as_completed(futures):
                result = future.result()
                done.add(result["id"])
                record(result)
    except BrokenProcessPool:
        for item in todo:
            if item.shape_id in done:
                continue
            try:
                with ProcessPoolExecutor(max_workers=1, mp_context=context) as solo:
                    record(solo.submit(_import_one, item, root, config).result())
            except BrokenProcessPool:
                record({"id": item.shape_id, "status": "error", "seconds": 0.0,
                        "reason": "the worker process died (a native crash or out of memory)"})


def read_index(root: str | os.PathLike, missing_ok: bool = False) -> list[dict]:
    """The entries of `root/index.json`; a missing index raises InputError unless `missing_ok`."""
    path = Path(root) / INDEX_FILE
    if not path.is_file():
        if missing_ok:
            return []
        raise InputError(f"{root}: not a shape library (no {INDEX_FILE}); build one with `rfdnet shapes import`")
    return _read_json_list(path, "shapes")


def _read_json_list(path: Path, key: str) -> list[dict]:
    if not path.is_file():
        return []
    try:
        return list(json.loads(path.read_text())[key])
    except (json.JSONDecodeError, KeyError, TypeError) as exc:
        raise InputError(f"{path}: malformed ({exc.__class__.__name__})") from None


def _write_index(root: Path, index: dict[str, dict]) -> None:
    doc = {"format_version": LIBRARY_VERSION, "classes": list(CLASS_NAMES),
           "shapes": [index[k] for k in sorted(index)]}
    write_text(root / INDEX_FILE, json.dumps(doc, indent=1) + "\n")


DERIVED_FIELDS = {"catalog", "author_half"}


def entry_field(entry: dict, key: str) -> str:
    """An index field as text, or one of two derived from it: "catalog", the file a model came from
    without its extension ('BlendSwap-CC-0' for 'BlendSwap-CC-0.sh3f:models/chair.obj'; for mesh
    folders and ShapeNet, the model file's own name), and
    "author_half", "0" or "1" by the CRC-32 of the author's name (a split of the authors in two)."""
    if key == "catalog":
        return Path(str(entry.get("origin", "")).split(":")[0]).stem
    if key == "author_half":
        return str(zlib.crc32(str(entry.get("author", "")).encode()) % 2)
    return str(entry.get(key, ""))


def parse_selection(terms: Iterable[str]) -> dict[str, set[str]]:
    """'key=value' terms -> {key: values}; a malformed term raises InputError."""
    selection: dict[str, set[str]] = {}
    for term in terms:
        key, sep, value = term.partition("=")
        if not sep or not key.strip() or not value.strip():
            raise InputError(f"library selection {term!r}: expected FIELD=VALUE, e.g. catalog=BlendSwap-CC-0")
        selection.setdefault(key.strip(), set()).add(value.strip())
    return selection


def select_entries(entries: list[dict], keep: Iterable[str] = (), drop: Iterable[str] = ()) -> list[dict]:
    """The entries that match every field of `keep` (any of its values) and no term of `drop`.

    keep, drop: 'FIELD=VALUE' terms over index fields (class, author, licence, source, ...) and
    "catalog" (entry_field). Held-out splits: keep one catalogue for testing, drop it for training.
    """
    wanted, unwanted = parse_selection(keep), parse_selection(drop)
    # A mistyped field would match nothing and so drop nothing: a held-out catalogue in the training rooms.
    known = {key for e in entries for key in e} | DERIVED_FIELDS
    if unknown := sorted((set(wanted) | set(unwanted)) - known):
        raise InputError(f"library selection: no field {', '.join(unknown)}; known: {', '.join(sorted(known))}")
    return [e for e in entries
            if all(entry_field(e, k) in v for k, v in wanted.items())
            and not any(entry_field(e, k) in v for k, v in unwanted.items())]


@lru_cache(maxsize=128)
def _load_cached(root: str, shape_id: str) -> tuple[trimesh.Trimesh, ShapeSamples]:
    return load_shape_mesh(root, shape_id), load_shape(root, shape_id)


class LibrarySource:
    """A ShapeSource (rfdnet.data.synth.sources) drawing imported CAD shapes.

    draw(class_id, rng) picks a shape of that class uniformly; its size is the model's real size
    times one factor drawn from `scale_range`. `classes` lists the class ids the library has and
    `has_distractors` whether it has other shapes; `rfdnet synth` (its MixedSource) draws the rest
    procedurally. Distractors longer than `max_distractor_m` along any axis (trucks, containers,
    playground huts) are left out.
    """

    def __init__(self, lib_path: str | os.PathLike, scale_range: tuple[float, float] = (0.9, 1.1),
                 max_distractor_m: float = 2.5, keep: Iterable[str] = (), drop: Iterable[str] = ()):
        self.root = str(Path(lib_path))
        self.scale_range = scale_range
        entries = select_entries(read_index(self.root), keep, drop)
        self.by_class: dict[int, list[dict]] = {}
        for entry in entries:
            class_id = int(entry["class_id"])
            if class_id == BACKGROUND_ID and max(entry["size_m"]) > max_distractor_m:
                continue
            self.by_class.setdefault(class_id, []).append(entry)
        self.classes: set[int] = {c for c in self.by_class if 0 <= c < NUM_CLASSES}
        self.has_distractors = BACKGROUND_ID in self.by_class

    def __len__(self) -> int:
        return sum(len(v) for v in self.by_class.values())

    def draw(self, class_id: int, rng: np.random.Generator) -> ObjectShape:
        """A shape of class `class_id` with its samples; a class the library lacks raises KeyError."""
        if class_id not in self.classes:
            raise KeyError(f"the shape library {self.root} has no {CLASS_NAMES[class_id] if 0 <= class_id < NUM_CLASSES else class_id}")
        return self._object(self.by_class[class_id], rng, with_samples=True)

    def draw_distractor(self, rng: np.random.Generator) -> ObjectShape:
        """A shape of another kind (class -1), without samples; raises KeyError if there is none."""
        if not self.has_distractors:
            raise KeyError(f"the shape library {self.root} has no distractor shapes")
        return self._object(self.by_class[BACKGROUND_ID], rng, with_samples=False)

    def _object(self, entries: list[dict], rng: np.random.Generator, with_samples: bool) -> ObjectShape:
        entry = entries[int(rng.integers(len(entries)))]
        mesh, cached = _load_cached(self.root, entry["id"])
        samples = ShapeSamples(cached.points.copy(), cached.occupancies.copy(), cached.surface.copy())
        size = np.asarray(entry["size_m"], dtype=np.float64) * rng.uniform(*self.scale_range)
        return ObjectShape(
            mesh=mesh.copy(),
            size=size.astype(np.float32),
            samples=samples if with_samples else None,
            class_id=int(entry["class_id"]),
            source=f"{entry['source']}:{entry['id']}",
            kind=entry["kind"],
        )
