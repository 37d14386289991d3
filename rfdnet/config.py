"""Dataclass configs, one place for the defaults (the paper's values), and their YAML files.

A YAML file holds one mapping per section (`detector:`, `data:`, ...); keys left out keep their
defaults, an unknown key is an InputError that names it. Sequences come back as tuples.
"""

from __future__ import annotations

import dataclasses
import os
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from rfdnet.classes import NUM_CLASSES
from rfdnet.errors import InputError
from rfdnet.fileio import write_text

MESH_EXTRACTIONS = ("mise", "tracked")  # InferenceConfig.mesh_extraction


FPS_MODES = ("exact", "approximate")
# The 3D proposal networks of Table 4 (rfdnet.model.detector): VoteNet, the paper's; BoxNet (VoteNet's
# no-voting baseline); MLCVNet (VoteNet with its three context modules); VoteNet with edge
# convolution over a dynamic graph of the votes (DGCNN).
BACKBONES = ("votenet", "boxnet", "mlcvnet", "votenet_dgcnn")
SKIP_PROPAGATION = ("full", "features", "points", "no_denoiser")  # the paper's Full, c1, c2, c3


@dataclass
class DetectorConfig:
    """VoteNet as RfD-Net uses it (paper §3.1, Appendix A.1 and A.4).

    backbone picks the proposal network of Table 4 (BACKBONES); the sizes below are shared.
    """

    backbone: str = "votenet"
    num_input_features: int = 1  # height above the floor, VoteNet's extra channel
    # PointNet++ backbone: 4 set abstraction layers, then 2 feature propagation layers up to SA2,
    # whose centres are the seeds (1024 x 256-d).
    sa_centers: tuple[int, ...] = (2048, 1024, 512, 256)
    sa_radii: tuple[float, ...] = (0.2, 0.4, 0.8, 1.2)
    sa_samples: tuple[int, ...] = (64, 32, 16, 16)
    sa_mlps: tuple[tuple[int, ...], ...] = ((64, 64, 128), (128, 128, 256), (128, 128, 256), (128, 128, 256))
    fp_mlps: tuple[tuple[int, ...], ...] = ((256, 256), (256, 256))
    vote_mlp: tuple[int, ...] = (256, 256)  # hidden layers; the output is xyz offset + feature residual
    # Vote aggregation and proposals: N_p = 256 proposals x D_p = 128.
    num_proposals: int = 256
    aggregation_radius: float = 0.3
    aggregation_samples: int = 16
    aggregation_mlp: tuple[int, ...] = (128, 128, 128)
    proposal_mlp: tuple[int, ...] = (128, 128)  # MLP[128, 128, 69]: hidden layers of the box head
    num_heading_bins: int = 12
    # Objectness targets: positive within 0.3 m of a GT centre, negative beyond 0.6 m.
    objectness_positive: float = 0.3
    objectness_negative: float = 0.6
    objectness_class_weights: tuple[float, float] = (0.2, 0.8)  # negative, positive (VoteNet)
    # Loss weights (Appendix A.4): L_box = L_v + L_c + L_s + L_theta + lambda_l L_l + lambda_obj L_obj.
    lambda_cls: float = 0.1  # inside L_s and L_theta: lambda_cls L_cls + L_reg
    lambda_sem: float = 0.1  # lambda_l
    lambda_obj: float = 0.5
    nms_iou: float = 0.25  # 3D NMS at test (Appendix A.2)
    # Farthest-point sampling of the SA centres and the vote clusters: "exact", the greedy algorithm
    # of PointNet++; "approximate", QuickFPS on the CPU (15-30x faster, coverage radius within ~1%;
    # CUDA stays exact). Not in the paper: the approximation.
    fps: str = "exact"

    def __post_init__(self) -> None:
        if self.backbone not in BACKBONES:
            raise InputError(f"detector: backbone must be one of {', '.join(BACKBONES)}, got {self.backbone!r}")
        if self.fps not in FPS_MODES:
            raise InputError(f"detector: fps must be one of {', '.join(FPS_MODES)}, got {self.fps!r}")
        per_sa = {"sa_radii": self.sa_radii, "sa_samples": self.sa_samples, "sa_mlps": self.sa_mlps}
        if len(self.sa_centers) != 4 or any(len(v) != 4 for v in per_sa.values()):
            raise InputError("detector: sa_centers, sa_radii, sa_samples and sa_mlps need 4 entries each")
        if len(self.fp_mlps) != 2:
            raise InputError("detector: fp_mlps needs 2 entries (SA4 -> SA3 -> SA2)")
        if list(self.sa_centers) != sorted(self.sa_centers, reverse=True):
            raise InputError(f"detector: sa_centers must not increase, got {list(self.sa_centers)}")
        if self.num_proposals > self.sa_centers[1]:
            raise InputError(
                f"detector: num_proposals {self.num_proposals} exceeds the {self.sa_centers[1]} seeds"
            )

    @property
    def num_seeds(self) -> int:
        return self.sa_centers[1]


