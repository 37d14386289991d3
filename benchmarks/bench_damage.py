"""Damaged meshes whose true solid is known, through the CAD import's watertight step, per damage kind
and size: docs/results/damaged_meshes.md.

    python benchmarks/bench_damage.py [--resolution 128] [--catalogs A.sh3f B.sh3f] [--out docs/results/damaged_meshes.md]

Solids: a table (top slab and four legs, the legs reaching into the slab), a closed cabinet box, an
L-shaped block and a sphere; each is stored as CAD models are, as separate closed parts (the table's
overlap: a self-intersection), and the truth is their union (manifold3d). Every damage is applied to
those parts with a fixed seed, then `rfdnet.data.shapes.watertight.make_watertight` runs with the
winding-number step (the import's default) and without it (the flood fill alone, as before it came
in). Score: occupancy IoU with the true solid over 200,000 uniform points in [-0.55, 0.55]^3, over
all of them and over those more than 1 cm (a hundredth of the unit box) from the true surface.

With --catalogs, the pieces of the 8 classes in those Sweet Home 3D catalogues go through both
versions too, where no truth is known: how many solids the winding number changes, and by how much.
"""

from __future__ import annotations

import os
import platform
import time
from dataclasses import replace
from typing import Callable

import numpy as np
import trimesh

from _common import publish
from rfdnet.data.shapes.canonical import fit_unit_box
from rfdnet.data.shapes.sweethome3d import catalog_items
from rfdnet.data.shapes.watertight import WatertightConfig, WatertightError, make_watertight
from rfdnet.classes import CLASS_NAMES
from rfdnet.errors import ArgumentParser, run_script
from rfdnet.model.precision import cpu_description

BAND = 0.01
SAMPLES = 200_000


def _box(extents, center) -> trimesh.Trimesh:
    box = trimesh.creation.box(extents)
    box.apply_translation(center)
    return box


def known_solids() -> dict[str, list[trimesh.Trimesh]]:
    """Each solid as its closed parts, centred in [-0.5, 0.5]^3."""
    legs = [_box((0.07, 0.07, 0.86), (x, y, -0.05)) for x in (-0.44, 0.44) for y in (-0.3, 0.3)]
    return {
        "table": [_box((1.0, 0.7, 0.06), (0, 0, 0.4)), *legs],
        "cabinet": [_box((0.6, 0.9, 1.0), (0, 0, 0))],
        "L-shape": [_box((1, 1, 0.4), (0, 0, -0.3)), _box((0.35, 1, 0.6), (-0.325, 0, 0.2))],
        "sphere": [trimesh.creation.icosphere(subdivisions=3, radius=0.5)],
    }


def _soup(parts: list[trimesh.Trimesh]) -> trimesh.Trimesh:
    return trimesh.util.concatenate(parts)


def missing_triangles(parts, rng, count: int) -> trimesh.Trimesh:
    """The CAD hole: `count` triangles of the first (largest) part's top face gone (2 = the whole face)."""
    first = parts[0]
    top = np.flatnonzero(first.face_normals[:, 2] > 0.99)
    if not len(top):  # the sphere: the triangles nearest its top
        top = np.argsort(-first.triangles_center[:, 2])
    keep = np.setdiff1d(np.arange(len(first.faces)), top[:count])
    return _soup([trimesh.Trimesh(first.vertices, first.faces[keep], process=False), *parts[1:]])


def holes(parts, rng, radius: float) -> trimesh.Trimesh:
    """Three round holes of `radius` cut into the finely subdivided surface."""
    fine = _soup([p.subdivide_to_size(0.02) for p in parts])
    centers = fine.triangles_center
    drop = np.zeros(len(fine.faces), dtype=bool)
    for c in centers[rng.choice(len(centers), 3, replace=False)]:
        drop |= np.linalg.norm(centers - c, axis=1) < radius
    return trimesh.Trimesh(fine.vertices, fine.faces[~drop], process=False)


def flipped(parts, rng, fraction: float) -> trimesh.Trimesh:
    mesh = _soup(parts).subdivide_to_size(0.1)
    faces = mesh.faces.copy()
    flip = rng.random(len(faces)) < fraction
    faces[flip] = faces[flip][:, ::-1]
    return trimesh.Trimesh(mesh.vertices, faces, process=False)


