"""``harness bench --scale``: how the harness's own commands scale with image size and sphere count.

For every rung of a ladder (:data:`LADDERS`) one generated scene (:func:`scene_toml`: seeded, diffuse spheres
under a point light, the camera of ``reference_scenes/many_spheres``) is written into a temporary scenes
folder and checked by the scene validator; a rung it refuses is recorded with the limit that refused it
(:data:`harness.scene_limits.LIMITS`) and nothing is run for it. For the others, in each of ``repeats``
rounds, ``harness reference NAME --scenes DIR`` (Mitsuba's render, ``CI`` unset: the command refuses to run
under CI) and then ``harness run NAME --scenes DIR --no-stiff`` are timed as child processes (wall time, from
start to exit, interpreter start and imports included), with each child's peak memory (:func:`timed_child`:
the sampled peak of its process tree's summed PSS, since ``harness run`` forks workers for a large image) and
the machine's 1-minute load average (:func:`os.getloadavg`) just before it. Rounds
take every rung in turn, so a change of load weighs on all of them alike, and the ratio run / reference of
one rung compares two commands measured in the same run. Dr.Jit's and Mitsuba's on-disk kernel cache is
the user's, as for any run: the first round may compile what later rounds find cached.

Then the compile time of the Dr.Jit intersector (``rtg-f32-drjit``, the brute-force loop over the spheres
unrolled into one kernel) by sphere count: the first call of the intersector in a fresh process whose
Dr.Jit kernel cache is empty (``HOME`` is a new folder: Dr.Jit keeps its cache in ``$HOME/.drjit``), on
:data:`COMPILE_RAYS` rays after a first kernel has started Dr.Jit, against the second call of the same
kernel; and the LLVM compile time that Dr.Jit's kernel history records for it.

Last, the crossover: the sphere count from which Mitsuba's BVH (``ray_intersect_preliminary`` in
``llvm_ad_rgb``) intersects more rays a second than the custom brute-force Dr.Jit kernel, both timed in
interleaved rounds on the workload of ``harness bench`` (:mod:`harness.bench.probes`,
:func:`harness.bench.timing.interleaved`), counts doubling until Mitsuba is faster; the crossing is
interpolated log-log between the two counts that bracket it.

Every timing is reported as the minimum and the median of ``repeats``; every number is measured here.
"""

from __future__ import annotations

import math
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from harness.bench.workload import workload
from harness.errors import SceneError
from harness.scene_limits import LIMITS

DEFAULT_REPEATS = 3


@dataclass(frozen=True)
class Rung:
    """One generated scene of a ladder."""

    ladder: str
    """``image`` (image size at a few spheres) or ``spheres`` (sphere count at a fixed image)."""
    width: int
    height: int
    spheres: int

    @property
    def name(self) -> str:
        return f"scale-{self.width}x{self.height}-{self.spheres}"

    @property
    def pixels(self) -> int:
        return self.width * self.height


@dataclass(frozen=True)
class Ladder:
    name: str
    rungs: tuple[Rung, ...]
    compile_spheres: tuple[int, ...]
    crossover_spheres: tuple[int, ...]
    crossover_rays: int


IMAGE_SIZES = ((256, 192), (1024, 768), (2048, 1536), (4096, 4096))
"""The image-size ladder: many_spheres' 4:3 frame from about its own size (256 x 192) to 4096 x 4096, the
ladder of issue 15 (a scene may have twice that, ``pixels_max`` in :mod:`harness.scene_limits`, measured apart
there: one 8192 x 4096 rung would take the ladder's 3 repeats about 15 minutes more)."""
IMAGE_SPHERES = 3
"""Spheres of the image-size ladder: few, so that the image size is what grows."""
SPHERE_COUNTS = (1, 8, 64, 256, 1024, 4096, 10_000)
"""The sphere-count ladder at 256 x 192: from one sphere past many_spheres' 120 to 10^4, where the
brute-force O(rays x spheres) search and the unrolled Dr.Jit kernel show their cost."""
LARGE_IMAGE_SPHERES = ((1024, 768), (256, 1024))
"""Both at once: 256 and 1024 spheres at 1024 x 768."""
COMPILE_SPHERES = (1, 64, 1024, 4096, 10_000)
"""Sphere counts of the compile-time table: the kernel unrolls one loop iteration per sphere."""
COMPILE_RAYS = 1 << 10
"""Rays of the compile probe: few, so that the first call is about compiling, not tracing."""
CROSSOVER_SPHERES = tuple(2**k for k in range(14))
"""Doubling sphere counts for the crossover, 1 to 8192; measuring stops at the first count where Mitsuba is
faster (``harness bench`` measured it past about 64 spheres)."""
CROSSOVER_RAYS = 1 << 20
"""Rays a call for the crossover: ``harness bench``'s default, enough that neither side's fixed cost per call
decides."""
COMPILE_INTERSECTOR = "rtg-f32-drjit"
CROSSOVER_CUSTOM = "drjit rtg-f32"
CROSSOVER_MITSUBA = "mitsuba preliminary"


