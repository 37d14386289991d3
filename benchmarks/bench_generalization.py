"""Generalization: weights on rooms whose furniture, sensor or layout their training never saw.

    python benchmarks/bench_generalization.py --lib data/cad_lib \
        --model shipped=rfdnet/weights/rfdnet-synth.safetensors [--model LABEL=W ...] \
        [--scenes 12] [--sets mixed,cc0,...] [--out docs/results/generalization.md]

Each test set is `rfdnet synth` with one thing changed from the training rooms (furniture, sensor
or layout), or all three at once; it is built once under --data-root (default
data/generalization/<set>) from seeds in TEST_SEEDS, which no training or tuning run uses. Every
model (a row; LABEL names its training data in TRAINING) is scored on every set (a column) by the
protocol of `rfdnet evaluate` at 64^3, fp32, VOC07 11-point AP: detection mAP@0.5, completion
mAP@0.5 and reconstruction IoU at 32^3. A cell is "unseen" where the test set holds furniture, a
sensor or a layout the row's training data did not. The goal (issue 34): every unseen cell within
0.10 det and completion mAP@0.5 of the row's in-distribution cell (TRAINING[label].home).

Cell metrics are cached as runs/generalization/<label>/<set>.json, keyed by the weights' digest;
--fresh recomputes them. FINAL_SEEDS are kept aside for one last reading (--final) and not
otherwise generated.
"""

from __future__ import annotations

import hashlib
import json
import platform
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import torch

from _common import publish

from rfdnet.api import load_model
from rfdnet.data.synth.dataset import SynthConfig, generate_dataset
from rfdnet.data.synth.room import LAYOUTS
from rfdnet.errors import ArgumentParser, InputError, run_script
from rfdnet.eval.protocol import assemble_metrics, score_split
from rfdnet.fileio import write_text
from rfdnet.model.precision import cpu_description
from rfdnet.pipeline import at_resolution

TEST_SEEDS = 9_100_000   # test set k uses seed TEST_SEEDS + k
FINAL_SEEDS = 9_900_000  # read once, at the end (--final)
CATALOGS = ("BlendSwap-CC-0", "BlendSwap-CC-BY")
AUTHOR_HALVES = frozenset({"authors-0", "authors-1"})
RESOLUTION = 64
CACHE = Path("runs/generalization")


@dataclass(frozen=True)
class Factors:
    """What rooms hold: furniture sources ("procedural", catalogue names, "authors-0/1" halves),
    sensors and layout rules."""

    furniture: frozenset[str]
    sensors: frozenset[str] = frozenset({"walk"})
    layouts: frozenset[str] = frozenset({"walls"})

    def unseen_by(self, training: "Factors") -> list[str]:
        """The axes on which these rooms hold something `training` did not. Training on both
        catalogues has seen both halves of their authors."""
        seen = {"furniture": training.furniture | (AUTHOR_HALVES if set(CATALOGS) <= training.furniture else set()),
                "sensors": training.sensors, "layouts": training.layouts}
        return [axis for axis in ("furniture", "sensors", "layouts") if not getattr(self, axis) <= seen[axis]]


@dataclass(frozen=True)
class TestSet:
    name: str
    description: str
    factors: Factors
    cad_fraction: float = 0.0
    keep: tuple[str, ...] = ()
    sensor: str = "walk"
    layout: str = "walls"


MIXED = frozenset({"procedural", *CATALOGS})
# Over 90% CAD: a catalogue's missing classes (CC-0 has no bathtub, CC-BY no trash bin or display)
# stay procedural, as `rfdnet synth` draws them.
CAD_ONLY = 0.95
TEST_SETS = [
    TestSet("mixed", "procedural and both BlendSwap catalogues, walking depth camera, furnished rooms",
            Factors(MIXED), cad_fraction=0.5),
    TestSet("procedural", "procedural furniture only", Factors(frozenset({"procedural"}))),
    TestSet("cc0", "furniture of the BlendSwap-CC-0 catalogue", Factors(frozenset({"BlendSwap-CC-0", "procedural"})),
            cad_fraction=CAD_ONLY, keep=("catalog=BlendSwap-CC-0",)),
    TestSet("ccby", "furniture of the BlendSwap-CC-BY catalogue",
            Factors(frozenset({"BlendSwap-CC-BY", "procedural"})),
            cad_fraction=CAD_ONLY, keep=("catalog=BlendSwap-CC-BY",)),
    TestSet("authors-1", "furniture by one half of the catalogues' authors (`author_half=1`)",
            Factors(frozenset({"authors-1", "procedural"})), cad_fraction=CAD_ONLY, keep=("author_half=1",)),
    TestSet("tripod", "mixed furniture, tripod panoramic scanner", Factors(MIXED, sensors=frozenset({"tripod"})),
            cad_fraction=0.5, sensor="tripod"),
    TestSet("fused", "mixed furniture, ScanNet-like fused mesh vertices", Factors(MIXED, sensors=frozenset({"fused"})),
            cad_fraction=0.5, sensor="fused"),
    TestSet("scatter", "mixed furniture, small rooms packed anywhere at any heading",
            Factors(MIXED, layouts=frozenset({"scatter"})), cad_fraction=0.5, layout="scatter"),
    TestSet("all-new", "CC-BY furniture, tripod scanner and scattered rooms at once",
            Factors(frozenset({"BlendSwap-CC-BY", "procedural"}), frozenset({"tripod"}), frozenset({"scatter"})),
            cad_fraction=CAD_ONLY, keep=("catalog=BlendSwap-CC-BY",), sensor="tripod", layout="scatter"),
]


