"""Multi-resolution iso-surface extraction (MISE, Occupancy Networks), tracked MISE, marching cubes.

Occupancy is queried on a grid over the padded canonical cube [-0.55, 0.55]^3. MISE evaluates a
coarse grid, then refines only cells whose corners disagree about the iso-level; elsewhere a point
takes the value of a corner of its coarse cell, all of which lie on the same side of the level.
Tracked MISE (ours, `tracked_grid`) evaluates, of the refined cells, only the corners the surface
needs, and looks into cells a thin part may cross. `dense_grid` evaluates every point and is the
reference both are tested against. The objects of a scene go through the occupancy function
together (tracked MISE: a few at a time), so a decoder sees big batches.
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np
import torch
import torch.nn.functional as F
import trimesh
from skimage.measure import marching_cubes

from rfdnet.config import MESH_EXTRACTIONS
from rfdnet.geometry.transforms import QUERY_BOUND
from rfdnet.timing import NO_TIMER, StageTimer

# fn(points (Q, 3) canonical, object_index (Q,) int64) -> (Q,) occupancy logits
OccupancyFn = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]


def logit(probability: float) -> float:
    """The occupancy logit of a probability in (0, 1): where the decoder's field crosses it."""
    return math.log(probability / (1 - probability))


def _grid_coords(index: torch.Tensor, resolution: int) -> torch.Tensor:
    """Integer grid indices (..., 3) at `resolution` cells -> canonical coordinates."""
    return index.to(torch.float32) * (2 * QUERY_BOUND / resolution) - QUERY_BOUND


def _evaluate(fn: OccupancyFn, index: torch.Tensor, objects: torch.Tensor, resolution: int, chunk: int) -> torch.Tensor:
    """fn at grid points. index: (Q, 3) int64, objects: (Q,) int64 -> (Q,) float32 logits."""
    out = torch.empty(len(index), dtype=torch.float32)
    for start in range(0, len(index), chunk):
        sl = slice(start, start + chunk)
        out[sl] = fn(_grid_coords(index[sl], resolution), objects[sl]).float().cpu()
    return out


def dense_grid(fn: OccupancyFn, num_objects: int, resolution: int = 128, chunk: int = 262_144) -> tuple[torch.Tensor, int]:
    """Evaluate every grid point. -> (logits (num_objects, R+1, R+1, R+1), number of queries)."""
    axis = torch.arange(resolution + 1)
    index = torch.stack(torch.meshgrid(axis, axis, axis, indexing="ij"), -1).reshape(-1, 3)
    n = len(index)
    objects = torch.arange(num_objects).repeat_interleave(n)
    values = _evaluate(fn, index.repeat(num_objects, 1), objects, resolution, chunk)
    return values.reshape(num_objects, resolution + 1, resolution + 1, resolution + 1), n * num_objects


def _active_cells(values: torch.Tensor, level: float) -> torch.Tensor:
    """Cells whose 8 corners do not all agree about `level`.

    values: (B, n+1, n+1, n+1) -> (B, n, n, n) bool.
    """
    inside = (values > level).float().unsqueeze(1)
    corners_inside = F.avg_pool3d(inside, kernel_size=2, stride=1)
    mixed = (corners_inside > 0) & (corners_inside < 1)
    return mixed.squeeze(1)


def fine_points_of_cells(cells: torch.Tensor) -> torch.Tensor:
    """The points of the twice finer grid that lie in (the closure of) the marked cells.

    cells: (B, n, n, n) bool -> (B, 2n+1, 2n+1, 2n+1) bool. Separable: along each axis, an odd
    fine index lies inside one coarse cell and an even one on the face of the two around it.
    """
    mask = cells
    for axis in (1, 2, 3):
        n = mask.shape[axis]
        shape = list(mask.shape)
        shape[axis] = 2 * n + 1
        out = mask.new_zeros(shape)
        odd, even = [slice(None)] * 4, [slice(None)] * 4
        odd[axis], even[axis] = slice(1, 2 * n, 2), slice(0, 2 * n + 1, 2)
        out[tuple(odd)] = mask
        faces = out[tuple(even)]  # a view: (..., n + 1, ...) along `axis`
        faces.narrow(axis, 0, n).logical_or_(mask)
        faces.narrow(axis, 1, n).logical_or_(mask)
        mask = out
    return mask


