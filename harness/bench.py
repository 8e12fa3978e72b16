"""``harness bench``: throughput of every intersector backend on the same rays,
against Mitsuba, the exact oracle and the memory bound, measured in one run.

For each sphere count (default 1, 8, 64, 256) one seeded workload: the
spheres in a box, ``--rays`` rays (default 2^20) from an origin cloud aimed at
jittered points around randomly chosen spheres (so that about half of them
hit), with unnormalized directions. Entries, each timed as the median of
at least ``--repeats`` calls after warm-up calls (which absorb JIT
compilation); a call faster than 0.1 s / ``--repeats`` is repeated more, up
to 50 calls. The Dr.Jit and Mitsuba entries and the streaming bound are timed
in interleaved rounds, so that the load of a shared machine weighs on all of
them alike and their ratios hold:

``drjit <formulation>-<precision>``
    the Dr.Jit kernel (:mod:`harness.custom.drjit_backend`) on Dr.Jit arrays
    already in memory: the sphere parameters (remembered after the first call),
    tracing, ``dr.eval`` of ``t`` and the index, and waiting for the kernel;
``drjit rtg-f32 numpy in/out``
    the same through the intersector contract, conversions from and to numpy
    included;
``numpy <formulation>-<precision>``
    the registered numpy intersectors;
``mitsuba preliminary``, ``mitsuba ray_intersect``
    ``scene.ray_intersect_preliminary`` and ``scene.ray_intersect`` in
    ``llvm_ad_rgb`` on a Mitsuba scene of the same spheres (normalized
    directions); the call plus ``dr.eval`` of its whole result;
``oracle exact``
    :func:`harness.oracle.exact_intersect`;
``streaming bound``
    a Dr.Jit kernel that only reads the six ray components and writes one
    float per ray (their sum): the memory bound of any kernel over these rays
    (where the 28 bytes a ray it moves fit in the last-level cache, as 2^20
    rays do on a server CPU, a cache-bandwidth bound).

``shading`` (a table of its own)
    the whole custom render of a shipped scene (camera-ray hits and shading,
    Monte Carlo samples included) with the numpy shader (``rtg-f32``) and the
    Dr.Jit one (``rtg-f32-drjit``, :mod:`harness.custom.drjit_shade`), timed
    in interleaved rounds; samples/s is camera rays times samples per pixel.

Slow entries (numpy, the oracle) are timed on a prefix of the rays sized so
that one call takes about 0.1 s (0.25 s for the oracle), never more rays
than the workload has; their rays/s is the rate measured on that subsample
(marked ``*``). Ray-sphere tests/s is rays/s times the sphere count, for
every entry (a BVH, as Mitsuba's, tests fewer). The ratios, the targets of
issue 6 (Dr.Jit float32 at least 2x Mitsuba's ``ray_intersect_preliminary``
at 1 and 8 spheres, at least half the streaming bound at 1 sphere) and a
breakdown of the Dr.Jit call (Python tracing, kernel time from Dr.Jit's kernel
history, the rest) are printed and written to JSON with a log-log plot.
"""

from __future__ import annotations

import json
import os
import platform
import statistics
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

DEFAULT_RAYS = 1 << 20
DEFAULT_SPHERES = (1, 8, 64, 256)
DEFAULT_REPEATS = 5
DEFAULT_SEED = 0
QUICK_RAYS, QUICK_SPHERES, QUICK_REPEATS = 1 << 14, (1, 8), 1

SLOW_CALL_SECONDS = 0.1
"""Numpy entries: the ray prefix is sized so that one call takes about this long."""
ORACLE_CALL_SECONDS = 0.25
MIN_SUBSAMPLE = 1 << 10
MIN_MEASURE_SECONDS = 0.1
"""A call faster than this is repeated beyond ``--repeats`` until this much time is measured."""
MAX_REPEATS = 50
PILOT_RAYS = 1 << 10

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
PRECISION_NAMES = ("f32", "f64")
MITSUBA_VARIANT = "llvm_ad_rgb"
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


