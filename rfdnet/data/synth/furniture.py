"""Procedural furniture of the 8 classes, and distractor objects, with exact occupancy samples.

Each builder draws one object in metres in its object frame (forward = +x, the side a person uses;
left = +y; up = +z; standing on z = 0) as a `Solid` of convex parts, and names its sub-type, e.g.
"chair/sled-arms". `object_shape` turns it into an `ObjectShape`: the mesh moved into the canonical
unit box, and occupancy samples labelled by the solid's own half-space tests. Options left None
are drawn from `rng`; tests pass them to force a sub-type.

Parts that belong together overlap by `_E` rather than touching face to face, so the booleans fuse
them into one watertight body. Thin parts stay >= 1.5 cm thick so a depth scanner sees them.
"""

from __future__ import annotations

from typing import TypeVar

import numpy as np

from rfdnet.classes import CLASS_NAMES, REFERENCE_MEAN_SIZES
from rfdnet.data.shape_sampling import sample_shape
from rfdnet.data.synth.csg import ConvexPart, Solid, box, convex, cylinder
from rfdnet.data.synth.sources import ObjectShape

T = TypeVar("T")

_E = 0.004  # overlap between parts that touch, metres
_MIN = 0.015  # thinnest part, metres


def object_shape(solid: Solid, kind: str, class_id: int, rng: np.random.Generator) -> ObjectShape:
    """Canonical mesh, size and (for class_id >= 0) occupancy samples of a solid built in metres."""
    mesh = solid.mesh()
    lo, hi = mesh.bounds
    center, size = (lo + hi) / 2, hi - lo
    mesh.vertices = (mesh.vertices - center) / size
    samples = None
    if class_id >= 0:
        samples = sample_shape(mesh, rng, inside=lambda p: solid.contains(p * size + center))
    return ObjectShape(
        mesh=mesh, size=size.astype(np.float32), samples=samples, class_id=class_id, source="procedural", kind=kind
    )


def make_furniture(class_id: int, rng: np.random.Generator) -> ObjectShape:
    """A random object of class `class_id` (0..7) with occupancy samples."""
    if not 0 <= class_id < len(CLASS_NAMES):
        raise ValueError(f"class_id {class_id} outside 0..{len(CLASS_NAMES) - 1}")
    solid, kind = BUILDERS[class_id](rng)
    return object_shape(solid, kind, class_id, rng)


def make_distractor(rng: np.random.Generator) -> ObjectShape:
    """A random object of none of the 8 classes (class -1, no samples)."""
    solid, kind = build_distractor(rng)
    return object_shape(solid, kind, -1, rng)


class ProceduralSource:
    """The ShapeSource of procedural furniture."""

    def draw(self, class_id: int, rng: np.random.Generator) -> ObjectShape:
        return make_furniture(class_id, rng)

    def draw_distractor(self, rng: np.random.Generator) -> ObjectShape:
        return make_distractor(rng)


# ---------------------------------------------------------------------------------------------
# Small helpers


def _dims(class_id: int, rng: np.random.Generator, spread: float = 0.3) -> np.ndarray:
    """Box lengths around the class reference mean, each axis scaled by U(1 - spread, 1 + spread)."""
    return REFERENCE_MEAN_SIZES[class_id].astype(np.float64) * rng.uniform(1 - spread, 1 + spread, 3)


def _slab(x0: float, x1: float, y0: float, y1: float, z0: float, z1: float) -> ConvexPart:
    """An axis-aligned box from its bounds."""
    return box((x1 - x0, y1 - y0, z1 - z0), ((x0 + x1) / 2, (y0 + y1) / 2, (z0 + z1) / 2))


def _strut(bottom: tuple[float, float, float], top: tuple[float, float, float], wx: float, wy: float) -> ConvexPart:
    """A horizontal wx x wy rectangle swept (sheared, caps kept level) from `bottom` (3,) to `top` (3,)."""
    corners = np.array([[-1, -1], [-1, 1], [1, 1], [1, -1]]) * [wx / 2, wy / 2]
    rings = [np.column_stack([corners + np.asarray(end[:2]), np.full(4, end[2])]) for end in (bottom, top)]
    return convex(np.concatenate(rings))


def _prism(bottom: np.ndarray, top: np.ndarray, z0: float, z1: float) -> ConvexPart:
    """The hull of ring `bottom` (K, 2) at height z0 and ring `top` (L, 2) at height z1."""
    rings = [np.column_stack([ring, np.full(len(ring), zz)]) for ring, zz in ((bottom, z0), (top, z1))]
    return convex(np.concatenate(rings))


def _rounded_ring(hx: float, hy: float, r: float, per_corner: int = 6) -> np.ndarray:
    """A rounded rectangle of half-lengths hx, hy and corner radius r as a ring (4 * per_corner, 2)."""
    r = min(r, hx, hy)
    points = []
    for k, (sx, sy) in enumerate([(1, 1), (-1, 1), (-1, -1), (1, -1)]):
        angles = np.linspace(0, np.pi / 2, per_corner) + k * np.pi / 2
        points.append(np.column_stack([sx * (hx - r) + r * np.cos(angles), sy * (hy - r) + r * np.sin(angles)]))
    return np.concatenate(points)