@dataclass(frozen=True)
class Training:
    description: str
    factors: Factors
    home: str  # the in-distribution test set


TRAINING = {
    "shipped": Training("the shipped weights: procedural + both catalogues, walking camera, furnished rooms",
                        Factors(MIXED), home="mixed"),
    "randomized": Training("the shipped weights trained on in 576 rooms of `rfdnet synth --randomize` (shapes "
                           "warped, the walking camera's noise, range, height and views, the room's crowding and "
                           "up to half its objects off the walls at any heading, drawn per room; "
                           "recipes/generalize/joint-randomized.yaml)", Factors(MIXED), home="mixed"),
    "control": Training("the control of `randomized` and `layout-sensor`: the same joint stage on 576 plain mixed "
                        "rooms (`rfdnet synth` without --randomize, same seed and sizes)", Factors(MIXED), home="mixed"),
    "layout-sensor": Training("the shipped weights, the same joint stage on 576 rooms of `rfdnet synth --randomize "
                              "recipes/generalize/randomize-layout-sensor.yaml` (seed 6): shapes as they are; the "
                              "walking camera's draws; crowding 1-3.5 m² per object, up to every floor object off "
                              "the walls at any heading, rooms 0.8-1 of the usual sides; a third of the rooms (213 "
                              "of 600) by the tripod. The scatter rule itself and the fused sensor stay unseen",
                              Factors(MIXED, sensors=frozenset({"walk", "tripod"})), home="mixed"),
}


def build_set(test: TestSet, index: int, lib: str, root: Path, scenes: int, seed_base: int) -> Path:
    """Write (or finish) the rooms of `test` under root/<name>; every scene is in the test split."""
    out = root / test.name
    config = SynthConfig(num_scenes=scenes, seed=seed_base + index, split_fractions=(0.0, 0.0, 1.0),
                         shape_library=lib if test.cad_fraction > 0 else None, cad_fraction=test.cad_fraction,
                         library_keep=test.keep, room=LAYOUTS[test.layout], sensor=test.sensor)
    generate_dataset(out, config, workers=1)
    return out


def digest(path: str) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16]


def score_cell(label: str, weights: str, test: TestSet, data: Path, fresh: bool) -> dict:
    """Metrics of `weights` on the test split of `data`, cached by the weights' digest."""
    cache = CACHE / label / f"{test.name}.json"
    key = {"weights": digest(weights), "data": str(data), "resolution": RESOLUTION}
    if cache.is_file() and not fresh:
        cached = json.loads(cache.read_text())
        if cached.get("key") == key:
            return cached
    model = load_model(weights, precision="fp32")
    inference = at_resolution(model.inference, RESOLUTION)
    start = time.perf_counter()
    scores = score_split(model.network, inference, data, "test", None, model.decoder_dtype)
    metrics = assemble_metrics(scores, "voc07")
    cell = {"key": key, "seconds": round(time.perf_counter() - start, 1),
            "det": metrics["detection"]["mAP@0.5"], "comp": metrics["completion"]["mAP@0.5"],
            "iou32": (metrics["reconstruction"] or {}).get("iou_32"), "counts": metrics["counts"],
            "det_per_class": metrics["detection"]["per_class"]}
    write_text(cache, json.dumps(cell, indent=1) + "\n")
    return cell


def _fmt(value: float | None) -> str:
    return "—" if value is None else f"{value:.3f}"


