import pytest
import torch
from scipy.spatial import cKDTree

from rfdnet.ops import (
    ball_query,
    ball_query_reference,
    furthest_point_sample,
    furthest_point_sample_reference,
    gather_points,
    gather_points_reference,
    group_points,
    group_points_reference,
    interpolation_weights,
    linear,
    linear_reference,
    linear_relu,
    linear_relu_reference,
    scale_shift_relu,
    scale_shift_relu_reference,
    three_interpolate,
    three_interpolate_reference,
    three_nn,
    three_nn_reference,
)


def _cloud(batch: int, n: int, seed: int = 0, planar: bool = False) -> torch.Tensor:
    """Points in a 6 x 5 x 3 m room; `planar` snaps z to three floors, as scans of flat surfaces."""
    gen = torch.Generator().manual_seed(seed)
    points = torch.rand(batch, n, 3, generator=gen) * torch.tensor([6.0, 5.0, 3.0])
    if planar:
        points[..., 2] = points[..., 2].round()
    return points


def _grid(side: int, spacing: float = 1.0) -> torch.Tensor:
    """(1, side^3, 3) points of a cubic grid: many exact distance ties."""
    axis = torch.arange(side, dtype=torch.float32) * spacing
    return torch.stack(torch.meshgrid(axis, axis, axis, indexing="ij"), -1).reshape(1, -1, 3)


def _coverage(points: torch.Tensor, idx: torch.Tensor) -> float:
    """Largest distance from a point to its nearest sample. points: (N, 3), idx: (M,)."""
    return float(cKDTree(points[idx].numpy()).query(points.numpy())[0].max())


@pytest.mark.parametrize("n, num", [(100, 10), (1000, 128), (5000, 512)])
def test_exact_fps_matches_reference(n, num):
    points = _cloud(2, n, seed=n)
    idx = furthest_point_sample(points, num, exact=True)
    assert idx.shape == (2, num) and idx.dtype == torch.int64
    assert torch.equal(idx, furthest_point_sample_reference(points, num))
    assert (idx[:, 0] == 0).all()


def test_exact_fps_matches_reference_on_ties_and_duplicates():
    points = _grid(10)
    idx = furthest_point_sample(points, 100, exact=True)
    assert torch.equal(idx, furthest_point_sample_reference(points, 100))
    # More samples than distinct points: both repeat points, the same ones.
    repeated = _grid(3).repeat(1, 4, 1)
    idx = furthest_point_sample(repeated, 40, exact=True)
    assert torch.equal(idx, furthest_point_sample_reference(repeated, 40))
    approx = furthest_point_sample(repeated, 40)
    assert approx.shape == (1, 40) and approx[0, 0] == 0


def test_fps_reference_picks_farthest_points():
    # On a line from 0 the farthest is x = 4; then x = 2, 2 m from both picked points.
    points = torch.tensor([[[0.0, 0, 0], [1, 0, 0], [2, 0, 0], [4, 0, 0]]])
    assert furthest_point_sample_reference(points, 3).tolist() == [[0, 3, 2]]


@pytest.mark.parametrize("n, num, planar", [(2000, 256, False), (20000, 1024, True), (20000, 1024, False)])
def test_approximate_fps_is_unique_starts_at_zero_and_covers(n, num, planar):
    points = _cloud(2, n, seed=1, planar=planar)
    idx = furthest_point_sample(points, num)
    exact = furthest_point_sample(points, num, exact=True)
    for b in range(2):
        assert idx[b, 0] == 0
        assert len(torch.unique(idx[b])) == num
        assert _coverage(points[b], idx[b]) <= 1.5 * _coverage(points[b], exact[b])


def test_fps_accepts_grad_input_and_rejects_too_many():
    points = _cloud(1, 300).requires_grad_()
    for exact in (False, True):
        assert not furthest_point_sample(points, 32, exact=exact).requires_grad
    with pytest.raises(ValueError, match="cannot sample"):
        furthest_point_sample(points, 301)


