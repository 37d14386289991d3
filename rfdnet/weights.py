"""Shipped weights: one `.safetensors` file per trained RfD-Net, readable without pickle.

A weights file holds the model's state dict (tensors only) and, in the safetensors metadata header
(string values), everything needed to rebuild the network and run it: `format` ("rfdnet-weights"),
`format_version` (2), `config` (the RfDNetConfig as JSON, its inference section left out),
`inference` (the InferenceConfig the test-time pipeline runs, JSON), `mean_sizes` (NC x 3, JSON)
and `stages` (JSON list of the training stages whose weights it holds; ["detection"] means the
shape branch is at its initialisation). `training` (JSON: epoch, best val mAP, source checkpoint)
is optional. `sha256` is the digest of the other metadata and every tensor (names, dtypes, shapes,
bytes), so that a damaged file is told apart from a foreign one. Version 1 files (no digest, the
inference fields inside `config`'s shape section) still load.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch
from safetensors import SafetensorError, safe_open
from safetensors.torch import load_file, save_file

from rfdnet.classes import NUM_CLASSES
from rfdnet.config import InferenceConfig, RfDNetConfig, config_from_stored, config_to_dict
from rfdnet.errors import InputError, first_line
from rfdnet.fileio import atomic_path
from rfdnet.model.rfdnet import RfDNet

FORMAT = "rfdnet-weights"
FORMAT_VERSION = 2
READABLE_VERSIONS = ("1", "2")
STAGES = ("detection", "completion", "joint", "refine")
DEFAULT_WEIGHTS = Path(__file__).parent / "weights" / "rfdnet-synth.safetensors"


def save_weights(path: str | os.PathLike, model: RfDNet, stages: Sequence[str] = ("joint",),
                 training: dict[str, Any] | None = None) -> None:
    """Write `model` (its state dict, config, inference settings model.config.inference and mean
    sizes) as a weights file, atomically.

    stages: the training stages the weights come from (see the module docstring).
    """
    unknown = [s for s in stages if s not in STAGES]
    if unknown or not stages:
        raise ValueError(f"stages must be a non-empty subset of {STAGES}, got {list(stages)}")
    tensors = {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
    config = config_to_dict(model.config)
    inference = config.pop("inference")
    metadata = {
        "format": FORMAT,
        "format_version": str(FORMAT_VERSION),
        "config": json.dumps(config),
        "inference": json.dumps(inference),
        "mean_sizes": json.dumps(model.detector.mean_sizes.cpu().tolist()),
        "stages": json.dumps(list(stages)),
    }
    if training is not None:
        metadata["training"] = json.dumps(training)
    metadata["sha256"] = digest(tensors, metadata)
    with atomic_path(path) as tmp:
        save_file(tensors, str(tmp), metadata=metadata)


def digest(tensors: dict[str, torch.Tensor], metadata: dict[str, str]) -> str:
    """sha256 of a weights file's metadata (all but its `sha256`) and tensors, in key order."""
    h = hashlib.sha256()
    for key in sorted(k for k in metadata if k != "sha256"):
        h.update(f"{key}\0{metadata[key]}\0".encode())
    for name in sorted(tensors):
        tensor = tensors[name].detach().cpu().contiguous()
        h.update(f"{name}\0{tensor.dtype}\0{tuple(tensor.shape)}\0".encode())
        h.update(tensor.reshape(-1).view(torch.uint8).numpy().tobytes())
    return h.hexdigest()


def _raw_metadata(path: Path) -> dict[str, str]:
    """The metadata strings of an rfdnet weights file of a version this reads; else InputError."""
    if not path.is_file():
        raise InputError(f"{path}: no such weights file")
    try:
        with safe_open(str(path), framework="pt", device="cpu") as f:
            raw = f.metadata() or {}
    except (SafetensorError, OSError) as exc:
        raise InputError(f"{path}: not a safetensors file ({first_line(exc)})") from None
    if raw.get("format") != FORMAT:
        raise InputError(f"{path}: not an rfdnet weights file (no '{FORMAT}' metadata)")
    if raw.get("format_version") not in READABLE_VERSIONS:
        raise InputError(f"{path}: weights format version {raw.get('format_version')}; "
                         f"this rfdnet reads versions {', '.join(READABLE_VERSIONS)}")
    return raw


def read_metadata(path: str | os.PathLike) -> dict[str, Any]:
    """The decoded metadata of a weights file: format_version, config (dict, the RfDNetConfig with
    its inference section), mean_sizes (NC, 3), stages (list), training (dict or None), sha256 (the
    digest of its tensors and metadata, or None in files from before it). A missing
    or foreign file raises InputError."""
    path = Path(path)
    raw = _raw_metadata(path)
    try:
        config = json.loads(raw["config"])
        if raw["format_version"] != "1":  # version 1 kept the inference settings inside `shape`
            config["inference"] = json.loads(raw["inference"])
        meta = {
            "format_version": int(raw["format_version"]),
            "config": config,
            "mean_sizes": np.asarray(json.loads(raw["mean_sizes"]), dtype=np.float32),
            "stages": json.loads(raw["stages"]),
            "training": json.loads(raw["training"]) if "training" in raw else None,
            "sha256": raw.get("sha256"),
        }
    except (KeyError, ValueError) as exc:
        raise InputError(f"{path}: damaged weights metadata ({first_line(exc)})") from None
    if meta["mean_sizes"].shape != (NUM_CLASSES, 3):
        raise InputError(f"{path}: mean_sizes must be ({NUM_CLASSES}, 3), got {meta['mean_sizes'].shape}")
    return meta


def load_weights(path: str | os.PathLike, device: str | torch.device = "cpu") -> RfDNet:
    """Rebuild the RfDNet of a weights file on `device`, in eval mode. A file whose digest does not
    match its contents (a bit flipped, a tensor cut) is an InputError naming it."""
    meta = read_metadata(path)
    try:
        state = load_file(str(path), device="cpu")
    except SafetensorError as exc:
        raise InputError(f"{path}: damaged weights file ({first_line(exc)})") from None
    raw = _raw_metadata(Path(path))
    if raw["format_version"] != "1" and raw.get("sha256") != digest(state, raw):
        raise InputError(f"{path}: damaged weights file (its sha256 digest does not match its contents)")
    model = RfDNet(read_config(path), meta["mean_sizes"])
    try:
        model.load_state_dict(state)
    except RuntimeError as exc:
        raise InputError(f"{path}: weights do not fit their config ({first_line(exc)})") from None
    return model.to(device).eval()


def read_config(path: str | os.PathLike) -> RfDNetConfig:
    """The RfDNetConfig of a weights file, its inference section included."""
    try:
        return config_from_stored(read_metadata(path)["config"])
    except InputError as exc:
        raise InputError(f"{path}: {exc}") from None


def write_inference(path: str | os.PathLike, out_path: str | os.PathLike, inference: InferenceConfig) -> None:
    """Weights file `path` written again to `out_path` with other inference settings: its tensors,
    stages and training record as they were."""
    meta = read_metadata(path)
    model = load_weights(path)
    model.config.inference = inference
    save_weights(out_path, model, meta["stages"], meta.get("training"))
