"""Probes: what the bench times beyond the intersector contract. The Dr.Jit kernels on Dr.Jit arrays
already in memory (whole, split into call parts, and part by part through
:func:`harness.custom.intersect.partial_kernel`), the streaming bound, and Mitsuba's own
``ray_intersect_preliminary`` / ``ray_intersect`` on the entrants' scene of the same spheres
(:func:`harness.reference.entrants.sphere_scene`)."""

from __future__ import annotations

import statistics
import time

import numpy as np

from harness.bench.workload import Workload

MITSUBA_VARIANT = "llvm_ad_rgb"
PRECISION_NAMES = ("f32", "f64")


class DrJitProbe:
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
        with kernel_history(dr):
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
                parts["kernel_s"].append(jit_kernel_seconds(dr))
                dr.kernel_history_clear()
                self.streaming()
                parts["streaming_kernel_s"].append(jit_kernel_seconds(dr))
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
        from harness.custom.intersect import FORMULATIONS, partial_kernel

        dr = self.dr
        formulation_name, precision = name.split("-")
        formulation = FORMULATIONS[formulation_name]
        xp = self.backends[precision]
        o, d = self.rays[precision]

        def partial(stage: str):
            dr.eval(partial_kernel(xp, formulation, o, d, xp.spheres(self.w.centers, self.w.radii), stage))
            dr.sync_thread()

        calls = {"read": self.streaming, "terms": lambda: partial("terms"),
                 "discriminant": lambda: partial("discriminant"), "roots": lambda: partial("roots"),
                 "full": lambda: self.intersect(name)}
        out = {"entry": f"drjit {name}", "spheres": len(self.w.radii)}
        with kernel_history(dr):
            for stage, call in calls.items():
                call()  # compiles
                times = []
                for _ in range(runs):
                    dr.kernel_history_clear()
                    call()
                    times.append(jit_kernel_seconds(dr))
                out[f"{stage}_s"] = statistics.median(times)
        return out


class kernel_history:
    def __init__(self, dr):
        self.dr = dr

    def __enter__(self):
        self.previous = self.dr.flag(self.dr.JitFlag.KernelHistory)
        self.dr.set_flag(self.dr.JitFlag.KernelHistory, True)
        self.dr.kernel_history_clear()

    def __exit__(self, *exc):
        self.dr.kernel_history_clear()
        self.dr.set_flag(self.dr.JitFlag.KernelHistory, self.previous)


def jit_kernel_seconds(dr) -> float:
    return sum(k.get("execution_time", 0.0) for k in dr.kernel_history()
               if k.get("type") == dr.KernelType.JIT) / 1e3


class MitsubaProbe:
    """Mitsuba's scene of the workload's spheres and its rays (normalized
    directions), in llvm_ad_rgb while in use; the variant active before is
    active again after."""

    def __init__(self, w: Workload):
        self.w = w

    def __enter__(self):
        from harness.reference.entrants import activate_variant, sphere_scene

        mi, self.previous = activate_variant("harness bench", MITSUBA_VARIANT)
        import drjit as dr  # after activate_variant: Dr.Jit must see DRJIT_LIBLLVM_PATH first

        self.mi, self.dr = mi, dr
        w = self.w
        self.scene = sphere_scene(mi, MITSUBA_VARIANT, w.centers, w.radii)[0]
        d64 = w.directions.astype(np.float64)
        unit = (d64 / np.linalg.norm(d64, axis=1, keepdims=True)).astype(np.float32)
        self.ray = mi.Ray3f(mi.Point3f(*(mi.Float(np.ascontiguousarray(x)) for x in w.origins.T)),
                            mi.Vector3f(*(mi.Float(np.ascontiguousarray(x)) for x in unit.T)))
        dr.eval(self.ray)
        dr.sync_thread()
        return self

    def __exit__(self, *exc):
        from harness.reference.entrants import restore_variant

        restore_variant(self.mi, self.previous)

    def call(self, method: str):
        """Time ``scene.<method>(ray)`` plus ``dr.eval`` of its whole result."""
        result = getattr(self.scene, method)(self.ray)
        self.dr.eval(result)
        self.dr.sync_thread()
        return result
