import numpy as np
import pytest
import torch
import trimesh

from rfdnet.eval.completion import mesh_iou
from rfdnet.mesh.mise import (
    dense_grid, extract_meshes, fine_points_of_cells, fine_points_of_cells_reference, grid_to_mesh, mise_grid,
)


def _spheres(points: torch.Tensor, objects: torch.Tensor) -> torch.Tensor:
    """Analytic occupancy logits: object i is a sphere of radius 0.2 + 0.1 i, off-centre."""
    radius = 0.2 + 0.1 * objects.float()
    centre = torch.tensor([0.05, -0.03, 0.02])
    return 40.0 * (radius - torch.linalg.norm(points - centre, dim=1))


def _box_and_bar(points: torch.Tensor, objects: torch.Tensor) -> torch.Tensor:
    """A box with a thin bar (2.5 grid cells at 32^3 wide) on top: MISE must not lose the bar."""
    body = torch.all(points.abs() < torch.tensor([0.4, 0.3, 0.2]), dim=1)
    bar = (points[:, 0].abs() < 0.035) & (points[:, 1].abs() < 0.3) & (points[:, 2] > 0.2) & (points[:, 2] < 0.45)
    return torch.where(body | bar, 5.0, -5.0)


@pytest.mark.parametrize("size", [1, 2, 7])
def test_fine_points_of_cells_matches_reference(size):
    cells = torch.rand(3, size, size, size, generator=torch.Generator().manual_seed(size)) < 0.2
    cells[0, 0, 0, 0] = True
    points = fine_points_of_cells(cells)
    assert points.shape == (3, 2 * size + 1, 2 * size + 1, 2 * size + 1)
    assert torch.equal(points, fine_points_of_cells_reference(cells))
    assert points[0, :3, :3, :3].all()  # the 27 points of the marked corner cell


@pytest.mark.parametrize("fn", [_spheres, _box_and_bar])
def test_mise_matches_dense_with_far_fewer_queries(fn):
    mise, mise_queries = mise_grid(fn, num_objects=2, resolution0=32, upsampling_steps=2)
    dense, dense_queries = dense_grid(fn, num_objects=2, resolution=128)
    assert mise.shape == dense.shape == (2, 129, 129, 129)
    assert dense_queries >= 10 * mise_queries
    for i in range(2):
        a, b = grid_to_mesh(mise[i].numpy()), grid_to_mesh(dense[i].numpy())
        assert a.is_watertight and b.is_watertight
        assert mesh_iou(a, b, voxel_size=0.01) >= 0.99


def test_extracted_sphere_has_the_right_volume():
    meshes, _ = extract_meshes(_spheres, num_objects=1)
    assert meshes[0].is_watertight
    assert meshes[0].volume == pytest.approx(4 / 3 * np.pi * 0.2**3, rel=0.02)
    assert np.allclose(meshes[0].centroid, [0.05, -0.03, 0.02], atol=5e-3)


def test_marching_cubes_on_surface_cells_only_gives_the_full_mesh():
    """grid_to_mesh masks marching cubes to the cells the surface crosses; nothing may change."""
    from skimage.measure import marching_cubes

    values, _ = dense_grid(_box_and_bar, num_objects=1, resolution=64)
    noisy = values[0].numpy() + np.random.default_rng(0).normal(0, 2.0, values.shape[1:]).astype(np.float32)
    sphere = dense_grid(_spheres, num_objects=1, resolution=64)[0][0].numpy()  # small: marching cubes on a crop
    # noise: many small surfaces, cells crossed at every angle
    for grid in (values[0].numpy(), noisy, sphere):
        mesh = grid_to_mesh(grid)
        padded = np.pad(grid, 1, constant_values=-1e3)
        verts, faces, _, _ = marching_cubes(padded, level=0.0)
        assert len(mesh.faces) == len(faces) > 0
        np.testing.assert_array_equal(mesh.faces, faces[:, ::-1])
        np.testing.assert_allclose(mesh.vertices, (verts - 1) * (1.1 / 64) - 0.55, atol=1e-6)


