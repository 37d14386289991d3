import re
from pathlib import Path

import pytest

from rfdnet.config import (DetectorConfig, InferenceConfig, RfDNetConfig, ShapeConfig, config_from_dict,
                           config_to_dict, load_config, save_config)
from rfdnet.errors import InputError

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
RECIPE = Path(__file__).resolve().parents[1] / "recipes" / "rfdnet-synth"


def test_a_base_config_is_overridden_section_by_section(tmp_path):
    (tmp_path / "base.yaml").write_text("detector:\n  num_proposals: 64\n  sa_centers: [512, 256, 128, 64]\n"
                                        "train:\n  epochs: 7\n  val_every: 2\n")
    (tmp_path / "stage.yaml").write_text("base: base.yaml\ntrain:\n  epochs: 3\nshape:\n  code_dim: 64\n")
    config = load_config(tmp_path / "stage.yaml")
    assert config.detector.num_proposals == 64 and config.detector.sa_centers == (512, 256, 128, 64)
    assert config.train.epochs == 3 and config.train.val_every == 2
    assert config.shape.code_dim == 64
    assert config.shape.decoder_width == RfDNetConfig().shape.decoder_width


def test_bad_bases_are_input_errors(tmp_path):
    (tmp_path / "a.yaml").write_text("base: b.yaml\n")
    (tmp_path / "b.yaml").write_text("base: a.yaml\n")
    with pytest.raises(InputError, match="cycle"):
        load_config(tmp_path / "a.yaml")
    (tmp_path / "c.yaml").write_text("base: missing.yaml\n")
    with pytest.raises(InputError, match="missing.yaml: no such config file"):
        load_config(tmp_path / "c.yaml")
    (tmp_path / "d.yaml").write_text("- 1\n- 2\n")
    with pytest.raises(InputError, match="expected a mapping"):
        load_config(tmp_path / "d.yaml")


def test_the_stage_configs_share_the_cpu_small_network():
    small = load_config(CONFIGS / "cpu-small.yaml")
    for name in ("completion.yaml", "joint.yaml"):
        stage = load_config(RECIPE / name)
        assert stage.detector == small.detector and stage.shape == small.shape and stage.data == small.data
        assert stage.train != small.train
    load_config(CONFIGS / "paper.yaml")


def test_every_recipe_stage_loads_and_is_one_base_deep():
    import yaml

    stages = sorted(RECIPE.glob("*.yaml"))
    assert stages
    for path in stages:
        load_config(path)
        base = yaml.safe_load(path.read_text()).get("base")
        assert base is None or "base" not in yaml.safe_load((path.parent / base).read_text()), path.name


@pytest.mark.parametrize("field, value, message", [
    ("mesh_fit_iterations", -1, "mesh_fit_iterations must be >= 0"),
    ("mesh_score_distance", -0.03, "mesh_score_distance must be a finite number >= 0"),
    ("mesh_score_distance", float("nan"), "mesh_score_distance must be a finite number >= 0"),
    ("floor_snap_distance", -0.1, "floor_snap_distance must be a finite number >= 0"),
    ("floor_snap_distance", float("inf"), "floor_snap_distance must be a finite number >= 0"),
    ("mesh_threshold", 1.0, "mesh thresholds must lie in (0, 1)"),
])
def test_inference_settings_are_checked(field, value, message):
    with pytest.raises(InputError, match=re.escape(message)):
        InferenceConfig(**{field: value})


def test_mesh_extraction_is_checked():
    with pytest.raises(InputError, match="mesh_extraction must be one of mise, tracked"):
        InferenceConfig(mesh_extraction="dense")
    with pytest.raises(InputError, match="even mesh_resolution0"):
        InferenceConfig(mesh_extraction="tracked", mesh_resolution0=33)


def test_align_max_delta_is_checked():
    with pytest.raises(InputError, match=re.escape("align_max_delta must be >= 0")):
        ShapeConfig(align_max_delta=-0.5)