def report(models: dict[str, str], sets: list[TestSet], cells: dict, command: str, seconds: float) -> str:
    lines = [
        "# Generalization: furniture, sensors and layouts the training never saw", "",
        f"`{command}`", "",
        f"{cpu_description()}, torch {torch.__version__}, Python {platform.python_version()}; scoring took "
        f"{sum(c['seconds'] for c in cells.values()):.0f} s over the cells, each when it was computed (this run: "
        f"{seconds:.0f} s, cached cells cost nothing). Every cell: `rfdnet evaluate`'s protocol on the set's rooms at 64³, fp32, "
        "**VOC07 11-point AP**: detection mAP@0.5 / completion mAP@0.5 / reconstruction IoU@32. "
        f"Rooms of 80K points from seeds {TEST_SEEDS}+ (one seed per set), which no training or tuning used; "
        f"seeds {FINAL_SEEDS}+ are kept aside for one last reading. The library (--lib) is the shipped weights' "
        "CAD furniture: both BlendSwap catalogues, `rfdnet shapes import ... --max-distractors 40` as in "
        "`recipes/rfdnet-synth/reproduce.sh`.", "",
        "## Test sets", "",
        "| set | rooms | ground-truth objects | what changes |", "|---|---:|---:|---|",
    ]
    first = next(iter(models))
    for test in sets:
        counts = cells[first, test.name]["counts"]
        lines.append(f"| {test.name} | {counts['scenes']} | {counts['gt_objects']} | {test.description} |")
    lines += ["", f"A set is {', '.join(sorted({str(cells[first, t.name]['counts']['scenes']) for t in sets}))} rooms; "
              "the spread of a cell between draws of rooms was not measured, so read a Δ of a few hundredths "
              "as possibly noise.", "", "## The matrix", "",
              "Rows: the training data of a model (its weights). *Unseen* marks what the set holds that the "
              "training did not; Δ is against the row's in-distribution cell (**home**).", "",
              "| training \\ test | " + " | ".join(t.name for t in sets) + " |",
              "|---|" + "---|" * len(sets)]
    for label in models:
        training = TRAINING[label]
        row = [f"**{label}**"]
        for test in sets:
            cell = cells[label, test.name]
            unseen = test.factors.unseen_by(training.factors)
            mark = " (home)" if test.name == training.home else (f" *unseen {', '.join(unseen)}*" if unseen else "")
            row.append(f"{_fmt(cell['det'])} / {_fmt(cell['comp'])} / {_fmt(cell['iou32'])}{mark}")
        lines.append("| " + " | ".join(row) + " |")
    lines += ["", "## The goal: unseen cells within 0.10 of home", "",
              "| training | test | Δ det mAP@0.5 | Δ completion mAP@0.5 | within 0.10 |", "|---|---|---:|---:|---|"]
    for label in models:
        training = TRAINING[label]
        home = cells[label, training.home]
        for test in sets:
            if test.name == training.home or not test.factors.unseen_by(training.factors):
                continue
            cell = cells[label, test.name]
            d_det, d_comp = cell["det"] - home["det"], cell["comp"] - home["comp"]
            ok = "yes" if d_det >= -0.10 and d_comp >= -0.10 else "no"
            lines.append(f"| {label} | {test.name} | {d_det:+.3f} | {d_comp:+.3f} | {ok} |")
    lines += ["", "## Training data of each row", ""]
    for label, weights in models.items():
        training = TRAINING[label]
        f = training.factors
        lines.append(f"- **{label}** (`{weights}`): {training.description}. Furniture "
                     f"{', '.join(sorted(f.furniture))}; sensors {', '.join(sorted(f.sensors))}; "
                     f"layouts {', '.join(sorted(f.layouts))}; home set {training.home}.")
    lines += ["", "Each set's per-class detection AP is in runs/generalization/<row>/<set>.json after a run."]
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--lib", required=True, help="the CAD library of both BlendSwap catalogues")
    parser.add_argument("--model", action="append", required=True, metavar="LABEL=WEIGHTS",
                        help=f"a row; LABEL one of {', '.join(TRAINING)}")
    parser.add_argument("--scenes", type=int, default=12)
    parser.add_argument("--sets", default=",".join(t.name for t in TEST_SETS))
    parser.add_argument("--data-root", default="data/generalization")
    parser.add_argument("--final", action="store_true", help="the kept-aside seeds (read once, at the end)")
    parser.add_argument("--fresh", action="store_true", help="recompute cached cells")
    parser.add_argument("--out", default=None, help="the page to write (default: print it)")
    args = parser.parse_args()
    models = {}
    for term in args.model:
        label, sep, weights = term.partition("=")
        if not sep or label not in TRAINING or not Path(weights).is_file():
            raise InputError(f"--model {term!r}: expected LABEL=WEIGHTS with LABEL one of {', '.join(TRAINING)}")
        models[label] = weights
    by_name = {t.name: t for t in TEST_SETS}
    names = args.sets.split(",")
    if unknown := [n for n in names if n not in by_name]:
        raise InputError(f"unknown test sets {', '.join(unknown)}; known: {', '.join(by_name)}")
    # Every row's Δ is against its home set: score it too.
    names += [home for home in dict.fromkeys(TRAINING[label].home for label in models) if home not in names]
    sets = [by_name[n] for n in names]
    root = Path(args.data_root) / ("final" if args.final else "")
    seed_base = FINAL_SEEDS if args.final else TEST_SEEDS
    start = time.perf_counter()
    cells = {}
    for test in sets:
        data = build_set(test, TEST_SETS.index(test), args.lib, root, args.scenes, seed_base)
        for label, weights in models.items():
            cells[label, test.name] = cell = score_cell(label + ("-final" if args.final else ""), weights,
                                                        test, data, args.fresh)
            print(f"{label} on {test.name}: det {_fmt(cell['det'])} comp {_fmt(cell['comp'])} "
                  f"iou32 {_fmt(cell['iou32'])} ({cell['seconds']} s)", flush=True)
    command = "python " + " ".join(["benchmarks/bench_generalization.py", *sys.argv[1:]])
    page = report(models, sets, cells, command, time.perf_counter() - start)
    publish(page, args.out)


if __name__ == "__main__":
    run_script(main)
