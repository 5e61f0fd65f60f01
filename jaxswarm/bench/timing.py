"""Timing of jitted calls on the host: a warm-up, then timed calls (``jaxswarm-bench``)."""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable

import jax


def median_time(call: Callable[[], object], repeats: int) -> tuple[float, list[float]]:
    """One warm-up call, then the median of ``repeats`` timed calls (seconds)."""
    jax.block_until_ready(call())
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(call())
        times.append(time.perf_counter() - start)
    return statistics.median(times), times


def interleaved_times(calls: tuple[Callable[[], object], ...], repeats: int) -> list[list[float]]:
    """One warm-up call of each, then ``repeats`` rounds that time every call once, in turn:
    the machine's drift (other load, clock changes) falls on all of them alike."""
    for call in calls:
        jax.block_until_ready(call())
    times: list[list[float]] = [[] for _ in calls]
    for _ in range(repeats):
        for call, out in zip(calls, times, strict=True):
            start = time.perf_counter()
            jax.block_until_ready(call())
            out.append(time.perf_counter() - start)
    return times
