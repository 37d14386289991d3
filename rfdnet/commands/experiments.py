"""`rfdnet experiments paper`: the paper's analysis experiments trained and scored from scratch.

    rfdnet experiments paper --scale cpu --out runs/paper [--shape-library data/cad_lib40]
    rfdnet experiments paper --scale paper --out runs/paper --nproc-per-node 8 --device cuda

One grid answers Tables 1-7 of the paper (paper_tables.py writes the page). Per seed it trains:

- a detector per backbone (Table 4) and, for VoteNet, per input point count (Table 5): the
  detection stage from random weights;
- from each detector, the whole network end to end ("w/ joint", the joint stage); for VoteNet also
  the shape branch on the frozen detector ("w/o joint", the completion stage, as many epochs). The
  other backbones' "w/o joint" detection (Table 4) is their detector's own, scored as it is;
- the joint stage again for N_d in {5, 30} (Table 6) and for skip propagation c1, c2, c3 (Table 7).

Every run is the paper's method at the scale's sizes (configs/experiments/<scale>.yaml names the
network config); each is scored with `rfdnet evaluate`'s pipeline and `--method paper` on the test
rooms: VOC07 11-point AP, the reference's completion voxel (z-extent / 46), its last epoch (no
selection on validation). A run killed part way resumes from its last.pt when the command runs
again; finished runs (their weights files) and scored cells are kept, so an interrupted grid goes
on where it stopped.
With --nproc-per-node N every training run is `torchrun --standalone --nproc_per_node N -m
rfdnet.cli train ...` (DDP, gloo on CPU, nccl on CUDA); the runner itself stays one process.
"""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from rfdnet.config import RfDNetConfig, load_config, read_config, save_config
from rfdnet.errors import InputError
from rfdnet.fileio import write_text

SCALES_DIR = Path(__file__).resolve().parents[2] / "configs" / "experiments"
BACKBONE_ORDER = ("votenet", "boxnet", "mlcvnet", "votenet_dgcnn")
DROPOUTS = (5, 10, 30)                                    # Table 6's N_d
SKIPS = ("features", "points", "no_denoiser", "full")    # Table 7: c1, c2, c3, Full
DEFAULT_DROPOUT, DEFAULT_SKIP = 10, "full"                # the paper's network
SEED_BASE = 31_000_000                                    # the grid's rooms: seed SEED_BASE + data_seed


@dataclass
class GridScale:
    """The sizes a grid runs at (configs/experiments/<name>.yaml)."""

    network: str                                       # the model config of every run, relative to the YAML
    rooms: tuple[int, int, int] = (192, 16, 24)         # train, val, test
    points: tuple[int, int, int] = (20_000, 40_000, 80_000)   # Table 5; the last is every other run's
    seeds: tuple[int, ...] = (0, 1)
    detection_epochs: int = 240
    shape_epochs: int = 240                            # completion and joint alike
    batch_size: int = 8
    num_workers: int = 4
    resolution: int = 128                              # mesh grid at scoring
    data_seed: int = 0

    def __post_init__(self) -> None:
        if len(self.seeds) < 1 or len(set(self.seeds)) != len(self.seeds):
            raise InputError(f"experiments: seeds must be distinct, got {list(self.seeds)}")
        if min(self.rooms) < 1 or min(self.points) < 1 or any(a >= b for a, b in zip(self.points, self.points[1:])):
            raise InputError("experiments: rooms must be >= 1 each and points strictly increasing")
        if min(self.detection_epochs, self.shape_epochs, self.batch_size, self.resolution) < 1:
            raise InputError("experiments: epochs, batch_size and resolution must be >= 1")
        if self.num_workers < 0:
            raise InputError(f"experiments: num_workers must be >= 0, got {self.num_workers}")


