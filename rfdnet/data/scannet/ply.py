"""Binary PLY reading for ScanNet meshes (`<scene>_vh_clean_2.ply`), in numpy.

ScanNet writes `binary_little_endian` files with a vertex element (x, y, z, red, green, blue, alpha)
followed by a face element of triangle index lists. The reader checks every byte count the header
promises, so a truncated download is an error rather than a silently shorter scan.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rfdnet.data.ply import read_ply_header
from rfdnet.errors import InputError


@dataclass
class PlyMesh:
    """vertices: property name -> (N,) array (x, y, z, red, ...); faces: (F, 3) int64 or None."""

    vertices: dict[str, np.ndarray]
    faces: np.ndarray | None

    @property
    def points(self) -> np.ndarray:
        """(N, 3) float64 vertex positions."""
        return np.stack([self.vertices[k] for k in ("x", "y", "z")], axis=1).astype(np.float64)


def read_ply(path: str | os.PathLike) -> PlyMesh:
    """Read a binary PLY mesh: all vertex properties and its triangles.

    Raises InputError for a missing file, a malformed header, data shorter or longer than the header
    promises, or face lists that are not all triangles.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such file")
    data = path.read_bytes()
    order, elements, offset = read_ply_header(data, path)
    if order is None:
        raise InputError(f"{path}: ascii PLY not supported here (ScanNet meshes are binary)")

    vertices, faces = {}, None
    for element in elements:
        if not element.has_lists:
            dtype = np.dtype([(p[0], order + p[1]) for p in element.props])
            block = _take(data, offset, dtype, element.count, path, element.name)
            offset += dtype.itemsize * element.count
            if element.name == "vertex":
                vertices = {name: block[name] for name in block.dtype.names}
        else:
            if len(element.props) != 1:
                raise InputError(f"{path}: PLY element {element.name!r} mixes lists and scalars")
            _, count_type, item_type = element.props[0]
            # ScanNet faces are all triangles: read them as fixed records, then check every count.
            dtype = np.dtype([("n", order + count_type), ("idx", order + item_type, (3,))])
            block = _take(data, offset, dtype, element.count, path, element.name)
            if element.count and not np.all(block["n"] == 3):
                raise InputError(f"{path}: {element.name} lists are not all triangles")
            offset += dtype.itemsize * element.count
            if element.name == "face":
                faces = block["idx"].astype(np.int64)
    if offset != len(data):
        raise InputError(f"{path}: {len(data) - offset} bytes after the data the PLY header describes")
    n = len(vertices["x"])
    if faces is not None and len(faces) and (faces.min() < 0 or faces.max() >= n):
        raise InputError(f"{path}: face indices outside the {n} vertices")
    return PlyMesh(vertices=vertices, faces=faces)


def _take(data: bytes, offset: int, dtype: np.dtype, count: int, path: Path, name: str) -> np.ndarray:
    need = dtype.itemsize * count
    if len(data) - offset < need:
        raise InputError(
            f"{path}: truncated PLY: {name} data needs {need} bytes, {max(len(data) - offset, 0)} left"
        )
    return np.frombuffer(data, dtype=dtype, count=count, offset=offset)