def _ellipse_ring(rx: float, ry: float, segments: int = 24) -> np.ndarray:
    """An ellipse of semi-axes rx, ry as a ring (segments, 2)."""
    angles = 2 * np.pi * np.arange(segments) / segments
    return np.column_stack([rx * np.cos(angles), ry * np.sin(angles)])


def _leg(round_: bool, x: float, y: float, z0: float, z1: float, w: float) -> ConvexPart:
    """A vertical leg of width w from z0 to z1, round (16 segments) or square."""
    if round_:
        return cylinder(w / 2, z1 - z0, (x, y, (z0 + z1) / 2), segments=16)
    return _slab(x - w / 2, x + w / 2, y - w / 2, y + w / 2, z0, z1)


def _pick(rng: np.random.Generator, value: T | None, choices: list[T], p: list[float] | None = None) -> T:
    """`value` when given, else one of `choices` drawn with probabilities p."""
    if value is not None:
        return value
    return choices[rng.choice(len(choices), p=p)]


# ---------------------------------------------------------------------------------------------
# The 8 classes


def build_table(rng: np.random.Generator, top: str | None = None, base: str | None = None) -> tuple[Solid, str]:
    """Tables: top "rect" | "round" (circular or oval); base "legs" | "pedestal" | "trestle" (rect only)."""
    top = _pick(rng, top, ["rect", "round"], [0.65, 0.35])
    base = _pick(rng, base, ["legs", "pedestal", "trestle"] if top == "rect" else ["legs", "pedestal"])
    if top == "round" and base == "trestle":
        raise ValueError("trestle tables are rectangular")
    x, y, z = _dims(0, rng)
    if top == "round":
        x = rng.uniform(0.6, 1.2)
        y = x if rng.random() < 0.6 else x * rng.uniform(1.15, 1.6)
    t = rng.uniform(0.025, 0.05)
    zt = z - t  # underside of the top
    s = Solid()
    if top == "rect":
        s.add(box((x, y, t), (0, 0, z - t / 2)))
    else:
        s.add(cylinder((x / 2, y / 2), t, (0, 0, z - t / 2), segments=32))
    if base == "legs":
        w = rng.uniform(0.035, 0.07)
        round_legs = rng.random() < 0.4
        if top == "rect":
            inset = rng.uniform(0.02, 0.08)
            lx, ly = x / 2 - inset - w / 2, y / 2 - inset - w / 2
        else:
            lx, ly = 0.55 * x / 2, 0.55 * y / 2
        for sx in (-1, 1):
            for sy in (-1, 1):
                s.add(_leg(round_legs, sx * lx, sy * ly, 0.0, zt + _E, w))
        if top == "rect" and rng.random() < 0.6:
            apron_h, apron_t = rng.uniform(0.06, 0.12), max(_MIN, w / 2)
            for sx in (-1, 1):
                s.add(_slab(sx * lx - apron_t / 2, sx * lx + apron_t / 2, -ly, ly, zt - apron_h, zt + _E))
                s.add(_slab(-lx, lx, sx * ly - apron_t / 2, sx * ly + apron_t / 2, zt - apron_h, zt + _E))
    elif base == "pedestal":
        r = rng.uniform(0.04, 0.08)
        foot = min(x, y) * rng.uniform(0.3, 0.4)
        foot_t = rng.uniform(0.03, 0.05)
        columns = [0.0] if top == "round" or y < 1.3 else [-y / 4, y / 4]
        cross = rng.random() < 0.5
        for cy in columns:
            s.add(cylinder(r, zt + _E - foot_t / 2, (0, cy, (zt + _E + foot_t / 2) / 2), segments=20))
            if cross:
                for yaw in (np.pi / 4, -np.pi / 4):
                    s.add(box((2 * foot, 0.06, foot_t), (0, cy, foot_t / 2), yaw=yaw))
            else:
                s.add(cylinder(foot, foot_t, (0, cy, foot_t / 2), segments=24, radius_top=foot * 0.8))
            s.add(cylinder(r * 1.8, 0.03, (0, cy, zt - 0.015 + _E), segments=20))  # plate under the top
    else:  # trestle
        w = rng.uniform(0.04, 0.07)
        ty = y / 2 - rng.uniform(0.08, 0.2)
        foot_h, cleat_h = rng.uniform(0.04, 0.07), rng.uniform(0.04, 0.06)
        foot_x = x * rng.uniform(0.7, 0.9) / 2
        post_x = x * rng.uniform(0.15, 0.3) / 2
        for sy in (-1, 1):
            s.add(_slab(-foot_x, foot_x, sy * ty - w / 2 - 0.01, sy * ty + w / 2 + 0.01, 0.0, foot_h))
            s.add(_slab(-foot_x, foot_x, sy * ty - w / 2, sy * ty + w / 2, zt - cleat_h, zt + _E))
            s.add(_slab(-post_x, post_x, sy * ty - w / 2, sy * ty + w / 2, foot_h - _E, zt - cleat_h + _E))
        stretch_z = rng.uniform(0.25, 0.5) * zt
        s.add(_slab(-0.02, 0.02, -ty, ty, stretch_z - 0.04, stretch_z + 0.04))
    return s, f"table/{top}-{base}"


