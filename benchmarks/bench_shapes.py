"""CAD shape library report: docs/results/shapes.md and docs/images/cad_gallery.png.

Reads a library written by `rfdnet shapes import` (index.json, errors.json, import_log.jsonl) and
the Sweet Home 3D catalogues it came from, and measures the watertight step on broken meshes whose
true solid is known, against the plain voxelise-fill-remesh alternative.

    .venv/bin/python benchmarks/bench_shapes.py --lib data/cad_lib \
        --catalogs /usr/share/sweethome3d/furniture/BlendSwap-CC-0.sh3f /usr/share/sweethome3d/furniture/BlendSwap-CC-BY.sh3f
"""

from __future__ import annotations

import io
import json
import time
import zipfile
from collections import Counter, defaultdict
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import trimesh  # noqa: E402
from matplotlib.collections import PolyCollection  # noqa: E402
from scipy import ndimage  # noqa: E402
from skimage.measure import marching_cubes  # noqa: E402

from rfdnet.classes import CLASS_COLORS, CLASS_NAMES  # noqa: E402
from rfdnet.data.scene import load_shape_mesh  # noqa: E402
from rfdnet.data.shape_sampling import sample_shape  # noqa: E402
from rfdnet.data.shapes.library import ERRORS_FILE, LOG_FILE, read_index  # noqa: E402
from rfdnet.data.shapes.sweethome3d import piece_class, read_catalog  # noqa: E402
from rfdnet.data.shapes.watertight import make_watertight, simplify  # noqa: E402
from rfdnet.errors import ArgumentParser, InputError, run_script  # noqa: E402
from rfdnet.fileio import atomic_path, write_text  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
RESERVED = ("KatorLegaz.sh3f", "Reallusion.sh3f", "Scopia.sh3f")  # independent evaluation only
GALLERY_PER_CLASS = 6


def class_name(class_id: int) -> str:
    return CLASS_NAMES[class_id] if class_id >= 0 else "other"


# --- the watertight step against a binary voxel baseline, on broken meshes of known solids -------

def _known_solids() -> dict[str, trimesh.Trimesh]:
    def box(extents, center):
        b = trimesh.creation.box(extents)
        b.apply_translation(center)
        return b

    l_shape = trimesh.boolean.union([box((1, 1, 0.4), (0, 0, -0.3)), box((0.35, 1, 1), (-0.325, 0, 0))],
                                    engine="manifold")
    legs = [box((0.08, 0.08, 0.9), (x, y, -0.05)) for x in (-0.46, 0.46) for y in (-0.46, 0.46)]
    table = trimesh.boolean.union([box((1, 1, 0.1), (0, 0, 0.45)), *legs], engine="manifold")
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=0.5)
    return {"L-shape": l_shape, "table (top + 4 legs)": table, "sphere": sphere}


def _break(mesh: trimesh.Trimesh, rng: np.random.Generator) -> trimesh.Trimesh:
    """Holes of radius 0.012, 30% faces flipped, 20% doubled, every face with its own vertices."""
    fine = mesh.subdivide_to_size(0.05)
    centers = fine.triangles_center
    drop = np.zeros(len(fine.faces), dtype=bool)
    for c in centers[rng.choice(len(centers), 6, replace=False)]:
        drop |= np.linalg.norm(centers - c, axis=1) < 0.012
    faces = fine.faces[~drop]
    flip = rng.random(len(faces)) < 0.3
    faces[flip] = faces[flip][:, ::-1]
    faces = np.vstack([faces, faces[rng.random(len(faces)) < 0.2]])
    soup = fine.vertices[faces].reshape(-1, 3)
    return trimesh.Trimesh(soup, np.arange(len(soup)).reshape(-1, 3), process=False)


