from rfdnet.cli import main
from tests.conftest import write_rooms


def test_show_renders_a_scene_and_keeps_an_existing_png_without_force(tmp_path, capsys):
    write_rooms(tmp_path / "data", ["room"], ["test"])
    scene, out = tmp_path / "data" / "scenes" / "room.npz", tmp_path / "room.png"
    assert main(["show", str(scene), "--out", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    out.write_bytes(b"mine")
    assert main(["show", str(scene), "--out", str(out)]) == 2
    assert out.read_bytes() == b"mine"
    assert "--force" in capsys.readouterr().err
    assert main(["show", str(scene), "--out", str(out), "--force"]) == 0
    assert out.read_bytes()[:4] == b"\x89PNG"