def build_chair(
    rng: np.random.Generator, base: str | None = None, arms: bool | None = None, slats: bool | None = None
) -> tuple[Solid, str]:
    """Chairs: base "legs" | "pedestal" (star base on casters) | "sled"; with or without arms;
    a solid or slatted back at -x, the seat front at +x."""
    base = _pick(rng, base, ["legs", "pedestal", "sled"], [0.5, 0.25, 0.25])
    arms = bool(_pick(rng, arms, [False, True], [0.6, 0.4]))
    slats = bool(_pick(rng, slats, [False, True]))
    x, y, z = _dims(1, rng, 0.25)
    h = float(np.clip(rng.uniform(0.40, 0.50), 0.45 * z, 0.62 * z))  # seat top
    st = rng.uniform(0.03, 0.07)
    bt = rng.uniform(0.025, 0.06)
    lean = rng.uniform(0.0, 0.12)  # the back's top is this much behind its bottom
    xb0 = -x / 2 + lean + bt / 2  # back centre at the seat
    xb1 = -x / 2 + bt / 2  # back centre at the top

    def back_x(zz: float) -> float:
        return xb0 + (zz - (h - st)) / (z - (h - st)) * (xb1 - xb0)

    s = Solid()
    seat_x0 = xb0 - bt / 2
    s.add(_slab(seat_x0, x / 2, -y / 2, y / 2, h - st, h))
    z_back0 = h - st / 2
    if slats:
        post = max(bt, 0.025)
        rail = rng.uniform(0.05, 0.1)
        py = y / 2 - post / 2 - (0.0 if arms else rng.uniform(0.0, 0.03))
        for sy in (-1, 1):
            s.add(_strut((back_x(z_back0), sy * py, z_back0), (xb1, sy * py, z), bt, post))
        s.add(_strut((back_x(z - rail), 0, z - rail), (xb1, 0, z), bt, 2 * py))
        n = int(rng.integers(3, 7))
        if rng.random() < 0.6:  # vertical slats
            sw = rng.uniform(0.02, 0.04)
            for yy in np.linspace(-py, py, n + 2)[1:-1]:
                s.add(_strut((back_x(h - _E), yy, h - _E), (back_x(z - rail + _E), yy, z - rail + _E), bt * 0.7, sw))
        else:  # horizontal rails between the posts
            rh = rng.uniform(0.025, 0.05)
            for zz in np.linspace(h, z - rail, min(n, 4) + 1)[1:-1]:
                za, zb = zz - rh / 2, zz + rh / 2
                s.add(_strut((back_x(za), 0, za), (back_x(zb), 0, zb), bt * 0.7, 2 * py))
    else:
        wy = y if arms else y - 2 * rng.uniform(0.0, 0.04)
        s.add(_strut((xb0, 0, z_back0), (xb1, 0, z), bt, wy))

    aw = rng.uniform(0.04, 0.07)
    ha = h + rng.uniform(0.18, 0.25)  # armrest top
    ay = y / 2 - aw / 2
    if arms:
        arm_x0 = back_x(ha) - bt / 2
        for sy in (-1, 1):
            s.add(_slab(arm_x0, x / 2 - 0.01, sy * ay - aw / 2, sy * ay + aw / 2, ha - 0.03, ha))
            if base != "sled":  # a sled's front upright carries the arm
                post = min(aw, 0.035)
                px = x / 2 - 0.05
                s.add(_slab(px - post, px, sy * ay - post / 2, sy * ay + post / 2, h - _E, ha - 0.03 + _E))

    if base == "legs":
        w = rng.uniform(0.025, 0.05)
        round_legs = rng.random() < 0.4
        inset = rng.uniform(0.0, 0.03)
        lxs = (seat_x0 + inset + w / 2, x / 2 - inset - w / 2)
        ly = y / 2 - inset - w / 2
        for lx in lxs:
            for sy in (-1, 1):
                s.add(_leg(round_legs, lx, sy * ly, 0.0, h - st + _E, w))
        if rng.random() < 0.5:  # side stretchers
            sz = rng.uniform(0.12, 0.2)
            for sy in (-1, 1):
                s.add(_slab(lxs[0], lxs[1], sy * ly - 0.01, sy * ly + 0.01, sz - 0.012, sz + 0.012))
    elif base == "pedestal":
        caster_h = rng.uniform(0.04, 0.06)
        foot_t = 0.03
        reach = min(x, y) / 2 * rng.uniform(0.85, 1.0)
        xc = (seat_x0 + x / 2) / 2  # under the seat's middle
        offset = rng.uniform(0, 2 * np.pi / 5)
        for k in range(5):
            a = offset + 2 * np.pi * k / 5
            d = np.array([np.cos(a), np.sin(a)])
            mid = d * reach / 2
            s.add(box((reach, 0.04, foot_t), (xc + mid[0], mid[1], caster_h + foot_t / 2), yaw=a))
            end = d * (reach - 0.025)
            s.add(cylinder(0.02, caster_h + _E, (xc + end[0], end[1], (caster_h + _E) / 2), segments=12))
        s.add(cylinder(0.05, foot_t + 0.01, (xc, 0, caster_h + foot_t / 2), segments=16))
        s.add(cylinder(rng.uniform(0.022, 0.035), h - st - caster_h, (xc, 0, (h - st + caster_h) / 2), segments=16))
        s.add(_slab(xc - 0.1, xc + 0.1, -0.1, 0.1, h - st - 0.05, h - st + _E))  # tilt mechanism
    else:  # sled: two floor runners and a tube frame
        w = rng.uniform(0.02, 0.03)
        ry = y / 2 - w / 2
        fx, bx = x / 2 - 0.04, seat_x0 + 0.04
        front_top = ha - 0.015 if arms else h - st + _E  # into the armrest, or into the seat
        for sy in (-1, 1):
            s.add(_slab(bx - w / 2, fx + w / 2, sy * ry - w / 2, sy * ry + w / 2, 0.0, w))
            s.add(_slab(fx - w / 2, fx + w / 2, sy * ry - w / 2, sy * ry + w / 2, w - _E, front_top))
            s.add(_slab(bx - w / 2, bx + w / 2, sy * ry - w / 2, sy * ry + w / 2, w - _E, h - st + _E))
    kind = f"chair/{base}" + ("-arms" if arms else "") + ("-slats" if slats else "")
    return s, kind


