"""Text formats: OBJ, OFF, XYZ / TXT / CSV; and the line streaming the ascii PLY and PCD bodies share.

A text file is read line by line and parsed some tens of thousands of rows at a time, so a large
scan never exists as one Python list of lines beside its numbers.
"""

from __future__ import annotations

import io
import re
import sys
from itertools import islice
from pathlib import Path
from typing import BinaryIO, Callable, Iterable, Iterator, Sequence

import numpy as np

from rfdnet.errors import InputError, first_line

ROWS_PER_CHUNK = 1 << 16


def text_lines(f: BinaryIO, path: Path, encoding: str = "utf-8", errors: str = "strict",
               message: str = "not a text file") -> Iterator[str]:
    """The stripped non-empty lines of binary file `f` from where it stands, decoded on the way.

    Undecodable bytes raise InputError "<path>: <message>" when the line holding them is reached. Line
    ends are \\n, \\r\\n and \\r.
    """
    text = io.TextIOWrapper(f, encoding=encoding, errors=errors, newline=None)
    try:
        for line in text:
            stripped = line.strip()
            if stripped:
                yield stripped
    except UnicodeDecodeError:
        raise InputError(f"{path}: {message}") from None


def parse_rows(lines: Iterable[str], delimiter: str | None, path: Path, what: str) -> np.ndarray:
    """Numbers of text lines: (len(lines), C) float64; ragged or non-numeric lines are an InputError.

    numpy's message names the row; it is counted from the first of `lines` (see parse_stream).
    """
    lines = list(lines)
    if not lines:
        return np.empty((0, 0))
    try:
        return np.loadtxt(lines, dtype=np.float64, delimiter=delimiter, ndmin=2, comments=None)
    except ValueError as exc:
        # drop numpy's advice about `usecols`, which is about its API
        raise InputError(f"{path}: cannot read the {what} as numbers: {first_line(exc).split(';')[0]}") from None


def parse_stream(lines: Iterator[str], count: int | None, delimiter: str | None, path: Path, what: str,
                 keep: int | Sequence[int] | None = None, truncated: Callable[[int], str] | None = None,
                 columns: int | None = None, columns_message: Callable[[int], str] | None = None) -> np.ndarray:
    """Parse up to `count` rows (all of them when None) of `lines`, a chunk at a time.

    -> (rows, C) float64; with `keep`, only the first `keep` columns (as many as there are) or the
    columns of index `keep`. Every row must have as many values as the first; with `columns`, that
    many, else InputError `columns_message(values found)`. InputError `truncated(lines found)` is
    raised, before the last chunk is parsed, when fewer than `count` lines are left. Memory follows
    the rows parsed, never `count`.
    """
    parts: list[np.ndarray] = []
    row, width = 0, None
    while count is None or row < count:
        want = ROWS_PER_CHUNK if count is None else min(ROWS_PER_CHUNK, count - row)
        block = list(islice(lines, want))
        if count is not None and len(block) < want and truncated is not None:
            raise InputError(truncated(row + len(block)))
        if not block:
            break
        try:
            table = parse_rows(block, delimiter, path, what)
        except InputError as exc:  # numpy counts rows from the block's first; count them from the file's
            raise InputError(re.sub(r"at row (\d+)", lambda m: f"at row {int(m.group(1)) + row}", str(exc))) from None
        if columns is not None and table.shape[1] != columns:
            raise InputError(columns_message(table.shape[1]))
        if width is not None and table.shape[1] != width:
            raise InputError(f"{path}: cannot read the {what} as numbers: the number of columns changed from "
                             f"{width} to {table.shape[1]} at row {row + 1}")
        width = table.shape[1]
        if isinstance(keep, int):
            table = table if keep >= width else np.array(table[:, :keep])
        elif keep is not None:
            table = table[:, list(keep)]
        parts.append(table)
        row += len(block)
        if len(block) < want:
            break
    return np.concatenate(parts) if len(parts) > 1 else parts[0] if parts else np.empty((0, 0))


def count_lines(lines: Iterator[str], limit: int) -> int:
    """How many of `lines` there are, counting at most `limit`."""
    return sum(1 for _ in islice(lines, min(limit, sys.maxsize)))


# --- OBJ, OFF -------------------------------------------------------------------------------------

def read_obj(path: Path, xyz_only: bool) -> np.ndarray:
    with open(path, "rb") as f:
        vertices = (line[2:] for line in text_lines(f, path) if line.startswith("v "))
        table = parse_stream(vertices, None, None, path, "vertex lines", keep=3 if xyz_only else None)
    if not len(table):
        raise InputError(f"{path}: no vertex ('v x y z') lines")
    return table


_COUNT = re.compile(r"[0-9]+")


def read_off(path: Path, xyz_only: bool) -> np.ndarray:
    with open(path, "rb") as f:
        lines = (line for line in text_lines(f, path) if not line.startswith("#"))
        first = next(lines, None)
        words = first.split() if first else []
        if not words or not words[0].endswith("OFF"):  # OFF, COFF, NOFF, ...
            raise InputError(f"{path}: not an OFF file (no 'OFF' first line)")
        if len(words) > 1:  # counts on the magic line: "OFF 8 6 0"
            counts = words[1:]
        else:
            second = next(lines, None)
            counts = second.split() if second else []
        if not counts or not _COUNT.fullmatch(counts[0]):
            raise InputError(f"{path}: OFF header has no vertex count")
        count = int(counts[0])
        return parse_stream(lines, count, None, path, "vertex lines", keep=3 if xyz_only else None,
                            truncated=lambda found: f"{path}: truncated OFF: the header promises {count} vertices, "
                                                    f"the file has {found}")


# --- XYZ, TXT, CSV --------------------------------------------------------------------------------

def read_text_table(path: Path, xyz_only: bool) -> np.ndarray:
    with open(path, "rb") as f:
        lines = (line for line in text_lines(f, path) if not line.startswith(("#", "//")))
        head = list(islice(lines, 2))
        if not head:
            raise InputError(f"{path}: no data lines")
        delimiter = "," if "," in head[-1] else None
        try:
            [float(w) for w in head[0].split(delimiter)]
        except ValueError:  # one header line, e.g. "x,y,z,r,g,b"
            head = head[1:]
            if not head:
                raise InputError(f"{path}: only a header line, no points") from None
        return parse_stream(_chain(head, lines), None, delimiter, path, "rows", keep=3 if xyz_only else None)


def _chain(first: list[str], rest: Iterator[str]) -> Iterator[str]:
    yield from first
    yield from rest
