"""Training checkpoints: everything a run needs to continue bit for bit, loadable with weights_only.

A checkpoint is a dict of tensors and plain Python values (so `torch.load(weights_only=True)` reads
it): `model`, `optimizer`, `scheduler` state dicts, `epoch` (epochs completed), `global_step`,
`best_map` (best val mAP@0.5 so far, or None), `stage`, `config` (the config as a dict),
`mean_sizes` (NC, 3) and `rng` (python, numpy, torch, DataLoader generator and, on CUDA, the
training GPU's generator states). export_checkpoint turns one into a weights file (rfdnet.weights).
"""

from __future__ import annotations

import dataclasses
import os
import pickle
import random
import struct
import zipfile
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch
from torch import nn

from rfdnet.config import InferenceConfig, config_from_stored
from rfdnet.errors import InputError, first_line
from rfdnet.fileio import atomic_path
from rfdnet.model.rfdnet import RfDNet
from rfdnet.weights import STAGES, read_config, read_metadata, save_weights, write_inference

FORMAT_VERSION = 1


def capture_rng_state(loader_generator: torch.Generator, device: torch.device = torch.device("cpu")
                      ) -> dict[str, Any]:
    """Every random state a training step on `device` draws from, as tensors and plain values."""
    version, keys, gauss = random.getstate()
    kind, mt, pos, has_gauss, cached = np.random.get_state()
    state = {
        "python": (version, list(keys), gauss),
        "numpy": {
            "kind": kind,
            "keys": torch.from_numpy(mt.astype(np.int64)),
            "pos": int(pos),
            "has_gauss": int(has_gauss),
            "cached_gaussian": float(cached),
        },
        "torch": torch.get_rng_state(),
        "loader": loader_generator.get_state(),
    }
    if device.type == "cuda":  # only the GPU in use: asking for all would wake every GPU from each rank
        state["cuda"] = torch.cuda.get_rng_state(device)
    return state


def restore_rng_state(state: dict[str, Any], loader_generator: torch.Generator,
                      device: torch.device = torch.device("cpu")) -> None:
    """Inverse of `capture_rng_state`; a CUDA state is restored when training on CUDA again."""
    version, keys, gauss = state["python"]
    random.setstate((version, tuple(keys), gauss))
    np_state = state["numpy"]
    np.random.set_state((
        np_state["kind"],
        np_state["keys"].numpy().astype(np.uint32),
        np_state["pos"],
        np_state["has_gauss"],
        np_state["cached_gaussian"],
    ))
    torch.set_rng_state(state["torch"].cpu())
    loader_generator.set_state(state["loader"].cpu())
    if "cuda" in state and device.type == "cuda":
        torch.cuda.set_rng_state(state["cuda"].cpu(), device)


def save_checkpoint(
    path: str | os.PathLike,
    *,
    model: nn.Module,
    optimizer: torch.optim.Optimizer,
    scheduler: torch.optim.lr_scheduler.LRScheduler,
    epoch: int,
    global_step: int,
    best_map: float | None,
    stage: str,
    config: dict,
    mean_sizes: np.ndarray,
    loader_generator: torch.Generator,
    device: torch.device = torch.device("cpu"),
    stages: list[str] | None = None,
) -> None:
    """Write a checkpoint atomically: a crash mid-write leaves the previous file intact.

    `model` is the bare module (not the DDP wrapper), so its keys carry no `module.` prefix.
    `stages`: the training stages the weights went through, where the stage alone does not say
    (a shape run started with --init: those of the weights it started from, then its own).
    """
    checkpoint = {
        "format_version": FORMAT_VERSION,
        "model": model.state_dict(),
        "optimizer": optimizer.state_dict(),
        "scheduler": scheduler.state_dict(),
        "epoch": int(epoch),
        "global_step": int(global_step),
        "best_map": None if best_map is None else float(best_map),
        "stage": stage,
        "config": config,
        "mean_sizes": torch.as_tensor(np.asarray(mean_sizes, dtype=np.float32)),
        "rng": capture_rng_state(loader_generator, device),
    }
    if stages is not None:
        checkpoint["stages"] = list(stages)
    with atomic_path(path) as tmp:
        torch.save(checkpoint, tmp)


