"""Procedural furniture: exact CSG occupancy, watertight canonical meshes, sizes, variety."""

from __future__ import annotations

import collections

import numpy as np
import pytest
from scipy.spatial import cKDTree

from rfdnet.classes import CLASS_NAMES, REFERENCE_MEAN_SIZES
from rfdnet.data.scene import ShapeSamples
from rfdnet.data.synth import furniture as F
from rfdnet.data.synth.csg import Solid, box, convex, cylinder
from rfdnet.data.synth.sources import ObjectShape, ShapeSource

# Every sub-type a builder can be forced into: (class id, builder, options).
_ON_OFF = (False, True)
SUBTYPES = (
    [(0, F.build_table, dict(top="rect", base=b)) for b in ("legs", "pedestal", "trestle")]
    + [(0, F.build_table, dict(top="round", base=b)) for b in ("legs", "pedestal")]
    + [(1, F.build_chair, dict(base=b, arms=a, slats=s))
       for b in ("legs", "pedestal", "sled") for a in _ON_OFF for s in _ON_OFF]
    + [(2, F.build_bookshelf, dict(backed=b, shelves=n)) for b in _ON_OFF for n in (2, 6)]
    + [(3, F.build_sofa, dict(seats=1, arms=a, l_shaped=False)) for a in _ON_OFF]
    + [(3, F.build_sofa, dict(seats=n, arms=a, l_shaped=l)) for n in (2, 3) for a in _ON_OFF for l in _ON_OFF]
    + [(4, F.build_trash_bin, dict(shape=s, tapered=t)) for s in ("round", "square") for t in _ON_OFF]
    + [(5, F.build_cabinet, dict(front=f, base=b)) for f in ("doors", "drawers", "mixed") for b in ("plinth", "legs")]
    + [(6, F.build_display, dict(stand=s)) for s in ("stand", "feet", "base")]
    + [(7, F.build_bathtub, dict(shape=s, feet=False)) for s in ("box", "rounded", "oval")]
    + [(7, F.build_bathtub, dict(shape="oval", feet=True))]
)


def _min_width(part) -> float:
    """Width of a convex part across its thinnest facet direction."""
    proj = part.vertices @ part.planes[:, :3].T
    return float((proj.max(axis=0) - proj.min(axis=0)).min())


def check_shape(shape: ObjectShape, class_id: int) -> None:
    mesh = shape.mesh
    assert mesh.is_watertight and mesh.is_winding_consistent
    assert mesh.volume > 0
    assert mesh.body_count == 1, "a floating part"
    assert len(mesh.faces) < 3000
    np.testing.assert_allclose(mesh.bounds, [[-0.5] * 3, [0.5] * 3], atol=1e-6)
    assert shape.class_id == class_id and shape.source == "procedural"
    assert np.all(shape.size > 0)
    if class_id < 0:
        assert shape.samples is None
        return
    assert shape.kind.split("/")[0] == CLASS_NAMES[class_id]
    s = shape.samples
    assert isinstance(s, ShapeSamples)
    assert s.points.dtype == np.float32 and s.points.ndim == 2 and s.points.shape[1] == 3
    assert s.occupancies.dtype == bool and s.occupancies.shape == (len(s.points),)
    assert s.surface.dtype == np.float32 and s.surface.shape[1] == 3
    assert np.abs(s.points).max() <= 0.55 + 1e-6 and np.abs(s.surface).max() <= 0.5 + 1e-6
    # about half uniform in the padded cube, half near the surface
    half = len(s.points) // 2
    outside_unit = np.mean(np.abs(s.points[:half]).max(axis=1) > 0.5)
    assert 0.2 < outside_unit < 0.3  # 1 - (1 / 1.1)^3 = 0.25 of uniform queries in the padded cube
    dist = cKDTree(s.surface).query(s.points)[0]
    assert np.median(dist[half:]) < 0.04
    assert np.percentile(dist[half:], 90) < np.percentile(dist[:half], 90)
    assert 0.0 < s.occupancies[:half].mean() < 0.9 and 0.2 < s.occupancies[half:].mean() < 0.8
    agree = np.mean(mesh.contains(s.points) == s.occupancies)
    assert agree >= 0.995, f"{shape.kind}: labels agree with ray parity on {agree:.4f} only"


