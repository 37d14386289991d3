"""The floor snap distance on a validation split: completion mAP per distance of the floor snap.

    python benchmarks/choose_floor_snap.py --weights W --data DIR [--split val] [--max-scenes 60]
        [--choose-scenes 24] [--resolution 64] [--distances 0,0.05,0.1,0.2] [--out docs/results/floor_snap.md]

With ShapeConfig.floor_snap_distance = t > 0, each placed box whose bottom ends within t metres of
the scan's floor is stretched or shrunk in z to end on it, its top kept (rfdnet.geometry.floor).
The detector runs once per room; the meshes are made again for each distance with the weights' other
settings (the snap moves them, and with them their mesh distances and so the weighed scores). The
distance of the best mean of completion mAP@0.25 and mAP@0.5 (VOC07) on the first --choose-scenes
rooms is chosen; the remaining rooms check it.
"""

from __future__ import annotations

import dataclasses
import gc
import time

import torch

from choice_report import choice_args, room_record, split_maps, write_choice_report
from rfdnet.api import load_model, prepare_points, upsampling_steps
from rfdnet.data.scene import load_scene, read_split, scene_path
from rfdnet.errors import run_script
from rfdnet.evaluate import MESH_SCORE_FLOOR, ground_truth


def main() -> None:
    args, distances = choice_args(__doc__.splitlines()[0], "docs/results/floor_snap.md",
                                  ("--distances", "0,0.05,0.1,0.2"), "no snap")
    model = load_model(args.weights)
    network = model.network
    shape = network.config.shape
    steps = upsampling_steps(network.config, args.resolution)
    scene_ids = read_split(args.data, args.split)[:args.max_scenes]
    start = time.perf_counter()
    scenes: dict[float, list[dict]] = {t: [] for t in distances}
    for index, scene_id in enumerate(scene_ids):
        scene = load_scene(scene_path(args.data, scene_id))
        truth = ground_truth(args.data, scene)
        points = prepare_points(scene.points, network.config, seed=index)  # as rfdnet.evaluate draws them
        with torch.no_grad():
            outputs = network.detector(points)
        for t in distances:
            network.config.shape = dataclasses.replace(shape, floor_snap_distance=t)
            meshed = network.reconstruct(points, per_class=True, score_threshold=MESH_SCORE_FLOOR,
                                         upsampling_steps=steps, detector_outputs=outputs,
                                         decoder_dtype=model.decoder_dtype)[0]
            scenes[t].append(room_record(meshed, truth))
            del meshed
        del truth
        gc.collect()  # a room's meshes sit in reference cycles (rfdnet.evaluate.score_split)
        print(f"{index + 1}/{len(scene_ids)} {scene_id}", flush=True)
    network.config.shape = shape
    results = {t: split_maps(s, args.choose_scenes, 0.0) for t, s in scenes.items()}
    write_choice_report(args, "choose_floor_snap.py", "The floor snap distance", ("--distances", args.distances),
                        "each placed box whose bottom ends within the distance of the scan's floor made to end on "
                        "it, its top kept", results, ("distance (m)", "no snap"), "--floor-snap-distance",
                        time.perf_counter() - start, model.precision)

if __name__ == "__main__":
    run_script(main)
