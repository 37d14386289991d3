import numpy as np
import pytest
import torch

from rfdnet.eval.completion import mesh_iou
from rfdnet.mesh.mise import (
    _distinct, dense_grid, extract_meshes, fine_points_of_cells, fine_points_of_cells_reference, grid_to_mesh,
    mise_grid, tracked_grid,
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


def _plate(points: torch.Tensor, objects: torch.Tensor) -> torch.Tensor:
    """A plate 0.02 thick (1.2 cells at 64^3, a fifth of a 16^3 cell) between two grid planes of
    16^3, its logits falling off smoothly away from it: the coarse grid sees it only as corners near
    the level."""
    inside = 0.01 - (points[:, 2] - 0.11).abs()
    rim = 0.4 - points[:, :2].abs().amax(dim=1)
    return 60.0 * torch.minimum(inside, rim)


def _blobs(seed: int):
    """Random occupancy fields: a few Gaussian blobs per object, some small, at random levels."""
    g = torch.Generator().manual_seed(seed)
    centres, widths, heights = torch.rand(3, 6, 3, generator=g) - 0.5, 0.03 + 0.15 * torch.rand(3, 6, generator=g), \
        1 + 4 * torch.rand(3, 6, generator=g)

    def fn(points: torch.Tensor, objects: torch.Tensor) -> torch.Tensor:
        d2 = ((points[:, None] - centres[objects]) ** 2).sum(-1)
        return (heights[objects] * torch.exp(-d2 / widths[objects] ** 2)).sum(1) - 1.0
    return fn


def _recording(fn):
    """fn, and the set of grid points (as rounded coordinates) it was asked for."""
    asked = []

    def recorded(points, objects):
        asked.append(torch.cat([objects[:, None].float(), points], 1))
        return fn(points, objects)
    return recorded, asked


@pytest.mark.parametrize("seed, resolution0, steps", [(0, 8, 3), (1, 8, 3), (2, 16, 2), (3, 8, 1), (4, 16, 1)])
def test_tracked_grid_knows_every_corner_of_every_crossed_cell(seed, resolution0, steps):
    """The invariant marching cubes needs: each cell the result's values cross, on the grid padded
    with 'outside' as grid_to_mesh pads it, has its corners evaluated, with fn's own values, so the
    mesh is the dense grid's there. A single step is the band's only one."""
    fn, asked = _recording(_blobs(seed))
    values, queries = tracked_grid(fn, num_objects=3, resolution0=resolution0, upsampling_steps=steps)
    resolution = resolution0 * 2**steps
    dense, _ = dense_grid(_blobs(seed), num_objects=3, resolution=resolution)
    padded = torch.nn.functional.pad(values, (1, 1, 1, 1, 1, 1), value=-1e3)
    pooled = torch.nn.functional.avg_pool3d((padded > 0).float().unsqueeze(1), 2, 1).squeeze(1)
    crossed = (pooled > 0) & (pooled < 1)
    corners = torch.zeros_like(padded, dtype=torch.bool)
    for i in (0, 1):
        for j in (0, 1):
            for k in (0, 1):
                corners[:, i:i + resolution + 2, j:j + resolution + 2, k:k + resolution + 2] |= crossed
    corners = corners[:, 1:-1, 1:-1, 1:-1]
    assert crossed.any()
    torch.testing.assert_close(values[corners], dense[corners])
    index = torch.cat(asked)
    assert len(index) == queries
    # No point is asked twice.
    assert len(torch.unique(torch.round(index * 1e4), dim=0)) == queries


def test_tracked_grid_evaluates_inside_points_on_the_border():
    """A sphere the grid's border cuts: its inside border points are corners of cells crossed
    against grid_to_mesh's padding."""
    big = lambda p, o: 40.0 * (0.6 - torch.linalg.norm(p, dim=1))  # noqa: E731
    values, _ = tracked_grid(big, num_objects=1, resolution0=8, upsampling_steps=2)
    dense, _ = dense_grid(big, num_objects=1, resolution=32)
    border = torch.ones_like(dense, dtype=torch.bool)
    border[:, 1:-1, 1:-1, 1:-1] = False
    inside = border & (dense > 0)
    assert inside.any()
    torch.testing.assert_close(values[inside], dense[inside])


@pytest.mark.parametrize("fn", [_spheres, _plate])
def test_tracked_grid_gives_the_dense_mesh_with_fewer_queries_than_mise(fn):
    tracked, tracked_queries = tracked_grid(fn, num_objects=2, resolution0=16, upsampling_steps=2)
    mise, mise_queries = mise_grid(fn, num_objects=2, resolution0=32, upsampling_steps=1)
    dense, _ = dense_grid(fn, num_objects=2, resolution=64)
    assert tracked_queries < mise_queries
    for i in range(2):
        a, b = grid_to_mesh(tracked[i]), grid_to_mesh(dense[i])
        assert a.is_watertight and len(a.faces) > 0
        np.testing.assert_array_equal(a.faces, b.faces)
        np.testing.assert_allclose(a.vertices, b.vertices, atol=1e-6)


def test_the_band_keeps_a_plate_thinner_than_the_coarse_cells():
    dense, _ = dense_grid(_plate, num_objects=1, resolution=64)
    assert (dense > 0).any()
    tracked, _ = tracked_grid(_plate, num_objects=1, resolution0=16, upsampling_steps=2)
    torch.testing.assert_close(tracked > 0, dense > 0)
    without_band, _ = tracked_grid(_plate, num_objects=1, resolution0=16, upsampling_steps=2, band=0.0)
    assert not (without_band > 0).any()  # what the band is for
    mise_from_16, _ = mise_grid(_plate, num_objects=1, resolution0=16, upsampling_steps=2)
    assert not (mise_from_16 > 0).any()
    # A thin gap through a solid, the same plate with inside and outside swapped, is kept as well.
    gap = lambda p, o: -_plate(p, o)  # noqa: E731
    tracked, _ = tracked_grid(gap, num_objects=1, resolution0=16, upsampling_steps=2)
    torch.testing.assert_close(tracked > 0, dense <= 0)


def test_extract_meshes_tracked_makes_the_same_grid_from_half_the_first_resolution():
    """Objects go to tracked_grid a few at a time (TRACKED_OBJECTS), each with its own field."""
    meshes, _ = extract_meshes(_spheres, num_objects=5, resolution0=32, upsampling_steps=1, method="tracked")
    dense, _ = dense_grid(_spheres, num_objects=5, resolution=64)
    assert [len(m.faces) for m in meshes] == [len(grid_to_mesh(d).faces) for d in dense]
    assert len({len(m.faces) for m in meshes}) == 5  # five radii, five meshes
    with pytest.raises(ValueError, match="unknown mesh extraction"):
        extract_meshes(_spheres, num_objects=1, method="dense")


@pytest.mark.parametrize("count", [3, 5000])  # sorting, then marking the scratch grid
def test_distinct_gives_each_index_once_in_order(count):
    index = torch.randint(0, 4000, (count,), generator=torch.Generator().manual_seed(count))
    index = torch.cat([index, index[:2], torch.tensor([0, 3999, 0])])
    flag = torch.zeros(4000, dtype=torch.bool)
    assert _distinct(index, flag).tolist() == sorted(set(index.tolist()))
    assert not flag.any()
