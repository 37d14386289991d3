"""Which error keeps a mesh from its ground truth: the box it is placed by, or the shape?

    python benchmarks/box_or_shape.py --weights W [--weights W2 ...] --data DIR [--split val]
        [--max-scenes 12] [--resolution 64] [--out docs/results/box_or_shape.md]

For every ground-truth object with a same-class detection (score above 0.5, box IoU >= 0.25; the
highest-scoring one), the scene-frame mesh IoU of completion AP (4.7 cm voxels) of three meshes
against the ground-truth mesh:
- predicted: the predicted canonical mesh placed by the predicted box (what completion AP scores);
- with the GT box: the predicted canonical mesh placed by the ground-truth box (shape error only);
- the GT shape: the ground-truth canonical mesh placed by the predicted box (box error only).
Completion AP@0.5 counts a mesh when its IoU reaches 0.5, so the share of objects at 0.5 in each
column says how much the boxes and how much the shapes hold back.
"""

from __future__ import annotations

import time

import numpy as np

from rfdnet.api import load_model
from rfdnet.classes import CLASS_NAMES
from rfdnet.data.scene import load_scene, load_shape_mesh, read_split, scene_path
from rfdnet.errors import run_script
from rfdnet.eval.completion import mesh_iou
from rfdnet.evaluate import as_prediction, best_detections, canonical_mesh, ground_truth
from rfdnet.fileio import write_text
from rfdnet.model.rfdnet import place_mesh
from split_args import split_parser

MIN_BOX_IOU = 0.25


def measure(weights: str, data: str, scene_ids: list[str], resolution: int) -> np.ndarray:
    """-> rows (class id, box IoU, predicted, with the GT box, the GT shape) over matched objects."""
    model = load_model(weights)
    rows = []
    for scene_id in scene_ids:
        scene = load_scene(scene_path(data, scene_id))
        truth = ground_truth(data, scene)
        objects = [o for o in model.predict(scene.points, resolution=resolution) if o.mesh is not None]
        pred = as_prediction(objects)
        for g, best, box_iou in best_detections(pred, truth, MIN_BOX_IOU):
            box, mesh = pred["boxes"][best], pred["meshes"][best]
            gt_mesh = truth["meshes"][g]
            rows.append((truth["classes"][g], box_iou, mesh_iou(mesh, gt_mesh),
                         mesh_iou(place_mesh(canonical_mesh(mesh, box), truth["boxes"][g]), gt_mesh),
                         mesh_iou(place_mesh(load_shape_mesh(data, truth["shape_ids"][g]), box), gt_mesh)))
    return np.array(rows, dtype=np.float64).reshape(-1, 5)


def table(rows: np.ndarray) -> list[str]:
    lines = ["| class | objects | box IoU | mesh IoU: predicted | with the GT box | the GT shape | "
             "at >= 0.5: predicted | with the GT box | the GT shape |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    groups = [(CLASS_NAMES[c], rows[rows[:, 0] == c]) for c in range(len(CLASS_NAMES))] + [("all", rows)]
    for name, r in groups:
        if len(r) == 0:
            continue
        mean, share = r[:, 1:].mean(0), (r[:, 2:] >= 0.5).mean(0)
        label = f"**{name}**" if name == "all" else name
        lines.append(f"| {label} | {len(r)} | {mean[0]:.2f} | {mean[1]:.3f} | {mean[2]:.3f} | {mean[3]:.3f} | "
                     f"{share[0]:.2f} | {share[1]:.2f} | {share[2]:.2f} |")
    return lines


def main() -> None:
    parser = split_parser(__doc__.splitlines()[0], max_scenes=12, out="docs/results/box_or_shape.md")
    parser.add_argument("--resolution", type=int, default=64)
    args = parser.parse_args()
    scene_ids = read_split(args.data, args.split)[:args.max_scenes]
    lines = ["# Box or shape: what keeps a mesh from its ground truth", "",
             f"`python benchmarks/box_or_shape.py {' '.join('--weights ' + w for w in args.weights)} --data {args.data} "
             f"--split {args.split} --max-scenes {args.max_scenes} --resolution {args.resolution}`", "",
             f"The first {len(scene_ids)} rooms of the {args.split} split; detections scoring above 0.5, meshes at "
             f"{args.resolution}³; each ground-truth object with a same-class detection at box IoU >= {MIN_BOX_IOU} "
             "takes the highest-scoring one. Mesh IoU: the scene-frame IoU of completion AP (4.7 cm voxels) against "
             "the ground-truth mesh of the predicted mesh, of the predicted canonical mesh placed by the ground-truth "
             "box (shape error alone), and of the ground-truth canonical mesh placed by the predicted box (box error "
             "alone). Completion AP@0.5 counts a mesh at IoU 0.5.", ""]
    for weights in args.weights:
        start = time.perf_counter()
        rows = measure(weights, args.data, scene_ids, args.resolution)
        lines += [f"## `{weights}`", "", *table(rows), "", f"({time.perf_counter() - start:.0f} s)", ""]
        print("\n".join(table(rows)), flush=True)
    write_text(args.out, "\n".join(lines))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    run_script(main)
