"""rfdnet.mesh.agreement: how near a placed mesh lies to its object's points."""

import numpy as np
import pytest
import trimesh

from rfdnet.mesh.agreement import DISTANCE_CLIP, agreement, mean_point_distance


def _plane(size: float = 1.0, pitch: float = 0.01) -> np.ndarray:
    """Vertices of a flat grid at z = 0, `pitch` apart."""
    axis = np.arange(0.0, size + 1e-9, pitch)
    x, y = np.meshgrid(axis, axis, indexing="ij")
    return np.stack([x.ravel(), y.ravel(), np.zeros(x.size)], 1)


def test_points_off_the_mesh_by_a_known_distance():
    vertices = _plane()
    rng = np.random.default_rng(0)
    on = np.column_stack([rng.uniform(0.2, 0.8, (200, 2)), np.zeros(200)])
    # Within half a pitch (0.005 in the plane) of a vertex when on it; 4 cm above, about 4 cm.
    assert mean_point_distance(vertices, on) < 0.006
    assert mean_point_distance(vertices, on + (0, 0, 0.04)) == pytest.approx(0.04, abs=0.002)


def test_each_point_counts_at_most_the_clip():
    vertices = _plane()
    points = np.array([[0.5, 0.5, 0.0], [0.5, 0.5, 5.0]])
    assert mean_point_distance(vertices, points) == pytest.approx(DISTANCE_CLIP / 2, abs=1e-9)
    assert mean_point_distance(vertices, np.zeros((0, 3))) == DISTANCE_CLIP
    assert mean_point_distance(np.zeros((0, 3)), points) == DISTANCE_CLIP


def test_agreement_falls_as_the_mesh_misses_its_points():
    box = trimesh.creation.box((1.0, 0.6, 0.8))
    mesh = trimesh.Trimesh(*trimesh.remesh.subdivide_to_size(box.vertices, box.faces, 0.01))
    points, _ = trimesh.sample.sample_surface(mesh, 500, seed=0)
    shifts = (0.0, 0.02, 0.05, 0.1)
    distances = np.array([mean_point_distance(mesh.vertices, points + (dx, 0, 0)) for dx in shifts])
    factors = agreement(distances, scale=0.03)
    assert factors[0] > 0.8 and np.all((factors > 0) & (factors <= 1))
    assert np.all(np.diff(factors) < 0)
    assert factors[2] == pytest.approx(np.exp(-distances[2] / 0.03))
    assert agreement(0.0, 0.03) == 1.0
