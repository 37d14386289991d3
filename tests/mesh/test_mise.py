import numpy as np
import pytest
import torch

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
