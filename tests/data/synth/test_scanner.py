import numpy as np
import pytest
import trimesh
import trimesh.ray

from rfdnet.data.synth import scanner
from rfdnet.data.synth.room import generate_layout
from rfdnet.data.synth.scanner import ScannerConfig, Trajectory, depth_sigma, look_at, scan_room, walk_trajectory
from rfdnet.geometry.boxes import points_in_box
from tests.data.synth.test_room import BoxSource

EXACT = ScannerConfig(noise=(0.0, 0.0, 0.0), outlier_fraction=0.0, width=120, height=90)


def _box(lo, hi) -> trimesh.Trimesh:
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return trimesh.creation.box(extents=hi - lo, transform=trimesh.transformations.translation_matrix((lo + hi) / 2))


def _floor(half: float = 4.0) -> trimesh.Trimesh:
    return _box([-half, -half, -0.05], [half, half, 0.0])


def test_face_against_a_wall_is_never_seen():
    wall = _box([-0.2, -3, 0], [0.0, 3, 2.5])              # inner face at x = 0
    cabinet = _box([0.0, -0.5, 0.0], [0.5, 0.5, 0.8])      # back face touching it
    cams = np.array([[x, y, 1.5] for x in (1.5, 2.5) for y in (-1.5, -0.5, 0.5, 1.5)])
    trajectory = look_at(cams, [0.25, 0.0, 0.4])
    points, labels = scan_room([_floor(), wall, cabinet], np.array([-1, -1, 0]), trajectory,
                               np.random.default_rng(0), 40_000, EXACT)
    behind = (np.abs(points[:, 0]) < 0.002) & (np.abs(points[:, 1]) < 0.49) & (points[:, 2] < 0.79)
    assert not np.any(behind & (labels == 0))   # the cabinet's back face
    assert not np.any(behind & (labels == -1))  # the wall behind the cabinet
    front = (np.abs(points[:, 0] - 0.5) < 0.002) & (labels == 0)
    assert front.sum() > 1000
    wall_seen = (np.abs(points[:, 0]) < 0.002) & (np.abs(points[:, 1]) > 0.6) & (labels == -1)
    assert wall_seen.sum() > 1000


def _table() -> trimesh.Trimesh:
    parts = [_box([-0.6, -0.6, 0.7], [0.6, 0.6, 0.75])]
    for sx in (-1, 1):
        for sy in (-1, 1):
            c = np.array([sx * 0.55, sy * 0.55])
            parts.append(_box([*(c - 0.025), 0.0], [*(c + 0.025), 0.7]))
    return trimesh.util.concatenate(parts)


@pytest.mark.parametrize("with_table", [True, False])
def test_floor_under_a_table_is_not_seen(with_table):
    ring = [(0.75, 0), (-0.75, 0), (0, 0.75), (0, -0.75), (0.8, 0.8), (-0.8, 0.8), (0.8, -0.8), (-0.8, -0.8)]
    trajectory = look_at(np.array([[x, y, 1.5] for x, y in ring]), [0.0, 0.0, 0.0])
    meshes = [_floor(), _table()] if with_table else [_floor()]
    labels = np.array([-1, 0] if with_table else [-1])
    points, point_labels = scan_room(meshes, labels, trajectory, np.random.default_rng(1), 30_000, EXACT)
    floor = (point_labels == -1) & (points[:, 2] < 0.005)
    under = floor & np.all(np.abs(points[:, :2]) < 0.25, axis=1)
    around = floor & np.any(np.abs(points[:, :2]) > 0.7, axis=1)
    assert around.sum() > 1000
    if with_table:
        assert under.sum() == 0
    else:  # the same cameras do look there: the table is what hides it
        assert under.sum() > 1000


