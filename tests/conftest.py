"""Fixtures and builders shared by the tests.

The builders are plain functions, so that a test module can make its configs at import time:
`from tests.conftest import tiny_config`.
"""

import numpy as np
import pytest
import torch

from rfdnet.config import DetectorConfig, InferenceConfig, RfDNetConfig, ShapeConfig
from rfdnet.data.scene import Scene, save_scene, save_shape, scene_path, write_meta, write_split
from rfdnet.data.shape_sampling import surface_points
from rfdnet.data.synth.furniture import make_furniture
from rfdnet.geometry.transforms import canonical_to_scene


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
    `fields` override its values."""
    return DetectorConfig(**{
        "sa_centers": (256, 128, 64, 32), "sa_samples": (16, 8, 8, 8),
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
