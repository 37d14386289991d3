"""Mesh simplification to a bounded geometric error (not part of RfD-Net).

Marching cubes at 128^3 gives an object 64K-360K faces, most of them on flat or gently curved parts
that a few thousand describe to within millimetres. `simplify` collapses edges by quadric error
(Garland & Heckbert; the fast-simplification library) and keeps the strongest of REDUCTIONS whose
result lies within `max_error` of the input both ways (`surface_gap`, a Hausdorff distance
measured on points of both surfaces, held to CHECK_FRACTION of the bound) and is watertight where
the input was. When none qualifies, the input comes back unchanged. The library does not keep
topology: where it squeezes a thin part flat it leaves fins (drop_fins), and meshes still open
after those are dropped are refused. Marching cubes' chamfered edges bound what any reduction
reaches: about a third of a grid cell (3 mm for a 1 m box at 128^3).
"""

from __future__ import annotations

import fast_simplification
import numpy as np
import trimesh
from scipy.spatial import cKDTree

# Fractions of the faces removed that simplify tries: a bisection (the error grows with the
# reduction) and milder ones after it where a mesh does not close, 3-6 simplifications a mesh.
REDUCTIONS = (0.98, 0.95, 0.9, 0.85, 0.8, 0.7, 0.5)
COVER_SAMPLES = (20_000, 50_000)  # fewest, most random points that cover a surface, per mesh
MIN_PART_FACES = 500  # connected parts with fewer faces are kept as they are
CANDIDATES = 8  # nearest face centroids whose faces are tried per point
CHUNK = 4096  # far points measured exactly at a time when a check may stop early
# The check is passed at this fraction of max_error: points it did not sample can lie a little
# further, and a fresh measurement (other samples) stays within the bound.
CHECK_FRACTION = 0.8


class _Surface:
    """A triangle mesh ready for distance queries within about `spacing` of it.

    vertices: (V, 3); faces: (F, 3). self.points: (V + S, 3), its vertices and S random points of
    its faces about `spacing` apart (COVER_SAMPLES bound S), the points whose distance to another
    mesh is measured and the tree that bounds distances to this one.
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, spacing: float, seed: int = 0):
        self.vertices = np.asarray(vertices, dtype=np.float64)
        self.faces = np.asarray(faces, dtype=np.int64)
        mesh = trimesh.Trimesh(self.vertices, self.faces, process=False)
        fewest, most = COVER_SAMPLES
        cover, _ = trimesh.sample.sample_surface(mesh, int(np.clip(mesh.area / spacing**2, fewest, most)), seed=seed)
        self.points = np.concatenate([self.vertices, cover])
        self.point_tree = cKDTree(self.points, balanced_tree=False, compact_nodes=False)
        self._centroid_tree: cKDTree | None = None

    def distance(self, points: np.ndarray, limit: float = 0.0, stop: bool = False) -> np.ndarray:
        """An upper bound of each point's distance to the surface: (P, 3) -> (P,) float64.

        First the distance to the nearest point of the tree; where that exceeds `limit` (0:
        everywhere), the exact distance to the nearest of the faces of the point's CANDIDATES
        nearest centroids. The closest face is among them unless faces are far larger than their
        neighbours; a missed one makes the distance larger, never smaller, so a bound checked on it
        holds. stop: the far points go worst bound first, in chunks, and the first chunk with a
        point beyond `limit` ends the work (the rest keep their bounds): enough to refuse a mesh.
        """
        points = np.asarray(points, dtype=np.float64)
        bound, _ = self.point_tree.query(points)
        far = np.flatnonzero(bound > limit)
        if len(far) == 0:
            return bound
        far = far[np.argsort(-bound[far], kind="stable")]
        triangles = self.vertices[self.faces]  # (F, 3, 3)
        if self._centroid_tree is None:
            self._centroid_tree = cKDTree(triangles.mean(axis=1))
        k = min(CANDIDATES, len(self.faces))
        for start in range(0, len(far), CHUNK if stop else len(far)):
            chunk = far[start:start + (CHUNK if stop else len(far))]
            _, choice = self._centroid_tree.query(points[chunk], k=k)
            choice = choice.reshape(len(chunk), k)
            repeated = np.repeat(points[chunk], k, axis=0)
            closest = trimesh.triangles.closest_point(triangles[choice.ravel()], repeated)
            exact = np.linalg.norm(closest - repeated, axis=1).reshape(len(chunk), k).min(axis=1)
            bound[chunk] = np.minimum(bound[chunk], exact)
            if stop and bound[chunk].max() > limit:
                break
        return bound


def point_mesh_distance(points: np.ndarray, vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """An upper bound of each point's distance to a triangle mesh, usually the distance itself
    (_Surface.distance, exact everywhere). points: (P, 3); vertices: (V, 3); faces: (F, 3) -> (P,)."""
    return _Surface(vertices, faces, spacing=1.0).distance(points)


def surface_gap(vertices_a: np.ndarray, faces_a: np.ndarray, vertices_b: np.ndarray, faces_b: np.ndarray,
                limit: float = 0.0, spacing: float = 0.002) -> float:
    """Hausdorff distance between two meshes as measured on points of both surfaces: the largest
    distance from a vertex or a random point (_Surface.points) of either surface to the other
    (_Surface.distance: exact wherever it exceeds `limit`, 0: everywhere; random points about
    `spacing` apart, in the vertices' unit).

    vertices_*: (V, 3), faces_*: (F, 3) -> a float in the vertices' unit.
    """
    return _gap(_Surface(vertices_a, faces_a, spacing), _Surface(vertices_b, faces_b, spacing, seed=1), limit)


def _gap(a: _Surface, b: _Surface, limit: float, stop: bool = False) -> float:
    """surface_gap of two prepared meshes; stop: as soon as it is known to exceed `limit`."""
    to_b = float(b.distance(a.points, limit, stop).max())
    if stop and to_b > limit:
        return to_b
    return max(to_b, float(a.distance(b.points, limit, stop).max()))


def is_closed(vertices: np.ndarray, faces: np.ndarray) -> bool:
    """Watertight and consistently wound (a solid's boundary). vertices: (V, 3); faces: (F, 3)."""
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    return bool(mesh.is_watertight and mesh.is_winding_consistent)


def drop_fins(faces: np.ndarray) -> np.ndarray:
    """faces without those that share their three vertices with another face (both of each pair):
    edge collapses that squeeze a thin part flat leave a face and its reverse, a fin of no volume
    whose edges then have four faces. faces: (F, 3) -> (F' <= F, 3)."""
    _, inverse, counts = np.unique(np.sort(faces, axis=1), axis=0, return_inverse=True, return_counts=True)
    return faces[counts[inverse.ravel()] == 1]


def simplify(vertices: np.ndarray, faces: np.ndarray, max_error: float,
             reductions: tuple[float, ...] = REDUCTIONS) -> tuple[np.ndarray, np.ndarray]:
    """The mesh with its connected parts simplified to within `max_error` of them, both ways, and
    watertight where they were (simplify_part); parts of fewer than MIN_PART_FACES faces as they are.

    vertices: (V, 3) float; faces: (F, 3) int; max_error: in the vertices' unit (> 0) ->
    (vertices (V', 3) float64, faces (F', 3) int64), F' <= F. Marching cubes leaves specks of a few
    dozen faces beside an object; collapsed, they would vanish, an error of their whole size.
    """
    if not max_error > 0:
        raise ValueError(f"max_error must be > 0, got {max_error}")
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    if len(mesh.faces) < MIN_PART_FACES:
        return np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int64)
    parts = mesh.split(only_watertight=False) if mesh.body_count > 1 else [mesh]
    out_vertices, out_faces, offset, changed = [], [], 0, False
    for part in parts:
        v, f = part.vertices, part.faces
        if len(f) >= MIN_PART_FACES:
            v, f = simplify_part(v, f, max_error, reductions)
            changed |= len(f) < len(part.faces)
        out_vertices.append(np.asarray(v, np.float64))
        out_faces.append(np.asarray(f, np.int64) + offset)
        offset += len(v)
    if not changed:  # the input itself, not its parts in another order
        return np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int64)
    return np.concatenate(out_vertices), np.concatenate(out_faces)


