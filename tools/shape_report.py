"""docs/results/shape.md: the paper's tables for our models, from `eval_model.py` outputs.

    python tools/shape_report.py [--without-joint PREFIX_A] --with-joint PREFIX_B \
        --made-with "python tools/eval_model.py ..." [--picture docs/images/shape_scenes.png] \
        [--report docs/results/shape.md]

PREFIX_A / PREFIX_B are the --out-prefix of tools/eval_model.py runs (PREFIX.voc07.json and
PREFIX.area.json): the model after detection + completion ("w/o joint") and after the joint stage.
Without PREFIX_A, `--without-joint-detection JSON` (the line tools/eval_detection.py prints for
the frozen detector the completion stage used) gives the w/o-joint detection row alone. The page
opens with the --made-with commands and this script's own command line; the weights, data and split
it names are read from the first --made-with line.
"""

from __future__ import annotations

import json
import shlex
import sys
from pathlib import Path

from rfdnet.classes import CLASS_NAMES
from rfdnet.errors import ArgumentParser, run_script
from rfdnet.fileio import write_text

TARGETS = {"completion mAP@0.5 (VOC07)": 0.45, "reconstruction IoU at 32³": 0.65}


def load(prefix: str) -> dict[str, dict]:
    return {mode: json.loads(Path(f"{prefix}.{mode}.json").read_text()) for mode in ("voc07", "area")}


def _flag(command: str, flag: str, default: str) -> str:
    """The value of `flag` in a command line, or `default` when it is not there."""
    words = shlex.split(command)
    return words[words.index(flag) + 1] if flag in words[:-1] else default


