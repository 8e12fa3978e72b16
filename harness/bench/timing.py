"""Timing on a shared, noisy machine: medians, subsampled slow calls, interleaved rounds."""

from __future__ import annotations

import statistics
import time
from typing import Callable

import numpy as np

SLOW_CALL_SECONDS = 0.1
"""Numpy entries: the ray prefix is sized so that one call takes about this long."""
ORACLE_CALL_SECONDS = 0.25
MIN_SUBSAMPLE = 1 << 10
MIN_MEASURE_SECONDS = 0.1
"""A call faster than this is repeated beyond ``--repeats`` until this much time is measured."""
MAX_REPEATS = 50
PILOT_RAYS = 1 << 10


def median_time(call: Callable[[], object], repeats: int, *, warm_up: bool = True) -> tuple[float, list[float]]:
    """Median seconds of ``repeats`` calls after one warm-up call; a fast call is
    repeated until :data:`MIN_MEASURE_SECONDS` have passed (at most
    :data:`MAX_REPEATS` calls), which steadies the millisecond entries."""
    if warm_up:
        call()
    times: list[float] = []
    while len(times) < repeats or (sum(times) < MIN_MEASURE_SECONDS and len(times) < MAX_REPEATS):
        start = time.perf_counter()
        call()
        times.append(time.perf_counter() - start)
    return statistics.median(times), times


def subsample_size(call_on: Callable[[int], object], n_rays: int, budget_s: float) -> int:
    """A power-of-two prefix of the rays whose call takes about ``budget_s``, at
    most ``n_rays``, from pilot calls on growing prefixes (until one takes a
    fifth of the budget, so that fixed costs do not count as per-ray ones);
    the pilots also warm up."""
    k = min(n_rays, PILOT_RAYS)
    while True:
        start = time.perf_counter()
        call_on(k)
        elapsed = time.perf_counter() - start
        if elapsed >= budget_s / 5 or k >= n_rays:
            break
        k = min(n_rays, 4 * k)
    fits = budget_s * k / max(elapsed, 1e-9)
    if fits >= n_rays:
        return n_rays
    return int(min(n_rays, max(MIN_SUBSAMPLE, 2 ** int(np.floor(np.log2(max(fits, 1)))))))


def interleaved(calls: dict[str, Callable[[], object]], repeats: int) -> dict[str, list[float]]:
    """Seconds per call of every entry, measured in rounds that take each entry
    in turn, so that a change in the machine's load (a shared 2-core machine)
    weighs on every entry alike and their ratios hold. Each entry: two warm-up
    calls (the first compiles), then ``repeats`` rounds; in each round a fast
    entry is called several times, so that it gets about
    :data:`MIN_MEASURE_SECONDS` of measurements in all (at most
    :data:`MAX_REPEATS` calls)."""
    inner = {}
    for name, call in calls.items():
        call()
        start = time.perf_counter()
        call()
        estimate = max(time.perf_counter() - start, 1e-6)
        inner[name] = int(min(max(1, np.ceil(MIN_MEASURE_SECONDS / (repeats * estimate))),
                              max(1, MAX_REPEATS // repeats)))
    times: dict[str, list[float]] = {name: [] for name in calls}
    for _ in range(repeats):
        for name, call in calls.items():
            for _ in range(inner[name]):
                start = time.perf_counter()
                call()
                times[name].append(time.perf_counter() - start)
    return times