def test_csg_mesh_and_contains_agree():
    solid = (
        Solid()
        .add(box((1.0, 0.8, 0.6), (0, 0, 0.3)), box((0.3, 0.3, 1.2), (0.4, 0.2, 0.5), yaw=0.4, pitch=0.3))
        .sub(cylinder((0.3, 0.2), 1.0, (0, 0, 0.6), segments=20, radius_top=0.35))
        .add(cylinder(0.1, 0.9, (0, 0, 0.3), segments=16, pitch=np.pi / 2))
    )
    mesh = solid.mesh()
    assert mesh.is_watertight and mesh.volume > 0
    points = np.random.default_rng(0).uniform(-0.7, 1.1, size=(20000, 3))
    inside = solid.contains(points)
    assert 0.05 < inside.mean() < 0.5
    assert np.mean(inside == mesh.contains(points)) > 0.999
    # the Monte Carlo volume of the half-space solid matches the mesh volume
    assert abs(inside.mean() * 1.8**3 - mesh.volume) < 0.05 * mesh.volume


def test_csg_exact_volume_and_open_cavity():
    cup = Solid().add(box((1, 1, 1), (0, 0, 0.5))).sub(box((0.8, 0.8, 1.0), (0, 0, 0.6)))
    mesh = cup.mesh()
    assert mesh.is_watertight
    assert mesh.volume == pytest.approx(1 - 0.8 * 0.8 * 0.9)
    # open top: the cavity centre and a point above the floor are empty, walls and floor are solid
    probes = np.array([[0, 0, 0.5], [0, 0, 0.95], [0.45, 0, 0.5], [0, 0, 0.05]])
    assert cup.contains(probes).tolist() == [False, False, True, True]
    # a later add fills what an earlier sub removed
    cup.add(box((0.2, 0.2, 0.2), (0, 0, 0.5)))
    assert cup.contains(np.array([[0, 0, 0.5]]))[0]


def test_convex_part_planes_are_outward():
    part = cylinder(0.5, 1.0, (1, 2, 3), segments=8)
    assert len(part.planes) == 10  # 8 sides and 2 caps, one plane each
    np.testing.assert_allclose(np.linalg.norm(part.planes[:, :3], axis=1), 1.0)
    assert part.contains(np.array([[1, 2, 3]]))[0]
    assert not part.contains(np.array([[1, 2, 3.51], [1.51, 2, 3]])).any()
    tetra = convex(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]]))
    assert tetra.manifold.volume() == pytest.approx(1 / 6)


@pytest.mark.parametrize("class_id, build, options", SUBTYPES, ids=lambda v: str(v) if not callable(v) else v.__name__)
def test_every_subtype_is_watertight_with_exact_labels(class_id, build, options):
    rng = np.random.default_rng(7)
    solid, kind = build(rng, **options)
    assert all(_min_width(part) >= 0.015 - 1e-9 for _, part in solid.ops), "a part thinner than 1.5 cm"
    check_shape(F.object_shape(solid, kind, class_id, rng), class_id)


@pytest.mark.parametrize("class_id", range(len(CLASS_NAMES)))
def test_make_furniture_random_seeds(class_id):
    for seed in range(3):
        check_shape(F.make_furniture(class_id, np.random.default_rng(seed)), class_id)


@pytest.mark.parametrize("kind", F.DISTRACTOR_KINDS)
def test_distractors(kind):
    rng = np.random.default_rng(3)
    solid, name = F.build_distractor(rng, kind)
    assert name == kind and name.split("/")[0] not in CLASS_NAMES
    check_shape(F.object_shape(solid, name, -1, rng), -1)
    shape = F.make_distractor(np.random.default_rng(11))
    assert shape.class_id == -1 and shape.samples is None and shape.kind in F.DISTRACTOR_KINDS


