"""Result writers of rfdnet/viz: the offline HTML viewer (also in headless Chromium), detections.json
with its per-object meshes, and scene.glb."""

import json
import os
import re
import shutil
import subprocess
from html.parser import HTMLParser

import numpy as np
import pytest
import trimesh

from rfdnet.classes import CLASS_COLORS
from rfdnet.viz.export import MAX_GLB_POINTS, write_detections_json, write_scene_glb
from rfdnet.viz.viewer import MAX_VIEWER_POINTS, PLOTLY_BUNDLE, plotly_bundle, viewer_figure, write_viewer

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


def _objects():
    """Three objects with meshes (two chairs, a table) and one chair without; scene frame."""
    objects = []
    for k, (cls, center, size, heading, with_mesh) in enumerate([
        (0, (1.0, 1.0, 0.38), (1.2, 0.7, 0.75), 0.3, True),
        (1, (2.5, 1.2, 0.45), (0.5, 0.5, 0.9), -2.0, True),
        (1, (3.5, 2.0, 0.45), (0.5, 0.5, 0.9), 4.0, False),
        (1, (2.0, 3.0, 0.45), (0.5, 0.5, 0.9), 1.0, True),
    ]):
        box = np.array([*center, *size, heading])
        mesh = None
        if with_mesh:
            mesh = trimesh.creation.box(extents=size)
            mesh.apply_transform(trimesh.transformations.rotation_matrix(heading, [0, 0, 1]))
            mesh.apply_translation(center)
        objects.append({"class_id": cls, "score": 0.9 - 0.1 * k, "box": box, "mesh": mesh})
    return objects


def _scan(n):
    rng = np.random.default_rng(0)
    return np.c_[rng.uniform(0, 5, n), rng.uniform(0, 4, n), rng.uniform(0, 2.5, n)].astype(np.float32)


def _plotted_traces(page: str) -> list[dict]:
    """The trace list passed to Plotly.newPlot in the page."""
    call = re.search(r"Plotly\.newPlot\(\s*\"[^\"]+\",\s*", page)
    data, _ = json.JSONDecoder().raw_decode(page, call.end())
    return data


# --- viewer ---------------------------------------------------------------------------------------------

def test_viewer_is_offline_and_has_one_mesh_trace_per_mesh(tmp_path):
    path = tmp_path / "viewer.html"
    write_viewer(path, _scan(80_000), _objects(), title="room <1>")
    page = path.read_text()
    assert plotly_bundle() in page, "the vendored plotly.js bundle is embedded"
    assert page.count("plotly.js (gl3d - minified) v") == 1, "and no other plotly.js"
    assert "cdn.plot.ly/plotly" not in page and "cdn.jsdelivr" not in page
    assert not re.search(r"<script[^>]+src=", page), "no external scripts"
    assert not re.search(r"<link[^>]+href=[\"']https?:", page)
    assert "<title>room &lt;1&gt;</title>" in page
    data = _plotted_traces(page)
    assert [t["name"] for t in data if t["type"] == "mesh3d"] == ["mesh: table", "mesh: chair", "mesh: chair"]
    assert 'id="rfdnet-status"' in page


def test_vendored_plotly_bundle_matches_the_installed_plotly_and_keeps_its_licence():
    from plotly.offline import get_plotlyjs_version

    header = plotly_bundle()[:200]
    assert f"plotly.js (gl3d - minified) v{get_plotlyjs_version()}" in header
    folder = os.path.join(os.path.dirname(__import__("rfdnet").__file__), "resources", "plotly")
    assert sorted(os.listdir(folder)) == ["LICENSE", "README.md", PLOTLY_BUNDLE]
    assert open(os.path.join(folder, "LICENSE")).read().startswith("MIT License")
    assert "mesh3d" in open(os.path.join(folder, "README.md")).read()


