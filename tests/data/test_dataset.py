import math

import numpy as np
import pytest
import torch

from rfdnet.classes import NUM_CLASSES, REFERENCE_MEAN_SIZES
from rfdnet.data.dataset import SceneDataset, add_height, augment_scene, collate, mean_sizes_from_split
from rfdnet.errors import InputError
from rfdnet.geometry.boxes import points_in_box
from rfdnet.geometry.box_coder import decode_heading, decode_size
from tests.conftest import SCENES, write_box_root


@pytest.fixture
def root(tmp_path):
    write_box_root(tmp_path, points_per_object=500, floor_points=500)
    return tmp_path


def test_sampling_is_deterministic_per_seed_epoch_and_index(root):
    data = SceneDataset(root, "train", num_points=1200, augment=True, seed=3)
    first = data[0]["points"]
    assert torch.equal(first, SceneDataset(root, "train", num_points=1200, augment=True, seed=3)[0]["points"])
    assert not torch.equal(first, SceneDataset(root, "train", num_points=1200, augment=True, seed=4)[0]["points"])
    data.set_epoch(1)
    assert not torch.equal(first, data[0]["points"])
    data.set_epoch(0)
    assert torch.equal(first, data[0]["points"])


def test_sampling_without_replacement_when_possible(root):
    scene_points = 500 + 3 * 500
    fewer = SceneDataset(root, "train", num_points=1200, augment=False)[1]["points"][:, :3].numpy()
    assert len(np.unique(fewer, axis=0)) == 1200
    more = SceneDataset(root, "train", num_points=2500, augment=False)[1]["points"][:, :3].numpy()
    assert more.shape == (2500, 3) and len(np.unique(more, axis=0)) == scene_points


def test_height_is_above_the_floor():
    rng = np.random.default_rng(0)
    points = np.column_stack([rng.uniform(-1, 1, (1000, 2)), np.r_[np.full(900, 0.2), rng.uniform(0.2, 2.2, 100)]])
    height = add_height(points)
    assert height.shape == (1000, 4) and height.dtype == np.float32
    np.testing.assert_allclose(height[:900, 3], 0.0, atol=1e-6)
    np.testing.assert_allclose(height[900:, 3], points[900:, 2] - 0.2, atol=1e-6)


def test_targets_describe_the_boxes(root):
    data = SceneDataset(root, "train", num_points=1500, augment=False, max_objects=8)
    item = data[0]
    boxes, classes = SCENES["room0"]
    k = len(boxes)
    assert item["box_label_mask"].tolist() == [1.0] * k + [0.0] * (8 - k)
    np.testing.assert_allclose(item["boxes"][:k].numpy(), boxes, atol=1e-6)
    assert item["sem_cls_label"][:k].tolist() == classes == item["size_class_label"][:k].tolist()
    heading = decode_heading(item["heading_class_label"], item["heading_residual_label"], 12)
    np.testing.assert_allclose(heading[:k].numpy(), np.asarray(boxes)[:, 6], atol=1e-5)
    sizes = decode_size(item["size_class_label"], item["size_residual_label"], torch.from_numpy(data.mean_sizes))
    np.testing.assert_allclose(sizes[:k].numpy(), np.asarray(boxes)[:, 3:6], atol=1e-5)

    xyz, ids = item["points"][:, :3], item["instance_ids"]
    on = ids >= 0
    assert torch.equal(item["vote_label_mask"].bool(), on)
    np.testing.assert_allclose((xyz + item["vote_label"])[on].numpy(), item["center_label"][ids[on]].numpy(), atol=1e-5)
    assert torch.all(item["vote_label"][~on] == 0)
    assert item["scene_index"].item() == 0


def test_augmentation_keeps_points_inside_their_boxes(root):
    data = SceneDataset(root, "train", num_points=2000, augment=True, max_objects=8)
    headings = set()
    for epoch in range(6):
        data.set_epoch(epoch)
        item = data[1]
        points, ids = item["points"][:, :3].numpy(), item["instance_ids"].numpy()
        boxes = item["boxes"].numpy()
        for k in range(len(SCENES["room1"][0])):
            assert points_in_box(points[ids == k], boxes[k], margin=1e-4).all()
            assert -math.pi <= boxes[k, 6] < math.pi
        headings.add(round(float(boxes[0, 6]), 4))
        np.testing.assert_allclose((item["points"][:, :3] + item["vote_label"])[ids >= 0].numpy(),
                                   boxes[ids[ids >= 0], :3], atol=1e-4)
    assert len(headings) == 6  # every epoch turned the scene differently


