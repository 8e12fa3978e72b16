"""Where a scene puts a metric out of reach of a precision class, it says so as data with measured evidence,
and there an entrant is judged against the sound forms of its class on the same rays."""

from __future__ import annotations

import numpy as np
import pytest

from harness.cli import main
from harness.compare.judge import oracle_for
from harness.compare.reach import KEY_OF, peer_limits, peer_value
from harness.entrants import registry
from harness.gate import BY_KEY
from harness.rays import primary_rays
from harness.records import Hits, Query
from harness.scene import REFERENCE_PEER, OutOfReach
from harness.scene_file import load_scene
from harness.scene_folder import DEFAULT_SCENES_DIR, SCENE_FILE
from harness.store import load_reference
from tests.conftest import SHIPPED_SCENES

REACH = [(name, precision) for name in SHIPPED_SCENES
         for precision in load_scene(DEFAULT_SCENES_DIR / name / SCENE_FILE).reach]
EVIDENCE_RTOL = 0.02
"""The recorded evidence is rounded to four digits; the registered formulations are deterministic."""


def test_huge_ground_declares_float32_out_of_reach():
    assert ("huge_ground_sphere", "f32") in REACH


@pytest.mark.parametrize("name,precision", REACH)
def test_the_evidence_is_true_and_the_metric_out_of_reach(name, precision):
    scene = load_scene(DEFAULT_SCENES_DIR / name / SCENE_FILE)
    reach = scene.reach[precision]
    query = primary_rays(scene.camera).against(*scene.sphere_arrays())
    oracle = oracle_for(query)
    reference, _ = load_reference(scene)
    same_class = [n for n, i in registry("numpy").items() if i.precision == precision]
    for metric in reach.metrics:
        evidence = reach.evidence[metric]
        assert set(same_class) | {REFERENCE_PEER} <= set(evidence), "every registered form and Mitsuba measured"
        assert set(reach.peers) <= set(evidence)
        for entrant, recorded in evidence.items():
            hits = reference.hits if entrant == REFERENCE_PEER else query.answer(registry()[entrant])
            value = peer_value(metric, hits, oracle)
            assert value == pytest.approx(recorded, rel=EVIDENCE_RTOL), (name, metric, entrant)
            limit = BY_KEY[KEY_OF[metric]].default_for(precision)
            assert value > limit, f"{entrant} meets the default {metric} limit: not out of reach"


def _biased(tmp_path, factor):
    plugin = tmp_path / f"biased{factor}.py"
    plugin.write_text("from harness.custom.intersect import INTERSECTORS\n"
                      "def intersect(o, d, c, r, tmin, tmax):\n"
                      "    t, i = INTERSECTORS['rtg-f32'](o, d, c, r, tmin, tmax)\n"
                      f"    return (t * {factor!r}).astype(t.dtype), i\n")
    return f"{plugin}:intersect"


@pytest.mark.parametrize("factor,code", [(1.0, 0), (1.3, 1)])
def test_judged_against_sound_forms_not_failed_unconditionally(tmp_path, capsys, factor, code):
    """The RTG form passes huge_ground_sphere as a float32 plugin; the same form 30 % off fails, with the
    peer-relative limit and its reason named."""
    args = ["run", "huge_ground_sphere", "--intersector", _biased(tmp_path, factor), "--no-stiff",
            "--reports", str(tmp_path / "r"), "--json", str(tmp_path / "results.json")]
    assert main(args) == code, capsys.readouterr().out
    import json

    record = json.loads((tmp_path / "results.json").read_text())["scenes"][0]
    check = next(c for c in record["checks"] if c["metric"] == "t_rel_err_p99")
    assert check["limit"] == pytest.approx(2 * 0.05365, rel=EVIDENCE_RTOL)
    assert "judged against the sound float32 forms on the same rays" in check["reason"]
    assert np.isfinite(check["value"]) and (check["passed"] is (code == 0))


def _head_on(rays: int) -> Query:
    """``rays`` rays from the origin straight down -z at a unit sphere centred 10 away: the exact root is
    t = 9 on every ray (|o + t d - c| = 1), so a peer's relative t error is known in closed form."""
    origins = np.zeros((rays, 3), dtype=np.float32)
    directions = np.tile(np.float32([0, 0, -1]), (rays, 1))
    return Query(origins, directions, np.float32([[0, 0, -10]]), np.float32([1]), 0.0, np.inf)


@pytest.mark.parametrize("precision,dtype,errors,label,defaults", [
    ("f64", np.float64, {"a": 1e-6, "b": 3e-6}, "float64", ("1e-09", "1e-08")),
    ("f32", np.float32, {"a": 1e-4, "b": 3e-4}, "float32", ("1e-05", "0.001")),
])
def test_peer_limits_in_either_precision(precision, dtype, errors, label, defaults):
    """Each metric's limit is the margin times the worst peer, with a reason that names the class, its own
    default limit, the margin and every peer's value, word for word."""
    query = _head_on(5)
    peer_hits = {name: Hits(np.full(5, 9 * (1 + e), dtype=dtype), np.zeros(5, dtype=np.int32))
                 for name, e in errors.items()}
    # The relative error each peer's t (as stored, in its own precision) has against the exact t = 9.
    measured = {name: abs(float(hits.t_param[0]) - 9.0) / 9.0 for name, hits in peer_hits.items()}
    reach = OutOfReach(precision=precision, metrics=("t_rel_err_p99", "t_rel_err_max"), peers=tuple(errors),
                       margin=2.0, reason="a test's reason", evidence={})
    limits, reasons, values = peer_limits(reach, oracle_for(query), peer_hits)
    assert set(limits) == set(reasons) == {"t_rel_err_p99_max", "t_rel_err_max"}
    for metric, key, default in zip(reach.metrics, ("t_rel_err_p99_max", "t_rel_err_max"), defaults):
        assert values[metric] == pytest.approx(measured, rel=1e-12, abs=0), (precision, metric)
        assert limits[key] == pytest.approx(2.0 * max(measured.values()), rel=1e-12, abs=0), (precision, metric)
        peers = "a {:.3g}, b {:.3g}".format(*measured.values())
        assert reasons[key] == (f"out of reach of every {label} form here (a test's reason; the default limit, "
                                f"{default}, is not met by any), so judged against the sound {label} forms on "
                                f"the same rays: 2 x the worst of {peers}"), (precision, metric)