def load_checkpoint(path: str | os.PathLike, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """Read a checkpoint with `weights_only=True`; a missing or unreadable file raises InputError."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such checkpoint")
    try:
        checkpoint = torch.load(path, map_location=map_location, weights_only=True)
    except (RuntimeError, EOFError, struct.error, pickle.UnpicklingError, zipfile.BadZipFile):
        raise InputError(f"{path}: not a readable checkpoint (damaged, or not a torch file)") from None
    if not isinstance(checkpoint, dict) or checkpoint.get("format_version") != FORMAT_VERSION:
        raise InputError(f"{path}: not an rfdnet checkpoint (format version {FORMAT_VERSION})")
    return checkpoint


def restore_training_state(
    checkpoint: dict[str, Any],
    *,
    model: nn.Module,
    optimizer: torch.optim.Optimizer,
    scheduler: torch.optim.lr_scheduler.LRScheduler,
    loader_generator: torch.Generator,
    device: torch.device = torch.device("cpu"),
) -> None:
    """Put model, optimizer, scheduler and random states back where the checkpoint left them."""
    model.load_state_dict(checkpoint["model"])
    optimizer.load_state_dict(checkpoint["optimizer"])
    scheduler.load_state_dict(checkpoint["scheduler"])
    restore_rng_state(checkpoint["rng"], loader_generator, device)


def export_checkpoint(checkpoint_path: str | os.PathLike, out_path: str | os.PathLike,
                      mesh_threshold: float | None = None, class_thresholds: Sequence[float] | None = None,
                      mesh_fit_iterations: int | None = None, mesh_score_distance: float | None = None,
                      floor_snap_distance: float | None = None, mesh_extraction: str | None = None) -> list[str]:
    """Turn a training checkpoint (`last.pt` / `best.pt` of `rfdnet train`) into a weights file.

    A detection checkpoint holds the detector alone: it goes into RfDNet.detector and the shape
    branch keeps its (seeded) initialisation, recorded as stages ["detection"]. The other arguments
    set the weights' InferenceConfig, None keeping the checkpoint config's: mesh_threshold,
    class_thresholds, the occupancy iso-level of the meshes, one for all classes or one per class,
    in (0, 1), when chosen on validation data (mesh_threshold alone clears per-class levels);
    mesh_fit_iterations, mesh_score_distance, floor_snap_distance, mesh_extraction as InferenceConfig's. A weights
    file (.safetensors) in place of the checkpoint is written again with these settings changed,
    its tensors, stages and training record as they were. -> the stages.
    """
    settings = {"mesh_fit_iterations": mesh_fit_iterations, "mesh_score_distance": mesh_score_distance,
                "floor_snap_distance": floor_snap_distance, "mesh_extraction": mesh_extraction}
    if Path(checkpoint_path).suffix == ".safetensors":
        inference = with_settings(read_config(checkpoint_path).inference, mesh_threshold, class_thresholds, settings)
        write_inference(checkpoint_path, out_path, inference)
        return list(read_metadata(checkpoint_path)["stages"])
    checkpoint = load_checkpoint(checkpoint_path)
    try:
        config = config_from_stored(checkpoint["config"])
        stage = checkpoint["stage"]
        mean_sizes = np.asarray(checkpoint["mean_sizes"], dtype=np.float32)
        state = checkpoint["model"]
    except KeyError as exc:
        raise InputError(f"{checkpoint_path}: checkpoint lacks {exc}") from None
    if stage not in STAGES:
        raise InputError(f"{checkpoint_path}: unknown stage {stage!r}")
    config.inference = with_settings(config.inference, mesh_threshold, class_thresholds, settings)
    torch.manual_seed(config.train.seed)
    model = RfDNet(config, mean_sizes)
    try:
        (model.detector if stage == "detection" else model).load_state_dict(state)
    except RuntimeError as exc:
        raise InputError(f"{checkpoint_path}: weights do not fit its config ({first_line(exc)})") from None
    stages = checkpoint_stages(checkpoint)
    training = {"epoch": checkpoint.get("epoch"), "best_map": checkpoint.get("best_map"),
                "checkpoint": Path(checkpoint_path).name}
    save_weights(out_path, model, stages, training)
    return stages


def with_settings(inference: InferenceConfig, mesh_threshold: float | None, class_thresholds: Sequence[float] | None,
                  settings: dict[str, float | int | str | None]) -> InferenceConfig:
    """export_checkpoint's mesh settings applied to an InferenceConfig; replace() validates them.
    settings: other InferenceConfig fields by name, None for those kept."""
    if mesh_threshold is not None or class_thresholds is not None:
        # A level for all classes alone replaces any per-class levels.
        inference = dataclasses.replace(
            inference, mesh_threshold=inference.mesh_threshold if mesh_threshold is None else mesh_threshold,
            mesh_class_thresholds=() if class_thresholds is None else tuple(class_thresholds))
    return dataclasses.replace(inference, **{name: value for name, value in settings.items() if value is not None})


def checkpoint_stages(checkpoint: dict) -> list[str]:
    """The training stages whose weights a checkpoint holds. A shape stage starts from the previous
    stage's weights, so it holds them too; a shape run started with --init alone records its own
    list, its start's stages and then its own (its start may have been any stage, a refine run's too)."""
    if "stages" in checkpoint:
        return list(checkpoint["stages"])
    stage = checkpoint.get("stage")
    return {"detection": ["detection"], "completion": ["detection", "completion"], "joint": ["detection", "joint"],
            "refine": ["detection", "completion", "refine"]}.get(stage, [stage])