def voxel_fill_baseline(mesh: trimesh.Trimesh, resolution: int = 128, bound: float = 0.55) -> trimesh.Trimesh:
    """Voxelise the surface (dense samples), flood-fill the outside from the border through the
    surface voxels grown by one, grow the outside back up to the surface voxels, solid = not outside,
    marching cubes on the slightly smoothed solid, simplify: the plain CPU recipe."""
    h = 2 * bound / resolution
    points = mesh.sample(int(mesh.area / (0.3 * h) ** 2), seed=0)
    surface = np.zeros((resolution + 1,) * 3, dtype=bool)
    surface[tuple(np.round((points + bound) / h).astype(int).T)] = True
    shell = ndimage.binary_dilation(surface)  # closes about the same small holes as close_radius does
    components, _ = ndimage.label(~shell)
    border = np.unique(np.concatenate([components[[0, -1]].ravel(), components[:, [0, -1]].ravel(),
                                       components[:, :, [0, -1]].ravel()]))
    outside = np.isin(components, border[border > 0])
    outside = ndimage.binary_dilation(outside, mask=~surface)  # give the dilation back, up to the surface
    solid = np.pad(ndimage.gaussian_filter((~outside).astype(np.float32), 0.5), 1)
    verts, faces, _, _ = marching_cubes(solid, 0.5, spacing=(h, h, h))
    out = trimesh.Trimesh(verts - h - bound, faces, process=True)
    if out.volume < 0:
        out.invert()
    return simplify(out, 10_000, 0.25 * h)


def watertight_benchmark() -> list[dict]:
    rows = []
    for name, solid in _known_solids().items():
        broken = _break(solid, np.random.default_rng(0))
        queries = sample_shape(solid, np.random.default_rng(1))
        for method, fn in (("signed distance grid (ours)", make_watertight), ("voxelise-fill-remesh", voxel_fill_baseline)):
            start = time.perf_counter()
            out = fn(broken)
            seconds = time.perf_counter() - start
            inside = out.contains(queries.points)
            near = np.arange(len(queries.points)) >= len(queries.points) // 2
            rows.append({
                "shape": name, "method": method, "seconds": seconds, "watertight": bool(out.is_watertight),
                "agree": float((inside == queries.occupancies).mean()),
                "agree_near": float((inside == queries.occupancies)[near].mean()),
                "volume_error": float(out.volume / solid.volume - 1), "faces": len(out.faces),
            })
    return rows


# --- Sweet Home 3D axis check: the rotated OBJ's box against the catalogue's width/height/depth --

def axis_check(catalog: Path) -> tuple[int, int, list[str]]:
    """How many pieces' rotated models have the catalogue's proportions along x, y, z (within 5%)."""
    matched, total, off = 0, 0, []
    with zipfile.ZipFile(catalog) as archive:
        for piece in read_catalog(catalog):
            try:
                mesh = trimesh.load(io.BytesIO(archive.read(piece.model)), file_type="obj", force="mesh",
                                    skip_materials=True, process=False)
            except Exception:
                continue
            v = np.asarray(mesh.vertices) @ piece.rotation.T
            ext = v.max(0) - v.min(0)
            width, depth, height = piece.size_cm
            ref = np.array([width, height, depth])
            total += 1
            if np.allclose(ext / ext.max(), ref / ref.max(), atol=0.05):
                matched += 1
            else:
                off.append(piece.name)
    return matched, total, off


# --- gallery ---------------------------------------------------------------------------------------