def _full() -> Ladder:
    size = IMAGE_SIZES[0]
    rungs = [Rung("image", w, h, IMAGE_SPHERES) for w, h in IMAGE_SIZES]
    rungs += [Rung("spheres", *size, m) for m in SPHERE_COUNTS]
    (w, h), counts = LARGE_IMAGE_SPHERES
    rungs += [Rung("spheres", w, h, m) for m in counts]
    return Ladder("full", tuple(rungs), COMPILE_SPHERES, CROSSOVER_SPHERES, CROSSOVER_RAYS)


LADDERS = {
    "full": _full(),
    "quick": Ladder("quick", (Rung("image", 64, 48, IMAGE_SPHERES), Rung("spheres", 64, 48, 1),
                              Rung("spheres", 64, 48, 8)), (1, 8), (1, 8, 64), 1 << 14),
}
"""``full``: the ladders of issue 15; ``quick``: a smoke run of every part (a small image, 1 to 8 spheres,
the crossover on 2^14 rays up to 64 spheres)."""


# --- the scenes ---------------------------------------------------------------------------------------------

EYE, LOOK_AT, UP, FOV = (0.0, 9.0, 14.0), (0.0, 0.0, 0.0), (0.0, 1.0, 0.0), 50.0
"""many_spheres' camera."""
LIGHT_POSITION, LIGHT_INTENSITY = (4.0, 12.0, 6.0), 260.0
"""many_spheres' point light, on the camera's side of the spheres."""
ALBEDOS = {"coral": (0.85, 0.45, 0.35), "teal": (0.2, 0.6, 0.6), "ivory": (0.85, 0.82, 0.7),
           "plum": (0.5, 0.25, 0.55)}
"""many_spheres' materials."""
FRAME_FILL = 0.95
"""The grid of spheres covers this share of the image's width and height (none is cut by the frame)."""
RADIUS_CELLS = (0.36, 0.40)
"""Sphere radius as a share of its grid cell (uniform): with the jitter below neighbours keep a gap of at
least 0.12 cells, and at 10^4 spheres in 256 x 192 pixels a radius is still 0.75 pixel, so the pixel centre
nearest a sphere's centre (at most 0.71 pixel away) lies on it."""
JITTER_CELLS = 0.04
"""Each centre moves by up to this share of a cell from the cell's centre, on both axes."""


