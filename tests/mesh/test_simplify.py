"""Mesh simplification to a bounded error (rfdnet.mesh.simplify), on marching cubes meshes of analytic
solids: fewer faces, within the bound as measured independently (trimesh's exact closest points),
watertight or the input back."""

import numpy as np
import pytest
import trimesh

from rfdnet.mesh import simplify as simplify_module
from rfdnet.mesh.mise import grid_to_mesh
from rfdnet.mesh.simplify import drop_fins, is_closed, point_mesh_distance, simplify


def _solid(resolution: int = 64, speck: bool = False) -> trimesh.Trimesh:
    """A table-like solid, marching cubes at `resolution`^3 in a 0.6 x 0.4 x 0.375 m box: a 2.6 cm slab
    top on a round leg, (with `speck`) beside a loose blob of a few dozen faces."""
    axis = np.linspace(-0.55, 0.55, resolution + 1)
    x, y, z = np.meshgrid(axis, axis, axis, indexing="ij")
    top = np.maximum(np.maximum(abs(x) - 0.4, abs(y) - 0.3), abs(z - 0.3) - 0.07)
    leg = np.maximum(np.hypot(x, y) - 0.08, abs(z + 0.1) - 0.35)
    distance = np.minimum(top, leg)
    if speck:
        distance = np.minimum(distance, np.sqrt((x - 0.45) ** 2 + (y - 0.45) ** 2 + (z + 0.45) ** 2) - 0.03)
    mesh = grid_to_mesh(-100 * distance)
    return trimesh.Trimesh(mesh.vertices * [0.6, 0.4, 0.375] + [2.0, 1.0, 0.2], mesh.faces, process=False)


def _exact_gap(a: trimesh.Trimesh, b: trimesh.Trimesh, samples: int = 4000) -> float:
    """Hausdorff distance of vertices and random surface points, by trimesh's exact closest points."""
    gaps = []
    for source, target in ((a, b), (b, a)):
        points = np.concatenate([source.vertices[::3], source.sample(samples, seed=5)])
        gaps.append(trimesh.proximity.closest_point(target, points)[1].max())
    return float(max(gaps))


@pytest.mark.parametrize("max_error", [0.005, 0.01])
def test_simplify_reduces_faces_within_the_bound(max_error):
    mesh = _solid()
    assert is_closed(mesh.vertices, mesh.faces)
    vertices, faces = simplify(mesh.vertices, mesh.faces, max_error)
    small = trimesh.Trimesh(vertices, faces, process=False)
    assert len(faces) < len(mesh.faces) / 3
    assert _exact_gap(mesh, small) <= max_error
    assert is_closed(vertices, faces)
    assert abs(small.volume - mesh.volume) <= mesh.area * max_error  # the surface moved by max_error at most


def test_a_looser_bound_gives_fewer_faces():
    mesh = _solid()
    counts = [len(simplify(mesh.vertices, mesh.faces, e)[1]) for e in (0.004, 0.008, 0.016)]
    assert counts[0] > counts[1] > counts[2]


def test_small_parts_are_kept_whole():
    mesh = _solid(speck=True)
    parts = sorted(len(p.faces) for p in mesh.split(only_watertight=False))
    assert len(parts) == 2 and parts[0] < simplify_module.MIN_PART_FACES
    vertices, faces = simplify(mesh.vertices, mesh.faces, 0.005)
    out = sorted(len(p.faces) for p in trimesh.Trimesh(vertices, faces, process=False).split(only_watertight=False))
    assert out[0] == parts[0] and out[1] < parts[1] / 3


def test_a_bound_even_the_mildest_reduction_breaks_costs_one_try(monkeypatch):
    """Where the mildest reduction strays already, the stronger ones are not tried: one call of
    the library per part, and the part comes back whole."""
    real = simplify_module.fast_simplification.simplify
    reductions = []

    def counted(points, triangles, target_reduction, **kwargs):
        reductions.append(target_reduction)
        return real(points, triangles, target_reduction=target_reduction, **kwargs)

    monkeypatch.setattr(simplify_module.fast_simplification, "simplify", counted)
    mesh = _solid()
    vertices, faces = simplify(mesh.vertices, mesh.faces, 1e-6)
    assert reductions == [min(simplify_module.REDUCTIONS)]
    assert np.array_equal(faces, mesh.faces)


def test_an_open_result_falls_back_to_the_input(monkeypatch):
    """A library result with a hole is refused at every reduction: the input comes back."""
    real = simplify_module.fast_simplification.simplify

    def with_hole(points, triangles, **kwargs):
        v, f = real(points, triangles, **kwargs)
        return v, f[1:]

    monkeypatch.setattr(simplify_module.fast_simplification, "simplify", with_hole)
    mesh = _solid(resolution=32, speck=True)  # two parts, which come back in their order
    vertices, faces = simplify(mesh.vertices, mesh.faces, 0.005)
    assert np.array_equal(faces, mesh.faces) and np.array_equal(vertices, mesh.vertices)


def test_an_open_input_may_stay_open():
    mesh = _solid()
    faces = mesh.faces[1:]
    assert not is_closed(mesh.vertices, faces)
    assert len(simplify(mesh.vertices, faces, 0.005)[1]) < len(faces) / 3


def test_drop_fins_removes_both_faces_of_a_pair():
    faces = np.array([[0, 1, 2], [2, 1, 0], [1, 2, 3], [0, 3, 4]])
    assert drop_fins(faces).tolist() == [[1, 2, 3], [0, 3, 4]]


def test_point_mesh_distance_is_exact_on_a_sphere():
    sphere = trimesh.creation.icosphere(subdivisions=3)
    points = np.random.default_rng(0).uniform(-1.5, 1.5, (2000, 3))
    exact = trimesh.proximity.closest_point(sphere, points)[1]
    ours = point_mesh_distance(points, sphere.vertices, sphere.faces)
    assert np.all(ours >= exact - 1e-12)  # an upper bound
    np.testing.assert_allclose(ours, exact, atol=1e-9)


def test_bad_error_bound_is_refused():
    mesh = _solid(resolution=32)
    with pytest.raises(ValueError, match="max_error must be > 0"):
        simplify(mesh.vertices, mesh.faces, 0.0)
