"""NPY and NPZ: numpy's array files, read without trusting their headers.

An .npy header states a shape and a dtype; numpy allocates what it states before it reads, so a
header that claims 10^12 rows is a MemoryError (or, with overcommit, a swap storm). Here every
claim is checked against the bytes there are first: the file's size for .npy (which is then
memory-mapped, so only the columns kept are copied), the member's size for an .npz member, and
for a compressed member, deflate's largest ratio times its compressed size.

`load_npz` is also the scene and shape files' loader (rfdnet.data.scene).
"""

from __future__ import annotations

import ast
import struct
import zipfile
import zlib
from pathlib import Path
from typing import BinaryIO, Sequence

import numpy as np

from rfdnet.errors import InputError, first_line

MAGIC = b"\x93NUMPY"
MAX_HEADER_BYTES = 1 << 16  # numpy writes a few hundred bytes and refuses to read more than 10,000
MAX_DEFLATE_RATIO = 1032  # deflate never expands data by more than this (zlib's technical notes)
NUMERIC_KINDS = "fiub"

# What zipfile and zlib raise for a damaged archive, beyond OSError and ValueError: bad records,
# a flipped compression-method or encryption flag, corrupt deflate streams, short reads.
ZIP_ERRORS = (zipfile.BadZipFile, zlib.error, NotImplementedError, RuntimeError, EOFError, OSError, ValueError,
              struct.error, OverflowError, KeyError)


def read_npy_header(f: BinaryIO, path: Path, what: str) -> tuple[tuple[int, ...], bool, np.dtype, int]:
    """(shape, fortran_order, dtype, header bytes) of the .npy stream `f` at its start.

    InputError "<path>: not a readable <what> (...)" for a bad magic, version or header.
    """
    start = f.read(10)
    if len(start) < 10 or not start.startswith(MAGIC):
        raise InputError(f"{path}: not a readable {what} (no .npy magic)")
    major = start[6]
    if major == 1:
        length, prefix = struct.unpack("<H", start[8:10])[0], 10
    elif major in (2, 3):
        more = f.read(2)
        if len(more) < 2:
            raise InputError(f"{path}: not a readable {what} (truncated header)")
        length, prefix = struct.unpack("<I", start[8:10] + more)[0], 12
    else:
        raise InputError(f"{path}: not a readable {what} (.npy version {major})")
    if length > MAX_HEADER_BYTES:
        raise InputError(f"{path}: not a readable {what} (a header of {length} bytes)")
    text = f.read(length)
    if len(text) < length:
        raise InputError(f"{path}: not a readable {what} (truncated header)")
    try:
        header = ast.literal_eval(text.decode("utf-8" if major == 3 else "latin1"))
        if not isinstance(header, dict) or set(header) != {"descr", "fortran_order", "shape"}:
            raise ValueError("the header is not a dict of descr, fortran_order and shape")
        shape, fortran, descr = header["shape"], header["fortran_order"], header["descr"]
        if not (isinstance(shape, tuple) and all(isinstance(n, int) and n >= 0 for n in shape)):
            raise ValueError(f"shape {shape!r}")
        if not isinstance(fortran, bool):
            raise ValueError(f"fortran_order {fortran!r}")
        dtype = np.lib.format.descr_to_dtype(descr)
    # literal_eval and numpy's dtype parser raise any of these for a damaged header
    except (ValueError, TypeError, SyntaxError, MemoryError, RecursionError, KeyError, IndexError) as exc:
        raise InputError(f"{path}: not a readable {what} ({first_line(exc)})") from None
    return shape, fortran, dtype, prefix + length


def _check_numeric(dtype: np.dtype, path: Path) -> None:
    if dtype.kind not in NUMERIC_KINDS or dtype.names is not None or dtype.subdtype is not None:
        raise InputError(f"{path}: array of {dtype} values; expected numbers")


def _data_bytes(shape: tuple[int, ...], dtype: np.dtype) -> int:
    count = 1
    for n in shape:
        count *= n
    return count * dtype.itemsize


def numeric_table(array: np.ndarray, path: Path, xyz_only: bool) -> np.ndarray:
    """An (N, C) numeric array -> float64 (N, C), or its first three columns when xyz_only, float32
    where that is exact. A fresh array, never a view of the file."""
    _check_numeric(array.dtype, path)
    if array.ndim != 2:
        raise InputError(f"{path}: array of shape {array.shape}; expected (N, 3) or more columns")
    if xyz_only:
        exact = array.dtype.kind in "iub" and array.dtype.itemsize <= 2 or array.dtype in (np.float16, np.float32)
        return np.array(array[:, :3], dtype=np.float32 if exact else np.float64)
    return np.array(array, dtype=np.float64)


