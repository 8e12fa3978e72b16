"""The bench's entries, measured in one run, with their ratios and the targets."""

from __future__ import annotations

import os
import platform
import statistics
import time
from dataclasses import asdict, dataclass, field
from typing import Callable

import numpy as np

from harness.bench.probes import MITSUBA_VARIANT, PRECISION_NAMES, DrJitProbe, MitsubaProbe
from harness.bench.timing import (
    ORACLE_CALL_SECONDS,
    SLOW_CALL_SECONDS,
    interleaved,
    median_time,
    subsample_size,
)
from harness.bench.workload import DEFAULT_SEED, Workload, workload

TARGET_OVER_MITSUBA = 2.0
TARGET_MITSUBA_SPHERES = (1, 8)
TARGET_OVER_STREAMING = 0.5
TARGET_STREAMING_SPHERES = (1,)

SHADING_SCENES = ("diffuse_shadows_ground", "mirror_ball", "environment_lit", "glass_ball")
"""One shipped scene per kind of shading work: shadow rays, mirror bounces, a sampled
environment, sampled glass."""
QUICK_SHADING_SCENES = ("directional_sun",)
SHADING_ENTRANTS = ("rtg-f32", "rtg-f32-drjit")

FORMULATION_NAMES = ("naive", "stable", "rtg")
STREAMING = "streaming bound"
MITSUBA_PRELIMINARY = "mitsuba preliminary"
MITSUBA_FULL = "mitsuba ray_intersect"
ORACLE = "oracle exact"
CONTRACT = "drjit rtg-f32 numpy in/out"


@dataclass
class Entry:
    """One timed entry at one sphere count."""

    entry: str
    group: str
    """drjit, drjit-contract, numpy, mitsuba, oracle or streaming."""
    spheres: int
    rays: int
    """Rays per timed call (fewer than the workload's when subsampled)."""
    seconds: float
    """Median seconds per call."""
    seconds_all: list[float] = field(default_factory=list)
    subsampled: bool = False
    hit_fraction: float | None = None
    note: str = ""

    @property
    def rays_per_s(self) -> float:
        return self.rays / self.seconds if self.seconds > 0 else float("inf")

    def record(self) -> dict:
        out = asdict(self)
        out["rays_per_s"] = self.rays_per_s
        out["tests_per_s"] = self.rays_per_s * self.spheres
        return out


# --- the entries -------------------------------------------------------------------------------

def _numpy_entries(w: Workload, m: int, repeats: int) -> list[Entry]:
    from harness.custom.intersect import INTERSECTORS

    out = []
    n = len(w.origins)
    for f in FORMULATION_NAMES:
        for p in PRECISION_NAMES:
            name = f"{f}-{p}"
            intersector = INTERSECTORS[name]

            def call_on(k, intersector=intersector):
                return intersector(w.origins[:k], w.directions[:k], w.centers, w.radii, 0.0, np.inf)

            k = subsample_size(call_on, n, SLOW_CALL_SECONDS)
            seconds, times = median_time(lambda: call_on(k), repeats, warm_up=False)
            hit = float(np.mean(call_on(min(k, 1 << 14))[1] >= 0))
            out.append(Entry(f"numpy {name}", "numpy", m, k, seconds, times, k < n, hit))
    return out


def _oracle_entry(w: Workload, m: int, repeats: int) -> Entry:
    from harness.oracle import exact_intersect

    n = len(w.origins)

    def call_on(k):
        return exact_intersect(w.origins[:k], w.directions[:k], w.centers, w.radii, 0.0, np.inf)

    k = subsample_size(call_on, n, ORACLE_CALL_SECONDS)
    result = None

    def call():
        nonlocal result
        result = call_on(k)

    seconds, times = median_time(call, repeats, warm_up=False)
    return Entry(ORACLE, "oracle", m, k, seconds, times, k < n, float(np.mean(result.index >= 0)),
                 f"{result.fallback_rays} rays needed the rational fallback")


