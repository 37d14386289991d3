"""The PLY header, shared by the point-cloud reader (data/io.py) and the ScanNet mesh reader.

A header is `ply`, a `format` line (ascii, binary_little_endian, binary_big_endian), `element NAME
COUNT` lines each followed by its `property TYPE NAME` / `property list COUNT_TYPE ITEM_TYPE NAME`
lines, and `end_header`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from rfdnet.errors import InputError

PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}
PLY_FORMATS = {"ascii": None, "binary_little_endian": "<", "binary_big_endian": ">"}


@dataclass
class PlyElement:
    """One element of a header: props are (name, numpy type) or, for a list, (name, count type, item type)."""

    name: str
    count: int
    props: list[tuple[str, ...]]

    @property
    def has_lists(self) -> bool:
        return any(len(p) == 3 for p in self.props)


def read_ply_header(data: bytes, path: Path) -> tuple[str | None, list[PlyElement], int]:
    """Parse the header at the start of `data`, the bytes of a PLY file.

    -> (byte order '<' / '>', None for ascii; the elements; the offset where the data begins).
    Checks the magic, the format, every header line and that there is a vertex element with x, y, z.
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
            elements[-1].props.append((words[4], PLY_TYPES[words[2]], PLY_TYPES[words[3]]))
        else:
            raise InputError(f"{path}: malformed PLY header line {line.strip()!r}")
    if fmt not in PLY_FORMATS:
        raise InputError(f"{path}: unknown PLY format {fmt!r}; expected one of {', '.join(PLY_FORMATS)}")
    vertex = next((e for e in elements if e.name == "vertex"), None)
    if vertex is None:
        raise InputError(f"{path}: PLY file has no vertex element")
    names = [p[0] for p in vertex.props]
    if not {"x", "y", "z"} <= set(names):
        raise InputError(f"{path}: PLY vertex element has no x, y, z properties (has {', '.join(names)})")
    if vertex.has_lists:
        raise InputError(f"{path}: PLY vertex element with list properties is not supported")
    return PLY_FORMATS[fmt], elements, newline + 1
