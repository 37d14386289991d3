"""`rfdnet synth --randomize`: warped shapes keep true labels; cameras and rooms drawn per room; same bytes."""

import json
from dataclasses import replace

import numpy as np
import pytest

from rfdnet.classes import NUM_CLASSES
from rfdnet.cli import main
from rfdnet.data.scene import read_meta
from rfdnet.data.synth.dataset import SynthConfig, generate_dataset
from rfdnet.data.synth.furniture import ProceduralSource
from rfdnet.data.synth.randomize import (RandomizeConfig, deform_shape, draw_room, draw_scanner, draw_sensor,
                                         warp_points)
from rfdnet.data.synth.room import LAYOUTS, RoomConfig, generate_layout
from rfdnet.data.synth.scanner import ScannerConfig
from tests.data.synth.test_dataset import _files
from tests.data.synth.test_room import BoxSource

SMALL = SynthConfig(num_scenes=2, seed=11, num_points=3000, scanner=ScannerConfig(views=8, width=60, height=45))


def test_the_warp_is_one_to_one_and_keeps_orientation():
    rng = np.random.default_rng(0)
    taper, lean = np.array([0.4, -0.4]), np.array([0.15, -0.1])
    points = rng.uniform(-0.55, 0.55, (2000, 3))
    step = 1e-5
    jacobian = np.stack([(warp_points(points + step * e, taper, lean) - warp_points(points, taper, lean)) / step
                         for e in np.eye(3)], axis=2)
    assert np.linalg.det(jacobian).min() > 0.5
    # One-to-one: z is kept, and at each z the map is an invertible affine map of (x, y).
    warped = warp_points(points, taper, lean)
    z = points[:, 2:3]
    back = (warped[:, :2] - lean * (z + 0.5)) / (1 + taper * z)
    np.testing.assert_allclose(back, points[:, :2], atol=1e-12)


@pytest.mark.parametrize("class_id", range(NUM_CLASSES))
def test_deformed_shapes_stay_watertight_with_true_labels(class_id):
    rng = np.random.default_rng(class_id)
    shape = ProceduralSource().draw(class_id, rng)
    warped = deform_shape(shape, np.random.default_rng(100 + class_id), RandomizeConfig(taper=0.4, lean=0.15))
    mesh = warped.mesh
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0
    np.testing.assert_allclose(mesh.bounds, [[-0.5] * 3, [0.5] * 3], atol=1e-9)
    queries, inside = warped.samples.points, warped.samples.occupancies
    assert np.abs(queries).max() <= 0.55 and len(queries) > 0.9 * len(shape.samples.points)
    assert (mesh.contains(queries) == inside).mean() >= 0.995
    assert np.abs(mesh.nearest.signed_distance(warped.samples.surface[:300])).max() < 2e-3
    assert np.abs(warped.samples.surface - shape.samples.surface).max() > 0.02  # the shape moved


def test_stretch_changes_proportions_within_its_bound():
    shape = ProceduralSource().draw(0, np.random.default_rng(1))
    config = RandomizeConfig(taper=0.0, lean=0.0, stretch=0.25)
    ratios = np.array([deform_shape(shape, np.random.default_rng(s), config).size / shape.size for s in range(40)])
    assert ratios.min() >= 1 / 1.25 - 1e-9 and ratios.max() <= 1.25 + 1e-9
    assert ratios.std(axis=0).min() > 0.05  # every axis varies, independently
    assert abs(np.corrcoef(ratios[:, 0], ratios[:, 2])[0, 1]) < 0.5


def test_cameras_are_drawn_within_their_ranges():
    config = RandomizeConfig()
    base = ScannerConfig()
    cams = [draw_scanner(base, np.random.default_rng(s), config) for s in range(50)]
    scales = np.array([c.noise[0] / base.noise[0] for c in cams])
    assert config.noise_scale[0] <= scales.min() and scales.max() <= config.noise_scale[1]
    assert scales.max() / scales.min() > 2
    assert all(config.views[0] <= c.views <= config.views[1] for c in cams)
    assert all(config.max_range[0] <= c.max_range <= config.max_range[1] for c in cams)
    assert len({c.views for c in cams}) > 10 and all(c.fov == base.fov for c in cams)