def build_bookshelf(
    rng: np.random.Generator, backed: bool | None = None, shelves: int | None = None
) -> tuple[Solid, str]:
    """Bookshelves: open or backed, 2-6 inner shelves between two sides, a top and a bottom; shelves open to +x."""
    backed = bool(_pick(rng, backed, [False, True], [0.35, 0.65]))
    x, y, z = _dims(2, rng, 0.35)
    x = max(x, 0.22)
    pt = rng.uniform(0.018, 0.03)
    plinth = rng.uniform(0.04, 0.1) if rng.random() < 0.5 else 0.0
    bottom = plinth + pt  # top of the bottom board
    most = int(np.clip((z - pt - bottom) / 0.2 - 1, 2, 6))
    n = int(shelves) if shelves is not None else int(rng.integers(2, most + 1))
    if not 2 <= n <= 6:
        raise ValueError(f"shelves must be 2..6, got {n}")
    z = max(z, bottom + pt + (n + 1) * 0.18)  # room for n shelves 18 cm apart
    iy = y / 2 - pt + _E  # inner boards reach into the sides
    bk = rng.uniform(_MIN, 0.02) if backed else 0.0
    front = x / 2 - rng.uniform(0.0, 0.02)  # shelves may sit back from the sides' front edge
    s = Solid()
    for sy in (-1, 1):
        s.add(_slab(-x / 2, x / 2, sy * (y / 2 - pt), sy * y / 2, 0.0, z))
    over = rng.uniform(0.0, 0.02) if rng.random() < 0.3 else 0.0
    s.add(_slab(-x / 2, x / 2 + over, -y / 2 - over, y / 2 + over, z - pt, z))
    s.add(_slab(-x / 2 + bk, front, -iy, iy, plinth, bottom))
    if plinth:
        s.add(_slab(x / 2 - 0.03 - pt, x / 2 - 0.03, -iy, iy, 0.0, plinth + _E))
    for zz in np.linspace(bottom, z - pt, n + 2)[1:-1]:
        s.add(_slab(-x / 2 + bk, front, -iy, iy, zz - pt / 2, zz + pt / 2))
    if backed:
        s.add(_slab(-x / 2, -x / 2 + bk + _E, -iy, iy, plinth, z - pt + _E))
    return s, "bookshelf/backed" if backed else "bookshelf/open"


