"""Picture of a room that mixes procedural and CAD furniture: the scan, and each labelled object's
ground-truth mesh placed by its box, coloured by where its shape came from.

    rfdnet synth --out data/mixed_demo --scenes 3 --seed 7 --shape-library data/cad_lib --cad-fraction 0.5
    python tools/render_mixed_room.py --data data/mixed_demo --scene synth_00001 --out docs/images/mixed_room.png
"""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from mpl_toolkits.mplot3d.art3d import Poly3DCollection  # noqa: E402

from rfdnet.classes import CLASS_NAMES  # noqa: E402
from rfdnet.data.scene import load_scene, load_shape_mesh, scene_path  # noqa: E402
from rfdnet.errors import ArgumentParser, run_script  # noqa: E402
from rfdnet.geometry.transforms import place_mesh  # noqa: E402

COLORS = {"procedural": (0.93, 0.55, 0.2), "cad": (0.25, 0.5, 0.85)}


def main() -> None:
    parser = ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", required=True)
    parser.add_argument("--scene", required=True)
    parser.add_argument("--out", required=True)
    args = parser.parse_args()
    root = Path(args.data)
    scene = load_scene(scene_path(root, args.scene))
    layout = json.loads((root / "layouts" / f"{args.scene}.json").read_text())
    sources = {o["shape_id"]: o["source"] for o in layout["objects"]}

    fig = plt.figure(figsize=(11, 8), dpi=110)
    ax = fig.add_subplot(projection="3d")
    background = scene.points[scene.instance_ids < 0][::6]
    ax.scatter(*background.T, s=0.2, c="0.7", linewidths=0, depthshade=False)
    light = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    for k, (box, cls) in enumerate(zip(scene.boxes, scene.box_classes)):
        mesh = place_mesh(load_shape_mesh(root, scene.shape_ids[k]), box)
        kind = "procedural" if sources[scene.shape_ids[k]] == "procedural" else "cad"
        shade = 0.45 + 0.55 * np.clip(mesh.face_normals @ light, 0, 1)
        ax.add_collection3d(Poly3DCollection(mesh.triangles, facecolors=np.array(COLORS[kind]) * shade[:, None],
                                             linewidths=0))
        ax.text(*(box[:3] + [0, 0, box[5] / 2 + 0.1]), CLASS_NAMES[cls], fontsize=7)
    lo, hi = scene.points.min(0), scene.points.max(0)
    ax.set(xlim=(lo[0], hi[0]), ylim=(lo[1], hi[1]), zlim=(0, hi[2]))
    ax.set_box_aspect(hi - [lo[0], lo[1], 0])
    ax.view_init(elev=40, azim=-55)
    ax.set_axis_off()
    handles = [plt.Line2D([], [], color=c, linewidth=6, label=f"{n} shape") for n, c in COLORS.items()]
    ax.legend(handles=handles, loc="upper left")
    fig.tight_layout()
    fig.savefig(args.out)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    run_script(main)
