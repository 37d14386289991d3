"""Pictures of predicted against ground-truth meshes in test scenes (for docs/results/shape.md).

    python tools/shape_gallery.py --weights W --data DIR [--scenes 3] [--out docs/images/shape_scenes.png]

Each row is one test scene: the ground-truth shapes placed by their boxes, then the model's meshes
(detection score > 0.5) placed by its predicted boxes, both over the scan in grey. Meshes are drawn as shaded
polygons in class colours; the prediction uses 64^3 grids to keep the polygon count drawable.
"""

from __future__ import annotations


import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from mpl_toolkits.mplot3d.art3d import Poly3DCollection  # noqa: E402

from rfdnet.api import load_model  # noqa: E402
from rfdnet.classes import CLASS_COLORS, CLASS_NAMES  # noqa: E402
from rfdnet.data.scene import load_scene, load_shape_mesh, read_split, scene_path  # noqa: E402
from rfdnet.errors import ArgumentParser, run_script  # noqa: E402
from rfdnet.fileio import atomic_path  # noqa: E402
from rfdnet.geometry.transforms import place_mesh  # noqa: E402

LIGHT = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])


def draw_meshes(ax, points: np.ndarray, meshes: list, classes: list[int], title: str) -> None:
    rng = np.random.default_rng(0)
    pts = points[rng.permutation(len(points))[:6000]]
    ax.scatter(pts[:, 0], pts[:, 1], pts[:, 2], s=0.3, c="0.75", depthshade=False)
    for mesh, cls in zip(meshes, classes):
        if mesh is None or mesh.is_empty:
            continue
        shade = 0.45 + 0.55 * np.clip(mesh.face_normals @ LIGHT, 0.0, 1.0)
        colors = np.clip(np.asarray(CLASS_COLORS[cls])[None, :3] * shade[:, None], 0.0, 1.0)
        ax.add_collection3d(Poly3DCollection(mesh.triangles, facecolors=colors, edgecolors="none"))
    lo, hi = points.min(0), points.max(0)
    centre, half = (lo + hi) / 2, (hi - lo).max() / 2
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(0, 2 * half)
    ax.view_init(elev=45, azim=-60)
    ax.set_axis_off()
    ax.set_title(title, fontsize=10)


def main() -> None:
    parser = ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--weights", required=True)
    parser.add_argument("--data", required=True)
    parser.add_argument("--scenes", type=int, default=3)
    parser.add_argument("--out", default="docs/images/shape_scenes.png")
    args = parser.parse_args()
    model = load_model(args.weights)
    scene_ids = read_split(args.data, "test")[:args.scenes]
    fig = plt.figure(figsize=(12, 5.5 * len(scene_ids)), dpi=100)
    for row, scene_id in enumerate(scene_ids):
        scene = load_scene(scene_path(args.data, scene_id))
        truth = [place_mesh(load_shape_mesh(args.data, sid), box) for sid, box in zip(scene.shape_ids, scene.boxes)]
        objects = model.predict(scene.points, resolution=64)
        draw_meshes(fig.add_subplot(len(scene_ids), 2, 2 * row + 1, projection="3d"), scene.points, truth,
                    [int(c) for c in scene.box_classes], f"{scene_id}: ground truth ({scene.num_objects} objects)")
        draw_meshes(fig.add_subplot(len(scene_ids), 2, 2 * row + 2, projection="3d"), scene.points,
                    [o.mesh for o in objects], [o.class_id for o in objects],
                    f"{scene_id}: RfD-Net ({len(objects)} objects, detection score > 0.5)")
        print(scene_id, scene.num_objects, "ground truth,", len(objects), "predicted", flush=True)
    handles = [plt.Line2D([], [], marker="s", ls="", color=CLASS_COLORS[k][:3], label=name)
               for k, name in enumerate(CLASS_NAMES)]
    fig.legend(handles=handles, loc="lower center", ncol=len(CLASS_NAMES), fontsize=9)
    fig.tight_layout(rect=(0, 0.03, 1, 1))
    with atomic_path(args.out) as tmp:
        fig.savefig(tmp, format="png")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    run_script(main)