@dataclass
class Workload:
    origins: np.ndarray
    directions: np.ndarray
    centers: np.ndarray
    radii: np.ndarray


def workload(n_rays: int, n_spheres: int, seed: int = DEFAULT_SEED) -> Workload:
    """Seeded spheres in [-4, 4]^3 (radii 0.25-0.75) and rays from a cloud
    around (0, 0, 20) towards points within 1.2 radii of a random sphere's
    centre; directions unnormalized (length about 1 to 4)."""
    rng = np.random.default_rng([seed, n_spheres])
    centers = rng.uniform(-4, 4, (n_spheres, 3)).astype(np.float32)
    radii = rng.uniform(0.25, 0.75, n_spheres).astype(np.float32)
    origins = (rng.uniform(-2, 2, (n_rays, 3)) + [0, 0, 20]).astype(np.float32)
    aim = rng.integers(n_spheres, size=n_rays)
    targets = centers[aim] + rng.uniform(-1.2, 1.2, (n_rays, 3)) * radii[aim, None]
    directions = ((targets - origins) * rng.uniform(0.05, 0.2, n_rays)[:, None]).astype(np.float32)
    return Workload(origins, directions, centers, radii)


def _median_time(call: Callable[[], object], repeats: int, *, warm_up: bool = True) -> tuple[float, list[float]]:
    """Median seconds of ``repeats`` calls after one warm-up call; a fast call is
    repeated until :data:`MIN_MEASURE_SECONDS` have passed (at most
    :data:`MAX_REPEATS` calls), which steadies the millisecond entries."""
    if warm_up:
        call()
    times: list[float] = []
    while len(times) < repeats or (sum(times) < MIN_MEASURE_SECONDS and len(times) < MAX_REPEATS):
        start = time.perf_counter()
        call()
        times.append(time.perf_counter() - start)
    return statistics.median(times), times


def _subsample_size(call_on: Callable[[int], object], n_rays: int, budget_s: float) -> int:
    """A power-of-two prefix of the rays whose call takes about ``budget_s``, at
    most ``n_rays``, from pilot calls on growing prefixes (until one takes a
    fifth of the budget, so that fixed costs do not count as per-ray ones);
    the pilots also warm up."""
    k = min(n_rays, PILOT_RAYS)
    while True:
        start = time.perf_counter()
        call_on(k)
        elapsed = time.perf_counter() - start
        if elapsed >= budget_s / 5 or k >= n_rays:
            break
        k = min(n_rays, 4 * k)
    fits = budget_s * k / max(elapsed, 1e-9)
    if fits >= n_rays:
        return n_rays
    return int(min(n_rays, max(MIN_SUBSAMPLE, 2 ** int(np.floor(np.log2(max(fits, 1)))))))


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

            k = _subsample_size(call_on, n, SLOW_CALL_SECONDS)
            seconds, times = _median_time(lambda: call_on(k), repeats, warm_up=False)
            hit = float(np.mean(call_on(min(k, 1 << 14))[1] >= 0))
            out.append(Entry(f"numpy {name}", "numpy", m, k, seconds, times, k < n, hit))
    return out


def _oracle_entry(w: Workload, m: int, repeats: int) -> Entry:
    from harness.oracle import exact_intersect

    n = len(w.origins)

    def call_on(k):
        return exact_intersect(w.origins[:k], w.directions[:k], w.centers, w.radii, 0.0, np.inf)

    k = _subsample_size(call_on, n, ORACLE_CALL_SECONDS)
    result = None

    def call():
        nonlocal result
        result = call_on(k)

    seconds, times = _median_time(call, repeats, warm_up=False)
    return Entry(ORACLE, "oracle", m, k, seconds, times, k < n, float(np.mean(result.index >= 0)),
                 f"{result.fallback_rays} rays needed the rational fallback")


