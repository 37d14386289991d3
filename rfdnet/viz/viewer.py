"""A self-contained, offline HTML viewer of a reconstructed scene (plotly, its JS embedded).

The page embeds plotly.js's gl3d bundle (rfdnet/resources/plotly/: npm plotly.js-gl3d-dist-min,
MIT, LICENSE beside it), which has the mesh3d and scatter3d traces the viewer draws: 1.7 MB
where the full bundle is 4.6 MB. Its version is the plotly.js of the installed plotly
(tests/viz check it). Arrays go into the page as plotly's base64 typed arrays: float32 vertices
and points, face indices in 16 bits where a mesh has fewer than 65,536 vertices, point shades in 8.

One file that opens without a network: the scan as grey points shaded by height, each object's mesh
and box wireframe in its class colour. The legend toggles points, and meshes and boxes per class;
buttons switch whole layers. A status line at the top says what was drawn, or the script error that
stopped it (tests read it from headless Chromium).
"""

from __future__ import annotations

import functools
import html
import os
from collections.abc import Sequence
from importlib import resources
from typing import Any

import numpy as np
import plotly.graph_objects as go
import trimesh

from rfdnet.classes import CLASS_COLORS
from rfdnet.fileio import write_text
from rfdnet.geometry.boxes import BOX_EDGES, box_corners
from rfdnet.detections import DetectedObject
from rfdnet.viz.export import thin

MAX_VIEWER_POINTS = 40_000  # WebGL scatter stays smooth in a browser; the points take under 1 MB
VIEWER_POINT_CELL = 0.02  # metres: the scan thinned to a point per 2 cm cell first, so dense parts do not crowd
PLOTLY_BUNDLE = "plotly-gl3d.min.js"
_POINT_SCALE = [[0.0, "#6b6b6b"], [1.0, "#d4d4d4"]]  # dark floor, light top: meshes stand out


def _rgb(class_id: int) -> str:
    r, g, b = np.round(CLASS_COLORS[class_id] * 255).astype(int)
    return f"rgb({r},{g},{b})"


def _label(k: int, obj: DetectedObject) -> str:
    size = " x ".join(f"{v:.2f}" for v in obj.box[3:6])
    return f"#{k:02d} {obj.class_name} {obj.score:.2f}<br>{size} m"


@functools.cache
def plotly_bundle() -> str:
    """The vendored plotly.js gl3d bundle's source (rfdnet/resources/plotly/)."""
    return (resources.files("rfdnet") / "resources" / "plotly" / PLOTLY_BUNDLE).read_text(encoding="utf-8")


def _points_trace(points: np.ndarray) -> go.Scatter3d:
    z = points[:, 2]
    shade = np.round(255 * (z - z.min()) / max(float(np.ptp(z)), 1e-6)).astype(np.uint8) if len(z) else z
    return go.Scatter3d(
        x=points[:, 0], y=points[:, 1], z=z, mode="markers", name="points", legendgroup="points",
        marker={"size": 1.2, "color": shade, "cmin": 0, "cmax": 255, "colorscale": _POINT_SCALE, "showscale": False},
        opacity=0.35, hoverinfo="skip", legendrank=1,
    )


def _mesh_trace(k: int, obj: DetectedObject, first_of_class: bool) -> go.Mesh3d:
    v = obj.mesh.vertices.astype(np.float32)
    f = obj.mesh.faces.astype(np.uint16 if len(v) <= np.iinfo(np.uint16).max else np.int32)
    return go.Mesh3d(
        x=v[:, 0], y=v[:, 1], z=v[:, 2], i=f[:, 0], j=f[:, 1], k=f[:, 2],
        name=f"mesh: {obj.class_name}", legendgroup=f"mesh: {obj.class_name}", showlegend=first_of_class,
        color=_rgb(obj.class_id), flatshading=False, hovertext=_label(k, obj), hoverinfo="text",
        legendrank=100 + obj.class_id, meta=[k],
        lighting={"ambient": 0.45, "diffuse": 0.8, "specular": 0.1, "roughness": 0.8},
        lightposition={"x": 1000, "y": 500, "z": 3000},
    )


