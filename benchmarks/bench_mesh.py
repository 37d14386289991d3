"""Mesh extraction per object at 32 / 64 / 128^3: MISE and tracked MISE against the dense grid;
then the simplified meshes that `rfdnet infer` and `rfdnet demo` write against the full ones.

    python benchmarks/bench_mesh.py --weights W --data DIR [--scenes 2] [--rooms 2] [--report docs/results/mesh.md]
    python benchmarks/bench_mesh.py --only mise --weights W --data DIR [--scenes 2]   # one section, the other kept
    python benchmarks/bench_mesh.py --only simplify --weights W [--rooms 2]

The objects are a trained model's detections (score > 0.5) in the first test scenes of DIR, so the
occupancy fields are real ones, not analytic stand-ins. Per resolution: seconds per object and
occupancy queries per object of MISE (from 32^3), of tracked MISE (from 16^3,
rfdnet.mesh.mise.tracked_grid) and of evaluating every grid point, and the IoU of each grid's
occupied points (p above the level) against the dense grid's. Then, on CPUs with bfloat16
instructions, the decoder in bfloat16 (`rfdnet.model.precision`) against float32, both by MISE:
seconds, the grid IoU, and how far apart the two meshes are.

Simplification (rfdnet.mesh.simplify): the demo room (rfdnet demo's seed) and --rooms - 1 further
synthetic rooms through the weights at 128^3 (objects with detection scores above 0.5, as `rfdnet
infer` writes them), each full mesh simplified to within each of ERRORS_MM: faces, seconds, the
Hausdorff distance measured afresh (other samples, exact point-to-face distances above half the
bound), watertightness, and the occupancy IoU at 32^3 of the simplified solid against the full one
in the object's canonical frame (rfdnet.eval.reconstruction.voxel_iou, the paper's IoU). Then the
demo room's viewer.html and scene.glb, written from the full meshes and from the default's.
"""

from __future__ import annotations

import dataclasses
import os
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from scipy.spatial import cKDTree

from rfdnet.api import DEFAULT_MESH_ERROR_MM, DEFAULT_SCORE_THRESHOLD, load_model
from rfdnet.commands.demo import DEMO_POINTS, DEMO_SEED
from rfdnet.commands.infer import write_outputs
from rfdnet.classes import CLASS_NAMES
from rfdnet.data.dataset import prepare_points
from rfdnet.data.scene import load_scene, read_split, scene_path
from rfdnet.data.synth.dataset import SynthConfig, generate_scene
from rfdnet.data.synth.furniture import ProceduralSource
from rfdnet.errors import ArgumentParser, InputError, run_script
from rfdnet.model.precision import cpu_description, cpu_flags
from rfdnet.fileio import write_text
from rfdnet.eval.reconstruction import voxel_iou
from rfdnet.geometry.transforms import QUERY_BOUND, canonical_mesh
from rfdnet.mesh.mise import TRACKING_BAND, dense_grid, grid_to_mesh, mise_grid, tracked_grid
from rfdnet.mesh.simplify import is_closed, surface_gap as hausdorff_gap
from rfdnet.pipeline import detect, mesh_levels, shape_codes, simplified
from rfdnet.weights import load_weights

SURFACE_SAMPLES = 20_000
ERRORS_MM = (5.0, 10.0)
ROOM_SEEDS = (DEMO_SEED, 7_200_001, 7_200_002, 7_200_003)  # the demo's, then seeds no training run used
SIMPLIFY_HEADING = "## Simplified meshes against the full ones"

def grid_ious(a: torch.Tensor, b: torch.Tensor) -> list[float]:
    """Per object, IoU of the occupied points (logit > 0: above the object's iso-level, the fields
    being shifted by it) of two (n, R+1, R+1, R+1) grids."""
    a, b = a.flatten(1) > 0, b.flatten(1) > 0
    inter, union = (a & b).sum(1).float(), (a | b).sum(1).float()
    return [float(i / u) for i, u in zip(inter, union) if u > 0]


def surface_gap(a, b, seed: int = 0) -> float:
    """Mean symmetric distance between samples of two canonical meshes' surfaces (Chamfer-L1 / 2),
    box units. Of a mesh against itself with another seed, it is the sampling's own noise."""
    if a.is_empty or b.is_empty:
        return float("nan")
    pa, pb = a.sample(SURFACE_SAMPLES, seed=seed), b.sample(SURFACE_SAMPLES, seed=seed + 1)
    return 0.5 * float(cKDTree(pb).query(pa)[0].mean() + cKDTree(pa).query(pb)[0].mean())


