"""A gallery of procedural furniture: one row per class and a row of distractors.

Writes docs/images/shapes_gallery.png and prints the mean seconds per object of each class
(building, meshing and occupancy sampling). Shapes are drawn in metres, seen from the front-right
(+x is forward), with Lambert shading.

    .venv/bin/python tools/procedural_gallery.py [--columns 6] [--seed 0] [--out PATH]
"""

from __future__ import annotations

import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from mpl_toolkits.mplot3d.art3d import Poly3DCollection  # noqa: E402

from rfdnet.classes import CLASS_COLORS, CLASS_NAMES  # noqa: E402
from rfdnet.data.synth.furniture import DISTRACTOR_KINDS, build_distractor, make_furniture, object_shape  # noqa: E402
from rfdnet.data.synth.sources import ObjectShape  # noqa: E402
from rfdnet.errors import ArgumentParser, run_script  # noqa: E402

LIGHT = np.array([0.5, -0.3, 0.8]) / np.linalg.norm([0.5, -0.3, 0.8])
ELEV, AZIM = 22.0, -40.0  # camera in front (+x) and to the right (-y)


def draw(ax, shape: ObjectShape, color: np.ndarray) -> None:
    """Draw `shape` in metres on a 3D axis, Lambert-shaded, with the floor at z = 0."""
    vertices = shape.mesh.vertices * shape.size
    vertices[:, 2] += shape.size[2] / 2
    tri = vertices[shape.mesh.faces]
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normals /= np.linalg.norm(normals, axis=1, keepdims=True) + 1e-12
    # Cull faces turned away from the camera: matplotlib sorts polygons by centroid depth only, so
    # the far side of a solid would otherwise paint over its near side.
    el, az = np.radians(ELEV), np.radians(AZIM)
    front = normals @ [np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)] > 0
    shade = 0.35 + 0.65 * np.clip(normals[front] @ LIGHT, 0.0, 1.0)
    colors = np.clip(color * shade[:, None], 0, 1)
    ax.add_collection3d(Poly3DCollection(tri[front], facecolors=colors, edgecolors=colors, linewidths=0.2))
    half = shape.size.max() / 2
    ax.set_xlim(-half, half)
    ax.set_ylim(-half, half)
    ax.set_zlim(0, 2 * half)
    ax.set_box_aspect((1, 1, 1))
    ax.view_init(elev=ELEV, azim=AZIM)
    ax.set_axis_off()
    dims = " x ".join(f"{v:.2f}" for v in shape.size)
    ax.set_title(f"{shape.kind}\n{dims} m", fontsize=7)


def main() -> None:
    parser = ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--columns", type=int, default=6)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("docs/images/shapes_gallery.png"))
    args = parser.parse_args()

    rows = len(CLASS_NAMES) + 1
    fig = plt.figure(figsize=(2.2 * args.columns, 2.3 * rows))
    rng = np.random.default_rng(args.seed)
    for c, name in enumerate(CLASS_NAMES):
        seconds = []
        for k in range(args.columns):
            start = time.perf_counter()
            shape = make_furniture(c, rng)
            seconds.append(time.perf_counter() - start)
            draw(fig.add_subplot(rows, args.columns, c * args.columns + k + 1, projection="3d"), shape, CLASS_COLORS[c])
        print(f"{name:10s} {np.mean(seconds):.3f} s/object, mean of {len(seconds)}")
    for k in range(args.columns):
        solid, kind = build_distractor(rng, DISTRACTOR_KINDS[k % len(DISTRACTOR_KINDS)])
        shape = object_shape(solid, kind, -1, rng)
        ax = fig.add_subplot(rows, args.columns, len(CLASS_NAMES) * args.columns + k + 1, projection="3d")
        draw(ax, shape, np.array([0.6, 0.6, 0.55]))
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=90)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    run_script(main)
