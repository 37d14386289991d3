"""The mesh score distance on a validation split: completion mAP per scale of the mesh agreement.

    python benchmarks/choose_mesh_score_distance.py --weights W --data DIR [--split val] [--max-scenes 60]
        [--choose-scenes 24] [--resolution 64] [--scales 0,0.06,0.03,0.02,0.01] [--out docs/results/mesh_score_distance.md]

`rfdnet evaluate` ranks a detection's mesh by the detection's score. With
ShapeConfig.mesh_score_distance = s > 0 the score is multiplied by exp(-d / s), d the mean distance
from the points the denoiser calls the object's to its placed mesh (rfdnet.mesh.agreement). One
pass of the network over the scenes (with the weights' other mesh settings, the detection scores
unweighted) gives every meshed detection its d and its completion overlaps; each scale then only
re-ranks them. The scale of the best mean of completion mAP@0.25 and mAP@0.5 (VOC07, the two
columns of the paper's Table 1) on the first --choose-scenes rooms is chosen; the remaining rooms
check it.
"""

from __future__ import annotations

import dataclasses
import gc
import time

import numpy as np

from rfdnet.api import load_model, upsampling_steps
from rfdnet.classes import CLASS_NAMES
from rfdnet.data.scene import load_scene, read_split, scene_path
from rfdnet.errors import InputError, run_script
from rfdnet.eval.completion import completion_ap, completion_overlaps
from rfdnet.evaluate import ground_truth, predict_scene
from rfdnet.fileio import write_text
from rfdnet.mesh.agreement import agreement
from split_args import split_parser


def completion_maps(scenes: list[dict], scale: float) -> dict:
    """Completion AP (VOC07) of the scenes' meshed detections, scores weighed at `scale` (0: none).

    scenes: per scene {"classes", "scores", "distances" (P,), "overlaps" (P, G), "gt_classes" (G,)}
    -> {"mAP@0.25", "mAP@0.5", "AP@0.5": {class name: AP}}.
    """
    scores = [s["scores"] * agreement(s["distances"], scale) if scale > 0 else s["scores"] for s in scenes]
    result = completion_ap([s["classes"] for s in scenes], scores, [s["gt_classes"] for s in scenes],
                           [s["overlaps"] for s in scenes])
    return {"mAP@0.25": result[0.25]["mAP"], "mAP@0.5": result[0.5]["mAP"], "AP@0.5": result[0.5]["AP"]}


def parse_scales(text: str) -> list[float]:
    """--scales "0,0.03,..." -> the scales in metres, each finite and >= 0 (0: detection scores)."""
    try:
        scales = [float(part) for part in text.split(",")]
    except ValueError:
        raise InputError(f"--scales: expected comma-separated numbers, got {text!r}") from None
    if not all(0.0 <= s < float("inf") for s in scales):
        raise InputError(f"--scales: each must be a finite number >= 0 (0: detection scores), got {text!r}")
    return scales


def main() -> None:
    parser = split_parser(__doc__.splitlines()[0], max_scenes=60, out="docs/results/mesh_score_distance.md",
                          many_weights=False)
    parser.add_argument("--choose-scenes", type=int, default=24)
    parser.add_argument("--resolution", type=int, default=64)
    parser.add_argument("--scales", default="0,0.06,0.03,0.02,0.01")
    args = parser.parse_args()
    scales = parse_scales(args.scales)
    if args.choose_scenes < 1:
        raise InputError(f"--choose-scenes must be at least 1, got {args.choose_scenes}")
    model = load_model(args.weights)
    network = model.network
    network.config.shape = dataclasses.replace(network.config.shape, mesh_score_distance=0.0)
    steps = upsampling_steps(network.config, args.resolution)
    scene_ids = read_split(args.data, args.split)[:args.max_scenes]
    start = time.perf_counter()
    scenes = []
    for index, scene_id in enumerate(scene_ids):
        scene = load_scene(scene_path(args.data, scene_id))
        _, meshed = predict_scene(network, scene, index, steps, model.decoder_dtype)
        truth = ground_truth(args.data, scene)
        scenes.append({"classes": np.asarray(meshed["classes"]), "scores": np.asarray(meshed["scores"], np.float64),
                       "distances": np.asarray(meshed["mesh_distances"], np.float64),
                       "overlaps": completion_overlaps(meshed, truth), "gt_classes": np.asarray(truth["classes"])})
        del meshed, truth
        gc.collect()  # a room's meshes sit in reference cycles (rfdnet.evaluate.score_split)
        print(f"{index + 1}/{len(scene_ids)} {scene_id}", flush=True)
    chosen_on, checked_on = scenes[:args.choose_scenes], scenes[args.choose_scenes:]
    results = {s: (completion_maps(chosen_on, s), completion_maps(checked_on, s) if checked_on else None,
                   completion_maps(scenes, s)) for s in scales}
    best = max(scales, key=lambda s: results[s][0]["mAP@0.25"] + results[s][0]["mAP@0.5"])

    def cell(maps: dict | None) -> str:
        return "" if maps is None else f"{maps['mAP@0.25']:.3f} / {maps['mAP@0.5']:.3f}"

    def label(scale: float) -> str:
        return ("0 (detection scores)" if scale == 0 else f"{scale:g}") + (" (chosen)" if scale == best else "")

    rest = f"rooms {len(chosen_on) + 1}-{len(scenes)}"
    lines = [
        "# The mesh score distance, chosen on validation",
        "",
        f"`python benchmarks/choose_mesh_score_distance.py --weights {args.weights} --data {args.data} "
        f"--split {args.split} --max-scenes {args.max_scenes} --choose-scenes {args.choose_scenes} "
        f"--resolution {args.resolution} --scales {args.scales}` ({time.perf_counter() - start:.0f} s, "
        f"decoder {model.precision}).",
        "",
        f"The first {len(scenes)} scenes of the {args.split} split, meshes at {args.resolution}³ with the weights' "
        "other mesh settings. Completion mAP (VOC07) at mesh IoU 0.25 / 0.5, each meshed detection's score "
        "multiplied by exp(-d / scale), d the mean distance from its object's points to its mesh. Chosen: the best "
        f"mean of mAP@0.25 and mAP@0.5 on rooms 1-{len(chosen_on)}; {rest} check it.",
        "",
        f"| scale (m) | rooms 1-{len(chosen_on)} | {rest} | all {len(scenes)} |",
        "|---:|---:|---:|---:|",
    ]
    lines += [f"| {label(s)} | {cell(a)} | {cell(b)} | {cell(c)} |" for s, (a, b, c) in results.items()]
    lines += [
        "",
        f"Completion AP@0.5 per class, all {len(scenes)} rooms:",
        "",
        "| scale (m) | " + " | ".join(CLASS_NAMES) + " |",
        "|---:|" + "---:|" * len(CLASS_NAMES),
    ]
    lines += [f"| {label(s)} | " + " | ".join(f"{c['AP@0.5'][n]:.3f}" for n in CLASS_NAMES) + " |"
              for s, (_, _, c) in results.items()]
    lines += ["", f"As weights: `rfdnet export-weights W --out W2.safetensors --mesh-score-distance {best:g}`."]
    write_text(args.out, "\n".join(lines) + "\n")
    print(f"chosen {best:g}; wrote {args.out}")


if __name__ == "__main__":
    run_script(main)
