"""A watertight solid from any triangle soup in the canonical frame (Occupancy Networks' role, on CPU).

CAD models are open, self-intersecting, doubled and inconsistently oriented, so neither ray parity
nor winding numbers alone give a usable inside. This builds a signed distance grid instead:

1. the exact unsigned distance to the triangles at the grid points near the surface;
2. a coarse flood fill of the outside from the grid border through points farther than
   `close_radius` voxels from the surface: gaps and holes narrower than about twice that stay shut;
   where a larger hole lets the flood in (a box face missing one of its two triangles), points whose
   generalized winding number (Jacobson et al. 2013, libigl's fast version) over the mesh's parts
   that enclose space (`ENCLOSING`; flat sheets are left to step 4), each wound outward, exceeds 1/2
   are inside all the same: the winding number sees a hole as the fraction of the view it takes (so
   an open container of single sheets, a box without its lid, becomes solid);
3. the sign of the points near the surface by growing the coarse inside and outside labels one
   grid edge at a time, never across an edge that a ray test finds crossing a triangle, so the
   zero level sits on the original surface to sub-voxel accuracy (no voxel rounding, no offset);
4. open sheets (a triangle with outside on both sides, e.g. a single-sided table top) become slabs
   `sheet_half_thickness` voxels thick each side;
5. marching cubes at level 0, then edge-collapse simplification (manifold3d) to about
   `target_faces` triangles; the result is checked for watertightness.

Voxelise-fill-remesh with a binary solid puts the surface up to a voxel outside the original: on
broken test solids 3-7% of `sample_shape`'s occupancy labels come out wrong at 128^3, against
0.5-1.1% here (benchmarks/bench_shapes.py, docs/results/shapes.md). Damage of each kind and size
against the true solid: benchmarks/bench_damage.py, docs/results/damaged_meshes.md.
"""

from __future__ import annotations

from dataclasses import dataclass

import igl
import manifold3d
import numpy as np
import trimesh
from scipy import ndimage
from scipy.spatial import cKDTree
from skimage.measure import marching_cubes

_NEIGHBOURS = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]])


class WatertightError(RuntimeError):
    """A mesh that gives no usable solid (empty, degenerate, or a non-watertight result)."""


@dataclass
class WatertightConfig:
    resolution: int = 128            # grid cells across [-bound, bound]; 128^3 as Occupancy Networks
    bound: float = 0.55              # grid half-extent; canonical shapes fill [-0.5, 0.5]^3
    close_radius: float = 2.0        # voxels; holes and gaps up to about twice this are closed
    sheet_half_thickness: float = 1.0  # voxels each side of an open sheet
    target_faces: int = 10_000       # the stored ground-truth mesh (Occupancy Networks used ~10K)
    winding_number: bool = True      # step 2's winding-number inside (False: the flood fill alone)
    seed: int = 0                    # surface sampling for the nearest-triangle search

    def __post_init__(self) -> None:
        # The winding step reads each point's number off its even grid corner, up to sqrt(3) voxels
        # away: no triangle may lie between them.
        if self.winding_number and not self.close_radius > np.sqrt(3):
            raise ValueError(f"close_radius must exceed sqrt(3) voxels with the winding number, got {self.close_radius}")


@dataclass
class _Grid:
    """Grid points -bound + h * i, i = 0..resolution, along each axis."""

    bound: float
    resolution: int

    @property
    def spacing(self) -> float:
        return 2 * self.bound / self.resolution

    @property
    def shape(self) -> tuple[int, int, int]:
        n = self.resolution + 1
        return (n, n, n)

    def points(self, flat_index: np.ndarray) -> np.ndarray:
        """flat_index: (M,) -> (M, 3) coordinates."""
        ijk = np.stack(np.unravel_index(flat_index, self.shape), axis=1)
        return ijk * self.spacing - self.bound


