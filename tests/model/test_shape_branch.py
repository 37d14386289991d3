import math

import numpy as np
import pytest
import torch

from rfdnet.geometry.transforms import canonical_to_scene
from rfdnet.model.shape import (
    CBNBlock, ConditionalBatchNorm, Denoiser, LatentEncoder, OccupancyDecoder, SkipPropagationEncoder,
    kl_per_dimension, kl_standard_normal, masked_max,
)
from rfdnet.model.group_align import GroupAndAlign, objectness_dropout


def _object_scene(box: np.ndarray, seed: int = 0):
    """Points of one object in its canonical frame, placed by `box`, plus far background points."""
    rng = np.random.default_rng(seed)
    canonical = rng.uniform(-0.5, 0.5, size=(300, 3))
    scene = canonical_to_scene(canonical, box)
    far = rng.uniform(5, 6, size=(200, 3))
    points = torch.tensor(np.concatenate([scene, far]), dtype=torch.float32)[None]
    return points, torch.tensor(canonical, dtype=torch.float32)


def test_group_and_align_recovers_the_box_frame_at_initialisation():
    box = np.array([1.0, -2.0, 0.6, 0.8, 1.4, 1.2, 2.3])
    points, canonical = _object_scene(box)
    module = GroupAndAlign(radius=1.2, num_points=512, unit_box=True).eval()
    aligned, idx = module(points, torch.tensor(box, dtype=torch.float32)[None, None])
    assert aligned.shape == (1, 1, 512, 3) and idx.shape == (1, 1, 512)
    own = idx[0, 0] < 300
    assert own.all(), "background points 5 m away must not be grouped"
    torch.testing.assert_close(aligned[0, 0], canonical[idx[0, 0]], atol=1e-5, rtol=0)
    # The paper's Eq. 1 leaves the cluster in metres: the same frame, times the box's size.
    module.unit_box = False
    metric, same = module(points, torch.tensor(box, dtype=torch.float32)[None, None])
    assert torch.equal(same, idx)
    torch.testing.assert_close(metric[0, 0], canonical[idx[0, 0]] * torch.tensor(box[3:6], dtype=torch.float32),
                               atol=1e-5, rtol=0)


def _fit_known_rotation_and_offset(module: GroupAndAlign) -> tuple[float, float]:
    """Train `module`'s (ΔR, Δc) on a box off by 0.3 rad and 15 cm -> (error before, after)."""
    true_box = np.array([0.5, 0.3, 0.5, 1.0, 0.8, 0.6, 0.4])
    points, canonical = _object_scene(true_box, seed=1)
    given = torch.tensor([[[0.65, 0.3, 0.5, 1.0, 0.8, 0.6, 0.1]]], dtype=torch.float32)
    optim = torch.optim.Adam(module.parameters(), lr=3e-3)

    def error():
        aligned, idx = module(points, given)
        return (aligned[0, 0] - canonical[idx[0, 0]]).abs().mean()
    module.eval()
    before = error().item()
    module.train()
    for _ in range(300):
        optim.zero_grad()
        loss = error()
        loss.backward()
        optim.step()
    module.eval()
    return before, error().item()


def test_group_and_align_learns_a_known_rotation_and_offset(one_thread):
    torch.manual_seed(0)
    # The learned (ΔR, Δc) must absorb the detector's error.
    before, after = _fit_known_rotation_and_offset(GroupAndAlign(radius=1.5, num_points=300, unit_box=True))
    assert before > 0.05
    assert after < 0.2 * before


def test_objectness_dropout_keeps_the_top_proposals():
    objectness = torch.tensor([[0.1, 0.9, 0.5, 0.7]])
    assert objectness_dropout(objectness, 2).tolist() == [[1, 3]]
    assert objectness_dropout(objectness, 10).shape == (1, 4)


def test_masked_max_ignores_background_and_falls_back_when_all_masked():
    x = torch.tensor([[[1.0], [5.0], [3.0]], [[2.0], [7.0], [4.0]]])
    mask = torch.tensor([[True, False, True], [False, False, False]])
    assert masked_max(x, mask).flatten().tolist() == [3.0, 7.0]


def _randomised_decoder() -> OccupancyDecoder:
    torch.manual_seed(0)
    decoder = OccupancyDecoder(code_dim=64, latent_dim=8, width=32)
    for module in decoder.modules():  # move off the identity initialisation
        if isinstance(module, ConditionalBatchNorm):
            torch.nn.init.normal_(module.gamma.weight, std=0.1)
            torch.nn.init.normal_(module.beta.weight, std=0.1)
        if isinstance(module, CBNBlock):
            torch.nn.init.normal_(module.fc1.weight, std=0.1)
    decoder.train()
    for _ in range(3):  # non-trivial running statistics
        decoder(torch.randn(4, 200, 3), torch.randn(4, 8), torch.randn(4, 64))
    return decoder.eval()


