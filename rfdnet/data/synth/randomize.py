"""Domain randomization: per-room draws of what a model must not come to depend on.

A model trained on one generator learns its habits: the proportions of its furniture, the noise
of its one camera and where its rooms put things. `rfdnet synth --randomize` varies all three per
room. Shapes are stretched per axis
and warped (tapered and leaned) by a map of space that is one-to-one and keeps orientation, so a
watertight mesh stays watertight and every occupancy label stays true after the same map; the
walking camera's noise, outliers, range, height, pitch and number of views are drawn per room;
so are how crowded a room is and how many of its floor objects leave their class's rule (a table
or a cabinet anywhere, at any heading), and, where a recipe asks (`rfdnet synth --randomize
FILE.yaml`), how large the room is and which sensor scans it. The "scatter" rule (largest first,
every object loose, small rooms packed full) stays a rule no randomized room is made by, even where
the drawn crowding reaches its.

The camera draws apply to the walk and to the fused sensor's frames; the tripod keeps its own.
The draws come from their own stream, seeded by (seed, room), so a dataset without randomization
keeps its bytes and a randomized one is as reproducible as any other.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import trimesh
import trimesh.remesh

from rfdnet.config import read_config
from rfdnet.data.scene import ShapeSamples
from rfdnet.errors import InputError
from rfdnet.geometry.transforms import QUERY_BOUND
from rfdnet.data.synth.room import RoomConfig
from rfdnet.data.synth.scanner import ScannerConfig
from rfdnet.data.synth.sources import ObjectShape, ShapeSource

# Longest edge before the warp, canonical units: the bend a flat face misses is below
# taper * MAX_EDGE^2 / 4 = 0.6 mm on a 1 m object.
MAX_EDGE = 0.08


@dataclass
class RandomizeConfig:
    # Shapes
    stretch: float = 0.25                       # each box side times a log-uniform factor in [1/1.25, 1.25]
    taper: float = 0.4                          # x (y) scaled by 1 + t z, t in [-0.4, 0.4]: 0.8..1.2 top to bottom
    lean: float = 0.15                          # x (y) shifted by l (z + 0.5), l in [-0.15, 0.15]
    # The walking camera (ScannerConfig); ranges, drawn per room
    noise_scale: tuple[float, float] = (0.5, 3.0)        # log-uniform factor on the depth noise
    outlier_fraction: tuple[float, float] = (0.0, 0.012)
    views: tuple[int, int] = (16, 60)
    max_range: tuple[float, float] = (3.0, 6.0)           # metres
    eye_height: tuple[float, float] = (0.9, 1.8)          # the lower end of a 0.4 m band
    pitch_low: tuple[float, float] = (-55.0, -25.0)       # degrees; the upper end stays -10
    aimed: tuple[float, float] = (0.2, 0.9)
    # The layout (RoomConfig under the "walls" rule); ranges, drawn per room
    loose: tuple[float, float] = (0.0, 0.5)               # chance a floor object leaves its rule
    area_per_object: tuple[float, float] = (1.5, 3.5)     # m^2 of floor per object (walls: 2.5)
    room_scale: tuple[float, float] = (1.0, 1.0)          # the room's side range times this factor
    # The sensor: the chance that a room of the walking camera is scanned by the tripod instead
    tripod_share: float = 0.0

    def __post_init__(self) -> None:
        if not 0.0 <= self.tripod_share <= 1.0:
            raise InputError(f"randomize: tripod_share is a chance in [0, 1], got {self.tripod_share}")
        if not (0.0 <= self.stretch and 0.0 <= self.taper < 2.0 and 0.0 <= self.lean):
            raise InputError("randomize: stretch and lean must be >= 0 and taper in [0, 2) (the warp stays one-to-one)")
        # Each range (low, high) with low <= high; ranges drawn log-uniformly or counted must be > 0.
        for name, low_bound in (("noise_scale", 0.0), ("outlier_fraction", None), ("views", 0), ("max_range", 0.0),
                                ("eye_height", None), ("pitch_low", None), ("aimed", None), ("loose", None),
                                ("area_per_object", 0.0), ("room_scale", 0.0)):
            low, high = getattr(self, name)
            if not low <= high or (low_bound is not None and not low > low_bound):
                bound = f", both > {low_bound}" if low_bound is not None else ""
                raise InputError(f"randomize: {name} must be a range [low, high] with low <= high{bound}, "
                                 f"got {[low, high]}")
        for name in ("outlier_fraction", "aimed", "loose"):
            if not (0.0 <= getattr(self, name)[0] and getattr(self, name)[1] <= 1.0):
                raise InputError(f"randomize: {name} must lie in [0, 1], got {list(getattr(self, name))}")

    @property
    def warps_shapes(self) -> bool:
        return bool(self.stretch or self.taper or self.lean)


# Fields added after the first randomized datasets: recorded in meta.json only when set, and drawn
# only when set, so those datasets keep their bytes.
LATER_FIELDS = {"room_scale": (1.0, 1.0), "tripod_share": 0.0}


def load_randomize_config(path: str) -> RandomizeConfig:
    """The RandomizeConfig of a YAML file of its fields (unknown keys and bad values: InputError)."""
    return read_config(RandomizeConfig, path)


def randomize_rng(seed: int, index: int) -> np.random.Generator:
    """Room `index`'s randomization stream, apart from the room's own (dataset.scene_rng)."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(2, index)))


