"""Reading users' point clouds, and checking where results go.

`read_points` turns a scan in any common format into the scene frame's (N, 3) metres, Z up; every
problem a user can fix (missing file, unknown format, truncated data, NaNs, millimetres, ...) is an
`InputError` with one line saying what to do. Formats, by extension:

  .ply                 ascii, binary little / big endian; vertex element, faces ignored (ScanNet's
                       `_vh_clean_2.ply` included)
  .obj .off            the vertices; faces ignored
  .npy .npz            an (N, >=3) array; in an npz the `points` array, or the only array
  .xyz .txt .csv       one point a row, whitespace or comma separated, an optional header line
  .pcd                 ascii and binary (binary_compressed is refused)

Columns past x, y, z (colours, normals, ...) are read by `read_point_table` and ignored by
`read_points`. Subsampling is the caller's.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
import zipfile
from pathlib import Path
from typing import Callable, Iterator

import numpy as np
from numpy.lib.recfunctions import structured_to_unstructured

from rfdnet.data.ply import read_ply_header
from rfdnet.errors import InputError, first_line
from rfdnet.fileio import atomic_dir

MIN_POINTS = 100
MAX_EXTENT_METRES = 100.0  # no indoor scan spans 100 m; a larger one is almost surely millimetres

# Y-up (x, y, z) -> Z-up (x, -z, y): +90 degrees about +X, right-handed (det +1), +Y goes to +Z.
Y_UP_TO_Z_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def read_points(path: str | os.PathLike, up: str = "z", scale: float | None = None) -> np.ndarray:
    """A point cloud file as scene-frame points: (N, 3) float32, metres, Z up.

    up: "z" for scans already Z up; "y" for Y-up scans (most mesh tools, glTF), turned to Z up by
    (x, y, z) -> (x, -z, y). scale: multiplies the points, e.g. 0.001 for a scan in millimetres.
    Raises InputError for fewer than MIN_POINTS points, NaN or infinite coordinates, or a scan over
    MAX_EXTENT_METRES across (after `scale`), which looks like millimetres.
    """
    if up not in ("z", "y"):
        raise InputError(f"up axis must be 'z' or 'y', got {up!r}")
    if scale is not None and not (np.isfinite(scale) and scale > 0):
        raise InputError(f"scale must be a positive number, got {scale}")
    points = read_point_table(path)[:, :3]
    if len(points) < MIN_POINTS:
        raise InputError(f"{path}: {len(points)} points; rfdnet needs at least {MIN_POINTS}")
    bad = int(np.count_nonzero(~np.isfinite(points).all(axis=1)))
    if bad:
        raise InputError(f"{path}: {bad} of {len(points)} points have NaN or infinite coordinates; remove them first")
    if up == "y":
        points = points @ Y_UP_TO_Z_UP.T
    if scale is not None:
        points = points * scale
    extent = float((points.max(axis=0) - points.min(axis=0)).max())
    if extent > MAX_EXTENT_METRES and scale is None:
        raise InputError(
            f"{path}: the points span {extent:.0f} units, which looks like millimetres "
            f"(rfdnet expects metres); pass --scale 0.001"
        )
    if extent > MAX_EXTENT_METRES:
        raise InputError(f"{path}: the points span {extent:.0f} m after scaling by {scale}; rfdnet expects an "
                         f"indoor scan in metres")
    return points.astype(np.float32)


def read_point_table(path: str | os.PathLike) -> np.ndarray:
    """Every numeric per-point column of a point cloud file: (N, C) float64, C >= 3.

    Columns 0-2 are x, y, z; the rest follow in file order (PLY vertex properties such as red,
    green, blue, alpha; PCD fields; extra text or array columns). No value checks: see read_points.
    """
    path = Path(path)
    reader = _READERS.get(path.suffix.lower())
    if reader is None:
        raise InputError(f"{path}: unknown point cloud format {path.suffix!r}; supported: {', '.join(_READERS)}")
    if not path.is_file():
        raise InputError(f"{path}: no such file")
    if path.stat().st_size == 0:
        raise InputError(f"{path}: empty file")
    try:
        table = reader(path)
    except OSError as exc:  # permissions, a disk error
        raise InputError(f"{path}: cannot read it ({exc.strerror or exc})") from None
    if len(table) == 0:
        raise InputError(f"{path}: no points")
    if table.shape[1] < 3:
        raise InputError(f"{path}: {table.shape[1]} column(s) per point; need at least 3 (x, y, z)")
    return table


# --- PLY ------------------------------------------------------------------------------------------

def _read_ply(path: Path) -> np.ndarray:
    data = path.read_bytes()
    order, elements, start = read_ply_header(data, path)
    body = data[start:]
    if order is None:
        return _ply_ascii_vertices(body, elements, path)
    return _ply_binary_vertices(body, order, elements, path)


def _xyz_first(names: list[str], columns: np.ndarray) -> np.ndarray:
    """columns: (N, C) in `names` order -> (N, C) with x, y, z first, the rest in order."""
    first = [names.index(k) for k in ("x", "y", "z")]
    rest = [i for i in range(len(names)) if i not in first]
    return columns[:, first + rest]


def _ply_ascii_vertices(body: bytes, elements: list, path: Path) -> np.ndarray:
    try:
        lines = [line for line in body.decode("ascii").splitlines() if line.strip()]
    except UnicodeDecodeError:
        raise InputError(f"{path}: ascii PLY with non-text data") from None
    needed = sum(e.count for e in elements)
    if len(lines) < needed:
        raise InputError(f"{path}: truncated PLY: the header promises {needed} data lines, the file has {len(lines)}")
    start = 0
    for element in elements:  # ascii: one line per element record
        name, count, props = element.name, element.count, element.props
        if name == "vertex":
            table = _loadtxt(lines[start:start + count], None, path, "vertex lines")
            if count and table.shape[1] != len(props):
                raise InputError(
                    f"{path}: PLY vertex lines have {table.shape[1]} values, the header names {len(props)}"
                )
            return _xyz_first([p[0] for p in props], table.reshape(count, len(props)))
        start += count
    raise AssertionError("unreachable: the header parser checked for a vertex element")


def _ply_binary_vertices(body: bytes, order: str, elements: list, path: Path) -> np.ndarray:
    offset, table = 0, None
    for element in elements:
        name, count, props = element.name, element.count, element.props
        if not element.has_lists:
            dtype = np.dtype([(p[0], order + p[1]) for p in props])
            _need(body, offset, dtype.itemsize * count, path, name)
            if name == "vertex":
                records = np.frombuffer(body, dtype=dtype, count=count, offset=offset)
                table = _xyz_first([p[0] for p in props], structured_to_unstructured(records, dtype=np.float64))
            offset += dtype.itemsize * count
        else:  # faces: measured (a truncated file is an error), not kept
            offset += _ply_list_element_size(body, offset, order, count, props, path, name)
    return table


def _ply_list_element_size(body: bytes, offset: int, order: str, count: int, props: list, path: Path,
                           name: str) -> int:
    """Bytes taken by `count` records of an element with list properties, checked against `body`."""
    if count == 0:
        return 0
    # Fast path: every record has the first one's list lengths (triangle meshes); else walk them.
    lengths, pos = [], offset
    for p in props:
        _need(body, pos, np.dtype(p[1]).itemsize, path, name)
        n = int(np.frombuffer(body, dtype=order + p[1], count=1, offset=pos)[0]) if len(p) == 3 else 0
        lengths.append(n)
        pos += np.dtype(p[1]).itemsize + (n * np.dtype(p[2]).itemsize if len(p) == 3 else 0)
    fields = []
    for i, (p, n) in enumerate(zip(props, lengths)):
        fields += [(f"n{i}", order + p[1]), (f"v{i}", order + p[2], (n,))] if len(p) == 3 else [(f"s{i}", order + p[1])]
    dtype = np.dtype(fields)
    if len(body) - offset >= dtype.itemsize * count:
        records = np.frombuffer(body, dtype=dtype, count=count, offset=offset)
        if all(np.all(records[f"n{i}"] == n) for i, (p, n) in enumerate(zip(props, lengths)) if len(p) == 3):
            return dtype.itemsize * count
    pos = offset
    for _ in range(count):
        for p in props:
            size = np.dtype(p[1]).itemsize
            _need(body, pos, size, path, name)
            if len(p) == 3:
                size += int(np.frombuffer(body, dtype=order + p[1], count=1, offset=pos)[0]) * np.dtype(p[2]).itemsize
                _need(body, pos, size, path, name)
            pos += size
    return pos - offset


def _need(body: bytes, offset: int, size: int, path: Path, name: str) -> None:
    if len(body) - offset < size:
        left = max(len(body) - offset, 0)
        raise InputError(f"{path}: truncated PLY: the {name} data needs {size} more bytes, {left} left")


# --- OBJ, OFF -------------------------------------------------------------------------------------

def _read_obj(path: Path) -> np.ndarray:
    lines = [line[2:] for line in _text_lines(path) if line.startswith("v ")]
    if not lines:
        raise InputError(f"{path}: no vertex ('v x y z') lines")
    return _loadtxt(lines, None, path, "vertex lines")


def _read_off(path: Path) -> np.ndarray:
    lines = [line for line in _text_lines(path) if not line.startswith("#")]
    words = lines[0].split() if lines else []
    if not words or not words[0].endswith("OFF"):  # OFF, COFF, NOFF, ...
        raise InputError(f"{path}: not an OFF file (no 'OFF' first line)")
    if len(words) > 1:  # counts on the magic line: "OFF 8 6 0"
        counts, first = words[1:], 1
    else:
        counts, first = (lines[1].split() if len(lines) > 1 else []), 2
    if not counts or not counts[0].isdigit():
        raise InputError(f"{path}: OFF header has no vertex count")
    count = int(counts[0])
    vertex_lines = lines[first:first + count]
    if len(vertex_lines) < count:
        raise InputError(
            f"{path}: truncated OFF: the header promises {count} vertices, the file has {len(vertex_lines)}"
        )
    return _loadtxt(vertex_lines, None, path, "vertex lines")


# --- arrays and text tables -----------------------------------------------------------------------

def _read_npy(path: Path) -> np.ndarray:
    try:
        array = np.load(path, allow_pickle=False)
    except (ValueError, OSError, EOFError) as exc:
        raise InputError(f"{path}: not a readable .npy array ({first_line(exc)})") from None
    return _numeric_table(array, path)


def _read_npz(path: Path) -> np.ndarray:
    try:
        with np.load(path, allow_pickle=False) as archive:
            keys = list(archive.keys())
            if "points" in keys:
                key = "points"
            elif len(keys) == 1:
                key = keys[0]
            else:
                raise InputError(f"{path}: no 'points' array among {', '.join(keys) or 'no arrays'}")
            array = archive[key]
    except (ValueError, OSError, EOFError, zipfile.BadZipFile) as exc:
        raise InputError(f"{path}: not a readable .npz archive ({first_line(exc)})") from None
    return _numeric_table(array, path)


def _numeric_table(array: np.ndarray, path: Path) -> np.ndarray:
    if array.dtype.kind not in "fiub":
        raise InputError(f"{path}: array of {array.dtype} values; expected numbers")
    if array.ndim != 2:
        raise InputError(f"{path}: array of shape {array.shape}; expected (N, 3) or more columns")
    return array.astype(np.float64)


def _read_text_table(path: Path) -> np.ndarray:
    lines = [line for line in _text_lines(path) if not line.startswith(("#", "//"))]
    if not lines:
        raise InputError(f"{path}: no data lines")
    delimiter = "," if "," in lines[-1] else None
    try:
        [float(w) for w in lines[0].split(delimiter)]
    except ValueError:  # one header line, e.g. "x,y,z,r,g,b"
        lines = lines[1:]
        if not lines:
            raise InputError(f"{path}: only a header line, no points") from None
    return _loadtxt(lines, delimiter, path, "rows")


def _text_lines(path: Path) -> list[str]:
    """Non-empty stripped lines of a text file."""
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise InputError(f"{path}: not a text file") from None
    return [s for s in (line.strip() for line in text.splitlines()) if s]


def _loadtxt(lines: list, delimiter: str | None, path: Path, what: str) -> np.ndarray:
    """Numbers of text lines: (len(lines), C) float64; ragged or non-numeric lines are an InputError."""
    if not lines:
        return np.empty((0, 0))
    try:
        return np.loadtxt(lines, dtype=np.float64, delimiter=delimiter, ndmin=2, comments=None)
    except ValueError as exc:
        # numpy's message names the row; drop its advice about `usecols`, which is about its API
        raise InputError(f"{path}: cannot read the {what} as numbers: {first_line(exc).split(';')[0]}") from None


# --- PCD ------------------------------------------------------------------------------------------

_PCD_TYPES = {("F", 4): "f4", ("F", 8): "f8", ("I", 1): "i1", ("I", 2): "i2", ("I", 4): "i4", ("I", 8): "i8",
              ("U", 1): "u1", ("U", 2): "u2", ("U", 4): "u4", ("U", 8): "u8"}


def _read_pcd(path: Path) -> np.ndarray:
    data = path.read_bytes()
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
    fields = header.get("FIELDS", [])
    if not {"x", "y", "z"} <= set(fields):
        raise InputError(f"{path}: PCD FIELDS has no x, y, z (has {' '.join(fields) or 'none'})")
    try:
        sizes = [int(s) for s in header.get("SIZE", [])]
        counts = [int(c) for c in header.get("COUNT", ["1"] * len(fields))]
        width, height = int(header.get("WIDTH", ["0"])[0]), int(header.get("HEIGHT", ["1"])[0])
        num_points = int(header.get("POINTS", [str(width * height)])[0])
    except ValueError:
        raise InputError(f"{path}: malformed PCD header (SIZE, COUNT, WIDTH, HEIGHT or POINTS)") from None
    types = header.get("TYPE", [])
    if not (len(sizes) == len(types) == len(counts) == len(fields)):
        raise InputError(f"{path}: PCD FIELDS, SIZE, TYPE and COUNT have different lengths")
    names = [f if c == 1 else f"{f}_{i}" for f, c in zip(fields, counts) for i in range(c)]
    keep = [i for i, n in enumerate(names) if not n.startswith("_")]  # PCL pads binary records with "_" fields
    mode = header["DATA"][0].lower() if header["DATA"] else ""
    if mode == "binary_compressed":
        raise InputError(f"{path}: binary_compressed PCD is not supported; save it as binary or ascii "
                         "(e.g. pcl_convert_pcd_ascii_binary in.pcd out.pcd 1)")
    if mode == "ascii":
        lines = [line for line in data[offset:].decode("ascii", errors="replace").splitlines() if line.strip()]
        if len(lines) < num_points:
            raise InputError(
                f"{path}: truncated PCD: the header promises {num_points} points, the file has {len(lines)}"
            )
        table = _loadtxt(lines[:num_points], None, path, "points")
        if num_points and table.shape[1] != len(names):
            raise InputError(f"{path}: PCD rows have {table.shape[1]} values, FIELDS and COUNT describe {len(names)}")
    elif mode == "binary":
        try:
            # positional field names: PCL repeats "_" for padding
            dtype = np.dtype([(f"f{i}", "<" + _PCD_TYPES[(t, size)], (c,))
                              for i, (t, size, c) in enumerate(zip(types, sizes, counts))])
        except KeyError:
            pairs = " ".join(f"{t}{size}" for t, size in zip(types, sizes))
            raise InputError(f"{path}: unknown PCD TYPE/SIZE pair among {pairs}") from None
        need = dtype.itemsize * num_points
        if len(data) - offset < need:
            raise InputError(f"{path}: truncated PCD: the points need {need} bytes, {len(data) - offset} left")
        records = np.frombuffer(data, dtype=dtype, count=num_points, offset=offset)
        table = np.concatenate([records[f].astype(np.float64) for f in dtype.names], axis=1)
    else:
        raise InputError(f"{path}: unknown PCD DATA kind {mode!r}; expected ascii or binary")
    return _xyz_first([names[i] for i in keep], table.reshape(num_points, len(names))[:, keep])


_READERS: dict[str, Callable[[Path], np.ndarray]] = {
    ".ply": _read_ply, ".obj": _read_obj, ".off": _read_off, ".npy": _read_npy, ".npz": _read_npz,
    ".xyz": _read_text_table, ".txt": _read_text_table, ".csv": _read_text_table, ".pcd": _read_pcd,
}


# --- output folders -------------------------------------------------------------------------------

def check_output_dir(path: str | os.PathLike, force: bool) -> Path:
    """Check that results can go to folder `path`, before any work is done; -> the absolute path.

    Refuses (InputError) a path that is a file, an existing non-empty folder unless `force`, the
    current folder or one above it, and a location that cannot be written (a file on the way to it,
    no permission, read-only disk).
    """
    path = Path(path).absolute()
    if path.exists() and not path.is_dir():
        raise InputError(f"{path}: exists and is not a folder")
    if path.is_dir() and any(path.iterdir()) and not force:
        raise InputError(f"{path}: exists; pass --force to overwrite")
    cwd = Path.cwd().resolve()
    if path.resolve() == cwd or path.resolve() in cwd.parents:  # --force would delete the user's folder
        raise InputError(f"{path}: is the current folder or holds it; name a new output folder")
    # The results are built in a sibling folder and renamed into place: the parent must be writable.
    ancestor = path.parent
    while not ancestor.exists():
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise InputError(f"{path}: cannot create it, {ancestor} is a file")
    try:
        with tempfile.TemporaryDirectory(prefix=".rfdnet-write-test.", dir=ancestor):
            pass
    except OSError as exc:
        raise InputError(f"{path}: cannot write to {ancestor} ({exc.strerror or exc})") from None
    return path


@contextlib.contextmanager
def atomic_output_dir(path: str | os.PathLike, force: bool) -> Iterator[Path]:
    """Yield a temporary folder to write results into; on success it becomes `path`.

    check_output_dir runs first. An existing `path` is replaced only at the end (and only with
    `force`); an exception leaves the old `path`, or nothing, and removes the temporary folder.
    """
    with atomic_dir(check_output_dir(path, force)) as tmp:
        yield tmp
