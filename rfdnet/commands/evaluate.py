"""`rfdnet evaluate`: the paper's three tables for a weights file on a split of a dataset root.

The protocol (which detections, which meshes, how they are matched) is rfdnet.eval.protocol's;
this driver loads the weights, runs it, writes the metrics document and prints its table.
"""

from __future__ import annotations

import json
import os
import time

from rfdnet.api import load_model
from rfdnet.errors import InputError
from rfdnet.eval.ap import AP_MODES
from rfdnet.eval.protocol import PROTOCOLS, assemble_metrics, run_fields, score_split
from rfdnet.eval.report import format_metrics
from rfdnet.fileio import check_output_file, write_text
from rfdnet.pipeline import at_resolution, check_method, with_method


def evaluate_model(
    data_root: str | os.PathLike,
    split: str,
    weights: str | os.PathLike | None = None,
    out: str | os.PathLike | None = None,
    resolution: int | None = None,
    ap_mode: str = "voc07",
    max_scenes: int | None = None,
    device: str = "cpu",
    force: bool = False,
    precision: str = "auto",
    protocol: str = "paper",
    method: str = "weights",
) -> dict:
    """Evaluate weights file `weights` (default: the shipped weights) on `split` of `data_root`;
    write JSON to `out` (if given) atomically, print the table; -> the metrics document.

    precision: the occupancy decoder's (`rfdnet.model.precision`); the document records the one used.
    protocol: "paper" (completion voxels of 4.7 cm) or "reference" (the z-extent / 46 of the points
    fed to the network, as the reference code's ISCNet.generate): only the voxel size differs.
    method: "weights" (every test-time step the weights file turns on) or "paper" (the paper's
    steps only, rfdnet.pipeline.with_method): the shipped weights scored both ways.
    """
    start = time.perf_counter()
    if ap_mode not in AP_MODES:
        raise InputError(f"unknown ap mode {ap_mode!r}; use one of {', '.join(AP_MODES)}")
    if protocol not in PROTOCOLS:
        raise InputError(f"unknown protocol {protocol!r}; use one of {', '.join(PROTOCOLS)}")
    check_method(method)
    if out is not None:
        check_output_file(out, force)
    model = load_model(weights, device, precision)
    inference = with_method(at_resolution(model.inference, resolution), method)
    scores = score_split(model.network, inference, data_root, split, max_scenes, model.decoder_dtype, protocol)
    metrics = assemble_metrics(scores, ap_mode, protocol)
    metrics.update(run_fields(inference, split, weights, model.precision))
    metrics["method"] = method
    if out is not None:
        write_text(out, json.dumps(metrics, indent=2) + "\n")
    print(format_metrics(metrics))
    where = f"; wrote {out}" if out is not None else ""
    print(f"{metrics['counts']['scenes']} scenes of {split} in {time.perf_counter() - start:.1f} s{where}")
    return metrics
