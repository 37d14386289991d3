"""rfdnet.mesh.fit: a placed mesh moved onto the points it was reconstructed from."""

import numpy as np
import pytest
import trimesh

from rfdnet.geometry.transforms import canonical_to_scene, rotz, wrap_angle
from rfdnet.mesh.fit import fit_box


def _table() -> trimesh.Trimesh:
    """A canonical table: a top and four legs in the unit box, densely meshed."""
    parts = [trimesh.creation.box((1.0, 1.0, 0.1), trimesh.transformations.translation_matrix((0, 0, 0.45)))]
    for x in (-0.45, 0.45):
        for y in (-0.45, 0.45):
            parts.append(trimesh.creation.box((0.1, 0.1, 0.9), trimesh.transformations.translation_matrix((x, y, -0.05))))
    mesh = trimesh.util.concatenate(parts)
    return trimesh.Trimesh(*trimesh.remesh.subdivide_to_size(mesh.vertices, mesh.faces, 0.03))


BOX = np.array([1.0, 2.0, 0.38, 1.2, 0.8, 0.76, 0.3])


def _scan(mesh: trimesh.Trimesh, box: np.ndarray, count: int = 1500, noise: float = 0.003) -> np.ndarray:
    rng = np.random.default_rng(0)
    points = canonical_to_scene(trimesh.sample.sample_surface(mesh, count, seed=1)[0], box)
    return points + rng.normal(scale=noise, size=points.shape)


def test_fit_recovers_a_known_shift_turn_and_scale():
    mesh = _table()
    truth = BOX.copy()
    truth[:3] += (0.05, -0.04, 0.02)
    truth[3:6] *= (1.06, 0.95, 1.0)
    truth[6] += 0.07
    fitted = fit_box(mesh.vertices, BOX, _scan(mesh, truth), iterations=20, scale_prior=0.0)
    assert np.abs(fitted[:3] - truth[:3]).max() < 0.01
    assert np.abs(fitted[3:6] / truth[3:6] - 1).max() < 0.02
    assert abs(wrap_angle(fitted[6] - truth[6])) < 0.01
    # Unfitted, the same box is several centimetres and 4 degrees off.
    assert np.abs(BOX[:3] - truth[:3]).max() > 0.04


def test_the_scale_prior_draws_the_scale_towards_one():
    mesh = _table()
    truth = BOX.copy()
    truth[3:6] *= (1.1, 1.0, 1.0)
    free = fit_box(mesh.vertices, BOX, _scan(mesh, truth), iterations=20, scale_prior=0.0)
    damped = fit_box(mesh.vertices, BOX, _scan(mesh, truth), iterations=20, scale_prior=1.0)
    assert abs(free[3] / truth[3] - 1) < 0.02
    assert BOX[3] < damped[3] < free[3] - 0.02


def test_a_one_sided_scan_still_fixes_the_seen_surfaces():
    """Only the top and the legs' faces towards +x are seen, as a sensor on one side sees them."""
    mesh = _table()
    truth = BOX.copy()
    truth[:3] += (0.04, 0.03, -0.02)
    points = _scan(mesh, truth, 3000)
    local = (points - truth[:3]) @ rotz(truth[6])
    seen = points[(local[:, 0] > 0.1) | (local[:, 2] > 0.35)]
    fitted = fit_box(mesh.vertices, BOX, seen)
    assert np.linalg.norm(fitted[:3] - truth[:3]) < 0.5 * np.linalg.norm(BOX[:3] - truth[:3])


@pytest.mark.parametrize("case", ["too few points", "points elsewhere", "no mesh"])
def test_the_box_is_kept_where_there_is_nothing_to_fit(case):
    mesh = _table()
    points = {"too few points": _scan(mesh, BOX, 5),
              "points elsewhere": _scan(mesh, BOX) + (3.0, 0.0, 0.0),
              "no mesh": _scan(mesh, BOX)}[case]
    vertices = np.zeros((0, 3)) if case == "no mesh" else mesh.vertices
    np.testing.assert_array_equal(fit_box(vertices, BOX.astype(np.float32), points), BOX.astype(np.float32))


def test_a_fit_that_runs_off_returns_the_input_box():
    """Points of the same table 15 cm away: the trimmed matches find a part of it, and the shift
    they ask for passes max_shift, so the box stays."""
    mesh = _table()
    moved = BOX.copy()
    moved[0] += 0.15
    kept = fit_box(mesh.vertices, BOX, _scan(mesh, moved), trim=(0.2, 0.05), max_shift=0.1)
    np.testing.assert_array_equal(kept, BOX)
    followed = fit_box(mesh.vertices, BOX, _scan(mesh, moved), trim=(0.2, 0.05), iterations=25)
    assert abs(followed[0] - moved[0]) < 0.02
