"""Wall seconds per named stage of a prediction, for `rfdnet bench`; the pipeline's default timer
does nothing."""

from __future__ import annotations

import contextlib
import time
from collections.abc import Iterator


class StageTimer:
    """Sums the wall seconds of each named stage, and counts (e.g. decoder queries), over calls."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = {}
        self.counts: dict[str, int] = {}

    @contextlib.contextmanager
    def stage(self, name: str) -> Iterator[None]:
        start = time.perf_counter()
        try:
            yield
        finally:
            self.seconds[name] = self.seconds.get(name, 0.0) + time.perf_counter() - start

    def count(self, name: str, value: int) -> None:
        self.counts[name] = self.counts.get(name, 0) + int(value)


class _NoTimer(StageTimer):
    """The timer nobody reads: no clock calls, nothing kept."""

    def stage(self, name: str) -> contextlib.AbstractContextManager[None]:
        return contextlib.nullcontext()

    def count(self, name: str, value: int) -> None:
        pass


NO_TIMER = _NoTimer()
