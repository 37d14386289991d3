"""`rfdnet evaluate` in both AP modes from one pass of the network over a split.

    python benchmarks/eval_model.py --weights W --data DIR [--split test] [--resolution 128] [--precision auto]
        [--mise-start 32] --out-prefix PREFIX

Writes PREFIX.voc07.json and PREFIX.area.json, the documents `rfdnet evaluate --ap-mode voc07|area`
writes, plus the seconds the network took (meshes included, scoring not). --mise-start replaces the
weights' first MISE grid (ShapeConfig.mesh_resolution0); --resolution then counts from it, so
`--mise-start 64 --resolution 64` evaluates every point of a 64^3 grid.
"""

from __future__ import annotations

import json
import time

from rfdnet.api import load_model, upsampling_steps
from rfdnet.errors import ArgumentParser, run_script
from rfdnet.model.precision import PRECISIONS
from rfdnet.eval.ap import AP_MODES
from rfdnet.evaluate import assemble_metrics, format_metrics, run_fields, score_split
from rfdnet.fileio import write_text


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
    network = model.network
    if args.mise_start is not None:
        network.config.shape.mesh_resolution0 = args.mise_start
    steps = upsampling_steps(network.config, args.resolution)
    start = time.perf_counter()
    scores = score_split(network, args.data, args.split, steps, args.max_scenes, model.decoder_dtype)
    seconds = sum(s.seconds for s in scores)
    print(f"evaluated in {time.perf_counter() - start:.0f} s")
    for mode in AP_MODES:
        metrics = assemble_metrics(scores, mode)
        metrics.update(run_fields(model, args.split, args.weights, steps), network_seconds=seconds)
        write_text(f"{args.out_prefix}.{mode}.json", json.dumps(metrics, indent=2) + "\n")
        print(format_metrics(metrics))
    print(f"{metrics['counts']['scenes']} scenes, network and meshes {seconds:.0f} s; wrote {args.out_prefix}.*.json")


if __name__ == "__main__":
    run_script(main)
