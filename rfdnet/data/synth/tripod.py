"""A terrestrial laser scanner on a tripod: panoramas from a few stations, registered into one cloud.

Like a Leica BLK360 or a FARO Focus surveying a room: 2-4 stations on the free floor at tripod
height, each sweeping the full 360 degrees of azimuth and -60..+90 degrees of elevation (the tripod
hides the rest). Range noise is millimetres, growing a little with range. A return is lost at
grazing incidence, and where too little light comes back (a dark or far surface). Registration
software then evens the merged stations on a voxel grid, one point per cell, as the point cloud is
sampled to `num_points`: density no longer falls with the distance to the scanner.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
import trimesh

from rfdnet.data.synth.scanner import first_hits, merge_meshes, spread_on_floor


@dataclass
class TripodConfig:
    stations: tuple[int, int] = (2, 4)               # scan positions per room, fewest and most
    height: tuple[float, float] = (1.2, 1.7)         # scanner head above the floor, metres
    elevation: tuple[float, float] = (-60.0, 90.0)   # degrees from the horizon; the tripod hides below
    step: float = 0.25                               # degrees between rays, azimuth and elevation
    min_range: float = 0.3                           # metres; nearer returns are lost
    max_range: float = 15.0                          # an indoor survey's reach (BLK360: 0.6-60 m)
    # Range sigma(d) = a + b d metres: 2 mm near, 4 mm at 10 m (BLK360's stated accuracy at 10 m).
    noise: tuple[float, float] = (0.002, 0.0002)
    # Incidence angle, degrees from the surface normal: dropout rises from 0 to 1 between the two.
    grazing: tuple[float, float] = (70.0, 89.0)
    albedo: tuple[float, float] = (0.05, 0.9)        # reflectance per surface: black leather to white paint
    # A 10% albedo surface faced square-on at this range returns half the time; light falls as 1/d^2.
    dark_range: float = 10.0
    voxel: float = 0.015                             # metres; registration keeps one point per cell
    wall_margin: float = 0.5                         # tripod legs stand clear of walls and furniture


def tripod_stations(
    is_free: Callable[[np.ndarray, float], np.ndarray],
    bounds: np.ndarray,
    rng: np.random.Generator,
    config: TripodConfig = TripodConfig(),
) -> np.ndarray:
    """Scanner positions (S, 3): spread over the free floor (farthest-point), at tripod height.

    is_free: ((N, 2), margin) -> (N,) bool, where the tripod may stand; bounds: (2, 2) floor corners.
    Raises ValueError when no free floor is found.
    """
    count = int(rng.integers(config.stations[0], config.stations[1] + 1))
    xy, _ = spread_on_floor(is_free, bounds, rng, count, config.wall_margin)
    return np.column_stack([xy, rng.uniform(*config.height, size=len(xy))])


def panorama_directions(config: TripodConfig = TripodConfig()) -> np.ndarray:
    """Unit ray directions (A*E, 3) of one station's sweep, azimuth-major, on a `config.step` grid."""
    step = np.deg2rad(config.step)
    lo, hi = np.deg2rad(config.elevation)
    azimuth = (np.arange(int(round(2 * np.pi / step))) + 0.5) * step
    elevation = lo + (np.arange(max(1, int(np.floor((hi - lo) / step)))) + 0.5) * step
    az, el = np.meshgrid(azimuth, elevation, indexing="ij")
    return np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], axis=-1).reshape(-1, 3)


def range_sigma(distance: np.ndarray, config: TripodConfig = TripodConfig()) -> np.ndarray:
    """Standard deviation of the range noise, metres, at `distance` metres."""
    a, b = config.noise
    return a + b * np.asarray(distance)


def keep_probability(distance: np.ndarray, cos_incidence: np.ndarray, albedo: np.ndarray,
                     config: TripodConfig = TripodConfig()) -> np.ndarray:
    """Chance that a return comes back, (N,) from (N,) each: lost towards grazing incidence, and
    when the light returned (albedo cos / d^2) is weak; half is kept at a 10% albedo at dark_range."""
    angle = np.degrees(np.arccos(np.clip(cos_incidence, 0.0, 1.0)))
    g0, g1 = config.grazing
    grazing = 1.0 - np.clip((angle - g0) / (g1 - g0), 0.0, 1.0)
    signal = albedo * cos_incidence / np.maximum(distance, 1e-6) ** 2
    half = 0.1 / config.dark_range ** 2
    return grazing * (1.0 - np.exp2(-signal / half))


def even_density(points: np.ndarray, voxel: float, rng: np.random.Generator) -> np.ndarray:
    """Indices (K,) of one point, drawn at random, in each `voxel`-sized cell that holds any of
    `points` (N, 3); cells are those of the points as float32, the precision they are written in."""
    cells = np.floor(points.astype(np.float32).astype(np.float64) / voxel).astype(np.int64)
    cells -= cells.min(axis=0)
    span = cells.max(axis=0) + 1
    key = (cells[:, 0] * span[1] + cells[:, 1]) * span[2] + cells[:, 2]
    order = rng.permutation(len(points))
    _, first = np.unique(key[order], return_index=True)
    return order[first]


def scan_tripod(
    meshes: list[trimesh.Trimesh],
    mesh_labels: np.ndarray,
    stations: np.ndarray,
    rng: np.random.Generator,
    num_points: int = 80_000,
    config: TripodConfig = TripodConfig(),
) -> tuple[np.ndarray, np.ndarray]:
    """Scan `meshes` from every station (S, 3), register, even the density, sample `num_points`.

    mesh_labels: (L,) int, the label each mesh's points get (-1 for background) ->
    points (num_points, 3) float32, labels (num_points,) int32. Each mesh gets its own albedo.
    Every point is within max_range of a station; points are drawn without replacement from the
    evened cloud (with replacement only when it has fewer cells than needed). Raises ValueError
    when no return comes back.
    """
    if len(mesh_labels) != len(meshes):
        raise ValueError(f"{len(meshes)} meshes but {len(mesh_labels)} labels")
    scene, face_mesh = merge_meshes(meshes, np.arange(len(meshes)))
    albedo = rng.uniform(*config.albedo, size=len(meshes))[face_mesh]
    face_labels = np.asarray(mesh_labels, dtype=np.int64)[face_mesh]
    directions = panorama_directions(config)
    points, labels = [], []
    for station in np.asarray(stations, dtype=np.float64).reshape(-1, 3):
        origins = np.broadcast_to(station, directions.shape)
        hit, tri, distance = first_hits(scene, origins, directions, config.min_range, config.max_range)
        cos = np.abs(np.einsum("ij,ij->i", scene.face_normals[tri], directions[hit]))
        kept = rng.random(len(hit)) < keep_probability(distance, cos, albedo[tri], config)
        hit, tri, distance = hit[kept], tri[kept], distance[kept]
        measured = distance + rng.normal(0.0, 1.0, len(hit)) * range_sigma(distance, config)
        inside = (measured >= config.min_range) & (measured <= config.max_range)  # what the scanner reports
        points.append(station + directions[hit[inside]] * measured[inside, None])
        labels.append(face_labels[tri[inside]])
    cloud, cloud_labels = np.concatenate(points), np.concatenate(labels)
    if len(cloud) == 0:
        raise ValueError("the scan saw nothing: no return came back within range")
    cells = even_density(cloud, config.voxel, rng)
    pick = cells[rng.choice(len(cells), size=num_points, replace=len(cells) < num_points)]
    return cloud[pick].astype(np.float32), cloud_labels[pick].astype(np.int32)
