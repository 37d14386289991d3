"""Torch dataset over a dataset root: sampled points + height, VoteNet augmentation, detection targets."""

from __future__ import annotations

import functools
import math
import os
from pathlib import Path

import numpy as np
import torch
from torch import Tensor
from torch.utils.data import Dataset

from rfdnet.classes import NUM_CLASSES, REFERENCE_MEAN_SIZES
from rfdnet.config import RfDNetConfig
from rfdnet.data.scene import Scene, ShapeSamples, load_scene, load_shape, read_split, scene_path
from rfdnet.errors import InputError
from rfdnet.geometry.box_coder import encode_heading, encode_size
from rfdnet.geometry.transforms import rotz, wrap_angle

SAMPLING_SEED = 0  # the points a scan is subsampled to do not change from run to run


def add_height(points: np.ndarray) -> np.ndarray:
    """VoteNet's extra channel: height above the floor, taken as the 1st percentile of z.

    points: (N, 3) -> (N, 4) float32.
    """
    floor = np.percentile(points[:, 2], 1.0)
    return np.concatenate([points, (points[:, 2:3] - floor)], axis=1).astype(np.float32)


def sample_indices(num_available: int, num_points: int, rng: np.random.Generator) -> np.ndarray:
    """`num_points` indices into `num_available` points: without replacement when there are
    enough, else every point once and the rest drawn again."""
    if num_available >= num_points:
        return rng.choice(num_available, num_points, replace=False)
    extra = rng.choice(num_available, num_points - num_available, replace=True)
    return rng.permutation(np.concatenate([np.arange(num_available), extra]))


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
    xyz = np.asarray(points[:, :3], dtype=np.float32)  # a view of a float32 scan: a 10M-point one is not copied
    if not np.isfinite(xyz).all():
        raise InputError("points: NaN or infinite coordinates; remove them first")
    count = config.data.num_points if max_points is None else max_points
    if count < config.detector.sa_centers[0]:
        raise InputError(f"max_points {count} is below the detector's {config.detector.sa_centers[0]} first centres")
    xyz = xyz[sample_indices(len(xyz), count, np.random.default_rng(seed))]
    features = add_height(xyz)[:, :3 + config.detector.num_input_features]
    return torch.from_numpy(features)[None]


def augment_scene(points: np.ndarray, boxes: np.ndarray, rng: np.random.Generator, max_rotation: float,
                  scale_range: tuple[float, float]) -> tuple[np.ndarray, np.ndarray, bool]:
    """Random flips about the YZ and XZ planes, rotation about z in +-max_rotation, global scale.

    points: (N, 3), boxes: (K, 7) -> both transformed the same way (headings wrapped), and whether
    the scene is now mirrored. A flip about YZ maps heading h -> pi - h, about XZ h -> -h; a
    rotation by a adds a. A box keeps its forward axis under a flip, so a mirrored scene holds
    mirrored objects: their canonical y axis is reversed (shape targets must follow).
    """
    points, boxes = points.astype(np.float64).copy(), boxes.astype(np.float64).copy()
    flip_x, flip_y = rng.random() < 0.5, rng.random() < 0.5
    if flip_x:
        points[:, 0] *= -1
        boxes[:, 0] *= -1
        boxes[:, 6] = np.pi - boxes[:, 6]
    if flip_y:
        points[:, 1] *= -1
        boxes[:, 1] *= -1
        boxes[:, 6] = -boxes[:, 6]
    angle = rng.uniform(-max_rotation, max_rotation)
    rot = rotz(angle)
    points = points @ rot.T
    boxes[:, :3] = boxes[:, :3] @ rot.T
    boxes[:, 6] += angle
    scale = rng.uniform(*scale_range)
    points *= scale
    boxes[:, :6] *= scale
    boxes[:, 6] = wrap_angle(boxes[:, 6])
    return points.astype(np.float32), boxes.astype(np.float32), bool(flip_x != flip_y)


@functools.lru_cache(maxsize=512)
def _cached_shape(root: str, shape_id: str) -> ShapeSamples:
    """Shape samples, read once per worker: an epoch revisits every object (about 0.2 MB each)."""
    return load_shape(root, shape_id)


