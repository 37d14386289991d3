"""A ScanNet-like scan: the walk's depth frames fused into a TSDF volume, and the fused mesh's vertices.

ScanNet's input point cloud is the vertices of a mesh reconstructed from many depth frames
(`*_vh_clean_2.ply`), not the raw returns. So here: every pixel of the walk scanner's noisy depth
images is integrated into a truncated signed distance volume (KinectFusion, Newcombe et al. 2011:
projective distance per frame, clipped to the truncation band, weighted running average), marching
cubes extracts the zero level, and the vertices become the scan, each labelled as the raw return
nearest to it. Noise averages out over the frames and fine detail (thin legs, sharp edges) is
smoothed away, as in ScanNet's meshes; density follows the voxel grid, not the distance walked.

Only voxels within the truncation band of some return are stored, so memory follows the surface
area rather than the room volume, and each frame updates them in chunks.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree
from skimage.measure import marching_cubes

from rfdnet.data.synth.scanner import ScannerConfig, Trajectory, camera_axes, camera_rays, depth_images


BLOCK = 8          # cells per side of the blocks that frustum culling tests
CHUNK = 1 << 20    # cells projected into a frame at once: bounds the working memory


@dataclass
class FusedConfig:
    voxel: float = 0.02        # TSDF cell, metres: vh_clean_2 vertices lie a few cm apart
    truncation: float = 3.5    # band half-width in voxels (KinectFusion's mu): wider than the depth noise
    # Pieces of the mesh with fewer vertices are dropped, as a cleaned reconstruction drops
    # floaters (flying pixels no other frame carved); 100 vertices at 2 cm: a patch of ~20 x 20 cm.
    min_component: int = 100


@dataclass
class TSDFVolume:
    """A sparse TSDF grid: the stored voxels' indices (K, 3) int32 into a grid whose cell (0, 0, 0)
    is centred at `origin` (3,), their truncated signed distance (K,) float32 in [-1, 1] (units of
    the truncation band, positive in front of the surface) and weight (K,) float32 (0: unseen)."""

    origin: np.ndarray
    voxel: float
    truncation: float
    cells: np.ndarray
    tsdf: np.ndarray
    weight: np.ndarray


def band_cells(points: np.ndarray, origins: np.ndarray, origin: np.ndarray, voxel: float,
               truncation: float) -> np.ndarray:
    """The grid cells (K, 3) int32, sorted, that rays cross within `truncation` voxels of their return.

    points: (N, 3) returns; origins: (N, 3) where their rays start; origin: (3,) the centre of cell
    (0, 0, 0), at least the band below every return.
    """
    directions = points - origins
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    span = np.ceil((points.max(axis=0) - origin) / voxel + truncation + 2).astype(np.int64)
    marked = np.zeros(int(np.prod(span)), dtype=bool)  # a byte per cell of the returns' bounding box
    at = ((points - origin) / voxel).astype(np.float32)  # in cells
    directions = directions.astype(np.float32)
    for t in np.arange(-truncation, truncation + 1e-9, 0.5):  # half-cell steps along each ray
        ijk = np.rint(at + np.float32(t) * directions).astype(np.int64)
        marked[(ijk[:, 0] * span[1] + ijk[:, 1]) * span[2] + ijk[:, 2]] = True
    keys = np.flatnonzero(marked)
    return np.stack([keys // (span[1] * span[2]), keys // span[2] % span[1], keys % span[2]], axis=1).astype(np.int32)


def returns(ranges: np.ndarray, trajectory: Trajectory,
            camera: ScannerConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The returns of depth images (V, H, W) -> points (N, 3), their rays' origins (N, 3), and
    which pixels (V*H*W,) they come from."""
    origins, directions = camera_rays(trajectory, camera)
    flat = ranges.reshape(-1)
    seen = np.isfinite(flat)
    return origins[seen] + directions[seen] * flat[seen, None], origins[seen], seen


