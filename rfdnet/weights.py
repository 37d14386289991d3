"""Shipped weights: one `.safetensors` file per trained RfD-Net, readable without pickle.

A weights file holds the model's state dict (tensors only) and, in the safetensors metadata header
(string values), everything needed to rebuild the network: `format` ("rfdnet-weights"),
`format_version`, `config` (the RfDNetConfig as JSON), `mean_sizes` (NC x 3, JSON) and `stages`
(JSON list of the training stages whose weights it holds; ["detection"] means the shape branch is
at its initialisation). `training` (JSON: epoch, best val mAP, source checkpoint) is optional.
"""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch
from safetensors import SafetensorError, safe_open
from safetensors.torch import load_file, save_file

from rfdnet.classes import NUM_CLASSES
from rfdnet.config import RfDNetConfig, ShapeConfig, config_from_dict, config_to_dict
from rfdnet.errors import InputError
from rfdnet.fileio import atomic_path
from rfdnet.model.rfdnet import RfDNet
from rfdnet.train.checkpoint import load_checkpoint

FORMAT = "rfdnet-weights"
FORMAT_VERSION = 1
STAGES = ("detection", "completion", "joint", "refine")
DEFAULT_WEIGHTS = Path(__file__).parent / "weights" / "rfdnet-synth.safetensors"


