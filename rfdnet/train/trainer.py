"""`rfdnet train`: one stage of RfD-Net's training on a dataset root, into a run directory.

A run directory holds `config.yaml` (the config used, every field), `last.pt` (written after every
epoch), `best.pt` (best val mAP@0.5, VOC07), `metrics.jsonl` (one line per epoch) and `curves.png`.
`resume=True` continues from `last.pt` exactly: same weights, optimizer moments, lr schedule, data
order and random states as a run that never stopped (on CPU; CUDA kernels may differ in the last
bits). Under torchrun every rank trains on its shard of each epoch; only rank 0 writes.
"""

from __future__ import annotations

import enum
import math
import os
import random
import shutil
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn
from torch.nn.parallel import DistributedDataParallel
from torch.utils.data import DataLoader, DistributedSampler, Subset
from tqdm import tqdm

from rfdnet.config import RfDNetConfig, TrainConfig, config_from_stored, config_to_dict, save_config
from rfdnet.data.dataset import SceneDataset, collate, mean_sizes_from_split
from rfdnet.data.scene import read_meta, read_split
from rfdnet.detections import Detections
from rfdnet.errors import InputError
from rfdnet.eval.ap import AP_MODES, IOU_THRESHOLDS
from rfdnet.eval.detection import evaluate_detections
from rfdnet.fileio import atomic_path, remove_temporaries
from rfdnet.model.detector import VoteNetDetector
from rfdnet.model.losses import detection_loss, refinement_term, shape_loss
from rfdnet.model.rfdnet import RfDNet
from rfdnet.pipeline import detect, refine_boxes
from rfdnet.train import distributed as dist_utils
from rfdnet.train.checkpoint import checkpoint_stages, load_checkpoint, restore_training_state, save_checkpoint
from rfdnet.train.distributed import DistContext
from rfdnet.train.metrics_log import append_record, plot_curves, read_records, truncate_records
from rfdnet.weights import load_weights, read_metadata

RUN_FILES = ("last.pt", "best.pt", "metrics.jsonl", "curves.png", "config.yaml")
# Settings a resumed run may change: how long it runs and how it reports, not what it computes.
RESUMABLE_CHANGES = ("train.epochs", "train.val_every", "train.num_workers")


class Stage(enum.Enum):
    """What a run trains (paper §4, "Implementation"): the parameters it updates and its loss."""

    DETECTION = "detection"  # detector pretraining: all detector weights, L_box, lr 1e-3
    COMPLETION = "completion"  # shape branch on a fixed detector: L_shape, lr 1e-4
    JOINT = "joint"  # end to end: L_box + lambda L_shape, lr 1e-4
    REFINE = "refine"  # the box refiner alone on a fixed RfD-Net (not in the paper): its loss, lr refiner_lr

    @classmethod
    def parse(cls, name: str | Stage) -> Stage:
        if isinstance(name, Stage):
            return name
        try:
            return cls(name)
        except ValueError:
            raise InputError(f"unknown stage {name!r}; choose one of {', '.join(s.value for s in cls)}") from None

    @property
    def has_shapes(self) -> bool:
        return self is not Stage.DETECTION

    def learning_rate(self, config: TrainConfig) -> float:
        return config.lr_pretrain if self is Stage.DETECTION else config.lr_end_to_end


def build_model(stage: Stage, config: RfDNetConfig, mean_sizes: np.ndarray) -> nn.Module:
    """The detector alone for detection pretraining, the whole RfD-Net for the shape stages."""
    if not stage.has_shapes:
        return VoteNetDetector(config.detector, mean_sizes)
    model = RfDNet(config, mean_sizes)
    if stage is Stage.REFINE:
        model.set_train_refiner_only()
    else:
        model.set_freeze_detector(stage is Stage.COMPLETION)
    return model


def load_initial_weights(model: nn.Module, checkpoint: dict, path: Path) -> None:
    """Start a shape stage from a detection run (detector weights) or a shape-stage run (all; a box
    refiner the run lacks starts untrained)."""
    state = checkpoint["model"]
    try:
        if isinstance(model, RfDNet) and _holds_detector_only(state):
            model.detector.load_state_dict(state)
        elif isinstance(model, RfDNet) and model.box_refiner is not None and not any(
                k.startswith("box_refiner.") for k in state):
            # A model without a refiner: the refiner starts from its identity initialisation.
            model.load_state_dict({**state, **{f"box_refiner.{k}": v for k, v in model.box_refiner.state_dict().items()}})
        else:
            model.load_state_dict(state)
    except RuntimeError as exc:
        first = str(exc).strip().splitlines()[0]
        raise InputError(f"{path}: weights do not fit this config ({first})") from None