def build_sofa(
    rng: np.random.Generator, seats: int | None = None, arms: bool | None = None, l_shaped: bool | None = None
) -> tuple[Solid, str]:
    """Sofas of 1-3 seat cushions, with or without arms; L-shaped ones have a chaise to +x on one side."""
    seats = int(_pick(rng, seats, [1, 2, 3], [0.25, 0.35, 0.4]))
    arms = bool(_pick(rng, arms, [False, True], [0.25, 0.75]))
    l_shaped = bool(_pick(rng, l_shaped, [False, True], [0.75, 0.25])) if seats >= 2 or l_shaped is not None else False
    if l_shaped and seats < 2:
        raise ValueError("an L-shaped sofa needs 2 or more seats")
    _, _, z = _dims(3, rng, 0.2)
    x = REFERENCE_MEAN_SIZES[3, 0] * rng.uniform(0.8, 1.2)
    sw = rng.uniform(0.65, 0.85) if seats == 1 else rng.uniform(0.5, 0.7)  # seat width
    aw = rng.uniform(0.1, 0.25) if arms else 0.0
    y = seats * sw + 2 * aw
    legs = rng.uniform(0.04, 0.12) if rng.random() < 0.6 else 0.0
    h = rng.uniform(0.38, 0.46)  # seat cushion top
    ct = rng.uniform(0.1, 0.16)
    bt = rng.uniform(0.12, 0.22)
    ha = float(np.clip(rng.uniform(0.55, 0.68), h + 0.1, z - 0.05))
    chaise = rng.uniform(0.5, 0.8) if l_shaped else 0.0
    side = rng.choice([-1, 1])  # the chaise side
    gap = 0.01
    s = Solid()
    frame_top = h - ct
    s.add(_slab(-x / 2, x / 2, -y / 2, y / 2, legs, frame_top + _E))
    inner = y / 2 - aw
    edges = np.linspace(-inner, inner, seats + 1)
    for k in range(seats):
        front = x / 2
        if l_shaped and (k == 0 if side < 0 else k == seats - 1):
            front = x / 2 + chaise
            ya, yb = edges[k] - (aw if side < 0 else 0), edges[k + 1] + (aw if side > 0 else 0)  # under the arm too
            s.add(_slab(x / 2 - _E, front, ya, yb, legs, frame_top + _E))
        s.add(_slab(-x / 2 + bt - _E, front, edges[k] + gap / 2, edges[k + 1] - gap / 2, frame_top, h))
    back_top = z
    s.add(_slab(-x / 2, -x / 2 + bt, -inner - _E, inner + _E, frame_top, back_top))
    if rng.random() < 0.5:  # back cushions leaning on the back
        bct = rng.uniform(0.08, 0.14)
        for k in range(seats):
            ya, yb = edges[k] + gap / 2, edges[k + 1] - gap / 2
            s.add(_slab(-x / 2 + bt - _E, -x / 2 + bt + bct, ya, yb, h - _E, back_top - 0.04))
    if arms:
        round_top = rng.random() < 0.5
        for sy in (-1, 1):
            ax1 = x / 2 + (chaise if sy == side else 0.0)
            y0, y1 = sorted((sy * inner, sy * y / 2))
            top = ha - aw / 2 if round_top else ha
            s.add(_slab(-x / 2, ax1, y0, y1, frame_top, top))
            if round_top:
                center = ((ax1 - x / 2) / 2, (y0 + y1) / 2, top)
                s.add(cylinder(aw / 2, ax1 + x / 2, center, segments=16, pitch=np.pi / 2))
    if legs:
        lw = rng.uniform(0.04, 0.06)
        xs = [-x / 2 + lw, x / 2 - lw] + ([x / 2 + chaise - lw] if l_shaped else [])
        ys = [-y / 2 + lw, y / 2 - lw] + ([0.0] if y > 1.6 else [])
        for lx in xs:
            for ly in ys:
                if lx > x / 2 and np.sign(ly) != side:
                    continue  # only under the chaise
                s.add(_leg(False, lx, ly, 0.0, legs + _E, lw))
    kind = f"sofa/{seats}seat" + ("-arms" if arms else "") + ("-L" if l_shaped else "")
    return s, kind


def build_trash_bin(
    rng: np.random.Generator, shape: str | None = None, tapered: bool | None = None
) -> tuple[Solid, str]:
    """Trash bins, open on top with a floor: shape "round" (circular or oval) | "square"; tapered or straight."""
    shape = _pick(rng, shape, ["round", "square"], [0.55, 0.45])
    tapered = bool(_pick(rng, tapered, [False, True]))
    x, y, z = _dims(4, rng, 0.3)
    if shape == "round":
        x = rng.uniform(0.2, 0.4)
        y = x if rng.random() < 0.65 else x * rng.uniform(1.1, 1.4)
    t = rng.uniform(_MIN + 0.001, 0.025)  # horizontal; a little more than the slanted wall's own
    floor = rng.uniform(_MIN, 0.03)
    grow = rng.uniform(1.08, 1.3) if tapered else 1.0  # top / bottom section
    lo = np.array([x, y]) / 2 / grow  # bottom half-lengths; the top reaches x/2, y/2
    hi = np.array([x, y]) / 2
    z1 = z + 0.05  # the cavity goes past the rim so the top is open

    def section(zz: float) -> np.ndarray:
        return lo + (hi - lo) * zz / z

    s = Solid()
    if shape == "round":
        s.add(cylinder(lo, z, (0, 0, z / 2), segments=24, radius_top=hi))
        if rng.random() < 0.4:  # a rolled rim
            s.add(cylinder(hi + 0.008, 0.025, (0, 0, z - 0.0125), segments=24))
        cavity = (0, 0, (floor + z1) / 2)
        s.sub(cylinder(section(floor) - t, z1 - floor, cavity, segments=24, radius_top=section(z1) - t))
        if rng.random() < 0.3:  # a pedal at the front
            s.add(_slab(lo[0] - t / 2, lo[0] + 0.05, -0.04, 0.04, 0.01, 0.035))
    else:
        ring = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]], dtype=np.float64)
        s.add(_prism(ring * lo, ring * hi, 0.0, z))
        s.sub(_prism(ring * (section(floor) - t), ring * (section(z1) - t), floor, z1))
    return s, f"trash_bin/{shape}" + ("-tapered" if tapered else "")


