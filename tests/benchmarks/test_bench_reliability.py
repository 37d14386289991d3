"""benchmarks/bench_reliability.py's checks: a closed mesh, and labels against a ray-parity test."""

import numpy as np
import pytest
import trimesh

from tests.benchmarks.conftest import load_benchmark


@pytest.fixture(scope="module")
def bench():
    return load_benchmark("bench_reliability")


def test_a_mesh_is_closed_only_when_watertight_wound_and_of_positive_volume(bench):
    box = trimesh.creation.box()
    assert bench.closed(box)
    assert not bench.closed(trimesh.Trimesh(box.vertices, box.faces[1:], process=False))  # a hole
    assert not bench.closed(trimesh.Trimesh(box.vertices, box.faces[:, ::-1], process=False))  # inside out


def test_label_agreement_counts_only_labels_off_the_band(bench):
    box = trimesh.creation.box(extents=(1.0, 1.0, 1.0))  # the canonical unit box, a 2 m object
    rng = np.random.default_rng(0)
    points = rng.uniform(-0.55, 0.55, (4000, 3))
    truth = np.all(np.abs(points) <= 0.5, axis=1)
    size = np.array([2.0, 2.0, 2.0])
    assert bench.label_agreement(box, points, truth, size) == 1.0
    assert bench.label_agreement(box, points, ~truth, size) == 0.0
    # Wrong labels within the band (1 cm = 0.005 canonical here) do not count against the shape.
    near = np.abs(np.abs(points).max(axis=1) - 0.5) < 0.003
    assert near.any() and bench.label_agreement(box, points, np.where(near, ~truth, truth), size) == 1.0
