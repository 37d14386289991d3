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


def cpu_description() -> str:
    """The CPU as a timing needs naming it: model and the instruction sets that change the decoder's
    speed (AMX, AVX-512, AVX-512 bfloat16), from /proc/cpuinfo; the machine type where unreadable."""
    import platform

    try:
        lines = open("/proc/cpuinfo").read().splitlines()
    except OSError:
        return platform.machine()
    model = next((line.split(":", 1)[1].strip() for line in lines if line.startswith("model name")), platform.machine())
    flags = set(next((line.split(":", 1)[1].split() for line in lines if line.startswith("flags")), []))
    extensions = ["AMX" if "amx_bf16" in flags else "no AMX"]
    if "avx512f" in flags:
        extensions.append("AVX-512" + (" with bf16" if "avx512_bf16" in flags else ""))
    return f"{model} ({', '.join(extensions)})"
