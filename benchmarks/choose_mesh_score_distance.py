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

from choice_report import choice_args, room_record, split_maps, write_choice_report
from rfdnet.api import load_model, upsampling_steps
from rfdnet.data.scene import load_scene, read_split, scene_path
from rfdnet.errors import run_script
from rfdnet.evaluate import ground_truth, predict_scene


def main() -> None:
    args, scales = choice_args(__doc__.splitlines()[0], "docs/results/mesh_score_distance.md",
                               ("--scales", "0,0.06,0.03,0.02,0.01"), "detection scores")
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
        scenes.append(room_record(meshed, truth) | {"distances": np.asarray(meshed["mesh_distances"], np.float64)})
        del meshed, truth
        gc.collect()  # a room's meshes sit in reference cycles (rfdnet.evaluate.score_split)
        print(f"{index + 1}/{len(scene_ids)} {scene_id}", flush=True)
    results = {s: split_maps(scenes, args.choose_scenes, s) for s in scales}
    write_choice_report(args, "choose_mesh_score_distance.py", "The mesh score distance", ("--scales", args.scales),
                        "each meshed detection's score multiplied by exp(-d / scale), d the mean distance from its "
                        "object's points to its mesh", results, ("scale (m)", "detection scores"),
                        "--mesh-score-distance", time.perf_counter() - start, model.precision)


if __name__ == "__main__":
    run_script(main)
