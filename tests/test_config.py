import re
from pathlib import Path

import pytest

from rfdnet.config import RfDNetConfig, ShapeConfig, load_config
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


@pytest.mark.parametrize("field, value, message", [
    ("mesh_fit_iterations", -1, "mesh_fit_iterations must be >= 0"),
    ("mesh_score_distance", -0.03, "mesh_score_distance must be a finite number >= 0"),
    ("mesh_score_distance", float("nan"), "mesh_score_distance must be a finite number >= 0"),
    ("floor_snap_distance", -0.1, "floor_snap_distance must be a finite number >= 0"),
    ("floor_snap_distance", float("inf"), "floor_snap_distance must be a finite number >= 0"),
    ("align_max_delta", -0.5, "align_max_delta must be >= 0"),
    ("mesh_threshold", 1.0, "mesh thresholds must lie in (0, 1)"),
])
def test_test_time_shape_settings_are_checked(field, value, message):
    with pytest.raises(InputError, match=re.escape(message)):
        ShapeConfig(**{field: value})