@dataclass
class DataConfig:
    """Scene sampling and augmentation of the training set (VoteNet practice)."""

    num_points: int = 80_000  # N, points per scene fed to the detector
    max_objects: int = 64  # ground-truth boxes per scene, padded
    augment: bool = True  # training split only
    # The paper gives none; the reference code's: flips about YZ and XZ, rotation about z in +-45 deg,
    # no scaling (configs/cpu-small.yaml keeps VoteNet's SUN RGB-D +-30 deg and 0.9-1.1).
    max_rotation_deg: float = 45.0
    scale_range: tuple[float, float] = (1.0, 1.0)  # global scale jitter


@dataclass
class ShapeConfig:
    """Spatial transformer and shape generator (paper §3.2-3.3, Appendix A.2-A.3, Eq. 3)."""

    num_proposals: int = 10  # N_d, objectness dropout in training (§3.2)
    group_radius: float = 1.0  # r of group & align
    group_points: int = 1024  # M_p points per cluster
    align_hidden: int = 128  # MLP1 / MLP2 width of the (ΔR, Δc) regressor
    # Not in the paper: each entry of ΔR soft-clipped to +-align_max_delta (0: unbounded, the paper's).
    # Unbounded, ΔR grew to a norm of 14 against R^-1's 1.73 in our cpu-small runs, so that the points
    # no longer turned with the box (docs/experiments.md).
    align_max_delta: float = 0.0
    # Not in the paper: the aligned cluster divided by its box's size into the unit cube (Eq. 1 and
    # the reference leave it in metres); False: metres.
    align_to_unit_box: bool = False
    # Not in the paper: boxes reach group & align detached, so the shape loss trains the detector
    # through the proposal features only; False: also through the boxes' centres and headings, as
    # Eq. 1 and the reference's differentiable grouping do.
    detach_boxes: bool = False
    # What the shape code is made from (Table 7): "full", the denoised cluster points with the
    # proposal feature on each (skip propagation); "features" (c1), the proposal feature alone;
    # "points" (c2), the denoised points alone; "no_denoiser" (c3), every cluster point with the
    # feature. c1 and c3 train no denoiser (no L_seg).
    skip_propagation: str = "full"
    denoiser_hidden: int = 128
    code_dim: int = 512  # D_s, the shape code of the skip-propagation encoder
    encoder_hidden: int = 512  # the reference's ResnetPointnet width (the paper's figure gives none)
    latent_dim: int = 32  # L; z = 0 at test
    latent_hidden: int = 128
    decoder_width: int = 256
    decoder_blocks: int = 5  # conditional batch-norm blocks
    num_queries: int = 2048  # occupancy queries per object in training: half inside, half outside
    lambda_seg: float = 100.0  # λ_seg, foreground segmentation inside L_shape
    lambda_shape: float = 5e-3  # λ in L = L_box + λ L_shape
    # Not in the paper: a box residual regressed from each proposal's points (rfdnet.model.box_refiner),
    # trained inside L_shape with weight lambda_refine and Adam rate refiner_lr in every shape stage;
    # the meshes are placed by the refined boxes.
    box_refinement: bool = False
    refiner_hidden: int = 128
    lambda_refine: float = 100.0
    refiner_lr: float = 1e-3

    def __post_init__(self) -> None:
        if self.skip_propagation not in SKIP_PROPAGATION:
            raise InputError(f"shape: skip_propagation must be one of {', '.join(SKIP_PROPAGATION)}, "
                             f"got {self.skip_propagation!r}")
        if self.align_max_delta < 0.0:
            raise InputError(f"shape: align_max_delta must be >= 0 (0: unbounded), got {self.align_max_delta}")

    @property
    def uses_denoiser(self) -> bool:
        """Whether the shape code pools the denoiser's foreground only (full, c2), not every point."""
        return self.skip_propagation in ("full", "points")

    @property
    def seg_weight(self) -> float:
        """λ_seg of L_shape: 0 where the code does not use the denoiser's foreground (c1, c3)."""
        return self.lambda_seg if self.uses_denoiser else 0.0