def load_scale(name: str) -> tuple[GridScale, RfDNetConfig, Path]:
    """A scale by name (configs/experiments/NAME.yaml) or path -> it, its network config, its file."""
    path = Path(name) if name.endswith((".yaml", ".yml")) else SCALES_DIR / f"{name}.yaml"
    if not path.is_file():
        known = ", ".join(sorted(p.stem for p in SCALES_DIR.glob("*.yaml") if not p.stem.endswith("-network")))
        raise InputError(f"unknown scale {name!r}; choose one of {known} or give a YAML file")
    scale = read_config(GridScale, path)
    return scale, load_config(path.parent / scale.network), path


@dataclass(frozen=True)
class Run:
    """One training run of the grid; `init` names the run it starts from."""

    name: str
    stage: str
    backbone: str
    points: int
    seed: int
    dropout: int = DEFAULT_DROPOUT
    skip: str = DEFAULT_SKIP
    init: str | None = None

    def config(self, base: RfDNetConfig, scale: GridScale) -> RfDNetConfig:
        epochs = scale.detection_epochs if self.stage == "detection" else scale.shape_epochs
        return dataclasses.replace(
            base,
            detector=dataclasses.replace(base.detector, backbone=self.backbone),
            data=dataclasses.replace(base.data, num_points=self.points),
            shape=dataclasses.replace(base.shape, num_proposals=self.dropout, skip_propagation=self.skip),
            # The paper halves the rate every 80 of its 240 epochs: every third of each run here.
            train=dataclasses.replace(base.train, epochs=epochs, val_every=epochs, seed=self.seed,
                                      batch_size=scale.batch_size, lr_step_epochs=max(1, round(epochs / 3)),
                                      num_workers=scale.num_workers))


@dataclass(frozen=True)
class Cell:
    """A scored model (a run's last epoch) and the tables that read it."""

    run: Run
    tables: tuple[str, ...]


def plan(scale: GridScale) -> tuple[list[Run], list[Cell]]:
    """Every run of the grid (each after the run it starts from) and every scored cell."""
    runs: dict[str, Run] = {}
    cells: dict[str, list[str]] = {}
    full = scale.points[-1]

    def add(run: Run, *tables: str) -> None:
        runs.setdefault(run.name, run)
        if tables:
            cells.setdefault(run.name, []).extend(tables)

    for seed in scale.seeds:
        detectors = [(b, full) for b in BACKBONE_ORDER] + [("votenet", p) for p in scale.points[:-1]]
        for backbone, points in detectors:
            add(Run(run_name("detection", backbone, points, seed), "detection", backbone, points, seed))

        def shape_run(stage: str, backbone: str, points: int, dropout: int = DEFAULT_DROPOUT,
                      skip: str = DEFAULT_SKIP) -> Run:
            return Run(run_name(stage, backbone, points, seed, dropout, skip), stage, backbone, points, seed,
                       dropout, skip, init=run_name("detection", backbone, points, seed))

        for backbone in BACKBONE_ORDER:
            if backbone == "votenet":
                add(shape_run("completion", backbone, full), "t1", "t2", "t3", "t4")
                add(shape_run("joint", backbone, full), "t1", "t2", "t3", "t4", "t5", "t6", "t7")
            else:
                add(runs[run_name("detection", backbone, full, seed)], "t4")
                add(shape_run("joint", backbone, full), "t4")
        for points in scale.points[:-1]:
            add(shape_run("joint", "votenet", points), "t5")
        for dropout in DROPOUTS:
            if dropout != DEFAULT_DROPOUT:
                add(shape_run("joint", "votenet", full, dropout=dropout), "t6")
        for skip in SKIPS:
            if skip != DEFAULT_SKIP:
                add(shape_run("joint", "votenet", full, skip=skip), "t7")
    return list(runs.values()), [Cell(runs[name], tuple(tables)) for name, tables in cells.items()]


def run_name(stage: str, backbone: str, points: int, seed: int | None, dropout: int = DEFAULT_DROPOUT,
             skip: str = DEFAULT_SKIP) -> str:
    """A run's name, e.g. "joint-votenet-20k-nd10-full-s0"; seed None: the cell over seeds."""
    count = f"{points // 1000}k" if points % 1000 == 0 else str(points)
    name = f"det-{backbone}-{count}" if stage == "detection" else f"{stage}-{backbone}-{count}-nd{dropout}-{skip}"
    return name if seed is None else f"{name}-s{seed}"