def save_weights(path: str | os.PathLike, model: RfDNet, stages: Sequence[str] = ("joint",),
                 training: dict[str, Any] | None = None) -> None:
    """Write `model` (its state dict, config and mean sizes) as a weights file, atomically.

    stages: the training stages the weights come from (see the module docstring).
    """
    unknown = [s for s in stages if s not in STAGES]
    if unknown or not stages:
        raise ValueError(f"stages must be a non-empty subset of {STAGES}, got {list(stages)}")
    tensors = {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
    metadata = {
        "format": FORMAT,
        "format_version": str(FORMAT_VERSION),
        "config": json.dumps(config_to_dict(model.config)),
        "mean_sizes": json.dumps(model.detector.mean_sizes.cpu().tolist()),
        "stages": json.dumps(list(stages)),
    }
    if training is not None:
        metadata["training"] = json.dumps(training)
    with atomic_path(path) as tmp:
        save_file(tensors, str(tmp), metadata=metadata)


def read_metadata(path: str | os.PathLike) -> dict[str, Any]:
    """The decoded metadata of a weights file: format_version, config (dict), mean_sizes (NC, 3),
    stages (list), training (dict or None). A missing or foreign file raises InputError."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such weights file")
    try:
        with safe_open(str(path), framework="pt", device="cpu") as f:
            raw = f.metadata() or {}
    except (SafetensorError, OSError) as exc:
        raise InputError(f"{path}: not a safetensors file ({_first_line(exc)})") from None
    if raw.get("format") != FORMAT:
        raise InputError(f"{path}: not an rfdnet weights file (no '{FORMAT}' metadata)")
    if raw.get("format_version") != str(FORMAT_VERSION):
        raise InputError(f"{path}: weights format version {raw.get('format_version')}; "
                         f"this rfdnet reads version {FORMAT_VERSION}")
    try:
        meta = {
            "format_version": FORMAT_VERSION,
            "config": json.loads(raw["config"]),
            "mean_sizes": np.asarray(json.loads(raw["mean_sizes"]), dtype=np.float32),
            "stages": json.loads(raw["stages"]),
            "training": json.loads(raw["training"]) if "training" in raw else None,
        }
    except (KeyError, ValueError) as exc:
        raise InputError(f"{path}: damaged weights metadata ({_first_line(exc)})") from None
    if meta["mean_sizes"].shape != (NUM_CLASSES, 3):
        raise InputError(f"{path}: mean_sizes must be ({NUM_CLASSES}, 3), got {meta['mean_sizes'].shape}")
    return meta


def load_weights(path: str | os.PathLike, device: str | torch.device = "cpu") -> RfDNet:
    """Rebuild the RfDNet of a weights file on `device`, in eval mode."""
    meta = read_metadata(path)
    try:
        config = config_from_dict(RfDNetConfig, meta["config"])
    except InputError as exc:
        raise InputError(f"{path}: {exc}") from None
    model = RfDNet(config, meta["mean_sizes"])
    try:
        state = load_file(str(path), device="cpu")
        model.load_state_dict(state)
    except (SafetensorError, RuntimeError) as exc:
        raise InputError(f"{path}: weights do not fit their config ({_first_line(exc)})") from None
    return model.to(device).eval()


def export_checkpoint(checkpoint_path: str | os.PathLike, out_path: str | os.PathLike,
                      mesh_threshold: float | None = None, class_thresholds: Sequence[float] | None = None,
                      mesh_fit_iterations: int | None = None, mesh_score_distance: float | None = None,
                      floor_snap_distance: float | None = None) -> list[str]:
    """Turn a training checkpoint (`last.pt` / `best.pt` of `rfdnet train`) into a weights file.

    A detection checkpoint holds the detector alone: it goes into RfDNet.detector and the shape
    branch keeps its (seeded) initialisation, recorded as stages ["detection"]. mesh_threshold,
    class_thresholds: the occupancy iso-level of the weights' meshes, one for all classes or one
    per class (ShapeConfig.mesh_class_thresholds), in (0, 1), when chosen on validation data
    rather than taken from the checkpoint's config; mesh_threshold alone clears the config's
    per-class levels. mesh_fit_iterations, mesh_score_distance, floor_snap_distance: those of
    ShapeConfig, likewise (None: the checkpoint's). A weights
    file (.safetensors) in place of the checkpoint is written again with these test-time settings
    changed, its tensors, stages and training record as they were. -> the stages.
    """
    settings = {"mesh_fit_iterations": mesh_fit_iterations, "mesh_score_distance": mesh_score_distance,
                "floor_snap_distance": floor_snap_distance}
    if Path(checkpoint_path).suffix == ".safetensors":
        meta = read_metadata(checkpoint_path)
        model = load_weights(checkpoint_path)
        model.config.shape = _test_time_settings(model.config.shape, mesh_threshold, class_thresholds, settings)
        save_weights(out_path, model, meta["stages"], meta.get("training"))
        return list(meta["stages"])
    checkpoint = load_checkpoint(checkpoint_path)
    try:
        config = config_from_dict(RfDNetConfig, checkpoint["config"])
        stage = checkpoint["stage"]
        mean_sizes = np.asarray(checkpoint["mean_sizes"], dtype=np.float32)
        state = checkpoint["model"]
    except KeyError as exc:
        raise InputError(f"{checkpoint_path}: checkpoint lacks {exc}") from None
    if stage not in STAGES:
        raise InputError(f"{checkpoint_path}: unknown stage {stage!r}")
    config.shape = _test_time_settings(config.shape, mesh_threshold, class_thresholds, settings)
    torch.manual_seed(config.train.seed)
    model = RfDNet(config, mean_sizes)
    try:
        (model.detector if stage == "detection" else model).load_state_dict(state)
    except RuntimeError as exc:
        raise InputError(f"{checkpoint_path}: weights do not fit its config ({_first_line(exc)})") from None
    stages = checkpoint_stages(checkpoint)
    training = {"epoch": checkpoint.get("epoch"), "best_map": checkpoint.get("best_map"),
                "checkpoint": Path(checkpoint_path).name}
    save_weights(out_path, model, stages, training)
    return stages


def _test_time_settings(shape: ShapeConfig, mesh_threshold: float | None, class_thresholds: Sequence[float] | None,
                        settings: dict[str, float | int | None]) -> ShapeConfig:
    """export_checkpoint's mesh settings applied to a shape config; replace() validates them.
    settings: other ShapeConfig fields by name, None for those kept."""
    if mesh_threshold is not None or class_thresholds is not None:
        # A level for all classes alone replaces any per-class levels.
        shape = dataclasses.replace(
            shape, mesh_threshold=shape.mesh_threshold if mesh_threshold is None else mesh_threshold,
            mesh_class_thresholds=() if class_thresholds is None else tuple(class_thresholds))
    return dataclasses.replace(shape, **{name: value for name, value in settings.items() if value is not None})


def checkpoint_stages(checkpoint: dict) -> list[str]:
    """The training stages whose weights a checkpoint holds. A shape stage starts from the previous
    stage's weights, so it holds them too; a shape run started with --init alone records its own
    list, its start's stages and then its own (its start may have been any stage, a refine run's too)."""
    if "stages" in checkpoint:
        return list(checkpoint["stages"])
    stage = checkpoint.get("stage")
    return {"detection": ["detection"], "completion": ["detection", "completion"], "joint": ["detection", "joint"],
            "refine": ["detection", "completion", "refine"]}.get(stage, [stage])


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else exc.__class__.__name__
