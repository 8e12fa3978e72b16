"""harness.compare.judge: the statistics the gate reads from per-ray values."""

from __future__ import annotations

import numpy as np

from harness.compare.judge import p99, statistic


def test_statistic_lets_nan_through_and_is_zero_when_empty():
    assert np.isnan(statistic(np.max, np.array([1.0, np.nan]))), "a NaN fails the gate: never dropped"
    assert statistic(np.nanmax, np.array([np.nan, 2.0, 1.0])) == 2.0, "nanmax over the values that are numbers"
    assert statistic(np.nanmax, np.array([np.nan, np.nan])) == 0.0, "no number at all: nothing measured"
    assert statistic(np.max, np.array([])) == 0.0 and statistic(np.median, np.array([3.0, 1.0, 2.0])) == 2.0
    assert p99(np.array([])) == 0.0 and p99(np.arange(101.0)) == 99.0
