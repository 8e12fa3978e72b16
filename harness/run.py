"""The main job: for each scene, custom render vs stored Mitsuba reference on the
same rays, hit and pixel comparison, verdict; then the report.

Nothing here prints or exits: :mod:`harness.cli` does.
"""

from __future__ import annotations

import json
import os
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from harness import gate
from harness.compare import metrics as metrics_registry
from harness.compare.convergence import ladder, noise_corrected_rmse
from harness.compare.hits import compare_hits
from harness.compare.images import compare_images
from harness.compare.stats import convergence_slope, expected_slope, z_test
from harness.custom.intersect import Intersector
from harness.custom.render import estimate, render_custom
from harness.errors import InputError, ReferenceStoreError, StaleReference
from harness.plan import plan_scene
from harness.rays import primary_rays
from harness.scene import Scene, load_scene
from harness.store import load_reference, reference_path, write_render

SCENE_FILE = "scene.toml"
DEFAULT_SCENES_DIR = Path(__file__).resolve().parent.parent / "reference_scenes"

PASS, FAIL, ERROR = "pass", "fail", "error"
XFAIL, XPASS = "xfail", "xpass"
"""A scene's ``[expect]`` says the intersector should fail it: failing is then
``xfail`` (expected, not a gate failure) and passing is ``xpass`` (a gate
failure: the expectation is out of date)."""
FAILING = (FAIL, XPASS)


def status_of(passed: bool, expected: str) -> str:
    if expected == "fail":
        return XPASS if passed else XFAIL
    return PASS if passed else FAIL


def format_number(value: float) -> str:
    """Counts as integers, everything else to three significant digits."""
    if isinstance(value, float) and value.is_integer() and abs(value) < 1e15:
        return str(int(value))
    return f"{value:.3g}" if isinstance(value, float) else str(value)


def scene_paths(scenes_dir: Path, names: list[str] | None = None) -> list[Path]:
    """``scene.toml`` of the named scenes (default: all) in ``scenes_dir``, sorted."""
    scenes_dir = Path(scenes_dir)
    if not scenes_dir.is_dir():
        raise InputError(f"{scenes_dir}: --scenes: no such folder")
    available = sorted(p.parent.name for p in scenes_dir.glob(f"*/{SCENE_FILE}"))
    if not names:
        if not available:
            raise InputError(f"{scenes_dir}: --scenes: no */{SCENE_FILE} in this folder")
        return [scenes_dir / n / SCENE_FILE for n in available]
    unknown = [n for n in names if n not in available]
    if unknown:
        raise InputError(f"{scenes_dir}: no scene named {', '.join(map(repr, unknown))} "
                         f"(available: {', '.join(available) or 'none'})")
    return [scenes_dir / n / SCENE_FILE for n in dict.fromkeys(names)]


def load_scenes(paths: list[Path]) -> list[Scene]:
    """Every scene, validated before anything is run or written."""
    return [load_scene(p) for p in paths]


@dataclass
class SceneResult:
    name: str
    description: str
    status: str
    verdict: gate.Verdict = field(default_factory=gate.Verdict)
    metrics: dict[str, dict[str, float]] = field(default_factory=dict)
    provenance: dict[str, str] = field(default_factory=dict)
    error: str = ""
    fix: str = ""
    seconds: float = 0.0
    thresholds: dict[str, float] = field(default_factory=dict)
    stages: tuple[str, ...] = ()
    timings: dict[str, float] = field(default_factory=dict)
    """Wall seconds per stage: reference (loading it), rays, custom, oracle, compare,
    convergence (the custom renders of the convergence study), report (writing the EXRs here; the
    scene's record in results.json adds its figures and page, see harness.report.html)."""
    stale: bool = False
    """The error is a stale reference (exit code 3), not a missing or unreadable one."""
    maps: dict[str, np.ndarray] = field(default_factory=dict, repr=False)
    """Per-pixel arrays for the report (images, error and class maps)."""

    def summary_line(self) -> str:
        if self.status == ERROR:
            return f"{self.name}: ERROR {self.error}"
        worst = self.verdict.worst
        if worst is None:
            return f"{self.name}: {self.status.upper()}"
        if self.status == XPASS:
            return f"{self.name}: XPASS (expected to fail, passed: update [expect] in the scene file)"
        op = "<=" if worst.passed else ">"
        return (f"{self.name}: {self.status.upper()} (worst: {worst.stage} {worst.metric} "
                f"{format_number(worst.value)} {op} {format_number(worst.limit)})")


