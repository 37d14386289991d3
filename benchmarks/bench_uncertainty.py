"""Does the shape uncertainty of `predict(..., shape_samples=K)` mean anything? On unseen rooms.

    python benchmarks/bench_uncertainty.py --data data/uncertainty24 \
        [--weights W] [--samples 8] [--out docs/results/uncertainty.md] [--figure docs/images/uncertainty.png]

Every room of --data (all splits: the rooms are generated from a seed no training used) goes
through the shipped pipeline at 64^3 (fp32, one class per object, detection score > 0.5) with K
shape samples. Each GT object matched by the reconstruction rule of `rfdnet evaluate` (same class,
box IoU >= 0.5, highest score) gives a row: its mesh's error, 1 - IoU at 32^3 to the GT shape in
the canonical frame (Table 3's IoU), against three signals: the shape uncertainty (1 - mean pairwise
IoU of the K hypotheses), the detection score and the mesh-to-points distance the score weighting
uses. For each: Spearman's rank correlation with the error and the AUROC of telling meshes with
IoU < 0.5 from the rest, with 95% bootstrap intervals over objects (2000 resamples, the same for
every signal); and, within each class, the Spearman of signal and error less their class means, beside
the class mean of the uncertainty as a signal: a signal that only knows which classes are hard.

What the latent carries: the latent encoder q(z | occupancy samples of the GT shape, shape code) on
each matched object, its KL to N(0, I) per dimension (what the training's KL term measures) and how
many dimensions carry more than 0.1 nat. The samples of z are also drawn wider (z ~ N(0, 4 I)) to
see whether a larger spread sharpens the signal.
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
from pathlib import Path

import numpy as np
import torch
from scipy import stats

from _common import publish

from rfdnet.api import load_model
from rfdnet.data.dataset import occupancy_targets, prepare_points
from rfdnet.data.scene import load_scene, load_shape, load_shape_mesh, read_split, scene_path
from rfdnet.errors import ArgumentParser, InputError, run_script
from rfdnet.eval.matching import GroundTruth, matched_reconstructions
from rfdnet.eval.reconstruction import voxel_iou
from rfdnet.fileio import write_text
from rfdnet.model.precision import cpu_description
from rfdnet.model.shape import kl_per_dimension
from rfdnet.pipeline import at_resolution, detect, mesh_levels, reconstruct_scene, shape_codes, shape_hypotheses

RESOLUTION = 64
BAD_IOU = 0.5
BOOTSTRAP = 2000
KL_ACTIVE = 0.1  # nats: a dimension whose mean KL is above this carries information
WIDE_SPREAD = 2.0


@torch.no_grad()
def scene_rows(model, data_root: Path, scene_id: str, index: int, samples: int, rng: np.random.Generator
               ) -> tuple[list[dict], float, float, list[dict]]:
    """-> (a row per matched GT object, seconds without and with the K samples, objects for the figure)."""
    network, config = model.network, model.config
    scene = load_scene(scene_path(data_root, scene_id))
    points = prepare_points(scene.points, config, seed=index)
    inference = at_resolution(model.inference, RESOLUTION)
    outputs = network.detector(points)
    det = detect(outputs, config.detector.nms_iou, per_class=False, score_threshold=0.5)[0]
    start = time.perf_counter()
    reconstruct_scene(network, points, outputs, 0, det, inference)
    plain_seconds = time.perf_counter() - start
    start = time.perf_counter()
    pred = reconstruct_scene(network, points, outputs, 0, det, dataclasses.replace(inference, shape_samples=samples))
    sampled_seconds = time.perf_counter() - start
    if len(pred) == 0:
        return [], plain_seconds, sampled_seconds, []
    unique = np.unique(pred.proposals)
    _, encoded = shape_codes(network, points, outputs, 0, unique, inference.refine_boxes)
    code = encoded["code"][0]
    levels = mesh_levels(outputs["sem_cls_scores"][0], unique, inference)
    wide, _ = shape_hypotheses(network, code, levels, samples, spread=WIDE_SPREAD)
    truth = GroundTruth.of_scene(data_root, scene)
    rows, shown = [], []
    for g, best, canonical in matched_reconstructions(pred, truth):
        shape_id = truth.shape_ids[g]
        gt_mesh = load_shape_mesh(data_root, shape_id)
        u = int(np.searchsorted(unique, pred.proposals[best]))
        queries, labels = occupancy_targets(load_shape(data_root, shape_id), config.shape.num_queries, rng, False)
        mean, log_std = network.latent_encoder(torch.from_numpy(queries)[None], torch.from_numpy(labels)[None],
                                               code[u:u + 1])
        rows.append({
            "scene": scene_id, "class_id": int(truth.classes[g]), "iou_32": voxel_iou(canonical, gt_mesh, 32),
            "uncertainty": float(pred.shape_uncertainty[best]), "uncertainty_wide": float(wide[u]),
            "score": float(pred.scores[best]), "detection_score": float(pred.detection_scores[best]),
            "mesh_distance": float(pred.mesh_distances[best]),
            "kl": kl_per_dimension(mean, log_std)[0].tolist(),
        })
        shown.append({"row": rows[-1], "mesh": pred.meshes[best], "hypotheses": pred.hypotheses[best],
                      "box": pred.boxes[best], "gt": gt_mesh})
    return rows, plain_seconds, sampled_seconds, shown


def auroc(signal: np.ndarray, positive: np.ndarray) -> float:
    """P(signal of a positive > signal of a negative), ties half (Mann-Whitney U / n+ n-)."""
    pos, neg = signal[positive], signal[~positive]
    if len(pos) == 0 or len(neg) == 0:
        return float("nan")
    return float(stats.mannwhitneyu(pos, neg).statistic / (len(pos) * len(neg)))


def paired_intervals(fns, signals: list[np.ndarray], error: np.ndarray, rng: np.random.Generator
                     ) -> list[list[tuple[float, float, float]]]:
    """Each fn(signal, error) of each signal with its 95% bootstrap interval; every signal is
    resampled with the same draws of the objects, so that signals compare pair by pair.
    -> [signal][fn] (value, low, high)."""
    picks = [rng.integers(0, len(error), len(error)) for _ in range(BOOTSTRAP)]
    out = []
    for signal in signals:
        row = []
        for fn in fns:
            draws = [fn(signal[pick], error[pick]) for pick in picks]
            low, high = np.nanpercentile(draws, [2.5, 97.5])
            row.append((fn(signal, error), float(low), float(high)))
        out.append(row)
    return out


def spearman(signal: np.ndarray, error: np.ndarray) -> float:
    return float(stats.spearmanr(signal, error).statistic)


def separates_bad(signal: np.ndarray, error: np.ndarray) -> float:
    return auroc(signal, error > 1 - BAD_IOU)


def class_means(values: np.ndarray, classes: np.ndarray) -> np.ndarray:
    """Each object's class mean of `values` (over these objects). (n,), (n,) -> (n,)."""
    means = {c: values[classes == c].mean() for c in np.unique(classes)}
    return np.array([means[c] for c in classes])


