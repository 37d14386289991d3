import numpy as np
import pytest
import trimesh

from rfdnet.geometry.boxes import bev_intersection_area, box_corners, iou_3d, iou_bev, points_in_box
from rfdnet.geometry.transforms import rotz

UNIT = np.array([0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 0.0])


def iou(a, b) -> float:
    return float(iou_3d(np.asarray(a, dtype=float)[None], np.asarray(b, dtype=float)[None])[0, 0])


def shifted(box, dx=0.0, dy=0.0, dz=0.0, heading=None):
    out = np.array(box, dtype=float)
    out[:3] += [dx, dy, dz]
    if heading is not None:
        out[6] = heading
    return out


def random_boxes(rng, n, spread=1.0):
    return np.concatenate(
        [rng.uniform(-spread, spread, (n, 3)), rng.uniform(0.3, 2.0, (n, 3)), rng.uniform(-np.pi, np.pi, (n, 1))],
        axis=1,
    )


def box_mesh(box):
    transform = np.eye(4)
    transform[:3, :3] = rotz(box[6])
    transform[:3, 3] = box[:3]
    return trimesh.creation.box(extents=box[3:6], transform=transform)


def test_identical_boxes_have_iou_one():
    box = np.array([1.0, -2.0, 0.5, 0.7, 1.3, 0.4, 0.6])
    assert iou(box, box) == pytest.approx(1.0, abs=1e-12)


def test_disjoint_and_touching_boxes_have_iou_zero():
    assert iou(UNIT, shifted(UNIT, dx=3.0)) == 0.0
    assert iou(UNIT, shifted(UNIT, dx=1.0)) == pytest.approx(0.0, abs=1e-12)
    assert iou(UNIT, shifted(UNIT, dz=1.0)) == 0.0
    # A rotated box touching only along an edge
    rotated = shifted(UNIT, dx=0.5 + np.sqrt(0.5), heading=np.pi / 4)
    assert iou(UNIT, rotated) == pytest.approx(0.0, abs=1e-12)


def test_nested_box():
    big = np.array([0.0, 0.0, 0.0, 2.0, 2.0, 2.0, 0.3])
    assert iou(UNIT, big) == pytest.approx(1 / 8)


def test_half_offset_cubes():
    # overlap 0.5, union 1.5
    assert iou(UNIT, shifted(UNIT, dx=0.5)) == pytest.approx(1 / 3)


def test_square_against_itself_rotated_45_degrees():
    # The overlap is a regular octagon of area 2(sqrt2 - 1).
    overlap = 2 * (np.sqrt(2) - 1)
    assert iou(UNIT, shifted(UNIT, heading=np.pi / 4)) == pytest.approx(overlap / (2 - overlap))
    assert bev_intersection_area(UNIT[None], shifted(UNIT, heading=np.pi / 4)[None])[0] == pytest.approx(overlap)


def test_z_offset_halves_the_overlap():
    # overlap 0.5, union 1.5
    assert iou(UNIT, shifted(UNIT, dz=0.5)) == pytest.approx(1 / 3)
    tall = np.array([0.0, 0.0, 0.0, 1.0, 1.0, 2.0, 0.0])
    assert iou(tall, shifted(tall, dz=1.0)) == pytest.approx(1 / 3)


def test_heading_pi_is_the_same_box():
    box = np.array([0.2, 0.1, 0.0, 0.6, 1.4, 0.9, 0.0])
    assert iou(box, shifted(box, heading=np.pi)) == pytest.approx(1.0, abs=1e-12)
    assert iou(box, shifted(box, heading=-np.pi)) == pytest.approx(1.0, abs=1e-12)


def test_zero_size_boxes_score_zero():
    flat = np.array([0.0, 0.0, 0.0, 1.0, 0.0, 1.0, 0.0])
    point = np.zeros(7)
    assert iou(flat, UNIT) == 0.0
    assert iou(flat, flat) == 0.0
    assert iou(point, point) == 0.0


def test_symmetric_and_shaped():
    rng = np.random.default_rng(0)
    a, b = random_boxes(rng, 40), random_boxes(rng, 25)
    ab, ba = iou_3d(a, b), iou_3d(b, a)
    assert ab.shape == (40, 25) and ab.dtype == np.float64
    np.testing.assert_allclose(ab, ba.T, atol=1e-12)
    assert np.all((ab >= 0) & (ab <= 1))
    assert (ab > 0).any() and (ab == 0).any()
    assert iou_3d(a[:0], b).shape == (0, 25)


def test_matches_exact_mesh_intersection():
    rng = np.random.default_rng(1)
    a, b = random_boxes(rng, 12, spread=0.5), random_boxes(rng, 12, spread=0.5)
    got = iou_3d(a, b).diagonal()
    for i in range(len(a)):
        volume = trimesh.boolean.intersection([box_mesh(a[i]), box_mesh(b[i])], engine="manifold").volume
        expected = volume / (np.prod(a[i, 3:6]) + np.prod(b[i, 3:6]) - volume)
        assert got[i] == pytest.approx(expected, rel=1e-6, abs=1e-9)  # manifold rounds to float32


def test_matches_monte_carlo():
    rng = np.random.default_rng(2)
    a, b = random_boxes(rng, 10, spread=0.4), random_boxes(rng, 10, spread=0.4)
    got = iou_3d(a, b).diagonal()
    for i in range(len(a)):
        # Uniform samples in a; the fraction inside b gives the intersection volume.
        local = rng.uniform(-0.5, 0.5, (100_000, 3)) * a[i, 3:6]
        samples = local @ rotz(a[i, 6]).T + a[i, :3]
        volume_a, volume_b = np.prod(a[i, 3:6]), np.prod(b[i, 3:6])
        inter = points_in_box(samples, b[i]).mean() * volume_a
        assert got[i] == pytest.approx(inter / (volume_a + volume_b - inter), abs=1e-2)
    assert got.max() > 0.1


def test_iou_bev_ignores_height():
    box = np.array([0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 0.0])
    other = np.array([0.5, 0.0, 5.0, 1.0, 1.0, 3.0, 0.0])
    assert iou_bev(box[None], other[None])[0, 0] == pytest.approx(1 / 3)
    assert iou(box, other) == 0.0


def test_corners_lie_on_the_box():
    box = np.array([1.0, 2.0, 0.5, 0.8, 1.6, 0.4, 0.7])
    corners = box_corners(box)
    assert corners.shape == (8, 3)
    assert points_in_box(corners, box, margin=1e-9).all()
    assert not points_in_box(corners, box, margin=-1e-3).any()


@pytest.mark.parametrize("bad", [np.zeros((3, 6)), np.zeros(7), np.full((1, 7), np.nan), -np.ones((1, 7))])
def test_bad_boxes_raise(bad):
    with pytest.raises(ValueError):
        iou_3d(bad, UNIT[None])