def timed(fn):
    start = time.perf_counter()
    value = fn()
    return value, time.perf_counter() - start


def simplification_section(weights: str, rooms: int, command: str) -> list[str]:
    """The simplification benchmark (module docstring) -> its markdown lines."""
    model = load_model(weights)
    rows = {e: [] for e in ERRORS_MM}  # per error: (faces in, faces out, seconds, gap m, closed kept, iou)
    sizes = {}
    for seed in ROOM_SEEDS[:rooms]:
        scene, _, _ = generate_scene(0, SynthConfig(num_scenes=1, seed=seed, num_points=DEMO_POINTS), ProceduralSource())
        objects = [o for o in model.predict(scene.points, mesh_error_mm=0.0) if o.mesh is not None]
        print(f"room {seed}: {len(objects)} meshes", flush=True)
        for error in ERRORS_MM:
            done = []
            for obj in objects:
                (mesh, seconds) = timed(lambda: simplified(obj.mesh, error / 1000))
                gap = hausdorff_gap(obj.mesh.vertices, obj.mesh.faces, mesh.vertices, mesh.faces, limit=error / 2000,
                                    spacing=0.001)
                closed = is_closed(mesh.vertices, mesh.faces) or not is_closed(obj.mesh.vertices, obj.mesh.faces)
                iou = voxel_iou(canonical_mesh(mesh, obj.box), canonical_mesh(obj.mesh, obj.box), 32)
                rows[error].append((len(obj.mesh.faces), len(mesh.faces), seconds, gap, closed, iou))
                done.append(dataclasses.replace(obj, mesh=mesh))
            print(error, rows[error][-len(objects):], flush=True)
            if seed == DEMO_SEED and error == DEFAULT_MESH_ERROR_MM:
                for name, chosen in (("full", objects), ("simplified", done)):
                    with tempfile.TemporaryDirectory() as folder:
                        write_outputs(Path(folder) / "out", False, "demo room", scene.points, chosen, "bench")
                        sizes[name] = {f: (Path(folder) / "out" / f).stat().st_size for f in ("viewer.html", "scene.glb")}
    count = len(rows[ERRORS_MM[0]])
    lines = [
        "",
        SIMPLIFY_HEADING,
        "",
        f"`{command}`: {count} meshes, the objects above detection score {DEFAULT_SCORE_THRESHOLD} of {rooms} synthetic "
        f"rooms (the demo room, seed {DEMO_SEED}, and room seeds {', '.join(map(str, ROOM_SEEDS[1:rooms]))}) at 128³, "
        "each simplified to within each error bound (`--mesh-error-mm`, rfdnet.mesh.simplify). Measured error: the "
        "Hausdorff distance of the two surfaces measured afresh (their vertices and random surface points, "
        "other samples than the check in simplify); watertight: the simplified mesh is where the full one was. "
        "IoU@32: occupancy IoU at 32³ of the simplified solid against the full one in the object's canonical frame "
        f"(`voxel_iou`, as reconstruction IoU is measured). Seconds per mesh on {cpu_description()}.",
        "",
        "| bound | faces per mesh (full → simplified) | fewer faces | measured error mean / max | watertight "
        "| IoU@32 mean | IoU@32 min | s / mesh |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for error in ERRORS_MM:
        full, out, seconds, gaps, closed, ious = (np.array(c, dtype=np.float64) for c in zip(*rows[error]))
        mark = " (default)" if error == DEFAULT_MESH_ERROR_MM else ""
        lines.append(f"| {error:g} mm{mark} | {full.mean():,.0f} → {out.mean():,.0f} | {full.sum() / out.sum():.1f}× | "
                     f"{1000 * gaps.mean():.2f} / {1000 * gaps.max():.2f} mm | {int(closed.sum())} of {len(closed)} | "
                     f"{ious.mean():.4f} | {ious.min():.4f} | {seconds.mean():.2f} |")
    if sizes:
        lines += [
            "",
            f"The demo room's files from the same predictions, full meshes and simplified to {DEFAULT_MESH_ERROR_MM:g} mm "
            "(viewer.html with the vendored plotly.js gl3d bundle, the scan thinned to a point per 2 cm):",
            "",
            "| meshes | viewer.html | scene.glb |",
            "|---|---:|---:|",
        ] + [f"| {name} | {s['viewer.html'] / 1e6:.1f} MB | {s['scene.glb'] / 1e6:.1f} MB |" for name, s in sizes.items()]
    return lines


def main() -> None:
    parser = ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--weights", required=True)
    parser.add_argument("--data", default=None, help="dataset root of the MISE part's test scenes")
    parser.add_argument("--scenes", type=int, default=2)
    parser.add_argument("--rooms", type=int, default=2, help="synthetic rooms of the simplification part")
    parser.add_argument("--only", choices=("mise", "simplify"), default=None,
                        help="run one part and keep the report's other section")
    parser.add_argument("--report", default="docs/results/mesh.md")
    args = parser.parse_args()
    kept = Path(args.report).read_text() if args.only and Path(args.report).is_file() else ""
    mise_lines, _, simplify_text = kept.partition("\n" + SIMPLIFY_HEADING + "\n")
    if args.only != "mise":
        command = f"python benchmarks/bench_mesh.py --only simplify --weights {args.weights} --rooms {args.rooms}"
        simplify_text = "\n".join(simplification_section(args.weights, args.rooms, command)[2:]) + "\n"
    if args.only != "simplify":
        if args.data is None:
            raise InputError("the MISE part needs --data (or --only simplify)")
        mise_lines = mise_section(args)
    write_text(args.report, mise_lines.rstrip("\n") + "\n\n" + SIMPLIFY_HEADING + "\n\n" + simplify_text.lstrip("\n"))
    print(f"wrote {args.report}")


def mise_section(args) -> str:
    """The extraction benchmark (module docstring) -> its markdown text."""
    network = load_weights(args.weights).eval()
    sc, inference = network.config.shape, network.config.inference
    # bfloat16 runs where the CPU has the instructions; elsewhere oneDNN emulates it, far slower.
    with_bf16 = bool({"amx_bf16", "avx512_bf16"} & cpu_flags())

    fields, low_fields = [], []  # (field fn, number of objects), float32 and bfloat16 decoder
    for index, scene_id in enumerate(read_split(args.data, "test")[:args.scenes]):
        points = prepare_points(load_scene(scene_path(args.data, scene_id)).points, network.config, seed=index)
        with torch.no_grad():
            out = network.detector(points)
            proposals = detect(out, nms_iou=network.config.detector.nms_iou, per_class=False,
                               score_threshold=DEFAULT_SCORE_THRESHOLD)[0].proposals
            if len(proposals):
                # As rfdnet.pipeline.reconstruct does: each object's iso-level (that of its class) moved to logit 0.
                levels = mesh_levels(out["sem_cls_scores"][0], proposals, inference)
                _, encoded = shape_codes(network, points, out, 0, proposals)
                for dtype, group in ((torch.float32, fields), (torch.bfloat16, low_fields)):
                    field = network.decoder_field(encoded["code"][0], dtype)
                    group.append((lambda p, o, field=field, levels=levels: field(p, o) - levels[o], len(proposals)))
    objects = sum(n for _, n in fields)
    if not objects:
        raise InputError("no detections above the score threshold in these scenes")

    def extract(fn, n: int, steps: int, method: str = "mise"):
        """MISE or tracked MISE, then marching cubes as extract_meshes does. -> (grid, queries, meshes), seconds."""
        def run():
            if method == "tracked":
                grid, queries = tracked_grid(fn, n, inference.mesh_resolution0 // 2, steps + 1)
            else:
                grid, queries = mise_grid(fn, n, inference.mesh_resolution0, steps)
            return grid, queries, [grid_to_mesh(v) for v in grid.numpy()]
        return timed(run)

    rows, low_rows = [], []
    for steps in range(3):
        resolution = inference.mesh_resolution0 * 2**steps
        mise_s = dense_s = mise_q = dense_q = low_s = tracked_s = tracked_q = 0.0
        ious, tracked_ious, low_ious, gaps, floors = [], [], [], [], []
        for (field, n), (low_field, _) in zip(fields, low_fields):
            (mise, queries, meshes), seconds = extract(field, n, steps)
            mise_s, mise_q = mise_s + seconds, mise_q + queries
            (tracked, queries, _), seconds = extract(field, n, steps, "tracked")
            tracked_s, tracked_q = tracked_s + seconds, tracked_q + queries
            (grid, queries), seconds = timed(lambda: dense_grid(field, n, resolution))
            _, mc_seconds = timed(lambda: [grid_to_mesh(v) for v in grid.numpy()])
            dense_s, dense_q = dense_s + seconds + mc_seconds, dense_q + queries
            ious += grid_ious(mise, grid)
            tracked_ious += grid_ious(tracked, grid)
            if with_bf16:
                (low, _, low_meshes), seconds = extract(low_field, n, steps)
                low_s += seconds
                low_ious += grid_ious(low, mise)
                gaps += [surface_gap(a, b) for a, b in zip(low_meshes, meshes)]
                floors += [surface_gap(b, b) for b in meshes]
        rows.append((resolution, dense_s / objects, dense_q / objects, mise_s / objects, mise_q / objects,
                     np.mean(ious), np.min(ious), tracked_s / objects, tracked_q / objects, np.mean(tracked_ious),
                     np.min(tracked_ious)))
        print(rows[-1], flush=True)
        if with_bf16:
            cell = 2 * QUERY_BOUND / resolution
            low_rows.append((resolution, mise_s / objects, low_s / objects, float(np.mean(low_ious)),
                             float(np.min(low_ious)), float(np.nanmean(gaps)) / cell, float(np.nanmax(gaps)) / cell,
                             float(np.nanmean(floors)) / cell))
            print(low_rows[-1], flush=True)

    lines = [
        "# Mesh extraction: MISE and tracked MISE against the dense grid; simplified meshes against the full ones",
        "",
        f"`python benchmarks/bench_mesh.py --only mise --weights {args.weights} --data {args.data} --scenes {args.scenes}` "
        f"on {cpu_description()}, {os.cpu_count()} cores, torch {torch.__version__} ({torch.get_num_threads()} threads).",
        "",
        f"{objects} objects: the detections scoring above {DEFAULT_SCORE_THRESHOLD} in the first {args.scenes} "
        f"test scenes, all objects of a scene extracted together (decoder width {sc.decoder_width}, "
        f"{sc.decoder_blocks} CBN blocks, folded eval path, float32), each at the weights' iso-level of its class "
        f"({', '.join(f'{n} {t}' for n, t in zip(CLASS_NAMES, inference.class_thresholds()))}). "
        f"MISE (Occupancy Networks', the paper's) starts from {inference.mesh_resolution0}³; tracked MISE "
        f"(`rfdnet.mesh.mise.tracked_grid`, ours, `mesh_extraction: tracked`) from {inference.mesh_resolution0 // 2}³ and "
        "evaluates only the corners of the cells the surface crosses, looking into cells whose corners come within "
        f"{TRACKING_BAND:g} logits of the level at every step but the last. Seconds include marching cubes; they "
        "move by 10-20% between runs on a shared machine (`docs/results/speed.md` times whole predictions). IoU: the "
        "occupied points (above the level) of each grid against those of the dense grid, per object.",
        "",
        "| grid | dense s / object | dense queries / object | MISE s / object | MISE queries / object | MISE IoU mean "
        "| MISE IoU min | tracked s / object | tracked queries / object | fewer than MISE | tracked IoU mean "
        "| tracked IoU min |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for resolution, ds, dq, ms, mq, iou, iou_min, ts, tq, tiou, tiou_min in rows:
        lines.append(f"| {resolution}³ | {ds:.3f} | {dq:,.0f} | {ms:.3f} | {mq:,.0f} | {iou:.4f} | {iou_min:.4f} "
                     f"| {ts:.3f} | {tq:,.0f} | {mq / tq:.2f}× | {tiou:.4f} | {tiou_min:.4f} |")
    lines += ["", "## bfloat16 decoder against float32", ""]
    if not with_bf16:
        return "\n".join(lines + [f"Not measured: {cpu_description()} has no bfloat16 instructions, where oneDNN "
                                  "emulates them (the `auto` precision takes float32 there).", ""])
    lines += [
        "Both by MISE, marching cubes included (the float32 column is the MISE column above). Grid IoU "
        "as above, of the bfloat16 grid against the float32 "
        "one. Surface gap: the mean distance between the two meshes' surfaces (half the symmetric "
        f"Chamfer-L1 of {SURFACE_SAMPLES:,} samples each), in grid cells of that resolution, per object; "
        "sampling floor: the same measure of each float32 mesh against itself, sampled anew.",
        "",
        "| grid | float32 s / object | bfloat16 s / object | speed-up | IoU mean | IoU min | gap mean, cells "
        "| gap max, cells | sampling floor, cells |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for resolution, fs, bs, iou, iou_min, gap, gap_max, floor in low_rows:
        lines.append(f"| {resolution}³ | {fs:.3f} | {bs:.3f} | {fs / bs:.2f}× | {iou:.4f} | {iou_min:.4f} | "
                     f"{gap:.3f} | {gap_max:.3f} | {floor:.3f} |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    run_script(main)