def layout(width: int, height: int, n_spheres: int, seed: int) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Centres (M, 3), radii (M,) and material names of a jittered grid of ``n_spheres`` spheres on the plane
    through ``LOOK_AT`` that faces the camera (perpendicular to the view direction), spread over the image.
    On that plane the camera's projection is a uniform scaling, so every sphere shows a disc of its own radius
    in the image and no sphere hides another: every sphere is hit by some pixel's ray (checked by
    :func:`hidden_spheres`). Seeded by ``(seed, width, height, n_spheres)``."""
    rng = np.random.default_rng([seed, width, height, n_spheres])
    eye, target = np.array(EYE), np.array(LOOK_AT)
    forward = (target - eye) / np.linalg.norm(target - eye)
    right = np.cross(forward, UP)
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    half_w = np.linalg.norm(target - eye) * math.tan(math.radians(FOV) / 2)  # fov along x, as many_spheres
    half_h = half_w * height / width
    nx = max(1, math.ceil(math.sqrt(n_spheres * width / height)))
    ny = math.ceil(n_spheres / nx)
    cell = min(2 * half_w * FRAME_FILL / nx, 2 * half_h * FRAME_FILL / ny)
    chosen = np.sort(rng.choice(nx * ny, n_spheres, replace=False))
    iy, ix = np.divmod(chosen, nx)
    u = (ix + 0.5 - nx / 2 + rng.uniform(-JITTER_CELLS, JITTER_CELLS, n_spheres)) * cell
    v = (ny / 2 - iy - 0.5 + rng.uniform(-JITTER_CELLS, JITTER_CELLS, n_spheres)) * cell
    centers = target + u[:, None] * right + v[:, None] * up
    radii = rng.uniform(*RADIUS_CELLS, n_spheres) * cell
    materials = [list(ALBEDOS)[k] for k in rng.integers(len(ALBEDOS), size=n_spheres)]
    return centers, radii, materials


def _number(x: float) -> str:
    return f"{x:.7g}"


def scene_toml(width: int, height: int, n_spheres: int, seed: int) -> str:
    """The scene file of one rung (see :func:`layout`)."""
    centers, radii, materials = layout(width, height, n_spheres, seed)
    description = (f"{n_spheres} diffuse spheres facing the camera at {width} x {height} pixels under a point "
                   f"light: generated by harness bench --scale (seed {seed}).")
    lines = [f'description = "{description}"', "",
             "[camera]", f"eye = {list(EYE)}", f"look_at = {list(LOOK_AT)}", f"up = {list(UP)}", f"fov = {FOV}",
             f"width = {width}", f"height = {height}", ""]
    for center, radius, material in zip(centers, radii, materials):
        lines += ["[[sphere]]", f"center = [{', '.join(map(_number, center))}]", f"radius = {_number(radius)}",
                  f'material = "{material}"', ""]
    for name, albedo in ALBEDOS.items():
        lines += [f"[material.{name}]", 'type = "diffuse"', f"albedo = {list(albedo)}", ""]
    lines += ["[[light]]", 'type = "point"', f"position = {list(LIGHT_POSITION)}", f"intensity = {LIGHT_INTENSITY}"]
    return "\n".join(lines) + "\n"


def hidden_spheres(scene) -> list[int]:
    """Indices of the spheres that no pixel-centre ray hits first: for each sphere the ray of the pixel whose
    centre lies nearest the projection of the sphere's centre, against every sphere (``rtg-f64``); empty when
    every sphere is seen."""
    from harness.custom.intersect import INTERSECTORS
    from harness.rays import PRIMARY_T_MIN, camera_frame, image_plane_half_extent

    cam = scene.camera
    centers = np.array([s.center for s in scene.spheres], dtype=np.float64)
    radii = np.array([s.radius for s in scene.spheres], dtype=np.float64)
    forward, right, up = camera_frame(cam)
    half_w, half_h = image_plane_half_extent(cam)
    rel = centers - np.asarray(cam.eye)
    depth = rel @ forward
    u, v = cam.near_clip * (rel @ right) / depth, cam.near_clip * (rel @ up) / depth
    cols = np.clip(np.floor((u / half_w + 1) / 2 * cam.width), 0, cam.width - 1)
    rows = np.clip(np.floor((1 - v / half_h) / 2 * cam.height), 0, cam.height - 1)
    # the pixel centre's ray, as harness.rays.rays_through computes it
    pu = (2 * (cols + 0.5) / cam.width - 1) * half_w
    pv = (1 - 2 * (rows + 0.5) / cam.height) * half_h
    directions = cam.near_clip * forward + pu[:, None] * right + pv[:, None] * up
    origins = np.broadcast_to(np.asarray(cam.eye), directions.shape)
    _, index = INTERSECTORS["rtg-f64"](origins.astype(np.float32), directions.astype(np.float32),
                                       centers.astype(np.float32), radii.astype(np.float32), PRIMARY_T_MIN, np.inf)
    return [int(k) for k in np.flatnonzero(index != np.arange(len(centers)))]


def refusing_limit(error: SceneError) -> str:
    """The name of the limit (:data:`LIMITS`) that a validator's message names, else ``"(no limit named)"``."""
    named = [name for name in LIMITS if f"({name})" in str(error)]
    return named[0] if named else "(no limit named)"