def build_cabinet(rng: np.random.Generator, front: str | None = None, base: str | None = None) -> tuple[Solid, str]:
    """Cabinets: a carcass with fronts at +x ("doors" | "drawers" | "mixed": drawers above doors),
    slightly proud of the carcass with handles, on a recessed plinth or on legs."""
    front = _pick(rng, front, ["doors", "drawers", "mixed"])
    base = _pick(rng, base, ["plinth", "legs"], [0.6, 0.4])
    x, y, z = _dims(5, rng, 0.35)
    z = max(z, 0.45)
    ft = rng.uniform(_MIN, 0.022)  # front panel thickness
    xf = x / 2 - ft  # the carcass front
    base_h = rng.uniform(0.06, 0.12) if base == "plinth" else rng.uniform(0.08, 0.18)
    slab = rng.random() < 0.4  # a top slab over the fronts
    top_t = rng.uniform(0.02, 0.035) if slab else 0.0
    s = Solid()
    s.add(_slab(-x / 2, xf, -y / 2, y / 2, base_h, z - top_t + _E))
    if slab:
        over = rng.uniform(0.0, 0.02)
        s.add(_slab(-x / 2, x / 2 + over, -y / 2 - over, y / 2 + over, z - top_t, z))
    if base == "plinth":
        s.add(_slab(-x / 2 + 0.02, xf - 0.05, -y / 2 + 0.02, y / 2 - 0.02, 0.0, base_h + _E))
    else:
        w = rng.uniform(0.03, 0.05)
        round_legs = rng.random() < 0.5
        for sx in (-1, 1):
            for sy in (-1, 1):
                s.add(_leg(round_legs, sx * (x / 2 - ft - w), sy * (y / 2 - w), 0.0, base_h + _E, w))

    gap = rng.uniform(0.004, 0.007)
    z0, z1 = base_h + gap, z - top_t - gap
    y0, y1 = -y / 2 + gap, y / 2 - gap
    hd = rng.uniform(_MIN, 0.03)  # handle depth proud of the front
    hw = rng.uniform(_MIN, 0.022)  # handle bar thickness
    knobs = rng.random() < 0.35

    def panel(ya: float, yb: float, za: float, zb: float) -> None:
        s.add(_slab(xf - _E, x / 2, ya + gap / 2, yb - gap / 2, za + gap / 2, zb - gap / 2))

    def handle(yc: float, zc: float, length: float, vertical: bool) -> None:
        if knobs:
            s.add(cylinder(hw * 0.8, hd + _E, (x / 2 + (hd - _E) / 2, yc, zc), segments=12, pitch=np.pi / 2))
        elif vertical:
            s.add(_slab(x / 2 - _E, x / 2 + hd, yc - hw / 2, yc + hw / 2, zc - length / 2, zc + length / 2))
        else:
            s.add(_slab(x / 2 - _E, x / 2 + hd, yc - length / 2, yc + length / 2, zc - hw / 2, zc + hw / 2))

    drawer_rows = 0
    if front == "drawers":
        drawer_rows = int(np.clip(rng.integers(2, 6), 1, max(1, int((z1 - z0) / 0.12))))
    elif front == "mixed":
        drawer_rows = int(rng.integers(1, 3))
    cols = 1 if y < 0.6 else (2 if y < 1.3 else 3)
    drawer_cols = 1 if y < 0.9 or rng.random() < 0.5 else 2
    door_top = z1
    if drawer_rows:
        if front == "drawers":
            row_h = (z1 - z0) / drawer_rows
        else:  # drawers take at most half the front, the doors the rest
            row_h = min(rng.uniform(0.14, 0.2), 0.5 * (z1 - z0) / drawer_rows)
        door_top = z1 - drawer_rows * row_h
        col_edges = np.linspace(y0, y1, drawer_cols + 1)
        for r in range(drawer_rows):
            za, zb = z1 - (r + 1) * row_h, z1 - r * row_h
            for c in range(drawer_cols):
                panel(col_edges[c], col_edges[c + 1], za, zb)
                width = col_edges[c + 1] - col_edges[c]
                handle((col_edges[c] + col_edges[c + 1]) / 2, zb - min(0.05, row_h / 3), min(0.3, 0.4 * width), False)
    if front != "drawers":
        col_edges = np.linspace(y0, y1, cols + 1)
        length = min(0.2, 0.3 * (door_top - z0))
        for c in range(cols):
            panel(col_edges[c], col_edges[c + 1], z0, door_top)
            # the handle sits at the edge that opens: towards the middle for a pair of doors
            hy = col_edges[c + 1] - 0.04 if c < cols / 2 else col_edges[c] + 0.04
            hz = door_top - 0.05 - length / 2 if drawer_rows else (z0 + door_top) / 2 + 0.15 * (door_top - z0)
            handle(hy, hz, length, True)
    return s, f"cabinet/{front}-{base}"