def draw_mesh(ax, mesh: trimesh.Trimesh, color: np.ndarray, azimuth: float = -35.0, elevation: float = 20.0) -> None:
    """Orthographic shaded view (back faces culled, painter's order) of a canonical-frame mesh,
    camera toward (azimuth, elevation) in degrees from +x; a red arrow marks +x (forward)."""
    az, el = np.radians(azimuth), np.radians(elevation)
    to_camera = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    right = np.cross(-to_camera, [0, 0, 1])
    right /= np.linalg.norm(right)
    up = np.cross(right, -to_camera)
    tri, normals = mesh.triangles, mesh.face_normals
    front = normals @ to_camera > 0
    tri, normals = tri[front], normals[front]
    order = np.argsort(tri.mean(axis=1) @ to_camera)
    light = to_camera + 0.5 * up + 0.3 * right
    shade = 0.3 + 0.7 * np.clip(normals[order] @ (light / np.linalg.norm(light)), 0, 1)
    polys = np.stack([tri[order] @ right, tri[order] @ up], axis=-1)
    colors = np.clip(shade[:, None] * color, 0, 1)
    ax.add_collection(PolyCollection(polys, facecolors=colors, edgecolors=colors, linewidths=0.15))
    a0, a1 = np.array([0.55, 0.0, -0.5]), np.array([0.95, 0.0, -0.5])
    ax.annotate("", xy=(a1 @ right, a1 @ up), xytext=(a0 @ right, a0 @ up),
                arrowprops=dict(color="red", arrowstyle="-|>", linewidth=1.2))
    ax.set_xlim(-0.95, 0.95)
    ax.set_ylim(-0.85, 0.85)
    ax.set_aspect("equal")
    ax.axis("off")


def gallery(lib: Path, entries: list[dict], out: Path) -> None:
    by_class: dict[int, list[dict]] = defaultdict(list)
    for entry in sorted(entries, key=lambda e: e["id"]):
        by_class[int(entry["class_id"])].append(entry)
    rows = [c for c in [*range(len(CLASS_NAMES)), -1] if by_class.get(c)]
    rng = np.random.default_rng(0)
    fig, axes = plt.subplots(len(rows), GALLERY_PER_CLASS, figsize=(2.1 * GALLERY_PER_CLASS, 2.0 * len(rows)),
                             squeeze=False)
    for r, class_id in enumerate(rows):
        pool = by_class[class_id]
        pick = [pool[i] for i in sorted(rng.choice(len(pool), min(len(pool), GALLERY_PER_CLASS), replace=False))]
        color = CLASS_COLORS[class_id] if class_id >= 0 else np.array([0.6, 0.6, 0.6])
        for c in range(GALLERY_PER_CLASS):
            ax = axes[r, c]
            ax.axis("off")
            if c >= len(pick):
                continue
            draw_mesh(ax, load_shape_mesh(lib, pick[c]["id"]), 0.35 + 0.65 * color)
            ax.set_title(f"{pick[c]['name'][:22]}", fontsize=7)
        axes[r, 0].text(-1.0, 0.0, f"{class_name(class_id)}\n({len(pool)})", fontsize=9, ha="right", va="center",
                        transform=axes[r, 0].transData)
    fig.suptitle("Imported CAD shapes in the canonical frame (view from front-right, above; red arrow = +x forward)",
                 fontsize=9)
    fig.tight_layout(rect=(0.04, 0, 1, 0.97))
    with atomic_path(out) as tmp:
        fig.savefig(tmp, dpi=90)
    plt.close(fig)


# --- report ------------------------------------------------------------------------------------------