@dataclass
class GridPaths:
    out: Path

    @property
    def data(self) -> Path:
        return self.out / "data"

    def run_dir(self, name: str) -> Path:
        return self.out / "runs" / name

    def done(self, name: str) -> Path:
        return self.out / "done" / f"{name}.json"

    def config(self, name: str) -> Path:
        return self.out / "configs" / f"{name}.yaml"

    def weights(self, name: str) -> Path:
        return self.out / "weights" / f"{name}.safetensors"

    def score(self, name: str) -> Path:
        return self.out / "scores" / f"{name}.json"


@dataclass
class GridReport:
    """What run_grid did: runs trained and cells scored this time, and all that are done."""

    trained: list[str] = field(default_factory=list)
    scored: list[str] = field(default_factory=list)
    done_runs: int = 0
    total_runs: int = 0
    done_cells: int = 0
    total_cells: int = 0


def select(runs: list[Run], cells: list[Cell], only: str | None) -> tuple[list[Run], list[Cell]]:
    """The cells whose run name contains `only` (a substring; None: all), and the runs they need."""
    if only is None:
        return runs, cells
    cells = [c for c in cells if only in c.run.name]
    if not cells:
        raise InputError(f"--only {only!r} matches no cell of the grid")
    need = {c.run.name for c in cells} | {c.run.init for c in cells if c.run.init}
    return [r for r in runs if r.name in need], cells


def run_grid(scale_name: str, out: str | os.PathLike, *, shape_library: str | None = None, only: str | None = None,
             nproc_per_node: int = 1, device: str | None = None, page: str | os.PathLike | None = None,
             command: str = "") -> GridReport:
    """Train and score every run of the grid under `out` that is not done yet, then write `page`."""
    from rfdnet.commands.paper_tables import check_page, write_page

    scale, base, scale_path = load_scale(scale_name)
    if page is not None:
        check_page(Path(page))
    if nproc_per_node < 1:
        raise InputError(f"--nproc-per-node must be >= 1, got {nproc_per_node}")
    paths = GridPaths(Path(out))
    runs, cells = select(*plan(scale), only)
    _open_grid_folder(paths, scale, base, shape_library)
    report = GridReport(total_runs=len(runs), total_cells=len(cells))
    for run in runs:
        if not paths.done(run.name).is_file():
            _train(run, run.config(base, scale), paths, nproc_per_node, device)
            report.trained.append(run.name)
    for cell in cells:
        if _score(cell.run, paths, scale, device):
            report.scored.append(cell.run.name)
    if only is None:
        report.scored += score_shipped(paths, scale, device)
    report.done_runs = sum(paths.done(r.name).is_file() for r in runs)
    report.done_cells = sum(paths.score(c.run.name).is_file() for c in cells)
    if page is not None:
        write_page(page, scale, scale_path, plan(scale)[1], paths, command)
    return report


@dataclass
class RunEstimate:
    run: str
    step_seconds: float      # median of the timed steps
    steps: int               # the run's optimiser steps (epochs x steps per epoch)

    @property
    def hours(self) -> float:
        return self.step_seconds * self.steps / 3600


