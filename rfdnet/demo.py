"""`rfdnet demo`: a fresh synthetic room, scanned, written and rendered, with nothing to download."""

from __future__ import annotations

import os
import time
from pathlib import Path

from rfdnet.classes import CLASS_NAMES
from rfdnet.data.io import atomic_output_dir
from rfdnet.data.scene import save_scene
from rfdnet.data.synth.dataset import SynthConfig, generate_scene
from rfdnet.data.synth.furniture import ProceduralSource
from rfdnet.viz.render import render_scene

DEMO_SEED = 20_261_214  # not a training seed: the demo room is one no model has seen (cli default)


def run_demo(out: str | os.PathLike, seed: int = DEMO_SEED, num_points: int = 80_000, force: bool = False) -> Path:
    """Build, scan and render one room into `out` (scene.npz, render.png); -> the folder."""
    start = time.perf_counter()
    config = SynthConfig(num_scenes=1, seed=seed, num_points=num_points)
    scene, _, _ = generate_scene(0, config, ProceduralSource())
    with atomic_output_dir(out, force) as tmp:
        save_scene(tmp / "scene.npz", scene)
        render_scene(scene, tmp / "render.png", title=f"demo room (seed {seed}): {scene.num_objects} objects")
    print(f"{'#':>3}  {'class':<10} {'centre (m)':<22} {'size (m)':<20} heading")
    for k, (box, cls) in enumerate(zip(scene.boxes, scene.box_classes)):
        centre = ", ".join(f"{v:5.2f}" for v in box[:3])
        size = ", ".join(f"{v:4.2f}" for v in box[3:6])
        print(f"{k:>3}  {CLASS_NAMES[cls]:<10} {centre:<22} {size:<20} {box[6]:+.2f}")
    print(f"{len(scene.points)} points, {scene.num_objects} objects; wrote {out}/scene.npz and "
          f"{out}/render.png in {time.perf_counter() - start:.1f} s")
    return Path(out)