def _load_init(path: Path) -> dict:
    """The weights a stage starts from: a training checkpoint, or a weights file (`.safetensors`,
    e.g. the shipped model) as {"model": state dict, "mean_sizes", "stages", "config"}."""
    if path.suffix != ".safetensors":
        checkpoint = load_checkpoint(path)
        return {**checkpoint, "stages": checkpoint_stages(checkpoint)}
    with torch.random.fork_rng(devices=[]):  # building the network must not move the run's seeded draws
        network = load_weights(path)
    stages = read_metadata(path)["stages"]
    # A detector's weights file (export-weights of a detection run) carries an untrained shape
    # branch: start the shape stage's own, as from the detection run's checkpoint.
    model = network.detector.state_dict() if list(stages) == ["detection"] else network.state_dict()
    return {"model": model, "mean_sizes": network.detector.mean_sizes.cpu(),
            "stages": stages, "config": config_to_dict(network.config)}


# Settings that change what a network computes without changing its weights' shapes: an --init
# made with other values loads, and is then trained as another function.
_SAME_SHAPES = {"detector": ("backbone", "fps"), "shape": ("align_to_unit_box", "detach_boxes", "skip_propagation")}


def init_differences(initial: dict, config: RfDNetConfig) -> list[str]:
    """The _SAME_SHAPES keys whose values differ between an --init's stored config and `config`."""
    if "config" not in initial:
        return []
    stored = config_from_stored(initial["config"])
    detector_only = "model" in initial and _holds_detector_only(initial["model"])
    sections = ("detector",) if detector_only else tuple(_SAME_SHAPES)
    return [f"{section}.{key}" for section in sections for key in _SAME_SHAPES[section]
            if getattr(getattr(stored, section), key) != getattr(getattr(config, section), key)]


def _holds_detector_only(state: dict) -> bool:
    """A detection run's state dict (VoteNetDetector keys), not a whole RfD-Net's ("detector.*", ...)."""
    return not any(k.startswith("detector.") for k in state)


def _replace_detector(initial: dict, detector: dict, path: Path) -> dict:
    """`initial`'s weights with the detector (and its size clusters) of another checkpoint."""
    state = initial["model"]
    if _holds_detector_only(state):
        raise InputError("--init-detector needs an --init with a shape branch (a shape-stage run or weights file)")
    source = detector["model"]
    if not _holds_detector_only(source):
        source = {k[len("detector."):]: v for k, v in source.items() if k.startswith("detector.")}
    elif any(k.startswith(("group_align.", "decoder.")) for k in source):
        raise InputError(f"{path}: holds no detector weights")
    merged = {k: v for k, v in state.items() if not k.startswith("detector.")}
    merged.update({f"detector.{k}": v for k, v in source.items()})
    return {"model": merged, "mean_sizes": detector["mean_sizes"]}


def parameter_groups(model: nn.Module, stage: Stage, config: RfDNetConfig) -> list[dict]:
    """Adam's parameter groups for `stage`: completion trains the shape branch on a frozen detector.
    A box refiner has its own rate (ShapeConfig.refiner_lr): it starts from scratch in whichever
    stage adds it, while the rest may go on from trained weights at a small one."""
    if stage is Stage.REFINE:
        return [{"params": list(model.box_refiner.parameters()), "lr": config.shape.refiner_lr}]
    params = model.shape_parameters() if stage is Stage.COMPLETION else [p for p in model.parameters()
                                                                          if p.requires_grad]
    refiner = getattr(model, "box_refiner", None)
    own = {id(p) for p in refiner.parameters()} if refiner is not None else set()
    groups = [{"params": [p for p in params if id(p) not in own], "lr": stage.learning_rate(config.train)}]
    if own:
        groups.append({"params": list(refiner.parameters()), "lr": config.shape.refiner_lr})
    return groups


