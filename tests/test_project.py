"""What a user's project owns: expected failures with reasons ([tool.sphere-harness] in its pyproject.toml)
and baselines of its own intersector, compared on every run."""

from __future__ import annotations

import json

import pytest

from harness.cli import main
from harness.errors import ConfigError
from harness.project import load_project

BIASED = '''
from harness.custom.intersect import INTERSECTORS

def intersect(o, d, c, r, tmin, tmax):
    t, i = INTERSECTORS["rtg-f32"](o, d, c, r, tmin, tmax)
    return (t * {factor!r}).astype(t.dtype), i
'''


def _project(tmp_path, body: str):
    path = tmp_path / "pyproject.toml"
    path.write_text('[project]\nname = "my-tracer"\n\n' + body)
    return path


def _plugin(tmp_path, factor: float, name: str = "tracer.py") -> str:
    (tmp_path / name).write_text(BIASED.format(factor=factor))
    return f"{tmp_path / name}:intersect"


@pytest.mark.parametrize("body,key,reason", [
    ('[[tool.sphere-harness.expect]]\nscene = "far_sphere"\nverdict = "maybe"\nreason = "x"\n',
     "tool.sphere-harness.expect[0].verdict", "must be 'pass' or 'fail'"),
    ('[[tool.sphere-harness.expect]]\nscene = "far_sphere"\nverdict = "fail"\n',
     "tool.sphere-harness.expect[0].reason", "missing required key"),
    ('[[tool.sphere-harness.expect]]\nstiff = "nope"\nverdict = "fail"\nreason = "x"\n',
     "tool.sphere-harness.expect[0].stiff", "unknown family"),
    ('[[tool.sphere-harness.expect]]\nverdict = "fail"\nreason = "x"\n',
     "tool.sphere-harness.expect[0].scene", "give one of scene or stiff"),
    ('[tool.sphere-harness]\nbaseline_margin = -1\n', "tool.sphere-harness.baseline_margin", "must be >= 0"),
    ('[tool.sphere-harness]\nbaselines = "x"\n', "tool.sphere-harness.baselines", "unknown key"),
])
def test_bad_configuration_names_the_file_and_the_key(tmp_path, body, key, reason):
    path = _project(tmp_path, body)
    with pytest.raises(ConfigError) as caught:
        load_project(path)
    assert str(caught.value).startswith(f"{path}: {key}: ") and reason in str(caught.value)


def test_a_project_without_the_table_has_no_expectations(tmp_path):
    assert load_project(_project(tmp_path, "")).expectations == ()


def test_expected_failures_with_reasons(tmp_path, capsys):
    """A plugin 1e-3 off in t fails single_flat_sphere; declared, that is xfail with the reason; a declared
    failure that passes is xpass, which fails the run and says where to update it."""
    spec = _plugin(tmp_path, 1.001)
    config = _project(tmp_path, '[[tool.sphere-harness.expect]]\nscene = "single_flat_sphere"\nverdict = "fail"\n'
                                'reason = "our t carries a known 1e-3 bias (issue 7)"\n')
    args = ["run", "single_flat_sphere", "--intersector", spec, "--config", str(config), "--no-stiff",
            "--reports", str(tmp_path / "r"), "--json", str(tmp_path / "r.json")]
    assert main(args) == 0, capsys.readouterr().out
    record = json.loads((tmp_path / "r.json").read_text())["scenes"][0]
    assert record["status"] == "xfail" and record["expectation"]["reason"].startswith("our t carries")
    assert "expect[0]" in record["expectation"]["source"]
    args[3] = _plugin(tmp_path, 1.0, "fixed.py")
    assert main(args) == 1
    assert "XPASS (expected to fail, passed: update " in capsys.readouterr().out


def test_an_expected_stiff_failure_is_waived_and_named(tmp_path, capsys):
    (tmp_path / "long_d.py").write_text(
        "import numpy as np\nfrom harness.custom.intersect import INTERSECTORS\n"
        "def intersect(o, d, c, r, tmin, tmax):\n"
        "    t, i = INTERSECTORS['rtg-f32'](o, d, c, r, tmin, tmax)\n"
        "    long = np.linalg.norm(d.astype(np.float64), axis=1) > 1e3  # misses when |d| > 1e3\n"
        "    return np.where(long, np.float32(np.inf), t), np.where(long, -1, i)\n")
    spec = f"{tmp_path / 'long_d.py'}:intersect"
    base = ["stiff", "--family", "unnormalized", "--rays", "700", "--intersector", spec, "--reports", str(tmp_path)]
    assert main(base) == 1
    out = capsys.readouterr().out
    assert "on unnormalized: outside the required envelope, " in out and "unit of t): 10000: " in out, out
    config = _project(tmp_path, '[[tool.sphere-harness.expect]]\nstiff = "unnormalized"\nverdict = "fail"\n'
                                'reason = "our rays are unit length"\n')
    assert main([*base, "--config", str(config)]) == 0
    assert "expected to fail: " in capsys.readouterr().out


def test_a_baseline_catches_what_the_gate_lets_through(tmp_path, capsys):
    """Recorded with a plugin 2e-7 off in t; the same plugin 2e-6 off still passes the float32 gate, but its
    t_rel_err_p99 is ten times worse than recorded: a regression, exit 1."""
    (tmp_path / "tracer.py").write_text(BIASED.format(factor=1 + 2e-7))
    spec = f"{tmp_path / 'tracer.py'}:intersect"
    run = ["run", "single_flat_sphere", "--intersector", spec, "--no-stiff", "--reports", str(tmp_path / "r")]
    assert main(run) == 0
    baseline = tmp_path / "baseline.json"
    assert main(["baseline", "save", str(tmp_path / "r" / "latest"), "-o", str(baseline)]) == 0
    assert f"wrote {baseline} (margin 25%)" in capsys.readouterr().out
    assert main([*run, "--baseline", str(baseline)]) == 0
    assert "baseline: no regression against" in capsys.readouterr().out
    (tmp_path / "tracer.py").write_text(BIASED.format(factor=1 + 2e-6))
    assert main([*run, "--baseline", str(baseline), "--json", str(tmp_path / "r.json")]) == 1
    out = capsys.readouterr().out
    assert "single_flat_sphere: PASS" in out and "baseline: FAIL (" in out and "t_rel_err_p99" in out
    summary = json.loads((tmp_path / "r.json").read_text())
    assert summary["verdict"] == "fail" and summary["baseline"]["regressions"][0]["kind"] == "metric"


def test_a_shrunk_envelope_regresses(tmp_path, capsys):
    """The RTG form in float64 holds the far family to 1e7; the textbook one errs at 1e5 and 1e7, still inside
    float64's required envelope (to 1e4), yet the baseline says it held them."""
    plugin = tmp_path / "f64.py"
    plugin.write_text("from harness.custom.intersect import INTERSECTORS\n"
                      "def intersect(*a):\n    return INTERSECTORS['rtg-f64'](*a)\n")
    spec = f"{plugin}:intersect"
    run = ["run", "far_small_sphere", "--intersector", spec, "--reports", str(tmp_path / "r")]
    assert main(run) == 0
    baseline = tmp_path / "b.json"
    assert main(["baseline", "save", str(tmp_path / "r" / "latest"), "-o", str(baseline)]) == 0
    plugin.write_text(plugin.read_text().replace("rtg-f64", "naive-f64"))
    capsys.readouterr()
    assert main([*run, "--baseline", str(baseline)]) == 1
    out = capsys.readouterr().out
    assert "stiff: PASS" in out and "baseline: FAIL (" in out and "stiff far: held 100000, 1e+07 before" in out, out
