"""The pytest plugin, exercised the way another project would use it (pytester)."""

from __future__ import annotations

pytest_plugins = ["pytester"]

PROJECT_TEST = '''
import numpy as np
from harness.custom.intersect import INTERSECTORS

def good(origins, directions, centers, radii, tmin, tmax):
    return INTERSECTORS["rtg-f64"](origins, directions, centers, radii, tmin, tmax)

def far_root(origins, directions, centers, radii, tmin, tmax):
    """The far root of the closest sphere: a classic bug."""
    o, d = origins.astype(float), directions.astype(float)
    best_t, best_i = np.full(len(o), np.inf), np.full(len(o), -1)
    for k, (c, r) in enumerate(zip(centers.astype(float), radii.astype(float))):
        f = o - c
        a, b = (d * d).sum(1), (f * d).sum(1)
        disc = b * b - a * ((f * f).sum(1) - r * r)
        with np.errstate(invalid="ignore"):
            t = (-b + np.sqrt(disc)) / a
        ok = (disc >= 0) & (t >= tmin) & (t <= tmax) & (t < best_t)
        best_t[ok], best_i[ok] = t[ok], k
    return best_t, best_i

def raises(origins, directions, centers, radii, tmin, tmax):
    raise RuntimeError("not implemented yet")

def test_good(harness_gate):
    record = harness_gate(good, scenes=["single_flat_sphere", "far_sphere"])
    assert record["verdict"] == "pass"

def test_broken(harness_gate):
    harness_gate(far_root, scenes=["far_sphere"])

def test_raising(harness_gate):
    harness_gate(raises, scenes=["single_flat_sphere"])

def test_leaving(harness_gate):
    import os

    def leaves(origins, directions, centers, radii, tmin, tmax):  # a closure: served by a forked child
        os._exit(0)

    harness_gate(leaves, scenes=["single_flat_sphere"], name="leaves")

def test_bad_expectation(harness_gate):
    harness_gate(good, scenes="single_flat_sphere", expect=[{"scene": "single_flat_sphere", "verdict": "fail"}])
'''


def test_fixture_passes_a_good_intersector_and_fails_a_broken_one(pytester, tmp_path):
    pytester.makepyfile(test_project=PROJECT_TEST)
    reports = tmp_path / "reports"
    result = pytester.runpytest_subprocess("-p", "no:cacheprovider", f"--harness-reports={reports}")
    result.assert_outcomes(passed=1, failed=4)  # the session outlives a plugin that calls os._exit
    # The console's lines: the scene, one line per failing check with its counts, the tally, the report.
    result.stdout.fnmatch_lines(["harness gate failed for test_project:far_root:",
                                 "  far_sphere: FAIL (5 of 8 checks over their limits, * s)",
                                 "      hits custom_wrong: 10,316 of 19,200 rays (54 %), all wrong-root hits; limit 0; *",
                                 "      hits t_rel_err_p99: * the limit",
                                 "*",
                                 "=== 1 failed in * s ===",
                                 f"report: {reports}*index.html"])
    result.stdout.fnmatch_lines(["harness gate could not run test_project:raises: *not implemented yet"])
    result.stdout.fnmatch_lines(["harness gate could not run leaves: plugin 'leaves': its process exited with "
                                 "code 0 during a call*"])
    result.stdout.fnmatch_lines(["harness gate could not run test_project:good: harness_gate(...): "
                                 "expect[0].reason: missing required key"])
    out = result.stdout.str()
    assert "During handling of the above exception" not in out and "Traceback" not in out, out
    # pytest's own short summary (-ra) repeats each message, whole where CI is set: the failures section counts.
    out = out.split("short test summary info", 1)[0]
    for once in ("hits custom_wrong: 10,316 of 19,200 rays", "=== 1 failed in ", "not implemented yet",
                 "its process exited with code 0", "expect[0].reason: missing required key"):
        assert out.count(once) == 1, f"{once!r} printed {out.count(once)} times:\n{out}"