def make_watertight(mesh: trimesh.Trimesh, config: WatertightConfig = WatertightConfig()) -> trimesh.Trimesh:
    """A watertight, consistently oriented mesh of the solid that `mesh` bounds.

    mesh: any triangles inside [-0.5, 0.5]^3 (canonical frame) -> watertight trimesh, outward normals.
    Raises WatertightError when there is nothing to make a solid of.
    """
    values = signed_distance_grid(mesh, config)
    h = 2 * config.bound / config.resolution
    if not (values.min() < 0 < values.max()):
        raise WatertightError("no solid found (the surface encloses nothing and has no sheets)")
    verts, faces, _, _ = marching_cubes(values, level=0.0, spacing=(h, h, h), gradient_direction="ascent")
    solid = trimesh.Trimesh(verts - config.bound, faces, process=True)
    solid = simplify(solid, config.target_faces, tolerance=0.25 * h)
    if not solid.is_watertight or not solid.is_winding_consistent:
        raise WatertightError("marching cubes result is not watertight")
    if solid.volume < 0:
        solid.invert()
    return solid


def signed_distance_grid(mesh: trimesh.Trimesh, config: WatertightConfig = WatertightConfig()) -> np.ndarray:
    """Signed distance (negative inside) on the (R+1)^3 grid over [-bound, bound]^3, sheets thickened.

    Far from the surface the magnitude is clamped to the band width. -> (R+1, R+1, R+1) float32.
    """
    mesh = _clean(mesh)
    grid = _Grid(config.bound, config.resolution)
    h = grid.spacing
    band_radius = (max(config.close_radius, config.sheet_half_thickness + 1.5) + 1.0) * h
    rng = np.random.default_rng(config.seed)
    samples, sample_faces = _surface_samples(mesh, spacing=0.5 * h, rng=rng)
    tree = cKDTree(samples)

    # Distance to the nearest sample bounds the true distance from above (by under a voxel); it is
    # made exact where the zero level can pass, within a voxel and a half of the surface. Only grid
    # points near a sample (a Euclidean distance transform of the sampled grid points) are queried.
    marked = np.zeros(grid.shape, dtype=bool)
    marked[tuple(np.round((samples + config.bound) / h).astype(np.int64).T)] = True
    band = np.flatnonzero(ndimage.distance_transform_edt(~marked) <= band_radius / h + 1)
    udf = np.full(int(np.prod(grid.shape)), np.inf)
    udf[band], _ = tree.query(grid.points(band), k=1, distance_upper_bound=band_radius)
    exact = band[udf[band] <= 1.5 * h]
    udf[exact] = _exact_distance(mesh.triangles, tree, sample_faces, grid.points(exact))

    labels = _coarse_labels(udf.reshape(grid.shape) > config.close_radius * h)
    if config.winding_number:
        labels[_inside_by_winding_number(mesh, grid, labels)] = -1
    crossing_faces, crossings = _sign_near_surface(mesh, grid, udf, labels)

    field = np.where(labels > 0, 1.0, -1.0) * np.minimum(udf, band_radius)
    if len(crossing_faces):
        slab = (config.sheet_half_thickness + 1.5) * h
        near = band[udf[band] <= slab]
        field[near] = np.minimum(field[near], _sheet_distance(mesh, crossing_faces, crossings, grid.points(near),
                                                              slab, h, rng)
                                 - config.sheet_half_thickness * h)
    field = field.reshape(grid.shape).astype(np.float32)
    field[[0, -1]] = field[:, [0, -1]] = band_radius
    field[:, :, [0, -1]] = band_radius
    return field


def simplify(mesh: trimesh.Trimesh, target_faces: int, tolerance: float) -> trimesh.Trimesh:
    """Edge-collapse a watertight `mesh` towards `target_faces` triangles with manifold3d.

    manifold3d's simplify keeps the surface within a tolerance rather than reaching a face count,
    and one call with a large tolerance can even add triangles; so it is repeated at `tolerance`,
    then at twice that, while each pass still removes at least 2% of the triangles. The result
    stays within a few tolerances of the input and may end above the target on detailed models.
    """
    if len(mesh.faces) <= target_faces:
        return mesh
    solid = manifold3d.Manifold(manifold3d.Mesh(
        vert_properties=np.asarray(mesh.vertices, dtype=np.float32),
        tri_verts=np.asarray(mesh.faces, dtype=np.uint32),
    ))
    if solid.status() != manifold3d.Error.NoError:
        raise WatertightError(f"manifold3d refused the mesh ({solid.status().name})")
    for tol in (tolerance, 2 * tolerance):
        while solid.num_tri() > target_faces:
            smaller = solid.simplify(tol)
            if smaller.num_tri() > 0.98 * solid.num_tri():
                break
            solid = smaller
    out = solid.to_mesh()
    # No vertex merging: manifold3d keeps touching sheets apart by index, which keeps them manifold.
    return trimesh.Trimesh(np.asarray(out.vert_properties[:, :3], dtype=np.float64),
                           np.asarray(out.tri_verts, dtype=np.int64), process=False)