def integrate(ranges: np.ndarray, trajectory: Trajectory, camera: ScannerConfig,
              config: FusedConfig = FusedConfig()) -> TSDFVolume:
    """Fuse depth images into a TSDF volume.

    ranges: (V, H, W) metres along each pixel's ray (scanner.camera_rays order), NaN without a
    return. Each frame updates every stored voxel in front of its camera that projects onto a pixel
    with a return and lies no more than the band behind it: d = min(1, (range - |x - o|) / band),
    averaged with weight 1 per frame.
    """
    points, origins, _ = returns(ranges, trajectory, camera)
    if not len(points):
        raise ValueError("no depth pixel to fuse")
    band = config.truncation * config.voxel
    origin = np.floor(points.min(axis=0) / config.voxel) * config.voxel - band
    cells = band_cells(points, origins, origin, config.voxel, config.truncation)
    centres = (origin + cells * config.voxel).astype(np.float32)
    tsdf = np.zeros(len(cells), dtype=np.float32)
    weight = np.zeros(len(cells), dtype=np.float32)

    # Cells in blocks of BLOCK^3: a frame projects only the cells of blocks its frustum may reach.
    block = (cells // BLOCK).astype(np.int64)
    span = block.max(axis=0) + 1
    block_key = (block[:, 0] * span[1] + block[:, 1]) * span[2] + block[:, 2]
    order = np.argsort(block_key, kind="stable")
    cells, centres, block_key = cells[order], centres[order], block_key[order]
    starts = np.flatnonzero(np.r_[True, block_key[1:] != block_key[:-1]])
    counts = np.diff(np.r_[starts, len(cells)])
    block_centres = np.add.reduceat(centres, starts) / counts[:, None]
    radius = np.sqrt(3) * BLOCK * config.voxel

    half_w, half_h = np.tan(np.deg2rad(np.asarray(camera.fov)) / 2)
    sides = np.array([[half_w, -1, 0], [half_w, 1, 0], [half_h, 0, -1], [half_h, 0, 1]], dtype=np.float32)
    sides /= np.linalg.norm(sides, axis=1, keepdims=True)  # inward normals of the frustum's side planes
    axes = camera_axes(trajectory).astype(np.float32)
    positions = trajectory.positions.astype(np.float32)
    for view, image in enumerate(ranges.astype(np.float32)):
        if not np.isfinite(image).any():
            continue
        local = (block_centres - positions[view]) @ axes[view].T
        reach = np.nanmax(image) + band + radius
        near = np.all(local @ sides.T >= -radius, axis=1) & (np.linalg.norm(local, axis=1) <= reach)
        lengths = counts[near]
        visible = np.repeat(starts[near] - np.cumsum(lengths) + lengths, lengths) + np.arange(lengths.sum())
        for start in range(0, len(visible), CHUNK):
            part = visible[start:start + CHUNK]
            rel = centres[part] - positions[view]
            # forward, right, up; written out, as numpy's (N, 3) @ (3, 3) is many times slower
            x, y, z = (rel[:, 0] * a[0] + rel[:, 1] * a[1] + rel[:, 2] * a[2] for a in axes[view])
            front = x > 1e-3
            x = np.where(front, x, 1.0)
            col = np.floor((y / x / half_w + 1) / 2 * camera.width).astype(np.int64)
            row = np.floor((1 - z / x / half_h) / 2 * camera.height).astype(np.int64)
            inside = np.flatnonzero(front & (col >= 0) & (col < camera.width) & (row >= 0) & (row < camera.height))
            sdf = (image[row[inside], col[inside]] - np.linalg.norm(rel[inside], axis=1)) / band
            update = np.isfinite(sdf) & (sdf >= -1.0)
            index, sdf = part[inside[update]], np.minimum(sdf[update], 1.0)
            w = weight[index]
            tsdf[index] = (tsdf[index] * w + sdf) / (w + 1.0)
            weight[index] = w + 1.0
    return TSDFVolume(origin, config.voxel, config.truncation, cells, tsdf, weight)


def extract_surface(volume: TSDFVolume) -> tuple[np.ndarray, np.ndarray]:
    """The zero level of the TSDF by marching cubes -> vertices (M, 3) float64, faces (F, 3) int64.

    Only edges between two seen voxels carry vertices, so the edge of the band behind a surface,
    where seen voxels meet unseen ones, makes no false surface.
    """
    seen = volume.weight > 0
    cells = volume.cells[seen]
    if not len(cells):
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)
    lo = cells.min(axis=0)
    shape = tuple(cells.max(axis=0) - lo + 2)  # one unseen layer beyond the last seen cell
    dense = np.ones(shape, dtype=np.float32)
    known = np.zeros(shape, dtype=bool)
    index = tuple((cells - lo).T)
    dense[index], known[index] = volume.tsdf[seen], True
    if min(shape) < 2 or dense.min() > 0:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)
    vertices, faces, _, _ = marching_cubes(dense, level=0.0)
    ends = [tuple(np.clip(f(vertices).astype(np.int64), 0, np.array(shape) - 1).T) for f in (np.floor, np.ceil)]
    return keep_vertices(volume.origin + (vertices + lo) * volume.voxel, faces, known[ends[0]] & known[ends[1]])


