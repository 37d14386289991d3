"""A virtual depth camera carried through a room: ray-cast views fused into one labelled scan.

Views are pinhole depth images taken at human height along a walk through the free floor, looking
around and slightly down. Rays stop at the first surface they hit, so occlusion is that of a real
scan: faces against walls, floor under tables and the far sides of objects stay unseen, and near
surfaces collect more points than far ones. Depth noise grows with distance as a Kinect's does
(Nguyen et al. 2012), and a few flying pixels become background outliers.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import fpsample
import numpy as np
import trimesh
import trimesh.ray


@dataclass
class ScannerConfig:
    views: int = 40                                  # depth images per scan
    width: int = 160                                 # rays per image row
    height: int = 120                                # rays per image column
    fov: tuple[float, float] = (60.0, 45.0)          # horizontal, vertical field of view, degrees
    min_range: float = 0.4                           # metres; nearer returns are lost, as on a Kinect
    max_range: float = 4.5
    # Axial noise sigma(d) = a + b (d - c)^2 metres (Nguyen et al. 2012): ~2 mm at 1 m, ~2.6 cm at 4 m.
    noise: tuple[float, float, float] = (0.0012, 0.0019, 0.4)
    outlier_fraction: float = 0.003                  # flying pixels, labelled background
    eye_height: tuple[float, float] = (1.3, 1.7)     # metres above the floor
    pitch: tuple[float, float] = (-35.0, -10.0)      # degrees below the horizon
    turns: tuple[float, float] = (1.5, 2.5)          # full turns the camera sweeps over the walk
    aimed: float = 0.6                               # share of views pointed at a target object
    aim_jitter: float = 12.0                         # degrees of wobble around an aimed direction
    waypoints: int = 6                               # corners of the walk
    wall_margin: float = 0.3                         # how close to walls and furniture a person walks


@dataclass
class Trajectory:
    """Camera poses: positions (V, 3) scene frame, yaw (V,) about +Z from +X, pitch (V,) up from
    the horizon, radians."""

    positions: np.ndarray
    yaw: np.ndarray
    pitch: np.ndarray

    def __len__(self) -> int:
        return len(self.positions)


def look_at(positions: np.ndarray, target: np.ndarray) -> Trajectory:
    """Cameras at `positions` (V, 3) all looking at `target` (3,)."""
    positions = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    delta = np.asarray(target, dtype=np.float64) - positions
    yaw = np.arctan2(delta[:, 1], delta[:, 0])
    pitch = np.arctan2(delta[:, 2], np.linalg.norm(delta[:, :2], axis=1))
    return Trajectory(positions, yaw, pitch)


def walk_trajectory(
    is_free: Callable[[np.ndarray, float], np.ndarray],
    bounds: np.ndarray,
    rng: np.random.Generator,
    config: ScannerConfig = ScannerConfig(),
    targets: np.ndarray | None = None,
) -> Trajectory:
    """A person walking between free waypoints, turning round as they go, camera at eye height;
    most views aim at the `targets` (T, 3) the way someone scanning points the camera at furniture.

    is_free: ((N, 2), margin) -> (N,) bool, where a person may stand `margin` clear of walls and
    furniture (`config.wall_margin`, less in a crowded room); bounds: (2, 2) min and max corner of
    the floor. Waypoints spread over the free floor; where a leg crosses furniture, the poses on it
    stand at the nearest waypoint instead (only the poses matter to the scan). Raises ValueError
    when no free floor is found.
    """
    waypoints, margin = spread_on_floor(is_free, bounds, rng, config.waypoints, config.wall_margin)
    path = _tour(waypoints)
    legs = np.linalg.norm(np.diff(path, axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(legs)])
    s = (np.arange(config.views) + 0.5) / config.views * max(arc[-1], 1e-9)
    xy = np.stack([np.interp(s, arc, path[:, 0]), np.interp(s, arc, path[:, 1])], axis=1)
    off = ~is_free(xy, margin)  # poses in the middle of a jump: stand at the nearest waypoint instead
    if off.any():
        nearest = np.argmin(np.abs(s[off, None] - arc[None]), axis=1)
        xy[off] = path[nearest]

    t = np.arange(config.views) / max(config.views, 1)
    turns = rng.uniform(*config.turns) * rng.choice([-1.0, 1.0])
    yaw = rng.uniform(-np.pi, np.pi) + 2 * np.pi * turns * t + rng.normal(0.0, 0.2, config.views)
    pitch = np.deg2rad(rng.uniform(*config.pitch, size=config.views))
    z = rng.uniform(*config.eye_height) + rng.normal(0.0, 0.03, config.views)
    positions = np.column_stack([xy, z])
    if targets is not None and len(targets):
        _aim(positions, yaw, pitch, np.asarray(targets, dtype=np.float64), rng, config)
    return Trajectory(positions, yaw, pitch)


def spread_on_floor(
    is_free: Callable[[np.ndarray, float], np.ndarray],
    bounds: np.ndarray,
    rng: np.random.Generator,
    count: int,
    margin: float,
) -> tuple[np.ndarray, float]:
    """Up to `count` farthest-point spots (K, 2) on the free floor, `margin` clear of walls and
    furniture where possible (else half of it, else none), and the margin they keep.

    is_free and bounds as for walk_trajectory. Raises ValueError when no free floor is found.
    """
    samples = rng.uniform(bounds[0], bounds[1], size=(2048, 2))
    for margin in (margin, margin / 2, 0.0):
        candidates = samples[is_free(samples, margin)]
        if len(candidates):
            break
    else:
        raise ValueError("no free floor to stand on")
    count = min(count, len(candidates))
    return candidates[fpsample.fps_sampling(candidates, count, start_idx=int(rng.integers(len(candidates))))], margin


def _aim(positions: np.ndarray, yaw: np.ndarray, pitch: np.ndarray, targets: np.ndarray,
         rng: np.random.Generator, config: ScannerConfig) -> None:
    """Point a share of the views, in place, at targets in range, the least looked-at first."""
    looks = np.zeros(len(targets))
    jitter = np.deg2rad(config.aim_jitter)
    lo, hi = np.deg2rad(config.pitch[0]) - 0.35, np.deg2rad(config.pitch[1])  # down to ~55 degrees
    for v in np.flatnonzero(rng.random(len(positions)) < config.aimed):
        delta = targets - positions[v]
        reach = np.linalg.norm(delta[:, :2], axis=1)
        near = reach < 0.8 * config.max_range
        if not near.any():
            continue
        # Least looked-at among the targets in range; ties go to the nearer one.
        score = np.where(near, looks * 100 + reach, np.inf)
        t = int(np.argmin(score))
        looks[t] += 1
        yaw[v] = np.arctan2(delta[t, 1], delta[t, 0]) + rng.normal(0.0, jitter)
        pitch[v] = np.clip(np.arctan2(delta[t, 2], reach[t]) + rng.normal(0.0, jitter), lo, hi)


def _tour(points: np.ndarray) -> np.ndarray:
    """Visit order of waypoints: nearest neighbour first, from the first. (K, 2) -> (K, 2)"""
    order, left = [0], list(range(1, len(points)))
    while left:
        step = np.linalg.norm(points[left] - points[order[-1]], axis=1)
        order.append(left.pop(int(np.argmin(step))))
    return points[order]


def camera_axes(trajectory: Trajectory) -> np.ndarray:
    """Camera axes of every view, (V, 3, 3): rows forward, right, up in the scene frame."""
    yaw, pitch = trajectory.yaw, trajectory.pitch
    forward = np.stack([np.cos(pitch) * np.cos(yaw), np.cos(pitch) * np.sin(yaw), np.sin(pitch)], -1)
    right = np.stack([np.sin(yaw), -np.cos(yaw), np.zeros_like(yaw)], -1)
    up = np.cross(right, forward)
    return np.stack([forward, right, up], axis=1)


def camera_rays(trajectory: Trajectory, config: ScannerConfig = ScannerConfig()) -> tuple[np.ndarray, np.ndarray]:
    """Pinhole rays through the pixel centres of every view.

    -> origins (V*H*W, 3), unit directions (V*H*W, 3), view-major then row-major, first row on top.
    """
    half_w, half_h = np.tan(np.deg2rad(np.asarray(config.fov)) / 2)
    u = ((np.arange(config.width) + 0.5) / config.width * 2 - 1) * half_w
    v = (1 - (np.arange(config.height) + 0.5) / config.height * 2) * half_h
    uu, vv = np.meshgrid(u, v)  # (H, W)
    # Camera frame: x forward, y right, z up; unit rays there, then one rotation per view.
    local = np.stack([np.ones_like(uu), uu, vv], axis=-1).reshape(-1, 3)
    local /= np.linalg.norm(local, axis=1, keepdims=True)
    directions = (local @ camera_axes(trajectory)).reshape(-1, 3)
    origins = np.repeat(trajectory.positions, len(local), axis=0)
    return origins, directions


def depth_sigma(depth: np.ndarray, config: ScannerConfig = ScannerConfig()) -> np.ndarray:
    """Standard deviation of the depth noise, metres, at `depth` metres."""
    a, b, c = config.noise
    return a + b * (np.asarray(depth) - c) ** 2


def merge_meshes(meshes: list[trimesh.Trimesh], mesh_labels: np.ndarray) -> tuple[trimesh.Trimesh, np.ndarray]:
    """All `meshes` as one mesh to cast rays at, and the label (F,) int64 of each of its faces.

    mesh_labels: (L,) int, one per mesh (-1 for background).
    """
    mesh_labels = np.asarray(mesh_labels, dtype=np.int64)
    if len(mesh_labels) != len(meshes):
        raise ValueError(f"{len(meshes)} meshes but {len(mesh_labels)} labels")
    scene = trimesh.Trimesh(
        np.concatenate([m.vertices for m in meshes]),
        np.concatenate([m.faces + off for m, off in zip(meshes, np.cumsum([0] + [len(m.vertices) for m in meshes]))]),
        process=False,
    )
    return scene, np.repeat(mesh_labels, [len(m.faces) for m in meshes])


def first_hits(
    scene: trimesh.Trimesh, origins: np.ndarray, directions: np.ndarray, min_range: float, max_range: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where rays first meet `scene`, Embree ray casting.

    origins, directions: (R, 3), unit directions -> ray indices (H,), the triangle each hit (H,) and
    its distance along the ray (H,) float64, for the rays that hit within [min_range, max_range].
    """
    if not trimesh.ray.has_embree:
        raise RuntimeError("the scanner needs Embree ray casting: pip install embreex")
    from trimesh.ray.ray_pyembree import RayMeshIntersector

    triangles = RayMeshIntersector(scene).intersects_first(origins, directions)
    hit = np.flatnonzero(triangles >= 0)
    tri = triangles[hit]
    # Distance to the hit triangle's plane along the ray: t = n.(v0 - o) / n.d
    normals = scene.face_normals[tri]
    facing = np.einsum("ij,ij->i", normals, directions[hit])
    along = np.einsum("ij,ij->i", normals, scene.triangles[tri, 0] - origins[hit])
    ok = np.abs(facing) > 1e-9
    depth = np.where(ok, along / np.where(ok, facing, 1.0), 0.0)
    keep = ok & (depth >= min_range) & (depth <= max_range)
    return hit[keep], tri[keep], depth[keep]


