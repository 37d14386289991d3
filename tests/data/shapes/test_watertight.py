import dataclasses

import numpy as np
import pytest
import trimesh

from rfdnet.data.shape_sampling import sample_shape
from rfdnet.data.shapes.watertight import WatertightConfig, WatertightError, make_watertight, simplify

COARSE = WatertightConfig(resolution=64)


def l_solid() -> trimesh.Trimesh:
    """A closed L-shaped prism filling [-0.5, 0.5]^3: a floor slab and a back wall."""
    floor = trimesh.creation.box((1.0, 1.0, 0.4))
    floor.apply_translation((0, 0, -0.3))
    wall = trimesh.creation.box((0.35, 1.0, 1.0))
    wall.apply_translation((-0.325, 0, 0))
    return trimesh.boolean.union([floor, wall], engine="manifold")


def broken(mesh: trimesh.Trimesh, rng: np.random.Generator, hole_radius: float) -> trimesh.Trimesh:
    """Small holes punched in, 30% of faces flipped, 20% doubled, no vertex shared between faces."""
    fine = mesh.subdivide_to_size(0.05)
    centers = fine.triangles_center
    drop = np.zeros(len(fine.faces), dtype=bool)
    for c in centers[rng.choice(len(centers), 6, replace=False)]:
        drop |= np.linalg.norm(centers - c, axis=1) < hole_radius
    faces = fine.faces[~drop]
    flip = rng.random(len(faces)) < 0.3
    faces[flip] = faces[flip][:, ::-1]
    faces = np.vstack([faces, faces[rng.random(len(faces)) < 0.2]])
    soup = fine.vertices[faces].reshape(-1, 3)
    return trimesh.Trimesh(soup, np.arange(len(soup)).reshape(-1, 3), process=False)


def test_broken_mesh_becomes_watertight_and_keeps_the_solid():
    solid = l_solid()
    mesh = broken(solid, np.random.default_rng(0), hole_radius=0.012)
    assert not mesh.is_watertight
    out = make_watertight(mesh)  # the import's own resolution, 128^3
    assert out.is_watertight and out.is_winding_consistent and out.volume > 0
    # Half uniform, half near-surface queries, as the shape files are sampled.
    queries = sample_shape(solid, np.random.default_rng(1))
    agreement = (out.contains(queries.points) == queries.occupancies).mean()
    assert agreement >= 0.98, agreement
    assert out.volume == pytest.approx(solid.volume, rel=0.02)


def test_inverted_duplicated_closed_parts_are_united():
    # Two overlapping boxes, one inside out, the other doubled: their union, with no inner walls.
    a = trimesh.creation.box((0.6, 1.0, 1.0))
    a.apply_translation((-0.2, 0, 0))
    a.invert()
    b = trimesh.creation.box((0.6, 1.0, 1.0))
    b.apply_translation((0.2, 0, 0))
    soup = trimesh.util.concatenate([a, b, b.copy()])
    out = make_watertight(soup, COARSE)
    assert out.is_watertight
    assert out.volume == pytest.approx(1.0, rel=0.02)
    assert out.contains([[0.0, 0.0, 0.0], [0.35, 0.0, 0.0]]).all()


def open_box() -> trimesh.Trimesh:
    """A unit box without its top face."""
    box = trimesh.creation.box((1.0, 1.0, 1.0))
    return trimesh.Trimesh(box.vertices, box.faces[box.face_normals[:, 2] < 0.5], process=False)


def test_box_missing_a_face_stays_a_solid_box():
    # The flood comes in through the missing face, but inside the box the rest of the surface fills
    # more than half the view: a winding number above 1/2.
    out = make_watertight(open_box(), COARSE)
    assert out.is_watertight
    assert out.contains([[0.0, 0.0, 0.0], [0.0, 0.0, 0.45]]).all()
    assert out.volume == pytest.approx(1.0, rel=0.05)


@pytest.mark.parametrize("wound", ["inward", "one face inward"])
def test_an_open_box_wound_inward_is_solid_all_the_same(wound):
    box = open_box()
    faces = box.faces[:, ::-1].copy() if wound == "inward" else box.faces.copy()
    if wound == "one face inward":  # the part's winding then follows whichever face comes first
        faces[0] = faces[0, ::-1]
    out = make_watertight(trimesh.Trimesh(box.vertices, faces, process=False), COARSE)
    assert out.volume == pytest.approx(1.0, rel=0.05)


def _panel(corner, u, v) -> trimesh.Trimesh:
    """A single-sided square sheet of 8 x 8 quads from `corner` along `u` and `v`."""
    a, b = np.meshgrid(np.linspace(0, 1, 9), np.linspace(0, 1, 9), indexing="ij")
    vertices = np.asarray(corner) + a.reshape(-1, 1) * np.asarray(u) + b.reshape(-1, 1) * np.asarray(v)
    k = np.arange(81).reshape(9, 9)[:-1, :-1].ravel()
    faces = np.concatenate([np.stack([k, k + 9, k + 10], 1), np.stack([k, k + 10, k + 1], 1)])
    return trimesh.Trimesh(vertices, faces, process=False)


