import numpy as np
import pytest

from rfdnet.data.synth.room import RoomConfig, generate_layout
from rfdnet.data.synth.tripod import (
    TripodConfig, even_density, keep_probability, range_sigma, scan_tripod, tripod_stations,
)
from tests.data.synth.test_room import BoxSource
from tests.data.synth.test_scanner import _box, _floor, assert_objects_in_their_boxes

COARSE = TripodConfig(step=1.0, voxel=0.03)  # ~54K rays a station: a few seconds a test
SMALL_ROOMS = RoomConfig(side=(3.0, 5.0), objects=(3, 6), distractors=(1, 2))


@pytest.fixture(scope="module")
def room():
    rng = np.random.default_rng(7)
    layout = generate_layout(BoxSource(), rng, SMALL_ROOMS)
    stations = tripod_stations(layout.is_free, layout.room.bounds, rng, COARSE)
    meshes, labels = layout.scan_meshes()
    points, point_labels = scan_tripod(meshes, labels, stations, rng, 20_000, COARSE)
    return layout, stations, points, point_labels


def test_stations_stand_on_free_floor_at_tripod_height(room):
    layout, stations, _, _ = room
    assert 2 <= len(stations) <= 4
    assert layout.is_free(stations[:, :2], 0.0).all()
    assert np.all((stations[:, 2] >= 1.2) & (stations[:, 2] <= 1.7))
    a, b = (tripod_stations(layout.is_free, layout.room.bounds, np.random.default_rng(3), COARSE) for _ in range(2))
    assert np.array_equal(a, b)


def test_scan_is_labelled_points_in_the_room(room):
    layout, _, points, labels = room
    assert points.shape == (20_000, 3) and points.dtype == np.float32 and labels.dtype == np.int32
    lo, hi = layout.room.bounds
    inside = np.all((points[:, :2] >= lo - 0.25) & (points[:, :2] <= hi + 0.25), axis=1)
    assert inside.mean() > 0.95  # the rest lies on the floor seen through doorways
    assert np.all(points[:, 2] >= -0.06) and np.all(points[:, 2] <= layout.room.height + 0.01)
    assert_objects_in_their_boxes(layout, points, labels, 0.02)


def test_no_point_beyond_max_range_of_every_station():
    config = TripodConfig(step=1.0, voxel=0.02, max_range=2.5)
    stations = np.array([[0.0, 0.0, 1.5], [1.0, 0.5, 1.3]])
    walls = [_box([-5, -5, 0], [-4.9, 5, 3]), _box([4.9, -5, 0], [5, 5, 3]), _box([-5, 4.9, 0], [5, 5, 3])]
    points, _ = scan_tripod([_floor(6.0), *walls], np.full(4, -1), stations, np.random.default_rng(0), 5000, config)
    reach = np.linalg.norm(points[:, None].astype(np.float64) - stations[None], axis=-1).min(axis=1)
    assert reach.max() <= config.max_range + 1e-5
    assert reach.max() > config.max_range - 0.3  # the floor reaches as far as the scanner does
    assert reach.min() >= config.min_range - 0.01


def test_density_is_evened_on_the_voxel_grid():
    # Fine rays on a near floor: a station sends many rays into each near cell.
    config = TripodConfig(step=0.5, voxel=0.05, max_range=4.0, stations=(1, 1))
    stations = np.array([[0.0, 0.0, 1.4]])
    rng = np.random.default_rng(1)
    points, _ = scan_tripod([_floor(3.0)], np.array([-1]), stations, rng, 3000, config)
    cells = np.floor(points.astype(np.float64) / config.voxel).astype(np.int64)
    _, counts = np.unique(cells, axis=0, return_counts=True)
    assert counts.max() == 1
    # Evened: as many points near the station as farther off, per square metre of floor (the floor
    # within 0.8 m lies below the sweep's -60 degrees).
    r = np.linalg.norm(points[:, :2], axis=1)

    def density(a, b):
        return ((r > a) & (r < b)).sum() / (np.pi * (b ** 2 - a ** 2))

    near, far = density(1.0, 1.5), density(1.8, 2.3)
    assert 0.6 < near / far < 1.6


def test_even_density_keeps_one_point_per_cell():
    points = np.random.default_rng(2).uniform(0, 1, (20_000, 3))
    kept = even_density(points, 0.25, np.random.default_rng(0))
    assert len(kept) == 64 and len(np.unique(kept)) == 64


def test_returns_drop_at_grazing_incidence_and_when_dark_and_far():
    config = TripodConfig()
    angles = np.deg2rad([0.0, 45.0, 70.0, 80.0, 88.0, 89.5])
    keep = keep_probability(np.full(6, 2.0), np.cos(angles), np.full(6, 0.8), config)
    assert keep[0] > 0.99 and keep[-1] == 0.0
    assert np.all(np.diff(keep) <= 0) and keep[3] < 0.6
    dark_far = keep_probability(np.array([2.0, 12.0]), np.ones(2), np.array([0.05, 0.05]), config)
    assert dark_far[0] > 0.9 and dark_far[1] < 0.3
    assert keep_probability(np.array([10.0]), np.ones(1), np.array([0.1]), config)[0] == pytest.approx(0.5)


def test_range_noise_is_millimetres():
    config = TripodConfig(step=0.5, voxel=0.005, grazing=(89.0, 90.0), albedo=(0.9, 0.9))
    assert 0.0015 <= range_sigma(1.0, config) <= 0.003 and 0.003 <= range_sigma(10.0, config) <= 0.005
    wall = _box([3.0, -2, -1], [3.1, 2, 4])
    station = np.array([[0.0, 0.0, 1.5]])
    points, _ = scan_tripod([wall], np.array([-1]), station, np.random.default_rng(3), 4000, config)
    rel = points.astype(np.float64) - station
    length = np.linalg.norm(rel, axis=1)
    true = 3.0 * length / rel[:, 0]
    z = (length - true) / range_sigma(true, config)
    assert np.std(z) == pytest.approx(1.0, abs=0.1) and abs(np.mean(z)) < 0.1
