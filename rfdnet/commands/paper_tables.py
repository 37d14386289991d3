"""docs/results/paper-tables.md: the paper's Tables 1-7 beside the grid of `rfdnet experiments paper`.

Our cells are the mean over the grid's seeds, with the spread (max - min) beside it; the paper's
numbers are its ScanNet v2 figures (the paper's text), not ours, and not comparable in level:
other rooms, other sizes. What can be compared is the direction of each claim. A claim "holds"
where every comparison it rests on goes the paper's way by more than the larger spread of its two
cells over seeds, "does not hold" where one goes the other way by more than that, and is "within
noise here" otherwise; with fewer than two seeds scored it is not judged.
"""

from __future__ import annotations

import json
import os
import platform
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rfdnet.errors import InputError
from rfdnet.fileio import write_text

# The paper's tables (ScanNet v2; AP in %). Table 1's class order is the paper's.
PAPER_T1_CLASSES = ("display", "bathtub", "trash_bin", "sofa", "chair", "table", "cabinet", "bookshelf")
PAPER = {
    "t1": {"without": (23.96, 19.00, 18.49, 13.67, 10.84, 2.81, 10.14, 12.65, 13.94),
           "with": (26.67, 27.57, 23.34, 15.71, 12.23, 1.92, 14.48, 13.39, 16.90)},
    "t2": {"without": 32.63, "with": 35.10},
    "t3": {"without": {16: 35.75, 32: 30.21, 64: 24.97}, "with": {16: 37.02, 32: 31.81, 64: 26.65}},
    "t4": {"boxnet": (20.31, 22.79), "mlcvnet": (33.40, 34.77), "votenet_dgcnn": (29.88, 32.30),
           "votenet": (32.63, 35.10)},
    "t5": ((33.89, 14.39), (34.75, 15.23), (35.10, 16.90)),            # 20K, 40K, 80K
    "t6": {5: (34.33, 14.48), 10: (35.10, 16.90), 30: (33.37, 14.34)},
    "t7": {"features": (34.83, 13.97), "points": (34.85, 14.33), "no_denoiser": (35.03, 15.42),
           "full": (35.10, 16.90)},
}
BACKBONE_NAMES = {"votenet": "VoteNet (ours)", "boxnet": "BoxNet", "mlcvnet": "MLCVNet",
                  "votenet_dgcnn": "VoteNet+DGCNN"}
# The shipped weights on the grid's test rooms: what the extras and the long lineage of their
# training bought over the grid's from-scratch w/ joint cell (one model, no seed spread).
SHIPPED_ROWS = (("shipped weights, `--method paper`", "shipped-paper"), ("shipped weights, as shipped", "shipped-weights"))
SKIP_NAMES = {"features": "c1 (proposal features only)", "points": "c2 (point clusters only)",
              "no_denoiser": "c3 (no denoiser)", "full": "Full"}


@dataclass(frozen=True)
class Stat:
    """A metric of one cell over seeds: its values, in %."""

    values: tuple[float, ...]

    @property
    def mean(self) -> float:
        return float(np.mean(self.values))

    @property
    def spread(self) -> float:
        return float(np.ptp(self.values)) if self.values else 0.0

    def __str__(self) -> str:
        if not self.values:
            return "—"
        return f"{self.mean:.2f} ± {self.spread / 2:.2f}" if len(self.values) > 1 else f"{self.mean:.2f}"


def verdict(better: Stat, worse: Stat) -> str:
    """Does `better` exceed `worse` beyond the seed spread? (the module docstring's rule)"""
    if min(len(better.values), len(worse.values)) < 2:
        return "not judged (fewer than 2 seeds)"
    diff, noise = better.mean - worse.mean, max(better.spread, worse.spread)
    return "holds" if diff > noise else "does not hold" if diff < -noise else "within noise here"


def combine(verdicts: list[str]) -> str:
    """A claim resting on several comparisons: each must hold; any that fails fails it."""
    if any(v.startswith("not judged") for v in verdicts):
        return "not judged (fewer than 2 seeds)"
    if "does not hold" in verdicts:
        return "does not hold"
    return "holds" if all(v == "holds" for v in verdicts) else "within noise here"


def _stat(scores: dict[str, list[dict]], name: str, metric) -> Stat:
    return Stat(tuple(100 * metric(s) for s in scores.get(name, []) if metric(s) is not None))


TITLE = "# The paper's analysis experiments, ours beside the paper's"


def check_page(page: Path) -> None:
    """A page is written over only where it is one of these pages (a user's file is kept)."""
    if page.is_dir():
        raise InputError(f"{page}: a folder; --page takes the Markdown file to write")
    if page.exists():
        with open(page, "rb") as f:
            first = f.readline().decode("utf-8", "replace").rstrip("\n")
        if first != TITLE:
            raise InputError(f"{page}: not a page of `rfdnet experiments`; remove it or choose another --page")