def simplify_part(vertices: np.ndarray, faces: np.ndarray, max_error: float,
                  reductions: tuple[float, ...] = REDUCTIONS) -> tuple[np.ndarray, np.ndarray]:
    """One connected mesh with the fewest faces (of `reductions` tried) within `max_error` of it,
    both ways, and watertight if it was; the mesh itself when no reduction qualifies.

    vertices: (V, 3) float; faces: (F, 3) int; max_error: in the vertices' unit (> 0) ->
    (vertices (V', 3) float64, faces (F', 3) int64), F' <= F. The strongest reduction within the
    error is found by bisection (the error grows with the reduction); when its mesh is not closed
    where the input was, the next milder ones are tried in turn (closing is not monotone).
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    closed = is_closed(vertices, faces)
    budget = CHECK_FRACTION * max_error
    original = _Surface(vertices, faces, budget / 2)
    order = sorted(reductions, reverse=True)
    tried: dict[float, tuple[np.ndarray, np.ndarray] | None] = {}

    def within(reduction: float) -> tuple[np.ndarray, np.ndarray] | None:
        """The mesh at `reduction` (fins dropped, unused vertices removed) when it is within the
        error, else None."""
        if reduction not in tried:
            v, f = fast_simplification.simplify(vertices, faces.astype(np.int32), target_reduction=reduction)
            mesh = trimesh.Trimesh(v, drop_fins(np.asarray(f, dtype=np.int64)), process=False)
            mesh.remove_unreferenced_vertices()
            ok = len(mesh.faces) > 0 and _gap(original, _Surface(mesh.vertices, mesh.faces, budget / 2, seed=1),
                                              budget, stop=True) <= budget
            tried[reduction] = (np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int64)) if ok else None
        return tried[reduction]

    # The mildest first: where even it strays (coarse grids, whose chamfered edges bound any
    # reduction), no stronger one would pass and the bisection is spared.
    if within(order[-1]) is None:
        return vertices, faces
    lo, hi = 0, len(order)  # bisection: order[hi:] within the error
    while lo < hi:
        mid = (lo + hi) // 2
        if within(order[mid]) is None:
            lo = mid + 1
        else:
            hi = mid
    for reduction in order[hi:]:
        result = within(reduction)
        if result is not None and (not closed or is_closed(*result)):
            return result
    return vertices, faces
