import dataclasses
import math

import numpy as np
import pytest
import torch

from rfdnet.classes import NUM_CLASSES, REFERENCE_MEAN_SIZES
from rfdnet.config import DetectorConfig
from rfdnet.data.dataset import SceneDataset, collate
from rfdnet.eval.detection import evaluate_detections
from rfdnet.geometry.box_coder import decode_heading, decode_size, encode_heading, encode_size
from rfdnet.model.detector import VoteNetDetector, decode_boxes
from rfdnet.pipeline import detect
from rfdnet.model.losses import detection_loss
from tests.conftest import tiny_detector
from tests.conftest import SCENES, write_box_root

TINY = tiny_detector(num_proposals=32)
# Fits two rooms of boxes to mAP@0.5 > 0.9 in a few hundred steps on a CPU. Every vote is a
# proposal centre (128 of 128): with fewer, FPS over the unsupervised background votes can leave a
# small object without a proposal within the positive radius, and it then never learns its box.
OVERFIT = dataclasses.replace(TINY, num_proposals=128)


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    path = tmp_path_factory.mktemp("boxes")
    write_box_root(path)
    return path


def batch_of(root, num_points: int, augment: bool = False) -> dict:
    data = SceneDataset(root, "train", num_points=num_points, augment=augment, max_objects=8)
    return collate([data[i] for i in range(len(data))])


def test_output_shapes():
    torch.manual_seed(0)
    model = VoteNetDetector(TINY, REFERENCE_MEAN_SIZES)
    points = torch.rand(2, 1024, 4) * torch.tensor([4.0, 4.0, 2.0, 2.0])
    out = model(points)
    b, s, k, nh, nc = 2, 128, 32, 12, NUM_CLASSES
    expected = {
        "seed_xyz": (b, s, 3), "seed_inds": (b, s), "vote_xyz": (b, s, 3), "aggregated_xyz": (b, k, 3),
        "objectness_logits": (b, k, 2), "center": (b, k, 3), "heading_scores": (b, k, nh),
        "heading_residuals": (b, k, nh), "size_scores": (b, k, nc), "size_residuals": (b, k, nc, 3),
        "sem_cls_scores": (b, k, nc), "proposal_features": (b, 32, k),
    }
    for name, shape in expected.items():
        assert tuple(out[name].shape) == shape, name
    # Seeds are input points, and seed_inds says which.
    assert out["seed_inds"].dtype == torch.int64
    torch.testing.assert_close(out["seed_xyz"], torch.gather(points[..., :3], 1, out["seed_inds"][..., None].expand(-1, -1, 3)))
    assert decode_boxes(out).shape == (b, k, 7)


def test_paper_head_has_69_outputs():
    model = VoteNetDetector(DetectorConfig(), REFERENCE_MEAN_SIZES)
    assert model.head.output_dim == 69
    assert model.aggregation.out_channels == 128  # D_p
    assert model.backbone.out_channels == 256


def test_mean_sizes_are_saved_in_the_state_dict():
    sizes = REFERENCE_MEAN_SIZES * 1.5
    state = VoteNetDetector(TINY, sizes).state_dict()
    restored = VoteNetDetector(TINY, REFERENCE_MEAN_SIZES)
    restored.load_state_dict(state)
    np.testing.assert_allclose(restored.mean_sizes.numpy(), sizes)


def test_heading_round_trip():
    angles = torch.linspace(-math.pi, math.pi, 1001, dtype=torch.float64)[:-1]
    bins, residual = encode_heading(angles, 12)
    assert bins.min() >= 0 and bins.max() <= 11
    assert residual.abs().max() <= math.pi / 12 + 1e-9
    torch.testing.assert_close(decode_heading(bins, residual, 12), angles)
    centres = torch.arange(12, dtype=torch.float64) * (2 * math.pi / 12)
    bins, residual = encode_heading(centres, 12)
    assert bins.tolist() == list(range(12))
    torch.testing.assert_close(residual, torch.zeros(12, dtype=torch.float64))