def warp_points(points: np.ndarray, taper: np.ndarray, lean: np.ndarray) -> np.ndarray:
    """The shape warp. points: (N, 3) canonical frame; taper, lean: (2,) for x and y -> (N, 3).

    x' = x (1 + taper_x z) + lean_x (z + 1/2), likewise y; z is kept. With |taper| < 2 the map
    is one-to-one with a positive Jacobian (det = (1 + taper_x z)(1 + taper_y z) on z in
    [-1/2, 1/2] and a little beyond), so insides stay inside and winding is kept.
    """
    z = points[:, 2:3]
    xy = points[:, :2] * (1.0 + taper[None] * z) + lean[None] * (z + 0.5)
    return np.concatenate([xy, z], axis=1)


def deform_shape(shape: ObjectShape, rng: np.random.Generator, config: RandomizeConfig) -> ObjectShape:
    """`shape` warped, refitted to the unit box, and stretched per axis (a new ObjectShape)."""
    taper = rng.uniform(-config.taper, config.taper, 2)
    lean = rng.uniform(-config.lean, config.lean, 2)
    stretch = np.exp(rng.uniform(-np.log1p(config.stretch), np.log1p(config.stretch), 3))
    # Faces stay flat while the taper bends them: short edges keep the mesh within ~1 mm of the warp.
    vertices, faces = shape.mesh.vertices, shape.mesh.faces
    if np.any(taper):
        vertices, faces = trimesh.remesh.subdivide_to_size(vertices, faces, MAX_EDGE, max_iter=12)
    vertices = warp_points(np.asarray(vertices, dtype=np.float64), taper, lean)
    low, high = vertices.min(axis=0), vertices.max(axis=0)
    centre, extent = (low + high) / 2, np.maximum(high - low, 1e-9)

    def refit(points: np.ndarray) -> np.ndarray:
        """(N, 3) canonical -> warped and refitted to fill [-0.5, 0.5]^3 again."""
        return (warp_points(np.asarray(points, dtype=np.float64), taper, lean) - centre) / extent

    mesh = trimesh.Trimesh((vertices - centre) / extent, faces, process=False)
    samples = None
    if shape.samples is not None:
        queries = refit(shape.samples.points)
        inside = np.all(np.abs(queries) <= QUERY_BOUND, axis=1)
        samples = ShapeSamples(points=queries[inside].astype(np.float32),
                               occupancies=np.asarray(shape.samples.occupancies)[inside],
                               surface=refit(shape.samples.surface).astype(np.float32))
    # The box keeps the object's size where the warp kept the extent; the stretch varies proportions.
    size = np.asarray(shape.size, dtype=np.float64) * extent * stretch
    return replace(shape, mesh=mesh, size=size, samples=samples)


class RandomizedSource:
    """Every shape of `source`, deformed by draws from `rng` (a room's randomize_rng)."""

    def __init__(self, source: ShapeSource, rng: np.random.Generator, config: RandomizeConfig):
        self.source, self.rng, self.config = source, rng, config

    def draw(self, class_id: int, rng: np.random.Generator) -> ObjectShape:
        return deform_shape(self.source.draw(class_id, rng), self.rng, self.config)

    def draw_distractor(self, rng: np.random.Generator) -> ObjectShape:
        return deform_shape(self.source.draw_distractor(rng), self.rng, self.config)


def draw_scanner(base: ScannerConfig, rng: np.random.Generator, config: RandomizeConfig) -> ScannerConfig:
    """A walking camera for one room: `base` with its noise, range, height, pitch and views drawn."""
    scale = float(np.exp(rng.uniform(*np.log(config.noise_scale))))
    a, b, c = base.noise
    eye = float(rng.uniform(*config.eye_height))
    return replace(
        base,
        noise=(a * scale, b * scale, c),
        outlier_fraction=float(rng.uniform(*config.outlier_fraction)),
        views=int(rng.integers(config.views[0], config.views[1] + 1)),
        max_range=float(rng.uniform(*config.max_range)),
        eye_height=(eye, eye + 0.4),
        pitch=(float(rng.uniform(*config.pitch_low)), base.pitch[1]),
        aimed=float(rng.uniform(*config.aimed)),
    )


def draw_room(base: RoomConfig, rng: np.random.Generator, config: RandomizeConfig) -> RoomConfig:
    """A "walls" room for one room: `base` with its crowding, its share of loose objects and (where
    room_scale is a range) its size drawn; another rule is returned as it is."""
    if base.layout != "walls":
        return base
    room = replace(base, loose=float(rng.uniform(*config.loose)),
                   area_per_object=float(rng.uniform(*config.area_per_object)))
    if config.room_scale != LATER_FIELDS["room_scale"]:
        scale = float(rng.uniform(*config.room_scale))
        room = replace(room, side=(base.side[0] * scale, base.side[1] * scale))
    return room


def draw_sensor(base: str, rng: np.random.Generator, config: RandomizeConfig) -> str:
    """The sensor of one room: the tripod with chance tripod_share where `base` is the walk."""
    if base != "walk" or config.tripod_share == 0.0:
        return base
    return "tripod" if rng.random() < config.tripod_share else base