def test_folded_decoder_equals_eval_forward():
    decoder = _randomised_decoder()
    code, points = torch.randn(3, 64), torch.rand(3, 50, 3) - 0.5
    with torch.no_grad():
        reference = decoder(points, torch.zeros(3, 8), code)
        folded = decoder.query(points.reshape(-1, 3), torch.arange(3).repeat_interleave(50), decoder.fold(code))
    torch.testing.assert_close(folded.reshape(3, 50), reference, atol=1e-5, rtol=1e-5)
    z = torch.randn(3, 8)  # a sampled latent folds into the same constants
    with torch.no_grad():
        reference = decoder(points, z, code)
        folded = decoder.query(points.reshape(-1, 3), torch.arange(3).repeat_interleave(50), decoder.fold(code, z))
    torch.testing.assert_close(folded.reshape(3, 50), reference, atol=1e-5, rtol=1e-5)


def test_bfloat16_folded_decoder_stays_close_to_float32():
    decoder = _randomised_decoder()
    code, points = torch.randn(3, 64), torch.rand(3 * 50, 3) - 0.5
    objects = torch.arange(3).repeat_interleave(50)
    with torch.no_grad():
        exact = decoder.query(points, objects, decoder.fold(code))
        low = decoder.query(points, objects, decoder.fold(code, dtype=torch.bfloat16))
    assert low.dtype == torch.float32
    # bfloat16 keeps 8 bits of mantissa: errors of a few parts in a thousand of the logits' scale.
    scale = exact.abs().max()
    assert (low - exact).abs().max() < 0.02 * scale
    assert (low - exact).abs().max() > 0  # it did compute in bfloat16


def test_precision_auto_takes_bf16_only_on_amx_cpus(monkeypatch):
    from rfdnet.errors import InputError
    from rfdnet.model import precision

    monkeypatch.setattr(precision, "cpu_has_amx_bf16", lambda: True)
    assert precision.resolve_precision("auto", torch.device("cpu")) == "bf16"
    assert precision.resolve_precision("auto", torch.device("cuda")) == "fp32"
    assert precision.decoder_dtype("fp32", torch.device("cpu")) == torch.float32
    monkeypatch.setattr(precision, "cpu_has_amx_bf16", lambda: False)
    assert precision.resolve_precision("auto", torch.device("cpu")) == "fp32"
    assert precision.decoder_dtype("bf16", torch.device("cpu")) == torch.bfloat16
    with pytest.raises(InputError, match="unknown precision"):
        precision.resolve_precision("fp16", torch.device("cpu"))


def test_shape_encoder_pipeline_shapes_and_masking():
    torch.manual_seed(0)
    points, feats = torch.rand(2, 64, 3) - 0.5, torch.randn(2, 16)
    seg = Denoiser(hidden=32)(points)
    assert seg.shape == (2, 64, 2)
    encoder = SkipPropagationEncoder(proposal_dim=16, code_dim=24, hidden=32)
    foreground = torch.zeros(2, 64, dtype=torch.bool)
    foreground[:, :32] = True
    code = encoder(points, feats, foreground)
    assert code.shape == (2, 24)
    # Background points do not change the code.
    moved = points.clone()
    moved[:, 32:] += 3.0
    torch.testing.assert_close(encoder(moved, feats, foreground), code)
    mean, log_std = LatentEncoder(code_dim=24, latent_dim=8, hidden=16)(points, torch.rand(2, 64) > 0.5, code)
    assert mean.shape == log_std.shape == (2, 8)


def test_kl_is_zero_for_the_standard_normal_and_positive_otherwise():
    zeros = torch.zeros(2, 4)
    assert torch.allclose(kl_standard_normal(zeros, zeros), torch.zeros(2))
    assert (kl_standard_normal(torch.ones(2, 4), zeros) > 0).all()


def test_kl_per_dimension_is_zero_at_the_prior_and_sums_to_the_row_kl():
    torch.testing.assert_close(kl_per_dimension(torch.zeros(3), torch.zeros(3)), torch.zeros(3))
    kl = kl_per_dimension(torch.tensor([1.0, 0.0]), torch.tensor([0.0, math.log(0.5)]))
    torch.testing.assert_close(kl, torch.tensor([0.5, 0.5 * (0.25 - 1) - math.log(0.5)]))
    mean, log_std = torch.randn(3, 5), torch.randn(3, 5)
    torch.testing.assert_close(kl_per_dimension(mean, log_std).sum(-1), kl_standard_normal(mean, log_std))


def test_a_bounded_group_and_align_keeps_delta_r_within_its_bound_and_still_learns_a_rotation(one_thread):
    torch.manual_seed(0)
    module = GroupAndAlign(radius=1.5, num_points=300, max_delta=0.5, unit_box=True)
    with torch.no_grad():  # a regressor whose raw output is far beyond the bound
        module.mlp2[-1].bias.fill_(5.0)
    local = torch.randn(1, 1, 300, 3)
    delta_rot, _ = module.correction(local)
    assert delta_rot.abs().max() <= 0.5 and delta_rot.abs().min() > 0.49
    unbounded, _ = module.correction(local, clip=False)  # the paper's Eq. 1, for --method paper
    torch.testing.assert_close(unbounded, torch.full_like(unbounded, 5.0))
    with torch.no_grad():
        module.mlp2[-1].bias.zero_()
    before, after = _fit_known_rotation_and_offset(module)
    assert after < 0.2 * before
