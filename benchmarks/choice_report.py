"""What the choose_*.py benchmarks share: their command line, completion mAP of rooms split into
those that choose a test-time setting and those that check it, and the report they write."""

from __future__ import annotations

import argparse

import numpy as np

from rfdnet.classes import CLASS_NAMES
from rfdnet.errors import InputError
from rfdnet.eval.completion import completion_ap, completion_overlaps
from rfdnet.fileio import write_text
from rfdnet.mesh.agreement import agreement
from split_args import split_parser


def completion_maps(scenes: list[dict], scale: float) -> dict:
    """Completion AP (VOC07) of the scenes' meshed detections, scores weighed at `scale` (0: none).

    scenes: per scene {"classes", "scores", "distances" (P,), "overlaps" (P, G), "gt_classes" (G,)}
    -> {"mAP@0.25", "mAP@0.5", "AP@0.5": {class name: AP}, "rooms": len(scenes)}.
    """
    scores = [s["scores"] * agreement(s["distances"], scale) if scale > 0 else s["scores"] for s in scenes]
    result = completion_ap([s["classes"] for s in scenes], scores, [s["gt_classes"] for s in scenes],
                           [s["overlaps"] for s in scenes])
    return {"mAP@0.25": result[0.25]["mAP"], "mAP@0.5": result[0.5]["mAP"], "AP@0.5": result[0.5]["AP"],
            "rooms": len(scenes)}


def room_record(meshed: dict, truth: dict) -> dict:
    """What completion_maps needs of one room: its meshed detections' classes, scores and completion
    overlaps with its ground truth (rfdnet.evaluate.ground_truth), and the GT classes."""
    return {"classes": np.asarray(meshed["classes"]), "scores": np.asarray(meshed["scores"], np.float64),
            "overlaps": completion_overlaps(meshed, truth), "gt_classes": np.asarray(truth["classes"])}


def split_maps(scenes: list[dict], choose: int, scale: float) -> tuple[dict, dict | None, dict]:
    """completion_maps on the first `choose` scenes, on the rest (None when there are none), on all."""
    rest = scenes[choose:]
    return completion_maps(scenes[:choose], scale), completion_maps(rest, scale) if rest else None, \
        completion_maps(scenes, scale)


def choice_tables(results: dict[float, tuple[dict, dict | None, dict]], column: str, zero: str, choose: int,
                  total: int) -> tuple[float, list[str]]:
    """The setting with the best mean of completion mAP@0.25 and mAP@0.5 on the first `choose` rooms,
    and the report's two tables. results: split_maps' per setting; column: the settings' header;
    zero: what a setting of 0 means; total: the rooms -> (best, markdown lines)."""
    best = max(results, key=lambda v: results[v][0]["mAP@0.25"] + results[v][0]["mAP@0.5"])
    chosen = min(choose, total)

    def cell(maps: dict | None) -> str:
        return "" if maps is None else f"{maps['mAP@0.25']:.3f} / {maps['mAP@0.5']:.3f}"

    def label(value: float) -> str:
        return (f"0 ({zero})" if value == 0 else f"{value:g}") + (" (chosen)" if value == best else "")

    rest = f"rooms {chosen + 1}-{total}" if total > chosen else "no rooms left"
    lines = [f"| {column} | rooms 1-{chosen} | {rest} | all {total} |", "|---:|---:|---:|---:|"]
    lines += [f"| {label(v)} | {cell(a)} | {cell(b)} | {cell(c)} |" for v, (a, b, c) in results.items()]
    lines += ["", f"Completion AP@0.5 per class, all {total} rooms:", "",
              f"| {column} | " + " | ".join(CLASS_NAMES) + " |", "|---:|" + "---:|" * len(CLASS_NAMES)]
    # A class without ground truth in these rooms has no AP.
    lines += [f"| {label(v)} | " + " | ".join(f"{c['AP@0.5'][n]:.3f}" if n in c["AP@0.5"] else "–"
                                              for n in CLASS_NAMES) + " |"
              for v, (_, _, c) in results.items()]
    return best, lines


def write_choice_report(args: argparse.Namespace, script: str, title: str, values: tuple[str, str], what: str,
                        results: dict[float, tuple[dict, dict | None, dict]], column: tuple[str, str],
                        export_flag: str, seconds: float, precision: str) -> None:
    """A choose_*.py report to args.out: its command, what was varied, choice_tables, the export flag.

    values: the flag and text of the settings tried; what: how a setting changes the meshed
    detections; column: the settings' header and what 0 means."""
    total = next(iter(results.values()))[2]["rooms"]
    best, tables = choice_tables(results, *column, args.choose_scenes, total)
    lines = [
        f"# {title}, chosen on validation",
        "",
        f"`python benchmarks/{script} --weights {args.weights} --data {args.data} --split {args.split} "
        f"--max-scenes {args.max_scenes} --choose-scenes {args.choose_scenes} --resolution {args.resolution} "
        f"{values[0]} {values[1]}` ({seconds:.0f} s, decoder {precision}).",
        "",
        f"The first {total} scenes of the {args.split} split, meshes at {args.resolution}³ with the weights' other "
        f"mesh settings. Completion mAP (VOC07) at mesh IoU 0.25 / 0.5, {what}. Chosen: the best mean of "
        f"mAP@0.25 and mAP@0.5 on rooms 1-{min(args.choose_scenes, total)}; the rooms after them check it.",
        "",
        *tables,
        "",
        f"As weights: `rfdnet export-weights W --out W2.safetensors {export_flag} {best:g}`.",
    ]
    write_text(args.out, "\n".join(lines) + "\n")
    print(f"chosen {best:g}; wrote {args.out}")


def parse_scales(text: str, flag: str = "--scales", zero: str = "0: detection scores") -> list[float]:
    """--scales "0,0.03,..." -> the lengths in metres, each finite and >= 0 (`zero` says what 0 means)."""
    try:
        scales = [float(part) for part in text.split(",")]
    except ValueError:
        raise InputError(f"{flag}: expected comma-separated numbers, got {text!r}") from None
    if not all(0.0 <= s < float("inf") for s in scales):
        raise InputError(f"{flag}: each must be a finite number >= 0 ({zero}), got {text!r}")
    return scales


def choice_args(description: str, out: str, values: tuple[str, str], zero: str
                ) -> tuple[argparse.Namespace, list[float]]:
    """A choose_*.py command line: split_parser's, --choose-scenes, --resolution and the flag of the
    settings to try, values = (flag, default); zero: what a setting of 0 means -> (args, the settings)."""
    parser = split_parser(description, max_scenes=60, out=out, many_weights=False)
    parser.add_argument("--choose-scenes", type=int, default=24)
    parser.add_argument("--resolution", type=int, default=64)
    parser.add_argument(values[0], default=values[1])
    args = parser.parse_args()
    settings = parse_scales(getattr(args, values[0].lstrip("-").replace("-", "_")), values[0], f"0: {zero}")
    if args.choose_scenes < 1:
        raise InputError(f"--choose-scenes must be at least 1, got {args.choose_scenes}")
    return args, settings
