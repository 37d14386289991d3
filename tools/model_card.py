"""The model card of a shipped weights file, from its training runs and `rfdnet evaluate` outputs.

    python tools/model_card.py --weights rfdnet/weights/rfdnet-synth.safetensors \
        --run detection=RUN_DIR:EPOCH --run completion=RUN_DIR:EPOCH --run joint=RUN_DIR:EPOCH \
        --metrics voc07.json --metrics area.json --data-command "..." --command "..." [--command ...] \
        --out rfdnet/weights/rfdnet-synth.md

Every number comes from a file: training time is the sum of the `seconds` of the epochs a run
contributed (its metrics.jsonl, up to the epoch the next stage or the export took), scores are the
evaluate JSONs as written.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from rfdnet.errors import ArgumentParser, run_script
from rfdnet.eval.report import markdown_table
from rfdnet.fileio import write_text
from rfdnet.train.metrics_log import read_records
from rfdnet.weights import read_metadata


def run_seconds(run_dir: Path, epoch: int) -> tuple[float, int]:
    """Training seconds of epochs 1..epoch of a run, and the optimizer steps they took."""
    records = [r for r in read_records(run_dir / "metrics.jsonl") if r["epoch"] <= epoch]
    return sum(r["seconds"] for r in records), max((r["step"] for r in records), default=0)


def main() -> None:
    parser = ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--weights", required=True)
    parser.add_argument("--run", action="append", default=[], help="STAGE=RUN_DIR:EPOCH, in training order")
    parser.add_argument("--metrics", action="append", default=[], help="rfdnet evaluate JSON (one per AP mode)")
    parser.add_argument("--data-command", required=True, help="the command that made the training data")
    parser.add_argument("--command", action="append", default=[], help="a training / export command, in order")
    parser.add_argument("--note", action="append", default=[], help="a line for the card's notes")
    parser.add_argument("--out", required=True)
    args = parser.parse_args()

    weights = Path(args.weights)
    meta = read_metadata(weights)
    digest = hashlib.sha256(weights.read_bytes()).hexdigest()
    lines = [
        f"# Model card: {weights.name}",
        "",
        "RfD-Net (Nie et al., CVPR 2021) as built by rfdnet, trained on this project's synthetic benchmark: "
        "rooms of procedural and CAD (BlendSwap) furniture scanned by a virtual depth sensor. It has seen no real scan.",
        "",
        f"- File: `{weights.name}`, {weights.stat().st_size / 2**20:.1f} MiB, sha256 `{digest[:16]}…`, "
        "safetensors (no pickle), config and class mean sizes in its metadata.",
        f"- Stages in the file: {', '.join(meta.get('stages', []))}.",
        "- Load: `from rfdnet import load_model; model = load_model()` or `rfdnet infer SCAN --out DIR`.",
        "",
        "## Training",
        "",
        f"Data: `{args.data_command}`.",
        "",
        "| stage | run | epochs used | optimizer steps | training time (wall, this machine) |",
        "|---|---|---:|---:|---:|",
    ]
    total = 0.0
    for spec in args.run:
        stage, rest = spec.split("=", 1)
        run_dir, epoch = rest.rsplit(":", 1)
        seconds, steps = run_seconds(Path(run_dir), int(epoch))
        total += seconds
        lines.append(f"| {stage} | `{run_dir}` | {epoch} | {steps} | {seconds / 60:.1f} min |")
    lines += ["", f"Total training time: {total / 3600:.2f} h on 2 CPU cores (no GPU).", "", "Commands, in order:", ""]
    lines += ["```"] + args.command + ["```", "", "## Scores on the held-out test split", ""]
    for path in args.metrics:
        metrics = json.loads(Path(path).read_text())
        lines += [f"`rfdnet evaluate` → `{Path(path).name}` (split {metrics['split']}):", "",
                  *markdown_table(metrics), ""]
    if args.note:
        lines += ["## Notes", ""] + [f"- {note}" for note in args.note] + [""]
    write_text(args.out, "\n".join(lines))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    run_script(main)