def run_scene(scene: Scene, intersector: Intersector, out_dir: Path) -> SceneResult:
    """Compare ``intersector`` with the stored reference of ``scene``; write the
    custom render and a copy of the reference into ``out_dir``."""
    clock = StageClock()
    try:
        with clock("reference"):
            reference, provenance = load_reference(scene)
    except ReferenceStoreError as e:
        return SceneResult(scene.name, scene.description, ERROR, error=str(e), fix=e.fix,
                           thresholds=scene.gate, stale=isinstance(e, StaleReference))
    plan = plan_scene(scene)
    with clock("rays"):
        rays = primary_rays(scene.camera)
    with clock("custom"):
        custom = render_custom(scene, intersector, rays)
    with clock("compare"):
        hits = compare_hits(scene, rays, custom, reference, clock=clock)
    shape = (scene.camera.height, scene.camera.width)
    ray_class = hits.ray_class.reshape(shape)
    metrics = {"hits": hits.metrics}
    maps = {"ray_class": ray_class, "t_rel_err": hits.t_rel_err.reshape(shape)}
    maps.update(custom_t=custom.hits.t_param, custom_index=custom.hits.index, reference_t=reference.hits.t_param,
                reference_index=reference.hits.index, exact_t=hits.oracle.t_float64, exact_index=hits.oracle.index)
    if plan.has("shading"):
        clock.start("compare")
        maps.update(custom=custom.radiance, reference=reference.radiance)
        if plan.has("monte_carlo"):
            metrics["monte_carlo"], maps["p_value"], maps["alpha_pixel"] = _monte_carlo_stage(scene, custom, reference)
            with clock("convergence"):
                slopes, maps["convergence"] = _convergence(scene, intersector, rays, custom, reference, provenance)
            metrics["monte_carlo"].update(slopes)
        else:
            specular = np.isin(np.array([scene.material_of(i).type for i in range(len(scene.spheres))] + ["none"])[
                reference.hits.index], ("mirror", "dielectric")).reshape(shape)
            disagree = (custom.hits.index != reference.hits.index).reshape(shape)
            pixels = compare_images(custom.radiance, reference.radiance, hit_disagree=disagree,
                                    abs_tol=scene.gate["pixel_abs_tol"], rel_tol=scene.gate["pixel_rel_tol"],
                                    secondary=specular if plan.has("secondary") else None)
            metrics["shading"] = pixels.metrics
            maps.update(abs_err=pixels.abs_err, over_tolerance=pixels.over_tolerance)
        metrics["image metrics"] = image_metrics(custom.radiance, reference.radiance, plan)
        clock.stop()
    verdict = gate.evaluate({k: v for stage in metrics.values() for k, v in stage.items()}, scene.gate)

    with clock("report"):
        out_dir.mkdir(parents=True, exist_ok=True)
        write_render(out_dir / "custom.exr", custom, shape, {"intersector": intersector.name, "spp": str(custom.spp)})
        shutil.copyfile(reference_path(scene), out_dir / "reference.exr")
    return SceneResult(
        scene.name, scene.description, status_of(verdict.passed, scene.expected(intersector.name)),
        verdict, metrics, provenance, seconds=clock.total, thresholds=scene.gate,
        stages=plan.stages, maps=maps, timings=clock.seconds)


class StageClock:
    """Wall time per stage of the main job (``with clock("custom"): ...``);
    a stage measured inside another (the oracle inside ``compare``) is
    subtracted from it, so the parts add up to the total."""

    def __init__(self):
        self.seconds: dict[str, float] = {}
        self._stack: list[tuple[str, float]] = []

    def start(self, stage: str) -> None:
        self._stack.append((stage, time.perf_counter()))

    def stop(self) -> None:
        stage, began = self._stack.pop()
        elapsed = time.perf_counter() - began
        self.seconds[stage] = self.seconds.get(stage, 0.0) + elapsed
        if self._stack:  # not the parent's own time
            parent = self._stack[-1][0]
            self.seconds[parent] = self.seconds.get(parent, 0.0) - elapsed

    def __call__(self, stage: str):
        clock = self

        class _Span:
            def __enter__(self):
                clock.start(stage)

            def __exit__(self, *exc):
                clock.stop()

        return _Span()

    @property
    def total(self) -> float:
        return sum(self.seconds.values())


