"""Reading users' point clouds.

`read_points` turns a scan in any common format into the scene frame's (N, 3) metres, Z up; every
problem a user can fix (missing file, unknown format, truncated data, NaNs, millimetres, ...) is an
`InputError` with one line saying what to do, and nothing else escapes. Formats, by extension (the
readers are in rfdnet/data/formats/):

  .ply                 ascii, binary little / big endian; vertex element, faces ignored (ScanNet's
                       `_vh_clean_2.ply` included)
  .obj .off            the vertices; faces ignored
  .npy .npz            an (N, >=3) array; in an npz the `points` array, or the only array
  .xyz .txt .csv       one point a row, whitespace or comma separated, an optional header line
  .pcd                 ascii and binary (binary_compressed is refused)

Columns past x, y, z (colours, normals, ...) are read by `read_point_table` and ignored by
`read_points`, which reads x, y, z alone, a few MiB at a time (a 10M-point scan costs its (N, 3)
float32 output and little more). Subsampling is the caller's.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Callable

import numpy as np

from rfdnet.data.formats.npy import read_npy, read_npz
from rfdnet.data.formats.pcd import read_pcd
from rfdnet.data.formats.ply import read_ply
from rfdnet.data.formats.text import read_obj, read_off, read_text_table
from rfdnet.errors import InputError

MIN_POINTS = 100
MAX_EXTENT_METRES = 100.0  # no indoor scan spans 100 m; a larger one is almost surely millimetres
_ROWS_PER_CHECK = 1 << 20  # NaN checks go a million points at a time, for small temporaries


def read_points(path: str | os.PathLike, up: str = "z", scale: float | None = None) -> np.ndarray:
    """A point cloud file as scene-frame points: (N, 3) float32, metres, Z up.

    up: "z" for scans already Z up; "y" for Y-up scans (most mesh tools, glTF), turned to Z up by
    (x, y, z) -> (x, -z, y). scale: multiplies the points, e.g. 0.001 for a scan in millimetres.
    Raises InputError for fewer than MIN_POINTS points, NaN or infinite coordinates, or a scan over
    MAX_EXTENT_METRES across (after `scale`), which looks like millimetres; and for every file it
    cannot read. It raises nothing else.
    """
    if not isinstance(up, str) or up not in ("z", "y"):
        raise InputError(f"up axis must be 'z' or 'y', got {up!r}")
    if scale is not None:
        try:
            scale = float(scale)
        except (TypeError, ValueError):
            raise InputError(f"scale must be a positive number, got {scale!r}") from None
        if not (np.isfinite(scale) and scale > 0):
            raise InputError(f"scale must be a positive number, got {scale}")
    points = _read_table(path, xyz_only=True)  # (N, 3) float32 or float64, the reader's own copy
    if len(points) < MIN_POINTS:
        raise InputError(f"{path}: {len(points)} points; rfdnet needs at least {MIN_POINTS}")
    bad = sum(int(np.count_nonzero(~np.isfinite(points[i:i + _ROWS_PER_CHECK]).all(axis=1)))
              for i in range(0, len(points), _ROWS_PER_CHECK))
    if bad:
        raise InputError(f"{path}: {bad} of {len(points)} points have NaN or infinite coordinates; remove them first")
    if up == "y":  # (x, y, z) -> (x, -z, y), in place
        y = points[:, 1].copy()
        np.negative(points[:, 2], out=points[:, 1])
        points[:, 2] = y
    with np.errstate(over="ignore"):
        if scale is not None:  # in float64 whatever the storage, rounded once
            np.multiply(points, scale, out=points, dtype=np.float64, casting="same_kind")
        points = points.astype(np.float32, copy=False)
    low, high = points.min(axis=0).astype(np.float64), points.max(axis=0).astype(np.float64)
    if not (np.isfinite(low).all() and np.isfinite(high).all()):  # only scaling can make them so
        raise InputError(f"{path}: the points reach beyond float32's range after scaling by {scale}; rfdnet "
                         f"expects an indoor scan in metres")
    extent = float((high - low).max())
    if extent > MAX_EXTENT_METRES and scale is None:
        raise InputError(
            f"{path}: the points span {extent:.0f} units, which looks like millimetres "
            f"(rfdnet expects metres); pass --scale 0.001"
        )
    if extent > MAX_EXTENT_METRES:
        raise InputError(f"{path}: the points span {extent:.0f} m after scaling by {scale}; rfdnet expects an "
                         f"indoor scan in metres")
    return points


def read_point_table(path: str | os.PathLike) -> np.ndarray:
    """Every numeric per-point column of a point cloud file: (N, C) float64, C >= 3.

    Columns 0-2 are x, y, z; the rest follow in file order (PLY vertex properties such as red,
    green, blue, alpha; PCD fields; extra text or array columns). No value checks: see read_points.
    """
    return _read_table(path, xyz_only=False)


def _read_table(path: str | os.PathLike, xyz_only: bool) -> np.ndarray:
    """read_point_table, or with xyz_only its first three columns (float32 where that is exact)."""
    try:
        path = Path(path)
    except TypeError:
        raise InputError(f"not a file path: {path!r}") from None
    reader = _READERS.get(path.suffix.lower())
    if reader is None:
        raise InputError(f"{path}: unknown point cloud format {path.suffix!r}; supported: {', '.join(_READERS)}")
    if not path.is_file():
        raise InputError(f"{path}: no such file")
    try:
        if path.stat().st_size == 0:
            raise InputError(f"{path}: empty file")
        table = reader(path, xyz_only)
    except OSError as exc:  # permissions, a disk error
        raise InputError(f"{path}: cannot read it ({exc.strerror or exc})") from None
    if len(table) == 0:
        raise InputError(f"{path}: no points")
    if table.shape[1] < 3:
        raise InputError(f"{path}: {table.shape[1]} column(s) per point; need at least 3 (x, y, z)")
    return table


_READERS: dict[str, Callable[[Path, bool], np.ndarray]] = {
    ".ply": read_ply, ".obj": read_obj, ".off": read_off, ".npy": read_npy, ".npz": read_npz,
    ".xyz": read_text_table, ".txt": read_text_table, ".csv": read_text_table, ".pcd": read_pcd,
}
