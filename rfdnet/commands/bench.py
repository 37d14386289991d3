"""`rfdnet bench`: where the time of a prediction goes on this machine, stage by stage.

A synthetic room no training run saw (procedural furniture, seed BENCH_SEED) is scanned at the
largest point count and saved as a binary PLY. Two sweeps run the test-time pipeline on it:
- objects: the scan read and subsampled as `predict` does (the weights' num_points), the 1, 5, 10,
  20, 30 best proposals after 3D NMS meshed (fewer where NMS leaves fewer);
- points: the scan subsampled to 10K ... 160K points and fed whole, the 10 best proposals meshed.
Each stage is timed inside the pipeline (rfdnet.timing); a setting's figure is the median over
`repeats` runs, after one warm-up run of the whole pipeline. Export writes what `rfdnet infer` writes, to a temporary folder.
The decoder's GFLOP/s count its matrix products only, set against oneDNN's on the same product
shape in the same dtype, measured here (how close the decoder runs to this CPU's limit). Peak RSS
is the process's after each setting: it only grows, so a row shows the most any setting so far took.
"""

from __future__ import annotations

import dataclasses
import json
import os
import resource
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
import trimesh

from rfdnet.api import Predictor, load_model, resolve_device
from rfdnet.data.dataset import prepare_points
from rfdnet.data.io import read_points
from rfdnet.data.synth.dataset import SynthConfig, generate_scene
from rfdnet.data.synth.furniture import ProceduralSource
from rfdnet.errors import InputError
from rfdnet.fileio import atomic_output_dir, check_output_dir, write_text
from rfdnet.model.precision import cpu_description
from rfdnet.model.shape import QUERY_CHUNK
from rfdnet.ops.linear import linear
from rfdnet.pipeline import at_resolution, detect, reconstruct_scene
from rfdnet.timing import StageTimer
from rfdnet.commands.infer import write_outputs

BENCH_SEED = 7_100_001  # outside every seed range the recipe's data used
STAGES = ("read + subsample", "detector", "proposals and NMS", "shape codes", "decoder queries", "marching cubes",
          "mesh fit", "placement and scores", "export")
OBJECT_COUNTS = (1, 5, 10, 20, 30)
POINT_COUNTS = (10_000, 20_000, 40_000, 80_000, 160_000)
SWEEP_OBJECTS = 10  # proposals meshed in the points sweep


@dataclasses.dataclass
class BenchRow:
    """One setting: `seconds` per stage (median over repeats), what was measured."""

    sweep: str  # "objects" or "points"
    resolution: int
    points: int  # fed to the network
    objects: int  # meshed
    seconds: dict[str, float]
    decoder_queries: int
    decoder_gflops: float
    peak_rss_mb: float

    @property
    def total(self) -> float:
        return sum(self.seconds.values())


def decoder_flops_per_query(predictor: Predictor) -> int:
    """Multiply-adds x 2 of the folded decoder's products for one query (rfdnet.model.shape)."""
    decoder = predictor.network.decoder
    width = decoder.fc_p.out_features
    return 2 * (3 * width + len(decoder.blocks) * 2 * width * width + width)


def gemm_peak_gflops(width: int, dtype: torch.dtype, repeats: int = 20) -> float:
    """oneDNN's GFLOP/s on the decoder's product shape, (QUERY_CHUNK, width) x (width, width)."""
    x, weight = torch.randn(QUERY_CHUNK, width).to(dtype), torch.randn(width, width).to(dtype)
    linear(x, weight)
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        linear(x, weight)
        best = min(best, time.perf_counter() - start)
    return 2 * QUERY_CHUNK * width * width / best / 1e9


def _one_run(predictor: Predictor, scan: Path, max_points: int | None, num_objects: int, resolution: int,
             export_dir: Path) -> tuple[StageTimer, int]:
    """One prediction of the scan file, timed by stage -> (timer, objects meshed)."""
    network, timer = predictor.network, StageTimer()
    inference = at_resolution(predictor.inference, resolution)
    with torch.no_grad():
        with timer.stage("read + subsample"):
            cloud = read_points(scan)
            batch = prepare_points(cloud, predictor.config, max_points).to(predictor.device)
        with timer.stage("detector"):
            outputs = network.detector(batch)
        with timer.stage("proposals and NMS"):
            det = detect(outputs, network.config.detector.nms_iou, per_class=False)[0]
            det = det.select(np.arange(min(num_objects, len(det))))
        det = reconstruct_scene(network, batch, outputs, 0, det, inference, predictor.decoder_dtype, timer)
    with timer.stage("export"):
        write_outputs(export_dir, True, scan.name, cloud, det.objects(), f"bench: {len(det)} objects")
    return timer, len(det)


def _measure(predictor: Predictor, scan: Path, sweep: str, max_points: int | None, points: int, num_objects: int,
             resolution: int, repeats: int, export_dir: Path) -> BenchRow:
    runs = [_one_run(predictor, scan, max_points, num_objects, resolution, export_dir) for _ in range(repeats)]
    seconds = {name: statistics.median(t.seconds.get(name, 0.0) for t, _ in runs) for name in STAGES}
    queries = runs[0][0].counts.get("decoder queries", 0)
    achieved = queries * decoder_flops_per_query(predictor) / max(seconds["decoder queries"], 1e-9) / 1e9
    return BenchRow(sweep, resolution, points, runs[0][1], seconds, queries, achieved,
                    resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)


