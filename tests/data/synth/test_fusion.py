import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from rfdnet.data.synth.fusion import FusedConfig, band_cells, fuse, large_components, scan_fused
from rfdnet.data.synth.room import RoomConfig, generate_layout
from rfdnet.data.synth.scanner import ScannerConfig, depth_images, look_at, walk_trajectory
from tests.data.synth.test_room import BoxSource
from tests.data.synth.test_scanner import assert_objects_in_their_boxes

EXACT = ScannerConfig(noise=(0.0, 0.0, 0.0), outlier_fraction=0.0, width=120, height=90)


def _fused_sphere(camera: ScannerConfig, voxel: float) -> tuple[np.ndarray, np.ndarray]:
    sphere = trimesh.creation.icosphere(subdivisions=5, radius=0.5)
    ring = np.linspace(0, 2 * np.pi, 6, endpoint=False)
    cams = np.array([[2 * np.cos(t), 2 * np.sin(t), z] for t in ring for z in (-0.8, 0.8)])
    trajectory = look_at(cams, [0.0, 0.0, 0.0])
    ranges, _ = depth_images([sphere], np.array([0]), trajectory, np.random.default_rng(0), camera)
    return fuse(ranges, trajectory, camera, FusedConfig(voxel=voxel))


@pytest.mark.parametrize("camera", [EXACT, ScannerConfig(width=120, height=90)], ids=["exact", "noisy"])
def test_tsdf_of_a_sphere_seen_all_round_reconstructs_it(camera):
    voxel = 0.03
    vertices, faces = _fused_sphere(camera, voxel)
    radius = np.linalg.norm(vertices, axis=1)
    assert np.all(np.abs(radius - 0.5) < voxel)  # no false surface at the back of the band
    assert np.median(np.abs(radius - 0.5)) < 0.2 * voxel
    # Closed all round: vertices in every direction, about as many as the surface has cells.
    directions = vertices / radius[:, None]
    assert np.linalg.norm(directions.mean(axis=0)) < 0.05
    assert 0.5 < len(vertices) / (4 * np.pi * 0.5 ** 2 / voxel ** 2) < 3
    assert faces.shape[1] == 3 and faces.min() >= 0 and faces.max() < len(vertices)


def test_band_covers_the_cells_around_each_return():
    points = np.array([[1.0, 0.0, 0.0]])
    cells = band_cells(points, np.zeros((1, 3)), np.array([0.0, -0.5, -0.5]), 0.1, 3.0)
    x = cells[:, 0] * 0.1
    assert np.allclose(cells[:, 1:], 5) and x.min() == pytest.approx(0.7) and x.max() == pytest.approx(1.3)
    assert len(cells) == 7


@pytest.fixture(scope="module")
def room():
    rng = np.random.default_rng(4)
    layout = generate_layout(BoxSource(), rng, RoomConfig(side=(3.0, 4.0), objects=(3, 5), distractors=(1, 2)))
    camera = ScannerConfig(views=16, width=80, height=60)
    trajectory = walk_trajectory(layout.is_free, layout.room.bounds, rng, camera,
                                 np.array([o.box[:3] for o in layout.objects]))
    meshes, labels = layout.scan_meshes()
    config = FusedConfig(voxel=0.04)
    points, point_labels = scan_fused(meshes, labels, trajectory, rng, 8000, camera, config)
    return layout, meshes, config, points, point_labels


def test_fused_scan_is_labelled_points_in_the_room(room):
    layout, _, config, points, labels = room
    assert points.shape == (8000, 3) and points.dtype == np.float32 and labels.dtype == np.int32
    lo, hi = layout.room.bounds
    inside = np.all((points[:, :2] >= lo - 0.25) & (points[:, :2] <= hi + 0.25), axis=1)
    assert inside.mean() > 0.95
    assert np.all(points[:, 2] >= -0.1) and np.all(points[:, 2] <= layout.room.height + 0.1)
    assert_objects_in_their_boxes(layout, points, labels, 2 * config.voxel, share=0.95, seen=0.6)


def test_fused_vertices_lie_on_the_true_surfaces(room):
    _, meshes, config, points, _ = room
    scene = trimesh.util.concatenate(meshes)
    surface, _ = trimesh.sample.sample_surface(scene, 400_000, seed=0)
    distance, _ = cKDTree(surface).query(points)
    assert np.median(distance) < 2 * config.voxel
    assert np.percentile(distance, 90) < 3 * config.voxel


def test_small_pieces_are_dropped():
    big = trimesh.creation.icosphere(subdivisions=3)
    small = trimesh.creation.icosphere(subdivisions=0).apply_translation([5.0, 0, 0])
    mesh = trimesh.util.concatenate([big, small])
    keep = large_components(mesh.faces, len(mesh.vertices), 100)
    assert keep.sum() == len(big.vertices) and not keep[len(big.vertices):].any()
