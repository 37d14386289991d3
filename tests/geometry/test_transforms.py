import numpy as np

from rfdnet.geometry.boxes import box_corners, points_in_box
from rfdnet.geometry.transforms import canonical_to_scene, scene_to_canonical, wrap_angle


def test_canonical_round_trip_and_heading_convention():
    box = np.array([1.0, 2.0, 0.5, 2.0, 1.0, 1.0, np.pi / 2])
    # The box's forward face centre (+x in the canonical frame) points along scene +y at heading pi/2.
    np.testing.assert_allclose(canonical_to_scene(np.array([[0.5, 0, 0]]), box), [[1.0, 3.0, 0.5]], atol=1e-12)
    pts = np.random.default_rng(3).uniform(-0.5, 0.5, size=(50, 3))
    np.testing.assert_allclose(scene_to_canonical(canonical_to_scene(pts, box), box), pts, atol=1e-12)
    corners = box_corners(box)
    assert points_in_box(corners * 0.999 + box[:3] * 0.001, box).all()
    assert not points_in_box(np.array([[1.0, 3.2, 0.5]]), box).any()
    assert points_in_box(np.array([[1.0, 3.04, 0.5]]), box, margin=0.05).all()


def test_wrap_angle_range():
    angles = wrap_angle(np.array([-np.pi, np.pi, 3 * np.pi / 2, -7.0]))
    assert np.all(angles >= -np.pi) and np.all(angles < np.pi)
    np.testing.assert_allclose(np.cos(angles), np.cos([-np.pi, np.pi, 3 * np.pi / 2, -7.0]), atol=1e-12)
