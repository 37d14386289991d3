"""What the benchmarks share (imported as `_common`, the scripts' own folder being on sys.path):
wall seconds of a call, warmed up, over repeats; a page written or printed."""

from __future__ import annotations

import statistics
import time
from typing import Callable

from rfdnet.fileio import write_text


def time_calls(fn: Callable[[], object], repeats: int, warmup: int = 1) -> list[float]:
    """Seconds of `repeats` calls of fn after `warmup` untimed ones."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return times


def best_seconds(fn: Callable[[], object], repeats: int, warmup: int = 1) -> float:
    return min(time_calls(fn, repeats, warmup))


def median_seconds(fn: Callable[[], object], repeats: int, warmup: int = 1) -> float:
    return statistics.median(time_calls(fn, repeats, warmup))



def publish(page: str, out: str | None, summary: str = "") -> None:
    """Write `page` to `out` atomically and say so (with `summary`), or print it when out is None."""
    if out:
        write_text(out, page)
        print(f"wrote {out}" + (f": {summary}" if summary else ""))
    else:
        print(page)