def duplicated(parts, rng, fraction: float) -> trimesh.Trimesh:
    """A fraction of the faces twice, half of the copies flipped."""
    mesh = _soup(parts).subdivide_to_size(0.1)
    copies = mesh.faces[rng.random(len(mesh.faces)) < fraction]
    flip = rng.random(len(copies)) < 0.5
    copies[flip] = copies[flip][:, ::-1]
    return trimesh.Trimesh(mesh.vertices, np.vstack([mesh.faces, copies]), process=False)


def unwelded(parts, rng, jitter: float) -> trimesh.Trimesh:
    """Every face with its own vertices, each moved by up to `jitter` (cracks between faces)."""
    mesh = _soup(parts).subdivide_to_size(0.1)
    soup = mesh.vertices[mesh.faces].reshape(-1, 3) + rng.uniform(-jitter, jitter, (3 * len(mesh.faces), 3))
    return trimesh.Trimesh(soup, np.arange(len(soup)).reshape(-1, 3), process=False)


def inverted_part(parts, rng, count: int) -> trimesh.Trimesh:
    """`count` whole parts turned inside out (the CAD export of a mirrored part)."""
    parts = [p.copy() for p in parts]
    for p in parts[:count]:
        p.invert()
    return _soup(parts)


DAMAGE: dict[str, tuple[Callable, tuple, str]] = {
    "none (parts as they come)": (lambda parts, rng, _: _soup(parts), (0,), ""),
    "missing triangles": (missing_triangles, (1, 2), "triangles of the largest part's top face"),
    "holes": (holes, (0.02, 0.05, 0.1), "radius of each of 3 holes"),
    "flipped faces": (flipped, (0.1, 0.5, 1.0), "fraction of faces"),
    "duplicated faces": (duplicated, (0.2, 1.0), "fraction of faces"),
    "unwelded vertices": (unwelded, (0.0, 0.002), "jitter of each vertex"),
    "inverted parts": (inverted_part, (1,), "parts turned inside out"),
}


def occupancy_iou(inside: np.ndarray, truth: np.ndarray) -> float:
    union = (inside | truth).sum()
    return float((inside & truth).sum() / union) if union else 1.0


def run(resolution: int) -> list[dict]:
    rng = np.random.default_rng(0)
    points = rng.uniform(-0.55, 0.55, (SAMPLES, 3))
    rows = []
    for solid_name, parts in known_solids().items():
        truth_mesh = trimesh.boolean.union(parts, engine="manifold") if len(parts) > 1 else parts[0]
        truth = truth_mesh.contains(points)
        far = np.abs(trimesh.proximity.signed_distance(truth_mesh, points)) > BAND
        for kind, (damage, sizes, _) in DAMAGE.items():
            for size in sizes:
                broken = damage(parts, np.random.default_rng(1), size)
                row = {"solid": solid_name, "kind": kind, "size": size}
                for label, winding in (("before", False), ("after", True)):
                    config = replace(WatertightConfig(), resolution=resolution, winding_number=winding)
                    start = time.perf_counter()
                    try:
                        inside = make_watertight(broken, config).contains(points)
                    except WatertightError:
                        inside = np.zeros(len(points), dtype=bool)
                    row[f"{label}_s"] = time.perf_counter() - start
                    row[f"{label}_all"] = occupancy_iou(inside, truth)
                    row[f"{label}_far"] = occupancy_iou(inside[far], truth[far])
                rows.append(row)
                print(row, flush=True)
    return rows