def _clean(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """Merged vertices, no degenerate triangles. Duplicates and flipped faces are harmless here."""
    mesh = trimesh.Trimesh(np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces), process=True)
    mesh.update_faces(mesh.area_faces > 1e-14)
    if len(mesh.faces) == 0:
        raise WatertightError("the mesh has no triangles with area")
    return mesh


def _surface_samples(mesh: trimesh.Trimesh, spacing: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Points on every triangle, about one per spacing^2 of area plus each centroid. -> (P, 3), (P,)."""
    counts = np.ceil(mesh.area_faces / spacing**2).astype(np.int64)
    faces = np.concatenate([np.arange(len(counts)), np.repeat(np.arange(len(counts)), counts)])
    u, v = rng.random((2, len(faces)))
    u[: len(counts)] = v[: len(counts)] = 1 / 3
    flip = u + v > 1
    u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
    tri = mesh.triangles[faces]
    points = tri[:, 0] + u[:, None] * (tri[:, 1] - tri[:, 0]) + v[:, None] * (tri[:, 2] - tri[:, 0])
    return points, faces


def _exact_distance(triangles: np.ndarray, tree: cKDTree, sample_faces: np.ndarray, points: np.ndarray,
                    k: int = 4, chunk: int = 200_000) -> np.ndarray:
    """Distance from points to the nearest of the triangles owning their k nearest samples. -> (M,)."""
    out = np.empty(len(points))
    k = min(k, tree.n)
    for start in range(0, len(points), chunk):
        pts = points[start:start + chunk]
        _, idx = tree.query(pts, k=k)
        cand = sample_faces[idx.reshape(len(pts), k)]              # (m, k)
        rep = np.repeat(pts, k, axis=0)
        closest = trimesh.triangles.closest_point(triangles[cand.reshape(-1)], rep)
        out[start:start + chunk] = np.linalg.norm(closest - rep, axis=1).reshape(-1, k).min(axis=1)
    return out


def _coarse_labels(free: np.ndarray) -> np.ndarray:
    """+1 outside (free points connected to the border), -1 inside (other free points), 0 near the surface.

    free: (n, n, n) bool, points far enough from the surface. -> (n^3,) int8.
    """
    components, _ = ndimage.label(free)
    border = np.unique(np.concatenate([
        components[[0, -1]].ravel(), components[:, [0, -1]].ravel(), components[:, :, [0, -1]].ravel(),
    ]))
    outside = np.isin(components, border[border > 0])
    labels = np.where(free, np.where(outside, 1, -1), 0).astype(np.int8)
    return labels.reshape(-1)


# A connected part encloses space when its volume about its own centre is at least this share of its
# box's. Sheets do not: flat (a table top drawn as one plane, a doubled panel), bent (an L of two
# panels: 0.19) or curved (a half-pipe: 0.32, a hemisphere: 0.38); their winding numbers add up and
# would make a false solid beside them. A box without its lid: 0.82, without lid and a side: 0.61.
ENCLOSING = 0.4


def _enclosing_parts(mesh: trimesh.Trimesh) -> tuple[np.ndarray, np.ndarray] | None:
    """The connected parts of `mesh` that enclose space, each wound outward. -> (V, 3), (F, 3), or
    None when there are none or the mesh is closed (no hole for the flood to come through).

    Duplicates go first (a face and its flipped copy would cancel). Each part is wound one way
    (trimesh's fix_winding) and flipped where its signed volume about its centroid is negative,
    which holds for open parts too (trimesh's fix_inversion skips them).
    """
    welded = mesh.copy()
    welded.merge_vertices()
    welded.update_faces(welded.unique_faces())
    welded.remove_unreferenced_vertices()
    if welded.is_watertight:
        return None
    vertices, faces, offset = [], [], 0
    for part in welded.split(only_watertight=False):
        trimesh.repair.fix_winding(part)
        corners = part.triangles - part.vertices.mean(axis=0)  # (F, 3, 3)
        volume = float(np.einsum("ij,ij->i", corners[:, 0], np.cross(corners[:, 1], corners[:, 2])).sum()) / 6
        extents = part.extents
        if extents.min() <= 1e-6 * extents.max() or abs(volume) < ENCLOSING * float(np.prod(extents)):
            continue
        part_faces = part.faces if volume > 0 else part.faces[:, ::-1]
        vertices.append(part.vertices)
        faces.append(part_faces + offset)
        offset += len(part.vertices)
    if not faces:
        return None
    return np.concatenate(vertices), np.concatenate(faces)


def _inside_by_winding_number(mesh: trimesh.Trimesh, grid: _Grid, labels: np.ndarray) -> np.ndarray:
    """The flood's outside points (labels > 0) within the box of the mesh's enclosing parts whose
    generalized winding number over those parts exceeds 1/2. -> (K,) flat grid indices.

    The winding number is evaluated on the even grid points only and each point takes its even
    corner's (an eighth of the queries): those points lie more than `close_radius` voxels from the
    surface and their corners within sqrt(3), so no triangle parts them; the number changes without
    a jump only across a hole, where a voxel either way does not matter.
    """
    parts = _enclosing_parts(mesh)
    if parts is None:
        return np.zeros(0, dtype=np.int64)
    vertices, faces = parts
    candidates = np.flatnonzero(labels > 0)
    points = grid.points(candidates)
    within = np.all((points >= vertices.min(axis=0)) & (points <= vertices.max(axis=0)), axis=1)
    candidates = candidates[within]
    if not len(candidates):
        return candidates
    corners = np.ravel_multi_index(tuple(2 * (np.stack(np.unravel_index(candidates, grid.shape)) // 2)), grid.shape)
    queried, which = np.unique(corners, return_inverse=True)
    winding = igl.fast_winding_number(np.ascontiguousarray(vertices, dtype=np.float64),
                                      np.ascontiguousarray(faces, dtype=np.int64),
                                      np.ascontiguousarray(grid.points(queried), dtype=np.float64))
    return candidates[winding[which.ravel()] > 0.5]


def _sign_near_surface(mesh: trimesh.Trimesh, grid: _Grid, udf: np.ndarray, labels: np.ndarray
                       ) -> tuple[np.ndarray, np.ndarray]:
    """Label the unlabelled points near the surface in place; return where sheets are crossed.

    Inside and outside grow together one grid edge per step, never across an edge that crosses a
    triangle (a ray test, only where the edge comes within a voxel of the surface), so each side
    keeps its own near-surface points even where a hole lets the other in. Points no label reaches
    are enclosed by the surface (thin solid parts): inside. Faces crossed by an edge with outside
    at both ends are sheets: their faces and crossing points come back.
    """
    h = grid.spacing
    n = grid.resolution + 1
    shape = grid.shape
    ijk_stride = np.array([n * n, n, 1])
    intersector = mesh.ray
    frontier = np.flatnonzero(labels != 0)
    frontier = frontier[_has_unlabelled_neighbour(frontier, labels, shape)]
    while len(frontier):
        claims_idx, claims_lab = [], []
        ijk = np.stack(np.unravel_index(frontier, shape), axis=1)
        for step in _NEIGHBOURS:
            nb = ijk + step
            ok = np.all((nb >= 0) & (nb < n), axis=1)
            src, dst = frontier[ok], nb[ok] @ ijk_stride
            open_ = labels[dst] == 0
            src, dst = src[open_], dst[open_]
            if not len(src):
                continue
            crossed = _edges_crossed(intersector, grid.points(src), step, h, np.minimum(udf[src], udf[dst]))
            claims_idx.append(dst[~crossed])
            claims_lab.append(labels[src[~crossed]])
        if not claims_idx:
            break
        idx, lab = np.concatenate(claims_idx), np.concatenate(claims_lab)
        if not len(idx):
            break
        # A point claimed by both sides in the same step (a hole's rim) goes inside.
        order = np.lexsort((lab, idx))
        idx, lab = idx[order], lab[order]
        first = np.r_[True, idx[1:] != idx[:-1]]
        labels[idx[first]] = lab[first]
        frontier = idx[first]
    labels[labels == 0] = -1
    return _sheet_crossings(intersector, grid, udf, labels)


def _has_unlabelled_neighbour(index: np.ndarray, labels: np.ndarray, shape: tuple[int, int, int]) -> np.ndarray:
    ijk = np.stack(np.unravel_index(index, shape), axis=1)
    n = shape[0]
    out = np.zeros(len(index), dtype=bool)
    for step in _NEIGHBOURS:
        nb = np.clip(ijk + step, 0, n - 1)
        out |= labels[np.ravel_multi_index(nb.T, shape)] == 0
    return out


def _edges_crossed(intersector, origins: np.ndarray, step: np.ndarray, h: float, near: np.ndarray,
                   return_faces: bool = False):
    """Whether the grid edge origin -> origin + h * step crosses a triangle. -> (E,) bool [, (E,) face,
    (E, 3) where].

    Only edges with an end within a voxel of the surface can cross it; the rest skip the ray test.
    """
    crossed = np.zeros(len(origins), dtype=bool)
    faces = np.full(len(origins), -1)
    where = np.zeros((len(origins), 3))
    test = np.flatnonzero(near <= h)
    if len(test):
        directions = np.broadcast_to(step.astype(np.float64), (len(test), 3))
        hit_faces, hit_rays, hit_locs = intersector.intersects_id(
            origins[test], directions, multiple_hits=False, return_locations=True)
        along = np.einsum("ij,ij->i", hit_locs - origins[test][hit_rays], directions[hit_rays])
        close = along <= h * (1 + 1e-9)
        crossed[test[hit_rays[close]]] = True
        faces[test[hit_rays[close]]] = hit_faces[close]
        where[test[hit_rays[close]]] = hit_locs[close]
    return (crossed, faces, where) if return_faces else crossed


def _sheet_crossings(intersector, grid: _Grid, udf: np.ndarray, labels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Where grid edges whose two ends are both outside cross a face. -> (C,) face indices, (C, 3) points."""
    h = grid.spacing
    n = grid.resolution + 1
    near = np.flatnonzero((udf <= h) & (labels > 0))
    ijk = np.stack(np.unravel_index(near, grid.shape), axis=1)
    found, points = [], []
    for step in _NEIGHBOURS[::2]:  # +x, +y, +z: each edge once
        nb = ijk + step
        ok = np.all(nb < n, axis=1)
        src, dst = near[ok], np.ravel_multi_index(nb[ok].T, grid.shape)
        both = labels[dst] > 0
        src, dst = src[both], dst[both]
        crossed, faces, where = _edges_crossed(intersector, grid.points(src), step, h,
                                               np.minimum(udf[src], udf[dst]), return_faces=True)
        found.append(faces[crossed])
        points.append(where[crossed])
    return np.concatenate(found), np.concatenate(points)


def _sheet_distance(mesh: trimesh.Trimesh, crossing_faces: np.ndarray, crossings: np.ndarray, points: np.ndarray,
                    upper: float, h: float, rng: np.random.Generator) -> np.ndarray:
    """Distance from points to the sheets, exact below `upper`, else `upper`. -> (M,).

    crossing_faces: (C,), crossings: (C, 3), where outside-outside grid edges cross faces. A sheet
    is the part of a crossed face within two voxels of its crossings: a large triangle can be a sheet
    at one end (by an open rim) and a wall with inside behind it elsewhere, where it must not
    thicken. The crossings themselves are samples too, so no crossed face goes unsampled.
    """
    sheet_faces = np.unique(crossing_faces)
    sheets = trimesh.Trimesh(mesh.vertices, mesh.faces[sheet_faces], process=False)
    samples, sample_faces = _surface_samples(sheets, spacing=0.5 * h, rng=rng)
    near_crossing = np.isfinite(cKDTree(crossings).query(samples, distance_upper_bound=2 * h)[0])
    samples = np.concatenate([samples[near_crossing], crossings])
    sample_faces = np.concatenate([sample_faces[near_crossing], np.searchsorted(sheet_faces, crossing_faces)])
    tree = cKDTree(samples)
    dist, _ = tree.query(points, k=1, distance_upper_bound=upper)
    near = np.isfinite(dist)
    dist[near] = _exact_distance(sheets.triangles, tree, sample_faces, points[near])
    return np.minimum(dist, upper)
