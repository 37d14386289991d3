"""Training checkpoints: everything a run needs to continue bit for bit, loadable with weights_only.

A checkpoint is a dict of tensors and plain Python values (so `torch.load(weights_only=True)` reads
it): `model`, `optimizer`, `scheduler` state dicts, `epoch` (epochs completed), `global_step`,
`best_map` (best val mAP@0.5 so far, or None), `stage`, `config` (the config as a dict),
`mean_sizes` (NC, 3) and `rng` (python, numpy, torch, DataLoader generator and, on CUDA, the
training GPU's generator states).
"""

from __future__ import annotations

import os
import pickle
import random
import struct
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from rfdnet.errors import InputError
from rfdnet.fileio import atomic_path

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
