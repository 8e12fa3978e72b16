"""Thresholds and verdicts.

Every threshold is data: a default here with the reason beside it, per
precision class (``f32``, ``f64``: the entrant's, see
:attr:`harness.entrants.Intersector.precision`), which a scene overrides in its
``[gate]`` table (both classes) or ``[gate.f32]`` / ``[gate.f64]`` (one). Two
kinds:

* a *tolerance* parameterises a comparison (how close is "equal");
* a *limit* bounds one metric that :mod:`harness.compare` computes; a scene
  passes when every metric is within its limit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

PRECISIONS = ("f32", "f64")
"""The precision classes: an entrant is judged in the ulps, and by the limits, of one of them."""


@dataclass(frozen=True)
class Threshold:
    key: str
    default: float
    reason: str
    stage: str = ""
    metric: str = ""
    """For a limit, the metric it bounds; empty for a tolerance."""
    f64: float | None = None
    """float64's default where it differs from ``default`` (float32's), with ``f64_reason``."""
    f64_reason: str = ""

    def default_for(self, precision: str) -> float:
        return self.f64 if precision == "f64" and self.f64 is not None else self.default

    def reason_for(self, precision: str) -> str:
        return self.f64_reason if precision == "f64" and self.f64_reason else self.reason


THRESHOLDS: tuple[Threshold, ...] = (
    Threshold(
        "ambiguity_band_ulps", 8,
        "float inputs put a ray-sphere answer in doubt within a few ulps of the coordinates "
        "(Mitsuba and the RTG form: about 2); a disagreement within 8 ulps of (|o - c| + |o|) of "
        "a silhouette, of a surface through the origin, or of another sphere's root is "
        "ambiguous, not an error (see harness/compare/classify.py)",
        stage="hits"),
    Threshold(
        "silhouette_ulps_max", 32,
        "a hit/miss disagreement beyond the band is a silhouette choice when the exact ray passes within 32 ulps "
        "of the disputed silhouette: pbrt-v4's interval test, conservative by design, misses rays up to about 19 "
        "ulps inside; textbook float32 coefficients miss rays about 1500 ulps inside a sphere 1000 radii away "
        "(pbrt-v3 #265); in ulps of |o - c| + |o|, so the limit does not depend on the image size",
        stage="hits", metric="silhouette_ulps"),
    Threshold(
        "custom_wrong_max", 0,
        "outside the band and the silhouette limit the exact oracle's answer (hit or miss, which sphere, which "
        "root) is the only right one",
        stage="hits", metric="custom_wrong"),
    Threshold(
        "contract_violations_max", 0,
        "the contract (README: 'Your own intersector') admits no hit outside [tmin, tmax], no NaN or infinite t "
        "on a hit and no finite t on a miss, whatever the geometry",
        stage="hits", metric="contract_violations"),
    Threshold(
        "t_rel_err_p99_max", 1e-5,
        "float32 formulations are within a few ulps (1e-7..1e-6) of the exact root on most "
        "rays; the textbook quadratic at 1000 radii is off by about 5e-5 on all of them",
        stage="hits", metric="t_rel_err_p99",
        f64=1e-9,
        f64_reason="float64 forms are within 1e-15..1e-11 of the exact root on the shipped scenes (the textbook "
                   "quadratic at distance/radius 1e4: 5e-12); 1e-9 leaves a margin of 200 and fails a 1e-7 "
                   "bias, which float32's limit would pass"),
    Threshold(
        "t_rel_err_max", 1e-3,
        "grazing rays are ill-conditioned (a radius-100 ground seen at a low angle: 1e-5 in "
        "float32), so the worst ray against the exact root gets a loose bound",
        stage="hits", metric="t_rel_err_max",
        f64=1e-8,
        f64_reason="the worst float64 ray on the shipped scenes: 1.2e-10 (the textbook quadratic, a grazing ray "
                   "at distance/radius 1e4); 1e-8 leaves a margin of about 80"),
    Threshold(
        "normal_err_max_rad", 1e-3,
        "worst angle between the entrant's normal and the exact one at the exact hit point; normals follow "
        "from the hit point, and a float32 hit point at 1000 units is good to about 1e-4 of the radius, so "
        "1e-3 rad leaves a margin of ten (measured worst for the RTG form and Mitsuba on the shipped scenes: "
        "8e-5)",
        stage="hits", metric="normal_err_max_rad",
        f64=1e-7,
        f64_reason="the worst float64 normal on the shipped scenes: 4.9e-9 rad (the textbook quadratic on "
                   "far_sphere, 1000 radii away); 1e-7 leaves a margin of twenty"),
    Threshold(
        "shadow_wrong_max", 0,
        "a shadow ray asks only whether anything lies in [0, tmax]: outside the band the exact answer is the "
        "only right one; a false occlusion is a dark spot, a leak light through an occluder, and a blocker "
        "beyond tmax (a search that ignores it) is out of contract",
        stage="shadows", metric="shadow_wrong"),
    Threshold(
        "secondary_wrong_max", 0,
        "a reflected or refracted ray is judged like a primary one: outside the band and the silhouette limit "
        "a wrong bounce (hit or miss, sphere, root, contract) is an error",
        stage="secondary", metric="secondary_wrong"),
    Threshold(
        "pixel_abs_tol", 1e-4,
        "Mitsuba's pixel-centre render matches an independent float64 shader to about 2e-7; "
        "1e-4 allows float32 hit points",
        stage="shading"),
    Threshold(
        "pixel_rel_tol", 1e-3,
        "relative part of the per-pixel tolerance, for bright pixels",
        stage="shading"),
    Threshold(
        "secondary_fail_fraction_max", 1e-3,
        "pixels that see a mirror or glass first: their radiance comes from reflected and "
        "refracted rays; as for direct shading, only thin curves may differ",
        stage="secondary", metric="secondary_fail_fraction"),
    Threshold(
        "mc_alpha", 0.01,
        "family-wise significance of the per-pixel z-test, Sidak-corrected over the pixels "
        "(Mitsuba's render tests use 0.01)",
        stage="monte_carlo"),
    Threshold(
        "mc_fail_fraction_max", 0.0025,
        "share of pixels allowed to fail the z-test: Mitsuba's render tests pass at 99.75 %",
        stage="monte_carlo", metric="mc_fail_fraction"),
    Threshold(
        "convergence_slope_error_max", 0.1,
        "the custom error against spp must fall as spp^-1/2 (log-log slope -0.5) within 0.1: "
        "an unbiased estimator does; a biased one levels off (slope towards 0)",
        stage="monte_carlo", metric="convergence_slope_error"),
    Threshold(
        "pixel_fail_fraction_max", 1e-3,
        "pixels whose shadow ray grazes an occluder depend on each side's shadow-ray offset; "
        "they form thin curves, well under 0.1 % of the image",
        stage="shading", metric="pixel_fail_fraction"),
)

BY_KEY: dict[str, Threshold] = {t.key: t for t in THRESHOLDS}
DEFAULTS: dict[str, dict[str, float]] = {p: {t.key: t.default_for(p) for t in THRESHOLDS} for p in PRECISIONS}
"""Every threshold's default, per precision class."""
LIMITS: tuple[Threshold, ...] = tuple(t for t in THRESHOLDS if t.metric)


