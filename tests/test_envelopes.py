"""Required envelopes: every precision class's are data with reasons, sound published code holds them, and
an entrant outside them fails the stiff stage."""

from __future__ import annotations

from pathlib import Path

import pytest

from harness.entrants import resolve
from harness.stiff.envelopes import check_envelopes, envelope_records, load_required, summary
from harness.stiff.families import FAMILIES
from harness.stiff.measure import measure, stiff_stage

PORTS = Path(__file__).parent / "ports"
SOUND = {"f32": ["rtg-f32", "mitsuba-llvm", f"{PORTS / 'embree.py'}:intersect", f"{PORTS / 'mitsuba3.py'}:intersect"],
         "f64": ["rtg-f64", "naive-f64", f"{PORTS / 'rtiow.py'}:intersect"]}
"""Sound published code of each precision class, which the required envelopes are chosen to let pass."""


def test_every_family_of_every_class_has_a_required_envelope_with_a_reason():
    required = load_required()
    assert {f for _, f in required} == set(FAMILIES)
    for (precision, family), need in required.items():
        assert set(need.values) <= set(FAMILIES[family].sweep) and need.values, (precision, family)
        assert need.reason


@pytest.mark.parametrize("precision", ["f32", "f64"])
def test_sound_published_code_holds_the_required_envelopes(precision):
    """Fewer rays than the stiff stage's default (a sample); the full measurement is the slow variant."""
    entrants = [resolve(name) for name in SOUND[precision]]
    result = measure(entrants, n_rays=2000)
    assert check_envelopes(result, entrants) == []


@pytest.mark.slow
@pytest.mark.parametrize("precision", ["f32", "f64"])
def test_sound_published_code_holds_them_at_full_size(precision):
    entrants = [resolve(name) for name in SOUND[precision]]
    assert check_envelopes(measure(entrants), entrants) == []


def test_a_front_face_only_plugin_fails_and_the_violation_names_the_values():
    cycles = resolve(f"{PORTS / 'cycles.py'}:intersect")
    outcome = stiff_stage([cycles], ["inside", "far"], rays=800)
    assert outcome.failed
    [violation] = outcome.envelope_violations
    assert violation.family == "inside" and violation.missing == FAMILIES["inside"].sweep
    assert "errs at 0 (200 rays)" in violation.line() and "far root" in violation.reason
    assert outcome.envelopes[cycles.name]["far"]["held"] == list(FAMILIES["far"].sweep)
    assert "holds nothing" in outcome.envelopes[cycles.name]["inside"]["summary"]


def test_invalid_input_gates_only_an_entrant_that_claims_it(tmp_path):
    (tmp_path / "plain.py").write_text(
        "import numpy as np\nfrom harness.custom.intersect import INTERSECTORS\n"
        "def intersect(o, d, c, r, tmin, tmax):\n"
        "    t, i = INTERSECTORS['rtg-f64'](o, d, c, r, tmin, tmax)\n"
        "    if (r <= 0).any():  # hits everything when a sphere is degenerate\n"
        "        return np.ones_like(t), np.zeros_like(i)\n"
        "    return t, i\n")
    plain = resolve(f"{tmp_path / 'plain.py'}:intersect")
    (tmp_path / "claims.py").write_text((tmp_path / "plain.py").read_text() + "HANDLES_INVALID = True\n")
    claims = resolve(f"{tmp_path / 'claims.py'}:intersect")
    assert not plain.handles_invalid and claims.handles_invalid and resolve("rtg-f32").handles_invalid
    result = measure([plain, claims], ["invalid"], n_rays=800)
    violations = check_envelopes(result, [plain, claims])
    assert [v.entrant for v in violations] == [claims.name]
    records = envelope_records(result, [plain, claims])
    assert not records[plain.name]["invalid"]["gated"] and records[claims.name]["invalid"]["gated"]


def test_calibrated_entrants_are_gated_by_their_own_thresholds():
    """The textbook float32 form lies outside the float32 envelope by design: its calibrated thresholds gate it."""
    naive = resolve("naive-f32")
    outcome = stiff_stage([naive], ["far"], rays=2000)
    assert outcome.envelope_violations == [] and not outcome.failed
    assert "errs" in summary(outcome.result.cell("naive-f32", "far"))