def estimate_grid(scale_name: str, out: str | os.PathLike, *, shape_library: str | None = None,
                  steps: int = 3) -> list[RunEstimate]:
    """Time `steps` training steps (after one more to warm up) of each run of one seed on the grid's
    rooms, and its whole run at that pace: training only, on this machine, in this process."""
    import math
    import statistics

    import torch

    from rfdnet.data.dataset import SceneDataset, collate, mean_sizes_from_split
    from rfdnet.train.trainer import Stage, build_model, parameter_groups, scene_dataset_args, seed_everything, train_step

    scale, base, scale_path = load_scale(scale_name)
    paths = GridPaths(Path(out))
    _open_grid_folder(paths, scale, base, shape_library)
    runs, _ = plan(dataclasses.replace(scale, seeds=scale.seeds[:1]))
    mean_sizes = mean_sizes_from_split(paths.data, "train")
    per_epoch = math.ceil(scale.rooms[0] / scale.batch_size)
    estimates = []
    for run in runs:
        config, stage = run.config(base, scale), Stage.parse(run.stage)
        seed_everything(run.seed)
        model = build_model(stage, config, mean_sizes)
        optimizer = torch.optim.Adam(parameter_groups(model, stage, config))
        dataset = SceneDataset(paths.data, "train", augment=config.data.augment,
                               **scene_dataset_args(config, stage, mean_sizes))
        model.train()
        seconds = []
        for k in range(steps + 1):
            batch = collate([dataset[(k * scale.batch_size + j) % len(dataset)] for j in range(scale.batch_size)])
            start = time.perf_counter()
            train_step(model, batch, optimizer, stage, config)
            seconds.append(time.perf_counter() - start)
        epochs = config.train.epochs
        estimates.append(RunEstimate(run.name, statistics.median(seconds[1:]), epochs * per_epoch))
    return estimates


def _open_grid_folder(paths: GridPaths, scale: GridScale, base: RfDNetConfig, shape_library: str | None) -> None:
    """A grid folder holds one grid: the scale, network and library it was started with, or nothing
    yet. Its rooms are made (or finished) here; the folder is claimed once they exist."""
    from rfdnet.config import config_to_dict

    if paths.out.exists() and not paths.out.is_dir():
        raise InputError(f"{paths.out}: a file; --out takes a grid folder")
    if shape_library is not None and not Path(shape_library).is_dir():
        raise InputError(f"{shape_library}: no such shape library")
    marker = paths.out / "grid.json"
    record = json.loads(json.dumps({"scale": dataclasses.asdict(scale), "network": config_to_dict(base),
                                    "shape_library": shape_library}))
    if marker.is_file():
        try:
            old = json.loads(marker.read_text())
        except ValueError:
            raise InputError(f"{marker}: unreadable; choose another --out") from None
        if old != record:
            raise InputError(f"{paths.out} holds a grid of another scale, network or shape library; "
                             "choose another --out")
    elif paths.out.exists() and any(p.name != paths.data.name for p in paths.out.iterdir()):
        # Rooms alone are a start cut short before its claim: the synth step resumes or refuses them.
        raise InputError(f"{paths.out}: not empty and not a grid of `rfdnet experiments`; choose another --out")
    _make_rooms(paths, scale, shape_library)
    if not marker.is_file():
        write_text(marker, json.dumps(record, indent=1) + "\n")


def _make_rooms(paths: GridPaths, scale: GridScale, shape_library: str | None) -> None:
    """The grid's rooms, at its largest point count (each run subsamples to its own); resumable."""
    from rfdnet.data.synth.dataset import SynthConfig, generate_dataset

    total = sum(scale.rooms)
    config = SynthConfig(num_scenes=total, seed=SEED_BASE + scale.data_seed, num_points=scale.points[-1],
                         split_fractions=tuple(r / total for r in scale.rooms), shape_library=shape_library,
                         cad_fraction=0.5 if shape_library else 0.0)
    generate_dataset(paths.data, config, workers=1)


