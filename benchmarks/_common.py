"""What the benchmarks share (imported as `_common`, the scripts' own folder being on sys.path):
wall seconds of a call, warmed up, over repeats."""

from __future__ import annotations

import statistics
import time
from typing import Callable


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