def test_rooms_are_drawn_within_their_ranges_and_scatter_kept():
    config = RandomizeConfig()
    rooms = [draw_room(RoomConfig(), np.random.default_rng(s), config) for s in range(50)]
    loose = np.array([r.loose for r in rooms])
    crowd = np.array([r.area_per_object for r in rooms])
    assert config.loose[0] <= loose.min() and loose.max() <= config.loose[1] and np.ptp(loose) > 0.3
    assert config.area_per_object[0] <= crowd.min() and crowd.max() <= config.area_per_object[1]
    assert draw_room(LAYOUTS["scatter"], np.random.default_rng(0), config) == LAYOUTS["scatter"]
    with pytest.raises(ValueError, match="loose is a chance"):
        RoomConfig(loose=1.5)


def test_loose_objects_leave_the_walls():
    """With every object loose, fewer floor objects stand with their back to a wall than by the rule."""
    def wall_backed(loose: float) -> float:
        near = total = 0
        for seed in range(6):
            layout = generate_layout(BoxSource(), np.random.default_rng(seed), RoomConfig(loose=loose))
            lo, hi = layout.room.bounds
            for o in layout.labelled:
                if o.support < 0:
                    total += 1
                    gap = min(*(o.box[:2] - lo), *(hi - o.box[:2])) - min(o.box[3:5]) / 2
                    near += gap < 0.1
        return near / total
    assert wall_backed(1.0) < wall_backed(0.0) - 0.2


def test_randomized_synth_same_bytes_and_recorded(tmp_path):
    config = replace(SMALL, randomize=RandomizeConfig())
    generate_dataset(tmp_path / "a", config, workers=1, source=BoxSource)
    generate_dataset(tmp_path / "b", config, workers=2, source=BoxSource)
    generate_dataset(tmp_path / "plain", SMALL, workers=1, source=BoxSource)
    assert _files(tmp_path / "a") == _files(tmp_path / "b")
    assert read_meta(tmp_path / "a")["params"]["randomize"]["taper"] == RandomizeConfig().taper
    assert "randomize" not in read_meta(tmp_path / "plain")["params"]
    layout = (tmp_path / "a" / "layouts" / "synth_00000.json").read_text()
    assert '"room_rule"' in layout and '"scanner"' in layout and '"scanner"' not in (tmp_path / "plain" / "layouts" / "synth_00000.json").read_text()
    assert _files(tmp_path / "a")["scenes/synth_00000.npz"] != _files(tmp_path / "plain")["scenes/synth_00000.npz"]


def test_cli_randomize(tmp_path):
    assert main(["synth", "--out", str(tmp_path / "r"), "--scenes", "1", "--points", "2000", "--randomize"]) in (None, 0)
    assert "randomize" in read_meta(tmp_path / "r")["params"]


def test_later_fields_draw_nothing_at_their_defaults():
    """room_scale and tripod_share came after the first randomized datasets: left at their defaults,
    they take no draw from the room's stream, so those datasets keep their bytes."""
    config = RandomizeConfig()
    rng, twin = np.random.default_rng(3), np.random.default_rng(3)
    room = draw_room(RoomConfig(), rng, config)
    assert draw_sensor("walk", rng, config) == "walk" and room.side == RoomConfig().side
    twin.uniform(size=2)  # loose and crowding
    assert rng.random() == twin.random()


