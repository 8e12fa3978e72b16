"""`harness bench`: the quick run writes every entry, ratio and target (no timing assertions)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from harness import cli
from harness.bench import measure as bench
from harness.bench.workload import workload
from harness.cli.bench import bench_options
from harness.custom.drjit_backend import unavailable_reason
from harness.errors import InputError
from tests.conftest import drawn_png

needs_llvm = pytest.mark.skipif(unavailable_reason("llvm") is not None,
                                reason=f"Dr.Jit LLVM backend: {unavailable_reason('llvm')}")


def parse(argv):
    return cli.build_parser().parse_args(["bench", *argv])


def test_options_and_defaults():
    args = parse([])
    assert bench_options(args) == (1 << 20, [1, 8, 64, 256], 5)
    assert bench_options(parse(["--quick"])) == (1 << 14, [1, 8], 1)
    assert bench_options(parse(["--quick", "--rays", "100", "--spheres", "3"])) == (100, [3], 1)
    for bad in (["--rays", "0"], ["--spheres", "0"], ["--repeats", "0"]):
        with pytest.raises(InputError):
            bench_options(parse(bad))


def test_workload_is_seeded_and_mostly_hits():
    from harness.custom.intersect import INTERSECTORS

    a, b = workload(4096, 8, seed=3), workload(4096, 8, seed=3)
    for name in ("origins", "directions", "centers", "radii"):
        assert np.array_equal(getattr(a, name), getattr(b, name))
        assert getattr(a, name).dtype == np.float32
    for m in (1, 8):
        w = workload(4096, m)
        _, index = INTERSECTORS["rtg-f32"](w.origins, w.directions, w.centers, w.radii, 0.0, np.inf)
        assert 0.3 < np.mean(index >= 0) < 0.9


@needs_llvm
def test_quick_run_writes_every_entry(tmp_path, capsys):
    out, json_path = tmp_path / "bench", tmp_path / "bench.json"
    assert cli.main(["bench", "--quick", "--out", str(out), "--json", str(json_path)]) == 0
    printed = capsys.readouterr().out
    record = json.loads(json_path.read_text())
    assert drawn_png(out / "throughput.png") and record["figure"] == str(out / "throughput.png")
    assert record["config"]["rays"] == 1 << 14 and record["config"]["spheres"] == [1, 8]
    expected = {f"{backend} {f}-{p}" for backend in ("drjit", "numpy") for f in ("naive", "stable", "rtg")
                for p in ("f32", "f64")}
    expected |= {bench.CONTRACT, bench.STREAMING, bench.MITSUBA_PRELIMINARY, bench.MITSUBA_FULL, bench.ORACLE}
    for m in (1, 8):
        rows = {r["entry"]: r for r in record["results"] if r["spheres"] == m}
        assert set(rows) == expected, m
        for r in rows.values():
            assert r["rays_per_s"] > 0 and r["tests_per_s"] == pytest.approx(r["rays_per_s"] * m), r["entry"]
            assert 0 < r["rays"] <= 1 << 14 and r["seconds"] > 0 and len(r["seconds_all"]) >= 1
        assert not rows["drjit rtg-f32"]["subsampled"] and rows["drjit rtg-f32"]["rays"] == 1 << 14
        assert rows["drjit rtg-f32"]["hit_fraction"] == pytest.approx(rows["numpy rtg-f32"]["hit_fraction"], abs=0.05)
        assert rows[bench.MITSUBA_PRELIMINARY]["hit_fraction"] == pytest.approx(
            rows["drjit rtg-f32"]["hit_fraction"], abs=0.05), "Mitsuba traces the same scene"
    pairs = {(r["spheres"], r["numerator"], r["denominator"]) for r in record["ratios"]}
    assert (1, "drjit rtg-f32", bench.MITSUBA_PRELIMINARY) in pairs and (1, "drjit rtg-f32", bench.STREAMING) in pairs
    assert all(r["ratio"] > 0 for r in record["ratios"])
    targets = [t for t in record["targets"] if t["entry"] == "drjit rtg-f32"]
    assert {(t["spheres"], t["against"]) for t in targets} == {
        (1, bench.MITSUBA_PRELIMINARY), (8, bench.MITSUBA_PRELIMINARY), (1, bench.STREAMING)}
    assert all(t["ratio"] > 0 and isinstance(t["met"], bool) and "kernel" in t["note"] for t in targets)
    assert {(b["entry"], b["spheres"]) for b in record["breakdown"]} >= {("drjit rtg-f32", 1), ("drjit rtg-f32", 8)}
    assert all(st["full_s"] > 0 for st in record["stages"])
    assert "targets (issue 6)" in printed and "drjit rtg-f32 >= 2 x mitsuba preliminary at 1 sphere" in printed
    [shading] = record["shading"]
    assert shading["scene"] == "directional_sun" and shading["ratio"] > 0
    assert set(shading["samples_per_s"]) == set(bench.SHADING_ENTRANTS)
    assert "shading: whole custom render" in printed and "directional_sun" in printed
