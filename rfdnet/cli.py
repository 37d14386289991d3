"""The `rfdnet` command. Each subcommand parses its flags here and calls one library function.

Errors a user can act on (`InputError`, bad flags) print one line and exit with code 2.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Callable, Sequence

from rfdnet.classes import CLASS_NAMES
from rfdnet.config import MESH_EXTRACTIONS
from rfdnet.errors import ArgumentParser, InputError
from rfdnet.model.precision import PRECISIONS


def _bounded_int(text: str, least: int, what: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
    if value < least:
        raise argparse.ArgumentTypeError(f"expected {what}, got {value}")
    return value


def _positive_int(text: str) -> int:
    return _bounded_int(text, 1, "a positive integer")


def _non_negative_int(text: str) -> int:
    return _bounded_int(text, 0, "a non-negative integer")


def _shape_samples(text: str) -> int:
    value = _non_negative_int(text)
    if value == 1:
        raise argparse.ArgumentTypeError("needs 0 (off) or at least 2 samples, got 1")
    return value


def _add_mesh_args(p: argparse.ArgumentParser) -> None:
    """The mesh size options of the commands that write meshes (infer, demo)."""
    group = p.add_mutually_exclusive_group()
    group.add_argument("--mesh-error-mm", type=_positive_float, default=5.0, metavar="MM",
                       help="simplify each mesh to within MM millimetres of the full marching cubes mesh, "
                            "watertight (default 5)")
    group.add_argument("--full-meshes", action="store_true", help="keep the full marching cubes meshes")


def _mesh_error_mm(args: argparse.Namespace) -> float:
    return 0.0 if args.full_meshes else args.mesh_error_mm


def _add_model_args(p: argparse.ArgumentParser) -> None:
    """The options of every command that runs a trained model."""
    p.add_argument("--weights", default=None, help="weights file (default: the shipped weights)")
    p.add_argument("--resolution", type=int, choices=(32, 64, 128), default=None,
                   help="mesh grid: 32, 64 or 128 cells a side (default 128)")
    p.add_argument("--device", choices=("cpu", "cuda"), default="cpu", help="default cpu")
    p.add_argument("--precision", choices=PRECISIONS, default="auto",
                   help="occupancy decoder arithmetic: auto = bf16 on CPUs with AMX, else fp32")


def _add_method_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--method", choices=("weights", "paper"), default="weights",
                   help="weights: every test-time step the weights file turns on (default); paper: the paper's "
                        "method: MISE, without the box refiner, ΔR bound, per-class iso-levels, mesh fit, "
                        "floor snap and score weighting")


def _fractions(text: str) -> tuple[float, float, float]:
    try:
        parts = tuple(float(p) for p in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected three numbers like 0.8,0.1,0.1, got {text!r}") from None
    if len(parts) != 3 or min(parts) < 0 or abs(sum(parts) - 1.0) > 1e-6:
        raise argparse.ArgumentTypeError(f"expected three fractions >= 0 that sum to 1, got {text!r}")
    return parts  # type: ignore[return-value]


def _float_list(text: str) -> tuple[float, ...]:
    try:
        return tuple(float(p) for p in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None


def _checked_float(text: str, what: str, accept: Callable[[float], bool]) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
    if not accept(value):  # NaN fails every comparison, so it is refused too
        raise argparse.ArgumentTypeError(f"expected {what}, got {value}")
    return value


def _positive_float(text: str) -> float:
    return _checked_float(text, "a finite number > 0", lambda v: 0.0 < v < float("inf"))


def _unit_float(text: str) -> float:
    return _checked_float(text, "a number in [0, 1]", lambda v: 0.0 <= v <= 1.0)


def _non_negative_float(text: str) -> float:
    return _checked_float(text, "a finite number >= 0", lambda v: 0.0 <= v < float("inf"))


def _cmd_synth(args: argparse.Namespace) -> None:
    from rfdnet.data.synth.dataset import SynthConfig, generate_dataset
    from rfdnet.data.synth.randomize import RandomizeConfig, load_randomize_config
    from rfdnet.data.synth.room import LAYOUTS

    randomize = None
    if args.randomize is not None:
        randomize = load_randomize_config(args.randomize) if args.randomize else RandomizeConfig()

    config = SynthConfig(
        num_scenes=args.scenes,
        seed=args.seed,
        num_points=args.points,
        split_fractions=args.split_fractions,
        shape_library=args.shape_library,
        cad_fraction=args.cad_fraction,
        library_keep=tuple(args.library_keep),
        library_drop=tuple(args.library_drop),
        room=LAYOUTS[args.layout],
        randomize=randomize,
        sensor=args.sensor,
    )
    generate_dataset(Path(args.out), config, workers=args.workers)


def _cmd_show(args: argparse.Namespace) -> None:
    from rfdnet.data.scene import load_scene
    from rfdnet.fileio import check_output_file
    from rfdnet.viz.render import render_scene

    check_output_file(args.out, args.force)
    scene = load_scene(args.scene)
    render_scene(scene, Path(args.out), title=Path(args.scene).stem)
    print(f"wrote {args.out}")


def _cmd_prepare_scannet(args: argparse.Namespace) -> None:
    from rfdnet.data.scannet.convert import ScanNetConfig, prepare_scannet

    prepare_scannet(Path(args.scannet), Path(args.scan2cad), Path(args.shapenet), Path(args.out),
                    workers=args.workers, config=ScanNetConfig(split_list=args.split_list))


def _cmd_train(args: argparse.Namespace) -> None:
    from rfdnet.config import load_config
    from rfdnet.train.trainer import train

    result = train(load_config(args.config), args.stage, Path(args.data), Path(args.out), resume=args.resume,
                   force=args.force, device=args.device, init=args.init,
                   init_detector=args.init_detector)
    if result.is_main:
        best = "none" if result.best_map is None else f"{result.best_map:.4f}"
        print(f"trained {result.epoch} epochs ({result.global_step} steps) into {args.out}; best val mAP@0.5 {best}")


def _cmd_demo(args: argparse.Namespace) -> None:
    from rfdnet.commands.demo import run_demo

    run_demo(args.out, seed=args.seed, weights=args.weights, resolution=args.resolution,
             score_threshold=args.score_threshold, device=args.device, force=args.force, precision=args.precision,
             mesh_error_mm=_mesh_error_mm(args))


def _cmd_bench(args: argparse.Namespace) -> None:
    from rfdnet.commands.bench import run_bench

    flags = [f"--out {args.out}"] + [f"--{k} {v}" for k, v in (
        ("weights", args.weights), ("resolutions", ",".join(map(str, args.resolutions))),
        ("repeats", args.repeats), ("precision", args.precision)) if v is not None]
    run_bench(args.out, weights=args.weights, resolutions=args.resolutions, repeats=args.repeats,
              device=args.device, precision=args.precision, force=args.force,
              command=" ".join(["rfdnet bench", *flags] + (["--force"] if args.force else [])))


def _cmd_experiments(args: argparse.Namespace) -> None:
    from rfdnet.commands.experiments import estimate_grid, load_scale, run_grid

    if args.estimate:
        estimates = estimate_grid(args.scale, args.out, shape_library=args.shape_library)
        for e in estimates:
            print(f"{e.run}: {e.step_seconds:.2f} s a step x {e.steps} steps = {e.hours:.2f} h")
        hours, seeds = sum(e.hours for e in estimates), len(load_scale(args.scale)[0].seeds)
        print(f"training: {hours:.1f} h a seed, {hours * seeds:.1f} h for the grid's {seeds} seeds on this machine "
              "(validation and scoring not included)")
        return

    flags = [f"--scale {args.scale}", f"--out {args.out}"] + [f"--{k} {v}" for k, v in (
        ("shape-library", args.shape_library), ("only", args.only), ("page", args.page)) if v is not None]
    if args.nproc_per_node != 1:
        flags += [f"--nproc-per-node {args.nproc_per_node}"]
    report = run_grid(args.scale, args.out, shape_library=args.shape_library, only=args.only,
                      nproc_per_node=args.nproc_per_node, device=args.device, page=args.page,
                      command=" ".join(["rfdnet experiments paper", *flags]))
    print(f"trained {len(report.trained)} runs, scored {len(report.scored)} cells; {report.done_runs} of "
          f"{report.total_runs} runs and {report.done_cells} of {report.total_cells} cells done in {args.out}"
          + (f"; wrote {args.page}" if args.page else ""))


def _resolutions(text: str) -> tuple[int, ...]:
    try:
        values = tuple(int(p) for p in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected grid sizes like 64,128, got {text!r}") from None
    if not values or not set(values) <= {32, 64, 128}:
        raise argparse.ArgumentTypeError(f"each resolution must be 32, 64 or 128, got {text!r}")
    return values


def _cmd_shapes_import(args: argparse.Namespace) -> None:
    from rfdnet.data.shapes.library import import_library

    if (Path(args.out) / "meta.json").is_file():
        raise InputError(f"{args.out}: a dataset root; a shape library goes in a folder of its own")
    if args.labels and args.source != "sweethome3d":
        raise InputError("--labels is a table of Sweet Home 3D pieces: it needs --source sweethome3d")
    if args.source == "sweethome3d":
        from rfdnet.data.shapes.sweethome3d import catalog_items, read_label_table

        if not args.catalog:
            raise InputError("--source sweethome3d needs --catalog FILE.sh3f")
        labels = read_label_table(args.labels) if args.labels else None
        stray = sorted({stem for stem, _ in labels or {}} - {Path(c).resolve().stem for c in args.catalog})
        if stray:
            raise InputError(f"{args.labels}: labels pieces of {', '.join(stray[:3])}, which no --catalog is")
        items = [item for catalog in args.catalog for item in catalog_items(catalog, labels)]
    elif args.source == "shapenet":
        from rfdnet.data.shapes.shapenet import shapenet_items

        if not args.root:
            raise InputError("--source shapenet needs --root SHAPENET_CORE_V2")
        items = shapenet_items(args.root, args.synsets)
    else:
        from rfdnet.data.shapes.meshes import mesh_items

        if not args.root or not args.class_map:
            raise InputError("--source meshes needs --root DIR and --class-map MAP.json")
        items = mesh_items(args.root, args.class_map)
    if args.max_distractors is not None:
        # Every model of the 8 classes, and the first N of the other kinds in the source's order.
        others = [item for item in items if item.class_id < 0][:args.max_distractors]
        items = [item for item in items if item.class_id >= 0] + others
    import_library(Path(args.out), items, workers=args.workers, force=args.force)


def _cmd_infer(args: argparse.Namespace) -> None:
    from rfdnet.commands.infer import run_infer

    run_infer(args.input, args.out, weights=args.weights, resolution=args.resolution,
              score_threshold=args.score_threshold, up=args.up, scale=args.scale, device=args.device,
              force=args.force, precision=args.precision, voxel_size=args.voxel_size,
              mesh_error_mm=_mesh_error_mm(args), shape_samples=args.shape_samples, method=args.method)


def _cmd_serve(args: argparse.Namespace) -> None:
    from rfdnet.commands.serve import run_serve

    run_serve(args.host, args.port, weights=args.weights, device=args.device, precision=args.precision,
              max_upload_mb=args.max_upload_mb)


def _cmd_evaluate(args: argparse.Namespace) -> None:
    from rfdnet.commands.evaluate import evaluate_model

    evaluate_model(args.data, args.split, args.weights, out=args.out, resolution=args.resolution,
                   ap_mode=args.ap_mode, max_scenes=args.max_scenes, device=args.device, force=args.force,
                   precision=args.precision, protocol=args.protocol, method=args.method)


def _cmd_export_weights(args: argparse.Namespace) -> None:
    from rfdnet.fileio import check_output_file
    from rfdnet.train.checkpoint import export_checkpoint

    check_output_file(args.out, args.force)
    stages = export_checkpoint(args.checkpoint, args.out, args.mesh_threshold, args.class_mesh_thresholds,
                               args.mesh_fit_iterations, args.mesh_score_distance, args.floor_snap_distance,
                               args.mesh_extraction)
    print(f"wrote {args.out} (stages: {', '.join(stages)})")


def _cmd_tune_mesh_threshold(args: argparse.Namespace) -> None:
    from rfdnet.commands.tune import tune_mesh_threshold

    tune_mesh_threshold(args.weights, args.data, args.split, args.max_scenes, args.resolution, args.thresholds,
                        args.out, args.write_weights, args.force, args.device, args.precision)


def _cmd_tune_score_distance(args: argparse.Namespace) -> None:
    from rfdnet.commands.tune import tune_score_distance

    tune_score_distance(args.weights, args.data, args.split, args.max_scenes, args.choose_scenes, args.resolution,
                        args.scales, args.out, args.write_weights, args.force, args.device, args.precision)


def _cmd_tune_floor_snap(args: argparse.Namespace) -> None:
    from rfdnet.commands.tune import tune_floor_snap

    tune_floor_snap(args.weights, args.data, args.split, args.max_scenes, args.choose_scenes, args.resolution,
                    args.distances, args.out, args.write_weights, args.force, args.device, args.precision)


def _add_tune_args(p: argparse.ArgumentParser, max_scenes: int, out: str, choose_scenes: bool) -> None:
    """The options every `rfdnet tune` subcommand shares."""
    p.add_argument("--weights", required=True, help="weights file (.safetensors) whose setting to choose")
    p.add_argument("--data", required=True, help="dataset root")
    p.add_argument("--split", default="val", choices=("train", "val", "test"), help="default val")
    p.add_argument("--max-scenes", type=_positive_int, default=max_scenes,
                   help=f"the first N scenes of the split (default {max_scenes})")
    if choose_scenes:
        p.add_argument("--choose-scenes", type=_positive_int, default=24,
                       help="the first N of them choose, the rest check the choice (default 24)")
    p.add_argument("--resolution", type=int, choices=(32, 64, 128), default=64,
                   help="mesh grid: 32, 64 or 128 cells a side (default 64)")
    p.add_argument("--device", choices=("cpu", "cuda"), default="cpu", help="default cpu")
    p.add_argument("--precision", choices=PRECISIONS, default="auto",
                   help="occupancy decoder arithmetic: auto = bf16 on CPUs with AMX, else fp32")
    p.add_argument("--out", default=out, help=f"report page to write (default {out})")
    p.add_argument("--write-weights", default=None, metavar="OUT.safetensors",
                   help="also write the weights file again with the chosen value(s) in its inference settings")
    p.add_argument("--force", action="store_true", help="overwrite an existing --out or --write-weights")


def build_parser() -> argparse.ArgumentParser:
    parser = ArgumentParser(prog="rfdnet", description="RfD-Net: semantic instance reconstruction of indoor scans.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=ArgumentParser)

    p = sub.add_parser("synth", help="generate a synthetic dataset of scanned procedural rooms")
    p.add_argument("--out", required=True, help="dataset root to write (resumes if it exists)")
    p.add_argument("--scenes", type=_positive_int, required=True, help="number of scenes")
    p.add_argument("--seed", type=_non_negative_int, default=0, help="random seed; same seed, same bytes")
    p.add_argument("--points", type=_positive_int, default=80_000, help="points per scan (default 80000)")
    p.add_argument("--workers", type=_positive_int, default=1, help="parallel processes")
    p.add_argument("--split-fractions", type=_fractions, default=(0.8, 0.1, 0.1),
                   help="train,val,test fractions (default 0.8,0.1,0.1)")
    p.add_argument("--shape-library", default=None, help="a library from `rfdnet shapes import`")
    p.add_argument("--cad-fraction", type=_unit_float, default=0.5,
                   help="fraction of objects drawn from --shape-library (default 0.5); classes it lacks are "
                        "procedural, and 1.0 (CAD only) refuses a library without all 8 classes")
    p.add_argument("--library-keep", action="append", default=[], metavar="FIELD=VALUE",
                   help="draw only library shapes whose index FIELD (catalog, author, licence, ...) is VALUE; "
                        "repeat for more values or fields")
    p.add_argument("--library-drop", action="append", default=[], metavar="FIELD=VALUE",
                   help="never draw library shapes whose FIELD is VALUE (held-out furniture); repeatable")
    p.add_argument("--layout", choices=("walls", "scatter"), default="walls",
                   help="walls: furnished as people do (default); scatter: small rooms packed with objects "
                        "anywhere at any heading")
    p.add_argument("--randomize", nargs="?", const="", default=None, metavar="FILE.yaml",
                   help="draw shape proportions and warps, the camera's noise, range, height and views, and "
                        "how crowded the room is and how many objects leave the walls, anew per room "
                        "(training data that generalizes); FILE.yaml sets the ranges (RandomizeConfig's "
                        "fields, e.g. recipes/generalize/randomize-layout-sensor.yaml)")
    p.add_argument("--sensor", choices=("walk", "tripod", "fused"), default="walk",
                   help="walk: a hand-held depth camera (default); tripod: a terrestrial laser scanner from 2-4 "
                        "stations; fused: ScanNet-like, the vertices of the walk's frames fused into a mesh")
    p.set_defaults(func=_cmd_synth)

    p = sub.add_parser("show", help="render a scene file: points by instance, ground-truth boxes")
    p.add_argument("scene", help="scenes/<id>.npz")
    p.add_argument("--out", required=True, help="PNG to write")
    p.add_argument("--force", action="store_true", help="overwrite an existing --out")
    p.set_defaults(func=_cmd_show)

    p = sub.add_parser("demo", help="a fresh synthetic room through the shipped model, scored against its ground truth")
    p.add_argument("--out", default="demo_out", help="output folder (default demo_out)")
    p.add_argument("--seed", type=_non_negative_int, default=20_261_214, help="room seed")
    _add_model_args(p)
    p.add_argument("--score-threshold", type=_unit_float, default=0.5,
                   help="objects listed and written score above it (default 0.5)")
    _add_mesh_args(p)
    p.add_argument("--force", action="store_true", help="replace an existing output folder")
    p.set_defaults(func=_cmd_demo)

    p = sub.add_parser("experiments", help="train and score the paper's analysis experiments (Tables 1-7) from scratch")
    p.add_argument("grid", choices=("paper",), help="paper: the grid of the paper's Tables 1-7")
    p.add_argument("--scale", default="cpu",
                   help="tiny (seconds; its figures mean nothing), cpu (sized for a day of 2 cores; default), paper "
                        "(the paper's sizes, for GPUs), or a YAML file of GridScale's fields")
    p.add_argument("--out", required=True, help="grid folder: rooms, runs, scores; run again to resume")
    p.add_argument("--shape-library", default=None, help="rooms with half their furniture from this library")
    p.add_argument("--only", default=None, metavar="TEXT", help="only the cells whose run name contains TEXT")
    p.add_argument("--nproc-per-node", type=int, default=1,
                   help="train each run under torchrun with this many processes (default 1: in this process)")
    p.add_argument("--device", choices=("cpu", "cuda"), default=None, help="default: cuda when available")
    p.add_argument("--page", default=None, help="write the tables page here, e.g. docs/results/paper-tables.md")
    p.add_argument("--estimate", action="store_true",
                   help="train nothing: time a few steps of each run of one seed on the grid's rooms and print "
                        "the hours each run would take on this machine")
    p.set_defaults(func=_cmd_experiments)

    p = sub.add_parser("bench", help="time each stage of a prediction on this machine, against objects and points")
    p.add_argument("--out", default="bench_out", help="output folder: report.md, bench.json, objects.png, "
                                                     "points.png (default bench_out)")
    p.add_argument("--weights", default=None, help="weights file (default: the shipped weights)")
    p.add_argument("--resolutions", type=_resolutions, default=(64,), help="mesh grids, e.g. 64,128 (default 64)")
    p.add_argument("--repeats", type=_positive_int, default=1, help="timed runs per setting (default 1)")
    p.add_argument("--device", choices=("cpu", "cuda"), default="cpu", help="default cpu")
    p.add_argument("--precision", choices=PRECISIONS, default="auto",
                   help="occupancy decoder arithmetic: auto = bf16 on CPUs with AMX, else fp32")
    p.add_argument("--force", action="store_true", help="replace an existing output folder")
    p.set_defaults(func=_cmd_bench)

    p = sub.add_parser("train", help="train one stage of RfD-Net on a dataset root (torchrun for several GPUs)")
    p.add_argument("--config", required=True, help="YAML config, e.g. configs/cpu-small.yaml")
    p.add_argument("--stage", required=True, choices=("detection", "completion", "joint", "refine"),
                   help="detection: detector pretraining; completion, joint: with the shape branch; "
                        "refine: the box refiner alone, on a trained RfD-Net")
    p.add_argument("--data", required=True, help="dataset root (from `rfdnet synth` or a converter)")
    p.add_argument("--out", required=True, help="run directory: checkpoints, metrics.jsonl, curves.png")
    again = p.add_mutually_exclusive_group()
    again.add_argument("--resume", action="store_true", help="continue the run in --out from its last.pt")
    again.add_argument("--force", action="store_true", help="delete the run in --out and start over")
    p.add_argument("--device", choices=("cpu", "cuda"), default=None, help="default: cuda when available")
    p.add_argument("--init", default=None,
                   help="what a shape stage starts from: a detection run's best.pt for completion, "
                        "a completion run's last.pt for joint, or a weights file (.safetensors)")
    p.add_argument("--init-detector", default=None,
                   help="with --init of a shape stage: take the detector from this checkpoint or weights "
                        "file instead, e.g. a detector trained further on its own")
    p.set_defaults(func=_cmd_train)

    p = sub.add_parser("infer", help="detect and reconstruct the objects of a scan (PLY, OBJ, OFF, NPY, NPZ, XYZ, PCD)")
    p.add_argument("input", help="point cloud file, metres")
    p.add_argument("--out", required=True, help="output folder: detections.json, meshes/, scene.glb, render.png, "
                                                "viewer.html")
    _add_model_args(p)
    p.add_argument("--score-threshold", type=_unit_float, default=0.5,
                   help="keep objects whose detection score, objectness x class probability, is above it "
                        "(default 0.5)")
    p.add_argument("--up", choices=("z", "y"), default="z", help="up axis of the scan (default z)")
    p.add_argument("--scale", type=float, default=None, help="multiply the points, e.g. 0.001 for millimetres")
    p.add_argument("--voxel-size", type=_positive_float, default=None, metavar="METRES",
                   help="mesh detail: the largest grid cell along each object's longest side, e.g. 0.01; small "
                        "objects get coarser grids, --resolution stays the finest (default: every object the full grid)")
    _add_mesh_args(p)
    p.add_argument("--shape-samples", type=_shape_samples, default=0, metavar="K",
                   help="decode K more shapes per object from the latent prior; detections.json then gives each "
                        "object a shape_uncertainty (1 - their mean pairwise IoU) and the viewer shows them "
                        "(default 0: off)")
    _add_method_arg(p)
    p.add_argument("--force", action="store_true", help="replace an existing output folder")
    p.set_defaults(func=_cmd_infer)

    p = sub.add_parser("serve", help="a web page on this machine: upload a scan, see its objects' boxes and meshes")
    p.add_argument("--host", default="127.0.0.1",
                   help="address to listen on (default 127.0.0.1: this machine only; 0.0.0.0 opens it to the network)")
    p.add_argument("--port", type=_positive_int, default=8000, help="default 8000")
    p.add_argument("--weights", default=None, help="weights file (default: the shipped weights)")
    p.add_argument("--device", choices=("cpu", "cuda"), default="cpu", help="default cpu")
    p.add_argument("--precision", choices=PRECISIONS, default="auto",
                   help="occupancy decoder arithmetic: auto = bf16 on CPUs with AMX, else fp32")
    p.add_argument("--max-upload-mb", type=_positive_float, default=200.0, metavar="MB",
                   help="largest scan accepted (default 200)")
    p.set_defaults(func=_cmd_serve)

    p = sub.add_parser("evaluate", help="detection, completion and reconstruction metrics of weights on a split")
    p.add_argument("--data", required=True, help="dataset root")
    p.add_argument("--split", default="test", choices=("train", "val", "test"), help="default test")
    p.add_argument("--out", default=None, help="metrics JSON to write")
    _add_model_args(p)
    p.add_argument("--ap-mode", choices=("voc07", "area"), default="voc07",
                   help="voc07: 11-point AP, the paper's tables (default); area: VoteNet / mmdetection3d")
    p.add_argument("--protocol", choices=("paper", "reference"), default="paper",
                   help="completion's voxel size only: paper = 4.7 cm, as the paper's text says (default); "
                        "reference = the z-extent / 46 of the points fed to the network, as the reference code")
    _add_method_arg(p)
    p.add_argument("--max-scenes", type=_positive_int, default=None, help="evaluate the first N scenes only")
    p.add_argument("--force", action="store_true", help="overwrite an existing --out")
    p.set_defaults(func=_cmd_evaluate)

    p = sub.add_parser("export-weights", help="turn a training checkpoint into a weights file (.safetensors)")
    p.add_argument("checkpoint", help="last.pt or best.pt of `rfdnet train`, or a weights file (.safetensors) "
                                      "to write again with the mesh settings below changed")
    p.add_argument("--out", required=True, help="weights file to write, NAME.safetensors")
    p.add_argument("--mesh-threshold", type=float, default=None, metavar="T",
                   help="occupancy iso-level of the meshes for all classes, in (0, 1) (default: the checkpoint "
                        "config's; alone, it replaces per-class levels; `rfdnet tune mesh-threshold` "
                        "picks one on validation)")
    p.add_argument("--class-mesh-thresholds", type=_float_list, default=None, metavar="T1,...,T8",
                   help="one iso-level per class, in the order " + ",".join(CLASS_NAMES)
                        + " (`rfdnet tune mesh-threshold` prints them)")
    p.add_argument("--mesh-fit-iterations", type=_non_negative_int, default=None, metavar="N",
                   help="iterations of the ICP that fits each mesh to its object's points, moving its box "
                        "(0: none; default: the checkpoint config's)")
    p.add_argument("--mesh-score-distance", type=_non_negative_float, default=None, metavar="METRES",
                   help="weigh each meshed object's score by exp(-d / METRES), d the mean distance from its "
                        "points to its mesh (0: detection scores; default: the checkpoint config's; "
                        "`rfdnet tune score-distance` picks one)")
    p.add_argument("--floor-snap-distance", type=_non_negative_float, default=None, metavar="METRES",
                   help="put the bottom of each placed box that ends within METRES of the scan's floor onto it, "
                        "its top kept (0: off; default: the checkpoint config's; `rfdnet tune floor-snap` "
                        "picks one)")
    p.add_argument("--mesh-extraction", choices=MESH_EXTRACTIONS, default=None,
                   help="mise: Occupancy Networks' MISE (the paper's); tracked: the same grid, only the points "
                        "the surface needs, thin parts kept (default: the checkpoint config's)")
    p.add_argument("--force", action="store_true", help="replace an existing weights file")
    p.set_defaults(func=_cmd_export_weights)

    p = sub.add_parser("tune", help="choose a test-time setting of a weights file on validation rooms",
                       description="Choose a test-time setting of a weights file (its inference settings) on "
                                   "validation rooms, as the shipped weights' settings were chosen. Each writes a "
                                   "report page and, with --write-weights, the weights file with the choice.")
    tune = p.add_subparsers(dest="tune_command", required=True, parser_class=ArgumentParser)
    p = tune.add_parser("mesh-threshold",
                        help="the meshes' occupancy iso-level, for all classes and per class: reconstruction "
                             "IoU at 32^3 of the matched objects")
    _add_tune_args(p, max_scenes=20, out="runs/tune-mesh-threshold.md", choose_scenes=False)
    p.add_argument("--thresholds", default="0.4,0.5,0.6,0.7,0.8", metavar="T1,T2,...",
                   help="iso-levels to try, each in (0, 1) (default 0.4,0.5,0.6,0.7,0.8)")
    p.set_defaults(func=_cmd_tune_mesh_threshold, command_name="tune mesh-threshold")
    p = tune.add_parser("score-distance",
                        help="the mesh score distance (scores weighed by mesh agreement): completion mAP")
    _add_tune_args(p, max_scenes=60, out="runs/tune-score-distance.md", choose_scenes=True)
    p.add_argument("--scales", default="0,0.06,0.03,0.02,0.01", metavar="METRES,...",
                   help="scales to try, each >= 0, 0: detection scores (default 0,0.06,0.03,0.02,0.01)")
    p.set_defaults(func=_cmd_tune_score_distance, command_name="tune score-distance")
    p = tune.add_parser("floor-snap", help="the floor snap distance of the placed boxes: completion mAP")
    _add_tune_args(p, max_scenes=60, out="runs/tune-floor-snap.md", choose_scenes=True)
    p.add_argument("--distances", default="0,0.05,0.1,0.2", metavar="METRES,...",
                   help="distances to try, each >= 0, 0: no snap (default 0,0.05,0.1,0.2)")
    p.set_defaults(func=_cmd_tune_floor_snap, command_name="tune floor-snap")

    p = sub.add_parser("prepare", help="convert a public dataset into a dataset root")
    datasets = p.add_subparsers(dest="dataset", required=True, parser_class=ArgumentParser)
    p = datasets.add_parser("scannet", help="ScanNet v2 scans + Scan2CAD alignments + ShapeNetCore v2 models")
    p.add_argument("--scannet", required=True, help="ScanNet v2 scans/ folder (scans/<scene>/...)")
    p.add_argument("--scan2cad", required=True, help="Scan2CAD full_annotations.json")
    p.add_argument("--shapenet", required=True, help="ShapeNetCore v2 root (<synset>/<model>/models/)")
    p.add_argument("--out", required=True, help="dataset root to write (resumes if it exists)")
    p.add_argument("--workers", type=_positive_int, default=1, help="parallel processes")
    p.add_argument("--split-list", choices=("rfdnet", "scannetv2"), default="rfdnet",
                   help="rfdnet: the paper's 1181/311/311 lists (default); scannetv2: the official lists")
    p.set_defaults(func=_cmd_prepare_scannet)

    p = sub.add_parser("shapes", help="CAD shape libraries")
    shapes = p.add_subparsers(dest="shapes_command", required=True, parser_class=ArgumentParser)
    p = shapes.add_parser("import", help="import CAD models as watertight, canonical, sampled shapes")
    p.add_argument("--source", required=True, choices=("sweethome3d", "shapenet", "meshes"), help="kind of input")
    p.add_argument("--out", required=True, help="library folder to write (resumes if it exists)")
    p.add_argument("--catalog", nargs="+", help="Sweet Home 3D .sh3f catalogue(s) (--source sweethome3d)")
    p.add_argument("--root", help="ShapeNetCore v2 folder (--source shapenet) or mesh folder (--source meshes)")
    p.add_argument("--synsets", nargs="+", help="ShapeNet synsets to import (default: the 8 classes')")
    p.add_argument("--max-distractors", type=_non_negative_int, default=None,
                   help="import the first N models of other kinds only (default: all of them)")
    p.add_argument("--class-map", help="MAP.json: path patterns -> class names (--source meshes)")
    p.add_argument("--labels", help="TABLE.csv: a reviewed label per piece (columns catalog, index, label), over "
                                    "the name rule (--source sweethome3d)")
    p.add_argument("--workers", type=_positive_int, default=1, help="parallel processes")
    p.add_argument("--force", action="store_true", help="redo shapes already in the library")
    p.set_defaults(func=_cmd_shapes_import)

    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        args.func(args)
    except InputError as exc:
        # A subcommand of a command group (tune) names itself whole.
        print(f"rfdnet {getattr(args, 'command_name', args.command)}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("rfdnet: interrupted", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
