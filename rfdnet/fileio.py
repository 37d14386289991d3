"""Atomic file output (a reader never sees a half-written file, a crash never leaves one), the checks of
where results go, and JSON input."""

from __future__ import annotations

import contextlib
import functools
import json
import os
import re
import shutil
import tempfile
import zipfile
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from rfdnet.errors import InputError


def check_output_file(path: str | os.PathLike, force: bool) -> None:
    """Refuse (InputError), before any work, an output file that is a folder, or that exists
    unless `force`."""
    path = Path(path)
    if path.is_dir():
        raise InputError(f"{path}: is a folder; name a file")
    if path.exists() and not force:
        raise InputError(f"{path}: exists; pass --force to overwrite")


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside `path`; on success it is renamed onto `path`, else removed.

    The temporary name keeps the final suffix, so writers that infer a format from it still work.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=f".tmp{path.suffix}", dir=path.parent)
    os.close(fd)
    tmp = Path(tmp)
    try:
        yield tmp
        # mkstemp makes it owner-only, and a writer may have replaced it: give it an ordinary file's mode.
        tmp.chmod(0o666 & ~_umask())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


# atomic_path's names: "." + the target's stem + mkstemp's 8 random characters + ".tmp" + its suffix.
_TEMPORARY = re.compile(r"\..+\.[a-z0-9_]{8}\.tmp(\.[^.]+)?")


def remove_temporaries(folder: str | os.PathLike) -> list[Path]:
    """Delete the temporary files atomic_path left in `folder` when its process was killed -> them.
    Only names of atomic_path's pattern go: a user's own hidden file stays."""
    stale = [p for p in Path(folder).iterdir() if _TEMPORARY.fullmatch(p.name) and p.is_file()]
    for path in stale:
        path.unlink()
    return stale


_ZIP_DATE = (1980, 1, 1, 0, 0, 0)  # fixed entry timestamps: same arrays, same bytes


def save_npz(path: str | os.PathLike, **arrays: np.ndarray) -> None:
    """np.savez_compressed, atomically and byte-reproducibly (np.savez stamps entries with the clock).

    Compression also packs bool arrays to about a bit each.
    """
    with atomic_path(path) as tmp:
        with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED) as zf:
            for key, value in arrays.items():
                info = zipfile.ZipInfo(f"{key}.npy", date_time=_ZIP_DATE)
                info.compress_type = zipfile.ZIP_DEFLATED
                with zf.open(info, "w", force_zip64=True) as f:
                    np.lib.format.write_array(f, np.asanyarray(value), allow_pickle=False)


def write_text(path: str | os.PathLike, text: str) -> None:
    """Write a text file atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)


@contextlib.contextmanager
def atomic_dir(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary folder beside `path`; on success it replaces `path`, else it is removed.

    A reader sees the old folder, then (for an instant) none, then the whole new one, never a
    half-written one. The old folder is moved aside before the rename and deleted after it.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent))
    tmp.chmod(0o777 & ~_umask())  # mkdtemp makes it owner-only; give it an ordinary folder's mode
    try:
        yield tmp
        old = None
        if path.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".old", dir=path.parent))
            os.replace(path, old / path.name)
        try:
            os.replace(tmp, path)
        except OSError:
            if old is not None:  # put the old folder back
                os.replace(old / path.name, path)
                old.rmdir()
            raise
        if old is not None:
            shutil.rmtree(old)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp)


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


def resumable_dir(path: str | os.PathLike, markers: tuple[str, ...], what: str) -> Path:
    """Create or reopen folder `path` for a command that resumes its own work there. -> the path.

    A new or empty folder, or one holding any of `markers` (names that command writes early), is
    taken; a non-empty folder of anything else is refused (InputError) so that none of a user's
    files is overwritten, and so are a file, a folder that cannot be created and one not writable.
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise InputError(f"{path}: exists and is not a directory")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"{path}: cannot create the folder ({exc.strerror or exc})") from None
    if not os.access(path, os.W_OK | os.X_OK):
        raise InputError(f"{path}: not writable")
    if not any((path / name).exists() for name in markers) and any(path.iterdir()):
        raise InputError(f"{path}: not empty and not {what} (no {markers[0]}); choose a new folder")
    return path


@contextlib.contextmanager
def atomic_output_dir(path: str | os.PathLike, force: bool) -> Iterator[Path]:
    """Yield a temporary folder to write results into; on success it becomes `path`.

    check_output_dir runs first. An existing `path` is replaced only at the end (and only with
    `force`); an exception leaves the old `path`, or nothing, and removes the temporary folder.
    """
    with atomic_dir(check_output_dir(path, force)) as tmp:
        yield tmp


@functools.cache
def _umask() -> int:
    """The process umask, read once (reading it means setting it, which is not thread-safe)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def read_json(path: str | os.PathLike, missing: str = "no such file") -> Any:
    """The JSON document at `path`; InputError "<path>: <missing>" when there is no such file and
    "<path>: not valid JSON (...)" when it does not parse."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: {missing}")
    try:
        return json.loads(path.read_text())
    except (ValueError, UnicodeDecodeError) as exc:
        detail = f"{exc.msg} at line {exc.lineno}" if isinstance(exc, json.JSONDecodeError) else exc.__class__.__name__
        raise InputError(f"{path}: not valid JSON ({detail})") from None
