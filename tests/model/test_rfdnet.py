"""The whole network: detection + group & align + skip propagation + occupancy decoder + meshes."""

import dataclasses

import numpy as np
import pytest
import torch

from rfdnet.classes import REFERENCE_MEAN_SIZES
from rfdnet.data.dataset import SceneDataset, collate
from rfdnet.data.scene import load_shape_mesh
from rfdnet.eval.completion import mesh_iou
from rfdnet.eval.detection import evaluate_detections
from rfdnet.model.losses import detection_loss, shape_loss
from rfdnet.geometry.transforms import place_mesh
from rfdnet.model.rfdnet import RfDNet
from rfdnet.pipeline import detect, object_points, reconstruct, refine_boxes, shape_codes
from tests.conftest import tiny_config, tiny_room

CONFIG = tiny_config()
DETECTOR, SHAPE, INFERENCE = CONFIG.detector, CONFIG.shape, CONFIG.inference


def test_shape_outputs_and_losses_are_well_formed(tmp_path, one_thread):
    tiny_room(tmp_path)
    batch = collate([SceneDataset(tmp_path, "train", 2048, False, mean_sizes=REFERENCE_MEAN_SIZES, num_queries=256)[0]])
    torch.manual_seed(0)
    model = RfDNet(CONFIG, REFERENCE_MEAN_SIZES)
    out = model(batch["points"], batch)
    assert out["occupancy_logits"].shape == (1, 16, 256) and out["seg_logits"].shape == (1, 16, 128, 2)
    total, terms = shape_loss(out, SHAPE.lambda_seg)
    assert torch.isfinite(total) and set(terms) >= {"occupancy", "kl", "seg", "occupancy_iou"}
    total.backward()
    assert model.decoder.fc_out.weight.grad is not None
    # The completion stage leaves the detector fixed: no gradient reaches it.
    frozen = RfDNet(CONFIG, REFERENCE_MEAN_SIZES)
    frozen.set_freeze_detector(True)
    frozen.train()
    assert not frozen.detector.training and frozen.decoder.training
    shape_loss(frozen(batch["points"], batch), SHAPE.lambda_seg)[0].backward()
    assert all(p.grad is None for p in frozen.detector.parameters())


@pytest.mark.parametrize("detach", [False, True])
def test_the_shape_loss_reaches_the_boxes_unless_they_are_detached(tmp_path, one_thread, detach):
    """Eq. 1 is differentiable in the box: the paper's shape branch trains the centre and heading
    outputs too; detach_boxes (ours) leaves them to the box loss."""
    tiny_room(tmp_path)
    batch = collate([SceneDataset(tmp_path, "train", 2048, False, mean_sizes=REFERENCE_MEAN_SIZES, num_queries=256)[0]])
    torch.manual_seed(0)
    model = RfDNet(dataclasses.replace(CONFIG, shape=dataclasses.replace(SHAPE, detach_boxes=detach)),
                   REFERENCE_MEAN_SIZES)
    # The shape branch's logits of every kept proposal: the shape loss itself is masked to
    # positives, of which an untrained detector has none.
    out = model(batch["points"], batch)
    (out["seg_logits"].square().sum() + out["occupancy_logits"].square().sum()).backward()
    grad = model.detector.head.out.weight.grad  # the box head's last layer: only the boxes use it here
    if detach:
        assert grad is None or grad.abs().sum() == 0
    else:
        assert grad[2:5].abs().sum() > 0  # objectness 2, then the centre's 3 outputs
    # The proposal features carry the shape loss into the detector either way (skip propagation).
    assert model.detector.aggregation.mlp[0].weight.grad.abs().sum() > 0


@pytest.mark.parametrize("mode", ["full", "features", "points", "no_denoiser"])
def test_skip_propagation_variants_make_the_code_from_what_table_7_says(mode, one_thread):
    """Full: points and feature; c1 ("features"): the feature alone; c2 ("points"): the points alone;
    c3 ("no_denoiser"): every point, whatever the denoiser says."""
    torch.manual_seed(0)
    model = RfDNet(dataclasses.replace(CONFIG, shape=dataclasses.replace(SHAPE, skip_propagation=mode)),
                   REFERENCE_MEAN_SIZES).eval()
    points = torch.rand(1, 600, 3) * 2 - 1
    boxes = torch.tensor([[[0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 0.3]]])
    features = torch.randn(1, 1, DETECTOR.aggregation_mlp[-1])

    def code(points=points, features=features):
        return model.encode(points, boxes, features)["code"]

    with torch.no_grad():
        base = code()
        moved = code(points=points * 0.8)
        other = code(features=torch.randn_like(features))
        # A denoiser that calls the points with x > 0 (in the box frame) the object.
        model.denoiser.forward = lambda p: torch.stack([-p[..., 0], p[..., 0]], dim=-1)
        half = code()
        model.denoiser.forward = lambda p: torch.stack([p[..., 0] - 9, 9 - p[..., 0]], dim=-1)  # all of them
        whole = code()
    assert torch.equal(base, moved) == (mode == "features")
    assert torch.equal(base, other) == (mode == "points")
    assert torch.equal(half, whole) == (mode in ("features", "no_denoiser"))
    assert model.config.shape.seg_weight == (SHAPE.lambda_seg if mode in ("full", "points") else 0.0)