def _hypotheses_trace(k: int, obj: DetectedObject, first: bool) -> go.Mesh3d:
    """An object's shape hypotheses (DetectedObject.hypotheses) as one translucent mesh trace."""
    merged = trimesh.util.concatenate(obj.hypotheses)
    v = merged.vertices.astype(np.float32)
    f = merged.faces.astype(np.int32)
    return go.Mesh3d(
        x=v[:, 0], y=v[:, 1], z=v[:, 2], i=f[:, 0], j=f[:, 1], k=f[:, 2],
        name="shape hypotheses", legendgroup="shape hypotheses", showlegend=first, color=_rgb(obj.class_id),
        opacity=0.15, hovertext=f"{_label(k, obj)}<br>shape uncertainty {obj.shape_uncertainty:.2f} "
                                f"({len(obj.hypotheses)} samples)", hoverinfo="text", legendrank=300, meta=[k],
    )


def _box_trace(class_id: int, numbered: list[tuple[int, DetectedObject]], show_legend: bool = True) -> go.Scatter3d:
    """The boxes of objects of one class as one line trace, segments split by NaN gaps; meta: their
    indices."""
    corners = box_corners(np.stack([obj.box for _, obj in numbered]))  # (K, 8, 3)
    segments = corners[:, BOX_EDGES]  # (K, 12, 2, 3)
    gaps = np.full(segments.shape[:2] + (1, 3), np.nan)
    xyz = np.concatenate([segments, gaps], axis=2).reshape(-1, 3).astype(np.float32)
    text = np.repeat([_label(k, obj) for k, obj in numbered], 12 * 3)
    name = f"boxes: {numbered[0][1].class_name}"
    return go.Scatter3d(
        x=xyz[:, 0], y=xyz[:, 1], z=xyz[:, 2], mode="lines", name=name, legendgroup=name, showlegend=show_legend,
        line={"color": _rgb(class_id), "width": 4}, hovertext=text, hoverinfo="text", legendrank=200 + class_id,
        meta=[k for k, _ in numbered],
    )


def _layer_buttons(kinds: list[str]) -> list[dict]:
    """Buttons that show whole layers; kinds[i] is trace i's layer: points, mesh, hypotheses or boxes."""
    shown = {
        "everything": {"points", "mesh", "hypotheses", "boxes"},
        "meshes": {"points", "mesh"},
        "boxes": {"points", "boxes"},
        "objects only": {"mesh", "hypotheses", "boxes"},
        "points only": {"points"},
    }
    return [
        {"label": label, "method": "restyle", "args": [{"visible": [kind in layers for kind in kinds]}]}
        for label, layers in shown.items()
    ]


# Runs before plotly.js, so that errors in it are caught too; fills #rfdnet-status.
_STATUS_HEAD = """<script>
window.rfdnetErrors = [];
function rfdnetShowErrors() {
  var st = document.getElementById('rfdnet-status');
  if (!st || !window.rfdnetErrors.length) return;
  st.dataset.state = 'error';
  st.dataset.errors = window.rfdnetErrors.join(' | ');
  st.textContent = 'viewer error: ' + st.dataset.errors;
}
window.addEventListener('error', function (e) { window.rfdnetErrors.push(String(e.message)); rfdnetShowErrors(); });
window.addEventListener('unhandledrejection', function (e) {
  window.rfdnetErrors.push(String(e.reason)); rfdnetShowErrors();
});
document.addEventListener('DOMContentLoaded', rfdnetShowErrors);
</script>"""

# Runs once Plotly.newPlot has resolved. `{plot_id}` is filled in by plotly. The rendered count
# reads plotly's WebGL scene: one GL mesh object per drawn mesh3d trace.
_STATUS_AFTER_PLOT = """
var gd = document.getElementById('{plot_id}');
var st = document.getElementById('rfdnet-status');
var scene = gd._fullLayout.scene && gd._fullLayout.scene._scene;
var drawn = 0;
if (scene && scene.traces) {
  for (var uid in scene.traces) {
    var t = scene.traces[uid];
    if (t.data && t.data.type === 'mesh3d' && t.mesh) drawn += 1;
  }
}
st.dataset.meshTraces = gd.data.filter(function (t) { return t.type === 'mesh3d'; }).length;
st.dataset.renderedMeshes = drawn;
st.dataset.webgl = scene && scene.glplot ? 'yes' : 'no';
if (!window.rfdnetErrors.length) {
  st.dataset.state = 'ready';
  st.textContent = st.dataset.summary
    + (st.dataset.webgl === 'yes' ? '' : ' (no WebGL in this browser: nothing is drawn)');
}
rfdnetShowErrors();
"""

