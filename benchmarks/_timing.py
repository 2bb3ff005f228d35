"""Shared by the benchmark scripts (imported as a sibling module: scripts run from benchmarks/)."""

from __future__ import annotations

import time


def best_ms(fn, repeats: int) -> float:
    """The fastest of ``repeats`` calls of ``fn``, in ms (the least disturbed by a noisy machine)."""
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best * 1000.0
