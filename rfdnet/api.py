"""The Python entry point (contract): `model = load_model(); objects = model.predict(points)`,
or `rfdnet.predict(points)` with the shipped model.

Points are a scan in the scene frame: metres, Z up, (N, 3) or (N, >3) with the extra columns
(colours, normals, ...) ignored. Each detected object comes back with its class, score, box and
its mesh placed in the scene.
"""

from __future__ import annotations

import dataclasses
import functools
import os

import numpy as np
import torch

from rfdnet.config import InferenceConfig, RfDNetConfig
from rfdnet.data.dataset import prepare_points
from rfdnet.detections import DetectedObject
from rfdnet.errors import InputError
from rfdnet.model.precision import decoder_dtype, resolve_precision
from rfdnet.model.rfdnet import RfDNet
from rfdnet.pipeline import at_resolution, reconstruct, with_method
from rfdnet.weights import DEFAULT_WEIGHTS, load_weights, read_metadata

__all__ = ["DEFAULT_MESH_ERROR_MM", "DEFAULT_SCORE_THRESHOLD", "DetectedObject", "Predictor", "load_model", "predict", "resolve_device"]

# The detection score = objectness x class probability. 0.5 keeps the objects the network finds more
# likely real and of their class than not; lower it for recall (the evaluation ranks everything,
# threshold 0).
DEFAULT_SCORE_THRESHOLD = 0.5
# The files `rfdnet infer` and `rfdnet demo` write hold meshes simplified to within 5 mm of marching
# cubes' (rfdnet.mesh.simplify): 1.4x fewer faces on average, up to 7x, occupancy IoU at 32^3 against
# the full mesh 0.993 on average (docs/results/mesh.md). `predict` returns the full meshes unless asked:
# simplifying costs seconds per mesh.
DEFAULT_MESH_ERROR_MM = 5.0


def check_mesh_error(mesh_error_mm: float) -> float:
    """mesh_error_mm in metres (0: full meshes); a negative, NaN or infinite one is an InputError."""
    if not 0.0 <= mesh_error_mm < float("inf"):
        raise InputError(f"mesh error must be a finite number of millimetres >= 0 (0: full meshes), got {mesh_error_mm}")
    return mesh_error_mm / 1000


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


class Predictor:
    """A loaded RfD-Net ready for scans: `predict(points)` -> [DetectedObject].

    network: the RfDNet (eval mode) on `device`; inference: the test-time steps it runs
    (network.config.inference, from the weights file); metadata: the weights file's (stages,
    training); precision: what the occupancy decoder computes in, "fp32" or "bf16"
    (`rfdnet.model.precision`).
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
    def inference(self) -> InferenceConfig:
        return self.network.config.inference

    @property
    def decoder_dtype(self) -> torch.dtype:
        """The dtype of `precision`, what rfdnet.pipeline.reconstruct takes."""
        return decoder_dtype(self.precision, self.device)

    def predict(self, points: np.ndarray, resolution: int | None = None,
                score_threshold: float = DEFAULT_SCORE_THRESHOLD, max_points: int | None = None,
                voxel_size: float | None = None, mesh_error_mm: float = 0.0,
                shape_samples: int = 0, method: str = "weights") -> list[DetectedObject]:
        """Objects of one scan, by descending score: one class per object, 3D NMS, a mesh each.

        points: (N, >=3) metres, Z up. resolution: mesh grid 32, 64 or 128 cells a side (default
        the config's, 128), by the weights' mesh extraction (InferenceConfig.mesh_extraction).
        score_threshold: keep objects whose detection score is above it (DetectedObject).
        max_points: points fed to the network (default the config's num_points). voxel_size: mesh
        detail in metres, the largest cell along each object's longest side; a small object then gets
        a coarser grid than `resolution`, which stays the finest (default the weights' setting, off
        for the shipped ones). mesh_error_mm: each mesh simplified to within this many millimetres of
        marching cubes' full mesh, watertight (rfdnet.mesh.simplify); 0 (default): the full meshes.
        shape_samples: K >= 2 decodes K more shapes per object from the latent prior and gives each
        object `shape_uncertainty` (1 - their mean pairwise IoU) and `hypotheses` (the K meshes,
        16^3); 0 (default): the z = 0 mesh only, as in the paper. method: "weights" (default), every
        test-time step the weights file turns on; "paper", the paper's method: the detector's boxes
        meshed by MISE at iso-level 0.5, with no box refiner, ΔR bound, mesh fit, floor snap or score
        weighting (rfdnet.pipeline.with_method).
        """
        if not 0.0 <= score_threshold <= 1.0:
            raise InputError(f"score threshold must be in [0, 1], got {score_threshold}")
        if shape_samples < 0 or shape_samples == 1 or shape_samples != int(shape_samples):
            raise InputError(f"shape samples must be 0 (off) or an integer >= 2, got {shape_samples}")
        inference = dataclasses.replace(with_method(at_resolution(self.inference, resolution), method),
                                        mesh_max_error=check_mesh_error(mesh_error_mm), shape_samples=int(shape_samples))
        if voxel_size is not None:
            inference = dataclasses.replace(inference, mesh_voxel_size=voxel_size)
        batch = prepare_points(points, self.config, max_points).to(self.device)
        detections = reconstruct(self.network, batch, inference, per_class=False, score_threshold=score_threshold,
                                 decoder_dtype=self.decoder_dtype)[0]
        return detections.objects()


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
            device: str = "cpu", method: str = "weights") -> list[DetectedObject]:
    """The shipped model on one scan in one call (loaded once per device): Predictor.predict."""
    return _shipped_model(str(resolve_device(device))).predict(points, resolution, score_threshold, method=method)