@dataclass
class InferenceConfig:
    """The test-time pipeline (rfdnet.pipeline): how detections become placed meshes.

    Stored in a weights file beside its network (rfdnet.weights), not read by training. Every step
    that is not in the paper has a field whose off value gives the paper's method.
    """

    # Not in the paper: each box corrected by the network's box refiner (when it has one) before
    # its points are encoded; False: the detector's boxes.
    refine_boxes: bool = True
    # The reference code's test time, not the paper's: proposals whose boxes hold fewer than this
    # many of the input points are dropped before 3D NMS (its remove_empty_box: 5); 0: none dropped.
    min_box_points: int = 0
    # Not in the paper: ΔR soft-clipped at test as the network was trained (ShapeConfig.align_max_delta,
    # a no-op where that is 0); False: unbounded, Eq. 1 as written.
    clip_align_delta: bool = True
    mesh_resolution0: int = 32  # MISE: 32^3 refined twice -> 128^3 (§4 "Implementation"); tracked: from 16^3
    mesh_upsampling_steps: int = 2
    # "mise": Occupancy Networks' MISE, the paper's. Not in the paper, "tracked": the same grid from
    # one refinement more, evaluating only the points the surface needs and refining cells a thin
    # part may cross (rfdnet.mesh.mise.tracked_grid): fewer queries, closer to the dense grid.
    mesh_extraction: str = "mise"
    mesh_threshold: float = 0.5
    # Iso-levels per class (rfdnet.classes.CLASS_NAMES order), chosen on validation data; a mesh takes
    # the level of its proposal's most likely class. Empty: mesh_threshold for every class.
    mesh_class_thresholds: tuple[float, ...] = ()
    # Not in the paper: iterations of the trimmed ICP that fits each placed mesh to the points the
    # denoiser calls its object's, moving its box (rfdnet.mesh.fit); 0: meshes go where the boxes put them.
    mesh_fit_iterations: int = 0
    # Not in the paper: > 0 multiplies each meshed object's score by exp(-d / this many metres), d
    # the mean distance from the points the denoiser calls its object's to its placed mesh
    # (rfdnet.mesh.agreement); 0: the detection's score, objectness x class probability.
    mesh_score_distance: float = 0.0
    # Not in the paper: > 0 puts the bottom of each placed box that ends within this many metres of the
    # scan's floor onto the floor, its top kept (rfdnet.geometry.floor), after the mesh fit; 0: off.
    floor_snap_distance: float = 0.0
    # Not in the paper: > 0 gives each object the coarsest mesh grid (at most resolution0 refined
    # mesh_upsampling_steps times) whose cells along its box's longest side are at most this many
    # metres, so that a bin and a sofa get the same detail per metre; 0: every object the full grid.
    mesh_voxel_size: float = 0.0
    # Not in the paper: > 0 simplifies each placed mesh to within this many metres of the marching
    # cubes mesh, both ways, keeping it watertight (rfdnet.mesh.simplify), after the scores; 0: the
    # full marching cubes meshes. Weights store 0; `predict` and the commands set it (mesh_error_mm).
    mesh_max_error: float = 0.0
    # Not in the paper: > 0 decodes this many shapes per object from latent codes z ~ N(0, I) beside
    # the z = 0 mesh, and gives each object their disagreement as its shape uncertainty
    # (rfdnet.mesh.hypotheses); 0: z = 0 only. Weights store 0; `predict` sets it (shape_samples).
    shape_samples: int = 0

    def __post_init__(self) -> None:
        levels = (self.mesh_threshold, *self.mesh_class_thresholds)
        if not all(0.0 < t < 1.0 for t in levels):
            raise InputError(f"inference: mesh thresholds must lie in (0, 1), got {list(levels)}")
        if len(self.mesh_class_thresholds) not in (0, NUM_CLASSES):
            raise InputError(f"inference: mesh_class_thresholds needs {NUM_CLASSES} entries (one per class) or none, "
                             f"got {len(self.mesh_class_thresholds)}")
        if self.mesh_extraction not in MESH_EXTRACTIONS:
            raise InputError(f"inference: mesh_extraction must be one of {', '.join(MESH_EXTRACTIONS)}, "
                             f"got {self.mesh_extraction!r}")
        if self.mesh_extraction == "tracked" and self.mesh_resolution0 % 2:
            raise InputError(f"inference: tracked mesh extraction starts from mesh_resolution0 / 2, which needs an "
                             f"even mesh_resolution0, got {self.mesh_resolution0}")
        if self.min_box_points < 0:
            raise InputError(f"inference: min_box_points must be >= 0 (0: keep every box), got {self.min_box_points}")
        if self.mesh_fit_iterations < 0:
            raise InputError(f"inference: mesh_fit_iterations must be >= 0 (0: no fit), got {self.mesh_fit_iterations}")
        if not 0.0 <= self.mesh_score_distance < float("inf"):
            raise InputError(f"inference: mesh_score_distance must be a finite number >= 0 (0: detection scores), "
                             f"got {self.mesh_score_distance}")
        if not 0.0 <= self.floor_snap_distance < float("inf"):
            raise InputError(f"inference: floor_snap_distance must be a finite number >= 0 (0: off), "
                             f"got {self.floor_snap_distance}")

        if not 0.0 <= self.mesh_voxel_size < float("inf"):
            raise InputError(f"inference: mesh_voxel_size must be a finite number of metres >= 0 (0: off), "
                             f"got {self.mesh_voxel_size}")
        if not 0.0 <= self.mesh_max_error < float("inf"):
            raise InputError(f"inference: mesh_max_error must be a finite number of metres >= 0 (0: full meshes), "
                             f"got {self.mesh_max_error}")
        if self.shape_samples < 0 or self.shape_samples == 1:
            raise InputError(f"inference: shape_samples must be 0 (off) or at least 2, got {self.shape_samples}")

    def class_thresholds(self) -> tuple[float, ...]:
        """The mesh iso-level of each class -> (NC,) floats."""
        return self.mesh_class_thresholds or (self.mesh_threshold,) * NUM_CLASSES