def _monte_carlo_stage(scene: Scene, custom, reference):
    """Per-pixel z-test of two Monte Carlo means, Sidak-corrected (harness.compare.stats).

    The custom side's per-sample variance comes from few samples: on a pixel
    whose samples happen to agree (64 unoccluded sky samples of a mostly open
    hemisphere) it is near zero and z explodes. Both sides estimate the same
    pixel, so where the custom estimate is the smaller one the reference's
    (from ``reference_spp`` samples) stands in: a conservative bound."""
    test_var = np.maximum(custom.variance, reference.variance)
    result = z_test(custom.radiance, test_var, custom.spp, reference.radiance, reference.variance,
                    reference.spp, alpha=scene.gate["mc_alpha"])
    values = result.metrics()
    values["mc_fail_fraction"] = 1.0 - values["pass_share"]
    values.update(custom_spp=custom.spp, reference_spp=reference.spp)
    return values, result.p_value, result.alpha_pixel


def _convergence(scene: Scene, intersector, rays, custom, reference, provenance) -> tuple[dict, dict]:
    """Custom error against spp (rendered now) and Mitsuba's (stored with the
    reference), with their fitted log-log slopes."""
    ref_mean = reference.radiance.reshape(-1, 3).astype(np.float64)
    ref_var = reference.variance.reshape(-1, 3).astype(np.float64)
    series = {"custom": {}, "Mitsuba": {int(k): v for k, v in json.loads(provenance.get("convergence", "{}")).items()}}
    for k, samples in enumerate(ladder(scene.render.spp)):
        mean = custom.radiance.reshape(-1, 3) if samples == custom.spp else estimate(
            scene, intersector, rays, custom.hits, custom.surface, samples, seed=100 + k)[0]
        series["custom"][samples] = noise_corrected_rmse(mean, ref_mean, ref_var, reference.spp)
    values = {}
    for label, points in series.items():
        if len(points) >= 2:
            fit = convergence_slope(list(points), list(points.values()))
            key = "convergence_slope" if label == "custom" else "reference_convergence_slope"
            values[key] = fit.slope
    if "convergence_slope" in values:
        values["convergence_slope_error"] = abs(values["convergence_slope"] - expected_slope)
    return values, series


IMAGE_METRICS = {"deterministic": ("abs", "rel", "rmse", "psnr", "flip", "ciede2000"),
                 "monte_carlo": ("relmse", "smape", "rmse", "flip")}
"""Registry metrics each kind of shading stage shows (reported, not gated)."""


def image_metrics(custom: np.ndarray, reference: np.ndarray, plan) -> dict[str, float]:
    names = IMAGE_METRICS["monte_carlo" if plan.has("monte_carlo") else "deterministic"]
    values = {}
    for name in names:
        try:
            values[name] = metrics_registry.compute(name, custom, reference).value
        except ValueError:  # FLIP refuses an all-black reference without exposures
            values[name] = float("nan")
    return values


def new_run_dir(reports_dir: Path) -> Path:
    """``reports/<UTC time>-<pid>``: two runs at once never share a folder."""
    reports_dir.mkdir(parents=True, exist_ok=True)
    stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
    base = f"{stamp}-{os.getpid()}"
    for k in range(1000):
        path = reports_dir / (base if k == 0 else f"{base}-{k}")
        try:
            path.mkdir()
            return path
        except FileExistsError:
            continue
    raise RuntimeError(f"cannot create a run folder in {reports_dir}")


def point_latest(reports_dir: Path, run_dir: Path, name: str = "latest") -> Path:
    """Make ``reports/<name>`` (default ``latest``) a relative symlink to ``run_dir``, atomically."""
    latest = reports_dir / name
    tmp = reports_dir / f".{name}-{os.getpid()}"
    tmp.unlink(missing_ok=True)
    os.symlink(run_dir.name, tmp)
    os.replace(tmp, latest)
    return latest