def test_size_round_trip():
    mean_sizes = torch.from_numpy(REFERENCE_MEAN_SIZES)
    classes = torch.arange(NUM_CLASSES).repeat(3)
    sizes = mean_sizes[classes] * torch.linspace(0.5, 1.5, len(classes))[:, None]
    residuals = encode_size(sizes, classes, mean_sizes)
    torch.testing.assert_close(decode_size(classes, residuals, mean_sizes), sizes)


def test_decode_boxes_picks_the_best_bin_and_cluster():
    k, nh = 2, 12
    heading_scores = torch.zeros(1, k, nh)
    heading_scores[0, 0, 3], heading_scores[0, 1, 11] = 5.0, 5.0
    heading_residuals = torch.full((1, k, nh), 0.05)
    size_scores = torch.zeros(1, k, NUM_CLASSES)
    size_scores[0, 0, 1], size_scores[0, 1, 6] = 5.0, 5.0
    size_residuals = torch.zeros(1, k, NUM_CLASSES, 3)
    size_residuals[0, 0, 1] = torch.tensor([0.1, -0.1, 0.2])
    outputs = {
        "center": torch.tensor([[[1.0, 2.0, 0.5], [-1.0, 0.0, 1.0]]]), "heading_scores": heading_scores,
        "heading_residuals": heading_residuals, "size_scores": size_scores, "size_residuals": size_residuals,
        "mean_sizes": torch.from_numpy(REFERENCE_MEAN_SIZES),
    }
    boxes = decode_boxes(outputs)[0]
    np.testing.assert_allclose(boxes[0, 3:6], REFERENCE_MEAN_SIZES[1] + [0.1, -0.1, 0.2], rtol=1e-6)
    np.testing.assert_allclose(boxes[1, 3:6], REFERENCE_MEAN_SIZES[6], rtol=1e-6)
    assert boxes[0, 6].item() == pytest.approx(3 * math.pi / 6 + 0.05)
    assert boxes[1, 6].item() == pytest.approx(11 * math.pi / 6 + 0.05 - 2 * math.pi)
    np.testing.assert_allclose(boxes[:, :3], outputs["center"][0])


def test_losses_are_finite_and_decrease(root, one_thread):
    torch.manual_seed(0)
    model = VoteNetDetector(TINY, REFERENCE_MEAN_SIZES)
    batch = batch_of(root, 1024)
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-3)
    history = []
    for _ in range(40):
        total, terms = detection_loss(model(batch["points"]), batch, TINY)
        assert torch.isfinite(total) and all(math.isfinite(v) for v in terms.values())
        optimizer.zero_grad()
        total.backward()
        optimizer.step()
        history.append(terms)
    assert set(terms) >= {"vote", "objectness", "center", "heading_cls", "heading_reg", "size_cls", "size_reg",
                          "sem_cls", "total"}
    # Box terms only count once proposals turn positive; the total and the always-on terms must fall.
    for name, ratio in (("total", 0.8), ("vote", 0.9), ("center", 0.8), ("objectness", 0.8)):
        first, last = [np.mean([h[name] for h in part]) for part in (history[:5], history[-5:])]
        assert last < ratio * first, name


def test_loss_of_a_scene_without_objects_is_finite(root):
    torch.manual_seed(0)
    model = VoteNetDetector(TINY, REFERENCE_MEAN_SIZES)
    batch = batch_of(root, 1024)
    batch["box_label_mask"][1] = 0
    batch["vote_label_mask"][1] = 0
    total, _ = detection_loss(model(batch["points"]), batch, TINY)
    total.backward()
    assert torch.isfinite(total)
    assert all(torch.isfinite(p.grad).all() for p in model.parameters() if p.grad is not None)


def test_detect_returns_valid_boxes(root):
    torch.manual_seed(0)
    model = VoteNetDetector(TINY, REFERENCE_MEAN_SIZES).eval()
    with torch.no_grad():
        out = model(batch_of(root, 1024)["points"])
    out["objectness_logits"][..., 1] += 5.0  # an untrained net: make every proposal count
    for per_class in (True, False):
        results = detect(out, nms_iou=0.25, per_class=per_class)
        assert len(results) == 2
        for r in results:
            m = len(r.boxes)
            assert m > 0 and r.boxes.shape == (m, 7) and r.classes.shape == (m,) == r.scores.shape
            assert np.isfinite(r.boxes).all()
            assert np.all((r.boxes[:, 6] >= -math.pi) & (r.boxes[:, 6] < math.pi))
            assert np.all((r.classes >= 0) & (r.classes < NUM_CLASSES))
            assert np.all((r.scores > 0) & (r.scores <= 1)) and np.all(np.diff(r.scores) <= 0)
    fewer = detect(out, score_threshold=0.5)
    assert all(np.all(r.scores > 0.5) for r in fewer)