@dataclass
class TrainConfig:
    """Optimisation of a training run (paper §4 "Implementation"): Adam, lr halved every 80 epochs."""

    lr_pretrain: float = 1e-3  # the detection stage (detector pretraining)
    lr_end_to_end: float = 1e-4  # the completion and joint stages
    lr_step_epochs: int = 80
    lr_decay: float = 0.5
    epochs: int = 240
    batch_size: int = 8  # scenes per optimizer step, over all processes together
    val_every: int = 5  # epochs between validations (and the last epoch); a checkpoint every epoch
    seed: int = 0  # weights, data order and augmentation
    num_workers: int = 4  # DataLoader processes per training process

    def __post_init__(self) -> None:
        for name in ("lr_step_epochs", "epochs", "batch_size", "val_every"):
            if getattr(self, name) < 1:
                raise InputError(f"train: {name} must be at least 1, got {getattr(self, name)}")
        if self.num_workers < 0 or self.seed < 0:
            raise InputError("train: num_workers and seed must be >= 0")
        if min(self.lr_pretrain, self.lr_end_to_end, self.lr_decay) <= 0:
            raise InputError("train: learning rates and lr_decay must be positive")


@dataclass
class RfDNetConfig:
    detector: DetectorConfig = field(default_factory=DetectorConfig)
    data: DataConfig = field(default_factory=DataConfig)
    shape: ShapeConfig = field(default_factory=ShapeConfig)
    inference: InferenceConfig = field(default_factory=InferenceConfig)
    train: TrainConfig = field(default_factory=TrainConfig)


