"""The floor of a scan and boxes snapped onto it (rfdnet.geometry.floor)."""

import numpy as np
import pytest

from rfdnet.geometry.floor import floor_height, snap_to_floor


def _room(floor_z: float, rng: np.random.Generator) -> np.ndarray:
    """A floor at floor_z with 6 mm sensor noise, a table top and a wall above it, a few stray points below."""
    floor = np.column_stack([rng.uniform(-2, 2, (6000, 2)), rng.normal(floor_z, 0.006, 6000)])
    table = np.column_stack([rng.uniform(0, 1, (3000, 2)), rng.normal(floor_z + 0.12, 0.006, 3000)])
    wall = np.column_stack([np.full(4000, 2.0), rng.uniform(-2, 2, 4000), rng.uniform(floor_z, floor_z + 2.5, 4000)])
    strays = np.column_stack([rng.uniform(-2, 2, (40, 2)), rng.uniform(floor_z - 0.2, floor_z - 0.02, 40)])
    return np.concatenate([floor, table, wall, strays])


@pytest.mark.parametrize("floor_z", [0.0, 0.37, -1.2])
def test_floor_height_finds_the_floor_under_noise_and_strays(floor_z):
    points = _room(floor_z, np.random.default_rng(0))
    assert floor_height(points) == pytest.approx(floor_z, abs=0.002)
    # The 1st percentile, VoteNet's floor, lies below it by the noise and the strays.
    assert np.percentile(points[:, 2], 1.0) < floor_z - 0.01


def test_snap_to_floor_moves_near_bottoms_onto_the_floor_and_keeps_tops():
    floor = 0.1
    boxes = np.array([
        [0, 0, 0.1 + 0.03 + 0.4, 1, 1, 0.8, 0.3],   # bottom 3 cm above the floor: grows down to it
        [1, 0, 0.1 - 0.04 + 0.5, 1, 1, 1.0, -1.0],  # bottom 4 cm below: shrinks up to it
        [2, 0, 0.1 + 0.7 + 0.2, 0.5, 0.1, 0.4, 0],  # a display on a table, 70 cm up: stays
    ], dtype=np.float32)
    snapped = snap_to_floor(boxes, floor, 0.1)
    assert snapped.dtype == np.float32
    bottom, top = snapped[:, 2] - snapped[:, 5] / 2, snapped[:, 2] + snapped[:, 5] / 2
    np.testing.assert_allclose(bottom[:2], floor, atol=1e-6)
    np.testing.assert_allclose(top, boxes[:, 2] + boxes[:, 5] / 2, atol=1e-6)
    np.testing.assert_array_equal(snapped[2], boxes[2])
    np.testing.assert_array_equal(snapped[:, [0, 1, 3, 4, 6]], boxes[:, [0, 1, 3, 4, 6]])
    # A smaller distance leaves the box 4 cm under the floor alone.
    np.testing.assert_array_equal(snap_to_floor(boxes, floor, 0.035)[1], boxes[1])