def scan_room(
    meshes: list[trimesh.Trimesh],
    mesh_labels: np.ndarray,
    trajectory: Trajectory,
    rng: np.random.Generator,
    num_points: int = 80_000,
    config: ScannerConfig = ScannerConfig(),
) -> tuple[np.ndarray, np.ndarray]:
    """Scan `meshes` from every pose of `trajectory`, fuse the views, sample `num_points` points.

    mesh_labels: (L,) int, the label each mesh's points get (-1 for background) ->
    points (num_points, 3) float32, labels (num_points,) int32. Points are drawn from the fused
    returns without replacement (with replacement only when there are fewer returns than needed),
    so surfaces near the camera path stay denser, as in a real scan; each drawn return gets its
    own depth noise; outliers are labelled -1. Raises ValueError when no ray hits anything.
    """
    scene, face_labels = merge_meshes(meshes, mesh_labels)
    origins, directions = camera_rays(trajectory, config)
    hit, tri, depth = first_hits(scene, origins, directions, config.min_range, config.max_range)
    if len(hit) == 0:
        raise ValueError("the scan saw nothing: no ray hit a surface within range")

    num_outliers = int(round(config.outlier_fraction * num_points))
    num_surface = num_points - num_outliers
    pick = rng.choice(len(hit), size=num_surface, replace=len(hit) < num_surface)
    noisy = depth[pick] + rng.normal(0.0, 1.0, num_surface) * depth_sigma(depth[pick], config)
    points = origins[hit[pick]] + directions[hit[pick]] * noisy[:, None]
    labels = face_labels[tri[pick]]

    # Flying pixels: returns at a random depth in front of what a random ray hit.
    rays = rng.integers(len(hit), size=num_outliers)
    spread = rng.uniform(config.min_range, np.maximum(depth[rays], config.min_range))
    outliers = origins[hit[rays]] + directions[hit[rays]] * spread[:, None]
    points = np.concatenate([points, outliers])
    labels = np.concatenate([labels, np.full(num_outliers, -1)])
    order = rng.permutation(num_points)
    return points[order].astype(np.float32), labels[order].astype(np.int32)