def test_rfdnet_overfits_one_scene_boxes_and_shapes(tmp_path, one_thread):
    """Boxes to mAP@0.5 > 0.9 and meshes that overlap the true shapes, from one scene, on a CPU.

    The paper's stages in miniature: the detector first, then the shape branch on the fixed detector.
    """
    scene = tiny_room(tmp_path)
    dataset = SceneDataset(tmp_path, "train", 2048, False, mean_sizes=REFERENCE_MEAN_SIZES, num_queries=256)
    torch.manual_seed(0)
    model = RfDNet(CONFIG, REFERENCE_MEAN_SIZES)
    fixed = dataset[0]  # one scan sample throughout; fresh occupancy queries each step
    first = collate([fixed])
    optimizer = torch.optim.Adam(model.detector.parameters(), lr=1e-2)
    for _ in range(300):
        loss, _ = detection_loss(model(first["points"]), first, DETECTOR)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()

    model.set_freeze_detector(True)
    model.train()
    steps = 300
    optimizer = torch.optim.Adam(model.shape_parameters(), lr=5e-3)
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(optimizer, steps)
    train_iou = []
    for step in range(steps):
        dataset.set_epoch(step)
        queries = dataset[0]
        batch = collate([fixed | {k: queries[k] for k in ("occupancy_points", "occupancies")}])
        out = model(batch["points"], batch)
        loss, terms = shape_loss(out, SHAPE.lambda_seg)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        schedule.step()
        train_iou.append(terms["occupancy_iou"])
    assert set(out["shape_assignment"][0].tolist()) == {0, 1}, "both objects reach the shape branch"
    # Training occupancy IoU (posterior z, fresh queries every step), over 20 steps since one batch
    # is noisy. Where it gets in 300 steps depends on the CPU's arithmetic (0.62 on an AMD EPYC,
    # above 0.7 on the Xeon this test was first run on), so the test asks for clear learning.
    start, end = np.mean(train_iou[:20]), np.mean(train_iou[-20:])
    assert end > max(0.55, start + 0.15), (start, end)

    model.eval()
    result = reconstruct(model, first["points"], INFERENCE, per_class=False, score_threshold=0.3)[0]
    truth = [{"boxes": scene.boxes, "classes": scene.box_classes}]
    assert evaluate_detections([result], truth)[0.5]["mAP"] > 0.9
    ious = []
    for k in range(scene.num_objects):
        found = np.flatnonzero(result.classes == scene.box_classes[k])
        mesh = result.meshes[found[0]]
        assert mesh.is_watertight
        gt = place_mesh(load_shape_mesh(tmp_path, scene.shape_ids[k]), scene.boxes[k])
        ious.append(mesh_iou(mesh, gt, voxel_size=0.03))
    # A 32^3 mesh of a tiny decoder after 300 steps: the table comes out (measured 0.42), the
    # thin-legged chair as a rough blob in the right place (0.18).
    assert min(ious) > 0.1 and np.mean(ious) > 0.25, ious

    # Per-class iso-levels, class by class: a lower one grows the table, a higher one shrinks the chair.
    def volume(res, class_id):
        return res.meshes[np.flatnonzero(res.classes == class_id)[0]].volume

    levels = [0.5] * len(REFERENCE_MEAN_SIZES)
    levels[0], levels[1] = 0.2, 0.8
    shifted = reconstruct(model, first["points"], dataclasses.replace(INFERENCE, mesh_class_thresholds=tuple(levels)),
                          per_class=False, score_threshold=0.3)[0]
    assert volume(shifted, 0) > 1.1 * volume(result, 0) and volume(shifted, 1) < 0.9 * volume(result, 1)

    # The mesh fit moves each box and its mesh together: the canonical meshes stay the ones above,
    # and the placed objects stay at least about as close to their ground truth.
    from rfdnet.geometry.transforms import scene_to_canonical

    fitted = reconstruct(model, first["points"], dataclasses.replace(INFERENCE, mesh_fit_iterations=15),
                         per_class=False, score_threshold=0.3)[0]
    assert not np.array_equal(fitted.boxes, result.boxes)
    assert np.abs(fitted.boxes[:, :3] - result.boxes[:, :3]).max() <= 0.2  # fit_box's max_shift
    for mesh, box, before, box_before in zip(fitted.meshes, fitted.boxes, result.meshes, result.boxes):
        np.testing.assert_allclose(scene_to_canonical(mesh.vertices, box),
                                   scene_to_canonical(before.vertices, box_before), atol=1e-4)
    fitted_ious = []
    for k in range(scene.num_objects):
        mesh = fitted.meshes[np.flatnonzero(fitted.classes == scene.box_classes[k])[0]]
        gt = place_mesh(load_shape_mesh(tmp_path, scene.shape_ids[k]), scene.boxes[k])
        fitted_ious.append(mesh_iou(mesh, gt, voxel_size=0.03))
    assert np.mean(fitted_ious) > np.mean(ious) - 0.03, (ious, fitted_ious)

    # Scores weighed by mesh agreement: the same objects and meshes, each score the detection's times
    # its mesh's agreement with the points the denoiser gives its proposal, the rows sorted by it.
    from rfdnet.mesh.agreement import mean_point_distance

    weighed = reconstruct(model, first["points"], dataclasses.replace(INFERENCE, mesh_score_distance=0.03),
                          per_class=False, score_threshold=0.3)[0]
    assert np.all(np.diff(weighed.scores) <= 0)
    rows = [int(np.flatnonzero(result.proposals == p)[0]) for p in weighed.proposals]
    assert sorted(rows) == list(range(len(result.proposals)))
    with torch.no_grad():
        out = model.detector(first["points"])
        unique = np.unique(weighed.proposals)
        _, encoded = shape_codes(model, first["points"], out, 0, unique)
    clouds = object_points(first["points"], encoded)
    for row, k in enumerate(rows):
        np.testing.assert_array_equal(weighed.meshes[row].vertices, result.meshes[k].vertices)
        cloud = clouds[int(np.searchsorted(unique, weighed.proposals[row]))]
        distance = mean_point_distance(weighed.meshes[row].vertices, cloud)
        assert weighed.mesh_distances[row] == pytest.approx(distance, rel=1e-5)
        expected = result.scores[k] * np.exp(-distance / 0.03)
        assert weighed.scores[row] == pytest.approx(expected, rel=1e-5)
        assert weighed.detection_scores[row] == result.scores[k] == result.detection_scores[k]
        assert weighed.scores[row] < result.scores[k]

    # The floor snap: boxes ending near the room's floor end on it, their tops and canonical meshes kept.
    from rfdnet.geometry.floor import floor_height

    snapped = reconstruct(model, first["points"], dataclasses.replace(INFERENCE, floor_snap_distance=0.1),
                          per_class=False, score_threshold=0.3)[0]
    floor = floor_height(first["points"][0, :, :3].numpy())
    assert abs(floor) < 0.005
    np.testing.assert_array_equal(snapped.proposals, result.proposals)
    bottom = result.boxes[:, 2] - result.boxes[:, 5] / 2
    near = np.abs(bottom - floor) <= 0.1
    assert near.any()
    np.testing.assert_allclose(snapped.boxes[near, 2] - snapped.boxes[near, 5] / 2, floor, atol=1e-5)
    np.testing.assert_allclose(snapped.boxes[:, 2] + snapped.boxes[:, 5] / 2,
                               result.boxes[:, 2] + result.boxes[:, 5] / 2, atol=1e-5)
    np.testing.assert_array_equal(snapped.boxes[~near], result.boxes[~near])
    for mesh, box, before, box_before in zip(snapped.meshes, snapped.boxes, result.meshes, result.boxes):
        np.testing.assert_allclose(scene_to_canonical(mesh.vertices, box),
                                   scene_to_canonical(before.vertices, box_before), atol=1e-4)