def occupancy_targets(samples: ShapeSamples, num_queries: int, rng: np.random.Generator, mirrored: bool = False
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Training queries of one shape: half inside, half outside (paper Appendix A.3).

    -> points (num_queries, 3) canonical float32, occupancies (num_queries,) float32. A side
    with too few samples is drawn with replacement; `mirrored` reverses canonical y.
    """
    inside, outside = np.flatnonzero(samples.occupancies), np.flatnonzero(~samples.occupancies)
    half = num_queries // 2
    picks = []
    for pool, count in ((inside, half), (outside, num_queries - half)):
        if len(pool) == 0:  # a degenerate shape: fill from the other side
            pool = inside if len(outside) == 0 else outside
        picks.append(rng.choice(pool, count, replace=len(pool) < count))
    index = np.concatenate(picks)
    points = samples.points[index].astype(np.float32)
    if mirrored:
        points[:, 1] *= -1
    return points, samples.occupancies[index].astype(np.float32)


def mean_sizes_from_split(root: str | os.PathLike, split: str = "train") -> np.ndarray:
    """Mean box size of each class over a split -> (NC, 3); classes absent there keep
    rfdnet.classes.REFERENCE_MEAN_SIZES."""
    sums = np.zeros((NUM_CLASSES, 3))
    counts = np.zeros(NUM_CLASSES)
    for scene_id in read_split(root, split):
        scene = load_scene(scene_path(root, scene_id))
        np.add.at(sums, scene.box_classes, scene.boxes[:, 3:6])
        np.add.at(counts, scene.box_classes, 1)
    means = REFERENCE_MEAN_SIZES.astype(np.float64).copy()
    seen = counts > 0
    means[seen] = sums[seen] / counts[seen, None]
    return means.astype(np.float32)


class SceneDataset(Dataset):
    """Scenes of one split of a dataset root, as the detector and its losses take them.

    Item i of epoch e is drawn with a generator seeded by (seed, e, i): the same sample on every
    run and in every DataLoader worker. With `augment`, the scene is flipped, rotated and scaled
    (see augment_scene) before its targets are made. `mean_sizes` (NC, 3) defaults to the training
    split's class means.
    """

    def __init__(self, root: str | os.PathLike, split: str, num_points: int, augment: bool, max_objects: int = 64,
                 seed: int = 0, *, mean_sizes: np.ndarray | None = None, num_heading_bins: int = 12,
                 max_rotation: float = math.radians(30.0), scale_range: tuple[float, float] = (0.9, 1.1),
                 num_queries: int = 0):
        self.root = Path(root)
        self.split = split
        self.scene_ids = read_split(root, split)
        self.num_points, self.augment, self.max_objects, self.seed = num_points, augment, max_objects, seed
        self.num_heading_bins = num_heading_bins
        self.max_rotation, self.scale_range = max_rotation, scale_range
        self.num_queries = num_queries  # occupancy queries per object; 0: detection targets only
        self.mean_sizes = mean_sizes_from_split(root) if mean_sizes is None else np.asarray(mean_sizes, np.float32)
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __len__(self) -> int:
        return len(self.scene_ids)

    def load(self, index: int) -> Scene:
        return load_scene(scene_path(self.root, self.scene_ids[index]))

    def __getitem__(self, index: int) -> dict[str, Tensor]:
        """points (N, 4) xyz + height; center_label (K, 3); heading_class_label, heading_residual_label,
        size_class_label, sem_cls_label, box_label_mask (K,); size_residual_label (K, 3); boxes (K, 7);
        vote_label (N, 3) object centre minus point; vote_label_mask, instance_ids (N,); scene_index ()."""
        scene = self.load(index)
        num_objects = scene.num_objects
        if len(scene.points) == 0:
            raise InputError(f"scene {self.scene_ids[index]}: no points")
        if num_objects > self.max_objects:
            raise InputError(
                f"scene {self.scene_ids[index]}: {num_objects} objects; max_objects is {self.max_objects}"
            )
        rng = np.random.default_rng((self.seed, self.epoch, index))
        choice = sample_indices(len(scene.points), self.num_points, rng)
        points, instance_ids = scene.points[choice], scene.instance_ids[choice]
        boxes = scene.boxes
        if self.augment:
            points, boxes, mirrored = augment_scene(points, boxes, rng, self.max_rotation, self.scale_range)
        else:
            mirrored = False

        k = self.max_objects
        padded = np.zeros((k, 7), np.float32)
        padded[:num_objects] = boxes
        classes = np.zeros(k, np.int64)
        classes[:num_objects] = scene.box_classes
        mask = np.zeros(k, np.float32)
        mask[:num_objects] = 1.0

        padded_t, classes_t = torch.from_numpy(padded), torch.from_numpy(classes)
        heading_class, heading_residual = encode_heading(padded_t[:, 6], self.num_heading_bins)
        size_residual = encode_size(padded_t[:, 3:6], classes_t, torch.from_numpy(self.mean_sizes))

        on_object = instance_ids >= 0
        vote = np.zeros((self.num_points, 3), np.float32)
        vote[on_object] = boxes[instance_ids[on_object], :3] - points[on_object]
        item = {
            "points": torch.from_numpy(add_height(points)),
            "center_label": padded_t[:, :3].clone(),
            "heading_class_label": heading_class,
            "heading_residual_label": heading_residual,
            "size_class_label": classes_t,
            "size_residual_label": size_residual * torch.from_numpy(mask)[:, None],
            "sem_cls_label": classes_t.clone(),
            "box_label_mask": torch.from_numpy(mask),
            "boxes": padded_t,
            "vote_label": torch.from_numpy(vote),
            "vote_label_mask": torch.from_numpy(on_object.astype(np.int64)),
            "instance_ids": torch.from_numpy(instance_ids.astype(np.int64)),
            "scene_index": torch.tensor(index, dtype=torch.int64),
        }
        if self.num_queries:
            item.update(self._shape_targets(scene, rng, mirrored))
        return item

    def _shape_targets(self, scene: Scene, rng: np.random.Generator, mirrored: bool) -> dict[str, Tensor]:
        """occupancy_points (K, Q, 3) canonical and occupancies (K, Q) of every object (padded)."""
        k, q = self.max_objects, self.num_queries
        points, labels = np.zeros((k, q, 3), np.float32), np.zeros((k, q), np.float32)
        for i, shape_id in enumerate(scene.shape_ids):
            points[i], labels[i] = occupancy_targets(_cached_shape(str(self.root), str(shape_id)), q, rng, mirrored)
        return {"occupancy_points": torch.from_numpy(points), "occupancies": torch.from_numpy(labels)}


def collate(items: list[dict[str, Tensor]]) -> dict[str, Tensor]:
    """Stack the items of a batch key by key: (B, ...)."""
    return {key: torch.stack([item[key] for item in items]) for key in items[0]}