@pytest.mark.parametrize("sheets", ["doubled panel", "L of two panels"])
def test_sheets_beside_a_closed_part_make_no_false_solid(sheets):
    # Winding numbers add up: a panel drawn twice (5 mm apart, wound alike) would pass 1/2 far below
    # it, an L's corner would fill. A closed leg makes the winding step run over the whole box.
    leg = trimesh.creation.box((0.07, 0.07, 0.8))
    leg.apply_translation((-0.4, -0.4, -0.1))
    if sheets == "doubled panel":
        parts = [_panel((-0.5, -0.5, z), (1, 0, 0), (0, 1, 0)) for z in (-0.12, -0.115)]
        probes = [[0.2, 0.2, -0.25], [0.2, 0.2, -0.4], [0.2, 0.2, 0.1]]
    else:
        parts = [_panel((-0.5, -0.5, 0.3), (1, 0, 0), (0, 1, 0)), _panel((0.5, -0.5, -0.5), (0, 1, 0), (0, 0, 0.8))]
        probes = [[0.3, 0.2, 0.1], [0.4, 0.0, 0.2]]
    out = make_watertight(trimesh.util.concatenate([*parts, leg]), COARSE)
    assert out.is_watertight
    assert not out.contains(probes).any()
    h = 2 * COARSE.bound / COARSE.resolution  # each sheet a slab about 2 voxels thick, no more
    assert out.volume < leg.volume + sum(p.area for p in parts) * 3 * COARSE.sheet_half_thickness * h


def test_without_the_winding_number_an_open_box_is_a_thin_walled_cup():
    config = dataclasses.replace(COARSE, winding_number=False)
    out = make_watertight(open_box(), config)
    assert out.is_watertight
    assert not out.contains([[0.0, 0.0, 0.0]])[0]
    h = 2 * config.bound / config.resolution
    wall_area = 5.0
    assert out.volume == pytest.approx(wall_area * 2 * config.sheet_half_thickness * h, rel=0.25)


def test_table_top_missing_one_triangle_keeps_its_slab():
    # The commonest CAD hole: a box-shaped slab whose top face lost one of its two triangles.
    top = trimesh.creation.box((1.0, 0.7, 0.06))
    top.apply_translation((0, 0, 0.4))
    up = np.flatnonzero(top.face_normals[:, 2] > 0.99)
    holed = trimesh.Trimesh(top.vertices, np.delete(top.faces, up[0], axis=0), process=False)
    legs = [trimesh.creation.box((0.07, 0.07, 0.86)) for _ in range(4)]
    for leg, (x, y) in zip(legs, [(-0.44, -0.3), (-0.44, 0.3), (0.44, -0.3), (0.44, 0.3)]):
        leg.apply_translation((x, y, -0.05))
    truth = trimesh.boolean.union([top, *legs], engine="manifold")
    out = make_watertight(trimesh.util.concatenate([holed, *legs]))  # the import's 128^3
    points = np.random.default_rng(0).uniform(-0.55, 0.55, (50_000, 3))
    clear = np.abs(trimesh.proximity.signed_distance(truth, points)) > 0.01
    inside, expected = out.contains(points[clear]), truth.contains(points[clear])
    assert (inside & expected).sum() / (inside | expected).sum() > 0.98


def test_single_sheet_becomes_a_slab():
    sheet = trimesh.Trimesh([[-0.5, -0.5, 0], [0.5, -0.5, 0], [0.5, 0.5, 0], [-0.5, 0.5, 0]], [[0, 1, 2], [0, 2, 3]])
    config = COARSE
    out = make_watertight(sheet, config)
    h = 2 * config.bound / config.resolution
    assert out.is_watertight
    thickness = out.bounds[1, 2] - out.bounds[0, 2]
    assert thickness == pytest.approx(2 * config.sheet_half_thickness * h, rel=0.15)


def test_simplify_reaches_the_target_and_stays_close():
    sphere = trimesh.creation.icosphere(subdivisions=6, radius=0.4)  # 81920 faces
    out = simplify(sphere, 4000, tolerance=0.002)
    assert out.is_watertight
    assert len(out.faces) <= 6000
    points = out.sample(2000, seed=0)
    assert np.abs(np.linalg.norm(points, axis=1) - 0.4).max() < 0.01


def test_nothing_to_make_a_solid_of_raises():
    degenerate = trimesh.Trimesh([[0, 0, 0], [0.1, 0, 0], [0.2, 0, 0]], [[0, 1, 2]], process=False)
    with pytest.raises(WatertightError):
        make_watertight(degenerate, COARSE)


def test_a_tiny_sheet_beside_a_solid():
    # One triangle smaller than the sample spacing, across a grid edge: a sheet with two samples.
    h = 2 * COARSE.bound / COARSE.resolution
    c = -COARSE.bound + 40 * h
    z = -COARSE.bound + 45.5 * h
    tiny = trimesh.Trimesh([[c - 0.003, c - 0.003, z], [c + 0.004, c, z], [c, c + 0.004, z]], [[0, 1, 2]])
    box = trimesh.creation.box((0.6, 0.6, 0.6))
    box.apply_translation((-0.2, -0.2, -0.2))
    out = make_watertight(trimesh.util.concatenate([box, tiny]), COARSE)
    assert out.is_watertight
    assert out.volume == pytest.approx(0.216, rel=0.03)