def test_viewer_page_is_compact(tmp_path):
    """A 300K-point scan and four meshes of 20K faces: the page is the bundle and 2.5 MB more, the
    arrays' bytes in base64 (4 x 10,242 x 3 x 4 vertex bytes, 4 x 20,480 x 3 x 2 index bytes,
    40,000 x 13 point bytes: 1.5 MB, 2.0 MB encoded) and a little page."""
    sphere = trimesh.creation.icosphere(subdivisions=5)  # 20,480 faces, 10,242 vertices
    objects = [{"class_id": 1, "score": 0.9, "box": np.array([k, 0, 0.5, 1, 1, 1, 0.0]),
                "mesh": sphere.copy().apply_translation([k, 0, 0.5])} for k in range(4)]
    path = tmp_path / "viewer.html"
    write_viewer(path, _scan(300_000), objects)
    extra = path.stat().st_size - len(plotly_bundle().encode())
    assert extra < 2_500_000, extra
    mesh = next(t for t in _plotted_traces(path.read_text()) if t["type"] == "mesh3d")
    assert mesh["i"]["dtype"] == "u2" and mesh["x"]["dtype"] == "f4"


def test_viewer_figure_traces_and_layer_buttons():
    objects = _objects()
    fig, summary = viewer_figure(_scan(80_000), objects)
    names = [t.name for t in fig.data]
    assert names[0] == "points" and len(fig.data[0].x) == MAX_VIEWER_POINTS
    assert [n for n in names if n.startswith("mesh:")] == ["mesh: table", "mesh: chair", "mesh: chair"]
    assert [n for n in names if n.startswith("boxes:")] == ["boxes: table", "boxes: chair"]
    # one legend entry per class toggles all its meshes
    chairs = [t for t in fig.data if t.name == "mesh: chair"]
    assert [t.showlegend for t in chairs] == [True, False] and len({t.legendgroup for t in chairs}) == 1
    # the chair box trace draws 3 boxes x 12 edges, each edge 2 corners and a gap
    chair_boxes = next(t for t in fig.data if t.name == "boxes: chair")
    assert len(chair_boxes.x) == 3 * 12 * 3
    np.testing.assert_allclose(
        np.nanmax(np.asarray(chair_boxes.z, dtype=float)), 0.45 + 0.45, atol=1e-9)
    buttons = {b.label: b.args[0]["visible"] for b in fig.layout.updatemenus[0].buttons}
    kinds = ["points"] + ["mesh"] * 3 + ["boxes"] * 2
    assert buttons["points only"] == [k == "points" for k in kinds]
    assert buttons["objects only"] == [k != "points" for k in kinds]
    assert all(buttons["everything"])
    assert summary.startswith("4 objects, 3 meshes")


def test_viewer_colours_meshes_by_class():
    fig, _ = viewer_figure(_scan(500), _objects())
    table = next(t for t in fig.data if t.name == "mesh: table")
    r, g, b = np.round(CLASS_COLORS[0] * 255).astype(int)
    assert table.color == f"rgb({r},{g},{b})"


class _Status(HTMLParser):
    def __init__(self):
        super().__init__()
        self.attrs = None

    def handle_starttag(self, tag, attrs):
        if dict(attrs).get("id") == "rfdnet-status":
            self.attrs = dict(attrs)


def _chromium_status(html_path, tmp_path) -> dict:
    """Open `html_path` in headless Chromium and return the attributes of #rfdnet-status after load."""
    command = [
        CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader", "--disable-quic",
        "--no-first-run", "--disable-background-networking", "--disable-component-update", "--disable-sync",
        f"--user-data-dir={tmp_path / 'chromium-profile'}", "--enable-logging=stderr", "--v=0",
        "--virtual-time-budget=5000", "--dump-dom", html_path.as_uri(),
    ]
    result = subprocess.run(command, capture_output=True, text=True, timeout=50)
    assert result.returncode == 0, result.stderr[-2000:]
    parser = _Status()
    parser.feed(result.stdout)
    assert parser.attrs is not None, "no #rfdnet-status in the dumped DOM"
    return parser.attrs


@pytest.mark.skipif(CHROMIUM is None, reason="no chromium binary (Debian: apt-get install -y chromium)")
def test_viewer_renders_in_headless_chromium(tmp_path):
    path = tmp_path / "viewer.html"
    write_viewer(path, _scan(20_000), _objects(), title="chromium check")
    status = _chromium_status(path, tmp_path)
    assert status["data-state"] == "ready", status.get("data-errors")
    assert "data-errors" not in status
    assert status["data-webgl"] == "yes"
    assert status["data-mesh-traces"] == "3"
    assert status["data-rendered-meshes"] == "3"


@pytest.mark.skipif(CHROMIUM is None, reason="no chromium binary (Debian: apt-get install -y chromium)")
def test_viewer_status_reports_script_errors(tmp_path):
    path = tmp_path / "viewer.html"
    write_viewer(path, _scan(500), _objects()[:1])
    path.write_text(path.read_text().replace("</body>", "<script>undefinedFunction42();</script></body>"))
    status = _chromium_status(path, tmp_path)
    assert status["data-state"] == "error"
    assert "undefinedFunction42" in status["data-errors"]


