"""Shape hypotheses: the pairwise IoU of occupancy samples, and the uncertainty of decoded grids."""

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from rfdnet.mesh.hypotheses import hypothesis_grids, mean_pairwise_iou, mean_pairwise_iou_reference


@settings(max_examples=40, deadline=None)
@given(st.integers(1, 3), st.integers(2, 5), st.integers(1, 40), st.floats(0.0, 1.0), st.integers(0, 2**31 - 1))
def test_mean_pairwise_iou_matches_the_loop_over_pairs(p, k, q, density, seed):
    inside = torch.as_tensor(np.random.default_rng(seed).random((p, k, q)) < density)
    torch.testing.assert_close(mean_pairwise_iou(inside), mean_pairwise_iou_reference(inside), atol=1e-6, rtol=0)


def test_mean_pairwise_iou_of_known_samples():
    a = torch.tensor([True, True, False, False])
    b = torch.tensor([False, False, True, True])
    c = torch.tensor([True, False, False, False])
    empty = torch.zeros(4, dtype=torch.bool)
    inside = torch.stack([torch.stack([a, a, a]), torch.stack([a, b, a]), torch.stack([a, c, empty]),
                          torch.stack([empty, empty, empty])])
    # pairs: (a, a) x3 -> 1; (a, b) 0, (a, a) 1, (b, a) 0 -> 1/3; (a, c) 1/2, (a, 0) 0, (c, 0) 0 -> 1/6; empty -> 1
    torch.testing.assert_close(mean_pairwise_iou(inside), torch.tensor([1.0, 1 / 3, 1 / 6, 1.0]))
    with pytest.raises(ValueError, match="at least 2 samples"):
        mean_pairwise_iou(inside[:, :1])


def test_hypothesis_grids_measure_the_disagreement_of_spheres():
    # Object 0: two samples of one sphere; object 1: spheres of radius 0.25 and 0.5, IoU (1/2)^3.
    radii = torch.tensor([0.4, 0.4, 0.25, 0.5])

    def field(points, hypothesis):
        return radii[hypothesis] - points.norm(dim=1)

    grids, uncertainty = hypothesis_grids(field, num_objects=2, num_samples=2)
    assert grids.shape == (2, 2, 17, 17, 17)
    assert uncertainty[0].item() == 0.0
    assert abs(uncertainty[1].item() - (1 - 0.5**3)) < 0.08  # a 16^3 grid's error on the small sphere