def write_rung(scenes_dir: Path, rung: Rung, seed: int) -> dict | None:
    """Write the rung's scene into ``scenes_dir`` and validate it: None when accepted; when the validator
    refuses it, ``{"limit", "message"}`` and the scene folder is removed."""
    from harness.scene_file import load_scene
    from harness.scene_folder import SCENE_FILE

    folder = scenes_dir / rung.name
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / SCENE_FILE
    path.write_text(scene_toml(rung.width, rung.height, rung.spheres, seed))
    try:
        scene = load_scene(path)
    except SceneError as e:
        path.unlink()
        folder.rmdir()
        return {"limit": refusing_limit(e), "message": f"{e.key}: {e.reason}"}
    hidden = hidden_spheres(scene)
    if hidden:  # the layout's promise broken: a bug, not a refusal
        raise RuntimeError(f"{path}: generated sphere[{hidden[0]}] is hit by no pixel ({len(hidden)} hidden)")
    return None


# --- child processes ----------------------------------------------------------------------------------------

def _child_env(**changes: str | None) -> dict[str, str]:
    """This environment for a child: this harness first on its path, GitHub's variables cleared (a child must
    not write to the job's summary), ``changes`` applied (None removes)."""
    env = dict(os.environ)
    root = str(Path(__file__).resolve().parents[2])  # the folder that holds this harness package
    env["PYTHONPATH"] = os.pathsep.join([root, *filter(None, [env.get("PYTHONPATH")])])
    for name in ("GITHUB_ACTIONS", "GITHUB_STEP_SUMMARY"):
        env.pop(name, None)
    for name, value in changes.items():
        if value is None:
            env.pop(name, None)
        else:
            env[name] = value
    return env


TREE_SAMPLE_S = 0.1
"""Seconds between two samples of a measured command's process tree."""


def tree_pss_mib(root: int) -> float:
    """The summed proportional set size (``Pss`` of ``/proc/PID/smaps_rollup``) of process ``root`` and its
    descendants, in MiB: forked workers share their parent's pages, and PSS counts a shared page once, split
    among its sharers (0 where ``/proc`` cannot tell)."""
    children: dict[int, list[int]] = {}
    try:
        entries = [e.name for e in os.scandir("/proc") if e.name.isdigit()]
    except OSError:
        return 0.0
    for pid in entries:
        try:
            with open(f"/proc/{pid}/stat") as f:
                ppid = int(f.read().rsplit(")", 1)[1].split()[1])  # the name, in parentheses, may hold spaces
        except (OSError, ValueError, IndexError):
            continue
        children.setdefault(ppid, []).append(int(pid))
    total_kib, todo = 0, [root]
    while todo:
        pid = todo.pop()
        todo += children.get(pid, [])
        try:
            with open(f"/proc/{pid}/smaps_rollup") as f:
                total_kib += next((int(line.split()[1]) for line in f if line.startswith("Pss:")), 0)
        except (OSError, ValueError):
            continue
    return total_kib / 1024


def _sample_tree(root: int, done: threading.Event, peak: list[float]) -> None:
    while True:
        peak[0] = max(peak[0], tree_pss_mib(root))
        if done.wait(TREE_SAMPLE_S):
            return


