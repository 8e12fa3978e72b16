"""The gate's edges, derived from the threshold table (harness/gate.py): every limit passes its metric at the
limit and fails it one float above, and a NaN or infinite metric fails, in both precision classes. The
values themselves are pinned by the README's gate table (tests/test_readme.py), a second source."""

import math

import numpy as np
import pytest

from harness import gate

CASES = [(t, precision) for t in gate.LIMITS for precision in gate.PRECISIONS]


def thresholds(precision: str) -> dict[str, float]:
    return {t.key: t.default_for(precision) for t in gate.THRESHOLDS}


def check(t: gate.Threshold, precision: str, value: float) -> gate.Check:
    verdict = gate.evaluate({t.metric: value}, thresholds(precision), precision)
    (found,) = [c for c in verdict.checks if c.key == t.key]
    return found


@pytest.mark.parametrize("t,precision", CASES, ids=[f"{t.key}-{p}" for t, p in CASES])
def test_at_the_limit_passes_and_one_float_over_fails(t, precision):
    limit = t.default_for(precision)
    assert check(t, precision, limit).passed, (t.key, precision, limit)
    over = float(np.nextafter(limit, math.inf))
    assert not check(t, precision, over).passed, (t.key, precision, over)
    if limit > 0:
        assert check(t, precision, float(np.nextafter(limit, -math.inf))).passed, (t.key, precision)


@pytest.mark.parametrize("value", [math.nan, math.inf])
@pytest.mark.parametrize("t,precision", CASES, ids=[f"{t.key}-{p}" for t, p in CASES])
def test_a_metric_that_is_not_a_number_fails(t, precision, value):
    assert not check(t, precision, value).passed, (t.key, precision, value)


def test_a_metric_no_stage_computed_is_not_checked():
    assert gate.evaluate({}, thresholds("f32")).checks == ()
