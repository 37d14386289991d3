"""Fixed-size binary records (PLY elements, PCD points) read in bounded chunks, columns picked out.

A 10M-point scan is read a few MiB at a time into the output's columns, so reading holds the
output and one chunk, not the whole file or a float64 copy of every property.
"""

from __future__ import annotations

from pathlib import Path
from typing import BinaryIO, Sequence

import numpy as np

from rfdnet.errors import InputError

CHUNK_BYTES = 4 << 20

# Types whose every value a float32 holds exactly: x, y, z of these come back as float32.
EXACT_IN_FLOAT32 = {"f2", "f4", "i1", "u1", "i2", "u2"}


def column_dtype(types: Sequence[np.dtype], xyz_only: bool) -> np.dtype:
    """The output type of columns of `types`: float32 when xyz_only and each is exact in it, else float64."""
    if xyz_only and all(f"{t.kind}{t.itemsize}" in EXACT_IN_FLOAT32 for t in types):
        return np.dtype(np.float32)
    return np.dtype(np.float64)


def need_bytes(have: int, need: int, path: Path, what: str) -> None:
    """InputError unless `have` bytes hold `need`."""
    if need > have:
        raise InputError(f"{path}: truncated {what} needs {need} bytes, {max(have, 0)} left")


def read_columns(f: BinaryIO, offset: int, dtype: np.dtype, count: int, fields: Sequence[str],
                 out_dtype: np.dtype, path: Path, what: str) -> np.ndarray:
    """`count` records of `dtype` at byte `offset` of `f` -> (count, len(fields)) of `out_dtype`.

    The caller has checked that the file holds them; a file that shrinks meanwhile is an InputError.
    A field may be a subarray (a PCD field with COUNT > 1): it fills that many columns.
    """
    widths = [int(np.prod(dtype[name].shape)) for name in fields]
    out = np.empty((count, sum(widths)), out_dtype)
    per_chunk = max(1, CHUNK_BYTES // max(dtype.itemsize, 1))
    buffer = np.empty(min(per_chunk, count) * dtype.itemsize, np.uint8)
    f.seek(offset)
    for start in range(0, count, per_chunk):
        n = min(per_chunk, count - start)
        view = buffer[: n * dtype.itemsize]
        if f.readinto(view) != len(view):
            raise InputError(f"{path}: truncated {what} (the file changed while it was read)")
        records = view.view(dtype)
        column = 0
        for name, width in zip(fields, widths):
            out[start:start + n, column:column + width] = records[name].reshape(n, width)
            column += width
    return out