def test_detector_overfits_two_scenes(root, one_thread):
    """The must-show: fitting two rooms of boxes to mAP@0.5 > 0.9 (VOC07 11-point)."""
    torch.manual_seed(0)
    model = VoteNetDetector(OVERFIT, REFERENCE_MEAN_SIZES)
    batch = batch_of(root, 2048)
    steps = 500
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-2)
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(optimizer, steps)
    for _ in range(steps):
        total, _ = detection_loss(model(batch["points"]), batch, OVERFIT)
        optimizer.zero_grad()
        total.backward()
        optimizer.step()
        schedule.step()

    with torch.no_grad():
        predictions = detect(model.eval()(batch["points"]), nms_iou=0.25)
    ground_truths = [{"boxes": np.asarray(boxes), "classes": np.asarray(classes)} for boxes, classes in SCENES.values()]
    result = evaluate_detections(predictions, ground_truths, iou_thresholds=(0.25, 0.5))
    assert result[0.5]["mAP"] > 0.9, result


@pytest.mark.parametrize("fps", ["exact", "approximate"])
def test_the_fps_setting_picks_the_sampler_of_every_set_abstraction(fps):
    """fps "exact" samples the SA centres and vote clusters as the reference greedy FPS does."""
    from rfdnet.ops import furthest_point_sample, furthest_point_sample_reference

    detector = VoteNetDetector(tiny_detector(fps=fps), REFERENCE_MEAN_SIZES)
    layers = [*detector.backbone.sa, detector.aggregation]
    assert all(layer.exact_fps == (fps == "exact") for layer in layers)
    xyz = torch.rand(1, 3000, 3)
    _, _, inds = detector.backbone.sa[0](xyz, torch.rand(1, 1, 3000))
    expected = (furthest_point_sample_reference if fps == "exact" else
                lambda p, n: furthest_point_sample(p, n, exact=False))(xyz, 256)
    assert torch.equal(inds, expected)


@pytest.mark.parametrize("per_class", [True, False])
def test_min_box_points_drops_empty_boxes_before_nms_as_the_reference_does(per_class):
    """Two confident chairs, one over 50 scan points and one over none: the reference's
    remove_empty_box (min_box_points = 5) keeps the first only; 0 keeps both."""
    k = 2
    size_scores = torch.zeros(1, k, NUM_CLASSES)
    size_scores[..., 1] = 5.0
    sem = torch.zeros(1, k, NUM_CLASSES)
    sem[..., 1] = 5.0
    outputs = {
        "center": torch.tensor([[[0.0, 0.0, 0.5], [3.0, 3.0, 0.5]]]), "heading_scores": torch.zeros(1, k, 12),
        "heading_residuals": torch.zeros(1, k, 12), "size_scores": size_scores,
        "size_residuals": torch.zeros(1, k, NUM_CLASSES, 3), "mean_sizes": torch.from_numpy(REFERENCE_MEAN_SIZES),
        "objectness_logits": torch.tensor([[[-5.0, 5.0], [-5.0, 5.0]]]), "sem_cls_scores": sem,
    }
    points = torch.cat([torch.rand(1, 50, 3) * 0.2 + torch.tensor([-0.1, -0.1, 0.4]), torch.zeros(1, 50, 1)], dim=-1)
    kept = detect(outputs, per_class=per_class, points=points, min_box_points=5)[0]
    every = detect(outputs, per_class=per_class)[0]
    assert set(every.proposals.tolist()) == {0, 1} and set(kept.proposals.tolist()) == {0}
    with pytest.raises(ValueError, match="needs the points"):
        detect(outputs, min_box_points=5)
