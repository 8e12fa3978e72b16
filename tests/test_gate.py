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


@pytest.mark.parametrize("f64,expected", [(2.0, 2.0), (0.0, 0.0), (None, 1.0)])
def test_the_float64_default_applies_to_f64_only_and_only_when_set(f64, expected):
    """A threshold's float64 value (0 included) is float64's default; without one, both classes share the
    float32 default; float32 never gets the float64 value."""
    threshold = gate.Threshold("k", 1.0, "float32's reason", f64=f64)
    assert threshold.default_for("f64") == expected
    assert threshold.default_for("f32") == 1.0


def test_the_table_gives_float64_its_own_limits():
    """The README's gate table, for the limits that differ by class (and one that does not)."""
    for key, f32, f64 in [("t_rel_err_p99_max", 1e-5, 1e-9), ("t_rel_err_max", 1e-3, 1e-8),
                          ("normal_err_max_rad", 1e-3, 1e-7), ("custom_wrong_max", 0, 0)]:
        assert (gate.BY_KEY[key].default_for("f32"), gate.BY_KEY[key].default_for("f64")) == (f32, f64), key
        assert (gate.DEFAULTS["f32"][key], gate.DEFAULTS["f64"][key]) == (f32, f64), key