def shaded(triangles: np.ndarray, colour: np.ndarray) -> np.ndarray:
    """Lambert shading of faces (F, 3, 3) in `colour` (3,) under a light from the upper front -> (F, 3)."""
    normals = np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])
    normals /= np.linalg.norm(normals, axis=1, keepdims=True).clip(1e-12)
    light = np.array([-0.4, -0.6, 0.7]) / np.linalg.norm([-0.4, -0.6, 0.7])
    return np.clip(colour * (0.35 + 0.65 * np.abs(normals @ light))[:, None], 0, 1)


def draw_figure(shown: list[dict], path: Path) -> None:
    """Six matched objects from the least to the most uncertain (evenly spaced in rank): the GT
    shape, the z = 0 mesh and the K hypotheses overlaid translucent, canonical frame."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    from rfdnet.classes import CLASS_COLORS, CLASS_NAMES
    from rfdnet.geometry.transforms import scene_to_canonical

    ranked = sorted(shown, key=lambda s: s["row"]["uncertainty"])
    picks = [ranked[round(i * (len(ranked) - 1) / 5)] for i in range(6)] if len(ranked) >= 6 else ranked
    fig = plt.figure(figsize=(3.0 * len(picks), 9.0))
    for col, item in enumerate(picks):
        row = item["row"]
        colour = np.asarray(CLASS_COLORS[row["class_id"]])

        def to_canonical(mesh, box=item["box"]):
            return scene_to_canonical(mesh.vertices, box), mesh.faces

        panels = (
            ("GT shape", [(item["gt"].vertices, item["gt"].faces, 1.0)]),
            (f"z = 0: IoU {row['iou_32']:.2f}", [(*to_canonical(item["mesh"]), 1.0)]),
            (f"{len(item['hypotheses'])} hypotheses: unc. {row['uncertainty']:.2f}",
             [(*to_canonical(h), 0.18) for h in item["hypotheses"]]),
        )
        for r, (title, meshes) in enumerate(panels):
            ax = fig.add_subplot(3, len(picks), r * len(picks) + col + 1, projection="3d")
            for vertices, faces, alpha in meshes:
                triangles = vertices[faces]
                ax.add_collection3d(Poly3DCollection(triangles, facecolors=shaded(triangles, colour), alpha=alpha,
                                                     edgecolor="none", linewidth=0))
            ax.set_xlim(-0.55, 0.55), ax.set_ylim(-0.55, 0.55), ax.set_zlim(-0.55, 0.55)
            ax.set_box_aspect((1, 1, 1))
            ax.view_init(elev=22, azim=-60)
            ax.set_axis_off()
            ax.set_title(f"{CLASS_NAMES[row['class_id']]}, {title}" if r == 0 else title, fontsize=9)
    fig.suptitle("matched test objects from the least to the most uncertain: GT shape, the z = 0 mesh, "
                 "its hypotheses overlaid (canonical frame)", fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    parser = ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--data", required=True, help="dataset root of unseen rooms (rfdnet synth)")
    parser.add_argument("--weights", default=None, help="weights file (default: the shipped weights)")
    parser.add_argument("--samples", type=int, default=8, help="shape samples K per object (default 8)")
    parser.add_argument("--max-scenes", type=int, default=None)
    parser.add_argument("--out", default=None, help="markdown page to write (default: print it)")
    parser.add_argument("--figure", default=None, help="PNG of objects and their hypotheses")
    parser.add_argument("--json", default=None, help="the per-object rows as JSON (runs/)")
    args = parser.parse_args()
    if args.samples < 2:
        raise InputError(f"--samples must be at least 2, got {args.samples}")
    data_root = Path(args.data)
    scene_ids = [s for split in ("train", "val", "test") for s in read_split(data_root, split)][:args.max_scenes]
    if not scene_ids:
        raise InputError(f"{data_root}: no scenes in its splits")
    torch.manual_seed(0)
    model = load_model(args.weights, "cpu", "fp32")
    rng = np.random.default_rng(0)
    rows, shown, plain, sampled = [], [], [], []
    for index, scene_id in enumerate(scene_ids):
        scene_rows_, p, s, scene_shown = scene_rows(model, data_root, scene_id, index, args.samples, rng)
        rows += scene_rows_
        shown += scene_shown
        plain.append(p)
        sampled.append(s)
        print(f"{scene_id}: {len(scene_rows_)} matched objects, {p:.1f} s plain, {s:.1f} s with {args.samples} samples",
              flush=True)
    if len(rows) < 10:
        raise InputError(f"only {len(rows)} matched objects: too few to measure anything")
    if args.json:
        write_text(args.json, json.dumps(rows) + "\n")
    page = report(rows, args, len(scene_ids), float(np.mean(plain)), float(np.mean(sampled)))
    if args.figure:
        draw_figure(shown, Path(args.figure))
    publish(page, args.out)


def report(rows: list[dict], args, num_scenes: int, plain: float, sampled: float) -> str:
    from rfdnet.classes import CLASS_NAMES

    error = np.array([1 - r["iou_32"] for r in rows])
    classes = np.array([r["class_id"] for r in rows])
    unc = np.array([r["uncertainty"] for r in rows])
    signals = [
        ("shape uncertainty, z ~ N(0, I) (ours)", unc),
        ("shape uncertainty, z ~ N(0, 4 I)", np.array([r["uncertainty_wide"] for r in rows])),
        ("its class's mean shape uncertainty (no per-object information)", class_means(unc, classes)),
        ("1 - detection score", 1 - np.array([r["detection_score"] for r in rows])),
        ("1 - score (detection score x mesh agreement)", 1 - np.array([r["score"] for r in rows])),
        ("mesh-to-points distance", np.array([r["mesh_distance"] for r in rows])),
    ]
    # Within a class: the signal and the error less their class means, so that a signal that only
    # knows which classes are hard scores 0.
    within = [signal - class_means(signal, classes) for _, signal in signals]
    residual_error = error - class_means(error, classes)
    overall = paired_intervals((spearman, separates_bad), [signal for _, signal in signals], error,
                               np.random.default_rng(1))
    inside = paired_intervals((spearman,), within, residual_error, np.random.default_rng(1))
    kl = np.array([r["kl"] for r in rows])  # (objects, L)
    per_dim = kl.mean(axis=0)
    active = int((per_dim > KL_ACTIVE).sum())
    command = (f"python benchmarks/bench_uncertainty.py --data {args.data} --samples {args.samples}"
               + (f" --weights {args.weights}" if args.weights else "")
               + (f" --out {args.out}" if args.out else "") + (f" --figure {args.figure}" if args.figure else ""))
    lines = [
        "# Shape uncertainty: does it tell good meshes from bad?",
        "",
        f"`{command}`",
        "",
        f"{num_scenes} unseen synthetic rooms (`{args.data}`), the {'shipped weights' if args.weights is None else args.weights}"
        f" at {RESOLUTION}^3, fp32, detection score > 0.5; {len(rows)} GT objects matched (same class, box IoU >= 0.5), "
        f"{int((error > 1 - BAD_IOU).sum())} of them with IoU@32 < {BAD_IOU}. Shape uncertainty: 1 - mean pairwise IoU "
        f"(16^3 grid) of K = {args.samples} shapes decoded from z ~ N(0, I). Error: 1 - IoU at 32^3 to the GT shape "
        f"in the canonical frame. Within a class: Spearman of the signal and the error each less its class mean. "
        f"Intervals: 95% bootstrap over objects, the same {BOOTSTRAP} resamples for every signal. "
        f"CPU: {cpu_description()}.",
        "",
        "| signal | Spearman rho with the error | AUROC, IoU < 0.5 vs the rest | Spearman within a class |",
        "| --- | --- | --- | --- |",
    ]
    for (name, _), (rho, area), (rho_in,) in zip(signals, overall, inside):
        lines.append(f"| {name} | {rho[0]:.2f} [{rho[1]:.2f}, {rho[2]:.2f}] | {area[0]:.2f} [{area[1]:.2f}, {area[2]:.2f}] "
                     f"| {rho_in[0]:.2f} [{rho_in[1]:.2f}, {rho_in[2]:.2f}] |")
    lines += ["", "Per class, shape uncertainty against the error:", "",
              "| class | objects | mean uncertainty | mean error | Spearman |", "| --- | ---: | ---: | ---: | ---: |"]
    for c in np.unique(classes):
        mine = classes == c
        rho = spearman(unc[mine], error[mine]) if mine.sum() > 2 else float("nan")
        lines.append(f"| {CLASS_NAMES[c]} | {int(mine.sum())} | {unc[mine].mean():.3f} | {error[mine].mean():.3f} | {rho:.2f} |")
    lines += [
        "",
        f"Shape uncertainty over the objects: median {np.median(unc):.3f}, 90th percentile {np.percentile(unc, 90):.3f}, "
        f"max {unc.max():.3f}. Seconds per room: {plain:.2f} without the samples, {sampled:.2f} with {args.samples} "
        f"(mean over rooms, the z = 0 meshes and the hypotheses).",
        "",
        "## What the latent carries",
        "",
        f"The latent encoder's posterior q(z | GT occupancy samples, shape code) on the matched objects: mean KL to "
        f"N(0, I) {per_dim.mean():.3f} nat per dimension over {kl.shape[1]} dimensions, {active} of them above "
        f"{KL_ACTIVE} nat (largest {per_dim.max():.3f}); per dimension, sorted: "
        + ", ".join(f"{v:.3f}" for v in np.sort(per_dim)[::-1]) + ".",
        "",
    ]
    if args.figure:
        figure = Path(args.figure).resolve()
        page_dir = Path(args.out).resolve().parent if args.out else Path.cwd()
        lines += [f"![objects and their shape hypotheses]({os.path.relpath(figure, page_dir)})", ""]
    return "\n".join(lines)


if __name__ == "__main__":
    run_script(main)