def fine_points_of_cells_reference(cells: torch.Tensor) -> torch.Tensor:
    """Nearest upsampling to fine cells, then any of a point's 8 cells; the oracle for the above."""
    fine_cells = F.interpolate(cells.float().unsqueeze(1), scale_factor=2, mode="nearest")
    return F.max_pool3d(fine_cells, kernel_size=2, stride=1, padding=1).squeeze(1) > 0


def mise_grid(
    fn: OccupancyFn,
    num_objects: int,
    resolution0: int = 32,
    upsampling_steps: int = 2,
    threshold: float = 0.5,
    chunk: int = 262_144,
) -> tuple[torch.Tensor, int]:
    """MISE: resolution0 * 2**upsampling_steps cells per side, evaluated where the surface is.

    -> (logits (num_objects, R+1, R+1, R+1) with R = resolution0 * 2**upsampling_steps, number of
    queries evaluated).
    """
    level = logit(threshold)
    values, queries = dense_grid(fn, num_objects, resolution0, chunk)
    resolution = resolution0
    for _ in range(upsampling_steps):
        active = _active_cells(values, level)
        resolution *= 2
        # Nearest, not trilinear: in a cell left unrefined every corner lies on one side of the level,
        # so both give each point the same side, hence the same cells to refine and the same mesh
        # topology, and nearest is 3x faster (a 129^3 grid per object). Even points land exactly
        # on their coarse values.
        values = F.interpolate(values.unsqueeze(1), size=(resolution + 1,) * 3, mode="nearest").squeeze(1)
        need = fine_points_of_cells(active)
        # Points already known from the coarser grid (even indices) keep their exact values.
        need[:, ::2, ::2, ::2] = False
        where = need.nonzero()
        if len(where):
            values[where[:, 0], where[:, 1], where[:, 2], where[:, 3]] = _evaluate(fn, where[:, 1:], where[:, 0], resolution, chunk)
        queries += len(where)
    return values, queries


def _surface_cells(inside: np.ndarray) -> np.ndarray:
    """marching_cubes' mask of the cells the surface crosses: (n, n, n) bool grid -> (n, n, n) bool,
    True at the far corner (largest indices) of each cell whose corners disagree, the corner
    skimage reads a cell's mask at.

    Skipping the other cells leaves the mesh unchanged and made marching cubes 2x faster on an
    analytic shape at 128^3: a surface crosses a few percent of the cells.
    """
    any_in, all_in = inside, inside
    for axis in range(3):
        lo, hi = [slice(None)] * 3, [slice(None)] * 3
        lo[axis], hi[axis] = slice(None, -1), slice(1, None)
        any_in = any_in[tuple(lo)] | any_in[tuple(hi)]
        all_in = all_in[tuple(lo)] & all_in[tuple(hi)]
    mask = np.zeros_like(inside)
    mask[1:, 1:, 1:] = any_in & ~all_in
    return mask


def _bounding_slices(mask: np.ndarray) -> tuple[slice, slice, slice]:
    """The points of the cells a _surface_cells mask marks: marching cubes walks every cell it is
    given, masked or not, so it gets this crop. A cell's mask sits at its far corner, hence the
    point below the first marked one."""
    slices = []
    for axis in range(3):
        marked = np.flatnonzero(mask.any(axis=tuple(a for a in range(3) if a != axis)))
        slices.append(slice(int(marked[0]) - 1, int(marked[-1]) + 1))
    return tuple(slices)


def grid_to_mesh(values: np.ndarray | torch.Tensor, threshold: float = 0.5) -> trimesh.Trimesh:
    """Marching cubes on one logit grid (R+1, R+1, R+1) over [-0.55, 0.55]^3 -> canonical mesh.

    The grid is padded with 'outside' so that surfaces reaching the border close; an empty or full
    grid gives an empty mesh.
    """
    values = np.asarray(values, dtype=np.float32)
    level = logit(threshold)
    resolution = values.shape[0] - 1
    padded = np.pad(values, 1, constant_values=level - 1e3)
    if not (padded.max() > level > padded.min()):
        return trimesh.Trimesh()
    # Lewiner's marching cubes shares vertices between cells, so its mesh is watertight as it comes.
    # Merging coincident vertices (trimesh's process) collapsed its rare zero-area triangles into
    # open edges.
    mask = _surface_cells(padded > level)
    crop = _bounding_slices(mask)
    verts, faces, _, _ = marching_cubes(padded[crop], level=level, mask=mask[crop])
    verts = (verts + [c.start for c in crop] - 1) * (2 * QUERY_BOUND / resolution) - QUERY_BOUND
    # skimage orients faces for increasing values outward; occupancy grows inward, so flip.
    return trimesh.Trimesh(verts, faces[:, ::-1], process=False)


