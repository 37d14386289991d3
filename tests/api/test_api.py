"""Weights files (save, load, export from a checkpoint) and the Python API: load_model / predict."""

import dataclasses

import numpy as np
import pytest
import torch
import trimesh

from rfdnet.classes import CLASS_NAMES, REFERENCE_MEAN_SIZES
from rfdnet.config import DataConfig, InferenceConfig, ShapeConfig, config_to_dict
from rfdnet.data.scene import Scene
from rfdnet.errors import InputError
from rfdnet.geometry.transforms import scene_to_canonical
from rfdnet.model.rfdnet import RfDNet
from rfdnet.train.checkpoint import export_checkpoint
from rfdnet.weights import load_weights, read_metadata, save_weights
from tests.conftest import tiny_config, tiny_detector, write_rooms

TINY = tiny_config(
    detector=tiny_detector(
        sa_mlps=((8, 8, 16), (16, 16, 32), (16, 16, 32), (16, 16, 32)), fp_mlps=((32, 32), (32, 32)),
        vote_mlp=(32,), num_proposals=16, aggregation_mlp=(16, 16, 32), proposal_mlp=(32,),
    ),
    data=DataConfig(num_points=1024),
    shape=ShapeConfig(group_points=64, align_hidden=16, denoiser_hidden=16, code_dim=32, encoder_hidden=32,
                      latent_dim=8, latent_hidden=16, decoder_width=32, decoder_blocks=2),
    inference=InferenceConfig(mesh_resolution0=32, mesh_upsampling_steps=0),
)
CONFIDENT_CLASS = 1  # chair


def tiny_model(seed: int = 0) -> RfDNet:
    """A random tiny RfD-Net made to find objects: every proposal a confident chair whose box is its
    vote cluster's centre and the chair mean size, and an occupancy field full over the whole cube."""
    torch.manual_seed(seed)
    model = RfDNet(TINY, REFERENCE_MEAN_SIZES).eval()
    head = model.detector.head
    with torch.no_grad():
        head.out.weight.zero_()
        head.out.bias.zero_()
        head.out.bias[:2] = torch.tensor([-8.0, 8.0])  # objectness
        sem_start = head.output_dim - head.nc
        size_start = 2 + 3 + 2 * head.nh
        head.out.bias[sem_start + CONFIDENT_CLASS] = 8.0
        head.out.bias[size_start + CONFIDENT_CLASS] = 8.0
        model.decoder.fc_out.weight.zero_()
        model.decoder.fc_out.bias.fill_(5.0)
    return model


def write_tiny_weights(path) -> None:
    save_weights(path, tiny_model())


def write_dataset(root, num_scenes: int = 2, split: str = "test") -> list[Scene]:
    """Rooms of a floor and two procedural objects (a table and a chair), as surface points."""
    return write_rooms(root, [f"room{s}" for s in range(num_scenes)], [split], floor_points=600, object_points=500,
                       objects=[(0, (-0.8, 0.4), None), (1, (0.9, -0.5), None)], shape_id="s{scene}_{object}")


def test_weights_round_trip_keeps_every_tensor(tmp_path):
    model = tiny_model()
    save_weights(tmp_path / "w.safetensors", model, stages=("detection", "completion"))
    loaded = load_weights(tmp_path / "w.safetensors")
    assert not loaded.training and not loaded.decoder.training
    assert config_to_dict(loaded.config) == config_to_dict(TINY)
    original, restored = model.state_dict(), loaded.state_dict()
    assert original.keys() == restored.keys()
    assert all(torch.equal(original[k], restored[k]) for k in original)
    meta = read_metadata(tmp_path / "w.safetensors")
    assert meta["stages"] == ["detection", "completion"]
    np.testing.assert_array_equal(meta["mean_sizes"], REFERENCE_MEAN_SIZES)


def test_weights_files_get_an_ordinary_file_mode(tmp_path):
    import os

    umask = os.umask(0)
    os.umask(umask)
    save_weights(tmp_path / "w.safetensors", tiny_model())
    assert (tmp_path / "w.safetensors").stat().st_mode & 0o777 == 0o666 & ~umask, "not mkstemp's 0600"


