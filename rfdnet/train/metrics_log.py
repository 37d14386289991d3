"""The run's metrics: `RUN/metrics.jsonl`, one JSON object per epoch, and `RUN/curves.png`.

A record holds `epoch` (1-based), `step` (optimizer steps so far), `lr`, `seconds` (the epoch's
wall time, validation included), `train` (mean loss terms, `total` among them) and, on validation
epochs, `val`: `{"voc07": {"mAP@0.25": .., "mAP@0.5": .., "AP@0.25": {class: AP}, "AP@0.5": ..},
"area": {...}}`.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (after choosing the headless backend)

from rfdnet.errors import InputError  # noqa: E402
from rfdnet.fileio import atomic_path, write_text  # noqa: E402


def append_record(path: str | os.PathLike, record: dict) -> None:
    """Append one epoch's record as a JSON line."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a") as f:
        f.write(json.dumps(record, sort_keys=True) + "\n")


def read_records(path: str | os.PathLike) -> list[dict]:
    """All records of a metrics file, in order; a missing file has none."""
    path = Path(path)
    if not path.is_file():
        return []
    records = []
    for number, line in enumerate(path.read_text().splitlines(), start=1):
        if not line.strip():
            continue
        try:
            records.append(json.loads(line))
        except json.JSONDecodeError:
            raise InputError(f"{path}:{number}: not a JSON line") from None
    return records


def truncate_records(path: str | os.PathLike, last_epoch: int) -> None:
    """Drop records past `last_epoch`: what a run logged after its last checkpoint is redone on resume."""
    path = Path(path)
    if not path.is_file():
        return
    kept = [r for r in read_records(path) if r["epoch"] <= last_epoch]
    write_text(path, "".join(json.dumps(r, sort_keys=True) + "\n" for r in kept))


def plot_curves(records: list[dict], path: str | os.PathLike) -> None:
    """PNG of the training loss terms and lr (left) and val mAP (right) against the epoch."""
    fig, (ax_loss, ax_map) = plt.subplots(1, 2, figsize=(11, 4.2))
    epochs = [r["epoch"] for r in records]
    terms = sorted({k for r in records for k in r["train"]}, key=lambda k: (k != "total", k))
    for term in terms:
        points = [(r["epoch"], r["train"][term]) for r in records if term in r["train"]]
        xs, ys = zip(*points)
        ax_loss.plot(xs, ys, label=term, linewidth=2.0 if term == "total" else 1.0)
    ax_loss.set_xlabel("epoch")
    ax_loss.set_ylabel("train loss")
    if records and all(r["train"].get("total", 1.0) > 0 for r in records):
        ax_loss.set_yscale("log")
    ax_loss.legend(fontsize=7, ncol=2)
    ax_lr = ax_loss.twinx()
    ax_lr.plot(epochs, [r["lr"] for r in records], color="black", linestyle=":", label="lr")
    ax_lr.set_yscale("log")
    ax_lr.set_ylabel("lr (dotted)")

    val = [r for r in records if "val" in r]
    for mode, style in (("voc07", "-"), ("area", "--")):
        for key in ("mAP@0.25", "mAP@0.5"):
            points = [(r["epoch"], r["val"][mode][key]) for r in val if mode in r["val"]]
            if points:
                xs, ys = zip(*points)
                ax_map.plot(xs, ys, style, marker="o", markersize=3, label=f"{key} ({mode})")
    ax_map.set_xlabel("epoch")
    ax_map.set_ylabel("val mAP")
    ax_map.set_ylim(0.0, 1.0)
    if val:
        ax_map.legend(fontsize=8)
    for ax in (ax_loss, ax_map):
        ax.grid(alpha=0.3)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=100)
    plt.close(fig)