def keep_vertices(vertices: np.ndarray, faces: np.ndarray, keep: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The mesh (V, 3), (F, 3) with only the vertices where `keep` (V,) and the faces among them
    -> vertices (M, 3) float64, faces (F', 3) int64 renumbered."""
    faces = faces[keep[faces].all(axis=1)]
    return vertices[keep].astype(np.float64), (np.cumsum(keep) - 1)[faces].astype(np.int64)


def large_components(faces: np.ndarray, num_vertices: int, least: int) -> np.ndarray:
    """Which vertices (V,) bool belong to a connected piece of the mesh with at least `least`
    vertices. faces: (F, 3) vertex indices."""
    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    graph = coo_matrix((np.ones(len(edges), dtype=np.int8), (edges[:, 0], edges[:, 1])), shape=(num_vertices,) * 2)
    _, piece = connected_components(graph, directed=False)
    return np.bincount(piece)[piece] >= least


def fuse(ranges: np.ndarray, trajectory: Trajectory, camera: ScannerConfig,
         config: FusedConfig = FusedConfig()) -> tuple[np.ndarray, np.ndarray]:
    """Depth images (V, H, W) as integrate takes them -> the fused mesh, cleaned of small pieces:
    vertices (M, 3) float64, faces (F, 3) int64."""
    vertices, faces = extract_surface(integrate(ranges, trajectory, camera, config))
    return keep_vertices(vertices, faces, large_components(faces, len(vertices), config.min_component))


def scan_fused(
    meshes: list[trimesh.Trimesh],
    mesh_labels: np.ndarray,
    trajectory: Trajectory,
    rng: np.random.Generator,
    num_points: int = 80_000,
    camera: ScannerConfig = ScannerConfig(),
    config: FusedConfig = FusedConfig(),
) -> tuple[np.ndarray, np.ndarray]:
    """Depth frames of `meshes` along `trajectory`, fused; `num_points` vertices of the fused mesh.

    mesh_labels: (L,) int, the label each mesh's points get (-1 for background) ->
    points (num_points, 3) float32, labels (num_points,) int32: each vertex takes the label of the
    nearest raw return. Vertices are drawn without replacement (with replacement when the mesh has
    fewer). Raises ValueError when nothing is seen or nothing is fused.
    """
    ranges, labels = depth_images(meshes, mesh_labels, trajectory, rng, camera)
    if not np.isfinite(ranges).any():
        raise ValueError("the scan saw nothing: no ray hit a surface within range")
    vertices, _ = fuse(ranges, trajectory, camera, config)
    if not len(vertices):
        raise ValueError("the fused volume holds no surface")
    pick = rng.choice(len(vertices), size=num_points, replace=len(vertices) < num_points)
    raw, _, seen = returns(ranges, trajectory, camera)
    _, nearest = cKDTree(raw).query(vertices[pick])
    return vertices[pick].astype(np.float32), labels.reshape(-1)[seen][nearest].astype(np.int32)
