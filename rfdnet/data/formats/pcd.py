"""PCD (the Point Cloud Library's format), ascii and binary; binary_compressed is refused.

The header is `KEY value...` lines up to `DATA ascii|binary`: FIELDS, SIZE, TYPE, COUNT (one word
each per field), WIDTH, HEIGHT, POINTS. PCL pads binary records with fields named "_".
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rfdnet.data.formats.binary import column_dtype, read_columns
from rfdnet.data.formats.text import parse_stream, text_lines
from rfdnet.errors import InputError

_PCD_TYPES = {("F", 4): "f4", ("F", 8): "f8", ("I", 1): "i1", ("I", 2): "i2", ("I", 4): "i4", ("I", 8): "i8",
              ("U", 1): "u1", ("U", 2): "u2", ("U", 4): "u4", ("U", 8): "u8"}
MAX_HEADER_BYTES = 1 << 20
MAX_VALUES_PER_POINT = 1 << 16  # PCL's widest descriptors hold a few thousand values


def read_pcd(path: Path, xyz_only: bool) -> np.ndarray:
    size = path.stat().st_size
    with open(path, "rb") as f:
        data = f.read(MAX_HEADER_BYTES)
        header, offset = _header(data, path)
        fields, sizes, types, counts, num_points = _layout(header, path)
        names = [f if c == 1 else f"{f}_{i}" for f, c in zip(fields, counts) for i in range(c)]
        keep = [i for i, n in enumerate(names) if not n.startswith("_")]  # PCL's padding fields: "_"
        kept = [names[i] for i in keep]
        order = [kept.index(k) for k in ("x", "y", "z")]
        order += [] if xyz_only else [i for i in range(len(kept)) if i not in order]
        columns = [keep[i] for i in order]  # indices into `names`, the per-point values in file order
        mode = header["DATA"][0].lower() if header["DATA"] else ""
        if mode == "binary_compressed":
            raise InputError(f"{path}: binary_compressed PCD is not supported; save it as binary or ascii "
                             "(e.g. pcl_convert_pcd_ascii_binary in.pcd out.pcd 1)")
        if mode == "ascii":
            f.seek(offset)
            lines = text_lines(f, path, encoding="ascii", errors="replace")
            table = parse_stream(
                lines, num_points, None, path, "points", keep=columns,
                truncated=lambda found: f"{path}: truncated PCD: the header promises {num_points} points, the file "
                                        f"has {found}",
                columns=len(names),
                columns_message=lambda found: f"{path}: PCD rows have {found} values, FIELDS and COUNT describe "
                                              f"{len(names)}",
            )
            return table if len(table) else np.empty((0, len(columns)))
        if mode == "binary":
            try:
                # positional field names: PCL repeats "_" for padding
                dtype = np.dtype([(f"f{i}", "<" + _PCD_TYPES[(t, s)], (c,))
                                  for i, (t, s, c) in enumerate(zip(types, sizes, counts))])
            except KeyError:
                pairs = " ".join(f"{t}{s}" for t, s in zip(types, sizes))
                raise InputError(f"{path}: unknown PCD TYPE/SIZE pair among {pairs}") from None
            need = dtype.itemsize * num_points
            if size - offset < need:
                raise InputError(f"{path}: truncated PCD: the points need {need} bytes, {size - offset} left")
            if xyz_only:  # x, y, z are single-value fields (checked)
                xyz = [f"f{fields.index(axis)}" for axis in ("x", "y", "z")]
                out = column_dtype([dtype[name].base for name in xyz], xyz_only=True)
                return read_columns(f, offset, dtype, num_points, xyz, out, path, "PCD points")
            table = read_columns(f, offset, dtype, num_points, list(dtype.names), np.dtype(np.float64), path,
                                 "PCD points")  # (N, len(names))
            return table[:, columns]
        raise InputError(f"{path}: unknown PCD DATA kind {mode!r}; expected ascii or binary")


def _header(data: bytes, path: Path) -> tuple[dict[str, list[str]], int]:
    """The header's KEY -> words, and the offset of the data after the DATA line."""
    header: dict[str, list[str]] = {}
    offset = 0
    while "DATA" not in header:
        newline = data.find(b"\n", offset)
        if newline < 0:
            raise InputError(f"{path}: truncated PCD header (no DATA line)")
        try:
            words = data[offset:newline].decode("ascii").split()
        except UnicodeDecodeError:
            raise InputError(f"{path}: not a PCD file (binary header)") from None
        offset = newline + 1
        if words and not words[0].startswith("#"):
            header[words[0].upper()] = words[1:]
    return header, offset


def _layout(header: dict[str, list[str]], path: Path) -> tuple[list[str], list[int], list[str], list[int], int]:
    """(FIELDS, SIZE, TYPE, COUNT, the number of points), checked."""
    fields = header.get("FIELDS", [])
    if not {"x", "y", "z"} <= set(fields):
        raise InputError(f"{path}: PCD FIELDS has no x, y, z (has {' '.join(fields) or 'none'})")
    try:
        sizes = [int(s) for s in header.get("SIZE", [])]
        counts = [int(c) for c in header.get("COUNT", ["1"] * len(fields))]
        width, height = int(header.get("WIDTH", ["0"])[0]), int(header.get("HEIGHT", ["1"])[0])
        num_points = int(header.get("POINTS", [str(width * height)])[0])
    except (ValueError, IndexError):
        raise InputError(f"{path}: malformed PCD header (SIZE, COUNT, WIDTH, HEIGHT or POINTS)") from None
    types = header.get("TYPE", [])
    if not (len(sizes) == len(types) == len(counts) == len(fields)):
        raise InputError(f"{path}: PCD FIELDS, SIZE, TYPE and COUNT have different lengths")
    if num_points < 0 or min(counts) < 1:
        raise InputError(f"{path}: malformed PCD header (a negative POINTS or a COUNT below 1)")
    if sum(counts) > MAX_VALUES_PER_POINT:
        raise InputError(f"{path}: PCD COUNT adds up to {sum(counts)} values a point; at most "
                         f"{MAX_VALUES_PER_POINT} are read")
    for axis in ("x", "y", "z"):
        if fields.count(axis) > 1 or counts[fields.index(axis)] != 1:
            raise InputError(f"{path}: PCD field {axis} must appear once, with COUNT 1")
    return fields, sizes, types, counts, num_points