def test_empty_field_gives_empty_mesh():
    meshes, _ = extract_meshes(lambda p, o: torch.full((len(p),), -3.0), num_objects=1)
    assert meshes[0].is_empty


def test_mesh_iou_of_cubes_offset_by_half_a_side_is_one_third():
    a = trimesh.creation.box((1.0, 1.0, 1.0))
    b = trimesh.creation.box((1.0, 1.0, 1.0))
    b.apply_translation([0.5, 0.0, 0.0])
    # A voxel of 4.7 cm shifts each face by at most one voxel: IoU within a few percent of 1/3.
    assert mesh_iou(a, b) == pytest.approx(1 / 3, abs=0.03)
    assert mesh_iou(a, b) == pytest.approx(mesh_iou(b, a), abs=1e-9)
    assert mesh_iou(a, a) == pytest.approx(1.0)
    far = trimesh.creation.box((1.0, 1.0, 1.0))
    far.apply_translation([3.0, 0.0, 0.0])
    assert mesh_iou(a, far) == 0.0


def test_mesh_iou_counts_the_cells_inside_and_the_cells_the_surface_crosses():
    from rfdnet.eval.voxelize import solid_occupancy

    size = 0.047
    a = trimesh.creation.cylinder(radius=0.4, height=0.7)
    a.apply_transform(trimesh.transformations.rotation_matrix(0.4, [1, 1, 0]))
    a.apply_translation([1.03, -0.51, 0.62])
    b = trimesh.creation.icosphere(subdivisions=3, radius=0.45)
    b.apply_translation([1.31, -0.32, 0.55])

    def cells(mesh):  # brute force: every lattice cell with its centre inside or a surface sample in it
        lo, hi = np.floor(mesh.bounds[0] / size), np.ceil(mesh.bounds[1] / size)
        grid = np.stack(np.meshgrid(*[np.arange(l, h) for l, h in zip(lo, hi)], indexing="ij"), -1).reshape(-1, 3)
        inside = grid[solid_occupancy(mesh, (grid + 0.5) * size)]
        surface = np.floor(trimesh.sample.sample_surface(mesh, 400_000, seed=0)[0] / size)
        return {tuple(c) for c in np.concatenate([inside, surface]).astype(int)}

    ca, cb = cells(a), cells(b)
    expected = len(ca & cb) / len(ca | cb)
    assert 0.1 < expected < 0.9
    assert mesh_iou(a, b) == pytest.approx(expected, abs=0.01)


def test_mesh_iou_keeps_parts_thinner_than_a_voxel():
    plate = trimesh.creation.box((1.0, 0.6, 0.02))  # a table top, 2 cm thick
    plate.apply_translation([0.3, 0.2, 0.75])
    shifted = plate.copy()
    shifted.apply_translation([0.25, 0.0, 0.0])
    assert mesh_iou(plate, plate) == pytest.approx(1.0)
    assert 0.5 < mesh_iou(plate, shifted) < 0.8  # three quarters overlap, within a voxel's error


def test_completion_map_matches_by_mesh_iou():
    from rfdnet.eval.completion import evaluate_completion

    def cube(x, size=1.0):
        mesh = trimesh.creation.box((size, size, size))
        mesh.apply_translation([x, 0, 0])
        return mesh

    gts = [{"meshes": [cube(0.0), cube(3.0)], "classes": [1, 1]}]
    # A good mesh (IoU 1), one at IoU 1/3 (counts at 0.25 only), and a false positive far away.
    preds = [{"meshes": [cube(0.0), cube(3.5), cube(9.0)], "classes": [1, 1, 1], "scores": [0.9, 0.8, 0.7]}]
    result = evaluate_completion(preds, gts)
    assert result[0.25]["AR"]["chair"] == 1.0
    assert result[0.5]["AR"]["chair"] == 0.5
    assert result[0.25]["mAP"] == 1.0  # both GTs found before the false positive
    assert result[0.5]["mAP"] == pytest.approx(6 / 11)  # VOC07: precision 1 up to recall 0.5