def load_config(path: str | os.PathLike) -> RfDNetConfig:
    """Read a YAML config; a missing file, bad YAML or an unknown key raises InputError.

    A top-level `base: other.yaml` (relative to this file) starts from that config; the keys given
    here override it section by section, so a stage config states only what its stage changes.
    """
    data = _read_yaml_with_base(Path(path), ())
    try:
        return config_from_dict(RfDNetConfig, data)
    except InputError as exc:
        raise InputError(f"{path}: {exc}") from None


def read_config(cls: type, path: str | os.PathLike) -> Any:
    """Config dataclass `cls` from a YAML file of its fields (a `base:` file under it, as load_config)."""
    data = _read_yaml_with_base(Path(path), ())
    try:
        return config_from_dict(cls, data)
    except InputError as exc:
        raise InputError(f"{path}: {exc}") from None


def _read_yaml_with_base(path: Path, seen: tuple[Path, ...]) -> dict:
    if not path.is_file():
        raise InputError(f"{path}: no such config file")
    if path.resolve() in seen:
        raise InputError(f"{path}: config bases form a cycle")
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as exc:
        raise InputError(f"{path}: not valid YAML ({exc.__class__.__name__})") from None
    if not isinstance(data, dict):
        raise InputError(f"{path}: expected a mapping, got {type(data).__name__}")
    base = data.pop("base", None)
    if base is None:
        return data
    return _merge(_read_yaml_with_base(path.parent / str(base), seen + (path.resolve(),)), data)


def _merge(base: dict, override: dict) -> dict:
    """Nested dicts merged key by key; any other value in `override` replaces the base's."""
    merged = dict(base)
    for key, value in override.items():
        merged[key] = _merge(base[key], value) if isinstance(value, dict) and isinstance(base.get(key), dict) else value
    return merged


def save_config(path: str | os.PathLike, config: Any) -> None:
    """Write every field of a config (defaults included) as YAML, atomically."""
    write_text(path, yaml.safe_dump(config_to_dict(config), sort_keys=False))