def stage_loss(stage: Stage, outputs: dict[str, Tensor], batch: dict[str, Tensor], config: RfDNetConfig
               ) -> tuple[Tensor, dict[str, float]]:
    """The loss `stage` trains on (paper §4): L_box, lambda L_shape, or L_box + lambda L_shape;
    the refine stage: the box refiner's loss alone."""
    if stage is Stage.REFINE:
        total = refinement_term(outputs)
        return total, {"refine": total.item(), "total": total.item()}
    terms: dict[str, float] = {}
    total = outputs["center"].new_zeros(())
    if stage is not Stage.COMPLETION:
        box, terms = detection_loss(outputs, batch, config.detector)
        total = total + box
    if stage.has_shapes:
        shape, shape_terms = shape_loss(outputs, config.shape.seg_weight, config.shape.lambda_refine)
        total = total + config.shape.lambda_shape * shape
        terms.update(shape_terms)
    terms["total"] = total.item()
    return total, terms


@dataclass
class TrainResult:
    """What a finished `train` call leaves: the trained (bare, unwrapped) model and where it stopped."""

    model: nn.Module
    epoch: int  # epochs completed
    global_step: int
    best_map: float | None  # best val mAP@0.5 (VOC07), None without validation
    run_dir: Path
    is_main: bool  # rank 0, the process that wrote the run's files


def train(
    config: RfDNetConfig,
    stage: Stage | str,
    data_root: str | os.PathLike,
    run_dir: str | os.PathLike,
    *,
    resume: bool = False,
    force: bool = False,
    device: str | None = None,
    init: str | os.PathLike | None = None,
    init_detector: str | os.PathLike | None = None,
) -> TrainResult:
    """Train `stage` on the train split of `data_root`, validating on its val split, into `run_dir`.

    `run_dir` with a checkpoint in it is refused unless `resume` (continue from last.pt) or `force`
    (delete the run's files and start over); so is, unless `force`, one holding files of no run.
    `device` is "cpu", "cuda" or None (CUDA if present).
    Under torchrun (RANK / WORLD_SIZE / LOCAL_RANK set) this joins the process group and trains
    with DistributedDataParallel; `config.train.batch_size` is the global batch. `init`: the
    checkpoint a shape stage starts from (a detection run's for completion; required unless resuming).
    `init_detector`: with `init`, the detector's weights (and size clusters) come from this checkpoint.
    """
    stage = Stage.parse(stage)
    if stage.has_shapes and init is None and not resume:
        raise InputError(f"stage {stage.value} starts from trained weights: pass --init RUN/best.pt")
    for path in (init, init_detector):
        if path is not None and not Path(path).is_file():
            raise InputError(f"{path}: no such checkpoint")
    if init_detector is not None and (init is None or not stage.has_shapes):
        raise InputError("--init-detector replaces the detector of a shape stage's --init: pass --init too")
    if stage is Stage.REFINE and not config.shape.box_refinement:
        raise InputError("stage refine trains the box refiner: set shape.box_refinement: true in the config")
    if init_detector is not None and stage is Stage.REFINE:
        raise InputError("--init-detector: the refine stage trains the box refiner of the network --init holds as is")
    if resume and force:
        raise InputError("resume and force exclude each other: resume continues a run, force starts over")
    ctx = dist_utils.context_from_env()
    torch_device = dist_utils.resolve_device(device, ctx)
    data_root, run_dir = Path(data_root), Path(run_dir)
    _check_inputs(config, data_root, run_dir, ctx, resume=resume, force=force)

    owns_group = dist_utils.init_process_group(ctx, torch_device)
    try:
        if force and ctx.is_main:
            for name in RUN_FILES:
                (run_dir / name).unlink(missing_ok=True)
        dist_utils.barrier(ctx)
        return _fit(config, stage, data_root, run_dir, ctx, torch_device, resume=resume,
                    init=None if init is None else Path(init),
                    init_detector=None if init_detector is None else Path(init_detector))
    finally:
        if owns_group:
            dist_utils.destroy_process_group()