def timed_child(argv: list[str], cwd: Path, env: dict[str, str], log_path: Path) -> dict:
    """Run ``argv`` (stdout and stderr into ``log_path``) and measure it: wall seconds, peak memory in MiB (the
    peak of :func:`tree_pss_mib` sampled every :data:`TREE_SAMPLE_S`; not ``ru_maxrss``, which counts one
    process of a tree, and which Linux starts at the parent's own peak: it keeps the high-water mark of the
    address space a child execs from, measured 511 MiB for ``python -c pass`` run from a process holding
    500 MiB), exit code, the 1-minute load average just before it, its last lines and the last
    line it printed (its last error line, if any)."""
    load = os.getloadavg()
    with open(log_path, "wb") as log:
        start = time.perf_counter()
        child = subprocess.Popen(argv, cwd=cwd, env=env, stdout=log, stderr=subprocess.STDOUT,
                                 stdin=subprocess.DEVNULL)
        done, tree_peak = threading.Event(), [0.0]
        sampler = threading.Thread(target=_sample_tree, args=(child.pid, done, tree_peak), daemon=True)
        sampler.start()
        try:
            _, status, _ = os.wait4(child.pid, 0)
        except BaseException:
            child.kill()
            child.wait()
            raise
        finally:
            done.set()
            sampler.join()
        seconds = time.perf_counter() - start
    child.returncode = code = os.waitstatus_to_exitcode(status)  # reaped by wait4: tell Popen
    lines = [line for line in log_path.read_text(errors="replace").splitlines() if line.strip()]
    errors = [line for line in lines if line.startswith(("error:", "internal error:"))]
    return {"seconds": seconds, "peak_mib": tree_peak[0], "exit_code": code, "load_avg": list(load),
            "last_line": (errors or lines or [""])[-1], "tail": lines[-5:]}


def _custom_seconds(run_dir: Path) -> float | None:
    """The ``custom`` stage's seconds of the run in ``run_dir`` (its ``results.json``): the custom render."""
    import json

    try:
        return float(json.loads((run_dir / "results.json").read_text())["timings"]["custom"])
    except (OSError, ValueError, KeyError, TypeError):
        return None


def _harness(*args: str) -> list[str]:
    return [sys.executable, "-m", "harness", *args]


EXPECTED_EXIT = {"reference": (0,), "run": (0, 1)}
"""Exit codes of a measured command: a reference must be written; a run may pass or fail its gate (1), both
are a finished run."""


def _summary(samples: list[dict]) -> dict:
    ok = [s["seconds"] for s in samples if s["ok"]]
    return {"min_s": min(ok) if ok else None, "median_s": statistics.median(ok) if ok else None,
            "peak_mib": max(s["peak_mib"] for s in samples) if samples else None}


# --- compile time -------------------------------------------------------------------------------------------

def compile_probe(n_spheres: int, seed: int) -> dict:
    """In this (fresh) process: seconds of the first and second call of :data:`COMPILE_INTERSECTOR`'s kernel on
    :data:`COMPILE_RAYS` rays of ``harness bench``'s workload with ``n_spheres`` spheres, after a kernel that
    only loads the rays (which starts Dr.Jit and LLVM); with the JIT kernel's codegen and LLVM compile seconds
    and whether Dr.Jit found it in its disk cache, from its kernel history."""
    from harness.bench.probes import kernel_history
    from harness.custom.drjit_backend import DRJIT_INTERSECTORS, kernel_of

    w = workload(COMPILE_RAYS, n_spheres, seed)
    kernel = kernel_of(DRJIT_INTERSECTORS[COMPILE_INTERSECTOR])
    xp = kernel.backend()
    dr = xp.dr
    o, d = xp.rays(w.origins, w.directions)
    dr.eval(o, d)
    dr.sync_thread()

    def call() -> float:
        start = time.perf_counter()
        t, index = kernel.trace(xp, o, d, xp.spheres(w.centers, w.radii), COMPILE_RAYS, 0.0, math.inf)
        dr.eval(t, index)
        dr.sync_thread()
        return time.perf_counter() - start

    with kernel_history(dr):
        first = call()
        jit = [k for k in dr.kernel_history() if k.get("type") == dr.KernelType.JIT]
        second = call()
    return {"spheres": n_spheres, "first_call_s": first, "second_call_s": second,
            "codegen_s": sum(k.get("codegen_time", 0.0) for k in jit) / 1e3,
            "llvm_compile_s": sum(k.get("backend_time", 0.0) for k in jit) / 1e3,
            "disk_cache_hit": any(k.get("cache_disk") for k in jit)}


_PROBE = ("import json, sys; from harness.bench.scale import compile_probe; "
          "print(json.dumps(compile_probe(int(sys.argv[1]), int(sys.argv[2]))))")


