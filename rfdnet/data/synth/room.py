"""Procedural rooms: a floor, walls with openings, and furniture placed the way people place it.

Rectangular and L-shaped rooms; objects stand on the floor (or on a table or cabinet) without
touching each other: bookshelves, cabinets, bathtubs and most sofas stand with their back to a wall,
chairs face tables and desks, displays stand on tables and cabinets, trash bins hug walls and
corners. Distractors (class -1) make the detector tell furniture from other things.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import trimesh

from rfdnet.classes import CLASS_IDS, NUM_CLASSES
from rfdnet.data.synth.sources import ObjectShape, ShapeSource
from rfdnet.geometry.boxes import box_corners
from rfdnet.geometry.transforms import place_mesh, wrap_angle

TABLE, CHAIR, BOOKSHELF, SOFA, TRASH_BIN, CABINET, DISPLAY, BATHTUB = (
    CLASS_IDS[n] for n in ("table", "chair", "bookshelf", "sofa", "trash_bin", "cabinet", "display", "bathtub")
)
_WALL_BACKED = (BATHTUB, BOOKSHELF, CABINET, SOFA, TABLE)  # placed first: they need long free walls
_SUPPORTS = (TABLE, CABINET)  # what displays and small distractors stand on


@dataclass
class RoomConfig:
    side: tuple[float, float] = (3.0, 8.0)            # room extent along x and y, metres
    l_shape_prob: float = 0.35                        # L-shaped rather than rectangular
    min_arm: float = 2.0                              # narrowest arm of an L-shaped room
    wall_height: tuple[float, float] = (2.4, 3.0)
    wall_thickness: tuple[float, float] = (0.1, 0.2)
    doorways: tuple[int, int] = (1, 2)                # openings in the walls, per room
    door_width: tuple[float, float] = (0.8, 1.6)
    door_height: tuple[float, float] = (2.0, 2.2)     # below a lintel
    open_prob: float = 0.3                            # a full-height opening rather than a door
    door_keepout: float = 0.9                         # free floor in front of an opening
    objects: tuple[int, int] = (3, 15)                # objects of the 8 classes per room
    area_per_object: float = 2.5                      # m^2 of floor per object: how crowded rooms get
    distractors: tuple[int, int] = (1, 4)
    clearance: float = 0.05                           # between footprints of floor objects
    wall_gap: tuple[float, float] = (0.01, 0.03)      # between a wall-backed object and its wall
    # Near uniform, so every class is learned: a few more chairs, and displays (some find no free
    # table or cabinet top), make the placed mix balanced (docs/results/synth.md counts it).
    class_weights: tuple[float, ...] = (1.0, 1.15, 1.0, 1.15, 1.0, 1.0, 1.3, 1.0)
    tries: int = 40                                   # candidate poses per object before giving up
    attempts: int = 20                                # fresh rooms before a layout fails
    # How objects are placed: "walls" as people furnish (backs to walls, chairs at tables, square
    # to the room); "scatter" anywhere at any heading, the rule of no room the model trained on.
    layout: str = "walls"
    # Under "walls", the chance that a floor object ignores its class's rule and stands anywhere,
    # square to the room or not (`rfdnet synth --randomize` draws it per room).
    loose: float = 0.0

    def __post_init__(self) -> None:
        if not 0.0 <= self.loose <= 1.0:
            raise ValueError(f"loose is a chance in [0, 1], got {self.loose}")


# The rooms of each rule: "scatter" packs small rooms full of objects in the open and at odd angles.
LAYOUTS: dict[str, RoomConfig] = {
    "walls": RoomConfig(),
    "scatter": RoomConfig(layout="scatter", side=(2.5, 5.0), l_shape_prob=0.2, area_per_object=1.0,
                          distractors=(2, 6), clearance=0.02, door_keepout=0.5, tries=60),
}
LAYOUT_RULES = tuple(LAYOUTS)


@dataclass
class Doorway:
    """An opening in the wall along outline edge `edge`, from `start` to `end` metres along it."""

    edge: int
    start: float
    end: float
    top: float  # height of the lintel; the wall height for a full-height opening


@dataclass
class Room:
    """Floor and walls. outline: (M, 2) counter-clockwise polygon of the inner wall faces;
    bounds: (2, 2) min and max corner; notches: (Q, 5) footprints cut from the bounds (L rooms);
    meshes: floor and wall boxes in the scene frame."""

    outline: np.ndarray
    bounds: np.ndarray
    notches: np.ndarray
    height: float
    doorways: list[Doorway]
    meshes: list[trimesh.Trimesh]

    @property
    def area(self) -> float:
        x, y = self.outline[:, 0], self.outline[:, 1]
        return float(0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))

    def edges(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Outline edges: starts (M, 2), unit directions (M, 2), inward normals (M, 2), lengths (M,)."""
        start = self.outline
        delta = np.roll(self.outline, -1, axis=0) - start
        length = np.linalg.norm(delta, axis=1)
        direction = delta / length[:, None]
        inward = np.stack([-direction[:, 1], direction[:, 0]], axis=1)  # interior is on the left
        return start, direction, inward, length

    def contains(self, xy: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """Which points lie inside the room, at least `margin` from every wall. xy: (N, 2) -> (N,)."""
        xy = np.asarray(xy, dtype=np.float64)
        inside = np.all((xy >= self.bounds[0] + margin) & (xy <= self.bounds[1] - margin), axis=1)
        for notch in self.notches:
            inside &= ~in_footprints(xy, notch[None], margin)[:, 0]
        return inside


@dataclass
class RoomObject:
    """An object in the room: its shape and its box `[cx, cy, cz, dx, dy, dz, heading]`; `support`
    is the index of the object it stands on, -1 for the floor."""

    shape: ObjectShape
    box: np.ndarray
    support: int = -1

    @property
    def class_id(self) -> int:
        return self.shape.class_id

    def scene_mesh(self) -> trimesh.Trimesh:
        """The canonical mesh scaled by the box size, rotated by its heading, moved to its centre."""
        return place_mesh(self.shape.mesh, self.box)


@dataclass
class RoomLayout:
    room: Room
    objects: list[RoomObject] = field(default_factory=list)  # placement order, distractors included

    @property
    def labelled(self) -> list[RoomObject]:
        """Objects of the 8 classes, in the order their instance ids count."""
        return [o for o in self.objects if o.class_id >= 0]

    @property
    def distractors(self) -> list[RoomObject]:
        return [o for o in self.objects if o.class_id < 0]

    def scan_meshes(self) -> tuple[list[trimesh.Trimesh], np.ndarray]:
        """Meshes to scan and their labels (L,): the instance id of each labelled object, -1 for the
        floor, walls and distractors."""
        meshes = list(self.room.meshes)
        labels = [-1] * len(meshes)
        instance = 0
        for obj in self.objects:
            meshes.append(obj.scene_mesh())
            labels.append(instance if obj.class_id >= 0 else -1)
            instance += obj.class_id >= 0
        return meshes, np.asarray(labels, dtype=np.int64)

    def is_free(self, xy: np.ndarray, margin: float) -> np.ndarray:
        """Where a person can stand: inside the room and `margin` clear of walls and floor objects.

        xy: (N, 2) -> (N,) bool.
        """
        free = self.room.contains(xy, margin)
        floor = [o.box[[0, 1, 3, 4, 6]] for o in self.objects if o.support < 0]
        if floor:
            free &= ~in_footprints(xy, np.stack(floor), margin).any(axis=1)
        return free


def in_footprints(xy: np.ndarray, footprints: np.ndarray, margin: float = 0.0) -> np.ndarray:
    """Which points lie in which footprints grown by `margin`.

    xy: (N, 2); footprints: (K, 5) `[cx, cy, dx, dy, heading]` -> (N, K) bool.
    """
    offset = np.asarray(xy, dtype=np.float64)[:, None, :] - footprints[None, :, :2]
    c, s = np.cos(footprints[:, 4]), np.sin(footprints[:, 4])
    local_x = offset[..., 0] * c + offset[..., 1] * s
    local_y = -offset[..., 0] * s + offset[..., 1] * c
    return (np.abs(local_x) <= footprints[:, 2] / 2 + margin) & (np.abs(local_y) <= footprints[:, 3] / 2 + margin)


def footprints_overlap(a: np.ndarray, others: np.ndarray, clearance: float = 0.0) -> np.ndarray:
    """Separating-axis test of oriented rectangles: which of `others` come closer than `clearance`
    to `a` along every axis (an overlap, or a gap too small to walk a hand through).

    a: (5,) `[cx, cy, dx, dy, heading]`; others: (K, 5) -> (K,) bool.
    """
    others = np.asarray(others, dtype=np.float64).reshape(-1, 5)
    corners_a = _footprint_corners(np.asarray(a, dtype=np.float64)[None])[0]  # (4, 2)
    corners_b = _footprint_corners(others)  # (K, 4, 2)
    heading = np.concatenate([np.full(len(others), a[4])[:, None], others[:, 4:5]], axis=1)
    heading = np.concatenate([heading, heading + np.pi / 2], axis=1)  # (K, 4) candidate axes
    axes = np.stack([np.cos(heading), np.sin(heading)], axis=-1)
    proj_a = np.einsum("cd,kad->kac", corners_a, axes)
    proj_b = np.einsum("kcd,kad->kac", corners_b, axes)
    separated = (proj_a.max(-1) + clearance <= proj_b.min(-1)) | (proj_b.max(-1) + clearance <= proj_a.min(-1))
    return ~separated.any(axis=1)


def _footprint_corners(footprints: np.ndarray) -> np.ndarray:
    """(K, 5) -> (K, 4, 2) corners."""
    boxes = np.zeros((len(footprints), 7))
    boxes[:, [0, 1, 3, 4, 6]] = footprints
    boxes[:, 5] = 1.0
    return box_corners(boxes)[:, :4, :2]


def _box_mesh(centre: np.ndarray, extents: np.ndarray, heading: float) -> trimesh.Trimesh:
    transform = trimesh.transformations.rotation_matrix(heading, [0, 0, 1])
    transform[:3, 3] = centre
    return trimesh.creation.box(extents=extents, transform=transform)


def make_room(rng: np.random.Generator, config: RoomConfig = RoomConfig()) -> Room:
    """A rectangular or L-shaped room with walls, openings and a floor, lower corner at the origin."""
    width, depth = rng.uniform(*config.side, size=2)
    notch = None
    if rng.random() < config.l_shape_prob and min(width, depth) >= 2 * config.min_arm:
        nw = rng.uniform(0.3, 1.0) * (width - config.min_arm)
        nd = rng.uniform(0.3, 1.0) * (depth - config.min_arm)
        outline = np.array([[0, 0], [width, 0], [width, depth - nd], [width - nw, depth - nd],
                            [width - nw, depth], [0, depth]])
        notch = np.array([[width - nw, depth - nd], [width, depth]])
    else:
        outline = np.array([[0, 0], [width, 0], [width, depth], [0, depth]])
    # A random quarter turn: the cut corner and the long side point anywhere.
    quarter = rng.integers(4)
    rot = np.array([[0.0, -1.0], [1.0, 0.0]])
    turn = np.linalg.matrix_power(rot, int(quarter))
    outline = outline @ turn.T
    shift = -outline.min(axis=0)
    outline = outline + shift
    bounds = np.stack([outline.min(axis=0), outline.max(axis=0)])
    notches = np.zeros((0, 5))
    if notch is not None:
        corners = notch @ turn.T + shift
        lo, hi = corners.min(axis=0), corners.max(axis=0)
        notches = np.array([[*(lo + hi) / 2, *(hi - lo), 0.0]])

    height = rng.uniform(*config.wall_height)
    thickness = rng.uniform(*config.wall_thickness)
    room = Room(outline=outline, bounds=bounds, notches=notches, height=height, doorways=[], meshes=[])
    room.doorways = _doorways(room, rng, config)
    room.meshes = [_floor_mesh(bounds)] + _wall_meshes(room, thickness)
    return room


def _doorways(room: Room, rng: np.random.Generator, config: RoomConfig) -> list[Doorway]:
    _, _, _, length = room.edges()
    count = rng.integers(config.doorways[0], config.doorways[1] + 1)
    width = rng.uniform(*config.door_width, size=len(length))
    fits = np.flatnonzero(length >= width + 0.6)  # 30 cm of wall either side
    doorways = []
    for edge in rng.permutation(fits)[:count]:
        start = rng.uniform(0.3, length[edge] - width[edge] - 0.3)
        top = room.height if rng.random() < config.open_prob else rng.uniform(*config.door_height)
        doorways.append(Doorway(int(edge), float(start), float(start + width[edge]), float(top)))
    return doorways


def _floor_mesh(bounds: np.ndarray) -> trimesh.Trimesh:
    """A slab with its top at z = 0, reaching a metre past the walls: the floor seen through doors."""
    lo, hi = bounds[0] - 1.0, bounds[1] + 1.0
    centre = np.array([*(lo + hi) / 2, -0.025])
    return _box_mesh(centre, np.array([*(hi - lo), 0.05]), 0.0)


def _wall_meshes(room: Room, thickness: float) -> list[trimesh.Trimesh]:
    """Boxes just outside the outline, cut by the doorways; convex corners are closed by
    extending each wall by its thickness, reflex ones (L rooms) need no extension."""
    start, direction, inward, length = room.edges()
    before = np.roll(direction, 1, axis=0)
    turn = before[:, 0] * direction[:, 1] - before[:, 1] * direction[:, 0]  # > 0: convex vertex at the edge start
    meshes = []
    for i in range(len(start)):
        ext0 = thickness if turn[i] > 0 else 0.0
        ext1 = thickness if turn[(i + 1) % len(start)] > 0 else 0.0
        doors = sorted((d for d in room.doorways if d.edge == i), key=lambda d: d.start)
        pieces, cursor = [], -ext0  # (from, to, bottom) along the edge
        for door in doors:
            pieces.append((cursor, door.start, 0.0))
            if door.top < room.height:
                pieces.append((door.start, door.end, door.top))
            cursor = door.end
        pieces.append((cursor, length[i] + ext1, 0.0))
        heading = float(np.arctan2(direction[i, 1], direction[i, 0]))
        for s0, s1, bottom in pieces:
            if s1 - s0 <= 1e-6:
                continue
            xy = start[i] + direction[i] * (s0 + s1) / 2 - inward[i] * thickness / 2
            centre = np.array([*xy, (bottom + room.height) / 2])
            meshes.append(_box_mesh(centre, np.array([s1 - s0, thickness, room.height - bottom]), heading))
    return meshes


class _Placer:
    """Tries candidate poses against what is already in the room."""

    def __init__(self, room: Room, rng: np.random.Generator, config: RoomConfig):
        self.room, self.rng, self.config = room, rng, config
        self.layout = RoomLayout(room)
        start, direction, inward, length = room.edges()
        keepouts = []
        for door in room.doorways:
            mid = start[door.edge] + direction[door.edge] * (door.start + door.end) / 2
            centre = mid + inward[door.edge] * config.door_keepout / 2
            heading = np.arctan2(direction[door.edge, 1], direction[door.edge, 0])
            keepouts.append([*centre, door.end - door.start, config.door_keepout, heading])
        self.blocked = np.concatenate([room.notches, np.reshape(keepouts, (-1, 5))])
        self.spans = []  # (edge, from, to): stretches of wall between doorways
        for i in range(len(start)):
            cursor = 0.0
            for door in sorted((d for d in room.doorways if d.edge == i), key=lambda d: d.start):
                self.spans.append((i, cursor, door.start))
                cursor = door.end
            self.spans.append((i, cursor, float(length[i])))
        self.tops: dict[int, list[np.ndarray]] = {}  # support index -> footprints on its top
        self._support_meshes: dict[int, trimesh.Trimesh] = {}

    def floor_fits(self, box: np.ndarray) -> bool:
        """Inside the room, out of door openings, `clearance` away from other floor objects."""
        footprint = box[[0, 1, 3, 4, 6]]
        corners = _footprint_corners(footprint[None])[0]
        lo, hi = self.room.bounds
        if np.any(corners < lo - 1e-9) or np.any(corners > hi + 1e-9):
            return False
        if footprints_overlap(footprint, self.blocked).any():  # walls: wall-backed objects keep their own gap
            return False
        floor = [o.box[[0, 1, 3, 4, 6]] for o in self.layout.objects if o.support < 0]
        return not footprints_overlap(footprint, np.reshape(floor, (-1, 5)), self.config.clearance).any()

    def add(self, shape: ObjectShape, box: np.ndarray, support: int = -1) -> int:
        box = box.copy()
        box[6] = wrap_angle(box[6])
        self.layout.objects.append(RoomObject(shape, box.astype(np.float64), support))
        index = len(self.layout.objects) - 1
        if support >= 0:
            self.tops.setdefault(support, []).append(box[[0, 1, 3, 4, 6]])
        return index

    def place_floor(self, shape: ObjectShape, propose) -> int | None:
        """Place with the first pose from `propose() -> (cx, cy, heading) | None` that fits."""
        for _ in range(self.config.tries):
            pose = propose()
            if pose is None:
                continue
            box = np.array([pose[0], pose[1], shape.size[2] / 2, *shape.size, pose[2]], dtype=np.float64)
            if self.floor_fits(box):
                return self.add(shape, box)
        return None

    def against_wall(self, size: np.ndarray, corner: bool = False):
        """A pose with the object's back to a wall, facing into the room (`corner`: at a wall's end)."""
        start, direction, inward, _ = self.room.edges()
        need = size[1] + 2 * self.config.clearance
        spans = [s for s in self.spans if s[2] - s[1] >= need]
        if not spans:
            return None
        weights = np.array([s[2] - s[1] for s in spans])
        edge, lo, hi = spans[self.rng.choice(len(spans), p=weights / weights.sum())]
        lo, hi = lo + need / 2, hi - need / 2
        along = (lo if self.rng.random() < 0.5 else hi) if corner else self.rng.uniform(lo, hi)
        gap = self.rng.uniform(*self.config.wall_gap)
        xy = start[edge] + direction[edge] * along + inward[edge] * (gap + size[0] / 2)
        return xy[0], xy[1], float(np.arctan2(inward[edge, 1], inward[edge, 0]))

    def free_pose(self, aligned: float = 0.75):
        """Anywhere on the floor; mostly square to the walls, as furniture is."""
        lo, hi = self.room.bounds
        xy = self.rng.uniform(lo, hi)
        if self.rng.random() < aligned:
            heading = self.rng.integers(4) * np.pi / 2 + self.rng.normal(0.0, 0.05)
        else:
            heading = self.rng.uniform(-np.pi, np.pi)
        return xy[0], xy[1], heading

    def place_on_top(self, shape: ObjectShape, support: int, facing_front: bool) -> int | None:
        """Stand `shape` on the top surface of object `support`, clear of what already stands there."""
        base = self.layout.objects[support].box
        for _ in range(self.config.tries // 4):
            turn = 0.0 if facing_front else self.rng.integers(4) * np.pi / 2 + self.rng.normal(0.0, 0.15)
            c, s = abs(np.cos(turn)), abs(np.sin(turn))
            reach = base[3:5] / 2 - 0.01 - np.array([c * shape.size[0] + s * shape.size[1],
                                                     s * shape.size[0] + c * shape.size[1]]) / 2
            if np.any(reach < 0):
                continue
            local = self.rng.uniform(-reach, reach)
            if facing_front:  # near the back edge, by the wall the support stands at
                local[0] = -reach[0] + self.rng.uniform(0, 0.3) * reach[0]
            ch, sh = np.cos(base[6]), np.sin(base[6])
            xy = base[:2] + np.array([ch * local[0] - sh * local[1], sh * local[0] + ch * local[1]])
            box = np.array([xy[0], xy[1], 0.0, *shape.size, base[6] + turn])
            taken = np.reshape(self.tops.get(support, []), (-1, 5))
            if footprints_overlap(box[[0, 1, 3, 4, 6]], taken, 0.02).any():
                continue
            top = self._top_under(support, box)
            if top is not None:
                box[2] = top + shape.size[2] / 2
                return self.add(shape, box, support)
        return None

    def _top_under(self, support: int, box: np.ndarray) -> float | None:
        """Height of the support's surface under the footprint of `box`, if it is flat there.

        Rays straight down at the footprint's corners and centre: all must meet the support within
        1 cm of each other (a round table top does not hold a display at its box corner).
        """
        if support not in self._support_meshes:
            self._support_meshes[support] = self.layout.objects[support].scene_mesh()
        corners = _footprint_corners((box[[0, 1, 3, 4, 6]] * [1, 1, 0.95, 0.95, 1])[None])[0]
        probes = np.vstack([corners, box[:2]])
        base = self.layout.objects[support].box
        origins = np.column_stack([probes, np.full(len(probes), base[2] + base[5] / 2 + 0.1)])
        down = np.tile([0.0, 0.0, -1.0], (len(probes), 1))
        hits, rays, _ = self._support_meshes[support].ray.intersects_location(origins, down, multiple_hits=False)
        if len(np.unique(rays)) < len(probes) or np.ptp(hits[:, 2]) > 0.01:
            return None
        return float(hits[:, 2].max())


def _draw_classes(room: Room, rng: np.random.Generator, config: RoomConfig) -> list[int]:
    """Which classes to place: a count that grows with the floor area, classes by `class_weights`."""
    lo, hi = config.objects
    count = int(np.clip(round(room.area / config.area_per_object * rng.uniform(0.7, 1.3)), lo, hi))
    weights = np.asarray(config.class_weights, dtype=np.float64)
    classes = [int(c) for c in rng.choice(NUM_CLASSES, size=count, p=weights / weights.sum())]
    if DISPLAY in classes and not any(c in _SUPPORTS for c in classes):
        classes[classes.index(DISPLAY)] = int(rng.choice(_SUPPORTS))
    return classes


def furnish(room: Room, source: ShapeSource, rng: np.random.Generator, config: RoomConfig = RoomConfig()) -> RoomLayout:
    """Draw objects from `source` and place them in `room` by the rule `config.layout`; objects that
    find no place are left out."""
    if config.layout not in LAYOUT_RULES:
        raise ValueError(f"unknown layout rule {config.layout!r}; one of {', '.join(LAYOUT_RULES)}")
    placer = _Placer(room, rng, config)
    classes = _draw_classes(room, rng, config)
    if config.layout == "scatter":
        return _scatter(placer, source, classes)
    order = sorted(classes, key=lambda c: (_WALL_BACKED.index(c) if c in _WALL_BACKED else len(_WALL_BACKED)))
    tables: list[tuple[int, bool]] = []  # (index, is a desk against a wall)
    supports: list[tuple[int, bool]] = []
    chairs = displays = 0
    for cls in order:
        if cls == CHAIR:
            chairs += 1
            continue
        if cls == DISPLAY:
            displays += 1
            continue
        shape = source.draw(cls, rng)
        propose, wall = _floor_rule(placer, cls, np.asarray(shape.size, dtype=np.float64))
        index = placer.place_floor(shape, propose)
        if index is None:
            continue
        if cls == TABLE:
            tables.append((index, wall))
        if cls in _SUPPORTS:
            supports.append((index, wall))

    _place_chairs(placer, source, rng, chairs, tables)
    for _ in range(displays):
        shape = source.draw(DISPLAY, rng)
        for k in rng.permutation(len(supports)):
            if placer.place_on_top(shape, supports[k][0], facing_front=supports[k][1]) is not None:
                break
    _place_distractors(placer, source, rng, supports)
    return placer.layout


def _scatter(placer: _Placer, source: ShapeSource, classes: list[int]) -> RoomLayout:
    """Every object anywhere on the floor at a near-uniform heading, largest first so that they fit;
    displays on a table or cabinet top where one takes them, else on the floor; distractors too."""
    rng = placer.rng
    shapes = sorted((source.draw(c, rng) for c in classes), key=lambda s: -float(np.prod(s.size[:2])))
    supports: list[int] = []
    for shape in shapes:
        if shape.class_id == DISPLAY and supports and rng.random() < 0.7:
            if any(placer.place_on_top(shape, supports[k], facing_front=False) is not None
                   for k in rng.permutation(len(supports))):
                continue
        index = placer.place_floor(shape, lambda: placer.free_pose(aligned=0.2))
        if index is not None and shape.class_id in _SUPPORTS:
            supports.append(index)
    lo, hi = placer.config.distractors
    for _ in range(rng.integers(lo, hi + 1)):
        shape = source.draw_distractor(rng)
        if supports and shape.size.max() < 0.6 and rng.random() < 0.5:
            if placer.place_on_top(shape, supports[int(rng.integers(len(supports)))], facing_front=False) is not None:
                continue
        placer.place_floor(shape, lambda: placer.free_pose(aligned=0.2))
    return placer.layout


def _floor_rule(placer: _Placer, cls: int, size: np.ndarray):
    """How people place an object of class `cls`: a pose proposer, and whether it backs onto a wall."""
    rng = placer.rng
    if placer.config.loose > 0 and rng.random() < placer.config.loose:  # no draw at 0: rooms keep their bytes
        return (lambda: placer.free_pose(aligned=0.5)), False
    if cls == TRASH_BIN:
        if rng.random() < 0.8:
            return (lambda: placer.against_wall(size, corner=rng.random() < 0.6)), True
        return placer.free_pose, False
    wall = rng.random() < {TABLE: 0.4, SOFA: 0.85}.get(cls, 1.0)
    return ((lambda: placer.against_wall(size)) if wall else placer.free_pose), wall


def _place_chairs(placer: _Placer, source: ShapeSource, rng: np.random.Generator, count: int,
                  tables: list[tuple[int, bool]]) -> None:
    """Chairs facing tables: at the front of desks, along the sides and ends of free tables; chairs
    with no table left go against a wall or stand free."""
    slots = []  # (table index, side angle in the table frame, offset along that side)
    for index, desk in tables:
        dx, dy = placer.layout.objects[index].box[3:5]
        per_side = max(1, int(dy // 0.65))
        offsets = ((np.arange(per_side) + 0.5) / per_side - 0.5) * dy
        sides = [0.0] if desk else [0.0, np.pi]
        slots += [(index, side, off) for side in sides for off in offsets]
        if not desk:
            slots += [(index, side, 0.0) for side in (np.pi / 2, -np.pi / 2) if dx >= 0.5]
    order = list(rng.permutation(len(slots)))
    for _ in range(count):
        shape = source.draw(CHAIR, rng)
        size = np.asarray(shape.size, dtype=np.float64)
        placed = None
        while order and placed is None:
            table, side, offset = slots[order.pop()]
            placed = _chair_at_table(placer, shape, table, side, offset)
        if placed is None:
            wall = rng.random() < 0.5
            placer.place_floor(shape, (lambda: placer.against_wall(size)) if wall else
                               (lambda: placer.free_pose(aligned=0.3)))


def _chair_at_table(placer: _Placer, shape: ObjectShape, table: int, side: float, offset: float) -> int | None:
    base = placer.layout.objects[table].box
    rng = placer.rng
    for _ in range(4):
        reach = (base[3] if abs(np.cos(side)) > 0.5 else base[4]) / 2  # table half-depth on this side
        gap = placer.config.clearance + rng.uniform(0.0, 0.2)
        local = np.array([np.cos(side), np.sin(side)]) * (reach + gap + shape.size[0] / 2)
        local += np.array([-np.sin(side), np.cos(side)]) * (offset + rng.normal(0.0, 0.05))
        ch, sh = np.cos(base[6]), np.sin(base[6])
        xy = base[:2] + np.array([ch * local[0] - sh * local[1], sh * local[0] + ch * local[1]])
        heading = base[6] + side + np.pi + rng.normal(0.0, 0.15)  # facing the table
        box = np.array([xy[0], xy[1], shape.size[2] / 2, *shape.size, heading])
        if placer.floor_fits(box):
            return placer.add(shape, box)
    return None


def _place_distractors(placer: _Placer, source: ShapeSource, rng: np.random.Generator,
                       supports: list[tuple[int, bool]]) -> None:
    """Other things: small ones often on tables and cabinets, large ones against walls."""
    lo, hi = placer.config.distractors
    for _ in range(rng.integers(lo, hi + 1)):
        shape = source.draw_distractor(rng)
        size = np.asarray(shape.size, dtype=np.float64)
        if size.max() < 0.6 and supports and rng.random() < 0.5:
            k = rng.integers(len(supports))
            if placer.place_on_top(shape, supports[k][0], facing_front=False) is not None:
                continue
        large = size[:2].max() > 1.2 or size[2] > 1.4
        if large or rng.random() < 0.5:
            placer.place_floor(shape, lambda: placer.against_wall(size))
        else:
            placer.place_floor(shape, lambda: placer.free_pose(aligned=0.5))


def generate_layout(source: ShapeSource, rng: np.random.Generator, config: RoomConfig = RoomConfig()) -> RoomLayout:
    """A furnished room with at least `config.objects[0]` objects of the 8 classes and floor a
    person can stand on.

    Rooms that come out short are drawn again from the same generator, so the result depends only
    on its state.
    """
    for _ in range(config.attempts):
        layout = furnish(make_room(rng, config), source, rng, config)
        if len(layout.labelled) < config.objects[0]:
            continue
        probe = rng.uniform(layout.room.bounds[0], layout.room.bounds[1], size=(256, 2))
        if layout.is_free(probe, 0.0).any():
            return layout
    raise RuntimeError(f"no room with {config.objects[0]} objects in {config.attempts} attempts")