def write_page(page: str | os.PathLike, scale, scale_path: Path, cells, paths, command: str) -> None:
    """The page from the scored cells under paths (missing cells show —)."""
    from rfdnet.commands.experiments import DEFAULT_DROPOUT, DEFAULT_SKIP, run_name
    from rfdnet.model.precision import cpu_description

    from rfdnet.commands.experiments import SHIPPED_CELLS

    scores: dict[str, list[dict]] = {}
    for cell in cells:
        path = paths.score(cell.run.name)
        if path.is_file():
            group = run_name(cell.run.stage, cell.run.backbone, cell.run.points, None, cell.run.dropout, cell.run.skip)
            scores.setdefault(group, []).append(json.loads(path.read_text()))
    for shipped in SHIPPED_CELLS:
        if paths.score(shipped).is_file():
            scores[shipped] = [json.loads(paths.score(shipped).read_text())]
    full = scale.points[-1]

    def name(stage: str, backbone: str = "votenet", points: int = full, dropout: int = DEFAULT_DROPOUT,
             skip: str = DEFAULT_SKIP) -> str:
        return run_name(stage, backbone, points, None, dropout, skip)

    det = lambda s: s["det"]  # noqa: E731
    comp = lambda s: s["comp"]  # noqa: E731
    without, joint = name("completion"), name("joint")
    done = sum(len(v) for v in scores.values())
    train_seconds = sum(json.loads(p.read_text())["seconds"] for p in (paths.out / "done").glob("*.json")) \
        if (paths.out / "done").is_dir() else 0.0
    score_seconds = sum(s["seconds"] for v in scores.values() for s in v)
    lines = [
        TITLE,
        "",
        f"`{command}`",
        "",
        f"{cpu_description()}, Python {platform.python_version()}. Scale `{scale_path.stem}` "
        f"({scale_path.name}): network `{scale.network}`, rooms train / val / test {' / '.join(map(str, scale.rooms))} "
        f"(`rfdnet synth`), {full} input points (Table 5: {', '.join(map(str, scale.points))}), detection "
        f"{scale.detection_epochs} epochs, shape stages {scale.shape_epochs} epochs, batch {scale.batch_size}, "
        f"seeds {', '.join(map(str, scale.seeds))}; {done} of {len(cells)} cells scored; training took "
        f"{train_seconds / 3600:.1f} h, scoring {score_seconds / 3600:.1f} h (as recorded by the runs).",
        "",
        "Every cell: the paper's method (`--method paper`) on the grid's test rooms, meshes at "
        f"{scale.resolution}³ (MISE), **VOC07 11-point AP** at IoU 0.5 (the reference's recall levels), "
        "completion under the reference protocol (voxel = the scan's z-extent / 46); the last epoch of each run. "
        "Ours: mean ± half the spread over seeds, in %. Paper: its ScanNet v2 numbers (not ours; other rooms "
        "and sizes, so compare directions, not levels).",
        "",
        "## Claims",
        "",
        "| claim | table | verdict here |",
        "|---|---|---|",
    ]
    claims = []
    verdicts = []
    for backbone in BACKBONE_NAMES:
        before = name("completion") if backbone == "votenet" else name("detection", backbone)
        verdicts.append(verdict(_stat(scores, name("joint", backbone), det), _stat(scores, before, det)))
    claims.append(("joint training helps the detection of every backbone", "4", combine(verdicts)))
    claims.append(("joint training helps instance completion", "1",
                   verdict(_stat(scores, joint, comp), _stat(scores, without, comp))))
    claims.append(("joint training helps detection", "2", verdict(_stat(scores, joint, det), _stat(scores, without, det))))
    iou32 = lambda s: s["iou"]["32"]  # noqa: E731
    claims.append(("joint training helps reconstruction (IoU at 32³)", "3",
                   verdict(_stat(scores, joint, iou32), _stat(scores, without, iou32))))
    counts = [name("joint", points=p) for p in scale.points]
    claims.append(("more input points help (detection and completion)", "5",
                   combine([verdict(_stat(scores, b, m), _stat(scores, a, m)) for m in (det, comp)
                            for a, b in zip(counts, counts[1:])])))
    # Tables 6 and 7 rank both columns the same way (the paper's bold): each claim is read in each.
    order = [name("joint", skip=k) for k in ("features", "points", "no_denoiser", "full")]
    for metric, what in ((comp, "completion"), (det, "detection")):
        best = _stat(scores, joint, metric)
        claims.append((f"N_d = {DEFAULT_DROPOUT} is best ({what})", "6",
                       combine([verdict(best, _stat(scores, name("joint", dropout=d), metric)) for d in (5, 30)])))
        claims.append((f"Full > c3 > c2 > c1 in {what}", "7",
                       combine([verdict(_stat(scores, b, metric), _stat(scores, a, metric))
                                for a, b in zip(order, order[1:])])))
    lines += [f"| {c} | {t} | {v} |" for c, t, v in claims]

    lines += ["", "## Table 1: semantic instance completion, AP@0.5 (mesh IoU)", "",
              "| | " + " | ".join(PAPER_T1_CLASSES) + " | mAP |", "|---|" + "---:|" * (len(PAPER_T1_CLASSES) + 1)]
    for label, cell, key in (("w/o joint", without, "without"), ("w/ joint", joint, "with")):
        lines.append(f"| paper, {label} | " + " | ".join(f"{v:.2f}" for v in PAPER["t1"][key]) + " |")
        per = [str(_stat(scores, cell, lambda s, c=c: s["comp_per_class"].get(c))) for c in PAPER_T1_CLASSES]
        lines.append(f"| ours, {label} | " + " | ".join(per) + f" | {_stat(scores, cell, comp)} |")
    for label, cell in SHIPPED_ROWS:
        per = [str(_stat(scores, cell, lambda s, c=c: s["comp_per_class"].get(c))) for c in PAPER_T1_CLASSES]
        lines.append(f"| {label} | " + " | ".join(per) + f" | {_stat(scores, cell, comp)} |")
    lines += ["", "## Table 2: 3D detection, mAP@0.5", "", "| | paper | ours |", "|---|---:|---:|"]
    for label, cell, key in (("w/o joint", without, "without"), ("w/ joint", joint, "with")):
        lines.append(f"| {label} | {PAPER['t2'][key]:.2f} | {_stat(scores, cell, det)} |")
    lines += [f"| {label} | | {_stat(scores, cell, det)} |" for label, cell in SHIPPED_ROWS]
    lines += ["", "## Table 3: object reconstruction, 3D IoU (matched objects, canonical frame)", "",
              "| resolution | paper w/ / w/o | ours w/ | ours w/o |", "|---|---:|---:|---:|"]
    for r in (16, 32, 64):
        get = lambda s, r=r: s["iou"][str(r)]  # noqa: E731
        lines.append(f"| {r}-d | {PAPER['t3']['with'][r]:.2f} / {PAPER['t3']['without'][r]:.2f} | "
                     f"{_stat(scores, joint, get)} | {_stat(scores, without, get)} |")
    lines += ["", "## Table 4: detection mAP@0.5 with other backbones", "",
              "| backbone | paper w/o | paper w/ | ours w/o | ours w/ |", "|---|---:|---:|---:|---:|"]
    for backbone, title in BACKBONE_NAMES.items():
        before = without if backbone == "votenet" else name("detection", backbone)
        a, b = PAPER["t4"][backbone]
        lines.append(f"| {title} | {a:.2f} | {b:.2f} | {_stat(scores, before, det)} | "
                     f"{_stat(scores, name('joint', backbone), det)} |")
    lines += ["", "## Table 5: input points (trained and tested at that count)", "",
              "| points (paper / ours) | paper det | paper comp | ours det | ours comp |", "|---|---:|---:|---:|---:|"]
    for (a, b), points, paper_points in zip(PAPER["t5"], scale.points, ("20K", "40K", "80K")):
        cell = name("joint", points=points)
        lines.append(f"| {paper_points} / {points} | {a:.2f} | {b:.2f} | {_stat(scores, cell, det)} | "
                     f"{_stat(scores, cell, comp)} |")
    lines += ["", "## Table 6: objectness dropout N_d", "",
              "| N_d | paper det | paper comp | ours det | ours comp |", "|---|---:|---:|---:|---:|"]
    for dropout, (a, b) in PAPER["t6"].items():
        cell = name("joint", dropout=dropout)
        lines.append(f"| {dropout} | {a:.2f} | {b:.2f} | {_stat(scores, cell, det)} | {_stat(scores, cell, comp)} |")
    lines += ["", "## Table 7: skip propagation (all jointly trained)", "",
              "| | paper det | paper comp | ours det | ours comp |", "|---|---:|---:|---:|---:|"]
    for skip, (a, b) in PAPER["t7"].items():
        cell = name("joint", skip=skip)
        lines.append(f"| {SKIP_NAMES[skip]} | {a:.2f} | {b:.2f} | {_stat(scores, cell, det)} | "
                     f"{_stat(scores, cell, comp)} |")
    lines += ["", f"Raw scores: {paths.out}/scores/<run>.json; per run its training record in {paths.out}/done/."]
    write_text(Path(page), "\n".join(lines) + "\n")
