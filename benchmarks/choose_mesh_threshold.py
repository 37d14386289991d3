"""The mesh threshold on a validation split: reconstruction IoU at 32³ per threshold and class.

    python benchmarks/choose_mesh_threshold.py --weights W --data DIR [--split val] [--max-scenes 20]
        [--resolution 64] [--thresholds 0.4,0.5,0.6,0.7,0.8] [--out docs/results/mesh_threshold.md]

The occupancy decoder is trained on balanced queries (half inside, half outside, paper Appendix
A.3), while a table or a chair fills a tenth of its box: where the decoder is unsure, the 0.5
level of such a field lies outside the object, so thin furniture comes out thick. Occupancy
Networks choose the iso-level on validation data; this does the same, on the split's scenes with
the weights' detector and shape branch, and picks the threshold of the best mean IoU at 32³ over
the matched objects (the reconstruction rule of `rfdnet evaluate`), and per class the threshold of
that class's best mean (ShapeConfig.mesh_class_thresholds). The meshes are those of
`predict` (detections scoring above 0.5), which is where the matched ones come from; completion
mAP, which meshes every detection down to a score of 0.05, is left to `rfdnet evaluate`. For the
same objects it also shows the share whose scene-frame mesh reaches the IoU 0.5 (4.7 cm voxels) of a
completion AP@0.5 true positive, since a level good at 32³ in the box need not be good there.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import trimesh

from rfdnet.api import Predictor, load_model
from rfdnet.classes import CLASS_NAMES
from rfdnet.data.scene import Scene, load_scene, load_shape_mesh, read_split, scene_path
from rfdnet.errors import run_script
from rfdnet.eval.completion import mesh_iou
from rfdnet.eval.reconstruction import voxel_iou
from rfdnet.evaluate import as_prediction, ground_truth, matched_reconstructions
from rfdnet.fileio import write_text
from split_args import split_parser


def score_threshold(model: Predictor, scenes: list[Scene], truths: list[dict], gt_meshes: dict[str, trimesh.Trimesh],
                    resolution: int, threshold: float) -> dict:
    """Meshes of the scenes at one mesh threshold -> {"iou_32", "per_class", "objects", "matched"}.

    truths: ground_truth() of each scene; gt_meshes: the canonical GT mesh of each shape id.
    """
    # One level for every class, whatever levels the weights carry.
    model.network.config.shape = dataclasses.replace(model.network.config.shape, mesh_threshold=threshold,
                                                     mesh_class_thresholds=())
    ious, scene_ious = [], []
    for scene, truth in zip(scenes, truths):
        pred = as_prediction([o for o in model.predict(scene.points, resolution=resolution) if o.mesh is not None])
        for g, best, canonical in matched_reconstructions(pred, truth):
            class_id = int(truth["classes"][g])
            ious.append((class_id, voxel_iou(canonical, gt_meshes[truth["shape_ids"][g]], 32)))
            # The same object in the scene frame, as completion AP scores it (4.7 cm voxels, IoU >= 0.5).
            scene_ious.append((class_id, mesh_iou(pred["meshes"][best], truth["meshes"][g])))
    present = sorted({k for k, _ in ious})
    per_class = {CLASS_NAMES[c]: float(np.mean([v for k, v in ious if k == c])) for c in present}
    scene_share = {CLASS_NAMES[c]: float(np.mean([v >= 0.5 for k, v in scene_ious if k == c])) for c in present}
    objects = {CLASS_NAMES[c]: sum(k == c for k, _ in ious) for c in present}
    return {"iou_32": float(np.mean([v for _, v in ious])), "per_class": per_class, "objects": objects,
            "matched": len(ious), "scene_share": float(np.mean([v >= 0.5 for _, v in scene_ious])),
            "scene_share_per_class": scene_share}


def main() -> None:
    parser = split_parser(__doc__.splitlines()[0], max_scenes=20, out="docs/results/mesh_threshold.md",
                          many_weights=False)
    parser.add_argument("--resolution", type=int, default=64)
    parser.add_argument("--thresholds", default="0.4,0.5,0.6,0.7,0.8")
    args = parser.parse_args()
    thresholds = [float(t) for t in args.thresholds.split(",")]
    model = load_model(args.weights)
    scene_ids = read_split(args.data, args.split)[:args.max_scenes]
    start = time.perf_counter()
    # The scenes and their ground truth, read once for all thresholds.
    scenes = [load_scene(scene_path(args.data, scene_id)) for scene_id in scene_ids]
    truths = [ground_truth(args.data, scene) for scene in scenes]
    gt_meshes = {sid: load_shape_mesh(args.data, sid) for scene in scenes for sid in scene.shape_ids}
    results = {}
    for threshold in thresholds:
        results[threshold] = score_threshold(model, scenes, truths, gt_meshes, args.resolution, threshold)
        print(threshold, results[threshold], flush=True)
    best = max(thresholds, key=lambda t: results[t]["iou_32"])
    classes = sorted({name for r in results.values() for name in r["per_class"]}, key=CLASS_NAMES.index)
    # Per class, the best level where the class was matched; classes never matched take the global one.
    per_class = [max(thresholds, key=lambda t: results[t]["per_class"][name]) if name in classes else best
                 for name in CLASS_NAMES]
    counts = {name: results[best]["objects"][name] for name in classes}
    with_levels = float(np.sum([results[t]["per_class"][n] * counts[n] for n, t in zip(CLASS_NAMES, per_class)
                                if n in counts]) / sum(counts.values()))
    lines = [
        "# The mesh threshold, chosen on validation",
        "",
        f"`python benchmarks/choose_mesh_threshold.py --weights {args.weights} --data {args.data} --split {args.split} "
        f"--max-scenes {args.max_scenes} --resolution {args.resolution} --thresholds {args.thresholds}` "
        f"({time.perf_counter() - start:.0f} s, decoder {model.precision}).",
        "",
        f"The first {len(scene_ids)} scenes of the {args.split} split, meshes at {args.resolution}³ of the "
        "detections scoring above 0.5 (`predict`). IoU at 32³: mean over the ground-truth objects matched by a "
        "same-class detection at box IoU >= 0.5 (the reconstruction rule of `rfdnet evaluate`), in the "
        "canonical frame; per class to the right.",
        "",
        "| threshold | IoU 32³ | matched | " + " | ".join(f"{c} ({results[best]['objects'][c]})" for c in classes) + " |",
        "|---:|---:|---:|" + "---:|" * len(classes),
    ]
    for t in thresholds:
        r = results[t]
        cells = " | ".join(f"{r['per_class'][c]:.3f}" if c in r["per_class"] else "" for c in classes)
        mark = " (chosen)" if t == best else ""
        lines.append(f"| {t}{mark} | {r['iou_32']:.3f} | {r['matched']} | {cells} |")
    lines += [
        "",
        "The same objects in the scene frame: the share whose mesh reaches IoU 0.5 with 4.7 cm voxels, which is "
        "what a completion AP@0.5 true positive needs (shown, not used for the choice).",
        "",
        "| threshold | all | " + " | ".join(classes) + " |",
        "|---:|---:|" + "---:|" * len(classes),
    ]
    for t in thresholds:
        r = results[t]
        cells = " | ".join(f"{r['scene_share_per_class'][c]:.2f}" if c in r["scene_share_per_class"] else ""
                           for c in classes)
        lines.append(f"| {t} | {r['scene_share']:.2f} | {cells} |")
    lines += [
        "",
        f"One level for all classes: {best}, the best IoU at 32³. One level per class (its best column): "
        + ", ".join(f"{n} {t}" for n, t in zip(CLASS_NAMES, per_class))
        + f"; on these objects IoU at 32³ {with_levels:.3f} (chosen and scored on the same objects, so optimistic).",
        "",
        "As weights: `rfdnet export-weights CHECKPOINT --out W.safetensors "
        f"--mesh-threshold {best} --class-mesh-thresholds {','.join(str(t) for t in per_class)}`.",
    ]
    write_text(args.out, "\n".join(lines) + "\n")
    print(f"chosen {best}, per class {per_class}; wrote {args.out}")


if __name__ == "__main__":
    run_script(main)