def test_weights_from_a_detection_checkpoint_keep_the_shape_branch_at_init(tmp_path):
    torch.manual_seed(1)
    detector = RfDNet(TINY, REFERENCE_MEAN_SIZES).detector
    checkpoint = {"format_version": 1, "model": detector.state_dict(), "stage": "detection", "epoch": 3,
                  "best_map": 0.25, "config": config_to_dict(TINY),
                  "mean_sizes": torch.as_tensor(REFERENCE_MEAN_SIZES)}
    torch.save(checkpoint, tmp_path / "best.pt")
    assert export_checkpoint(tmp_path / "best.pt", tmp_path / "det.safetensors") == ["detection"]
    loaded = load_weights(tmp_path / "det.safetensors")
    state = loaded.detector.state_dict()
    assert all(torch.equal(state[k], v) for k, v in detector.state_dict().items())
    meta = read_metadata(tmp_path / "det.safetensors")
    assert meta["stages"] == ["detection"] and meta["training"]["epoch"] == 3
    # A whole-model checkpoint of a shape stage brings the shape branch too.
    full = tiny_model(seed=2)
    torch.save(checkpoint | {"model": full.state_dict(), "stage": "completion"}, tmp_path / "last.pt")
    assert export_checkpoint(tmp_path / "last.pt", tmp_path / "c.safetensors") == ["detection", "completion"]
    assert torch.equal(load_weights(tmp_path / "c.safetensors").decoder.fc_out.bias, full.decoder.fc_out.bias)


