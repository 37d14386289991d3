"""Fixtures and builders shared by the tests.

The builders are plain functions, so that a test module can make its configs at import time:
`from tests.conftest import tiny_config`.
"""

import numpy as np
import pytest
import torch
import trimesh

from rfdnet.classes import REFERENCE_MEAN_SIZES
from rfdnet.config import DataConfig, DetectorConfig, InferenceConfig, RfDNetConfig, ShapeConfig, TrainConfig
from rfdnet.data.scene import Scene, save_scene, save_shape, scene_path, write_meta, write_split
from rfdnet.data.shape_sampling import surface_points
from rfdnet.data.synth.furniture import make_furniture
from rfdnet.geometry.transforms import canonical_to_scene, rotz


@pytest.fixture
def one_thread():
    """One intra-op thread: a training run takes the same path on every machine, and tiny tensors
    gain nothing from threads that spin on a shared CPU."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def tiny_detector(**fields) -> DetectorConfig:
    """A detector on 1024 points or so that fits a room or two of furniture in a few hundred CPU steps;
    `fields` override its values. QuickFPS, as the CPU recipes train (the tests' fits were tuned on it)."""
    return DetectorConfig(**{
        "fps": "approximate", "sa_centers": (256, 128, 64, 32), "sa_samples": (16, 8, 8, 8),
        "sa_mlps": ((16, 16, 32), (32, 32, 64), (32, 32, 64), (32, 32, 64)), "fp_mlps": ((64, 64), (64, 64)),
        "vote_mlp": (64, 64), "num_proposals": 128, "aggregation_mlp": (32, 32, 32), "proposal_mlp": (32, 32),
        **fields,
    })


def tiny_shape(**fields) -> ShapeConfig:
    """A shape branch to match tiny_detector: 16 proposals, 256 occupancy queries; `fields` override its
    values."""
    return ShapeConfig(**{
        "num_proposals": 16, "group_radius": 1.2, "group_points": 128, "align_hidden": 32, "denoiser_hidden": 32,
        "code_dim": 64, "encoder_hidden": 64, "latent_dim": 8, "latent_hidden": 32, "decoder_width": 64,
        "num_queries": 256,
        **fields,
    })


TINY_INFERENCE = InferenceConfig(mesh_resolution0=16, mesh_upsampling_steps=1)  # meshes from 16^3 cells refined once


def tiny_config(detector: DetectorConfig | None = None, shape: ShapeConfig | None = None, **sections) -> RfDNetConfig:
    """tiny_detector() and tiny_shape(), or the detector and shape given, with TINY_INFERENCE and the
    default data and train sections, or those given (data=DataConfig(...), inference=...)."""
    return RfDNetConfig(detector=detector or tiny_detector(), shape=shape or tiny_shape(),
                        **{"inference": TINY_INFERENCE, **sections})


TABLE_AND_CHAIR = ((0, (-0.8, 0.3), 0.4), (1, (0.9, -0.5), 2.0))


def write_rooms(root, scene_ids=("room",), splits=("train", "val", "test"), *, floor_points: int = 800,
                object_points: int = 900, objects=TABLE_AND_CHAIR, shape_id: str = "s{object}") -> list[Scene]:
    """Rooms of a floor and procedural furniture, as surface points, written to the dataset root `root`.

    objects: (class id, (x, y), heading) of each object of a room, a heading of None drawn at random.
    shape_id names an object's shape from {scene}, its room's index, and {object}, its own. The splits
    named list every room, the other splits of train, val and test none. One generator, seeded 0,
    draws the rooms in turn.
    """
    rng = np.random.default_rng(0)
    scenes = []
    for s, scene_id in enumerate(scene_ids):
        floor = np.column_stack([rng.uniform(-2, 2, (floor_points, 2)), rng.normal(0, 0.005, floor_points)])
        points, instances, boxes, classes, ids = [floor], [np.full(floor_points, -1)], [], [], []
        for k, (class_id, xy, heading) in enumerate(objects):
            shape = make_furniture(class_id, rng)
            heading = rng.uniform(-np.pi, np.pi) if heading is None else heading
            box = np.array([*xy, shape.size[2] / 2, *shape.size, heading])
            ids.append(shape_id.format(scene=s, object=k))
            save_shape(root, ids[-1], shape.samples, shape.mesh)
            points.append(canonical_to_scene(surface_points(shape.mesh, object_points, rng), box))
            instances.append(np.full(object_points, k))
            boxes.append(box), classes.append(class_id)
        instances = np.concatenate(instances)
        scene = Scene(np.concatenate(points), instances,
                      np.where(instances >= 0, np.array(classes)[instances], -1), boxes, classes, ids)
        save_scene(scene_path(root, scene_id), scene)
        scenes.append(scene)
    for split in ("train", "val", "test"):
        write_split(root, split, list(scene_ids) if split in splits else [])
    write_meta(root, "test", {})
    return scenes


def tiny_room(root) -> Scene:
    """One room, "room", of a floor, a table and a chair, in every split of the dataset root `root`."""
    return write_rooms(root)[0]


# Training tests: a narrower detector, and rooms of random boxes filled with points.
TRAIN_DETECTOR = tiny_detector(
    sa_mlps=((16, 16, 32), (32, 32, 32), (32, 32, 32), (32, 32, 32)), fp_mlps=((32, 32), (32, 32)),
    vote_mlp=(32,), num_proposals=32, aggregation_mlp=(32, 32), proposal_mlp=(32,),
)


def train_config(**train) -> RfDNetConfig:
    """A narrow detector on 1024 points; epochs of 2 steps (3 train scenes, batch 2)."""
    options = dict(epochs=4, batch_size=2, val_every=2, num_workers=0, lr_step_epochs=1) | train
    return RfDNetConfig(detector=TRAIN_DETECTOR, data=DataConfig(num_points=1024), train=TrainConfig(**options))


def random_box_scene(rng: np.random.Generator, num_objects: int = 3) -> Scene:
    """A floor and `num_objects` boxes of the 8 classes filled with points."""
    floor = np.column_stack([rng.uniform(-3, 3, (400, 2)), rng.normal(0, 0.01, 400)])
    parts, instance_ids, semantic_ids, boxes = [floor], [np.full(400, -1)], [np.full(400, -1)], []
    classes = rng.integers(0, 8, num_objects)
    for k, c in enumerate(classes):
        size = REFERENCE_MEAN_SIZES[c]
        center = np.array([rng.uniform(-2, 2), rng.uniform(-2, 2), size[2] / 2])
        boxes.append([*center, *size, rng.uniform(-np.pi, np.pi)])
        local = rng.uniform(-0.5, 0.5, (300, 3)) * size
        parts.append(center + local @ rotz(boxes[-1][6]).T)
        instance_ids.append(np.full(300, k))
        semantic_ids.append(np.full(300, c))
    return Scene(np.concatenate(parts), np.concatenate(instance_ids), np.concatenate(semantic_ids), boxes, classes,
                 [f"shape{k}" for k in range(num_objects)])


def write_train_root(root, num_train: int = 3, num_val: int = 2, seed: int = 0):
    rng = np.random.default_rng(seed)
    ids = [f"scene{i:02d}" for i in range(num_train + num_val)]
    for scene_id in ids:
        save_scene(scene_path(root, scene_id), random_box_scene(rng))
    write_split(root, "train", ids[:num_train])
    write_split(root, "val", ids[num_train:])
    write_split(root, "test", [])
    write_meta(root, "test scenes", {"seed": seed})
    return root


# Dataset and detector tests: boxes standing on a floor, their top and sides scanned.
def box_scene(boxes, classes, points_per_object: int, floor_points: int, seed: int) -> Scene:
    """A floor of background points and, per box, points on its surface (no bottom face)."""
    rng = np.random.default_rng(seed)
    floor = np.column_stack([rng.uniform(-2.5, 2.5, (floor_points, 2)), rng.normal(0, 0.005, floor_points)])
    parts, instance_ids, semantic_ids = [floor], [np.full(floor_points, -1)], [np.full(floor_points, -1)]
    for k, (box, cls) in enumerate(zip(boxes, classes)):
        transform = trimesh.transformations.rotation_matrix(box[6], [0, 0, 1])
        transform[:3, 3] = box[:3]
        mesh = trimesh.creation.box(extents=box[3:6], transform=transform)
        top_and_sides = np.flatnonzero(mesh.face_normals[:, 2] > -0.5)
        mesh = mesh.submesh([top_and_sides], append=True)
        surface, _ = trimesh.sample.sample_surface(mesh, points_per_object, seed=seed * 100 + k)
        parts.append(surface)
        instance_ids.append(np.full(points_per_object, k))
        semantic_ids.append(np.full(points_per_object, cls))
    return Scene(
        points=np.concatenate(parts), instance_ids=np.concatenate(instance_ids),
        semantic_ids=np.concatenate(semantic_ids), boxes=np.asarray(boxes, np.float32).reshape(-1, 7),
        box_classes=np.asarray(classes), shape_ids=np.array([f"s{seed}_{k}" for k in range(len(boxes))]),
    )


def standing_box(x: float, y: float, cls: int, heading: float, scale: float = 1.0) -> list[float]:
    dx, dy, dz = REFERENCE_MEAN_SIZES[cls] * scale
    return [x, y, dz / 2, dx, dy, dz, heading]


# Two small rooms of box "furniture", the data of the detector tests too.
SCENES = {
    "room0": ([standing_box(-1.5, -1.0, 0, 0.3), standing_box(1.2, -1.2, 1, -2.0), standing_box(0.5, 1.5, 3, 1.4)],
              [0, 1, 3]),
    "room1": ([standing_box(-1.2, 1.3, 5, -0.6), standing_box(1.4, 0.2, 2, 2.5, 1.1),
               standing_box(-0.8, -1.4, 4, 0.9)], [5, 2, 4]),
}


def write_box_root(root, points_per_object: int = 1000, floor_points: int = 500) -> None:
    """A dataset root whose train and val splits are both SCENES."""
    for i, (scene_id, (boxes, classes)) in enumerate(SCENES.items()):
        save_scene(scene_path(root, scene_id), box_scene(boxes, classes, points_per_object, floor_points, seed=i))
    write_split(root, "train", list(SCENES))
    write_split(root, "val", list(SCENES))
    write_meta(root, "test boxes", {})