def _check_inputs(config: RfDNetConfig, data_root: Path, run_dir: Path, ctx: DistContext, *, resume: bool,
                  force: bool) -> None:
    if not data_root.is_dir():
        raise InputError(f"{data_root}: no such data directory")
    read_meta(data_root)
    if not read_split(data_root, "train"):
        raise InputError(f"{data_root}: the train split is empty")
    read_split(data_root, "val")
    if run_dir.exists() and not run_dir.is_dir():
        raise InputError(f"{run_dir}: exists and is not a directory")
    has_checkpoint = (run_dir / "last.pt").is_file()
    if resume and not has_checkpoint:
        raise InputError(f"{run_dir}: no last.pt to resume from")
    if has_checkpoint and not (resume or force):
        raise InputError(f"{run_dir}: holds a checkpoint; pass --resume to continue it or --force to start over")
    foreign = sorted(p.name for p in run_dir.iterdir() if p.name not in RUN_FILES and not p.name.startswith(".")
                     ) if run_dir.is_dir() else []
    if foreign and not has_checkpoint and not force:  # a run killed before its first checkpoint starts over
        raise InputError(f"{run_dir}: holds files of no run ({', '.join(foreign[:3])}); choose a new folder, "
                         f"or pass --force to start a run beside them")
    if config.train.batch_size % ctx.world_size:
        raise InputError(
            f"train.batch_size {config.train.batch_size} does not split over {ctx.world_size} processes"
        )


def seed_everything(seed: int) -> None:
    """Seed python, numpy and torch (CPU and every GPU)."""
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


def scene_dataset_args(config: RfDNetConfig, stage: Stage, mean_sizes: np.ndarray) -> dict[str, Any]:
    """SceneDataset's keyword arguments (all but root, split and augment) for a stage's training set:
    occupancy queries only where the stage trains the decoder."""
    return dict(
        num_points=config.data.num_points, max_objects=config.data.max_objects, seed=config.train.seed,
        mean_sizes=mean_sizes, num_heading_bins=config.detector.num_heading_bins,
        max_rotation=math.radians(config.data.max_rotation_deg), scale_range=config.data.scale_range,
        num_queries=config.shape.num_queries if stage.has_shapes and stage is not Stage.REFINE else 0,
    )


