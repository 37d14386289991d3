"""`rfdnet synth`: a dataset root of scanned procedural rooms (DESIGN.md file layout).

Scene i is drawn from its own generator, seeded by (seed, i), so the files do not depend on the
worker count or on which scenes a resumed run still had to make: the same seed gives the same
bytes. Each scene writes its shapes first and its scene file last, all atomically; a scene whose
file exists is done. Besides the contract files, `layouts/<scene_id>.json` records the room, the
kind and source of every object, and the distractors, for statistics and inspection.

A shape library that lacks some classes (or distractors) is usable: those come from the procedural
source, which stderr says once and `meta.json` records (`params.procedural_fallback`); asked for
CAD only (a cad fraction of 1), a library without all 8 classes is refused before anything is written.
"""

from __future__ import annotations

import json
import math
import multiprocessing
import sys
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Callable

import numpy as np
from tqdm import tqdm

from rfdnet.classes import CLASS_NAMES, NUM_CLASSES
from rfdnet.data.scene import SPLITS, Scene, read_meta, save_scene, save_shape, scene_path, write_meta, write_split
from rfdnet.data.synth.fusion import FusedConfig, scan_fused
from rfdnet.data.synth.randomize import (LATER_FIELDS, RandomizeConfig, RandomizedSource, draw_room, draw_scanner,
                                         draw_sensor, randomize_rng)
from rfdnet.data.synth.room import LAYOUT_RULES, RoomConfig, RoomLayout, generate_layout
from rfdnet.data.synth.scanner import ScannerConfig, scan_room, walk_trajectory
from rfdnet.data.synth.sources import ObjectShape, ShapeSource
from rfdnet.data.synth.tripod import TripodConfig, scan_tripod, tripod_stations
from rfdnet.errors import InputError
from rfdnet.fileio import remove_temporaries, resumable_dir, write_text

if TYPE_CHECKING:
    from rfdnet.data.shapes.library import LibrarySource

SOURCE_NAME = "synth"

# walk: a hand-held depth camera (scanner.py); tripod: a terrestrial laser scanner (tripod.py);
# fused: ScanNet-like, the vertices of the walk's depth frames fused into a mesh (fusion.py).
SENSORS = ("walk", "tripod", "fused")


@dataclass
class SynthConfig:
    num_scenes: int
    seed: int = 0
    num_points: int = 80_000                          # points per scan, as the paper's input
    split_fractions: tuple[float, float, float] = (0.8, 0.1, 0.1)
    shape_library: str | None = None                  # a library from `rfdnet shapes import`
    cad_fraction: float = 0.5                         # share of objects drawn from shape_library
    # Which library shapes to draw ('FIELD=VALUE' terms, LibrarySource): held-out furniture splits.
    library_keep: tuple[str, ...] = ()
    library_drop: tuple[str, ...] = ()
    # ScanNet labels only what was scanned: objects with fewer points stay unlabelled background.
    min_object_fraction: float = 5e-4                 # of num_points; 40 points of 80K
    room: RoomConfig = field(default_factory=RoomConfig)
    scanner: ScannerConfig = field(default_factory=ScannerConfig)   # the walk, and fused's frames
    sensor: str = "walk"                              # one of SENSORS
    tripod: TripodConfig = field(default_factory=TripodConfig)
    fused: FusedConfig = field(default_factory=FusedConfig)
    # Shapes and the camera drawn anew per room (`rfdnet synth --randomize`); None: the fixed ones.
    randomize: RandomizeConfig | None = None


class MixedSource:
    """Each object from `library` with probability `cad_fraction`, else from `procedural`.

    A class the library lacks, and distractors where it has none, come from `procedural` always.
    """

    def __init__(self, procedural: ShapeSource, library: LibrarySource, cad_fraction: float):
        self.procedural, self.library, self.cad_fraction = procedural, library, cad_fraction

    def _pick(self, rng: np.random.Generator, in_library: bool) -> ShapeSource:
        # Drawn whether or not the library can serve: a library with every class gives the same rooms.
        cad = rng.random() < self.cad_fraction
        return self.library if cad and in_library else self.procedural

    def draw(self, class_id: int, rng: np.random.Generator) -> ObjectShape:
        return self._pick(rng, class_id in self.library.classes).draw(class_id, rng)

    def draw_distractor(self, rng: np.random.Generator) -> ObjectShape:
        return self._pick(rng, self.library.has_distractors).draw_distractor(rng)


