"""PLY: the header, the layout of its elements, and the vertex table of ascii and binary files.

Shared by the point-cloud reader (rfdnet.data.io) and the ScanNet mesh reader
(rfdnet.data.scannet.ply). A header is `ply`, a `format` line (ascii, binary_little_endian,
binary_big_endian), `element NAME COUNT` lines each followed by its `property TYPE NAME` /
`property list COUNT_TYPE ITEM_TYPE NAME` lines, and `end_header`. Faces and other elements are
measured, so a file cut short anywhere is an error, and skipped.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

import numpy as np

from rfdnet.data.formats.binary import column_dtype, need_bytes, read_columns
from rfdnet.data.formats.text import count_lines, parse_stream, text_lines
from rfdnet.errors import InputError

PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}
PLY_FORMATS = {"ascii": None, "binary_little_endian": "<", "binary_big_endian": ">"}
MAX_HEADER_BYTES = 1 << 20  # a header is a few hundred bytes; past this there is no end_header line
_STRUCT = {"i1": "b", "u1": "B", "i2": "h", "u2": "H", "i4": "i", "u4": "I"}


@dataclass
class PlyElement:
    """One element of a header: props are (name, numpy type) or, for a list, (name, count type, item type)."""

    name: str
    count: int
    props: list[tuple[str, ...]]

    @property
    def has_lists(self) -> bool:
        return any(len(p) == 3 for p in self.props)

    def record_dtype(self, order: str) -> np.dtype:
        """The record of an element without lists; fields are named f0, f1, ... by position."""
        return np.dtype([(f"f{i}", order + p[1]) for i, p in enumerate(self.props)])


def read_ply_header(data: bytes, path: Path) -> tuple[str | None, list[PlyElement], int]:
    """Parse the header at the start of `data`, the first bytes of a PLY file (all of it, or at least
    MAX_HEADER_BYTES).

    -> (byte order '<' / '>', None for ascii; the elements; the offset where the data begins).
    Checks the magic, the format, every header line and that there is a vertex element with x, y, z,
    each named once. List counts must be integer types.
    """
    if not data.startswith(b"ply"):
        raise InputError(f"{path}: not a PLY file (no 'ply' magic)")
    end = data.find(b"end_header")
    newline = data.find(b"\n", end)
    if end < 0 or newline < 0:
        raise InputError(f"{path}: truncated PLY header (no end_header line)")
    try:
        lines = data[:end].decode("ascii").splitlines()
    except UnicodeDecodeError:
        raise InputError(f"{path}: PLY header is not text") from None
    fmt, elements = "", []
    for line in lines[1:]:
        words = line.split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        if words[0] == "format" and len(words) >= 2:
            fmt = words[1]
        elif words[0] == "element" and len(words) == 3 and words[2].isdigit():
            elements.append(PlyElement(words[1], int(words[2]), []))
        elif words[0] == "property" and elements and len(words) == 3 and words[1] in PLY_TYPES:
            elements[-1].props.append((words[2], PLY_TYPES[words[1]]))
        elif (words[0] == "property" and elements and len(words) == 5 and words[1] == "list"
              and words[2] in PLY_TYPES and words[3] in PLY_TYPES):
            if PLY_TYPES[words[2]] not in _STRUCT:
                raise InputError(f"{path}: PLY list {words[4]!r} has a count of type {words[2]}; "
                                 "counts are integers")
            elements[-1].props.append((words[4], PLY_TYPES[words[2]], PLY_TYPES[words[3]]))
        else:
            raise InputError(f"{path}: malformed PLY header line {line.strip()!r}")
    if fmt not in PLY_FORMATS:
        raise InputError(f"{path}: unknown PLY format {fmt!r}; expected one of {', '.join(PLY_FORMATS)}")
    vertex = vertex_element(elements, path)
    names = [p[0] for p in vertex.props]
    if not {"x", "y", "z"} <= set(names):
        raise InputError(f"{path}: PLY vertex element has no x, y, z properties (has {', '.join(names)})")
    if vertex.has_lists:
        raise InputError(f"{path}: PLY vertex element with list properties is not supported")
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise InputError(f"{path}: PLY vertex element names {', '.join(twice)} more than once")
    return PLY_FORMATS[fmt], elements, newline + 1


def vertex_element(elements: list[PlyElement], path: Path) -> PlyElement:
    """The first element named vertex."""
    vertex = next((e for e in elements if e.name == "vertex"), None)
    if vertex is None:
        raise InputError(f"{path}: PLY file has no vertex element")
    return vertex


def read_header_bytes(f: BinaryIO) -> bytes:
    """The first bytes of `f`, enough to hold its header: up to end_header's line end, or
    MAX_HEADER_BYTES (or the whole file) when there is none."""
    data = b""
    while len(data) < MAX_HEADER_BYTES:
        chunk = f.read(1 << 16)
        if not chunk:
            break
        data += chunk
        end = data.find(b"end_header")
        if end >= 0 and data.find(b"\n", end) >= 0:
            break
    return data


def xyz_columns(element: PlyElement, xyz_only: bool) -> list[int]:
    """Property indices in output order: x, y, z, then (unless xyz_only) the rest in file order."""
    names = [p[0] for p in element.props]
    first = [names.index(k) for k in ("x", "y", "z")]
    return first if xyz_only else first + [i for i in range(len(names)) if i not in first]


# --- the vertex table ---------------------------------------------------------------------------------

def read_ply(path: Path, xyz_only: bool) -> np.ndarray:
    """The vertex table of a PLY file: (N, 3) x, y, z, or (N, C) every vertex property, x, y, z first."""
    size = path.stat().st_size
    with open(path, "rb") as f:
        order, elements, start = read_ply_header(read_header_bytes(f), path)
        if order is None:
            return _ascii_vertices(f, start, elements, path, xyz_only)
        return _binary_vertices(f, size, start, order, elements, path, xyz_only)


def _ascii_vertices(f: BinaryIO, start: int, elements: list[PlyElement], path: Path, xyz_only: bool) -> np.ndarray:
    f.seek(start)
    lines = text_lines(f, path, encoding="ascii", message="ascii PLY with non-text data")
    needed = sum(e.count for e in elements)

    def truncated(found: int) -> str:
        return f"{path}: truncated PLY: the header promises {needed} data lines, the file has {found}"

    vertex = vertex_element(elements, path)
    seen = 0
    for element in elements:  # ascii: one line per element record
        if element is vertex:
            width = len(element.props)
            table = parse_stream(lines, element.count, None, path, "vertex lines",
                                 keep=xyz_columns(element, xyz_only), truncated=lambda found: truncated(seen + found),
                                 columns=width, columns_message=lambda found: f"{path}: PLY vertex lines have {found} "
                                                                              f"values, the header names {width}")
            seen += element.count
            found = count_lines(lines, needed - seen)
            if found < needed - seen:
                raise InputError(truncated(seen + found))
            return table if len(table) else np.empty((0, width))
        found = count_lines(lines, element.count)
        seen += found
        if found < element.count:
            raise InputError(truncated(seen))
    raise AssertionError("unreachable: the header parser checked for a vertex element")


def _binary_vertices(f: BinaryIO, size: int, start: int, order: str, elements: list[PlyElement], path: Path,
                     xyz_only: bool) -> np.ndarray:
    vertex = vertex_element(elements, path)
    offset, table = start, None
    for element in elements:
        if not element.has_lists:
            dtype = element.record_dtype(order)
            need_bytes(size - offset, dtype.itemsize * element.count, path, f"PLY: the {element.name} data")
            if element is vertex:
                columns = xyz_columns(element, xyz_only)
                out = column_dtype([dtype[i] for i in columns], xyz_only) if xyz_only else np.dtype(np.float64)
                table = read_columns(f, offset, dtype, element.count, [f"f{i}" for i in columns], out, path,
                                     "PLY vertex data")
            offset += dtype.itemsize * element.count
        else:  # faces: measured (a truncated file is an error), not kept
            offset += list_element_size(f, size, offset, order, element, path)
    return table


# --- elements with list properties --------------------------------------------------------------------

def list_element_size(f: BinaryIO, size: int, offset: int, order: str, element: PlyElement, path: Path) -> int:
    """Bytes taken by the records of an element with list properties at `offset`, checked against the
    file's `size`. Triangle meshes (every record has the first one's list lengths) are checked a
    chunk at a time; other records are walked one by one."""
    count, name = element.count, element.name
    if count == 0:
        return 0
    window = _Window(f, size, path, name)
    lengths, pos = [], offset
    for p in element.props:
        n = window.list_length(pos, order, p) if len(p) == 3 else 0
        lengths.append(n)
        pos += np.dtype(p[1]).itemsize + n * (np.dtype(p[2]).itemsize if len(p) == 3 else 0)
    record = pos - offset
    fixed = _fixed_record(order, element, lengths) if record * count <= size - offset else None
    if fixed is not None and _all_lengths_are(f, offset, fixed, count, element, lengths):
        return record * count
    # Every record holds at least its counts and scalars: more records than that allows cannot fit.
    least = sum(np.dtype(p[1]).itemsize for p in element.props)
    need_bytes(size - offset, least * count, path, f"PLY: the {name} data")
    pos = offset
    for _ in range(count):
        for p in element.props:
            if len(p) == 3:
                pos += np.dtype(p[1]).itemsize + window.list_length(pos, order, p) * np.dtype(p[2]).itemsize
            else:
                pos += np.dtype(p[1]).itemsize
        if pos > size:
            need_bytes(size - offset, pos - offset, path, f"PLY: the {name} data")
    return pos - offset


def _fixed_record(order: str, element: PlyElement, lengths: list[int]) -> np.dtype | None:
    fields = []
    for i, (p, n) in enumerate(zip(element.props, lengths)):
        if len(p) == 3:
            fields += [(f"n{i}", order + p[1]), (f"v{i}", order + p[2], (n,))]
        else:
            fields.append((f"s{i}", order + p[1]))
    try:
        return np.dtype(fields)
    except ValueError:  # a record over 2 GiB (numpy's limit): walk it instead
        return None


def _all_lengths_are(f: BinaryIO, offset: int, dtype: np.dtype, count: int, element: PlyElement,
                     lengths: list[int]) -> bool:
    """Whether every one of `count` records of `dtype` at `offset` has the list lengths `lengths`."""
    checks = [(f"n{i}", n) for i, (p, n) in enumerate(zip(element.props, lengths)) if len(p) == 3]
    per_chunk = max(1, (4 << 20) // max(dtype.itemsize, 1))
    f.seek(offset)
    for start in range(0, count, per_chunk):
        n = min(per_chunk, count - start)
        records = np.frombuffer(f.read(n * dtype.itemsize), dtype=dtype, count=n)
        if not all(np.all(records[field] == length) for field, length in checks):
            return False
    return True


class _Window:
    """Random reads of a file through a buffer, for walking list records one by one."""

    def __init__(self, f: BinaryIO, size: int, path: Path, name: str) -> None:
        self.f, self.size, self.path, self.name = f, size, path, name
        self.start, self.data = 0, b""

    def list_length(self, pos: int, order: str, prop: tuple[str, ...]) -> int:
        """The count of the list property `prop` whose record starts at `pos`; >= 0."""
        width = np.dtype(prop[1]).itemsize
        if not (self.start <= pos and pos + width <= self.start + len(self.data)):
            need_bytes(self.size - pos, width, self.path, f"PLY: the {self.name} data")
            self.f.seek(pos)
            self.start, self.data = pos, self.f.read(1 << 16)
            if len(self.data) < width:
                need_bytes(len(self.data), width, self.path, f"PLY: the {self.name} data")
        n = struct.unpack_from(order + _STRUCT[prop[1]], self.data, pos - self.start)[0]
        if n < 0:
            raise InputError(f"{self.path}: PLY {self.name} list {prop[0]!r} of length {n}")
        return n