# The 8 corners of a cell as offsets from its first one, (8, 3).
_CORNERS = torch.tensor([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)])
# Logits from the level within which a coarse cell is looked into although its corners agree: a part
# (or a gap) thinner than the coarse cells shows there as corners close to the level (tracked_grid).
TRACKING_BAND = 2.0
# Objects extract_meshes gives tracked_grid at a time: its bookkeeping grows with them (a room of 7
# objects at 128^3 peaked at 791 MB RSS with 2, 940 MB with 4; MISE 632 MB).
TRACKED_OBJECTS = 2


def _distinct(index: torch.Tensor, flag: torch.Tensor) -> torch.Tensor:
    """The distinct values of `index` (int64, into a flat grid) in increasing order. flag: a
    zeroed bool scratch grid of that size, left zeroed: marking it beats sorting for big batches."""
    if 16 * len(index) < len(flag):
        return torch.unique(index)
    flag[index] = True
    out = flag.nonzero().squeeze(1)
    flag[out] = False
    return out


def _evaluate_flat(fn: OccupancyFn, values: torch.Tensor, known: torch.Tensor, points: torch.Tensor,
                   chunk: int) -> None:
    """fn at the flat indices `points` ((Q,) int64) of the (B, R+1, R+1, R+1) grid `values`,
    written into it and marked in `known`."""
    size = values.shape[1]
    objects, rest = points // size**3, points % size**3
    index = torch.stack([rest // (size * size), rest // size % size, rest % size], 1)
    values.view(-1)[points] = _evaluate(fn, index, objects, size - 1, chunk)
    known.view(-1)[points] = True


def _track_surface(fn: OccupancyFn, values: torch.Tensor, known: torch.Tensor, level: float, chunk: int) -> int:
    """Evaluate, in place, the unknown corners of each cell that the values cross, until every
    crossed cell has all its corners known. -> queries.

    values: (B, R+1, R+1, R+1) float32 logits, estimates where `known` (same shape, bool) is False.
    A surface may leave the cells that were refined: a point on the face of an unrefined cell can
    turn out on the other side of the level, and the surface is followed into that cell too.
    grid_to_mesh pads the grid with 'outside', so an inside point on the grid's border is a corner
    of a crossed cell as well: those are evaluated first.
    """
    size = values.shape[1]
    cells = torch.zeros_like(known)  # True at the first corner of each cell
    cells[:, :-1, :-1, :-1] = True
    flat_values, flat_known, flat_cells = values.view(-1), known.view(-1), cells.view(-1)
    offsets = (_CORNERS * torch.tensor([size * size, size, 1])).sum(1)  # (8,)
    flag = torch.zeros_like(flat_known)
    border = torch.ones_like(known)
    border[:, 1:-1, 1:-1, 1:-1] = False
    points = (border & (values > level) & ~known).view(-1).nonzero().squeeze(1)
    _evaluate_flat(fn, values, known, points, chunk)
    queries = len(points)
    # The first pass takes the cells the estimates cross, found on the whole grid at once.
    pending = F.pad(_active_cells(values, level), (0, 1, 0, 1, 0, 1)).view(-1).nonzero().squeeze(1)
    pending = _distinct(torch.cat([pending, _cells_of(points, offsets, flat_cells)]), flag)
    while len(pending):
        corners = pending.unsqueeze(1) + offsets  # (C, 8)
        inside = flat_values[corners] > level
        corners = corners[inside.any(1) & ~inside.all(1)]
        points = corners[~flat_known[corners]]
        if not len(points):
            break
        points = _distinct(points, flag)
        _evaluate_flat(fn, values, known, points, chunk)
        queries += len(points)
        # Only cells with a corner just evaluated can have changed.
        pending = _distinct(_cells_of(points, offsets, flat_cells), flag)
    return queries


def _cells_of(points: torch.Tensor, offsets: torch.Tensor, cells: torch.Tensor) -> torch.Tensor:
    """The cells (flat first corners, with repeats) that have one of `points` (Q,) as a corner.
    A point minus an offset that wraps into another row or object lands on index R of some axis,
    which starts no cell (`cells` False there)."""
    touched = (points.unsqueeze(1) - offsets).reshape(-1)
    touched = touched[touched >= 0]
    return touched[cells[touched]]


def tracked_grid(
    fn: OccupancyFn,
    num_objects: int,
    resolution0: int = 16,
    upsampling_steps: int = 3,
    threshold: float = 0.5,
    band: float = TRACKING_BAND,
    chunk: int = 262_144,
) -> tuple[torch.Tensor, int]:
    """MISE that follows the surface: each step evaluates only the points of the finer grid that
    the surface needs, and looks into cells a thin part may pass through. -> as mise_grid.

    Each step fills the finer grid with trilinear estimates from the coarser one, evaluates the
    corners of the fine cells the estimates cross, then follows the surface: every fine cell that the
    values so far show crossed gets its unknown corners evaluated, until each crossed cell has all
    its corners known. Marching cubes reads crossed cells alone, so a mesh is cut from evaluated
    values only; the estimates decide nothing but which cells are looked at. At every step but the
    last (at the single step when upsampling_steps is 1), a coarse cell whose corners agree but come
    within `band` logits of the level (a thin part, or a thin gap, may pass between them) gets one
    query at its centre, and is followed from there if that crosses.
    On the shipped weights' fields that is fewer queries than mise_grid from a grid twice as fine,
    and a mesh closer to the dense grid's (docs/results/mesh.md).
    """
    level = logit(threshold)
    values, queries = dense_grid(fn, num_objects, resolution0, chunk)
    known = torch.ones_like(values, dtype=torch.bool)
    for step in range(upsampling_steps):
        near = None  # cells whose corners agree but come within the band of the level
        if band > 0 and (step < upsampling_steps - 1 or upsampling_steps == 1):
            grid = values.unsqueeze(1)
            corner_max = F.max_pool3d(grid, kernel_size=2, stride=1).squeeze(1)
            corner_min = -F.max_pool3d(-grid, kernel_size=2, stride=1).squeeze(1)
            outside, inside = corner_max <= level, corner_min > level
            near = (outside & (corner_max > level - band)) | (inside & (corner_min < level + band))
        size = 2 * values.shape[1] - 1
        values = F.interpolate(values.unsqueeze(1), size=(size,) * 3, mode="trilinear", align_corners=True).squeeze(1)
        coarse_known, known = known, torch.zeros_like(values, dtype=torch.bool)
        known[:, ::2, ::2, ::2] = coarse_known
        if near is not None:
            b, i, j, k = near.nonzero().unbind(1)
            centres = ((b * size + 2 * i + 1) * size + 2 * j + 1) * size + 2 * k + 1
            _evaluate_flat(fn, values, known, centres, chunk)
            queries += len(centres)
        queries += _track_surface(fn, values, known, level, chunk)
    return values, queries


def extract_meshes(
    fn: OccupancyFn,
    num_objects: int,
    resolution0: int = 32,
    upsampling_steps: int = 2,
    threshold: float = 0.5,
    timer: StageTimer = NO_TIMER,
    method: str = "mise",
) -> tuple[list[trimesh.Trimesh], int]:
    """Canonical-frame meshes of `num_objects` occupancy fields on the grid of resolution0 *
    2**upsampling_steps cells; -> (meshes, queries). method: "mise" (Occupancy Networks', the
    paper's) from resolution0, or "tracked" (tracked_grid) from a grid half as fine.
    timer: gets the stages "decoder queries" and "marching cubes", and the count of queries."""
    if method not in MESH_EXTRACTIONS:
        raise ValueError(f"unknown mesh extraction {method!r}")
    if method == "tracked" and resolution0 % 2:
        raise ValueError(f"tracked extraction starts from resolution0 / 2; resolution0 must be even, got {resolution0}")
    with timer.stage("decoder queries"):
        if method == "tracked":
            # A few objects at a time (TRACKED_OBJECTS): the bookkeeping grows with them.
            grids, queries = [], 0
            for start in range(0, num_objects, TRACKED_OBJECTS):
                n = min(TRACKED_OBJECTS, num_objects - start)
                grid, q = tracked_grid(lambda p, o, start=start: fn(p, o + start), n, resolution0 // 2,
                                       upsampling_steps + 1, threshold)
                grids.append(grid)
                queries += q
            values = torch.cat(grids)
        else:
            values, queries = mise_grid(fn, num_objects, resolution0, upsampling_steps, threshold)
    timer.count("decoder queries", queries)
    with timer.stage("marching cubes"):
        return [grid_to_mesh(v, threshold) for v in values.numpy()], queries