def config_to_dict(config: Any) -> dict:
    """A config dataclass as plain dicts and lists (what YAML and checkpoints store)."""

    def plain(value: Any) -> Any:
        if dataclasses.is_dataclass(value):
            return {f.name: plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
        if isinstance(value, (tuple, list)):
            return [plain(v) for v in value]
        return value

    return plain(config)


# Configs written before InferenceConfig existed held its fields in `shape:` (weights format 1,
# checkpoints and YAML files of that time); they still load, the fields moved.
_MOVED_TO_INFERENCE = ("mesh_resolution0", "mesh_upsampling_steps", "mesh_threshold", "mesh_class_thresholds",
                       "mesh_fit_iterations", "mesh_score_distance", "floor_snap_distance")


def _upgrade(data: dict) -> dict:
    """An RfDNetConfig mapping of any earlier layout in the current one."""
    shape = data.get("shape")
    if not isinstance(shape, dict):
        return data
    shape = dict(shape)
    if shape.get("feature_dropout", 0.0) not in (0, 0.0):
        raise InputError("config key 'shape.feature_dropout' was removed (an experiment not kept); drop it")
    shape.pop("feature_dropout", None)
    moved = {key: shape.pop(key) for key in _MOVED_TO_INFERENCE if key in shape}
    inference = data.get("inference", {})
    if moved and isinstance(inference, dict):
        clash = sorted(set(moved) & set(inference))
        if clash:
            raise InputError(f"config key {clash[0]!r} is given in both shape: and inference:; keep inference:")
        inference = {**moved, **inference}
    upgraded = {**data, "shape": shape}
    if moved:
        upgraded["inference"] = inference
    return upgraded


# What the networks of weights files and checkpoints written before a key existed were built and
# trained with, where that differs from the key's default (the paper's value).
_STORED_BEFORE = {
    "detector": {"fps": "approximate"},
    "shape": {"align_to_unit_box": True, "detach_boxes": True},
}


def config_from_stored(data: Any) -> "RfDNetConfig":
    """The RfDNetConfig a weights file or checkpoint stored (every key written out): keys it lacks
    because they came later take the values its network was made with, not today's defaults."""
    if isinstance(data, dict):
        data = dict(data)
        for section, before in _STORED_BEFORE.items():
            if isinstance(data.get(section), dict):
                data[section] = {**before, **data[section]}
    return config_from_dict(RfDNetConfig, data)


def config_from_dict(cls: type, data: Any, where: str = "") -> Any:
    """Build config dataclass `cls` from nested dicts; keys left out keep their defaults. An
    RfDNetConfig of an earlier layout (test-time keys under `shape:`) is read as the current one."""
    if not isinstance(data, dict):
        raise InputError(f"{where or 'config'}: expected a mapping, got {type(data).__name__}")
    if cls is RfDNetConfig:
        data = _upgrade(data)
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - names)
    if unknown:
        key = f"{where}.{unknown[0]}" if where else str(unknown[0])
        raise InputError(f"unknown config key {key!r}")
    required = sorted(f.name for f in dataclasses.fields(cls) if f.default is dataclasses.MISSING
                      and f.default_factory is dataclasses.MISSING and f.name not in data)
    if required:
        key = f"{where}.{required[0]}" if where else required[0]
        raise InputError(f"missing config key {key!r}")
    kwargs = {}
    for name, value in data.items():
        key = f"{where}.{name}" if where else name
        kwargs[name] = _convert(value, hints[name], key)
    return cls(**kwargs)


def _convert(value: Any, hint: Any, key: str) -> Any:
    if dataclasses.is_dataclass(hint):
        return config_from_dict(hint, value, key)
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        (hint,) = [a for a in args if a is not type(None)]
        return _convert(value, hint, key)
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise InputError(f"config key {key!r}: expected a list, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(v, args[0], key) for v in value)
        if len(value) != len(args):
            raise InputError(f"config key {key!r}: expected {len(args)} values, got {len(value)}")
        return tuple(_convert(v, a, key) for v, a in zip(value, args))
    if hint is bool:
        if not isinstance(value, bool):
            raise InputError(f"config key {key!r}: expected true or false, got {value!r}")
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise InputError(f"config key {key!r}: expected an integer, got {value!r}")
        return value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise InputError(f"config key {key!r}: expected a number, got {value!r}")
        return float(value)
    if hint is str:
        if not isinstance(value, str):
            raise InputError(f"config key {key!r}: expected a string, got {value!r}")
        return value
    return value
