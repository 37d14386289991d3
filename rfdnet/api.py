"""The Python entry point (contract): `model = load_model(); objects = model.predict(points)`,
or `rfdnet.predict(points)` with the shipped model.

Points are a scan in the scene frame: metres, Z up, (N, 3) or (N, >3) with the extra columns
(colours, normals, ...) ignored. Each detected object comes back with its class, score, box and
its mesh placed in the scene.
"""

from __future__ import annotations

import functools
import os
from dataclasses import dataclass

import numpy as np
import torch
import trimesh

from rfdnet.classes import CLASS_NAMES
from rfdnet.config import RfDNetConfig
from rfdnet.data.dataset import add_height, sample_indices
from rfdnet.errors import InputError
from rfdnet.model.precision import decoder_dtype, resolve_precision
from rfdnet.model.rfdnet import RfDNet
from rfdnet.weights import DEFAULT_WEIGHTS, load_weights, read_metadata

# The detection score = objectness x class probability. 0.5 keeps the objects the network finds more
# likely real and of their class than not; lower it for recall (the evaluation ranks everything,
# threshold 0).
DEFAULT_SCORE_THRESHOLD = 0.5
SAMPLING_SEED = 0  # the points a scan is subsampled to do not change from run to run


@dataclass
class DetectedObject:
    """One object of a prediction: class, score in [0, 1], box (7,) and mesh, both in the scene frame.

    mesh is None when the occupancy field of the object has no surface (nothing above 0.5).
    detection_score: objectness x class probability, what a score threshold applies to; score is
    the same, times the mesh's agreement with the object's points when the weights weigh scores
    by it (ShapeConfig.mesh_score_distance), and objects rank by it. box is the box that places
    the mesh: refined, fitted to the points and ended on the floor as the weights' ShapeConfig says.
    """

    class_name: str
    class_id: int
    score: float
    box: np.ndarray
    mesh: trimesh.Trimesh | None
    detection_score: float


def resolve_device(device: str | torch.device) -> torch.device:
    """"cpu" or "cuda" (or "cuda:N") as a torch.device; CUDA asked for but absent is an InputError."""
    try:
        device = torch.device(device)
    except RuntimeError:
        raise InputError(f"unknown device {device!r}; use cpu or cuda") from None
    if device.type not in ("cpu", "cuda"):
        raise InputError(f"unknown device {str(device)!r}; use cpu or cuda")
    if device.type == "cuda" and not torch.cuda.is_available():
        raise InputError("--device cuda: no CUDA GPU is available to this torch; use --device cpu")
    return device


def upsampling_steps(config: RfDNetConfig, resolution: int | None) -> int:
    """MISE refinements of the config's first grid that reach `resolution`^3 (None: the config's)."""
    sc = config.shape
    if resolution is None:
        return sc.mesh_upsampling_steps
    allowed = {sc.mesh_resolution0 * 2**k: k for k in range(3)}
    if resolution not in allowed:
        raise InputError(f"resolution must be one of {', '.join(map(str, allowed))}, got {resolution}")
    return allowed[resolution]


def prepare_points(points: np.ndarray, config: RfDNetConfig, max_points: int | None = None,
                   seed: int = SAMPLING_SEED) -> torch.Tensor:
    """A scan as the detector takes it: `max_points` (default the config's num_points) sampled
    without replacement (every point, then repeats, when the scan has fewer), xyz + height.

    points: (N, >=3) -> (1, max_points, 3 + F) float32.
    """
    points = np.asarray(points)
    if points.ndim != 2 or points.shape[1] < 3:
        raise InputError(f"points must be an (N, 3) array (extra columns allowed), got shape {points.shape}")
    if len(points) == 0:
        raise InputError("points: the scan is empty")
    xyz = points[:, :3].astype(np.float32)
    if not np.isfinite(xyz).all():
        raise InputError("points: NaN or infinite coordinates; remove them first")
    count = config.data.num_points if max_points is None else max_points
    if count < config.detector.sa_centers[0]:
        raise InputError(f"max_points {count} is below the detector's {config.detector.sa_centers[0]} first centres")
    xyz = xyz[sample_indices(len(xyz), count, np.random.default_rng(seed))]
    features = add_height(xyz)[:, :3 + config.detector.num_input_features]
    return torch.from_numpy(features)[None]


class Predictor:
    """A loaded RfD-Net ready for scans: `predict(points)` -> [DetectedObject].

    network: the RfDNet (eval mode) on `device`; metadata: the weights file's (stages, training);
    precision: what the occupancy decoder computes in, "fp32" or "bf16" (`rfdnet.model.precision`).
    """

    def __init__(self, network: RfDNet, device: torch.device, metadata: dict | None = None,
                 precision: str = "auto"):
        self.network = network.to(device).eval()
        self.device = device
        self.metadata = metadata or {}
        self.precision = resolve_precision(precision, device)

    @property
    def config(self) -> RfDNetConfig:
        return self.network.config

    @property
    def decoder_dtype(self) -> torch.dtype:
        """The dtype of `precision`, what RfDNet.reconstruct takes."""
        return decoder_dtype(self.precision, self.device)

    def predict(self, points: np.ndarray, resolution: int | None = None,
                score_threshold: float = DEFAULT_SCORE_THRESHOLD, max_points: int | None = None
                ) -> list[DetectedObject]:
        """Objects of one scan, by descending score: one class per object, 3D NMS, meshes by MISE.

        points: (N, >=3) metres, Z up. resolution: mesh grid 32, 64 or 128 (MISE from 32^3, 0, 1 or
        2 refinements; default the config's, 128). score_threshold: keep objects whose detection
        score is above it (DetectedObject).
        max_points: points fed to the network (default the config's num_points).
        """
        if not 0.0 <= score_threshold <= 1.0:
            raise InputError(f"score threshold must be in [0, 1], got {score_threshold}")
        steps = upsampling_steps(self.config, resolution)
        batch = prepare_points(points, self.config, max_points).to(self.device)
        result = self.network.reconstruct(batch, per_class=False, score_threshold=score_threshold,
                                          upsampling_steps=steps, decoder_dtype=self.decoder_dtype)[0]
        return [
            DetectedObject(CLASS_NAMES[int(c)], int(c), float(s), np.asarray(b, dtype=np.float64),
                           None if m.is_empty else m, float(d))
            for b, c, s, m, d in zip(result["boxes"], result["classes"], result["scores"], result["meshes"],
                                     result["detection_scores"])
        ]


def load_model(path: str | os.PathLike | None = None, device: str | torch.device = "cpu",
               precision: str = "auto") -> Predictor:
    """The RfD-Net of weights file `path` (default: the weights shipped with the package), offline.

    precision: the occupancy decoder's, "auto" (bf16 on CPUs with AMX, else fp32), "fp32" or "bf16".
    """
    if path is None:
        if not DEFAULT_WEIGHTS.is_file():
            raise InputError("no shipped weights in this build; pass a weights file "
                             "(rfdnet export-weights turns a training checkpoint into one)")
        path = DEFAULT_WEIGHTS
    device = resolve_device(device)
    return Predictor(load_weights(path, device), device, read_metadata(path), precision)


@functools.lru_cache(maxsize=2)
def _shipped_model(device: str) -> Predictor:
    return load_model(None, device)


def predict(points: np.ndarray, resolution: int | None = None, score_threshold: float = DEFAULT_SCORE_THRESHOLD,
            device: str = "cpu") -> list[DetectedObject]:
    """The shipped model on one scan in one call (loaded once per device): Predictor.predict."""
    return _shipped_model(str(resolve_device(device))).predict(points, resolution, score_threshold)