def build_display(rng: np.random.Generator, stand: str | None = None) -> tuple[Solid, str]:
    """Displays: a thin panel, screen to +x, on a "stand" (neck and foot plate), two "feet", or a block "base"."""
    stand = _pick(rng, stand, ["stand", "feet", "base"], [0.55, 0.25, 0.2])
    x, y, z = _dims(6, rng, 0.35)
    x = max(x, 0.12)
    pt = rng.uniform(0.02, 0.05)  # panel thickness
    foot_t = rng.uniform(_MIN, 0.025)
    s = Solid()
    if stand == "stand":
        lift = rng.uniform(0.04, 0.14)
        xp = x / 2 - x * rng.uniform(0.25, 0.45)
        nd, nw = rng.uniform(_MIN, 0.035), rng.uniform(0.04, 0.09)
        bw = y * rng.uniform(0.25, 0.45)
        if rng.random() < 0.5:
            s.add(_slab(-x / 2, x / 2, -bw / 2, bw / 2, 0.0, foot_t))
        else:
            s.add(cylinder((x / 2, bw / 2), foot_t, (0, 0, foot_t / 2), segments=24))
        pz0 = foot_t + lift
        neck_x = xp - pt / 2 - nd / 2
        s.add(_slab(neck_x - nd / 2, xp, -nw / 2, nw / 2, foot_t - _E, pz0 + 0.3 * (z - pz0)))
    elif stand == "feet":
        lift = rng.uniform(0.02, 0.08)
        xp = 0.0
        fw = rng.uniform(0.04, 0.08)
        fy = y / 2 - y * rng.uniform(0.08, 0.2)
        pz0 = foot_t + lift
        for sy in (-1, 1):
            s.add(_slab(-x / 2, x / 2, sy * fy - fw / 2, sy * fy + fw / 2, 0.0, foot_t))
            s.add(_slab(-pt / 2 - 0.005, pt / 2 - 0.005, sy * fy - 0.015, sy * fy + 0.015, foot_t - _E, pz0 + 0.06))
    else:
        bh = rng.uniform(0.03, 0.07)
        xp = 0.0
        bw = y * rng.uniform(0.3, 0.7)
        s.add(_slab(-x / 2, x / 2, -bw / 2, bw / 2, 0.0, bh))
        pz0 = bh - _E
    z = max(z, pz0 + 0.2)
    s.add(_slab(xp - pt / 2, xp + pt / 2, -y / 2, y / 2, pz0, z))
    if stand == "stand" and rng.random() < 0.4:  # a bulging back housing
        hd = rng.uniform(0.02, 0.04)
        s.add(_slab(xp - pt / 2 - hd, xp - pt / 2 + _E, -0.3 * y, 0.3 * y, pz0 + 0.2 * (z - pz0), z - 0.2 * (z - pz0)))
    return s, f"display/{stand}"


def build_bathtub(rng: np.random.Generator, shape: str | None = None, feet: bool | None = None) -> tuple[Solid, str]:
    """Bathtubs: a hollow basin open on top, long along y and stepped into from +x; outer "box" |
    "rounded" | "oval" (oval ones may stand on feet), minus a cavity with sloped walls."""
    shape = _pick(rng, shape, ["box", "rounded", "oval"])
    feet = bool(_pick(rng, feet, [False, True])) if shape == "oval" or feet is not None else False
    if feet and shape != "oval":
        raise ValueError("only oval bathtubs stand on feet")
    x, y, z = _dims(7, rng, 0.3)
    y = max(y, 1.2 * x)
    z = max(z, 0.3)
    t = rng.uniform(0.04, 0.1)  # rim
    floor = rng.uniform(0.04, 0.08)
    slope = rng.uniform(0.03, 0.1)  # how much the cavity narrows towards its floor
    z0 = rng.uniform(0.06, 0.12) if feet else 0.0
    z1 = z + 0.05
    hx, hy = x / 2, y / 2
    cx, cy = hx - t, hy - t  # cavity half-lengths at the rim
    bx, by = cx - slope, cy - slope  # ... at its floor
    s = Solid()
    if shape == "box":
        s.add(_slab(-hx, hx, -hy, hy, 0.0, z))
        corner = min(bx, by) * rng.uniform(0.1, 0.4)
        s.sub(_prism(_rounded_ring(bx, by, corner), _rounded_ring(cx, cy, corner + slope), floor, z1))
    elif shape == "rounded":
        r = min(hx, hy) * rng.uniform(0.2, 0.6)
        s.add(_prism(_rounded_ring(hx, hy, r), _rounded_ring(hx, hy, r), 0.0, z))
        ri = max(r - t, 0.02)
        s.sub(_prism(_rounded_ring(bx, by, ri), _rounded_ring(cx, cy, ri + slope), floor, z1))
    else:
        taper = rng.uniform(0.85, 0.97) if feet else 1.0  # freestanding tubs flare out to the rim
        s.add(_prism(_ellipse_ring(hx * taper, hy * taper), _ellipse_ring(hx, hy), z0, z))
        s.sub(_prism(_ellipse_ring(bx * taper, by * taper), _ellipse_ring(cx, cy), z0 + floor, z1))
        if feet:
            for sx in (-1, 1):
                for sy in (-1, 1):
                    fx, fy = sx * 0.45 * hx * taper, sy * 0.6 * hy * taper
                    s.add(cylinder(0.035, z0 + 2 * _E, (fx, fy, z0 / 2 + _E), segments=12, radius_top=0.025))
    return s, f"bathtub/{shape}" + ("-feet" if feet else "")


# The builder of each class, by class id.
BUILDERS = (
    build_table, build_chair, build_bookshelf, build_sofa, build_trash_bin, build_cabinet, build_display, build_bathtub,
)


# ---------------------------------------------------------------------------------------------
# Distractors: room objects of none of the 8 classes


DISTRACTOR_KINDS = ("bed", "lamp", "crate", "plant", "radiator", "coat_stand")