def measure_compile(counts, repeats: int, seed: int, work: Path, log: Callable[[str], None]) -> list[dict]:
    """:func:`compile_probe` in a fresh child with an empty kernel cache, ``repeats`` times per count; counts
    above the validator's ``spheres_max`` (whose reason is this compile time) are refused, not measured, and
    nothing is measured without Dr.Jit's LLVM backend (``skipped`` says why)."""
    import json

    from harness.custom.drjit_backend import unavailable_reason

    reason = unavailable_reason("llvm")
    rows = []
    for m in counts:
        if reason is not None:
            rows.append({"spheres": m, "refused": None, "skipped": reason})
            continue
        if m > LIMITS["spheres_max"].value:
            rows.append({"spheres": m, "refused": {"limit": "spheres_max", "message": f"{m} spheres exceed "
                                                   f"{LIMITS['spheres_max'].shown}"}, "skipped": None})
            continue
        log(f"measuring compile time at {m} spheres")
        samples = []
        for k in range(repeats):
            home = Path(tempfile.mkdtemp(prefix=f"home-{m}-{k}-", dir=work))
            load = os.getloadavg()
            done = subprocess.run([sys.executable, "-c", _PROBE, str(m), str(seed)], cwd=work,
                                  env=_child_env(HOME=str(home)), capture_output=True, text=True, check=False)
            if done.returncode != 0:  # killed (memory) or crashed: recorded, the other counts still measured
                tail = (done.stderr.strip().splitlines() or ["(nothing printed)"])[-1]
                rows.append({"spheres": m, "refused": None, "skipped": f"the probe's exit {done.returncode}: {tail}"})
                break
            samples.append({**json.loads(done.stdout.strip().splitlines()[-1]), "load_avg": list(load)})
        if len(samples) < repeats:
            continue
        row = {"spheres": m, "refused": None, "skipped": None, "samples": samples}
        for key in ("first_call_s", "second_call_s", "llvm_compile_s"):
            values = [s[key] for s in samples]
            row[key] = {"min": min(values), "median": statistics.median(values)}
        row["load_avg_median"] = statistics.median(s["load_avg"][0] for s in samples)
        row["disk_cache_hit"] = any(s["disk_cache_hit"] for s in samples)
        rows.append(row)
    return rows


# --- the crossover ------------------------------------------------------------------------------------------

def measure_crossover(counts, n_rays: int, repeats: int, seed: int, log: Callable[[str], None]) -> dict:
    """Rays/s of the custom Dr.Jit kernel and of Mitsuba's ``ray_intersect_preliminary`` at doubling sphere
    counts, in interleaved rounds, until Mitsuba is faster; the bracketing counts and the crossing count
    interpolated log-log in (spheres, rays/s ratio). Counts above ``spheres_max`` are not measured."""
    from harness.bench.probes import DrJitProbe, MitsubaProbe
    from harness.bench.timing import interleaved
    from harness.custom.drjit_backend import unavailable_reason

    reason = unavailable_reason("llvm")
    out = {"rays": n_rays, "custom": CROSSOVER_CUSTOM, "mitsuba": CROSSOVER_MITSUBA, "rows": [],
           "skipped": reason, "bracket": None, "crossing_spheres": None, "refused_from": None}
    if reason is not None:
        return out
    for m in counts:
        if m > LIMITS["spheres_max"].value:
            out["refused_from"] = {"spheres": m, "limit": "spheres_max"}
            break
        log(f"measuring the crossover at {m} spheres")
        w = workload(n_rays, m, seed)
        load = os.getloadavg()
        with MitsubaProbe(w) as mits:
            jit = DrJitProbe(w)
            times = interleaved({CROSSOVER_CUSTOM: lambda jit=jit: jit.intersect("rtg-f32"),
                                 CROSSOVER_MITSUBA: lambda mits=mits: mits.call("ray_intersect_preliminary")},
                                repeats)
        rates = {name: {"min_s": min(t), "median_s": statistics.median(t),
                        "rays_per_s": n_rays / statistics.median(t)} for name, t in times.items()}
        ratio = rates[CROSSOVER_CUSTOM]["rays_per_s"] / rates[CROSSOVER_MITSUBA]["rays_per_s"]
        out["rows"].append({"spheres": m, "load_avg": list(load), "entries": rates, "custom_over_mitsuba": ratio})
        if ratio < 1:
            break
    rows = out["rows"]
    if len(rows) >= 2 and rows[-1]["custom_over_mitsuba"] < 1 <= rows[-2]["custom_over_mitsuba"]:
        (m0, r0), (m1, r1) = ((r["spheres"], r["custom_over_mitsuba"]) for r in rows[-2:])
        out["bracket"] = [m0, m1]
        share = math.log(r0) / (math.log(r0) - math.log(r1))  # where log(ratio), linear in log(m), is 0
        out["crossing_spheres"] = math.exp(math.log(m0) + share * (math.log(m1) - math.log(m0)))
    elif rows and rows[-1]["custom_over_mitsuba"] < 1:
        out["bracket"] = [None, rows[-1]["spheres"]]  # Mitsuba faster already at the first count
    return out