def catalogue_changes(catalogs: list[str], resolution: int) -> list[dict]:
    """Each class piece of the catalogues made watertight with and without the winding number: the
    occupancy IoU of the two solids (uniform points) and their volumes."""
    rng = np.random.default_rng(0)
    points = rng.uniform(-0.55, 0.55, (SAMPLES // 4, 3))
    rows = []
    for catalog in catalogs:
        for item in catalog_items(catalog):
            if item.class_id < 0:
                continue
            try:
                unit, _ = fit_unit_box(item.load())
                solids = [make_watertight(unit, replace(WatertightConfig(), resolution=resolution, winding_number=w))
                          for w in (False, True)]
            except Exception as exc:  # a model the import also fails on: said, not scored
                rows.append({"name": item.name, "error": f"{exc.__class__.__name__}"})
                continue
            before, after = (solid.contains(points) for solid in solids)
            rows.append({"name": item.name, "class_id": item.class_id, "iou": occupancy_iou(before, after),
                         "volume_before": float(solids[0].volume), "volume_after": float(solids[1].volume)})
            print(rows[-1], flush=True)
    return rows


def catalogue_lines(rows: list[dict]) -> list[str]:
    scored = [r for r in rows if "iou" in r]
    changed = sorted((r for r in scored if r["iou"] < 0.99), key=lambda r: r["iou"])
    lines = ["## The catalogues' class pieces, with and without the winding number", "",
             f"{len(scored)} pieces of the 8 classes (no truth here: this is what the change does to real models). "
             f"Solids identical to within an occupancy IoU of 0.99: {len(scored) - len(changed)}; changed: "
             f"{len(changed)}" + (f"; not made watertight either way: {len(rows) - len(scored)}" if len(rows) > len(scored)
                                 else "") + ".", ""]
    if changed:
        lines += ["| piece | class | IoU of the two solids | volume before → after (unit box) |", "|---|---|---:|---|"]
        lines += [f"| {r['name']} | {CLASS_NAMES[r['class_id']]} | {r['iou']:.3f} | "
                  f"{r['volume_before']:.3f} → {r['volume_after']:.3f} |" for r in changed]
        lines.append("")
    return lines


def report(rows: list[dict], command: str, seconds: float) -> str:
    lines = [
        "# Damaged meshes against their true solid",
        "",
        f"`{command}`",
        "",
        f"{cpu_description()}, {os.cpu_count()} cores, Python {platform.python_version()}; {seconds:.0f} s in all.",
        "",
        __doc__.split("\n\n", 2)[2].strip().replace("\n", " "),
        "",
        "Before: the flood fill of the grid's free points decides inside and outside (holes up to about four "
        "voxels stay shut). After: free points the flood reaches but whose generalized winding number exceeds "
        "1/2 are inside too (`WatertightConfig.winding_number`, the default). The price: an open container "
        "made of single sheets (a box without its lid, a bathtub's shell) becomes solid, since its opening "
        "subtends less than half the view from inside; the flood fill alone leaves it a thin-walled cup "
        "(tests/data/shapes/test_watertight.py has both).",
        "",
        "| damage | size | " + " | ".join(f"{s} IoU before → after (off 1 cm band)" for s in known_solids()) + " |",
        "|---|---:|" + "---|" * len(known_solids()),
    ]
    for kind, (_, sizes, unit) in DAMAGE.items():
        for size in sizes:
            cells = []
            for solid in known_solids():
                r = next(r for r in rows if r["solid"] == solid and r["kind"] == kind and r["size"] == size)
                cells.append(f"{r['before_all']:.3f} → **{r['after_all']:.3f}** "
                             f"({r['before_far']:.3f} → {r['after_far']:.3f})")
            label = f"{size:g}" + (f" ({unit})" if unit and size == sizes[0] else "")
            lines.append(f"| {kind} | {label} | " + " | ".join(cells) + " |")
    worst = min(rows, key=lambda r: r["after_all"])
    before_s = np.mean([r["before_s"] for r in rows])
    after_s = np.mean([r["after_s"] for r in rows])
    lines += [
        "",
        f"Worst after: {worst['solid']}, {worst['kind']} {worst['size']:g}: IoU {worst['after_all']:.3f}. "
        f"Lowest before: {min(r['before_all'] for r in rows):.3f}. Seconds per mesh at this grid, mean: "
        f"{before_s:.1f} before, {after_s:.1f} after.",
        "",
    ]
    return "\n".join(lines)


def main() -> None:
    parser = ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--resolution", type=int, default=WatertightConfig().resolution)
    parser.add_argument("--catalogs", nargs="*", default=[], help="Sweet Home 3D catalogues to compare on")
    parser.add_argument("--out", default=None, help="markdown page to write (default: print it)")
    args = parser.parse_args()
    command = "python benchmarks/bench_damage.py" + (
        f" --resolution {args.resolution}" if args.resolution != WatertightConfig().resolution else "") + (
        f" --catalogs {' '.join(args.catalogs)}" if args.catalogs else "") + (f" --out {args.out}" if args.out else "")
    start = time.perf_counter()
    rows = run(args.resolution)
    extra = catalogue_lines(catalogue_changes(args.catalogs, args.resolution)) if args.catalogs else []
    publish(report(rows, command, time.perf_counter() - start) + "\n" + "\n".join(extra), args.out)


if __name__ == "__main__":
    run_script(main)