class _DrJit:
    """Dr.Jit rays of one workload, in memory before anything is timed."""

    def __init__(self, w: Workload):
        from harness.custom.drjit_backend import DRJIT_INTERSECTORS, kernel_of

        self.w = w
        self.kernels = {name: kernel_of(i) for name, i in DRJIT_INTERSECTORS.items()}
        self.backends = {p: self.kernels[f"rtg-{p}-drjit"].backend() for p in PRECISION_NAMES}
        self.dr = self.backends["f32"].dr
        self.rays = {}
        for p, xp in self.backends.items():
            o, d = xp.rays(w.origins, w.directions)
            self.dr.eval(o, d)
            self.rays[p] = (o, d)
        self.dr.sync_thread()

    def intersect(self, name: str):
        kernel = self.kernels[f"{name}-drjit"]
        xp = self.backends[kernel.precision]
        o, d = self.rays[kernel.precision]
        spheres = xp.spheres(self.w.centers, self.w.radii)
        t, index = kernel.trace(xp, o, d, spheres, len(self.w.origins), 0.0, float("inf"))
        self.dr.eval(t, index)
        self.dr.sync_thread()
        return t, index

    def streaming(self):
        o, d = self.rays["f32"]
        t = o[0] + o[1] + o[2] + d[0] + d[1] + d[2]
        self.dr.eval(t)
        self.dr.sync_thread()
        return t

    def breakdown(self, name: str, runs: int) -> dict:
        """Calls of ``name`` split into Python tracing, kernel execution (Dr.Jit's
        kernel history) and the rest (launch, sphere parameters, waiting), each
        the median of ``runs`` calls; the streaming kernel measured alike."""
        dr = self.dr
        kernel = self.kernels[f"{name}-drjit"]
        xp = self.backends[kernel.precision]
        o, d = self.rays[kernel.precision]
        n = len(self.w.origins)
        parts: dict[str, list[float]] = {"total_s": [], "trace_s": [], "kernel_s": [], "streaming_kernel_s": []}
        with _kernel_history(dr):
            for _ in range(runs):
                dr.kernel_history_clear()
                start = time.perf_counter()
                spheres = xp.spheres(self.w.centers, self.w.radii)
                t, index = kernel.trace(xp, o, d, spheres, n, 0.0, float("inf"))
                traced = time.perf_counter()
                dr.eval(t, index)
                dr.sync_thread()
                end = time.perf_counter()
                parts["total_s"].append(end - start)
                parts["trace_s"].append(traced - start)
                parts["kernel_s"].append(_jit_kernel_seconds(dr))
                dr.kernel_history_clear()
                self.streaming()
                parts["streaming_kernel_s"].append(_jit_kernel_seconds(dr))
        out = {key: statistics.median(values) for key, values in parts.items()}
        size = np.dtype(xp.dtype).itemsize
        bytes_read, bytes_written = 6 * size * n, (size + 4) * n  # six components in; t and an int32 index out
        kernel_s, stream_s = out["kernel_s"], out["streaming_kernel_s"]
        return {
            "entry": f"drjit {name}", "spheres": len(self.w.radii), "rays": n, **out,
            "other_s": max(0.0, out["total_s"] - out["trace_s"] - kernel_s),
            "kernel_GB_per_s": (bytes_read + bytes_written) / kernel_s / 1e9 if kernel_s else None,
            "streaming_GB_per_s": (24 + 4) * n / stream_s / 1e9 if stream_s else None,
            "kernel_ns_per_test": kernel_s / (n * max(1, len(self.w.radii))) * 1e9,
        }

    def stages(self, name: str, runs: int) -> dict:
        """Kernel time of growing parts of the ``name`` kernel (float32), each
        writing one float per ray so that nothing is left out: ``read`` (the
        streaming kernel), ``terms`` (f, a, b', c' for every sphere),
        ``discriminant``, ``roots`` (with the square root and divisions) and
        ``full`` (the intersector: the range tests and the closest hit, writing
        t and the index). Medians of ``runs`` kernels, seconds."""
        from harness.custom.intersect import FORMULATIONS, _quadratic_terms

        dr = self.dr
        formulation_name, precision = name.split("-")
        formulation = FORMULATIONS[formulation_name]
        xp = self.backends[precision]
        o, d = self.rays[precision]

        def partial(stage: str):
            total = None
            for _, center, radius in xp.spheres(self.w.centers, self.w.radii):
                f = (o[0] - center[0], o[1] - center[1], o[2] - center[2])
                a, b_half, c = _quadratic_terms(f, d, radius)
                if stage == "terms":
                    value = a + b_half + c
                else:
                    disc = formulation.discriminant(xp, a, b_half, c, f, d, radius)
                    if stage == "discriminant":
                        value = disc
                    else:
                        real = disc >= 0
                        t0, t1 = formulation.roots(xp, a, b_half, c, xp.where(real, disc, xp.nan))
                        value = t0 + t1
                total = value if total is None else total + value
            dr.eval(total)
            dr.sync_thread()

        calls = {"read": self.streaming, "terms": lambda: partial("terms"),
                 "discriminant": lambda: partial("discriminant"), "roots": lambda: partial("roots"),
                 "full": lambda: self.intersect(name)}
        out = {"entry": f"drjit {name}", "spheres": len(self.w.radii)}
        with _kernel_history(dr):
            for stage, call in calls.items():
                call()  # compiles
                times = []
                for _ in range(runs):
                    dr.kernel_history_clear()
                    call()
                    times.append(_jit_kernel_seconds(dr))
                out[f"{stage}_s"] = statistics.median(times)
        return out