def test_room_size_and_sensor_drawn_when_asked():
    config = RandomizeConfig(room_scale=(0.5, 0.8), tripod_share=0.5)
    base = RoomConfig()
    rooms = [draw_room(base, np.random.default_rng(s), config) for s in range(40)]
    scales = np.array([r.side[1] / base.side[1] for r in rooms])
    assert 0.5 <= scales.min() and scales.max() <= 0.8 and np.ptp(scales) > 0.15
    assert all(np.isclose(r.side[0] / base.side[0], r.side[1] / base.side[1]) for r in rooms)
    sensors = [draw_sensor("walk", np.random.default_rng(s), config) for s in range(200)]
    assert 70 < sensors.count("tripod") < 130 and set(sensors) == {"walk", "tripod"}
    # Only the walk gives way: a dataset of another sensor keeps it in every room.
    assert {draw_sensor("fused", np.random.default_rng(s), RandomizeConfig(tripod_share=1.0)) for s in range(9)} == {"fused"}


@pytest.mark.parametrize("text, match", [
    ("tripod_share: 1.5\n", "tripod_share is a chance"),
    ("room_scale: [0.9, 0.5]\n", "room_scale must be a range"),
    ("tilt: 0.3\n", "unknown config key 'tilt'"),
    ("loose: 0.3\n", "expected a list"),
    ("views: [60, 16]\n", "views must be a range [low, high] with low <= high"),
    ("noise_scale: [0.0, 2.0]\n", "both > 0.0"),
    ("loose: [0.0, 1.5]\n", "loose must lie in [0, 1]"),
    ("taper: 2.5\n", "taper in [0, 2)"),
])
def test_a_bad_randomize_file_is_one_line_and_exit_2(tmp_path, capsys, text, match):
    (tmp_path / "r.yaml").write_text(text)
    assert main(["synth", "--out", str(tmp_path / "out"), "--scenes", "1", "--randomize", str(tmp_path / "r.yaml")]) == 2
    err = capsys.readouterr().err.strip()
    assert match in err and len(err.splitlines()) == 1 and str(tmp_path / "r.yaml") in err
    assert not (tmp_path / "out").exists()


def test_a_randomize_file_sets_the_draws_and_records_them(tmp_path):
    """Shapes left unwarped, every room by the tripod: meta.json records the fields and the
    tripod's settings, each room its sensor and size."""
    (tmp_path / "r.yaml").write_text("stretch: 0.0\ntaper: 0.0\nlean: 0.0\nroom_scale: [0.8, 0.9]\ntripod_share: 1.0\n")
    assert not RandomizeConfig(stretch=0.0, taper=0.0, lean=0.0).warps_shapes and RandomizeConfig().warps_shapes
    assert main(["synth", "--out", str(tmp_path / "r"), "--scenes", "1", "--points", "2000",
                 "--randomize", str(tmp_path / "r.yaml")]) in (None, 0)
    params = read_meta(tmp_path / "r")["params"]
    assert params["randomize"]["tripod_share"] == 1.0 and params["randomize"]["room_scale"] == [0.8, 0.9]
    assert "tripod" in params
    layout = json.loads((tmp_path / "r" / "layouts" / "synth_00000.json").read_text())
    assert layout["sensor"] == "tripod" and "scanner" not in layout
    assert 0.8 * RoomConfig().side[1] <= layout["room_rule"]["side"][1] <= 0.9 * RoomConfig().side[1]


# meta.json and the room records of SMALL randomized with the defaults, as written before the
# randomize file and its later fields (commit a271f55): those datasets keep their bytes.
RANDOMIZED_SHA256 = "4a45fcd481115b75412fde45b81edd498d65708e74eb6c1d7de0341e79a6faee"


def test_default_randomized_datasets_keep_their_bytes(tmp_path):
    import hashlib

    generate_dataset(tmp_path / "r", replace(SMALL, randomize=RandomizeConfig()), workers=1, source=BoxSource)
    digest = hashlib.sha256()
    for path in sorted([tmp_path / "r" / "meta.json", *(tmp_path / "r" / "layouts").glob("*.json")]):
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    assert digest.hexdigest() == RANDOMIZED_SHA256