# --- the run ------------------------------------------------------------------------------------------------

def run_scale(ladder: Ladder, repeats: int = DEFAULT_REPEATS, seed: int = 0, *,
              log: Callable[[str], None] = lambda s: None, crossover: bool = True) -> dict:
    """Measure the ladder; return the JSON-ready record (no printing; children's files in a temporary
    folder, removed after)."""
    from harness.bench.measure import machine

    started = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="harness-bench-scale-") as tmp:
        work = Path(tmp)
        scenes_dir = work / "scenes"
        rungs = []
        for rung in ladder.rungs:
            refused = write_rung(scenes_dir, rung, seed)
            rungs.append({"name": rung.name, "ladder": rung.ladder, "width": rung.width, "height": rung.height,
                          "pixels": rung.pixels, "spheres": rung.spheres, "refused": refused,
                          "reference": [], "run": []})
            if refused:
                log(f"{rung.name}: refused by limit {refused['limit']}")
        accepted = [r for r in rungs if not r["refused"]]
        commands = {"reference": lambda r: _harness("reference", r["name"], "--scenes", str(scenes_dir)),
                    "run": lambda r: _harness("run", r["name"], "--scenes", str(scenes_dir), "--no-stiff",
                                              "--reports", str(work / "reports"))}
        envs = {"reference": _child_env(CI=None), "run": _child_env()}
        for k in range(repeats):
            for r in accepted:
                for command in ("reference", "run"):
                    log(f"measuring round {k + 1}/{repeats}: {command} {r['name']}")
                    sample = timed_child(commands[command](r), work, envs[command], work / "child.log")
                    sample["ok"] = sample["exit_code"] in EXPECTED_EXIT[command]
                    if command == "run" and sample["ok"]:
                        sample["custom_s"] = _custom_seconds(work / "reports" / "latest")
                    r[command].append(sample)
        for r in accepted:
            ref, run = _summary(r["reference"]), _summary(r["run"])
            ratio = (run["median_s"] / ref["median_s"]) if ref["median_s"] and run["median_s"] else None
            custom = [x["custom_s"] for x in r["run"] if x.get("custom_s") is not None]
            run["custom_median_s"] = statistics.median(custom) if custom else None
            # The harness's own cost: the run without the subject's render (the brute-force custom side, which
            # grows as pixels x spheres however the harness is written).
            own = (run["median_s"] - run["custom_median_s"]) if ratio and custom else None
            run["own_ratio_median"] = own / ref["median_s"] if own is not None else None
            loads = [s["load_avg"][0] for s in r["reference"] + r["run"]]
            r["summary"] = {"reference": ref, "run": run, "ratio_median": ratio,
                            "load_avg_median": statistics.median(loads), "load_avg_range": [min(loads), max(loads)]}
        compile_rows = measure_compile(ladder.compile_spheres, repeats, seed, work, log)
    cross = measure_crossover(ladder.crossover_spheres, ladder.crossover_rays, repeats, seed, log) if crossover \
        else None
    return {"config": {"ladder": ladder.name, "repeats": repeats, "seed": seed, "python": sys.executable,
                       "compile_rays": COMPILE_RAYS, "compile_intersector": COMPILE_INTERSECTOR},
            "machine": machine(), "seconds": time.perf_counter() - started, "rungs": rungs,
            "compile": compile_rows, "crossover": cross}