def test_trainer_runs_the_shape_stages_from_a_detection_checkpoint(tmp_path, one_thread):
    from rfdnet.config import DataConfig, TrainConfig
    from rfdnet.train import train
    from rfdnet.train.metrics_log import read_records

    tiny_room(tmp_path / "data")
    config = dataclasses.replace(
        CONFIG, data=DataConfig(num_points=2048, augment=True),
        train=TrainConfig(epochs=1, batch_size=1, num_workers=0, val_every=1),
    )
    train(config, "detection", tmp_path / "data", tmp_path / "det", device="cpu")
    for stage, init in (("completion", tmp_path / "det" / "last.pt"), ("joint", tmp_path / "completion" / "last.pt")):
        result = train(config, stage, tmp_path / "data", tmp_path / stage, device="cpu", init=init)
        record = read_records(tmp_path / stage / "metrics.jsonl")[-1]
        assert {"occupancy", "kl", "seg"} <= set(record["train"]) and "val" in record
        assert result.epoch == 1
    # The completion stage kept the detector it started from.
    det = torch.load(tmp_path / "det" / "last.pt", weights_only=True)["model"]
    completion = torch.load(tmp_path / "completion" / "last.pt", weights_only=True)["model"]
    assert all(torch.equal(det[k], completion[f"detector.{k}"]) for k in det)

    # The refine stage on the completion run: the box refiner alone changes.
    from rfdnet.train.checkpoint import export_checkpoint
    from rfdnet.weights import load_weights

    refining = dataclasses.replace(config, shape=dataclasses.replace(SHAPE, box_refinement=True, refiner_lr=1e-2),
                                   train=dataclasses.replace(config.train, epochs=2))
    train(refining, "refine", tmp_path / "data", tmp_path / "refine", device="cpu",
          init=tmp_path / "completion" / "last.pt")
    record = read_records(tmp_path / "refine" / "metrics.jsonl")[-1]
    assert set(record["train"]) == {"refine", "total"} and "val" in record
    refined = torch.load(tmp_path / "refine" / "last.pt", weights_only=True)["model"]
    assert all(torch.equal(completion[k], refined[k]) for k in completion), "only the refiner may change"
    assert any(refined[k].abs().sum() > 0 for k in refined if k.startswith("box_refiner.head.4"))
    assert export_checkpoint(tmp_path / "refine" / "last.pt", tmp_path / "r.safetensors") == [
        "detection", "completion", "refine"]
    assert load_weights(tmp_path / "r.safetensors").box_refiner is not None
    # A shape stage after it records what its start went through, then itself.
    train(refining, "completion", tmp_path / "data", tmp_path / "again", device="cpu",
          init=tmp_path / "refine" / "last.pt")
    assert export_checkpoint(tmp_path / "again" / "last.pt", tmp_path / "a.safetensors") == [
        "detection", "completion", "refine", "completion"]


