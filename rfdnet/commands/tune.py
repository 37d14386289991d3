"""`rfdnet tune`: a test-time setting of a weights file chosen on validation rooms.

mesh-threshold (InferenceConfig.mesh_threshold and mesh_class_thresholds), score-distance
(mesh_score_distance) and floor-snap (floor_snap_distance). What is measured and the page written
are rfdnet.eval.tuning's; these drivers check their outputs before any work, load the weights, run,
write the page (and, given write_weights, the weights file again with the chosen setting in its
InferenceConfig) atomically and print the choice.
"""

from __future__ import annotations

import dataclasses
import os
import time
from pathlib import Path
from typing import Callable

from rfdnet.api import DEFAULT_SCORE_THRESHOLD, Predictor, load_model
from rfdnet.config import InferenceConfig
from rfdnet.errors import InputError
from rfdnet.eval.tuning import (
    ThresholdChoice,
    choice_report,
    choose_setting,
    choose_thresholds,
    floor_snap_rooms,
    score_distance_rooms,
    split_maps,
    split_scenes,
    threshold_report,
    threshold_results,
)
from rfdnet.fileio import check_output_file, write_text
from rfdnet.pipeline import at_resolution
from rfdnet.weights import write_inference

PathLike = str | os.PathLike


def parse_settings(text: str, flag: str, accept: Callable[[float], bool], rule: str) -> list[float]:
    """A comma-separated flag value such as "0,0.03,0.06" -> its numbers, each passing `accept`
    (NaN fails every comparison); otherwise an InputError naming the flag and `rule`."""
    try:
        values = [float(part) for part in text.split(",")]
    except ValueError:
        raise InputError(f"{flag}: expected comma-separated numbers, got {text!r}") from None
    if not all(accept(v) for v in values):
        raise InputError(f"{flag}: each must be {rule}, got {text!r}")
    return values


def _distances(text: str, flag: str, zero: str) -> list[float]:
    return parse_settings(text, flag, lambda v: 0.0 <= v < float("inf"), f"a finite number >= 0 (0: {zero})")


def _check_outputs(out: PathLike, write_weights: PathLike | None, force: bool) -> None:
    """Refuse, before any work, an existing output (without force) or one file named twice."""
    check_output_file(out, force)
    if write_weights is not None:
        check_output_file(write_weights, force)
        if Path(write_weights).resolve() == Path(out).resolve():
            raise InputError(f"{out}: named by both --out and --write-weights")


def _command(name: str, flags: dict[str, object], device: str, precision: str, out: PathLike) -> str:
    """The command line a page shows, the one that writes it again: flags at their values, device and
    precision when not the defaults, --out last."""
    extra = {"--device": device} if device != "cpu" else {}
    extra |= {"--precision": precision} if precision != "auto" else {}
    flags = flags | extra | {"--out": out}
    return " ".join([f"rfdnet tune {name}", *(f"{flag} {value}" for flag, value in flags.items())])


def _write_weights(weights: PathLike, out: PathLike | None, inference: InferenceConfig, what: str) -> None:
    if out is not None:
        write_inference(weights, out, inference)
        print(f"wrote {out} ({what})")


def _progress(line: str) -> None:
    print(line, flush=True)


def tune_mesh_threshold(weights: PathLike, data: PathLike, split: str = "val", max_scenes: int = 20,
                        resolution: int = 64, thresholds: str = "0.4,0.5,0.6,0.7,0.8",
                        out: PathLike = "runs/tune-mesh-threshold.md", write_weights: PathLike | None = None,
                        force: bool = False, device: str = "cpu", precision: str = "auto") -> ThresholdChoice:
    """The mesh iso-level of the best reconstruction IoU at 32^3 on the first max_scenes rooms of
    `split`, for all classes and per class (rfdnet.eval.tuning.threshold_results), tried at each of
    `thresholds` (comma-separated, each in (0, 1)) with meshes at `resolution`^3. Writes the page
    to `out`; write_weights: the weights file again with both choices. -> the choice."""
    levels = parse_settings(thresholds, "--thresholds", lambda v: 0.0 < v < 1.0, "in (0, 1)")
    _check_outputs(out, write_weights, force)
    model = load_model(weights, device, precision)
    inference = at_resolution(model.inference, resolution)
    scene_ids = split_scenes(data, split, max_scenes)
    start = time.perf_counter()
    results = threshold_results(model.network, inference, data, scene_ids, levels, DEFAULT_SCORE_THRESHOLD,
                                model.decoder_dtype, _progress)
    choice = choose_thresholds(results)
    command = _command("mesh-threshold", {"--weights": weights, "--data": data, "--split": split,
                                          "--max-scenes": max_scenes, "--resolution": resolution,
                                          "--thresholds": thresholds}, device, precision, out)
    write_text(out, "\n".join(threshold_report(results, choice, command, split, resolution, len(scene_ids),
                                               time.perf_counter() - start, model.precision)) + "\n")
    print(f"chosen {choice.best}, per class {choice.per_class}; wrote {out}")
    _write_weights(weights, write_weights, dataclasses.replace(
        model.inference, mesh_threshold=choice.best, mesh_class_thresholds=tuple(choice.per_class)),
        f"mesh_threshold {choice.best}, mesh_class_thresholds {','.join(map(str, choice.per_class))}")
    return choice