# --- detections.json and meshes -------------------------------------------------------------------------

def test_detections_json_layout_and_meshes(tmp_path):
    objects = _objects()
    doc = write_detections_json(tmp_path / "detections.json", "scan.ply", objects)
    on_disk = json.loads((tmp_path / "detections.json").read_text())
    umask = os.umask(0o022)
    os.umask(umask)
    assert (tmp_path / "detections.json").stat().st_mode & 0o777 == 0o666 & ~umask, "not mkstemp's 0600"
    assert on_disk == doc
    assert doc["version"] == 1 and doc["input"] == "scan.ply"
    assert [o["class"] for o in doc["objects"]] == ["table", "chair", "chair", "chair"]
    assert [o["mesh"] for o in doc["objects"]] == [
        "meshes/00_table.ply", "meshes/01_chair.ply", None, "meshes/03_chair.ply"]
    first = doc["objects"][0]
    assert first["class_id"] == 0 and first["score"] == pytest.approx(0.9)
    assert first["box"] == {"center": [1.0, 1.0, 0.38], "size": [1.2, 0.7, 0.75], "heading": 0.3}
    assert doc["objects"][2]["box"]["heading"] == pytest.approx(4.0 - 2 * np.pi, abs=1e-4), "wrapped to [-pi, pi)"
    assert sorted(p.name for p in (tmp_path / "meshes").iterdir()) == ["00_table.ply", "01_chair.ply", "03_chair.ply"]

    back = trimesh.load(tmp_path / "meshes" / "01_chair.ply", process=False)
    np.testing.assert_allclose(back.vertices, objects[1]["mesh"].vertices, atol=1e-6)
    np.testing.assert_array_equal(back.faces, objects[1]["mesh"].faces)
    np.testing.assert_array_equal(back.visual.vertex_colors[0, :3], np.round(CLASS_COLORS[1] * 255))


def test_detections_accept_attributes_and_vertex_face_pairs(tmp_path):
    class Detection:
        def __init__(self, class_id, score, box, mesh):
            self.class_id, self.score, self.box, self.mesh = class_id, score, box, mesh

    box_mesh = trimesh.creation.box()
    objects = [Detection(6, np.float32(0.5), np.zeros(7, np.float32), (box_mesh.vertices, box_mesh.faces)),
               Detection(7, 0.25, np.ones(7), trimesh.Trimesh())]  # an empty mesh is no mesh
    doc = write_detections_json(tmp_path / "out" / "detections.json", "x.npy", objects)
    assert [o["mesh"] for o in doc["objects"]] == ["meshes/00_display.ply", None]
    assert doc["objects"][0]["score"] == 0.5
    with pytest.raises(ValueError, match="class_id 8"):
        write_detections_json(tmp_path / "bad.json", "x", [Detection(8, 0.1, np.zeros(7), None)])


# --- scene.glb ------------------------------------------------------------------------------------------

def test_scene_glb_points_and_class_coloured_meshes(tmp_path):
    objects = _objects()
    scan = _scan(MAX_GLB_POINTS + 5_000)
    write_scene_glb(tmp_path / "scene.glb", scan, [o["mesh"] for o in objects], [o["class_id"] for o in objects])
    scene = trimesh.load(tmp_path / "scene.glb")
    assert sorted(scene.geometry) == ["mesh:00_table", "mesh:01_chair", "mesh:03_chair", "points"]
    assert len(scene.geometry["points"].vertices) == MAX_GLB_POINTS
    colors = scene.geometry["mesh:00_table"].visual.vertex_colors
    np.testing.assert_array_equal(colors[0, :3], np.round(CLASS_COLORS[0] * 255))
    # glTF is Y up: the node turns the Z-up scene so that scene +Z becomes glTF +Y
    transform, _ = scene.graph["mesh:01_chair"]
    placed = trimesh.transform_points(scene.geometry["mesh:01_chair"].vertices, transform)
    mesh = objects[1]["mesh"]
    np.testing.assert_allclose(placed, np.c_[mesh.vertices[:, 0], mesh.vertices[:, 2], -mesh.vertices[:, 1]],
                               atol=1e-5)