def default_source(config: SynthConfig) -> ShapeSource:
    """Procedural furniture, mixed with the CAD library of `config.shape_library` when set."""
    from rfdnet.data.synth.furniture import ProceduralSource

    if config.shape_library is None:
        return ProceduralSource()
    from rfdnet.data.shapes.library import LibrarySource

    library = LibrarySource(config.shape_library, keep=config.library_keep, drop=config.library_drop)
    return MixedSource(ProceduralSource(), library, config.cad_fraction)


def library_gaps(config: SynthConfig) -> list[str]:
    """What MixedSource draws procedurally for want of library shapes: class names, and "distractors"
    where the library has no others; empty without a library or with a cad fraction of 0.

    A folder that is no shape library raises InputError, and so does CAD only (a cad fraction of 1)
    from a library that lacks one of the 8 classes.
    """
    from rfdnet.data.shapes.library import LibrarySource

    if config.shape_library is None:
        return []
    library = LibrarySource(config.shape_library, keep=config.library_keep, drop=config.library_drop)
    if not len(library):
        raise InputError(f"{config.shape_library}: no shape is left after the library selection "
                         f"(keep {list(config.library_keep)}, drop {list(config.library_drop)})")
    missing = [CLASS_NAMES[c] for c in range(NUM_CLASSES) if c not in library.classes]
    if missing and config.cad_fraction == 1.0:
        raise InputError(f"{config.shape_library}: the shape library has no {', '.join(missing)}, and a cad "
                         "fraction of 1 asks for CAD shapes only; import some, or lower the fraction to "
                         "draw them procedurally")
    if config.cad_fraction == 0.0:
        return []
    return missing + ([] if library.has_distractors else ["distractors"])


def scene_id(index: int) -> str:
    return f"synth_{index:05d}"