def test_flips_map_headings_as_documented():
    box = np.array([[1.0, 2.0, 0.5, 2.0, 1.0, 1.0, 0.4]], np.float32)
    # The box's forward corner point must stay its forward corner point under every flip / turn.
    forward = np.array([[1.0 + math.cos(0.4), 2.0 + math.sin(0.4), 0.5]], np.float32)
    for seed in range(8):
        points, boxes, _ = augment_scene(forward, box, np.random.default_rng(seed), math.radians(30), (0.9, 1.1))
        b = boxes[0]
        expected = b[:3] + b[3] / 2 * np.array([math.cos(b[6]), math.sin(b[6]), 0.0])
        np.testing.assert_allclose(points[0], expected, atol=1e-5)


def test_mean_sizes_from_split(root):
    means = mean_sizes_from_split(root)
    assert means.shape == (NUM_CLASSES, 3)
    np.testing.assert_allclose(means[2], REFERENCE_MEAN_SIZES[2] * 1.1, rtol=1e-5)  # the scaled bookshelf
    np.testing.assert_allclose(means[[0, 1, 3, 4, 5]], REFERENCE_MEAN_SIZES[[0, 1, 3, 4, 5]], rtol=1e-5)
    np.testing.assert_array_equal(means[[6, 7]], REFERENCE_MEAN_SIZES[[6, 7]])  # absent classes


def test_collate_stacks_a_batch(root):
    data = SceneDataset(root, "train", num_points=1000, augment=True, max_objects=8)
    batch = collate([data[0], data[1]])
    assert batch["points"].shape == (2, 1000, 4)
    assert batch["vote_label"].shape == (2, 1000, 3)
    assert batch["center_label"].shape == (2, 8, 3) and batch["size_residual_label"].shape == (2, 8, 3)
    assert batch["heading_class_label"].dtype == torch.int64 and batch["heading_class_label"].shape == (2, 8)
    assert batch["scene_index"].tolist() == [0, 1]


def test_bad_input_raises_input_error(root):
    with pytest.raises(InputError, match="max_objects"):
        SceneDataset(root, "train", num_points=100, augment=False, max_objects=2)[0]
    with pytest.raises(InputError, match="split"):
        SceneDataset(root, "training", num_points=100, augment=False)
    with pytest.raises(InputError, match="no such file"):
        SceneDataset(root, "test", num_points=100, augment=False)


def test_mirroring_flips_reverse_the_canonical_y_axis_of_objects():
    from rfdnet.data.dataset import occupancy_targets
    from rfdnet.data.scene import ShapeSamples
    from rfdnet.geometry.transforms import canonical_to_scene, scene_to_canonical

    box = np.array([[1.0, 2.0, 0.5, 0.8, 1.2, 1.0, 0.7]], np.float32)
    canonical = np.random.default_rng(0).uniform([-0.5, 0.1, -0.5], [0.5, 0.5, 0.5], size=(200, 3))  # y > 0 only
    scene_points = canonical_to_scene(canonical, box[0]).astype(np.float32)
    seen = set()
    for seed in range(16):
        points, boxes, mirrored = augment_scene(scene_points, box, np.random.default_rng(seed), math.radians(30), (0.9, 1.1))
        back = scene_to_canonical(points, boxes[0])
        expected = canonical * [1, -1 if mirrored else 1, 1]
        np.testing.assert_allclose(back, expected, atol=1e-4)
        seen.add(mirrored)
        # Occupancy queries follow the same mirror.
        samples = ShapeSamples(canonical.astype(np.float32), np.ones(200, bool) & (np.arange(200) % 2 == 0), canonical)
        q, o = occupancy_targets(samples, 64, np.random.default_rng(seed), mirrored)
        assert q.shape == (64, 3) and o.sum() == 32
        assert np.all(q[:, 1] < 0) if mirrored else np.all(q[:, 1] > 0)
    assert seen == {True, False}