class _kernel_history:
    def __init__(self, dr):
        self.dr = dr

    def __enter__(self):
        self.previous = self.dr.flag(self.dr.JitFlag.KernelHistory)
        self.dr.set_flag(self.dr.JitFlag.KernelHistory, True)
        self.dr.kernel_history_clear()

    def __exit__(self, *exc):
        self.dr.kernel_history_clear()
        self.dr.set_flag(self.dr.JitFlag.KernelHistory, self.previous)


def _jit_kernel_seconds(dr) -> float:
    return sum(k.get("execution_time", 0.0) for k in dr.kernel_history()
               if k.get("type") == dr.KernelType.JIT) / 1e3


def _interleaved(calls: dict[str, Callable[[], object]], repeats: int) -> dict[str, list[float]]:
    """Seconds per call of every entry, measured in rounds that take each entry
    in turn, so that a change in the machine's load (a shared 2-core machine)
    weighs on every entry alike and their ratios hold. Each entry: two warm-up
    calls (the first compiles), then ``repeats`` rounds; in each round a fast
    entry is called several times, so that it gets about
    :data:`MIN_MEASURE_SECONDS` of measurements in all (at most
    :data:`MAX_REPEATS` calls)."""
    inner = {}
    for name, call in calls.items():
        call()
        start = time.perf_counter()
        call()
        estimate = max(time.perf_counter() - start, 1e-6)
        inner[name] = int(min(max(1, np.ceil(MIN_MEASURE_SECONDS / (repeats * estimate))),
                              max(1, MAX_REPEATS // repeats)))
    times: dict[str, list[float]] = {name: [] for name in calls}
    for _ in range(repeats):
        for name, call in calls.items():
            for _ in range(inner[name]):
                start = time.perf_counter()
                call()
                times[name].append(time.perf_counter() - start)
    return times


class _Mitsuba:
    """Mitsuba's scene of the workload's spheres and its rays (normalized
    directions), in llvm_ad_rgb while in use; the variant active before is
    active again after."""

    def __init__(self, w: Workload):
        self.w = w

    def __enter__(self):
        from harness import llvm
        from harness.reference.mitsuba_env import load_mitsuba
        from harness.reference.scene_spec import SPHERE_ID

        llvm.configure()
        import drjit as dr  # after llvm.configure(): Dr.Jit must see DRJIT_LIBLLVM_PATH first
        import mitsuba

        self.previous = mitsuba.variant()
        self.mi = mi = load_mitsuba(MITSUBA_VARIANT)
        self.dr = dr
        w = self.w
        spec: dict = {"type": "scene"}
        for k in range(len(w.radii)):
            spec[SPHERE_ID.format(k)] = {"type": "sphere", "center": [float(x) for x in w.centers[k]],
                                          "radius": float(w.radii[k])}
        self.scene = mi.load_dict(spec)
        d64 = w.directions.astype(np.float64)
        unit = (d64 / np.linalg.norm(d64, axis=1, keepdims=True)).astype(np.float32)
        self.ray = mi.Ray3f(mi.Point3f(*(mi.Float(np.ascontiguousarray(x)) for x in w.origins.T)),
                            mi.Vector3f(*(mi.Float(np.ascontiguousarray(x)) for x in unit.T)))
        dr.eval(self.ray)
        dr.sync_thread()
        return self

    def __exit__(self, *exc):
        if self.previous is not None and self.mi.variant() != self.previous:
            self.mi.set_variant(self.previous)

    def call(self, method: str):
        """Time ``scene.<method>(ray)`` plus ``dr.eval`` of its whole result."""
        result = getattr(self.scene, method)(self.ray)
        self.dr.eval(result)
        self.dr.sync_thread()
        return result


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
        jit = _DrJit(w) if jit_ok else None
        mits = stack.enter_context(_Mitsuba(w)) if mitsuba_ok else None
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
        times = _interleaved(calls, repeats)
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
    from harness.custom.plugin import resolve_intersector
    from harness.custom.render import render_custom
    from harness.plan import plan_scene
    from harness.run import DEFAULT_SCENES_DIR, SCENE_FILE
    from harness.scene import load_scene

    rows = []
    for name in scene_names:
        scene = load_scene(DEFAULT_SCENES_DIR / name / SCENE_FILE)
        plan = plan_scene(scene)
        samples = scene.camera.width * scene.camera.height * (scene.render.spp if plan.has("monte_carlo") else 1)
        calls = {entrant: (lambda i=resolve_intersector(entrant): render_custom(scene, i))
                 for entrant in SHADING_ENTRANTS}
        times = {entrant: statistics.median(t) for entrant, t in _interleaved(calls, repeats).items()}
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


# --- output ---------------------------------------------------------------------------------------

def _si(x: float) -> str:
    for scale, suffix in ((1e12, "T"), (1e9, "G"), (1e6, "M"), (1e3, "k")):
        if x >= scale:
            return f"{x / scale:.3g}{suffix}"
    return f"{x:.3g}"


def format_tables(record: dict) -> str:
    counts = record["config"]["spheres"]
    rows: dict[str, dict[int, dict]] = {}
    for r in record["results"]:
        rows.setdefault(r["entry"], {})[r["spheres"]] = r
    width = max(len(name) for name in rows) + 2 if rows else 10
    header = "".ljust(width) + "".join(f"{m} sphere{'s' if m != 1 else ''}".rjust(14) for m in counts)
    lines = []
    for title, key in (("rays/s", "rays_per_s"), ("ray-sphere tests/s", "tests_per_s")):
        lines += ["", f"{title} (* = on a prefix of the rays, see 'rays' in the JSON)", header]
        for name, cells in rows.items():
            line = name.ljust(width)
            for m in counts:
                cell = cells.get(m)
                line += ("-" if cell is None else _si(cell[key]) + ("*" if cell["subsampled"] else " ")).rjust(14)
            lines.append(line)
    hits = {m: r["hit_fraction"] for r in record["results"] if r["entry"] == "drjit rtg-f32"
            for m in [r["spheres"]]}
    if hits:
        lines += ["", "hit fraction (drjit rtg-f32): " + ", ".join(f"{m}: {h:.2f}" for m, h in hits.items())]
    lines += ["", "ratios of rays/s, measured in this run"]
    for r in record["ratios"]:
        lines.append(f"  {r['spheres']:4d} spheres  {r['numerator']} / {r['denominator']}: {r['ratio']:.3g}")
    lines += ["", "targets (issue 6)"]
    for t in record["targets"]:
        if t["met"] is None:
            lines.append(f"  {t['entry']} >= {t['wanted']:g} x {t['against']} at {t['spheres']} spheres: not measured")
            continue
        verdict = "MET" if t["met"] else "MISSED"
        lines.append(f"  {verdict:6s} {t['entry']} >= {t['wanted']:g} x {t['against']} at {t['spheres']} "
                     f"sphere{'s' if t['spheres'] != 1 else ''}: {t['ratio']:.3g} x")
        if t["note"]:
            lines.append(f"         {t['note']}")
    if record["breakdown"]:
        lines += ["", "Dr.Jit call breakdown (ms): total = Python tracing + kernel + other; kernel ns/test, GB/s"]
        for b in record["breakdown"]:
            lines.append(f"  {b['entry']:18s} {b['spheres']:4d} spheres  {b['total_s'] * 1e3:8.2f} = "
                         f"{b['trace_s'] * 1e3:6.2f} + {b['kernel_s'] * 1e3:8.2f} + {b['other_s'] * 1e3:6.2f}   "
                         f"{b['kernel_ns_per_test']:.3f} ns/test, {b['kernel_GB_per_s'] or 0:.1f} GB/s "
                         f"(streaming {b['streaming_GB_per_s'] or 0:.1f} GB/s)")
    if record.get("stages"):
        lines += ["", "Dr.Jit kernel parts (ms, kernel time only; each part includes the ones before it)",
                  "  " + "".ljust(22) + "".join(k.rjust(14) for k in ("read", "+terms", "+discriminant",
                                                                   "+roots", "full"))]
        for st in record["stages"]:
            lines.append(f"  {st['entry']:18s} {st['spheres']:4d}" + "".join(
                f"{st[k] * 1e3:14.2f}" for k in ("read_s", "terms_s", "discriminant_s", "roots_s", "full_s")))
    if record.get("shading"):
        numpy_name, drjit_name = SHADING_ENTRANTS
        lines += ["", f"shading: whole custom render, samples/s ({numpy_name}: numpy shader, {drjit_name}: "
                      "Dr.Jit shader), ratio Dr.Jit / numpy measured in this run"]
        for row in record["shading"]:
            rates = row["samples_per_s"]
            lines.append(f"  {row['scene']:24s} {row['samples']:9d} samples  {_si(rates[numpy_name]):>7s} "
                         f"{_si(rates[drjit_name]):>7s}  {row['ratio']:.3g} x   ({', '.join(row['stages'])})")
    for s in record["skipped"]:
        lines.append(f"skipped: {s}")
    return "\n".join(lines)


def _style(name: str) -> dict:
    """One colour per formulation and precision, one marker and line per backend."""
    colours = {f"{f}-{p}": f"C{i}" for i, (f, p) in enumerate(
        (f, p) for f in FORMULATION_NAMES for p in PRECISION_NAMES)}
    colours.update({MITSUBA_PRELIMINARY: "C6", MITSUBA_FULL: "C7", ORACLE: "C8", STREAMING: "black"})
    key = name.split(" ")[1] if name.startswith(("drjit ", "numpy ")) else name
    style = {"color": colours.get(key, "C9"), "marker": "o", "linestyle": "-"}
    if name == STREAMING:
        style.update(marker="", linestyle="--", linewidth=2)
    elif name == CONTRACT:
        style.update(marker="D", linestyle="-.")
    elif name.startswith("numpy"):
        style.update(marker="x", linestyle=":")
    elif name.startswith("mitsuba"):
        style.update(marker="s")
    elif name == ORACLE:
        style.update(marker="^")
    return style


def plot(record: dict, path: Path) -> None:
    from harness.report.figures import plt

    rows: dict[str, list[tuple[int, float, float]]] = {}
    for r in record["results"]:
        rows.setdefault(r["entry"], []).append((r["spheres"], r["rays_per_s"], r["tests_per_s"]))
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.8), dpi=100)
    for name, points in rows.items():
        points.sort()
        for ax, k in zip(axes, (1, 2)):
            ax.plot([p[0] for p in points], [p[k] for p in points], label=name, **_style(name))
    for ax, label in zip(axes, ("rays/s", "ray-sphere tests/s")):
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("spheres")
        ax.set_ylabel(label)
        ax.grid(True, which="major", alpha=0.3)
    cfg = record["config"]
    axes[0].set_title(f"throughput, {cfg['rays']} rays, median of {cfg['repeats']}", fontsize=10)
    axes[1].legend(fontsize=7, loc="center left", bbox_to_anchor=(1.02, 0.5))
    fig.savefig(path, bbox_inches="tight")
    plt.close(fig)


def default_out_dir(reports: Path = Path("reports")) -> Path:
    stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
    path = reports / f"bench-{stamp}"
    k = 1
    while path.exists():
        path = reports / f"bench-{stamp}-{k}"
        k += 1
    return path


# --- the command ----------------------------------------------------------------------------------

def add_parser(subparsers) -> None:
    """Add ``bench`` to the CLI's subparsers (call :func:`run` with the parsed args)."""
    p = subparsers.add_parser("bench", help="throughput of every intersector backend, Mitsuba, the oracle "
                                            "and the memory bound on the same rays")
    p.add_argument("--rays", type=int, default=None, metavar="N", help=f"rays per sphere count (default 2^20; "
                                                                       f"--quick: 2^{QUICK_RAYS.bit_length() - 1})")
    p.add_argument("--spheres", type=int, nargs="+", default=None, metavar="M",
                   help="sphere counts (default: 1 8 64 256; --quick: 1 8)")
    p.add_argument("--repeats", type=int, default=None, metavar="K",
                   help="timed calls per entry, the median is kept (default 5; --quick: 1)")
    p.add_argument("--seed", type=int, default=DEFAULT_SEED)
    p.add_argument("--quick", action="store_true", help="a small smoke run: 2^14 rays, 1 and 8 spheres, 1 repeat")
    p.add_argument("--out", type=Path, default=None, metavar="DIR",
                   help="folder for the plot and the JSON (default: reports/bench-<UTC time>/)")
    p.add_argument("--json", type=Path, default=None, metavar="FILE", help="the JSON (default: DIR/bench.json)")


def _options(args) -> tuple[int, list[int], int]:
    from harness.errors import InputError

    rays = args.rays if args.rays is not None else (QUICK_RAYS if args.quick else DEFAULT_RAYS)
    spheres = args.spheres if args.spheres is not None else list(QUICK_SPHERES if args.quick else DEFAULT_SPHERES)
    repeats = args.repeats if args.repeats is not None else (QUICK_REPEATS if args.quick else DEFAULT_REPEATS)
    if rays < 1:
        raise InputError(f"--rays: must be >= 1, got {rays}")
    if not spheres or min(spheres) < 1:
        raise InputError(f"--spheres: every count must be >= 1, got {spheres}")
    if repeats < 1:
        raise InputError(f"--repeats: must be >= 1, got {repeats}")
    return rays, spheres, repeats


def run(args) -> int:
    """``harness bench``: measure, print the tables, write the JSON and the plot. Returns 0."""
    rays, spheres, repeats = _options(args)
    out_dir = args.out if args.out is not None else default_out_dir()
    json_path = args.json if args.json is not None else out_dir / "bench.json"
    print(f"harness bench: {rays} rays per sphere count {' '.join(map(str, spheres))}, median of >= {repeats} calls "
          f"after a warm-up, seed {args.seed}; numpy and the oracle on a prefix of the rays sized to "
          f"~{SLOW_CALL_SECONDS:g} s / ~{ORACLE_CALL_SECONDS:g} s a call", flush=True)
    shading_scenes = QUICK_SHADING_SCENES if args.quick else SHADING_SCENES
    record = run_bench(rays, spheres, repeats, args.seed, shading_scenes=shading_scenes,
                       log=lambda s: print(f"  measuring {s}", flush=True))
    print(f"machine: {record['machine']}; Dr.Jit device {record['config']['drjit_device']}; "
          f"measured in {record['seconds']:.0f} s")
    print(format_tables(record))
    out_dir.mkdir(parents=True, exist_ok=True)
    figure = out_dir / "throughput.png"
    plot(record, figure)
    record["figure"] = str(figure)
    json_path.parent.mkdir(parents=True, exist_ok=True)
    json_path.write_text(json.dumps(record, indent=1))
    print(f"\nplot: {figure}\njson: {json_path}")
    return 0