def _jit_and_mitsuba_entries(w: Workload, m: int, repeats: int, *, jit_ok: bool, mitsuba_ok: bool):
    """The Dr.Jit entries, the streaming bound and Mitsuba's, timed interleaved;
    then the breakdowns of the Dr.Jit float32 calls and, at the target sphere
    counts, of their kernels."""
    from contextlib import ExitStack

    from harness.custom.drjit_backend import DRJIT_INTERSECTORS

    n = len(w.origins)
    calls: dict[str, Callable[[], object]] = {}
    labels: dict[str, tuple[str, str]] = {}
    with ExitStack() as stack:
        jit = DrJitProbe(w) if jit_ok else None
        mits = stack.enter_context(MitsubaProbe(w)) if mitsuba_ok else None
        if jit is not None:
            for f in FORMULATION_NAMES:
                for p in PRECISION_NAMES:
                    calls[f"drjit {f}-{p}"] = lambda name=f"{f}-{p}": jit.intersect(name)
                    labels[f"drjit {f}-{p}"] = ("drjit", "")
            contract = DRJIT_INTERSECTORS["rtg-f32-drjit"]
            calls[CONTRACT] = lambda: contract(w.origins, w.directions, w.centers, w.radii, 0.0, np.inf)
            labels[CONTRACT] = ("drjit-contract", "numpy (N, 3) in, numpy out: the intersector contract")
            calls[STREAMING] = jit.streaming
            labels[STREAMING] = ("streaming", "reads 6 floats, writes 1 float per ray (their sum)")
        if mits is not None:
            for label, method in ((MITSUBA_PRELIMINARY, "ray_intersect_preliminary"), (MITSUBA_FULL, "ray_intersect")):
                calls[label] = lambda method=method: mits.call(method)
                labels[label] = ("mitsuba", f"{MITSUBA_VARIANT}, normalized directions, dr.eval of the whole result")
        times = interleaved(calls, repeats)
        entries = []
        for name, values in times.items():
            group, note = labels[name]
            hit = None
            if group == "drjit":
                hit = float(np.mean(np.array(jit.intersect(name.split(" ")[1])[1]) >= 0))
            elif group == "mitsuba":
                hit = float(np.mean(np.array(calls[name]().is_valid())))
            entries.append(Entry(name, group, m, n, statistics.median(values), values, False, hit, note))
        breakdown, stages = [], []
        if jit is not None:
            runs = max(3, repeats)
            breakdown = [jit.breakdown(f"{f}-f32", runs) for f in FORMULATION_NAMES]
            if m in (*TARGET_MITSUBA_SPHERES, *TARGET_STREAMING_SPHERES):
                stages = [jit.stages(f"{f}-f32", runs) for f in FORMULATION_NAMES]
    return entries, breakdown, stages


# --- ratios, targets, the run ---------------------------------------------------------------------

RATIOS = (
    *((f"drjit {f}-f32", MITSUBA_PRELIMINARY) for f in FORMULATION_NAMES),
    ("drjit rtg-f32", MITSUBA_FULL),
    *((f"drjit {f}-f32", STREAMING) for f in FORMULATION_NAMES),
    ("drjit rtg-f32", "numpy rtg-f32"),
    ("drjit rtg-f64", "numpy rtg-f64"),
    (CONTRACT, "drjit rtg-f32"),
    ("numpy rtg-f64", ORACLE),
    (MITSUBA_PRELIMINARY, STREAMING),
)


def ratios(entries: list[Entry]) -> list[dict]:
    """Rays/s of one entry over another's at the same sphere count, both measured in this run."""
    rate = {(e.entry, e.spheres): e.rays_per_s for e in entries}
    out = []
    for m in sorted({e.spheres for e in entries}):
        for a, b in RATIOS:
            if (a, m) in rate and (b, m) in rate:
                out.append({"spheres": m, "numerator": a, "denominator": b, "ratio": rate[a, m] / rate[b, m]})
    return out


def _stage_note(st: dict) -> str:
    return ("kernel parts (ms): read {read:.2f}, +terms {terms:.2f}, +discriminant {discriminant:.2f}, "
            "+roots {roots:.2f}, full {full:.2f}").format(
        **{k[:-2]: v * 1e3 for k, v in st.items() if k.endswith("_s")})


def targets(entries: list[Entry], breakdown: list[dict], stages: list[dict] = ()) -> list[dict]:
    """Issue 6's targets for the Dr.Jit float32 intersectors, with the measured
    parts of the call and of the kernel (where the time goes)."""
    rate = {(e.entry, e.spheres): e.rays_per_s for e in entries}
    parts = {(b["entry"], b["spheres"]): b for b in breakdown}
    kernel_parts = {(st["entry"], st["spheres"]): st for st in stages}
    out = []
    checks = [(m, MITSUBA_PRELIMINARY, TARGET_OVER_MITSUBA) for m in TARGET_MITSUBA_SPHERES]
    checks += [(m, STREAMING, TARGET_OVER_STREAMING) for m in TARGET_STREAMING_SPHERES]
    for f in FORMULATION_NAMES:
        name = f"drjit {f}-f32"
        for m, against, wanted in checks:
            row = {"entry": name, "spheres": m, "against": against, "wanted": wanted}
            if (name, m) not in rate or (against, m) not in rate:
                out.append({**row, "ratio": None, "met": None, "note": "not measured in this run"})
                continue
            ratio = rate[name, m] / rate[against, m]
            notes = []
            b = parts.get((name, m))
            if b is not None:
                notes.append(f"one call {b['total_s'] * 1e3:.2f} ms = Python tracing {b['trace_s'] * 1e3:.2f} + "
                             f"kernel {b['kernel_s'] * 1e3:.2f} ({b['kernel_ns_per_test']:.2f} ns per ray-sphere "
                             f"test, {b['kernel_GB_per_s'] or 0:.1f} GB/s) + other {b['other_s'] * 1e3:.2f}; "
                             f"streaming kernel {b['streaming_kernel_s'] * 1e3:.2f} ms "
                             f"({b['streaming_GB_per_s'] or 0:.1f} GB/s)")
            if (name, m) in kernel_parts:
                notes.append(_stage_note(kernel_parts[name, m]))
            out.append({**row, "ratio": ratio, "met": ratio >= wanted, "note": "; ".join(notes)})
    return out