def scene_rng(seed: int, index: int) -> np.random.Generator:
    """The generator of scene `index`: independent of every other scene and of the split draw."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(0, index)))


def split_scenes(num_scenes: int, seed: int, fractions: tuple[float, float, float]) -> dict[str, list[str]]:
    """Scene ids of train / val / test: a seeded shuffle cut by the fractions (rounded)."""
    order = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(1,))).permutation(num_scenes)
    cuts = np.round(np.cumsum(fractions) * num_scenes).astype(int)
    cuts[-1] = num_scenes
    parts = np.split(order, cuts[:-1])
    return {name: [scene_id(i) for i in sorted(part)] for name, part in zip(SPLITS, parts)}


def generate_scene(index: int, config: SynthConfig, source: ShapeSource) -> tuple[Scene, list[ObjectShape], dict]:
    """Furnish room `index` and scan it with `config.sensor`.

    -> the scene, the shape of each labelled object (rows of scene.boxes), and a JSON-ready
    record of the layout (room, objects with kind and source, distractors).
    """
    _check_sensor(config.sensor)
    rng = scene_rng(config.seed, index)
    if config.randomize is not None:
        draws = randomize_rng(config.seed, index)
        config = replace(config, scanner=draw_scanner(config.scanner, draws, config.randomize),
                         room=draw_room(config.room, draws, config.randomize))
        config = replace(config, sensor=draw_sensor(config.sensor, draws, config.randomize))  # after: old bytes
        if config.randomize.warps_shapes:
            source = RandomizedSource(source, draws, config.randomize)
    layout = generate_layout(source, rng, config.room)
    points, instances, views = scan_layout(layout, rng, config)

    labelled = layout.labelled
    counts = np.bincount(instances[instances >= 0], minlength=len(labelled))
    keep = counts >= max(1, math.ceil(config.min_object_fraction * config.num_points))
    remap = np.full(len(labelled) + 1, -1, dtype=np.int32)  # the last entry maps -1 to -1
    remap[:-1][keep] = np.arange(keep.sum(), dtype=np.int32)
    instances = remap[instances]

    sid = scene_id(index)
    kept = [o for o, k in zip(labelled, keep) if k]
    for o in kept:
        if o.shape.samples is None:
            raise ValueError(f"shape source gave a {CLASS_NAMES[o.class_id]} without occupancy samples")
    classes = np.array([o.class_id for o in kept], dtype=np.int32)
    scene = Scene(
        points=points,
        instance_ids=instances,
        semantic_ids=np.append(classes, -1)[instances],
        boxes=np.array([o.box for o in kept]).reshape(-1, 7),
        box_classes=classes,
        shape_ids=np.array([f"{sid}_{k:02d}" for k in range(len(kept))], dtype=str),
    )
    record = _layout_record(sid, layout, keep, counts, views)
    if config.randomize is not None:
        if config.sensor != "tripod":  # the tripod reads no walk camera
            record["scanner"] = json.loads(json.dumps(asdict(config.scanner)))
        record["room_rule"] = {"layout": config.room.layout, "loose": config.room.loose,
                               "area_per_object": config.room.area_per_object}
        if config.randomize.room_scale != LATER_FIELDS["room_scale"] and config.room.layout == "walls":
            record["room_rule"]["side"] = list(config.room.side)
        if config.randomize.tripod_share > 0:
            record["sensor"] = config.sensor
    return scene, [o.shape for o in kept], record


def scan_layout(layout: RoomLayout, rng: np.random.Generator,
                config: SynthConfig) -> tuple[np.ndarray, np.ndarray, int]:
    """Scan a furnished room with `config.sensor` -> points (N, 3) float32, instance ids (N,) int32
    (index into layout.labelled, -1 for background), and the number of views or stations."""
    meshes, labels = layout.scan_meshes()
    if config.sensor == "tripod":
        stations = tripod_stations(layout.is_free, layout.room.bounds, rng, config.tripod)
        return *scan_tripod(meshes, labels, stations, rng, config.num_points, config.tripod), len(stations)
    targets = np.array([o.box[:3] for o in layout.objects])
    trajectory = walk_trajectory(layout.is_free, layout.room.bounds, rng, config.scanner, targets)
    if config.sensor == "fused":
        points, instances = scan_fused(meshes, labels, trajectory, rng, config.num_points, config.scanner, config.fused)
    else:
        points, instances = scan_room(meshes, labels, trajectory, rng, config.num_points, config.scanner)
    return points, instances, len(trajectory)


def _check_sensor(sensor: str) -> None:
    if sensor not in SENSORS:
        raise InputError(f"unknown sensor {sensor!r}; choose one of {', '.join(SENSORS)}")


def _layout_record(sid: str, layout: RoomLayout, keep: np.ndarray, counts: np.ndarray, views: int) -> dict:
    def rounded(values) -> list[float]:
        return [round(float(v), 5) for v in np.ravel(values)]

    objects, unlabelled = [], []
    for obj, kept, count in zip(layout.labelled, keep, counts):
        entry = {"class": CLASS_NAMES[obj.class_id], "kind": obj.shape.kind, "source": obj.shape.source,
                 "box": rounded(obj.box), "points": int(count), "on": obj.support}
        if kept:
            entry["shape_id"] = f"{sid}_{len(objects):02d}"
            objects.append(entry)
        else:
            unlabelled.append(entry)
    room = layout.room
    return {
        "scene_id": sid,
        "room": {
            "outline": [rounded(p) for p in room.outline],
            "height": round(room.height, 5),
            "doorways": [{"edge": d.edge, "start": round(d.start, 5), "end": round(d.end, 5), "top": round(d.top, 5)}
                         for d in room.doorways],
        },
        "views": views,
        "objects": objects,
        "unlabelled": unlabelled,  # too few scanned points to count as an object (min_object_fraction)
        "distractors": [{"kind": o.shape.kind, "source": o.shape.source, "box": rounded(o.box), "on": o.support}
                        for o in layout.distractors],
    }


def write_scene(root: Path, index: int, config: SynthConfig, source: ShapeSource) -> str:
    """Generate scene `index` and write its shapes, its layout record, then its scene file."""
    scene, shapes, record = generate_scene(index, config, source)
    for shape_id, shape in zip(scene.shape_ids, shapes):
        save_shape(root, str(shape_id), shape.samples, shape.mesh)
    sid = record["scene_id"]
    write_text(root / "layouts" / f"{sid}.json", json.dumps(record, indent=1, sort_keys=True) + "\n")
    save_scene(scene_path(root, sid), scene)
    return sid


_worker: dict = {}


def _init_worker(root: Path, config: SynthConfig, source: Callable[[], ShapeSource] | None) -> None:
    _worker.update(root=root, config=config, source=source() if source else default_source(config))


def _work(index: int) -> str:
    return write_scene(_worker["root"], index, _worker["config"], _worker["source"])


def generate_dataset(
    out: Path,
    config: SynthConfig,
    workers: int = 1,
    source: Callable[[], ShapeSource] | None = None,
) -> list[str]:
    """Write (or finish) a synthetic dataset root at `out`; returns all scene ids.

    source: builds the shape source in each worker (a picklable callable, e.g. a class); default
    procedural furniture, mixed with `config.shape_library`. A root made with other parameters
    raises InputError rather than mixing two datasets; so does anything wrong with the arguments,
    before anything is written.
    """
    out = Path(out)
    _check(config, workers)
    fallback = library_gaps(config) if source is None else []
    resumable_dir(out, ("meta.json",), "a dataset root")
    params = _params(config, source, fallback)
    if (out / "meta.json").exists():
        _check_same(out, params)
    else:
        write_meta(out, SOURCE_NAME, params)
    if fallback:
        print(f"rfdnet synth: the shape library {config.shape_library} has no {', '.join(fallback)}; "
              "procedural shapes stand in for them (meta.json: params.procedural_fallback)", file=sys.stderr)
    for split, ids in split_scenes(config.num_scenes, config.seed, config.split_fractions).items():
        write_split(out, split, ids)

    for folder in (p for p in out.iterdir() if p.is_dir()):  # from a run killed mid-write
        remove_temporaries(folder)
    ids = [scene_id(i) for i in range(config.num_scenes)]
    pending = [i for i, sid in enumerate(ids) if not scene_path(out, sid).exists()]
    with tqdm(total=len(pending), desc="rfdnet synth", unit="scene", disable=None) as bar:
        if workers == 1 or len(pending) <= 1:
            _init_worker(out, config, source)
            for i in pending:
                _work(i)
                bar.update()
        else:
            # spawn: workers start clean (no inherited Embree or tqdm threads) on every platform
            context = multiprocessing.get_context("spawn")
            with context.Pool(min(workers, len(pending)), _init_worker, (out, config, source)) as pool:
                for _ in pool.imap_unordered(_work, pending):
                    bar.update()
    return ids


def _check(config: SynthConfig, workers: int) -> None:
    if config.num_scenes < 1:
        raise InputError(f"need at least 1 scene, got {config.num_scenes}")
    if config.num_points < 1:
        raise InputError(f"need at least 1 point per scan, got {config.num_points}")
    if workers < 1:
        raise InputError(f"need at least 1 worker, got {workers}")
    _check_sensor(config.sensor)
    fractions = config.split_fractions
    if len(fractions) != 3 or min(fractions) < 0 or abs(sum(fractions) - 1.0) > 1e-6:
        raise InputError(f"split fractions must be three numbers >= 0 that sum to 1, got {fractions}")
    if not 0.0 <= config.cad_fraction <= 1.0:
        raise InputError(f"cad fraction must lie in [0, 1], got {config.cad_fraction}")
    if config.shape_library is not None and not Path(config.shape_library).exists():
        raise InputError(f"{config.shape_library}: no such shape library")
    if (config.library_keep or config.library_drop) and (config.shape_library is None or config.cad_fraction == 0):
        raise InputError("a library selection (keep/drop) needs a shape library and a cad fraction above 0")
    if config.room.layout not in LAYOUT_RULES:
        raise InputError(f"unknown layout rule {config.room.layout!r}; choose one of {', '.join(LAYOUT_RULES)}")


def _params(config: SynthConfig, source: Callable[[], ShapeSource] | None, fallback: list[str]) -> dict:
    params = asdict(config)
    if config.shape_library is not None:
        params["shape_library"] = str(config.shape_library)
    params["shape_source"] = "default" if source is None else f"{source.__module__}.{source.__qualname__}"
    # Options added after the first datasets are recorded only when set, so those keep their bytes.
    for key in ("library_keep", "library_drop"):
        if not params[key]:
            del params[key]
    if params["randomize"] is None:
        del params["randomize"]
    else:
        for key, default in LATER_FIELDS.items():
            if getattr(config.randomize, key) == default:
                del params["randomize"][key]
    if params["room"]["layout"] == "walls":
        del params["room"]["layout"]
    if params["room"]["loose"] == 0.0:
        del params["room"]["loose"]
    # The sensor and its settings, only for another than the walk; the walk's live in "scanner".
    drawn = {"tripod"} if (config.randomize is not None and config.randomize.tripod_share > 0
                           and config.sensor == "walk") else set()
    for sensor in ("tripod", "fused"):
        if config.sensor != sensor and sensor not in drawn:
            del params[sensor]
    if config.sensor == "walk":
        del params["sensor"]
    elif config.sensor == "tripod":
        del params["scanner"]
    if fallback:  # absent for a library with everything, so such datasets keep their bytes
        params["procedural_fallback"] = fallback
    return json.loads(json.dumps(params))  # tuples as lists, as read back from meta.json


def _check_same(out: Path, params: dict) -> None:
    try:
        meta = read_meta(out)
    except ValueError:  # not JSON
        raise InputError(f"{out / 'meta.json'}: unreadable; choose another --out") from None
    old = meta.get("params", {}) if meta.get("source") == SOURCE_NAME else {}
    differ = sorted(k for k in set(old) | set(params) if old.get(k) != params.get(k))
    if differ:
        raise InputError(f"{out} holds a dataset made with other parameters ({', '.join(differ)}); "
                         "choose another --out")