def _train(run: Run, config: RfDNetConfig, paths: GridPaths, nproc_per_node: int, device: str | None) -> None:
    from rfdnet.train.checkpoint import export_checkpoint

    run_dir = paths.run_dir(run.name)
    resume = (run_dir / "last.pt").is_file()
    # Runs hand on weights files (safetensors, no pickle): a grid's finished part is its done/,
    # scores/ and weights/ folders, which can move to another machine and go on there.
    init = None if run.init is None else paths.weights(run.init)
    start = time.perf_counter()
    if nproc_per_node == 1:
        from rfdnet.train.trainer import train

        result = train(config, run.stage, paths.data, run_dir, resume=resume, device=device, init=init)
        epoch = result.epoch
    else:
        save_config(paths.config(run.name), config)
        command = [sys.executable, "-m", "torch.distributed.run", "--standalone", f"--nproc_per_node={nproc_per_node}",
                   "-m", "rfdnet.cli", "train", "--config", str(paths.config(run.name)), "--stage", run.stage,
                   "--data", str(paths.data), "--out", str(run_dir)]
        command += ["--init", str(init)] * (init is not None) + ["--resume"] * resume
        command += ["--device", device] * (device is not None)
        log = paths.out / "logs" / f"{run.name}.log"
        log.parent.mkdir(parents=True, exist_ok=True)
        with open(log, "a") as out:
            code = subprocess.run(command, stdout=out, stderr=subprocess.STDOUT).returncode
        if code != 0:
            ours = [line for line in log.read_text(errors="replace").splitlines() if line.startswith("rfdnet ")]
            raise InputError(f"training run {run.name} failed under torchrun: {ours[-1] if ours else f'see {log}'}")
        epoch = config.train.epochs
    export_checkpoint(run_dir / "last.pt", paths.weights(run.name))
    record = {"run": run.name, "stage": run.stage, "epochs": epoch, "resumed": resume,
              "seconds": round(time.perf_counter() - start, 1), "processes": nproc_per_node}
    write_text(paths.done(run.name), json.dumps(record, indent=1) + "\n")


def _score(run: Run, paths: GridPaths, scale: GridScale, device: str | None) -> bool:
    """Score a run's last epoch on the test rooms with the paper's method (cached by its weights);
    -> whether it ran now."""
    return _score_weights(paths.weights(run.name), paths.score(run.name), "paper", paths, scale, device)


# The shipped weights beside the grid (issue 30, item 6): with the paper's method and as shipped.
SHIPPED_CELLS = {"shipped-paper": "paper", "shipped-weights": "weights"}


def score_shipped(paths: GridPaths, scale: GridScale, device: str | None) -> list[str]:
    """Score the shipped weights on the grid's test rooms both ways; -> the cells scored now."""
    from rfdnet.api import DEFAULT_WEIGHTS

    return [name for name, method in SHIPPED_CELLS.items()
            if _score_weights(DEFAULT_WEIGHTS, paths.score(name), method, paths, scale, device)]


def _score_weights(weights: Path, cache: Path, method: str, paths: GridPaths, scale: GridScale,
                   device: str | None) -> bool:
    from rfdnet.api import load_model
    from rfdnet.eval.protocol import assemble_metrics, score_split
    from rfdnet.pipeline import at_resolution, with_method
    from rfdnet.weights import read_metadata

    # The weights' own digest of their tensors and settings: safetensors orders a file's header anew
    # each time it writes one, so the same weights written twice differ in bytes.
    key = {"weights": read_metadata(weights)["sha256"], "method": method, "resolution": scale.resolution}
    if cache.is_file() and json.loads(cache.read_text()).get("key") == key:
        return False
    import torch

    device = device or ("cuda" if torch.cuda.is_available() else "cpu")  # as training picks it
    model = load_model(weights, device=device, precision="fp32")
    inference = with_method(model.inference, method)
    # A detector's weights carry an untrained shape branch: its meshes are not read, so the coarsest grid.
    detector_only = list(read_metadata(weights)["stages"]) == ["detection"]
    inference = at_resolution(inference, inference.mesh_resolution0 if detector_only else scale.resolution)
    start = time.perf_counter()
    scores = score_split(model.network, inference, paths.data, "test", protocol="reference")
    metrics = assemble_metrics(scores, "voc07", protocol="reference")
    recon = metrics["reconstruction"] or {}
    cell = {"key": key, "run": cache.stem, "seconds": round(time.perf_counter() - start, 1),
            "det": metrics["detection"]["mAP@0.5"], "comp": metrics["completion"]["mAP@0.5"],
            "det_per_class": {name: ap["AP@0.5"] for name, ap in metrics["detection"]["per_class"].items()},
            "comp_per_class": {name: ap["AP@0.5"] for name, ap in metrics["completion"]["per_class"].items()},
            "iou": {str(r): recon.get(f"iou_{r}") for r in (16, 32, 64)}}
    write_text(cache, json.dumps(cell, indent=1) + "\n")
    return True