def machine() -> dict:
    info = {"platform": platform.platform(), "processor": platform.processor() or platform.machine(),
            "cpus": os.cpu_count(), "numpy": np.__version__}
    try:
        import drjit as dr
        import mitsuba as mi

        info.update(drjit=dr.__version__, mitsuba=mi.__version__, drjit_threads=dr.thread_count())
    except Exception:  # the numpy part of the bench runs without them
        pass
    return info


def shading_entries(scene_names, repeats: int) -> list[dict]:
    """Seconds per whole custom render of each scene, numpy shader against Dr.Jit's,
    in interleaved rounds; with samples/s and the ratio."""
    from harness.custom.render import render_custom
    from harness.entrants import resolve
    from harness.plan import plan_scene
    from harness.scene_file import load_scene
    from harness.scene_folder import DEFAULT_SCENES_DIR, SCENE_FILE

    rows = []
    for name in scene_names:
        scene = load_scene(DEFAULT_SCENES_DIR / name / SCENE_FILE)
        plan = plan_scene(scene)
        samples = scene.camera.width * scene.camera.height * (scene.render.spp if plan.has("monte_carlo") else 1)
        calls = {entrant: (lambda i=resolve(entrant): render_custom(scene, i))
                 for entrant in SHADING_ENTRANTS}
        times = {entrant: statistics.median(t) for entrant, t in interleaved(calls, repeats).items()}
        numpy_s, drjit_s = (times[e] for e in SHADING_ENTRANTS)
        rows.append({"scene": name, "samples": samples, "stages": list(plan.stages),
                     "seconds": times, "samples_per_s": {e: samples / t for e, t in times.items()},
                     "ratio": numpy_s / drjit_s})
    return rows


def run_bench(n_rays: int, sphere_counts, repeats: int, seed: int = DEFAULT_SEED, *,
              shading_scenes=SHADING_SCENES, log: Callable[[str], None] = lambda s: None) -> dict:
    """Measure everything; return the JSON-ready record (no printing, no files)."""
    from harness.custom.drjit_backend import default_device, unavailable_reason

    device = default_device()
    jit_reason = unavailable_reason(device)
    entries: list[Entry] = []
    breakdown: list[dict] = []
    stages: list[dict] = []
    skipped: list[str] = []
    started = time.perf_counter()
    for m in sphere_counts:
        w = workload(n_rays, m, seed)
        log(f"{m} spheres: Dr.Jit and Mitsuba")
        mitsuba_reason = unavailable_reason("llvm")
        if jit_reason is not None:
            skipped.append(f"drjit at {m} spheres: {jit_reason}")
        if mitsuba_reason is not None:
            skipped.append(f"mitsuba at {m} spheres: {mitsuba_reason}")
        if jit_reason is None or mitsuba_reason is None:
            jit_entries, parts, kernel_parts = _jit_and_mitsuba_entries(
                w, m, repeats, jit_ok=jit_reason is None, mitsuba_ok=mitsuba_reason is None)
            entries += jit_entries
            breakdown += parts
            stages += kernel_parts
        log(f"{m} spheres: numpy")
        entries += _numpy_entries(w, m, repeats)
        log(f"{m} spheres: oracle")
        entries.append(_oracle_entry(w, m, repeats))
    shading = []
    if jit_reason is None and shading_scenes:
        log(f"shading: {', '.join(shading_scenes)}")
        shading = shading_entries(shading_scenes, repeats)
    elif shading_scenes:
        skipped.append(f"shading on Dr.Jit: {jit_reason}")
    return {
        "config": {"rays": n_rays, "spheres": list(sphere_counts), "repeats": repeats, "seed": seed,
                   "drjit_device": device, "mitsuba_variant": MITSUBA_VARIANT,
                   "slow_call_seconds": SLOW_CALL_SECONDS, "oracle_call_seconds": ORACLE_CALL_SECONDS},
        "machine": machine(),
        "seconds": time.perf_counter() - started,
        "results": [e.record() for e in entries],
        "ratios": ratios(entries),
        "targets": targets(entries, breakdown, stages),
        "breakdown": breakdown,
        "stages": stages,
        "shading": shading,
        "skipped": skipped,
    }