def _fit(config: RfDNetConfig, stage: Stage, data_root: Path, run_dir: Path, ctx: DistContext,
         device: torch.device, *, resume: bool, init: Path | None = None,
         init_detector: Path | None = None) -> TrainResult:
    tc = config.train
    seed_everything(tc.seed)
    loader_generator = torch.Generator().manual_seed(tc.seed)

    checkpoint = None
    held_stages = None  # a shape stage records the stages its weights went through (checkpoint.checkpoint_stages)
    if resume:
        checkpoint = load_checkpoint(run_dir / "last.pt")
        _check_resumable(checkpoint, config, stage, run_dir)
        mean_sizes = checkpoint["mean_sizes"].numpy()
        initial = None
        held_stages = checkpoint.get("stages")
    elif init is not None:
        initial = _load_init(init)
        if changed := init_differences(initial, config):
            print(f"rfdnet train: {init} was made with other {', '.join(changed)} than this config; "
                  "its weights start a network that computes otherwise", file=sys.stderr)
        if init_detector is not None:
            initial = _replace_detector(initial, _load_init(init_detector), init_detector)
        mean_sizes = initial["mean_sizes"].numpy()  # the detector's size clusters come with it
        if stage is not Stage.DETECTION and init_detector is None:  # the stages of its start, then its own
            held_stages = list(initial["stages"])
            if held_stages[-1] != stage.value:
                held_stages.append(stage.value)
    else:
        initial = None
        mean_sizes = mean_sizes_from_split(data_root, "train")

    dataset_args = scene_dataset_args(config, stage, mean_sizes)
    train_set = SceneDataset(data_root, "train", augment=config.data.augment, **dataset_args)
    # Validation scores boxes only: no occupancy targets to load.
    val_set = SceneDataset(data_root, "val", augment=False, **(dataset_args | {"num_queries": 0}))
    batch_size = tc.batch_size // ctx.world_size
    # DistributedSampler also for one process: its order depends only on (seed, epoch).
    sampler = DistributedSampler(train_set, num_replicas=ctx.world_size, rank=ctx.rank, shuffle=True, seed=tc.seed)
    train_loader = DataLoader(
        train_set, batch_size=batch_size, sampler=sampler, num_workers=tc.num_workers, collate_fn=collate,
        generator=loader_generator, pin_memory=device.type == "cuda",
    )
    # Validation shards without padding, so no scene is counted twice; its own generator, so that
    # how often it runs leaves the training's random streams alone.
    val_loader = DataLoader(
        Subset(val_set, range(ctx.rank, len(val_set), ctx.world_size)), batch_size=batch_size,
        num_workers=tc.num_workers, collate_fn=collate, generator=torch.Generator().manual_seed(tc.seed),
    )

    model = build_model(stage, config, mean_sizes)
    if initial is not None:
        load_initial_weights(model, initial, init)
    model = model.to(device)
    optimizer = torch.optim.Adam(parameter_groups(model, stage, config))
    scheduler = torch.optim.lr_scheduler.StepLR(optimizer, step_size=tc.lr_step_epochs, gamma=tc.lr_decay)
    start_epoch, global_step, best_map = 0, 0, None
    if checkpoint is not None:
        restore_training_state(checkpoint, model=model, optimizer=optimizer, scheduler=scheduler,
                               loader_generator=loader_generator, device=device)
        start_epoch, global_step, best_map = checkpoint["epoch"], checkpoint["global_step"], checkpoint["best_map"]
    net: nn.Module = model
    if ctx.is_distributed:
        net = DistributedDataParallel(model, device_ids=[device.index] if device.type == "cuda" else None)

    metrics_path = run_dir / "metrics.jsonl"
    if ctx.is_main:
        run_dir.mkdir(parents=True, exist_ok=True)
        remove_temporaries(run_dir)  # those of a run killed mid-write
        save_config(run_dir / "config.yaml", config)
        truncate_records(metrics_path, start_epoch)

    for epoch in range(start_epoch, tc.epochs):
        started = time.perf_counter()
        lr = optimizer.param_groups[0]["lr"]
        sampler.set_epoch(epoch)
        train_set.set_epoch(epoch)
        terms, global_step = _train_epoch(net, train_loader, optimizer, stage, config, device, ctx,
                                          desc=f"epoch {epoch + 1}/{tc.epochs}", global_step=global_step)
        scheduler.step()
        record: dict[str, Any] = {"epoch": epoch + 1, "step": global_step, "lr": lr, "train": terms}
        validate_now = len(val_set) > 0 and ((epoch + 1) % tc.val_every == 0 or epoch + 1 == tc.epochs)
        improved = False
        if validate_now:
            val = validate(model, val_loader, config, device, ctx)
            if val is not None:
                record["val"] = val
                improved = best_map is None or val["voc07"]["mAP@0.5"] > best_map
                best_map = val["voc07"]["mAP@0.5"] if improved else best_map
        record["seconds"] = time.perf_counter() - started
        if ctx.is_main:
            # last.pt appearing is the epoch's commit point: whatever else the epoch writes comes first,
            # so that a run killed anywhere and resumed redoes the epoch and writes the same files.
            append_record(metrics_path, record)
            if validate_now:
                plot_curves(read_records(metrics_path), run_dir / "curves.png")
            with atomic_path(run_dir / "last.pt") as last:
                save_checkpoint(
                    last, model=model, optimizer=optimizer, scheduler=scheduler, epoch=epoch + 1,
                    global_step=global_step, best_map=best_map, stage=stage.value, config=config_to_dict(config),
                    mean_sizes=mean_sizes, loader_generator=loader_generator, device=device, stages=held_stages,
                )
                if improved:
                    with atomic_path(run_dir / "best.pt") as tmp:
                        shutil.copyfile(last, tmp)
        dist_utils.barrier(ctx)
    return TrainResult(model=model, epoch=max(start_epoch, tc.epochs), global_step=global_step, best_map=best_map,
                       run_dir=run_dir, is_main=ctx.is_main)


def _check_resumable(checkpoint: dict, config: RfDNetConfig, stage: Stage, run_dir: Path) -> None:
    if checkpoint["stage"] != stage.value:
        raise InputError(f"{run_dir}/last.pt is a {checkpoint['stage']} run; cannot resume it as {stage.value}")
    # Read the stored config through the dataclasses: fields added since take what the run was made with.
    stored = config_to_dict(config_from_stored(checkpoint["config"]))
    changed = [k for k in _differences(stored, config_to_dict(config)) if k not in RESUMABLE_CHANGES]
    if changed:
        raise InputError(
            f"{run_dir}/last.pt was trained with a different config ({', '.join(changed)}); "
            "resume with the run's config.yaml, or start over with --force"
        )


def _differences(a: Any, b: Any, prefix: str = "") -> list[str]:
    """Dotted keys where two nested config dicts differ."""
    if isinstance(a, dict) and isinstance(b, dict):
        keys = sorted(set(a) | set(b))
        return [d for k in keys for d in _differences(a.get(k), b.get(k), f"{prefix}.{k}" if prefix else k)]
    return [] if a == b else [prefix]