def test_points_carry_the_label_of_the_mesh_they_lie_on():
    a, b = _box([1, -1, 0], [1.6, -0.2, 0.9]), _box([-1.5, 0.5, 0], [-0.8, 1.5, 0.5])
    other = _box([0.8, 1.0, 0], [1.4, 1.6, 1.2])
    boxes = {0: np.array([1.3, -0.6, 0.45, 0.6, 0.8, 0.9, 0.0]), 1: np.array([-1.15, 1.0, 0.25, 0.7, 1.0, 0.5, 0.0])}
    distractor = np.array([1.1, 1.3, 0.6, 0.6, 0.6, 1.2, 0.0])
    cams = np.array([[3 * np.cos(t), 3 * np.sin(t), 1.5] for t in np.linspace(0, 2 * np.pi, 8, endpoint=False)])
    points, labels = scan_room([_floor(), a, b, other], np.array([-1, 0, 1, -1]), look_at(cams, [0, 0, 0.3]),
                               np.random.default_rng(2), 30_000, EXACT)
    for k, box in boxes.items():
        assert (labels == k).sum() > 300
        assert points_in_box(points[labels == k], box, 0.001).all()
    on_distractor = points_in_box(points, distractor, 0.001)
    assert on_distractor.sum() > 300 and np.all(labels[on_distractor] == -1)
    assert set(np.unique(labels).tolist()) == {-1, 0, 1}
    assert points.dtype == np.float32 and labels.dtype == np.int32


def test_depth_noise_follows_the_kinect_model():
    config = ScannerConfig(outlier_fraction=0.0)
    assert 0.001 <= depth_sigma(1.0, config) <= 0.003   # millimetres at 1 m
    assert 0.015 <= depth_sigma(4.0, config) <= 0.04    # centimetres at 4 m
    for d in (1.0, 3.5):
        wall = _box([d, -10, -10], [d + 0.1, 10, 10])
        trajectory = Trajectory(np.zeros((2, 3)), np.zeros(2), np.zeros(2))
        points, _ = scan_room([wall], np.array([-1]), trajectory, np.random.default_rng(3), 20_000, config)
        points = points.astype(np.float64)
        length = np.linalg.norm(points, axis=1)
        true = d * length / points[:, 0]  # noise moves a point along its ray only
        z = (length - true) / depth_sigma(true, config)
        assert np.std(z) == pytest.approx(1.0, abs=0.05)
        assert abs(np.mean(z)) < 0.05


def test_outliers_are_few_background_and_in_front_of_surfaces():
    config = ScannerConfig(noise=(0.0, 0.0, 0.0), outlier_fraction=0.004)
    box = np.array([2.0, 0.0, 0.5, 1.0, 2.0, 1.0, 0.0])
    cams = np.array([[0.0, y, 1.5] for y in (-0.5, 0.5)])
    points, labels = scan_room([_box([1.5, -1, 0], [2.5, 1, 1])], np.array([0]), look_at(cams, box[:3]),
                               np.random.default_rng(4), 10_000, config)
    assert (labels == -1).sum() == 40
    assert points_in_box(points[labels == 0], box, 0.001).all()
    outliers = points[labels == -1]
    assert not points_in_box(outliers, box, 0.001).any()  # in front of the surface, never behind it
    assert np.all(np.linalg.norm(outliers[:, None] - cams[None], axis=-1).min(axis=1) <= config.max_range)


def test_near_surfaces_get_more_points():
    near, far = _box([1.0, -0.6, 1.0], [1.3, -0.3, 1.3]), _box([3.0, 0.3, 1.0], [3.3, 0.6, 1.3])
    trajectory = Trajectory(np.array([[0.0, 0.0, 1.15]]), np.zeros(1), np.zeros(1))
    _, labels = scan_room([near, far], np.array([0, 1]), trajectory, np.random.default_rng(5), 5000, EXACT)
    assert (labels == 0).sum() > 4 * (labels == 1).sum() > 0


