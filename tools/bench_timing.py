"""The one timing helper of the benchmark scripts: a median of repeated wall times."""
from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from typing import Any


def median_seconds(fn: Callable[[], Any], repeats: int, warmup: bool = False) -> float:
    """Median wall time [s] of ``repeats`` calls of ``fn`` (after one uncounted call
    when ``warmup``)."""
    if warmup:
        fn()
    times = []
    for _ in range(max(1, int(repeats))):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)
