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

from rfdnet.errors import InputError

_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}
_BYTE_ORDER = {"binary_little_endian": "<", "binary_big_endian": ">"}


@dataclass
class PlyMesh:
    """vertices: property name -> (N,) array (x, y, z, red, ...); faces: (F, 3) int64 or None."""

    vertices: dict[str, np.ndarray]
    faces: np.ndarray | None

    @property
    def points(self) -> np.ndarray:
        """(N, 3) float64 vertex positions."""
        return np.stack([self.vertices[k] for k in ("x", "y", "z")], axis=1).astype(np.float64)


@dataclass
class _Element:
    name: str
    count: int
    scalars: list[tuple[str, str]]  # (property, numpy type) of a fixed-size element
    list_types: tuple[str, str, str] | None = None  # (property, count type, item type) of a list element


def _parse_header(lines: list[str], path: Path) -> tuple[str, list[_Element]]:
    if not lines or lines[0] != "ply":
        raise InputError(f"{path}: not a PLY file")
    fmt, elements = None, []
    for line in lines[1:]:
        words = line.split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        if words[0] == "format" and len(words) >= 2:
            fmt = words[1]
        elif words[0] == "element" and len(words) == 3:
            elements.append(_Element(words[1], int(words[2]), []))
        elif words[0] == "property" and elements and len(words) == 5 and words[1] == "list":
            if words[2] not in _TYPES or words[3] not in _TYPES:
                raise InputError(f"{path}: unknown PLY type in {line!r}")
            elements[-1].list_types = (words[4], _TYPES[words[2]], _TYPES[words[3]])
        elif words[0] == "property" and elements and len(words) == 3 and words[1] in _TYPES:
            elements[-1].scalars.append((words[2], _TYPES[words[1]]))
        else:
            raise InputError(f"{path}: malformed PLY header line {line!r}")
    if fmt not in _BYTE_ORDER:
        raise InputError(f"{path}: PLY format {fmt!r} not supported (ScanNet meshes are binary)")
    if not any(e.name == "vertex" for e in elements):
        raise InputError(f"{path}: PLY file has no vertex element")
    return _BYTE_ORDER[fmt], elements


def read_ply(path: str | os.PathLike) -> PlyMesh:
    """Read a binary PLY mesh: all vertex properties and its triangles.

    Raises InputError for a missing file, a malformed header, data shorter or longer than the header
    promises, or face lists that are not all triangles.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such file")
    data = path.read_bytes()
    if not data.startswith(b"ply"):
        raise InputError(f"{path}: not a PLY file")
    end = data.find(b"end_header")
    if end < 0:
        raise InputError(f"{path}: PLY header has no end_header")
    offset = data.index(b"\n", end) + 1
    try:
        header = data[:end].decode("ascii").replace("\r", "").split("\n")
    except UnicodeDecodeError:
        raise InputError(f"{path}: PLY header is not text") from None
    order, elements = _parse_header([h.strip() for h in header if h.strip()], path)

    vertices, faces = {}, None
    for element in elements:
        if element.list_types is None:
            dtype = np.dtype([(name, order + t) for name, t in element.scalars])
            block = _take(data, offset, dtype, element.count, path, element.name)
            offset += dtype.itemsize * element.count
            if element.name == "vertex":
                vertices = {name: block[name] for name in block.dtype.names}
        else:
            if element.scalars:
                raise InputError(f"{path}: PLY element {element.name!r} mixes lists and scalars")
            _, count_type, item_type = element.list_types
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
    n = len(vertices["x"]) if "x" in vertices else 0
    if not all(k in vertices for k in ("x", "y", "z")):
        raise InputError(f"{path}: vertex element lacks x, y, z")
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