def test_same_seed_same_shape():
    for class_id in range(len(CLASS_NAMES)):
        a = F.make_furniture(class_id, np.random.default_rng(5))
        b = F.make_furniture(class_id, np.random.default_rng(5))
        assert a.kind == b.kind
        assert np.array_equal(a.mesh.vertices, b.mesh.vertices) and np.array_equal(a.mesh.faces, b.mesh.faces)
        assert np.array_equal(a.samples.points, b.samples.points)
        assert np.array_equal(a.samples.occupancies, b.samples.occupancies)
        assert np.array_equal(a.samples.surface, b.samples.surface)
    c = F.make_furniture(1, np.random.default_rng(6))
    assert not np.array_equal(c.size, F.make_furniture(1, np.random.default_rng(5)).size)


@pytest.fixture(scope="module")
def draws() -> dict[int, list[tuple[str, np.ndarray]]]:
    """40 (kind, size) draws per class, without the samples (the geometry is what varies)."""
    out = {}
    for class_id, build in enumerate(F.BUILDERS):
        rng = np.random.default_rng(100 + class_id)
        out[class_id] = []
        for _ in range(40):
            solid, kind = build(rng)
            out[class_id].append((kind, F.object_shape(solid, kind, -1, rng).size))
    return out


def test_sizes_plausible(draws):
    for class_id, items in draws.items():
        ratio = np.array([size for _, size in items]) / REFERENCE_MEAN_SIZES[class_id]
        assert ratio.min() >= 0.3 and ratio.max() <= 2.5, CLASS_NAMES[class_id]
        assert np.all(ratio.std(axis=0) > 0.05), f"{CLASS_NAMES[class_id]} sizes barely vary"


def test_structural_variety(draws):
    for class_id, items in draws.items():
        kinds = collections.Counter(kind for kind, _ in items)
        need = 3 if CLASS_NAMES[class_id] in ("chair", "table", "sofa") else 2
        assert len(kinds) >= need, f"{CLASS_NAMES[class_id]}: {dict(kinds)}"


def test_forward_is_plus_x():
    """The used side faces +x: chair and sofa backs sit at -x, a backed bookshelf is open at +x."""
    rng = np.random.default_rng(2)
    chair = F.object_shape(*F.build_chair(rng, base="legs", arms=False, slats=False), 1, rng).mesh
    assert chair.vertices[chair.vertices[:, 2] > 0.4][:, 0].max() < 0.0  # above the seat: the back only
    sofa = F.object_shape(*F.build_sofa(rng, seats=2, arms=False, l_shaped=False), 3, rng).mesh
    assert sofa.vertices[sofa.vertices[:, 2] > 0.49][:, 0].max() < 0.0
    shelf, _ = F.build_bookshelf(rng, backed=True, shelves=3)
    (x0, _, _), (x1, _, z1) = shelf.mesh().bounds
    z = np.linspace(0.1, z1 - 0.1, 200)
    front = shelf.contains(np.column_stack([np.full_like(z, x1 - 0.005), np.zeros_like(z), z]))
    back = shelf.contains(np.column_stack([np.full_like(z, x0 + 0.005), np.zeros_like(z), z]))
    assert front.mean() < 0.4 and back.mean() > 0.9


def test_source_protocol_and_bad_class():
    source: ShapeSource = F.ProceduralSource()
    shape = source.draw(4, np.random.default_rng(0))
    assert shape.class_id == 4 and shape.samples is not None
    assert source.draw_distractor(np.random.default_rng(0)).class_id == -1
    with pytest.raises(ValueError):
        F.make_furniture(8, np.random.default_rng(0))
    with pytest.raises(ValueError):
        F.build_table(np.random.default_rng(0), top="round", base="trestle")