def test_box_refinement_trains_and_places_the_meshes(tmp_path, one_thread):
    """With box refinement: its loss term and gradient in training; at test the refined boxes are the
    ones reconstruct returns, refine_boxes gives, and the meshes sit in."""
    from rfdnet.model.box_refiner import apply_refinement
    from rfdnet.geometry.transforms import scene_to_canonical

    tiny_room(tmp_path)
    batch = collate([SceneDataset(tmp_path, "train", 2048, False, mean_sizes=REFERENCE_MEAN_SIZES, num_queries=256)[0]])
    torch.manual_seed(0)
    config = dataclasses.replace(CONFIG, shape=dataclasses.replace(SHAPE, box_refinement=True))
    model = RfDNet(config, REFERENCE_MEAN_SIZES)
    out = model(batch["points"], batch)
    assert out["refinement"].shape == out["refinement_targets"].shape == (1, 16, 7)
    out["shape_positive"] = torch.ones_like(out["shape_positive"])  # an untrained detector has few
    total, terms = shape_loss(out, SHAPE.lambda_seg, config.shape.lambda_refine)
    assert terms["refine"] > 0
    total.backward()
    assert model.box_refiner.head[-1].weight.grad.abs().sum() > 0

    model.eval()
    with torch.no_grad():
        model.box_refiner.head[-1].bias.copy_(torch.tensor([0.2, 0.0, 0.0, 0.1, 0.0, 0.0, 0.0]))
        outputs = model.detector(batch["points"])
    plain = detect(outputs, per_class=False)[0]
    refined = refine_boxes(model, batch["points"], outputs, detect(outputs, per_class=False))[0]
    expected = apply_refinement(torch.from_numpy(plain.boxes), torch.tensor([0.2, 0, 0, 0.1, 0, 0, 0]).expand(
        len(plain.boxes), 7)).numpy()
    assert np.allclose(refined.boxes, expected, atol=1e-5)
    result = reconstruct(model, batch["points"], INFERENCE, per_class=False)[0]
    assert np.allclose(result.boxes, refined.boxes, atol=1e-5)
    for mesh, box in zip(result.meshes, result.boxes):
        if not mesh.is_empty:  # inside its refined box (the MISE cube is the unit box padded by 10%)
            assert np.abs(scene_to_canonical(mesh.vertices, box)).max() <= 0.55 + 1e-4