def main() -> None:
    parser = ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--without-joint", default=None)
    parser.add_argument("--without-joint-detection", default=None)
    parser.add_argument("--with-joint", required=True)
    parser.add_argument("--made-with", required=True, help="the commands, one per line")
    parser.add_argument("--picture", default=None)
    parser.add_argument("--note", action="append", default=[], help="a line for the report's notes")
    parser.add_argument("--report", default="docs/results/shape.md")
    args = parser.parse_args()
    models = {"w/ joint": load(args.with_joint)}
    if args.without_joint:
        models = {"w/o joint": load(args.without_joint)} | models
    first = models["w/ joint"]["voc07"]
    made_with = args.made_with.splitlines()
    own = " ".join(["python tools/shape_report.py", *map(shlex.quote, sys.argv[1:])])
    weights = _flag(made_with[0], "--weights", "the weights")
    data, split = _flag(made_with[0], "--data", "the dataset"), _flag(made_with[0], "--split", "test")
    if args.without_joint:
        models_text = ("\"w/o joint\" is detection pretraining then the completion stage (detector frozen); "
                       "\"w/ joint\" adds the end-to-end stage (paper Eq. 3).")
    else:
        models_text = ("\"w/ joint\" is the weights named above: their stages include the end-to-end stage (paper "
                       "Eq. 3); the test-time settings are the ones stored in them.")
    lines = [
        f"# Semantic instance reconstruction: `{weights}` on the {split} split",
        "",
        "```",
        *made_with,
        own,
        "```",
        "",
        f"`{weights}` on the {split} split of {data}, {first['counts']['scenes']} scenes, "
        f"{first['counts']['gt_objects']} ground-truth objects; meshes at {first['resolution']}³.",
        "",
        f"{models_text} Decoder {'float32' if first['precision'] == 'fp32' else first['precision']}. VOC07 is the "
        "11-point AP of RfD-Net's tables; area AP is VoteNet's and mmdetection3d's.",
        "",
        "## Detection and completion (paper Tables 1-2)",
        "",
        "| model | AP | detection mAP@0.25 | detection mAP@0.5 | completion mAP@0.25 | completion mAP@0.5 |",
        "|---|---|---:|---:|---:|---:|",
    ]
    if args.without_joint_detection:
        det = json.loads(Path(args.without_joint_detection).read_text())
        for mode in ("voc07", "area"):
            lines.append(f"| w/o joint (its detector) | {mode} | {det[mode]['0.25']:.3f} | {det[mode]['0.5']:.3f} | "
                         "not run | not run |")
    for name, modes in models.items():
        for mode, m in modes.items():
            lines.append(f"| {name} | {mode} | {m['detection']['mAP@0.25']:.3f} | {m['detection']['mAP@0.5']:.3f} | "
                         f"{m['completion']['mAP@0.25']:.3f} | {m['completion']['mAP@0.5']:.3f} |")
    lines += ["", "Per class, w/ joint, VOC07:", "",
              "| class | detection AP@0.25 | AP@0.5 | completion AP@0.25 | AP@0.5 |", "|---|---:|---:|---:|---:|"]
    for cls in CLASS_NAMES:
        d, c = first["detection"]["per_class"].get(cls), first["completion"]["per_class"].get(cls)
        if d is not None:
            lines.append(f"| {cls} | {d['AP@0.25']:.3f} | {d['AP@0.5']:.3f} | {c['AP@0.25']:.3f} | {c['AP@0.5']:.3f} |")
    lines += [
        "",
        "## Object reconstruction (paper Table 3)",
        "",
        "Each ground-truth object with a same-class detection at box IoU >= 0.5 takes the highest-scoring one; "
        "its mesh is compared with the ground-truth shape in the canonical frames of their boxes. "
        f"{first['rules']['fscore']}.",
        "",
        "| model | objects matched | IoU 16³ | IoU 32³ | IoU 64³ | occupancy IoU | Chamfer-L1 (/diag) | F-score 1% | "
        "F-score 2% |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for name, modes in models.items():
        r, c = modes["voc07"]["reconstruction"], modes["voc07"]["counts"]
        lines.append(f"| {name} | {c['reconstructed_objects']} / {c['gt_objects']} | {r['iou_16']:.3f} | {r['iou_32']:.3f} | "
                     f"{r['iou_64']:.3f} | {r['occupancy_iou']:.3f} | {r['chamfer_l1']:.4f} | {r['fscore@0.01']:.3f} | "
                     f"{r['fscore@0.02']:.3f} |")
    per_class = {name: modes["voc07"].get("reconstruction_per_class") for name, modes in models.items()}
    if all(per_class.values()):
        lines += ["", "IoU at 32³ per class (objects matched):", "",
                  "| class | " + " | ".join(per_class) + " |", "|---|" + "---:|" * len(per_class)]
        for cls in CLASS_NAMES:
            cells = [f"{v[cls]['iou_32']:.3f} ({v[cls]['objects']})" if cls in v else "—" for v in per_class.values()]
            lines.append(f"| {cls} | " + " | ".join(cells) + " |")
    lines += ["", "## Targets of the shape issue (held-out test split)", ""]
    values = {"completion mAP@0.5 (VOC07)": first["completion"]["mAP@0.5"],
              "reconstruction IoU at 32³": first["reconstruction"]["iou_32"]}
    for key, target in TARGETS.items():
        verdict = "met" if values[key] >= target else "not met"
        lines.append(f"- {key}: {values[key]:.3f} against >= {target}: **{verdict}** (w/ joint).")
    if args.picture:
        rel = Path(args.picture).relative_to("docs") if args.picture.startswith("docs/") else Path(args.picture)
        lines += ["", "## Predicted against ground-truth meshes", "",
                  "Left: ground-truth shapes placed by their boxes; right: the w/ joint model's meshes (detection score "
                  "> 0.5) as the pipeline places them with the weights' test-time settings (`tools/shape_gallery.py`).",
                  "",
                  f"![predicted and ground-truth meshes](../{rel})"]
    if args.note:
        lines += ["", "## Notes", ""] + [f"- {note}" for note in args.note]
    write_text(args.report, "\n".join(lines) + "\n")
    print(f"wrote {args.report}")


if __name__ == "__main__":
    run_script(main)