def build_distractor(rng: np.random.Generator, kind: str | None = None) -> tuple[Solid, str]:
    """One of DISTRACTOR_KINDS, drawn or forced."""
    kind = _pick(rng, kind, list(DISTRACTOR_KINDS))
    s = Solid()
    if kind == "bed":
        length, width = rng.uniform(1.9, 2.2), rng.choice([0.95, 1.45, 1.65, 1.85]) * rng.uniform(0.95, 1.05)
        frame_top, mattress = rng.uniform(0.2, 0.35), rng.uniform(0.15, 0.25)
        head_t, head_h = rng.uniform(0.04, 0.08), rng.uniform(0.8, 1.2)
        x0 = -length / 2 + head_t
        s.add(_slab(x0 - _E, length / 2, -width / 2, width / 2, 0.05, frame_top))
        s.add(_slab(x0, length / 2 - 0.03, -width / 2 + 0.03, width / 2 - 0.03, frame_top - _E, frame_top + mattress))
        s.add(_slab(-length / 2, x0, -width / 2, width / 2, 0.0, head_h))
        for lx in (x0 + 0.05, length / 2 - 0.05):
            for sy in (-1, 1):
                ly = sy * (width / 2 - 0.05)
                s.add(_slab(lx - 0.04, lx + 0.04, ly - 0.04, ly + 0.04, 0.0, 0.05 + _E))
        if rng.random() < 0.4:
            s.add(_slab(length / 2 - head_t, length / 2, -width / 2, width / 2, 0.0, frame_top + mattress + 0.1))
    elif kind == "lamp":
        height = rng.uniform(1.3, 1.8) if rng.random() < 0.6 else rng.uniform(0.4, 0.7)
        base_r, pole_r = rng.uniform(0.1, 0.18), rng.uniform(0.01, 0.018)
        shade_h = rng.uniform(0.18, 0.3)
        shade_r = rng.uniform(0.12, 0.25)
        s.add(cylinder(base_r, 0.03, (0, 0, 0.015), segments=24))
        s.add(cylinder(pole_r, height - shade_h / 2, (0, 0, (height - shade_h / 2) / 2 + 0.01), segments=12))
        shade_top = shade_r * rng.uniform(0.55, 0.8)
        s.add(cylinder(shade_r, shade_h, (0, 0, height - shade_h / 2), segments=24, radius_top=shade_top))
    elif kind == "crate":
        sx, sy, sz = rng.uniform(0.3, 0.7), rng.uniform(0.3, 0.7), rng.uniform(0.25, 0.6)
        s.add(_slab(-sx / 2, sx / 2, -sy / 2, sy / 2, 0.0, sz))
        if rng.random() < 0.6:  # an open crate, else a closed box
            t = rng.uniform(0.015, 0.03)
            s.sub(_slab(-sx / 2 + t, sx / 2 - t, -sy / 2 + t, sy / 2 - t, t, sz + 0.05))
    elif kind == "plant":
        pot_r, pot_h = rng.uniform(0.1, 0.22), rng.uniform(0.2, 0.45)
        s.add(cylinder(pot_r * 0.75, pot_h, (0, 0, pot_h / 2), segments=20, radius_top=pot_r))
        stem_h = rng.uniform(0.1, 0.6)
        s.add(cylinder(0.015, stem_h + 0.02, (0, 0, pot_h + stem_h / 2), segments=8))
        center = np.array([0.0, 0.0, pot_h + stem_h + 0.15])
        for _ in range(int(rng.integers(2, 5))):
            radii = rng.uniform(0.12, 0.3, 3) * [1, 1, 1.2]
            offset = rng.uniform(-0.12, 0.12, 3) * [1, 1, 1.5]
            directions = rng.normal(size=(30, 3))
            directions /= np.linalg.norm(directions, axis=1, keepdims=True)
            blob = center + offset + directions * radii
            blob[:, 2] = np.maximum(blob[:, 2], pot_h + stem_h)
            s.add(convex(np.vstack([blob, center])))
    elif kind == "radiator":
        fins, fin_w, pitch = int(rng.integers(6, 20)), rng.uniform(0.04, 0.08), rng.uniform(0.05, 0.07)
        height, feet = rng.uniform(0.4, 0.8), 0.1
        width = fins * pitch
        fin_y = np.linspace(-width / 2 + pitch / 2, width / 2 - pitch / 2, fins)
        for yy in fin_y:
            s.add(_slab(-fin_w / 2, fin_w / 2, yy - 0.01, yy + 0.01, feet, feet + height))
        for zz in (feet + 0.05, feet + height - 0.05):
            s.add(cylinder(0.02, width + 0.04, (0, 0, zz), segments=12, pitch=np.pi / 2, yaw=np.pi / 2))
        for yy in (fin_y[1], fin_y[-2]):  # feet under a fin each
            s.add(_slab(-0.03, 0.03, yy - 0.015, yy + 0.015, 0.0, feet + 0.02))
    else:  # coat stand
        height, reach = rng.uniform(1.6, 1.9), rng.uniform(0.2, 0.3)
        s.add(cylinder(0.018, height, (0, 0, height / 2), segments=12))
        for k in range(4):
            a = np.pi / 4 + k * np.pi / 2
            s.add(box((reach, 0.03, 0.03), (np.cos(a) * reach / 2, np.sin(a) * reach / 2, 0.015), yaw=a))
            hook = np.array([np.cos(a), np.sin(a)]) * 0.07
            s.add(_strut((0, 0, height - 0.2), (hook[0], hook[1], height - 0.1), 0.02, 0.02))
    return s, kind