def _to_device(batch: dict[str, Tensor], device: torch.device) -> dict[str, Tensor]:
    return {k: v.to(device, non_blocking=True) for k, v in batch.items()}


def train_step(net: nn.Module, batch: dict[str, Tensor], optimizer: torch.optim.Optimizer, stage: Stage,
               config: RfDNetConfig) -> dict[str, float]:
    """One optimiser step of a stage on one batch (on the net's device) -> its loss terms."""
    if stage.has_shapes:
        outputs = net(batch["points"], batch, occupancy=stage is not Stage.REFINE)
    else:
        outputs = net(batch["points"])
    loss, terms = stage_loss(stage, outputs, batch, config)
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    optimizer.step()
    return terms


def _train_epoch(net: nn.Module, loader: DataLoader, optimizer: torch.optim.Optimizer, stage: Stage,
                 config: RfDNetConfig, device: torch.device, ctx: DistContext, *, desc: str, global_step: int
                 ) -> tuple[dict[str, float], int]:
    """One pass over this rank's shard -> (mean loss terms over all ranks' steps, global step)."""
    net.train()
    sums: dict[str, float] = {}
    steps = 0
    progress = tqdm(loader, desc=desc, disable=not ctx.is_main, dynamic_ncols=True)
    for batch in progress:
        terms = train_step(net, _to_device(batch, device), optimizer, stage, config)
        global_step += 1
        steps += 1
        for k, v in terms.items():
            sums[k] = sums.get(k, 0.0) + v
        progress.set_postfix(loss=f"{terms['total']:.4f}")
    names = sorted(sums)
    totals = dist_utils.all_reduce_sum(torch.tensor([sums[k] for k in names] + [steps], dtype=torch.float64,
                                                    device=device), ctx).tolist()
    count = max(totals[-1], 1.0)
    return {k: v / count for k, v in zip(names, totals[:-1])}, global_step


@torch.no_grad()
def validate(model: nn.Module, loader: DataLoader, config: RfDNetConfig, device: torch.device, ctx: DistContext
             ) -> dict[str, dict[str, Any]] | None:
    """Detector in eval mode over the val split, 3D NMS (and box refinement, where the model has it),
    mAP at IoU 0.25 / 0.5 in both AP modes.

    Returns {"voc07": {"mAP@0.25", "mAP@0.5", "AP@0.25": {class: AP}, "AP@0.5": {...}}, "area": {...}},
    the same on every rank; None when the val split holds no object to find.
    """
    was_training = model.training
    model.eval()
    scenes = []
    for batch in loader:
        points = batch["points"].to(device)
        outputs = model(points)
        predictions = detect(outputs, nms_iou=config.detector.nms_iou, per_class=True)
        if isinstance(model, RfDNet) and config.inference.refine_boxes:
            predictions = refine_boxes(model, points, outputs, predictions)
        for i, prediction in enumerate(predictions):
            mask = batch["box_label_mask"][i] > 0
            truth = {"boxes": batch["boxes"][i][mask].numpy(), "classes": batch["sem_cls_label"][i][mask].numpy()}
            scenes.append((int(batch["scene_index"][i]), prediction, truth))
    model.train(was_training)
    gathered = dist_utils.gather_to_main(scenes, ctx)
    metrics = _detection_metrics([s for rank_scenes in gathered for s in rank_scenes]) if ctx.is_main else None
    return dist_utils.broadcast_from_main(metrics, ctx)


def _detection_metrics(scenes: list[tuple[int, Detections, dict]]) -> dict[str, dict[str, Any]] | None:
    """(scene index, prediction, ground truth) of every val scene -> mAP and AP in both AP modes."""
    scenes = sorted(scenes, key=lambda s: s[0])
    if not any(len(truth["boxes"]) for _, _, truth in scenes):
        return None
    predictions, truths = [s[1] for s in scenes], [s[2] for s in scenes]
    metrics: dict[str, dict[str, Any]] = {}
    for mode in AP_MODES:
        result = evaluate_detections(predictions, truths, iou_thresholds=IOU_THRESHOLDS, ap_mode=mode)
        metrics[mode] = {}
        for iou in IOU_THRESHOLDS:
            metrics[mode][f"mAP@{iou}"] = result[iou]["mAP"]
            metrics[mode][f"AP@{iou}"] = result[iou]["AP"]
    return metrics
