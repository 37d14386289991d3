"""PNG renders of scenes: points coloured by instance, boxes coloured by class (matplotlib, headless)."""

from __future__ import annotations

import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from rfdnet.classes import CLASS_COLORS, CLASS_NAMES  # noqa: E402
from rfdnet.data.scene import Scene  # noqa: E402
from rfdnet.fileio import atomic_path  # noqa: E402
from rfdnet.geometry.boxes import BOX_EDGES, box_corners  # noqa: E402

BACKGROUND_COLOR = np.array([0.72, 0.72, 0.72])
MAX_RENDER_POINTS = 40_000  # matplotlib's 3D scatter gets slow past this; the look does not change


def instance_colors(instance_ids: np.ndarray, box_classes: np.ndarray, seed: int = 0) -> np.ndarray:
    """Per-point RGB: each instance a shade of its class colour, background grey.

    instance_ids: (N,) int, -1 background; box_classes: (K,) -> (N, 3) float in [0, 1].
    """
    rng = np.random.default_rng(seed)
    shades = CLASS_COLORS[np.clip(box_classes, 0, None)] * rng.uniform(0.6, 1.15, size=(len(box_classes), 1))
    palette = np.vstack([np.clip(shades, 0, 1), BACKGROUND_COLOR[None]])
    return palette[np.where(instance_ids >= 0, instance_ids, len(box_classes))]


def _draw_boxes(ax, boxes: np.ndarray, classes: np.ndarray, dims: tuple[int, ...]) -> None:
    for corners, cls in zip(box_corners(boxes), classes):
        color = CLASS_COLORS[cls] if cls >= 0 else BACKGROUND_COLOR
        for i, j in BOX_EDGES:
            ax.plot(*[corners[[i, j], d] for d in dims], color=color, linewidth=1.2)


def _finish(fig, ax2d, classes: np.ndarray, title: str, out: str | os.PathLike) -> None:
    """Label the top view, add a legend of the classes present, write the PNG atomically."""
    ax2d.set_aspect("equal")
    ax2d.set_xlabel("x (m)")
    ax2d.set_ylabel("y (m)")
    present = sorted(set(int(c) for c in classes))
    handles = [plt.Line2D([], [], color=CLASS_COLORS[c], linewidth=3, label=CLASS_NAMES[c]) for c in present]
    if handles:
        ax2d.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=9, frameon=False)
    fig.suptitle(title)
    fig.tight_layout()
    with atomic_path(out) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)


def render_scene(
    scene: Scene,
    out: str | os.PathLike,
    title: str = "",
) -> None:
    """Write a two-panel PNG (oblique 3D view, top view) of `scene` with its ground-truth boxes."""
    rng = np.random.default_rng(0)
    keep = rng.permutation(len(scene.points))[:MAX_RENDER_POINTS]
    pts, colors = scene.points[keep], instance_colors(scene.instance_ids, scene.box_classes)[keep]

    fig = plt.figure(figsize=(14, 6.5), dpi=110)
    ax3d = fig.add_subplot(1, 2, 1, projection="3d")
    sizes = np.where(scene.instance_ids[keep] >= 0, 1.6, 0.3)  # objects stand out from walls and floor
    ax3d.scatter(pts[:, 0], pts[:, 1], pts[:, 2], c=colors, s=sizes, linewidths=0, depthshade=False)
    _draw_boxes(ax3d, scene.boxes, scene.box_classes, (0, 1, 2))
    lo, hi = pts.min(0), pts.max(0)
    ax3d.set_box_aspect(np.maximum(hi - lo, 1e-3))
    ax3d.view_init(elev=38, azim=-60)
    ax3d.set_axis_off()

    ax2d = fig.add_subplot(1, 2, 2)
    order = np.argsort(pts[:, 2])  # draw high points last, as seen from above
    ax2d.scatter(pts[order, 0], pts[order, 1], c=colors[order], s=sizes[order] * 1.5, linewidths=0)
    _draw_boxes(ax2d, scene.boxes, scene.box_classes, (0, 1))
    _finish(fig, ax2d, scene.box_classes, title or f"{len(scene.points)} points, {scene.num_objects} objects", out)


def render_prediction(
    points: np.ndarray,
    boxes: np.ndarray,
    classes: np.ndarray,
    meshes: list,
    out: str | os.PathLike,
    title: str = "",
) -> None:
    """Write a two-panel PNG (oblique 3D view, top view) of a scan and the objects predicted in it.

    points: (N, 3) scene frame, grey; boxes: (P, 7) and classes: (P,) drawn in class colours;
    meshes: P trimesh meshes (or None) in the scene frame, shown as their vertices in class colours.
    """
    rng = np.random.default_rng(0)
    pts = points[rng.permutation(len(points))[:MAX_RENDER_POINTS], :3]
    boxes, classes = np.asarray(boxes, dtype=np.float64).reshape(-1, 7), np.asarray(classes, dtype=np.int64)
    mesh_pts, mesh_colors = [np.zeros((0, 3))], [np.zeros((0, 3))]
    for mesh, cls in zip(meshes, classes):
        if mesh is not None and len(mesh.vertices):
            verts = np.asarray(mesh.vertices)[rng.permutation(len(mesh.vertices))[:2000]]
            mesh_pts.append(verts)
            mesh_colors.append(np.tile(CLASS_COLORS[cls], (len(verts), 1)))
    mesh_pts, mesh_colors = np.concatenate(mesh_pts), np.concatenate(mesh_colors)

    fig = plt.figure(figsize=(14, 6.5), dpi=110)
    ax3d = fig.add_subplot(1, 2, 1, projection="3d")
    ax3d.scatter(pts[:, 0], pts[:, 1], pts[:, 2], c=[BACKGROUND_COLOR], s=0.8, linewidths=0, depthshade=False)
    ax3d.scatter(mesh_pts[:, 0], mesh_pts[:, 1], mesh_pts[:, 2], c=mesh_colors, s=1.2, linewidths=0,
                 depthshade=False)
    _draw_boxes(ax3d, boxes, classes, (0, 1, 2))
    lo, hi = pts.min(0), pts.max(0)
    ax3d.set_box_aspect(np.maximum(hi - lo, 1e-3))
    ax3d.view_init(elev=38, azim=-60)
    ax3d.set_axis_off()

    ax2d = fig.add_subplot(1, 2, 2)
    order = np.argsort(pts[:, 2])
    ax2d.scatter(pts[order, 0], pts[order, 1], c=[BACKGROUND_COLOR], s=1.0, linewidths=0)
    ax2d.scatter(mesh_pts[:, 0], mesh_pts[:, 1], c=mesh_colors, s=1.5, linewidths=0)
    _draw_boxes(ax2d, boxes, classes, (0, 1))
    _finish(fig, ax2d, classes, title or f"{len(points)} points, {len(boxes)} objects", out)