def depth_images(
    meshes: list[trimesh.Trimesh],
    mesh_labels: np.ndarray,
    trajectory: Trajectory,
    rng: np.random.Generator,
    config: ScannerConfig = ScannerConfig(),
) -> tuple[np.ndarray, np.ndarray]:
    """The views of `trajectory` as noisy depth images, every pixel rather than a sample of them.

    -> ranges (V, H, W) float64, metres along each pixel's ray (camera_rays order), NaN where no
    return came back; labels (V, H, W) int32 of the mesh each return lies on, flying pixels -1.
    Noise and flying pixels as scan_room gives its drawn returns.
    """
    scene, face_labels = merge_meshes(meshes, mesh_labels)
    origins, directions = camera_rays(trajectory, config)
    hit, tri, depth = first_hits(scene, origins, directions, config.min_range, config.max_range)
    ranges = np.full(len(origins), np.nan)
    labels = np.full(len(origins), -1, dtype=np.int32)
    ranges[hit] = depth + rng.normal(0.0, 1.0, len(hit)) * depth_sigma(depth, config)
    labels[hit] = face_labels[tri]
    flying = hit[rng.random(len(hit)) < config.outlier_fraction]
    ranges[flying] = rng.uniform(config.min_range, np.maximum(ranges[flying], config.min_range))
    labels[flying] = -1
    shape = (len(trajectory), config.height, config.width)
    return ranges.reshape(shape), labels.reshape(shape)
