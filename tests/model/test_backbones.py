"""The proposal networks of the paper's Table 4 (DetectorConfig.backbone): shapes, gradients, and a
tiny overfit each, beside VoteNet's own in test_detector.py."""

import dataclasses

import numpy as np
import pytest
import torch

from rfdnet.classes import REFERENCE_MEAN_SIZES
from rfdnet.config import BACKBONES, RfDNetConfig
from rfdnet.errors import InputError
from rfdnet.eval.detection import evaluate_detections
from rfdnet.model.context import EdgeConv, GlobalSceneContext, NonLocal, edge_features, knn_graph
from rfdnet.model.detector import VoteNetDetector
from rfdnet.model.losses import detection_loss
from rfdnet.model.rfdnet import RfDNet
from rfdnet.pipeline import detect
from tests.conftest import SCENES, tiny_config, tiny_detector
from tests.model.test_detector import OVERFIT, batch_of, root  # noqa: F401 (the fixture)

OTHERS = [b for b in BACKBONES if b != "votenet"]


def test_a_backbone_outside_table_4_is_an_input_error():
    with pytest.raises(InputError, match="backbone must be one of votenet, boxnet, mlcvnet, votenet_dgcnn"):
        tiny_detector(backbone="pointrcnn")


@pytest.mark.parametrize("backbone", OTHERS)
def test_every_backbone_gives_votenet_s_outputs(backbone):
    torch.manual_seed(0)
    reference = VoteNetDetector(tiny_detector(), REFERENCE_MEAN_SIZES).eval()(torch.rand(2, 1024, 4))
    out = VoteNetDetector(tiny_detector(backbone=backbone), REFERENCE_MEAN_SIZES).eval()(torch.rand(2, 1024, 4))
    for key, value in reference.items():
        if key == "vote_xyz" and backbone == "boxnet":
            assert key not in out  # no voting, no vote loss
            continue
        assert out[key].shape == value.shape, key


def _fit(backbone: str, batch: dict, steps: int) -> VoteNetDetector:
    """A tiny detector of `backbone` after `steps` Adam steps (cosine schedule) on `batch`."""
    torch.manual_seed(0)
    config = dataclasses.replace(OVERFIT, backbone=backbone)
    model = VoteNetDetector(config, REFERENCE_MEAN_SIZES)
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-2)
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(optimizer, steps)
    for _ in range(steps):
        optimizer.zero_grad()
        detection_loss(model(batch["points"]), batch, config)[0].backward()
        optimizer.step()
        schedule.step()
    return model


@pytest.mark.parametrize("backbone", OTHERS)
def test_every_parameter_of_each_backbone_learns(backbone, root, one_thread):  # noqa: F811
    """After the first step (the context blocks start as the identity), the box loss reaches every weight."""
    model = _fit(backbone, batch_of(root, 1024), steps=2)
    silent = [name for name, p in model.named_parameters() if p.grad is None or p.grad.abs().sum() == 0]
    assert silent == []


@pytest.mark.parametrize("backbone", OTHERS)
def test_each_backbone_overfits_two_rooms(backbone, root, one_thread):  # noqa: F811
    batch = batch_of(root, 2048)
    model = _fit(backbone, batch, steps=150)
    with torch.no_grad():
        predictions = detect(model.eval()(batch["points"]), nms_iou=0.25)
    truths = [{"boxes": np.asarray(b), "classes": np.asarray(c)} for b, c in SCENES.values()]
    result = evaluate_detections(predictions, truths, iou_thresholds=(0.25,))[0.25]
    # BoxNet's proposals sit on the objects' surfaces: by VoteNet's objectness rule (within 0.3 m of
    # a centre) an object whose surface is farther than that from its centre has no positive one,
    # which is what makes it the weak baseline (measured: 2 of the 6 boxes, mAP 0.34; the others 1.0).
    assert result["mAP"] > (0.3 if backbone == "boxnet" else 0.9), result


@pytest.mark.parametrize("backbone", OTHERS)
def test_rfdnet_takes_every_backbone_and_the_shape_loss_reaches_it(backbone, one_thread):
    """Each backbone trains with and without the joint stage: the shape branch reads its features."""
    torch.manual_seed(0)
    base = tiny_config()
    config = dataclasses.replace(base, detector=dataclasses.replace(base.detector, backbone=backbone))
    assert isinstance(config, RfDNetConfig)
    model = RfDNet(config, REFERENCE_MEAN_SIZES)
    points = torch.rand(1, 1024, 4)
    outputs = model.detector(points)
    features = outputs["proposal_features"].transpose(1, 2)[:, :3]
    boxes = torch.tensor([[[0.5, 0.5, 0.5, 0.4, 0.4, 0.4, 0.0]] * 3])
    model.encode(points[..., :3], boxes, features)["code"].square().sum().backward()
    # The backbone's own module is upstream of the features (its zeroed last norm gets a gradient).
    detector = model.detector
    own = {"boxnet": lambda: detector.backbone.fp2.mlp[0].weight, "mlcvnet": lambda: detector.scene_context.gate.weight,
           "votenet_dgcnn": lambda: detector.vote_graph.out[1].weight}[backbone]()
    assert own.grad is not None and own.grad.abs().sum() > 0


def test_non_local_attends_over_the_whole_set_and_starts_as_the_identity():
    torch.manual_seed(0)
    block = NonLocal(8).eval()
    x = torch.randn(2, 8, 30)
    assert torch.equal(block(x), x)
    with torch.no_grad():
        block.out[1].weight.fill_(1.0)
    y = block(x)
    moved = x.clone()
    moved[:, :, 5] += 1.0  # one member changes every member's output
    assert (block(moved) - y)[:, :, 20].abs().sum() > 0
    assert torch.allclose(block(x[:, :, torch.randperm(30)]).sort(dim=2).values, y.sort(dim=2).values, atol=1e-5)


def test_global_scene_context_gates_each_cluster_within_zero_and_one():
    torch.manual_seed(0)
    gsc = GlobalSceneContext(16, 8)
    clusters = torch.rand(2, 8, 10) + 0.1
    gated = gsc(torch.randn(2, 16, 40), clusters)
    assert gated.shape == clusters.shape and (gated > 0).all() and (gated < clusters).all()


def test_knn_edges_match_a_brute_force_reference():
    torch.manual_seed(0)
    x = torch.randn(2, 5, 12)
    neighbours = knn_graph(x, 4)
    distance = ((x.transpose(1, 2)[:, :, None] - x.transpose(1, 2)[:, None]) ** 2).sum(-1)
    expected = distance.argsort(dim=-1)[..., :4]
    assert torch.equal(neighbours.sort(-1).values, expected.sort(-1).values)
    edges = edge_features(x, neighbours)  # (B, 2C, T, k)
    b, t, j = 1, 7, 2
    n = neighbours[b, t, j]
    torch.testing.assert_close(edges[b, :5, t, j], x[b, :, n] - x[b, :, t])
    torch.testing.assert_close(edges[b, 5:, t, j], x[b, :, t])


def test_edge_conv_starts_as_the_identity_and_then_mixes_neighbours():
    torch.manual_seed(0)
    conv = EdgeConv(6, hidden=8, k=4).eval()
    xyz, features = torch.rand(1, 20, 3), torch.randn(1, 6, 20)
    assert torch.equal(conv(xyz, features), features)
    with torch.no_grad():
        conv.out[1].weight.fill_(1.0)
    assert not torch.equal(conv(xyz, features), features)