def test_configs_of_the_earlier_layout_load_with_their_test_time_keys_moved(tmp_path):
    """Before InferenceConfig the test-time keys sat in `shape:` (YAML files, checkpoints, weights
    format 1); they load into `inference`, and the removed feature_dropout loads only when off."""
    old = config_to_dict(RfDNetConfig())
    inference = old.pop("inference")
    del inference["refine_boxes"], inference["mesh_voxel_size"], inference["mesh_max_error"]  # newer keys
    del inference["shape_samples"], inference["clip_align_delta"], inference["min_box_points"]
    del inference["mesh_extraction"]
    old["shape"] |= inference | {"mesh_threshold": 0.7, "mesh_fit_iterations": 12, "feature_dropout": 0.0}
    config = config_from_dict(RfDNetConfig, old)
    assert config.inference == InferenceConfig(mesh_threshold=0.7, mesh_fit_iterations=12)
    assert config.shape == ShapeConfig()
    (tmp_path / "old.yaml").write_text("shape:\n  mesh_class_thresholds: [0.6, 0.6, 0.6, 0.6, 0.6, 0.6, 0.6, 0.6]\n"
                                       "  code_dim: 64\n")
    loaded = load_config(tmp_path / "old.yaml")
    assert loaded.inference.class_thresholds() == (0.6,) * 8 and loaded.shape.code_dim == 64
    with pytest.raises(InputError, match="feature_dropout"):
        config_from_dict(RfDNetConfig, {"shape": {"feature_dropout": 0.5}})
    with pytest.raises(InputError, match="both shape: and inference:"):
        config_from_dict(RfDNetConfig, {"shape": {"mesh_threshold": 0.6}, "inference": {"mesh_threshold": 0.7}})


def test_config_files_load():
    assert load_config("configs/paper.yaml") == RfDNetConfig()
    small = load_config("configs/cpu-small.yaml")
    assert small.data.num_points == 20_000 and small.detector.num_seeds == 512
    assert small.detector.num_proposals == 128 and small.detector.sa_radii == DetectorConfig().sa_radii


def test_config_round_trip(tmp_path):
    config = load_config("configs/cpu-small.yaml")
    save_config(tmp_path / "c.yaml", config)
    assert load_config(tmp_path / "c.yaml") == config
    assert config_to_dict(config)["detector"]["sa_mlps"][0] == [32, 32, 64]


@pytest.mark.parametrize("text, message", [
    ("detector:\n  num_propsals: 8\n", "detector.num_propsals"),
    ("trainer: {}\n", "'trainer'"),
    ("detector:\n  num_proposals: many\n", "expected an integer"),
    ("detector:\n  sa_radii: [0.2, 0.4]\n", "4 entries"),
    ("data:\n  scale_range: [0.9]\n", "expected 2 values"),
    ("detector: [1, 2\n", "not valid YAML"),
])
def test_bad_config_raises_input_error(tmp_path, text, message):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(InputError, match=message):
        load_config(path)


def test_stored_configs_without_the_paper_switches_keep_what_their_networks_were_made_with():
    """Weights files and checkpoints written before fps, align_to_unit_box and detach_boxes existed
    were built with QuickFPS, unit-box clusters and detached boxes; a YAML file that leaves the keys
    out gets the paper's values."""
    from rfdnet.config import config_from_stored

    stored = config_to_dict(RfDNetConfig())
    del stored["detector"]["fps"], stored["shape"]["align_to_unit_box"], stored["shape"]["detach_boxes"]
    old = config_from_stored(stored)
    assert (old.detector.fps, old.shape.align_to_unit_box, old.shape.detach_boxes) == ("approximate", True, True)
    assert config_from_dict(RfDNetConfig, stored) == RfDNetConfig()
    new = config_from_stored(config_to_dict(RfDNetConfig()))
    assert (new.detector.fps, new.shape.align_to_unit_box, new.shape.detach_boxes) == ("exact", False, False)
    with pytest.raises(InputError, match="fps must be one of exact, approximate"):
        DetectorConfig(fps="quick")


def test_cpu_small_keeps_the_settings_its_recipes_trained_with():
    small = load_config("configs/cpu-small.yaml")
    assert small.detector.fps == "approximate" and small.shape.align_to_unit_box and small.shape.detach_boxes
    assert (small.data.max_rotation_deg, small.data.scale_range) == (30.0, (0.9, 1.1))
    paper = load_config("configs/paper.yaml")
    assert (paper.data.max_rotation_deg, paper.data.scale_range, paper.shape.encoder_hidden) == (45.0, (1.0, 1.0), 512)


def test_skip_propagation_takes_the_variants_of_table_7():
    assert ShapeConfig().skip_propagation == "full" and ShapeConfig(skip_propagation="no_denoiser").seg_weight == 0.0
    with pytest.raises(InputError, match="skip_propagation must be one of full, features, points, no_denoiser"):
        ShapeConfig(skip_propagation="c1")