_PAGE = """<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<title>{title}</title>
<style>
  body {{ margin: 0; font-family: system-ui, sans-serif; background: #fff; }}
  header {{ display: flex; gap: 1.5em; align-items: baseline; padding: 6px 12px; border-bottom: 1px solid #ddd; }}
  h1 {{ font-size: 16px; margin: 0; }}
  #rfdnet-status {{ font-size: 13px; color: #555; }}
  #rfdnet-status[data-state="error"] {{ color: #b00; }}
</style>
{status_head}
</head>
<body>
<header>
<h1>{title}</h1>
<span id="rfdnet-status" data-state="loading" data-summary="{summary}">loading...</span>
</header>
<script type="text/javascript">{plotly_js}</script>
{plot}
</body>
</html>
"""


def viewer_figure(points: np.ndarray, objects: Sequence[Any], boxes_per_object: bool = False
                  ) -> tuple[go.Figure, str]:
    """The plotly figure of write_viewer and its one-line summary. points: (N, 3) scene frame.

    Each mesh, hypotheses and box trace has `meta`, the indices of its objects in `objects`; objects
    with shape hypotheses get one translucent trace of them ("shape hypotheses"). boxes_per_object:
    a box trace per object (the web page hides objects one by one), else one per class.
    """
    points = np.asarray(points, dtype=np.float32)[:, :3]
    shown = thin(points, VIEWER_POINT_CELL, MAX_VIEWER_POINTS)
    placed = [DetectedObject.coerce(o) for o in objects]
    traces, kinds = [_points_trace(shown)], ["points"]
    seen = set()
    for k, obj in enumerate(placed):
        if obj.mesh is not None:
            traces.append(_mesh_trace(k, obj, obj.class_id not in seen))
            kinds.append("mesh")
            seen.add(obj.class_id)
    for k, obj in enumerate(placed):
        if obj.hypotheses:
            traces.append(_hypotheses_trace(k, obj, "hypotheses" not in kinds))
            kinds.append("hypotheses")
    for class_id in sorted({obj.class_id for obj in placed}):
        numbered = [(k, o) for k, o in enumerate(placed) if o.class_id == class_id]
        groups = [[item] for item in numbered] if boxes_per_object else [numbered]
        for first, group in enumerate(groups):
            traces.append(_box_trace(class_id, group, show_legend=first == 0))
            kinds.append("boxes")

    fig = go.Figure(traces)
    fig.update_layout(
        margin={"l": 0, "r": 0, "t": 0, "b": 0},
        legend={"groupclick": "togglegroup", "itemsizing": "constant", "y": 0.93, "yanchor": "top",
                "title": {"text": "click to show / hide"}},
        scene={
            "aspectmode": "data",
            "xaxis": {"title": {"text": "x (m)"}}, "yaxis": {"title": {"text": "y (m)"}},
            "zaxis": {"title": {"text": "z (m)"}},
            "camera": {"eye": {"x": -1.2, "y": -1.5, "z": 1.1}, "up": {"x": 0, "y": 0, "z": 1}},
        },
        updatemenus=[{"type": "buttons", "direction": "right", "x": 0.0, "y": 1.0, "xanchor": "left",
                      "yanchor": "top", "buttons": _layer_buttons(kinds)}],
    )
    num_meshes = kinds.count("mesh")
    summary = (f"{len(placed)} objects, {num_meshes} meshes; {len(shown):,} of {len(points):,} points shown")
    if "hypotheses" in kinds:
        summary += f"; {sum(len(o.hypotheses) for o in placed)} shape hypotheses"
    return fig, summary


def write_viewer(path: str | os.PathLike, points: np.ndarray, objects: Sequence[Any], title: str = "rfdnet") -> None:
    """Write the viewer HTML of a scene: the scan, and the objects of a prediction.

    points: (N, 3) scene frame, a point per VIEWER_POINT_CELL cell, at most MAX_VIEWER_POINTS;
    objects: as write_detections_json takes them. One mesh trace per object with a mesh, named "mesh: <class>".
    """
    fig, summary = viewer_figure(points, objects)
    plot = fig.to_html(
        # A fixed div id (plotly draws a random one): the same prediction writes the same page.
        full_html=False, include_plotlyjs=False, post_script=_STATUS_AFTER_PLOT, div_id="rfdnet-viewer",
        default_width="100%", default_height="calc(100vh - 40px)",
        config={"displaylogo": False, "responsive": True},
    )
    page = _PAGE.format(title=html.escape(title), status_head=_STATUS_HEAD, summary=html.escape(summary),
                        plotly_js=plotly_bundle(), plot=plot)
    write_text(path, page)