def test_export_weights_command(tmp_path, capsys):
    from rfdnet.cli import main

    torch.manual_seed(1)
    model = tiny_model()
    checkpoint = {"format_version": 1, "model": model.state_dict(), "stage": "joint", "epoch": 1,
                  "best_map": None, "config": config_to_dict(TINY), "mean_sizes": torch.as_tensor(REFERENCE_MEAN_SIZES)}
    torch.save(checkpoint, tmp_path / "last.pt")
    assert main(["export-weights", str(tmp_path / "last.pt"), "--out", str(tmp_path / "w.safetensors")]) == 0
    assert "stages: detection, joint" in capsys.readouterr().out
    assert torch.equal(load_weights(tmp_path / "w.safetensors").detector.head.out.bias, model.detector.head.out.bias)
    before = (tmp_path / "w.safetensors").read_bytes()
    assert main(["export-weights", str(tmp_path / "last.pt"), "--out", str(tmp_path / "w.safetensors")]) == 2
    assert "exists; pass --force" in capsys.readouterr().err
    assert (tmp_path / "w.safetensors").read_bytes() == before
    assert main(["export-weights", str(tmp_path / "last.pt"), "--out", str(tmp_path / "w.safetensors"), "--force"]) == 0
    capsys.readouterr()
    assert main(["export-weights", str(tmp_path / "last.pt"), "--out", str(tmp_path), "--force"]) == 2
    assert "is a folder" in capsys.readouterr().err
    # A mesh threshold chosen on validation goes into the weights' inference settings.
    assert read_metadata(tmp_path / "w.safetensors")["config"]["inference"]["mesh_threshold"] == 0.5
    assert main(["export-weights", str(tmp_path / "last.pt"), "--out", str(tmp_path / "t.safetensors"),
                 "--mesh-threshold", "0.7"]) == 0
    capsys.readouterr()
    assert read_metadata(tmp_path / "t.safetensors")["config"]["inference"]["mesh_threshold"] == 0.7
    assert load_weights(tmp_path / "t.safetensors").config.inference.mesh_threshold == 0.7
    assert main(["export-weights", str(tmp_path / "t.safetensors"), "--out", str(tmp_path / "m.safetensors"),
                 "--mesh-extraction", "tracked"]) == 0
    capsys.readouterr()
    assert load_weights(tmp_path / "m.safetensors").config.inference.mesh_extraction == "tracked"
    assert main(["export-weights", str(tmp_path / "last.pt"), "--out", str(tmp_path / "u.safetensors"),
                 "--mesh-threshold", "1.5"]) == 2
    assert "mesh thresholds must lie in (0, 1)" in capsys.readouterr().err
    assert not (tmp_path / "u.safetensors").exists()
    levels = "0.5,0.6,0.7,0.8,0.6,0.5,0.7,0.6"
    assert main(["export-weights", str(tmp_path / "last.pt"), "--out", str(tmp_path / "c.safetensors"),
                 "--class-mesh-thresholds", levels]) == 0
    capsys.readouterr()
    inference = load_weights(tmp_path / "c.safetensors").config.inference
    assert inference.class_thresholds() == tuple(float(t) for t in levels.split(","))
    # A level for all classes alone replaces the per-class levels of a checkpoint's config.
    torch.save(checkpoint | {"config": config_to_dict(load_weights(tmp_path / "c.safetensors").config)},
               tmp_path / "levels.pt")
    assert export_checkpoint(tmp_path / "levels.pt", tmp_path / "d.safetensors", mesh_threshold=0.65)
    assert load_weights(tmp_path / "d.safetensors").config.inference.class_thresholds() == (0.65,) * 8
    assert main(["export-weights", str(tmp_path / "last.pt"), "--out", str(tmp_path / "u.safetensors"),
                 "--class-mesh-thresholds", "0.5,0.6"]) == 2
    assert "needs 8 entries" in capsys.readouterr().err
    assert not (tmp_path / "u.safetensors").exists()
    # A weights file written again: the mesh fit, score weighing and floor snap set, the levels, tensors, stages and record kept.
    assert main(["export-weights", str(tmp_path / "c.safetensors"), "--out", str(tmp_path / "f.safetensors"),
                 "--mesh-fit-iterations", "12", "--mesh-score-distance", "0.03", "--floor-snap-distance", "0.1"]) == 0
    assert "stages: detection, joint" in capsys.readouterr().out
    refit, original = load_weights(tmp_path / "f.safetensors"), load_weights(tmp_path / "c.safetensors")
    assert refit.config.inference == dataclasses.replace(original.config.inference, mesh_fit_iterations=12,
                                                         mesh_score_distance=0.03, floor_snap_distance=0.1)
    assert refit.config.shape == original.config.shape
    assert all(torch.equal(v, original.state_dict()[k]) for k, v in refit.state_dict().items())
    assert read_metadata(tmp_path / "f.safetensors")["training"] == read_metadata(tmp_path / "c.safetensors")["training"]
    with pytest.raises(SystemExit) as exit_info:  # argparse's one-line error
        main(["export-weights", str(tmp_path / "c.safetensors"), "--out", str(tmp_path / "u.safetensors"),
              "--mesh-fit-iterations", "-1"])
    assert exit_info.value.code == 2 and "expected a non-negative integer" in capsys.readouterr().err
    for flag in ("--mesh-score-distance", "--floor-snap-distance"):
        for bad in ("-0.01", "nan", "far"):
            with pytest.raises(SystemExit) as exit_info:
                main(["export-weights", str(tmp_path / "c.safetensors"), "--out", str(tmp_path / "u.safetensors"),
                      flag, bad])
            assert exit_info.value.code == 2 and "expected a" in capsys.readouterr().err
    assert not (tmp_path / "u.safetensors").exists()
    torch.save({"model": model.state_dict()}, tmp_path / "other.pt")
    assert main(["export-weights", str(tmp_path / "other.pt"), "--out", str(tmp_path / "x.safetensors")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("rfdnet export-weights: error:") and "not an rfdnet checkpoint" in err
    assert not (tmp_path / "x.safetensors").exists()


def test_bad_weights_files_are_input_errors(tmp_path, monkeypatch):
    from rfdnet import load_model

    monkeypatch.setattr("rfdnet.api.DEFAULT_WEIGHTS", tmp_path / "absent.safetensors")
    with pytest.raises(InputError, match="no shipped weights in this build; pass a weights file"):
        load_model()
    with pytest.raises(InputError, match="no such weights file"):
        load_model(tmp_path / "missing.safetensors")
    (tmp_path / "junk.safetensors").write_bytes(b"not a safetensors file at all")
    with pytest.raises(InputError, match="not a safetensors file"):
        load_weights(tmp_path / "junk.safetensors")
    from safetensors.torch import save_file

    save_file({"x": torch.zeros(2)}, str(tmp_path / "foreign.safetensors"))
    with pytest.raises(InputError, match="not an rfdnet weights file"):
        load_weights(tmp_path / "foreign.safetensors")


def test_weights_of_format_1_load_with_their_inference_settings(tmp_path):
    """Format 1 kept the test-time settings inside the config's shape section; such a file loads to
    the same network with those settings as its InferenceConfig, and format 2 stores them apart."""
    import json

    from safetensors import safe_open
    from safetensors.torch import save_file

    model = tiny_model()
    save_weights(tmp_path / "v2.safetensors", model)
    with safe_open(str(tmp_path / "v2.safetensors"), framework="pt") as f:
        metadata = f.metadata()
    assert metadata["format_version"] == "2" and "inference" not in json.loads(metadata["config"])
    assert json.loads(metadata["inference"]) == config_to_dict(TINY.inference)
    old = json.loads(metadata["config"])
    old["shape"] |= {"mesh_resolution0": 32, "mesh_upsampling_steps": 0, "mesh_threshold": 0.6,
                     "mesh_fit_iterations": 5, "feature_dropout": 0.0}
    v1 = {**metadata, "format_version": "1", "config": json.dumps(old)}
    del v1["inference"]
    save_file({k: v.contiguous() for k, v in model.state_dict().items()}, str(tmp_path / "v1.safetensors"), metadata=v1)
    loaded = load_weights(tmp_path / "v1.safetensors")
    assert loaded.config.inference == dataclasses.replace(TINY.inference, mesh_threshold=0.6, mesh_fit_iterations=5)
    assert loaded.config.shape == TINY.shape
    assert all(torch.equal(v, model.state_dict()[k]) for k, v in loaded.state_dict().items())
    save_file({"x": torch.zeros(1)}, str(tmp_path / "v9.safetensors"), metadata={**v1, "format_version": "9"})
    with pytest.raises(InputError, match="weights format version 9"):
        load_weights(tmp_path / "v9.safetensors")


def test_a_damaged_weights_file_is_named_not_loaded(tmp_path):
    """A flipped bit in a tensor or in the metadata, or a cut file: one InputError naming the file."""
    save_weights(tmp_path / "w.safetensors", tiny_model())
    data = (tmp_path / "w.safetensors").read_bytes()
    header = 8 + int.from_bytes(data[:8], "little")
    flipped = bytearray(data)
    flipped[header + (len(data) - header) // 2] ^= 0x04
    (tmp_path / "tensor.safetensors").write_bytes(bytes(flipped))
    metadata = bytearray(data)
    at = data.index(b'mesh_threshold\\": 0.5')  # a JSON string inside the JSON header
    metadata[at + len(b'mesh_threshold\\": 0.')] = ord("6")  # still valid, but not what was written
    (tmp_path / "meta.safetensors").write_bytes(bytes(metadata))
    (tmp_path / "cut.safetensors").write_bytes(data[:-100])
    for name in ("tensor", "meta", "cut"):
        with pytest.raises(InputError, match=rf"{name}\.safetensors: (damaged weights file|not a safetensors)"):
            load_weights(tmp_path / f"{name}.safetensors")
    load_weights(tmp_path / "w.safetensors")


@pytest.mark.skipif(torch.cuda.is_available(), reason="needs a machine without CUDA")
def test_cuda_without_a_gpu_is_an_input_error(tmp_path):
    from rfdnet import load_model

    save_weights(tmp_path / "w.safetensors", tiny_model())
    with pytest.raises(InputError, match="no CUDA GPU"):
        load_model(tmp_path / "w.safetensors", device="cuda")


def test_predict_returns_placed_objects_and_ignores_extra_columns(tmp_path, one_thread):
    from rfdnet import DetectedObject, load_model

    scene = write_dataset(tmp_path / "data", num_scenes=1)[0]
    write_tiny_weights(tmp_path / "w.safetensors")
    model = load_model(tmp_path / "w.safetensors")
    objects = model.predict(scene.points)
    assert objects and all(isinstance(o, DetectedObject) for o in objects)
    scores = [o.score for o in objects]
    assert scores == sorted(scores, reverse=True) and min(scores) > 0.5
    for obj in objects:
        assert obj.class_id == CONFIDENT_CLASS and obj.class_name == CLASS_NAMES[CONFIDENT_CLASS]
        assert obj.box.shape == (7,)
        np.testing.assert_allclose(obj.box[3:6], REFERENCE_MEAN_SIZES[CONFIDENT_CLASS], rtol=1e-5)
        assert isinstance(obj.mesh, trimesh.Trimesh) and obj.mesh.is_watertight
        # The full-cube field meshes the padded box: the mesh sits in the box, in the scene frame.
        canonical = scene_to_canonical(obj.mesh.vertices, obj.box)
        assert np.abs(canonical).max() <= 0.55 + 1e-3 and np.abs(canonical).max() > 0.45
        np.testing.assert_allclose(obj.mesh.bounds.mean(0)[:2], obj.box[:2], atol=0.06)
    # Colours and normals after xyz change nothing; the same scan gives the same answer.
    extra = np.column_stack([scene.points, np.random.default_rng(0).random((len(scene.points), 3))])
    again = model.predict(extra)
    assert [o.box.tolist() for o in again] == [o.box.tolist() for o in objects]
    assert model.predict(scene.points, score_threshold=1.0) == []
    with pytest.raises(InputError, match="resolution must be one of 32, 64, 128"):
        model.predict(scene.points, resolution=48)
    with pytest.raises(InputError, match=r"\(N, 3\)"):
        model.predict(scene.points[:, :2])


def test_module_level_predict_uses_the_shipped_weights(tmp_path, monkeypatch, one_thread):
    import rfdnet
    from rfdnet.api import _shipped_model

    scene = write_dataset(tmp_path / "data", num_scenes=1)[0]
    write_tiny_weights(tmp_path / "w.safetensors")
    monkeypatch.setattr("rfdnet.api.DEFAULT_WEIGHTS", tmp_path / "w.safetensors")
    _shipped_model.cache_clear()
    try:
        objects = rfdnet.predict(scene.points, resolution=32)
        expected = rfdnet.load_model(tmp_path / "w.safetensors").predict(scene.points, resolution=32)
        assert objects and [o.box.tolist() for o in objects] == [o.box.tolist() for o in expected]
    finally:
        _shipped_model.cache_clear()


def test_export_of_checkpoints_from_rfdnet_train(tmp_path, one_thread):
    import dataclasses

    from rfdnet.config import TrainConfig
    from rfdnet.train import train

    write_dataset(tmp_path / "data", num_scenes=1, split="train")
    (tmp_path / "data" / "splits" / "val.txt").write_text("room0\n")
    config = dataclasses.replace(TINY, train=TrainConfig(epochs=1, batch_size=1, num_workers=0, val_every=1))
    train(config, "detection", tmp_path / "data", tmp_path / "det", device="cpu")
    train(config, "completion", tmp_path / "data", tmp_path / "comp", device="cpu", init=tmp_path / "det" / "best.pt")
    assert export_checkpoint(tmp_path / "det" / "last.pt", tmp_path / "det.safetensors") == ["detection"]
    assert export_checkpoint(tmp_path / "comp" / "best.pt", tmp_path / "comp.safetensors") == ["detection", "completion"]
    trained = torch.load(tmp_path / "comp" / "best.pt", weights_only=True)["model"]
    loaded = load_weights(tmp_path / "comp.safetensors").state_dict()
    assert all(torch.equal(loaded[k], v) for k, v in trained.items())
    assert read_metadata(tmp_path / "comp.safetensors")["training"]["epoch"] == 1
    # A weights file (the shipped model, say) is a starting point for more training too.
    result = train(config, "joint", tmp_path / "data", tmp_path / "joint", device="cpu",
                   init=tmp_path / "comp.safetensors")
    assert result.epoch == 1
    started = torch.load(tmp_path / "joint" / "last.pt", weights_only=True)
    assert torch.equal(started["mean_sizes"], torch.as_tensor(read_metadata(tmp_path / "comp.safetensors")["mean_sizes"]))


def test_shape_samples_give_each_object_its_hypotheses_and_uncertainty(tmp_path, one_thread):
    scene = write_dataset(tmp_path / "data", num_scenes=1)[0]
    model = load_model_of(tmp_path, z_weight=1.0)
    plain = model.predict(scene.points)
    assert all(o.shape_uncertainty is None and o.hypotheses == [] for o in plain)
    objects = model.predict(scene.points, shape_samples=4)
    assert [o.box.tolist() for o in objects] == [o.box.tolist() for o in plain]  # the z = 0 result is kept
    for obj, base in zip(objects, plain):
        assert 0.0 < obj.shape_uncertainty <= 1.0
        assert 1 <= len(obj.hypotheses) <= 4  # a sample without a surface has no mesh
        np.testing.assert_array_equal(obj.mesh.vertices, base.mesh.vertices)
        for mesh in obj.hypotheses:  # placed like the mesh: inside its padded box
            assert np.abs(scene_to_canonical(mesh.vertices, obj.box)).max() <= 0.55 + 1e-3
    again = model.predict(scene.points, shape_samples=4)
    assert [o.shape_uncertainty for o in again] == [o.shape_uncertainty for o in objects]  # fixed samples of z
    for bad in (1, -2):
        with pytest.raises(InputError, match="shape samples must be 0"):
            model.predict(scene.points, shape_samples=bad)
    # A decoder that ignores z decodes one shape K times: no uncertainty.
    deaf = load_model_of(tmp_path, z_weight=0.0)
    assert all(o.shape_uncertainty == 0.0 for o in deaf.predict(scene.points, shape_samples=3))


def load_model_of(tmp_path, z_weight: float):
    """The tiny model with an occupancy field that depends on the point and, times z_weight, on z."""
    from rfdnet import load_model

    model = tiny_model()
    with torch.no_grad():
        torch.manual_seed(1)
        model.decoder.fc_out.weight.normal_(0.0, 0.5)
        model.decoder.fc_out.bias.fill_(0.5)
        model.decoder.fc_z.weight.mul_(z_weight)
    path = tmp_path / f"w-z{z_weight}.safetensors"
    save_weights(path, model)
    return load_model(path)


def test_paper_method_turns_every_extra_off_and_keeps_output_options():
    from rfdnet.pipeline import METHODS, with_method

    shipped = InferenceConfig(refine_boxes=True, mesh_threshold=0.65, mesh_class_thresholds=(0.7,) * 8,
                              mesh_fit_iterations=15, mesh_score_distance=0.04, floor_snap_distance=0.1,
                              mesh_voxel_size=0.02, mesh_max_error=0.005, shape_samples=4, mesh_upsampling_steps=1,
                              min_box_points=5, mesh_extraction="tracked")
    paper = with_method(shipped, "paper")
    assert not paper.refine_boxes and not paper.clip_align_delta and paper.min_box_points == 0
    assert paper.mesh_extraction == "mise"
    assert paper.class_thresholds() == (0.5,) * 8
    assert (paper.mesh_fit_iterations, paper.mesh_score_distance, paper.floor_snap_distance) == (0, 0.0, 0.0)
    kept = ("mesh_resolution0", "mesh_upsampling_steps", "mesh_voxel_size", "mesh_max_error", "shape_samples")
    assert all(getattr(paper, k) == getattr(shipped, k) for k in kept)
    assert with_method(shipped, "weights") == shipped and METHODS == ("weights", "paper")
    with pytest.raises(InputError, match="unknown method 'ours'"):
        with_method(shipped, "ours")


def test_predict_by_the_paper_s_method_equals_the_extras_switched_off(tmp_path, one_thread):
    from rfdnet import load_model

    scene = write_dataset(tmp_path / "data", num_scenes=1)[0]
    # A network with a box refiner and a ΔR bound, both of them moving what it predicts.
    torch.manual_seed(0)
    shaped = dataclasses.replace(TINY, shape=dataclasses.replace(TINY.shape, box_refinement=True, align_max_delta=0.01))
    network = RfDNet(shaped, REFERENCE_MEAN_SIZES).eval()
    network.load_state_dict({**network.state_dict(), **tiny_model().state_dict()})
    with torch.no_grad():
        network.group_align.mlp2[-1].bias.fill_(0.5)  # a ΔR far beyond its bound
        network.box_refiner.head[-1].bias[:3].fill_(0.2)  # every box moved by the refiner
    network.config = dataclasses.replace(network.config, inference=dataclasses.replace(
        network.config.inference, mesh_fit_iterations=3, floor_snap_distance=0.5, mesh_score_distance=0.05,
        mesh_threshold=0.7))
    save_weights(tmp_path / "w.safetensors", network)
    model = load_model(tmp_path / "w.safetensors")
    extras = model.predict(scene.points)
    paper = model.predict(scene.points, method="paper")
    network.config = dataclasses.replace(network.config, inference=dataclasses.replace(
        network.config.inference, mesh_fit_iterations=0, floor_snap_distance=0.0, mesh_score_distance=0.0,
        mesh_threshold=0.5, refine_boxes=False, clip_align_delta=False))
    save_weights(tmp_path / "plain.safetensors", network)
    plain = load_model(tmp_path / "plain.safetensors").predict(scene.points)
    assert [o.box.tolist() for o in paper] == [o.box.tolist() for o in plain]
    assert [o.score for o in paper] == [o.score for o in plain]
    assert [len(o.mesh.faces) for o in paper] == [len(o.mesh.faces) for o in plain]
    # The extras moved boxes (refiner, snap, fit) and weighted scores: the two methods differ here.
    assert [o.score for o in extras] != [o.score for o in paper]
    assert not np.allclose([o.box for o in extras], [o.box for o in paper])
    with pytest.raises(InputError, match="unknown method"):
        model.predict(scene.points, method="best")
    # The bound reaches the shape codes (the full-cube decoder above meshes every code alike).
    from rfdnet.data.dataset import prepare_points
    from rfdnet.pipeline import shape_codes

    batch = prepare_points(scene.points, network.config)
    with torch.no_grad():
        outputs = network.detector(batch)
    bounded, unbounded = (shape_codes(network, batch, outputs, 0, np.arange(2), False, clip)[1]["code"]
                          for clip in (True, False))
    assert not torch.allclose(bounded, unbounded)