def tune_score_distance(weights: PathLike, data: PathLike, split: str = "val", max_scenes: int = 60,
                        choose_scenes: int = 24, resolution: int = 64, scales: str = "0,0.06,0.03,0.02,0.01",
                        out: PathLike = "runs/tune-score-distance.md", write_weights: PathLike | None = None,
                        force: bool = False, device: str = "cpu", precision: str = "auto") -> float:
    """The mesh score distance (metres; 0: detection scores) of the best completion mAP on the first
    choose_scenes of the first max_scenes rooms of `split`, tried at each of `scales`
    (comma-separated, each >= 0) after one pass of the network. Writes the page to `out`;
    write_weights: the weights file again with the choice. -> the choice."""
    settings = _distances(scales, "--scales", "detection scores")
    _check_outputs(out, write_weights, force)
    model = load_model(weights, device, precision)
    scene_ids = split_scenes(data, split, max_scenes)
    start = time.perf_counter()
    rooms = score_distance_rooms(model.network, at_resolution(model.inference, resolution), data, scene_ids,
                                 model.decoder_dtype, _progress)
    results = {s: split_maps(rooms, choose_scenes, s) for s in settings}
    command = _command("score-distance", _choice_flags(weights, data, split, max_scenes, choose_scenes, resolution)
                       | {"--scales": scales}, device, precision, out)
    return _write_choice(model, command, "The mesh score distance", split, resolution, choose_scenes,
                         "each meshed detection's score multiplied by exp(-d / scale), d the mean distance from its "
                         "object's points to its mesh", results, ("scale (m)", "detection scores"),
                         "mesh_score_distance", time.perf_counter() - start, out, weights, write_weights)


def tune_floor_snap(weights: PathLike, data: PathLike, split: str = "val", max_scenes: int = 60,
                    choose_scenes: int = 24, resolution: int = 64, distances: str = "0,0.05,0.1,0.2",
                    out: PathLike = "runs/tune-floor-snap.md", write_weights: PathLike | None = None,
                    force: bool = False, device: str = "cpu", precision: str = "auto") -> float:
    """The floor snap distance (metres; 0: no snap) of the best completion mAP on the first
    choose_scenes of the first max_scenes rooms of `split`, tried at each of `distances`
    (comma-separated, each >= 0). Writes the page to `out`; write_weights: the weights file again
    with the choice. -> the choice."""
    settings = _distances(distances, "--distances", "no snap")
    _check_outputs(out, write_weights, force)
    model = load_model(weights, device, precision)
    scene_ids = split_scenes(data, split, max_scenes)
    start = time.perf_counter()
    rooms = floor_snap_rooms(model.network, at_resolution(model.inference, resolution), data, scene_ids, settings,
                             model.decoder_dtype, _progress)
    results = {t: split_maps(r, choose_scenes, 0.0) for t, r in rooms.items()}
    command = _command("floor-snap", _choice_flags(weights, data, split, max_scenes, choose_scenes, resolution)
                       | {"--distances": distances}, device, precision, out)
    return _write_choice(model, command, "The floor snap distance", split, resolution, choose_scenes,
                         "each placed box whose bottom ends within the distance of the scan's floor made to end on "
                         "it, its top kept", results, ("distance (m)", "no snap"), "floor_snap_distance",
                         time.perf_counter() - start, out, weights, write_weights)


def _choice_flags(weights: PathLike, data: PathLike, split: str, max_scenes: int, choose_scenes: int,
                  resolution: int) -> dict[str, object]:
    return {"--weights": weights, "--data": data, "--split": split, "--max-scenes": max_scenes,
            "--choose-scenes": choose_scenes, "--resolution": resolution}


def _write_choice(model: Predictor, command: str, title: str, split: str, resolution: int, choose_scenes: int,
                  what: str, results: dict, column: tuple[str, str], field: str, seconds: float, out: PathLike,
                  weights: PathLike, write_weights: PathLike | None) -> float:
    """score-distance's and floor-snap's page, choice and weights file; `field` the InferenceConfig
    field chosen (its export-weights flag the same name)."""
    best = choose_setting(results)
    export_flag = "--" + field.replace("_", "-")
    write_text(out, "\n".join(choice_report(title, command, split, resolution, choose_scenes, what, results, column,
                                            export_flag, seconds, model.precision)) + "\n")
    print(f"chosen {best:g}; wrote {out}")
    _write_weights(weights, write_weights, dataclasses.replace(model.inference, **{field: best}), f"{field} {best:g}")
    return best
