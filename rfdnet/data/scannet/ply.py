"""Binary PLY reading for ScanNet meshes (`<scene>_vh_clean_2.ply`), in numpy.

ScanNet writes `binary_little_endian` files with a vertex element (x, y, z, red, green, blue, alpha)
followed by a face element of triangle index lists. The reader checks every byte count the header
promises, so a truncated download is an error rather than a silently shorter scan.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

import numpy as np

from rfdnet.data.formats.ply import read_header_bytes, read_ply_header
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
    promises, face lists that are not all triangles of integer indices, indices outside the
    vertices, or NaN / infinite vertex coordinates.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such file")
    size = path.stat().st_size
    with open(path, "rb") as f:
        order, elements, offset = read_ply_header(read_header_bytes(f), path)
        if order is None:
            raise InputError(f"{path}: ascii PLY not supported here (ScanNet meshes are binary)")
        vertices, faces = {}, None
        for element in elements:
            if not element.has_lists:
                dtype = element.record_dtype(order)
                block = _take(f, size, offset, dtype, element.count, path, element.name)
                offset += dtype.itemsize * element.count
                if element.name == "vertex" and not vertices:
                    vertices = {p[0]: block[f"f{i}"] for i, p in enumerate(element.props)}
            else:
                if len(element.props) != 1:
                    raise InputError(f"{path}: PLY element {element.name!r} mixes lists and scalars")
                _, count_type, item_type = element.props[0]
                if np.dtype(item_type).kind not in "iu":
                    raise InputError(f"{path}: {element.name} lists hold {np.dtype(item_type)} values; "
                                     "expected integer vertex indices")
                # ScanNet faces are all triangles: read them as fixed records, then check every count.
                dtype = np.dtype([("n", order + count_type), ("idx", order + item_type, (3,))])
                block = _take(f, size, offset, dtype, element.count, path, element.name)
                if element.count and not np.all(block["n"] == 3):
                    raise InputError(f"{path}: {element.name} lists are not all triangles")
                offset += dtype.itemsize * element.count
                if element.name == "face":
                    faces = block["idx"].astype(np.int64)
    if offset != size:
        raise InputError(f"{path}: {size - offset} bytes after the data the PLY header describes")
    n = len(vertices["x"])
    bad = int(np.count_nonzero(~(np.isfinite(vertices["x"]) & np.isfinite(vertices["y"]) & np.isfinite(vertices["z"]))))
    if bad:
        raise InputError(f"{path}: {bad} of {n} vertices have NaN or infinite coordinates")
    if faces is not None and len(faces) and (faces.min() < 0 or faces.max() >= n):
        raise InputError(f"{path}: face indices outside the {n} vertices")
    return PlyMesh(vertices=vertices, faces=faces)


def _take(f: BinaryIO, size: int, offset: int, dtype: np.dtype, count: int, path: Path, name: str) -> np.ndarray:
    """`count` records of `dtype` at `offset`, after checking that the file's `size` holds them."""
    need = dtype.itemsize * count
    if size - offset < need:
        raise InputError(f"{path}: truncated PLY: {name} data needs {need} bytes, {max(size - offset, 0)} left")
    if dtype.itemsize == 0 or count == 0:  # numpy reads no 0-byte records from a file
        return np.zeros(count, dtype)
    f.seek(offset)
    block = np.fromfile(f, dtype=dtype, count=count)
    if len(block) != count:
        raise InputError(f"{path}: truncated PLY: {name} data (the file changed while it was read)")
    return block
