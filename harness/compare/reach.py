"""Limits relative to sound forms, where a scene's conditioning puts a metric out of reach of a precision
class (the scene's ``[reach.<precision>]``, :class:`harness.scene.OutOfReach`).

A radius-1e6 ground seen from 1 unit above leaves every float32 form percent-level wrong in ``t``: the
quadratic's terms are about 1e12 where the roots are 1 to 1000, and float32 keeps 7 digits. A fixed float32
limit there fails every float32 entrant however well it is written; no limit at all passes any. So there the
entrant is judged against what the sound forms of its class (``peers``: the registered formulations and
Mitsuba's own answer) achieve on the very same rays: the limit is ``margin`` times the worst of them.
"""

from __future__ import annotations

import numpy as np

from harness.compare.judge import p99, statistic, t_rel_error
from harness.gate import BY_KEY, LIMITS
from harness.oracle import OracleResult
from harness.records import Hits
from harness.scene import OutOfReach

KEY_OF = {t.metric: t.key for t in LIMITS}


def exact_sphere_errors(hits: Hits, oracle: OracleResult) -> np.ndarray:
    """The relative ``t`` errors of one answer where it hits the exact sphere
    (:func:`harness.compare.judge.t_rel_error`): what every metric of :data:`harness.scene.REACH_METRICS`
    is taken over, so that the tiles of a query can be measured apart and their errors joined."""
    rel_err, same_sphere = t_rel_error(hits, oracle)
    return rel_err[same_sphere]


def peer_value(metric: str, hits: Hits, oracle: OracleResult) -> float:
    """``metric`` (one of :data:`harness.scene.REACH_METRICS`) of one answer, as the gate measures it: over the
    rays where it hits the exact sphere."""
    return _value(metric, exact_sphere_errors(hits, oracle))


def _value(metric: str, errors: np.ndarray) -> float:
    return p99(errors) if metric == "t_rel_err_p99" else statistic(np.max, errors)


def peer_limits(reach: OutOfReach, oracle: OracleResult,
                peer_hits: dict[str, Hits]) -> tuple[dict[str, float], dict[str, str], dict[str, dict[str, float]]]:
    """:func:`limits_from_errors` of the peers' answers ``peer_hits`` on the rays ``oracle`` answers."""
    return limits_from_errors(reach, {name: exact_sphere_errors(hits, oracle) for name, hits in peer_hits.items()})


def limits_from_errors(reach: OutOfReach, errors: dict[str, np.ndarray]
                       ) -> tuple[dict[str, float], dict[str, str], dict[str, dict[str, float]]]:
    """For each metric ``reach`` names: its limit (``margin`` times the worst peer, each measured on its
    :func:`exact_sphere_errors` ``errors``) and the reason, by threshold key; and the peers' values, by
    metric."""
    label = {"f32": "float32", "f64": "float64"}[reach.precision]
    limits, reasons, values = {}, {}, {}
    for metric in reach.metrics:
        measured = {name: _value(metric, errs) for name, errs in errors.items()}
        key = KEY_OF[metric]
        limits[key] = reach.margin * max(measured.values())
        values[metric] = measured
        reasons[key] = (f"out of reach of every {label} form here ({reach.reason}; the default limit, "
                        f"{BY_KEY[key].default_for(reach.precision):g}, is not met by any), so judged against the "
                        f"sound {label} forms on the same rays: {reach.margin:g} x the worst of "
                        + ", ".join(f"{name} {value:.3g}" for name, value in measured.items()))
    return limits, reasons, values
