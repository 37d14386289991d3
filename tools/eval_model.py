"""`rfdnet evaluate` in both AP modes from one pass of the network over a split.

    python tools/eval_model.py --weights W --data DIR [--split test] [--resolution 128] [--precision auto]
        [--mise-start 32] --out-prefix PREFIX

Writes PREFIX.voc07.json and PREFIX.area.json, the documents `rfdnet evaluate --ap-mode voc07|area`
writes, plus the seconds the network took (meshes included, scoring not). --mise-start replaces the
weights' first MISE grid (InferenceConfig.mesh_resolution0) and extracts by MISE; --resolution then
counts from it, so `--mise-start 64 --resolution 64` evaluates every point of a 64^3 grid.
"""

from __future__ import annotations

import dataclasses
import json
import time

from rfdnet.api import load_model
from rfdnet.errors import ArgumentParser, run_script
from rfdnet.eval.ap import AP_MODES
from rfdnet.eval.protocol import assemble_metrics, run_fields, score_split
from rfdnet.eval.report import format_metrics
from rfdnet.fileio import write_text
from rfdnet.model.precision import PRECISIONS
from rfdnet.pipeline import at_resolution


def main() -> None:
    parser = ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--weights", required=True)
    parser.add_argument("--data", required=True)
    parser.add_argument("--split", default="test")
    parser.add_argument("--resolution", type=int, default=None)
    parser.add_argument("--max-scenes", type=int, default=None)
    parser.add_argument("--precision", choices=PRECISIONS, default="auto")
    parser.add_argument("--mise-start", type=int, choices=(16, 32, 64, 128), default=None)
    parser.add_argument("--out-prefix", required=True)
    args = parser.parse_args()
    model = load_model(args.weights, precision=args.precision)
    inference = model.inference
    if args.mise_start is not None:
        inference = dataclasses.replace(inference, mesh_resolution0=args.mise_start, mesh_extraction="mise")
    inference = at_resolution(inference, args.resolution)
    start = time.perf_counter()
    scores = score_split(model.network, inference, args.data, args.split, args.max_scenes, model.decoder_dtype)
    seconds = sum(s.seconds for s in scores)
    print(f"evaluated in {time.perf_counter() - start:.0f} s")
    for mode in AP_MODES:
        metrics = assemble_metrics(scores, mode)
        metrics.update(run_fields(inference, args.split, args.weights, model.precision), network_seconds=seconds)
        write_text(f"{args.out_prefix}.{mode}.json", json.dumps(metrics, indent=2) + "\n")
        print(format_metrics(metrics))
    print(f"{metrics['counts']['scenes']} scenes, network and meshes {seconds:.0f} s; wrote {args.out_prefix}.*.json")


if __name__ == "__main__":
    run_script(main)