def report(lib: Path, catalogs: list[Path], md_path: Path, png_path: Path) -> str:
    entries = read_index(lib)
    errors = json.loads((lib / ERRORS_FILE).read_text())["errors"] if (lib / ERRORS_FILE).is_file() else []
    log = [json.loads(line) for line in (lib / LOG_FILE).read_text().splitlines()] if (lib / LOG_FILE).is_file() else []
    catalog_of = {e["id"]: e["origin"].split(":")[0] for e in entries + errors}
    names = sorted({catalog_of[e["id"]] for e in entries + errors})
    lines = ["# CAD shape library (Sweet Home 3D BlendSwap catalogues)", ""]
    lines += ["`python benchmarks/bench_shapes.py --lib data/cad_lib`, on the library of", "", "```",
              "rfdnet shapes import --source sweethome3d --catalog /usr/share/sweethome3d/furniture/BlendSwap-CC-0.sh3f \\",
              "    /usr/share/sweethome3d/furniture/BlendSwap-CC-BY.sh3f --out data/cad_lib --workers 2",
              "```", "", "(a second run of the same import retries failures and skips the rest; the files do not "
              "depend on the number of workers).", ""]

    lines += ["## Models per class per catalogue", "",
              "| class | " + " | ".join(names) + " | total |", "|---|" + "---|" * (len(names) + 1)]
    counts = Counter((class_name(e["class_id"]), catalog_of[e["id"]]) for e in entries)
    for name in [*CLASS_NAMES, "other"]:
        row = [counts[(name, n)] for n in names]
        lines.append(f"| {name} | " + " | ".join(map(str, row)) + f" | {sum(row)} |")
    lines.append("| **failed** | " + " | ".join(str(sum(catalog_of[e["id"]] == n for e in errors)) for n in names)
                 + f" | {len(errors)} |")
    lines += ["", "`other` are distractors (class -1) for rooms. The class comes from the catalogue's category, "
              "name and tags (`rfdnet/data/shapes/sweethome3d.py`); the licence and author of every model are in "
              "`index.json`.", ""]

    lines += ["## Failures", ""]
    if errors:
        lines += ["| model | catalogue entry | reason |", "|---|---|---|"]
        lines += [f"| {e['id']} | {e['name']} | {e['reason']} |" for e in errors]
    else:
        lines.append("None left.")
    imported = {e["id"] for e in entries}
    retried = sorted({r["id"] for r in log if r["status"] == "error" and r["id"] in imported})
    if retried:
        lines += ["", f"Failed in an earlier run and imported by a later one (resume retries failures; see "
                      f"`{LOG_FILE}`): {', '.join(retried)}."]
    lines.append("")

    last_ok = {r["id"]: r["seconds"] for r in log if r["status"] == "ok"}  # the attempt whose files are kept
    unlogged = [e["id"] for e in entries if e["id"] not in last_ok]
    if unlogged:
        raise InputError(f"{lib / LOG_FILE}: no successful attempt of {len(unlogged)} shapes ({unlogged[0]}, ...)")
    seconds = np.array([last_ok[e["id"]] for e in entries])
    faces = np.array([e["faces"] for e in entries])
    box = np.array([e["box_change"] for e in entries])
    inputs = np.array([e["input_faces"] for e in entries])
    wall = sum(r["seconds"] for r in log)
    lines += ["## Time and size", "",
              f"{len(entries)} shapes. Wall seconds per model from the log of attempts (load, watertight, sampling, "
              "writing; workers share the cores): "
              f"mean {seconds.mean():.1f}, median {np.median(seconds):.1f}, max {seconds.max():.1f} "
              f"({entries[int(seconds.argmax())]['name']}); all attempts in `{LOG_FILE}` sum to {wall / 60:.1f} min. "
              "The machine was shared with other jobs, so these are upper bounds.", "",
              f"Input faces: median {int(np.median(inputs))}, max {int(inputs.max())}. Stored watertight meshes "
              f"(target 10K): median {int(np.median(faces))} faces, 90th percentile {int(np.percentile(faces, 90))}, "
              f"max {int(faces.max())}; {int((faces > 15_000).sum())} above 15K, "
              f"{sum(e['faces'] > 15_000 and e['class_id'] >= 0 for e in entries)} of them of the 8 classes (the "
              "others: plants, radiators, fences, where manifold3d's tolerance-bound edge collapse stops). Largest of the "
              f"8 classes: {max((e['faces'] for e in entries if e['class_id'] >= 0), default=0)}.", "",
              f"Bounding-box change of the watertight solid before its refit to the unit box: median "
              f"{np.median(box):.3f}, max {box.max():.3f} ({entries[int(box.argmax())]['name']}) (unit-box fractions; "
              "sheets grow by their half thickness, 1/128 of 1.1).", ""]

    lines += ["## Orientation", "",
              "Sweet Home 3D reads a model Y-up with its front toward +z after applying `modelRotation#N` "
              "(row-major, column vectors), and stretches it to width (x), height (y), depth (z). Check of that "
              "reading on the catalogues: the rotated OBJ's box has the catalogue's proportions along x, y, z "
              "(within 5%) for", ""]
    for catalog in catalogs:
        matched, total, off = axis_check(catalog)
        lines.append(f"- {catalog.name}: {matched} of {total} pieces (the rest, stretched by the catalogue: "
                     f"{', '.join(off)})")
    lines += ["", "Canonical frame: forward (+x) = model +z, left (+y) = model +x, up (+z) = model +y; the size "
              "is (depth, width, height) in metres. The front direction itself cannot be read off a box; the "
              "gallery shows it (seats, doors, screens and drawer fronts face the red +x arrow).", "",
              "![gallery](../images/cad_gallery.png)", ""]

    rows = watertight_benchmark()
    lines += ["## Watertight step", "",
              "Broken versions of solids with a known inside (6 holes of radius 0.012, 30% of faces flipped, 20% "
              "doubled, no shared vertices), made watertight at 128^3 and compared with the true solid on "
              "`sample_shape` queries (half uniform in [-0.55, 0.55]^3, half within N(0, 0.015^2) of the surface):", "",
              "| shape | method | watertight | agree (all) | agree (near surface) | volume error | faces | s |",
              "|---|---|---|---|---|---|---|---|"]
    lines += [f"| {r['shape']} | {r['method']} | {'yes' if r['watertight'] else 'NO'} | {100 * r['agree']:.2f}% | "
              f"{100 * r['agree_near']:.2f}% | {100 * r['volume_error']:+.1f}% | {r['faces']} | {r['seconds']:.1f} |"
              for r in rows]
    lines += ["", "The binary voxel solid puts the surface up to a voxel outside the original, which costs several "
              "percent of the near-surface labels; the signed distance grid (exact distance to the triangles, "
              "signs grown across grid edges that no triangle crosses) keeps the original surface to sub-voxel "
              "accuracy and still closes holes up to ~4 voxels and turns open sheets into 2-voxel slabs.", ""]

    reserved_dir = catalogs[0].parent if catalogs else None
    reserved = [reserved_dir / name for name in RESERVED if reserved_dir and (reserved_dir / name).is_file()]
    if reserved:
        lines += ["## Reserved catalogues (not imported, not used for training or tuning)", "",
                  "Counts from the catalogue text only, for independent evaluation later:", "",
                  "| catalogue | pieces | " + " | ".join(CLASS_NAMES) + " |", "|---|---|" + "---|" * len(CLASS_NAMES)]
        for path in reserved:
            pieces = read_catalog(path)
            per = Counter(piece_class(p) for p in pieces)
            lines.append(f"| {path.name} | {len(pieces)} | " + " | ".join(str(per[c]) for c in range(len(CLASS_NAMES))) + " |")
        lines.append("")

    gallery(lib, entries, png_path)
    text = "\n".join(lines)
    write_text(md_path, text)
    return text


def main() -> None:
    parser = ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--lib", default=str(ROOT / "data" / "cad_lib"))
    parser.add_argument("--catalogs", nargs="*", default=[
        "/usr/share/sweethome3d/furniture/BlendSwap-CC-0.sh3f", "/usr/share/sweethome3d/furniture/BlendSwap-CC-BY.sh3f"])
    parser.add_argument("--md", default=str(ROOT / "docs" / "results" / "shapes.md"))
    parser.add_argument("--png", default=str(ROOT / "docs" / "images" / "cad_gallery.png"))
    args = parser.parse_args()
    print(report(Path(args.lib), [Path(c) for c in args.catalogs], Path(args.md), Path(args.png)))


if __name__ == "__main__":
    run_script(main)