def test_few_returns_are_sampled_with_replacement():
    tiny = _box([2.0, -0.05, 1.45], [2.1, 0.05, 1.55])
    trajectory = Trajectory(np.array([[0.0, 0.0, 1.5]]), np.zeros(1), np.zeros(1))
    points, labels = scan_room([tiny], np.array([0]), trajectory, np.random.default_rng(6), 5000, EXACT)
    assert len(points) == 5000 and np.all(labels == 0)
    assert len(np.unique(points, axis=0)) < 5000


def test_missing_embree_fails_loudly(monkeypatch):
    monkeypatch.setattr(trimesh.ray, "has_embree", False)
    with pytest.raises(RuntimeError, match="embree"):
        scan_room([_floor()], np.array([-1]), look_at(np.array([[0, 0, 1.5]]), [1, 0, 0]),
                  np.random.default_rng(0), 100, EXACT)


def test_walk_stays_on_free_floor_at_eye_height():
    layout = generate_layout(BoxSource(), np.random.default_rng(11))
    targets = np.array([o.box[:3] for o in layout.objects])
    config = ScannerConfig(views=30)
    a = walk_trajectory(layout.is_free, layout.room.bounds, np.random.default_rng(0), config, targets)
    b = walk_trajectory(layout.is_free, layout.room.bounds, np.random.default_rng(0), config, targets)
    assert np.array_equal(a.positions, b.positions) and np.array_equal(a.yaw, b.yaw)
    assert len(a) == 30
    assert layout.is_free(a.positions[:, :2], 0.0).all()
    assert np.all((a.positions[:, 2] > 1.2) & (a.positions[:, 2] < 1.8))
    assert np.all((a.pitch < 0) & (a.pitch > np.deg2rad(-60)))
    # Waypoints spread out: the walk covers much of the room.
    extent = a.positions[:, :2].max(0) - a.positions[:, :2].min(0)
    assert np.all(extent > 0.4 * (layout.room.bounds[1] - layout.room.bounds[0]))


def test_scanned_room_points_lie_in_their_boxes():
    config = ScannerConfig(views=24)
    for seed in range(3):
        rng = np.random.default_rng(seed)
        layout = generate_layout(BoxSource(), rng)
        trajectory = walk_trajectory(layout.is_free, layout.room.bounds, rng, config,
                                     np.array([o.box[:3] for o in layout.objects]))
        meshes, mesh_labels = layout.scan_meshes()
        points, labels = scan_room(meshes, mesh_labels, trajectory, rng, 20_000, config)
        assert len(points) == 20_000
        assert_objects_in_their_boxes(layout, points, labels, 0.05)


def assert_objects_in_their_boxes(layout, points: np.ndarray, labels: np.ndarray, margin: float,
                                  share: float = 0.98, seen: float = 0.8) -> None:
    """Each labelled object with 20 points or more has `share` of them in its box grown by `margin`,
    and at least `seen` of the objects have that many; no label names a missing object."""
    found = 0
    for k, obj in enumerate(layout.labelled):
        mine = points[labels == k]
        if len(mine) >= 20:
            found += 1
            assert points_in_box(mine, obj.box, margin).mean() >= share
    assert found >= seen * len(layout.labelled)
    assert set(np.unique(labels).tolist()) <= {-1, *range(len(layout.labelled))}


def test_rays_cover_the_field_of_view():
    config = ScannerConfig(width=4, height=3, fov=(90.0, 60.0))
    origins, directions = scanner.camera_rays(Trajectory(np.zeros((1, 3)), np.zeros(1), np.zeros(1)), config)
    assert origins.shape == directions.shape == (12, 3)
    assert np.allclose(np.linalg.norm(directions, axis=1), 1.0)
    assert np.all(directions[:, 0] > 0)
    horizontal = np.degrees(np.arctan2(-directions[:, 1], directions[:, 0]))  # right is -y at yaw 0
    vertical = np.degrees(np.arctan2(directions[:, 2], directions[:, 0]))
    assert horizontal.min() < -20 and horizontal.max() > 20 and abs(horizontal.max()) < 45
    assert vertical[0] > 0 > vertical[-1] and abs(vertical[0]) < 30  # first row is the top
