import pytest

from rfdnet.cli import main
from rfdnet.data.scene import load_scene
from rfdnet.demo import run_demo
from rfdnet.errors import InputError


def test_demo_writes_a_scanned_room_and_refuses_to_overwrite(tmp_path, capsys):
    out = tmp_path / "demo"
    run_demo(out, seed=3, num_points=6000)
    scene = load_scene(out / "scene.npz")
    assert len(scene.points) == 6000 and scene.num_objects >= 3
    assert (out / "render.png").stat().st_size > 10_000
    assert "objects" in capsys.readouterr().out
    with pytest.raises(InputError, match="--force"):
        run_demo(out, seed=3, num_points=6000)
    assert main(["demo", "--out", str(out)]) == 2
    assert "--force" in capsys.readouterr().err
