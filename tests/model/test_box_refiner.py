"""Box refinement from the shape code: residual targets, their inverse, the loss and the loading."""

import math

import numpy as np
import torch

from rfdnet.classes import REFERENCE_MEAN_SIZES
from rfdnet.geometry.boxes import iou_3d
from rfdnet.model.box_refiner import (HEADING_LIMIT, BoxRefiner, apply_refinement, box_frame, refinement_loss,
                                      refinement_targets)
from rfdnet.model.group_align import rotation_z


def _boxes(n: int, seed: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    center = torch.rand(n, 3, generator=g) * 4 - 2
    size = torch.rand(n, 3, generator=g) * 1.5 + 0.2
    heading = torch.rand(n, 1, generator=g) * 2 * math.pi - math.pi
    return torch.cat([center, size, heading], dim=1)


def _perturbed(boxes: torch.Tensor, heading_noise: float, seed: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    noisy = boxes.clone()
    noisy[:, :3] += torch.randn(len(boxes), 3, generator=g) * 0.1
    noisy[:, 3:6] *= torch.exp(torch.randn(len(boxes), 3, generator=g) * 0.1)
    noisy[:, 6] += (torch.rand(len(boxes), generator=g) * 2 - 1) * heading_noise
    return noisy


def test_targets_applied_to_the_proposal_give_the_ground_truth():
    gt = _boxes(64, 0)
    proposals = _perturbed(gt, 0.9 * HEADING_LIMIT, 1)
    target, valid = refinement_targets(proposals, gt)
    assert valid.all()
    refined = apply_refinement(proposals, target)
    assert torch.allclose(refined[:, :6], gt[:, :6], atol=1e-5)
    assert torch.allclose(torch.remainder(refined[:, 6] - gt[:, 6] + math.pi, 2 * math.pi) - math.pi,
                          torch.zeros(64), atol=1e-5)
    overlap = np.diag(iou_3d(refined.double().numpy(), gt.double().numpy()))
    assert overlap.min() > 0.999


def test_large_heading_errors_are_left_to_the_detector():
    gt = _boxes(32, 2)
    proposals = gt.clone()
    proposals[:, 6] += math.pi  # a half turn: the same box, the canonical shape turned round
    target, valid = refinement_targets(proposals, gt)
    assert not valid.any()
    assert torch.allclose(target, torch.zeros_like(target), atol=1e-5)
    # The loss does not ask for a heading correction where none is supervised.
    residual = torch.zeros(32, 7)
    residual[:, 6] = 0.3
    assert torch.allclose(refinement_loss(residual, target, valid), torch.zeros(32))


def test_untrained_refiner_keeps_the_proposals_and_bounds_the_heading():
    refiner = BoxRefiner(16, 8)
    boxes = _boxes(10, 3)
    residual = refiner(torch.randn(10, 32, 3), torch.rand(10, 32), torch.randn(10, 16))
    assert torch.equal(apply_refinement(boxes, residual), boxes)
    torch.nn.init.normal_(refiner.head[-1].weight, std=100.0)
    assert refiner(torch.randn(100, 32, 3), torch.rand(100, 32), torch.randn(100, 16))[:, 6].abs().max() <= HEADING_LIMIT


def test_box_frame_puts_a_box_s_corners_on_the_unit_cube():
    boxes = _boxes(4, 6)[None]  # (1, 4, 7)
    corners = torch.tensor([[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)])
    rot = rotation_z(boxes[0, :, 6])
    scene = boxes[0, :, None, :3] + torch.einsum("kij,kmj->kmi", rot, corners * boxes[0, :, None, 3:6])
    assert torch.allclose(box_frame(scene[None], boxes)[0], corners.expand(4, -1, -1), atol=1e-5)


def test_refiner_learns_box_errors_from_the_points(one_thread):
    """Points on the true boxes' faces, seen in noisy proposals' frames: the refiner halves the error."""
    torch.manual_seed(0)
    gt = _boxes(512, 4)
    gt[:, 6] = 0.0  # axis-aligned, small errors: what the head has to read is the points' extent
    proposals = _perturbed(gt, 0.0, 5)
    unit = torch.rand(512, 64, 3) - 0.5
    face = torch.randint(0, 3, (512, 64))
    unit.scatter_(2, face.unsqueeze(-1), torch.where(torch.rand(512, 64, 1) < 0.5, -0.5, 0.5))  # on a face
    scene = gt[:, None, :3] + unit * gt[:, None, 3:6]
    local = box_frame(scene[None], proposals[None])[0]
    target, valid = refinement_targets(proposals, gt)
    refiner = BoxRefiner(1, 64)
    optimizer = torch.optim.Adam(refiner.parameters(), lr=3e-3)
    feature = torch.zeros(512, 1)
    for _ in range(300):
        loss = refinement_loss(refiner(local, torch.ones(512, 64), feature), target, valid).mean()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    refined = apply_refinement(proposals, refiner(local, torch.ones(512, 64), feature).detach())
    before = (proposals[:, :3] - gt[:, :3]).norm(dim=1).mean()
    after = (refined[:, :3] - gt[:, :3]).norm(dim=1).mean()
    assert after < 0.5 * before, (before, after)


def test_a_refiner_config_loads_weights_trained_without_one(tmp_path):
    from rfdnet.model.rfdnet import RfDNet
    from rfdnet.train.trainer import load_initial_weights

    from tests.conftest import tiny_config, tiny_shape

    plain = RfDNet(tiny_config(), REFERENCE_MEAN_SIZES)
    refined = RfDNet(tiny_config(shape=tiny_shape(box_refinement=True)), REFERENCE_MEAN_SIZES)
    load_initial_weights(refined, {"model": plain.state_dict()}, tmp_path / "plain.pt")
    assert torch.equal(refined.decoder.fc_out.weight, plain.decoder.fc_out.weight)
    assert torch.count_nonzero(refined.box_refiner.head[-1].weight) == 0