def run_bench(out: str | os.PathLike, weights: str | os.PathLike | None = None, resolutions: tuple[int, ...] = (64,),
              repeats: int = 1, device: str = "cpu", precision: str = "auto", force: bool = False,
              command: str = "rfdnet bench", object_counts: tuple[int, ...] = OBJECT_COUNTS,
              point_counts: tuple[int, ...] = POINT_COUNTS) -> list[BenchRow]:
    """Both sweeps at each mesh resolution; writes folder `out` (report.md, bench.json, objects.png,
    points.png) whole or not at all, prints the report. -> the rows."""
    if repeats < 1:
        raise InputError(f"--repeats must be at least 1, got {repeats}")
    check_output_dir(out, force)
    predictor = load_model(weights, resolve_device(device), precision)
    for resolution in resolutions:
        at_resolution(predictor.inference, resolution)  # refuses a grid the weights cannot make
    scene, _, _ = generate_scene(0, SynthConfig(num_scenes=1, seed=BENCH_SEED, num_points=max(point_counts)),
                                 ProceduralSource())
    width = predictor.network.decoder.fc_p.out_features
    peak = gemm_peak_gflops(width, predictor.decoder_dtype)
    rows: list[BenchRow] = []
    with tempfile.TemporaryDirectory() as tmp:
        scan = Path(tmp) / "room.ply"
        # A random order, so that each sweep's subsample is a uniform one of the whole scan.
        trimesh.PointCloud(np.random.default_rng(0).permutation(scene.points)).export(scan)
        export_dir = Path(tmp) / "export"
        _one_run(predictor, scan, None, max(object_counts), max(resolutions), export_dir)  # warm-up, once
        for resolution in resolutions:
            for n in object_counts:
                rows.append(_measure(predictor, scan, "objects", None, predictor.config.data.num_points, n,
                                     resolution, repeats, export_dir))
                print(_row_line(rows[-1]), flush=True)
            for count in point_counts:
                rows.append(_measure(predictor, scan, "points", count, count, SWEEP_OBJECTS, resolution, repeats,
                                     export_dir))
                print(_row_line(rows[-1]), flush=True)
    report = bench_report(rows, command, predictor, peak, repeats)
    with atomic_output_dir(out, force) as tmp:
        write_text(tmp / "report.md", report)
        write_text(tmp / "bench.json", json.dumps({
            "cpu": cpu_description(), "cores": os.cpu_count(), "threads": torch.get_num_threads(),
            "torch": torch.__version__, "precision": predictor.precision, "gemm_peak_gflops": peak,
            "rows": [dataclasses.asdict(r) for r in rows]}, indent=1))
        plot_sweep(rows, "objects", "objects meshed", tmp / "objects.png")
        plot_sweep(rows, "points", "points fed to the network", tmp / "points.png")
    print(report)
    return rows


def _row_line(row: BenchRow) -> str:
    return (f"{row.sweep:<7} {row.resolution:>3}^3 {row.points:>7,} points {row.objects:>3} objects "
            f"{row.total:7.3f} s")


def bench_report(rows: list[BenchRow], command: str, predictor: Predictor, peak: float, repeats: int) -> str:
    """The markdown page of a bench: one table per sweep and resolution, seconds per stage."""
    lines = [
        "# Where the time of a prediction goes",
        "",
        f"`{command}` on {cpu_description()}, {os.cpu_count()} cores, torch {torch.__version__} "
        f"({torch.get_num_threads()} threads), decoder {predictor.precision}.",
        "",
        f"A synthetic room (seed {BENCH_SEED}), seconds per stage, median of {repeats} run(s) after one warm-up "
        f"(`rfdnet/commands/bench.py` says how). oneDNN's {predictor.precision} product of the decoder's shape "
        f"runs at {peak:.0f} GFLOP/s here; `decoder` is the share of that the decoder's products reach.",
    ]
    short = {"read + subsample": "read", "proposals and NMS": "NMS", "decoder queries": "decoder s",
             "marching cubes": "march. cubes", "placement and scores": "place, score"}
    for sweep, key in (("objects", "objects"), ("points", "points")):
        for resolution in sorted({r.resolution for r in rows}):
            chosen = [r for r in rows if r.sweep == sweep and r.resolution == resolution]
            if not chosen:
                continue
            lead = ("objects meshed, " + f"{chosen[0].points:,} points" if sweep == "objects"
                    else f"points fed, {SWEEP_OBJECTS} best proposals meshed")
            lines += ["", f"## {resolution}³ meshes against {lead}", "",
                      "| " + key + " | " + " | ".join(short.get(s, s) for s in STAGES)
                      + " | total s | queries | decoder | peak RSS MB |",
                      "|---:" * (len(STAGES) + 5) + "|"]
            for r in chosen:
                value = r.objects if sweep == "objects" else f"{r.points:,}"
                lines.append(f"| {value} | " + " | ".join(f"{r.seconds[s]:.3f}" for s in STAGES)
                             + f" | {r.total:.3f} | {r.decoder_queries:,} | {r.decoder_gflops / peak:.0%} "
                             f"| {r.peak_rss_mb:.0f} |")
    return "\n".join(lines) + "\n"


def plot_sweep(rows: list[BenchRow], sweep: str, xlabel: str, path: Path) -> None:
    """Stacked seconds per stage against the sweep's variable, one panel per resolution."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    resolutions = sorted({r.resolution for r in rows if r.sweep == sweep})
    fig, axes = plt.subplots(1, len(resolutions), figsize=(6 * len(resolutions), 4), squeeze=False)
    for ax, resolution in zip(axes[0], resolutions):
        chosen = [r for r in rows if r.sweep == sweep and r.resolution == resolution]
        x = [r.objects if sweep == "objects" else r.points for r in chosen]
        ax.stackplot(x, [[r.seconds[s] for r in chosen] for s in STAGES], labels=STAGES)
        ax.set(xlabel=xlabel, ylabel="seconds", title=f"{resolution}³ meshes")
        if sweep == "points":
            ax.set_xscale("log")
    axes[0][-1].legend(loc="upper left", fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