def _centers(points: torch.Tensor, m: int) -> torch.Tensor:
    """Half the centres on points, half off them, and the last few far away with empty balls."""
    centers = points[:, :m].clone()
    centers[:, m // 2 :] += 0.05
    centers[:, -3:] += 100.0
    return centers


@pytest.mark.parametrize(
    "n, m, radius, k",
    [
        (500, 32, 0.5, 16),
        (5000, 256, 0.2, 64),  # VoteNet SA1 radius and k
        (2000, 64, 0.05, 8),  # many empty and short balls
        (300, 50, 0.8, 128),  # k larger than every count
    ],
)
def test_ball_query_matches_reference(n, m, radius, k):
    points = _cloud(2, n, seed=m)
    centers = _centers(points, m)
    idx = ball_query(points, centers, radius, k)
    assert idx.shape == (2, m, k) and idx.dtype == torch.int64
    assert torch.equal(idx, ball_query_reference(points, centers, radius, k))
    assert (idx[:, -3:] == 0).all()


def test_ball_query_matches_reference_on_the_boundary():
    # Points a few ulps either side of the sphere: the KD-tree's float64 and the float32 test disagree.
    gen = torch.Generator().manual_seed(0)
    center = torch.rand(1, 1, 3, generator=gen, dtype=torch.float64)
    dirs = torch.nn.functional.normalize(torch.randn(1, 5000, 3, generator=gen, dtype=torch.float64), dim=-1)
    shell = center + dirs * 0.3 * (1 + 1e-7 * torch.randn(1, 5000, 1, generator=gen, dtype=torch.float64))
    points, center = shell.float(), center.float()
    idx = ball_query(points, center, 0.3, 5000)
    assert torch.equal(idx, ball_query_reference(points, center, 0.3, 5000))
    assert 0 < len(torch.unique(idx)) < 5000


def test_ball_query_semantics():
    points = torch.tensor([[[0.0, 0, 0], [1, 0, 0], [0.1, 0, 0], [5, 5, 5], [0, 0.2, 0]]])
    centers = torch.tensor([[[0.0, 0, 0], [9, 9, 9], [1, 0.05, 0]]])
    expected = [[[0, 2, 4, 0, 0], [0, 0, 0, 0, 0], [1, 1, 1, 1, 1]]]
    for query in (ball_query, ball_query_reference):
        assert query(points, centers, 0.5, 5).tolist() == expected
        assert query(points, centers, 0.5, 2).tolist() == [[row[:2] for row in expected[0]]]


def test_ball_query_accepts_grad_input():
    points = _cloud(1, 200).requires_grad_()
    assert not ball_query(points, points[:, :10], 0.5, 8).requires_grad


@pytest.mark.parametrize("n, m", [(2048, 1024), (1000, 3), (300, 200)])
def test_three_nn_matches_reference(n, m):
    unknown, known = _cloud(2, n, seed=n), _cloud(2, m, seed=m + 1)
    dist, idx = three_nn(unknown, known)
    ref_dist, ref_idx = three_nn_reference(unknown, known)
    assert dist.shape == idx.shape == (2, n, 3) and idx.dtype == torch.int64
    torch.testing.assert_close(dist, ref_dist, atol=1e-5, rtol=0)
    assert (dist[..., :-1] <= dist[..., 1:]).all()
    # Indices must agree wherever the three distances are told apart from each other and the 4th.
    gaps = torch.diff(ref_dist, dim=-1).abs().min(-1).values
    distinct = gaps > 1e-4
    assert distinct.float().mean() > 0.9
    assert torch.equal(idx[distinct], ref_idx[distinct])
    true = torch.cdist(unknown.double(), known.double()).gather(-1, idx)
    torch.testing.assert_close(dist.double(), true, atol=1e-5, rtol=0)


def test_three_nn_rejects_too_few_known_and_carries_no_grad():
    known = _cloud(1, 10).requires_grad_()
    dist, idx = three_nn(_cloud(1, 20, seed=1), known)
    assert not dist.requires_grad and not idx.requires_grad
    with pytest.raises(ValueError, match="at least 3"):
        three_nn(_cloud(1, 5), known[:, :2])


def test_three_interpolate_matches_reference_and_reproduces_known_features():
    known, unknown = _cloud(2, 64, seed=3), _cloud(2, 500, seed=4)
    features = torch.randn(2, 8, 64, generator=torch.Generator().manual_seed(5))
    dist, idx = three_nn(unknown, known)
    weight = interpolation_weights(dist)
    torch.testing.assert_close(weight.sum(-1), torch.ones(2, 500))
    out = three_interpolate(features, idx, weight)
    assert out.shape == (2, 8, 500)
    torch.testing.assert_close(out, three_interpolate_reference(features, idx, weight))
    # At the known points themselves, inverse-distance weights put everything on the point.
    dist, idx = three_nn(known, known)
    torch.testing.assert_close(three_interpolate(features, idx, interpolation_weights(dist)), features)


def test_gather_and_group_match_reference():
    gen = torch.Generator().manual_seed(6)
    x = torch.randn(2, 5, 40, generator=gen)
    idx = torch.randint(0, 40, (2, 7), generator=gen)
    groups = torch.randint(0, 40, (2, 7, 4), generator=gen)
    assert torch.equal(gather_points(x, idx), gather_points_reference(x, idx))
    assert torch.equal(group_points(x, groups), group_points_reference(x, groups))
    assert torch.equal(group_points(x, groups)[1, :, 3, 2], x[1, :, groups[1, 3, 2]])


def test_gradients_propagate():
    gen = torch.Generator().manual_seed(7)
    x = torch.randn(2, 3, 12, dtype=torch.float64, generator=gen, requires_grad=True)
    idx = torch.randint(0, 12, (2, 5), generator=gen)
    groups = torch.randint(0, 12, (2, 5, 4), generator=gen)
    neighbours = torch.randint(0, 12, (2, 9, 3), generator=gen)
    weight = torch.rand(2, 9, 3, dtype=torch.float64, generator=gen, requires_grad=True)
    assert torch.autograd.gradcheck(lambda f: gather_points(f, idx), (x,))
    assert torch.autograd.gradcheck(lambda f: group_points(f, groups), (x,))
    assert torch.autograd.gradcheck(lambda f, w: three_interpolate(f, neighbours, w), (x, weight))
    # Every gathered feature receives the count of its uses as gradient.
    group_points(x, groups).sum().backward()
    ones = torch.ones(2, 20, dtype=torch.float64)
    uses = torch.zeros(2, 12, dtype=torch.float64).scatter_add(1, groups.reshape(2, -1), ones)
    torch.testing.assert_close(x.grad, uses[:, None].expand(-1, 3, -1))


@pytest.mark.parametrize("dtype", [torch.float32, torch.bfloat16])
def test_linear_relu_matches_reference(dtype):
    torch.manual_seed(0)
    x, weight, bias = torch.randn(300, 48), torch.randn(40, 48), torch.randn(40)
    x, weight, bias = x.to(dtype), weight.to(dtype), bias.to(dtype)
    out = linear_relu(x, weight, bias)
    reference = linear_relu_reference(x, weight, bias)
    assert out.dtype == dtype and out.shape == (300, 40)
    assert (out >= 0).all() and (out == 0).any()
    tolerance = 1e-5 if dtype == torch.float32 else 2e-2
    torch.testing.assert_close(out.float(), reference.float(), atol=tolerance * reference.abs().max().item(), rtol=0)


@pytest.mark.parametrize("dtype", [torch.float32, torch.bfloat16])
def test_scale_shift_relu_matches_reference(dtype):
    gen = torch.Generator().manual_seed(0)
    x, scale, shift = torch.randn(300, 40, generator=gen), torch.randn(40, generator=gen), torch.randn(40, generator=gen)
    scale[0] = 0.0  # a channel the batch norm switches off
    x, scale, shift = x.to(dtype), scale.to(dtype), shift.to(dtype)
    out = scale_shift_relu(x, scale, shift)
    reference = scale_shift_relu_reference(x, scale, shift)
    assert out.dtype == dtype and out.shape == (300, 40)
    assert (out >= 0).all() and (out == 0).any()
    torch.testing.assert_close(out[:, 0], shift[0].relu().expand(300))
    tolerance = 1e-6 if dtype == torch.float32 else 1e-2
    torch.testing.assert_close(out.float(), reference.float(), atol=tolerance * reference.abs().max().item(), rtol=0)


@pytest.mark.parametrize("dtype", [torch.float32, torch.bfloat16])
def test_linear_matches_reference(dtype):
    torch.manual_seed(0)
    x, weight = torch.randn(300, 48).to(dtype), torch.randn(40, 48).to(dtype)
    out = linear(x, weight)
    reference = linear_reference(x, weight)
    assert out.dtype == dtype and out.shape == (300, 40)
    tolerance = 1e-5 if dtype == torch.float32 else 2e-2
    torch.testing.assert_close(out.float(), reference.float(), atol=tolerance * reference.abs().max().item(), rtol=0)
    # A stride-0 batch of one weight, as the decoder's folded constants hold it, reads the same.
    torch.testing.assert_close(linear(x, weight.expand(3, -1, -1)[1]), out)
