"""The metrics document of `rfdnet evaluate` as tables: one set of rows, a terminal and a Markdown view."""

from __future__ import annotations

from rfdnet.classes import CLASS_NAMES
from rfdnet.eval.ap import IOU_THRESHOLDS
from rfdnet.eval.reconstruction import FSCORE_RULE, RECONSTRUCTION_KEYS

TABLE3_KEYS = RECONSTRUCTION_KEYS[:5] + ("occupancy_iou",)


def map_section(result: dict[float, dict]) -> dict:
    """{threshold: {"mAP", "AP", "AR"}} -> {"mAP@0.25", "mAP@0.5", "per_class": {name: {"AP@0.25", ...}}}."""
    section = {f"mAP@{t:g}": float(result[t]["mAP"]) for t in IOU_THRESHOLDS}
    names = [n for n in CLASS_NAMES if n in result[IOU_THRESHOLDS[0]]["AP"]]
    section["per_class"] = {
        name: {f"{kind}@{t:g}": float(result[t][kind][name]) for kind in ("AP", "AR") for t in IOU_THRESHOLDS}
        for name in names
    }
    return section


def ap_rows(metrics: dict) -> list[tuple[str, float, float, float, float]]:
    """(name, detection AP@0.25, AP@0.5, completion AP@0.25, AP@0.5) of each class with ground truth,
    then ("mAP", ...): the rows both views print."""
    det, comp = metrics["detection"], metrics["completion"]
    rows = []
    for name in CLASS_NAMES:
        if name in det["per_class"]:
            d, c = det["per_class"][name], comp["per_class"].get(name, {})
            rows.append((name, d["AP@0.25"], d["AP@0.5"], c.get("AP@0.25", 0.0), c.get("AP@0.5", 0.0)))
    rows.append(("mAP", det["mAP@0.25"], det["mAP@0.5"], comp["mAP@0.25"], comp["mAP@0.5"]))
    return rows


def _value(value: float | None, digits: int) -> str:
    return "n/a" if value is None else f"{value:.{digits}f}"


def format_metrics(metrics: dict) -> str:
    """The terminal table: per-class AP of detection and completion, then mAP and Table-3 values."""
    lines = [f"AP ({metrics['ap_mode']})   detection @0.25  @0.5   completion @0.25  @0.5"]
    lines += [f"{name:<12} {d25:>15.4f} {d5:>6.4f} {c25:>16.4f} {c5:>6.4f}" for name, d25, d5, c25, c5 in ap_rows(metrics)]
    rec, counts = metrics["reconstruction"], metrics["counts"]
    values = "  ".join(f"{k} {_value(rec[k], 4)}" for k in TABLE3_KEYS)
    lines.append(f"reconstruction ({counts['reconstructed_objects']} of {counts['gt_objects']} GT objects "
                 f"matched at box IoU >= 0.5): {values}")
    per_class = metrics.get("reconstruction_per_class", {})
    if per_class:
        lines.append("  iou_32 per class: " + ", ".join(
            f"{name} {v['iou_32']:.3f} ({v['objects']})" for name, v in per_class.items()))
    lines.append(f"  {FSCORE_RULE}")
    return "\n".join(lines)


def markdown_table(metrics: dict) -> list[str]:
    """The same rows as Markdown lines (model cards, result pages), the AP flavour named first."""
    flavour = " (11-point, as RfD-Net's tables)" if metrics["ap_mode"] == "voc07" else " (area under the PR curve)"
    lines = [f"AP flavour: **{metrics['ap_mode']}**{flavour}", "",
             "| class | detection AP@0.25 | AP@0.5 | completion AP@0.25 | AP@0.5 |", "|---|---:|---:|---:|---:|"]
    for name, d25, d5, c25, c5 in ap_rows(metrics):
        cells = [f"{v:.3f}" for v in (d25, d5, c25, c5)]
        if name == "mAP":
            name, cells = "**mAP**", [f"**{c}**" for c in cells]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    rec, counts = metrics["reconstruction"], metrics["counts"]
    values = ", ".join(f"{k} {_value(rec[k], 3)}" for k in ("iou_16", "iou_32", "iou_64", "chamfer_l1", "fscore"))
    lines += ["", f"Reconstruction ({counts['reconstructed_objects']} of {counts['gt_objects']} ground-truth objects "
              f"matched by a same-class detection at box IoU >= 0.5, {counts['scenes']} scenes, meshes at "
              f"{metrics['resolution']}³): {values}. {metrics['rules']['fscore']}."]
    if "precision" in metrics:
        lines += ["", f"Occupancy decoder arithmetic: {metrics['precision']} (`--precision`)."]
    return lines
