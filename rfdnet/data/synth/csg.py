"""A tiny CSG of convex polytopes whose occupancy is exact for the mesh it builds.

Each `ConvexPart` is a tessellated convex primitive kept three ways: its vertices, its half-space
planes and its manifold3d `Manifold`, all describing the same polytope. A `Solid` applies an ordered
list of unions and differences of parts twice: with manifold3d booleans for the watertight mesh, and
with half-space tests for point containment. Because both work on the very same polytopes, the
labels agree with the mesh up to float noise at the surface, unlike ray-parity tests on a mesh.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import manifold3d
import numpy as np
import trimesh
from numpy.typing import ArrayLike
from scipy.spatial import ConvexHull

from rfdnet.geometry.transforms import rotz

Op = Literal["add", "sub"]


@dataclass(frozen=True)
class ConvexPart:
    """A convex polytope.

    vertices: (V, 3) its corners; planes: (F, 4) outward unit normals n and offsets d with
    n . x + d <= 0 inside; lo, hi: (3,) its axis-aligned bounds; manifold: the same polytope.
    """

    vertices: np.ndarray
    planes: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    manifold: manifold3d.Manifold

    def contains(self, points: np.ndarray) -> np.ndarray:
        """points: (M, 3) -> (M,) bool, True inside or on the boundary."""
        points = np.asarray(points, dtype=np.float64)
        idx = np.flatnonzero(np.all((points >= self.lo) & (points <= self.hi), axis=1))
        x, y, z = points[idx].T
        # One plane at a time on the points still inside: cheaper than an (M, F) matmul, and
        # elementwise, so it does not depend on how BLAS threads behave on a busy machine.
        for nx, ny, nz, d in self.planes:
            keep = x * nx + y * ny + z * nz + d <= 0.0
            idx, x, y, z = idx[keep], x[keep], y[keep], z[keep]
        inside = np.zeros(len(points), dtype=bool)
        inside[idx] = True
        return inside


def convex(points: ArrayLike) -> ConvexPart:
    """The convex hull of `points` (K, 3) as a part; the points must span a volume."""
    hull = ConvexHull(np.asarray(points, dtype=np.float64))
    vertices = hull.points[hull.vertices]
    # qhull gives one plane per triangle; facets split into triangles repeat the same plane.
    planes = np.unique(np.round(hull.equations, 12), axis=0)
    return ConvexPart(
        vertices=vertices,
        planes=planes,
        lo=vertices.min(axis=0),
        hi=vertices.max(axis=0),
        manifold=manifold3d.Manifold.hull_points(vertices),
    )


def _place(local: np.ndarray, center: ArrayLike, yaw: float, pitch: float) -> np.ndarray:
    """Rotate local points (K, 3) by pitch about +Y, then yaw about +Z, then move them to `center`."""
    c, s = np.cos(pitch), np.sin(pitch)
    roty = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    return local @ (rotz(yaw) @ roty).T + np.asarray(center, dtype=np.float64)


def box(size: ArrayLike, center: ArrayLike, yaw: float = 0.0, pitch: float = 0.0) -> ConvexPart:
    """A box of full lengths `size` (3,) centred at `center` (3,), pitched about +Y then yawed."""
    corners = np.array(np.meshgrid([-0.5, 0.5], [-0.5, 0.5], [-0.5, 0.5], indexing="ij")).reshape(3, -1).T
    return convex(_place(corners * np.asarray(size, dtype=np.float64), center, yaw, pitch))


def cylinder(
    radius: ArrayLike,
    height: float,
    center: ArrayLike,
    segments: int = 24,
    radius_top: ArrayLike | None = None,
    yaw: float = 0.0,
    pitch: float = 0.0,
) -> ConvexPart:
    """A `segments`-gon prism along +Z, centred at `center`; a frustum when `radius_top` differs.

    radius, radius_top: a float or (rx, ry) for an elliptic section. With `segments` a multiple of
    4 the section reaches exactly +-rx and +-ry. pitch = pi/2 lays the axis along +X.
    """
    bottom = np.broadcast_to(np.asarray(radius, dtype=np.float64), (2,))
    top = bottom if radius_top is None else np.broadcast_to(np.asarray(radius_top, dtype=np.float64), (2,))
    angles = 2 * np.pi * np.arange(segments) / segments
    ring = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    local = np.concatenate(
        [
            np.column_stack([ring * bottom, np.full(segments, -height / 2)]),
            np.column_stack([ring * top, np.full(segments, height / 2)]),
        ]
    )
    return convex(_place(local, center, yaw, pitch))


@dataclass
class Solid:
    """Ordered unions and differences of convex parts: ((({} + A) - B) + C) ...

    ops: list of ("add" | "sub", ConvexPart), applied in order.
    """

    ops: list[tuple[Op, ConvexPart]] = field(default_factory=list)

    def add(self, *parts: ConvexPart) -> Solid:
        self.ops.extend(("add", p) for p in parts)
        return self

    def sub(self, *parts: ConvexPart) -> Solid:
        self.ops.extend(("sub", p) for p in parts)
        return self

    def contains(self, points: np.ndarray) -> np.ndarray:
        """points: (M, 3) -> (M,) bool, by the half-space tests of each part, in order."""
        points = np.asarray(points, dtype=np.float64)
        inside = np.zeros(len(points), dtype=bool)
        for op, part in self.ops:
            if op == "add":
                todo = np.flatnonzero(~inside)
                inside[todo] = part.contains(points[todo])
            else:
                todo = np.flatnonzero(inside)
                inside[todo] = ~part.contains(points[todo])
        return inside

    def mesh(self) -> trimesh.Trimesh:
        """The watertight mesh of the same ops, outward normals, by manifold3d booleans."""
        result = manifold3d.Manifold()
        start = 0
        # Runs of the same op go to manifold3d as one batch, which it can order for speed.
        while start < len(self.ops):
            op = self.ops[start][0]
            end = start
            while end < len(self.ops) and self.ops[end][0] == op:
                end += 1
            parts = [part.manifold for _, part in self.ops[start:end]]
            kind = manifold3d.OpType.Add if op == "add" else manifold3d.OpType.Subtract
            result = manifold3d.Manifold.batch_boolean([result, *parts], kind)
            start = end
        out = result.to_mesh64()
        return trimesh.Trimesh(
            vertices=np.asarray(out.vert_properties)[:, :3],
            faces=np.asarray(out.tri_verts, dtype=np.int64),
            process=False,
        )