def read_npy(path: Path, xyz_only: bool) -> np.ndarray:
    what = ".npy array"
    with open(path, "rb") as f:
        shape, fortran, dtype, offset = read_npy_header(f, path, what)
    _check_numeric(dtype, path)
    if len(shape) != 2:
        raise InputError(f"{path}: array of shape {shape}; expected (N, 3) or more columns")
    need, have = _data_bytes(shape, dtype), path.stat().st_size - offset
    if need > have:
        raise InputError(f"{path}: not a readable {what} (truncated: the header's shape {shape} needs {need} "
                         f"bytes of data, the file has {have})")
    if need == 0:
        return np.empty(shape)
    mapped = np.memmap(path, dtype=dtype, mode="r", offset=offset, shape=shape, order="F" if fortran else "C")
    try:
        return numeric_table(mapped, path, xyz_only)
    finally:
        del mapped


# --- NPZ ----------------------------------------------------------------------------------------------

def _read_member(archive: zipfile.ZipFile, name: str, path: Path, what: str) -> np.ndarray:
    info = archive.getinfo(name)
    # The central directory's sizes are claims too: the compressed bytes must lie in the file.
    if info.compress_size > path.stat().st_size:
        raise InputError(f"{path}: not a readable {what} ({name} claims {info.compress_size} compressed bytes, "
                         f"more than the file's {path.stat().st_size})")
    if info.compress_type == zipfile.ZIP_STORED:
        limit = info.compress_size
    elif info.compress_type == zipfile.ZIP_DEFLATED:
        limit = MAX_DEFLATE_RATIO * info.compress_size + 1024
    else:
        raise InputError(f"{path}: {name} uses zip compression method {info.compress_type}; rfdnet reads "
                         "stored or deflated members (np.savez, np.savez_compressed)")
    if info.file_size > limit:
        raise InputError(f"{path}: not a readable {what} ({name} claims {info.file_size} bytes, more than "
                         f"its {info.compress_size} compressed bytes can hold)")
    with archive.open(info) as member:
        shape, fortran, dtype, offset = read_npy_header(member, path, what)
        if dtype.hasobject:
            raise InputError(f"{path}: {name} holds Python objects; expected numbers or text")
        need = _data_bytes(shape, dtype)
        if need > info.file_size - offset:
            raise InputError(f"{path}: not a readable {what} (truncated: {name}'s shape {shape} needs {need} bytes, "
                             f"the member has {max(info.file_size - offset, 0)})")
        raw = np.empty(need, np.uint8)
        view, got = memoryview(raw), 0
        while got < need:
            n = member.readinto(view[got:])
            if not n:
                raise InputError(f"{path}: not a readable {what} (truncated: {name} ends after {got} of "
                                 f"{need} bytes)")
            got += n
        member.read(1)  # reach the member's end, so that zipfile checks its CRC
    return raw.view(dtype).reshape(shape, order="F" if fortran else "C")


def npz_keys(archive: zipfile.ZipFile) -> list[str]:
    """The arrays of an archive: members named <key>.npy, as np.load names them."""
    return [n[:-4] for n in archive.namelist() if n.endswith(".npy")]


def load_npz(path: Path, keys: Sequence[str] | None, what: str) -> dict[str, np.ndarray]:
    """Arrays `keys` of the .npz archive at `path` (all of them when None); a missing one is an InputError.

    Every damage (not a zip, a bad member, a header claiming more than there is, a CRC mismatch)
    is InputError "<path>: not a readable <what> (...)".
    """
    try:
        with zipfile.ZipFile(path) as archive:
            names = npz_keys(archive)
            if keys is None:
                keys = names
            missing = [k for k in keys if k not in names]
            if missing:
                raise InputError(f"{path}: missing arrays {', '.join(missing)}")
            return {k: _read_member(archive, k + ".npy", path, what) for k in keys}
    except InputError:
        raise
    except ZIP_ERRORS as exc:
        raise InputError(f"{path}: not a readable {what} ({first_line(exc)})") from None


def read_npz(path: Path, xyz_only: bool) -> np.ndarray:
    what = ".npz archive"
    try:
        with zipfile.ZipFile(path) as archive:
            keys = npz_keys(archive)
            if "points" in keys:
                key = "points"
            elif len(keys) == 1:
                key = keys[0]
            else:
                raise InputError(f"{path}: no 'points' array among {', '.join(keys) or 'no arrays'}")
            array = _read_member(archive, key + ".npy", path, what)
    except InputError:
        raise
    except ZIP_ERRORS as exc:
        raise InputError(f"{path}: not a readable {what} ({first_line(exc)})") from None
    return numeric_table(array, path, xyz_only)