@dataclass(frozen=True)
class Check:
    """One metric against its limit, with the limit's reason."""

    stage: str
    metric: str
    value: float
    limit: float
    key: str
    reason: str = ""

    @property
    def passed(self) -> bool:
        return math.isfinite(self.value) and self.value <= self.limit

    @property
    def severity(self) -> float:
        """value / limit: > 1 fails; used to pick the worst check to show."""
        if not math.isfinite(self.value):
            return math.inf
        if self.limit == 0:
            return math.inf if self.value > 0 else 0.0
        return self.value / self.limit


@dataclass(frozen=True)
class Verdict:
    checks: tuple[Check, ...] = field(default_factory=tuple)

    @property
    def passed(self) -> bool:
        return all(c.passed for c in self.checks)

    @property
    def failed_stages(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys(c.stage for c in self.checks if not c.passed))

    @property
    def worst(self) -> Check | None:
        return max(self.checks, key=lambda c: c.severity, default=None)


def evaluate(metrics: dict[str, float], thresholds: dict[str, float], precision: str = "f32",
             reasons: dict[str, str] | None = None) -> Verdict:
    """Check every metric that has a limit, against ``thresholds`` (one precision class's, scene overrides
    applied). A metric that was not computed (the scene does not need its stage) is simply absent.
    ``reasons``: a key's reason where it is not the default's (a limit the scene sets relative to sound
    forms: :mod:`harness.compare.reach`)."""
    reasons = reasons or {}
    return Verdict(tuple(
        Check(t.stage, t.metric, float(metrics[t.metric]), float(thresholds[t.key]), t.key,
              reasons.get(t.key, t.reason_for(precision)))
        for t in LIMITS if t.metric in metrics
    ))
