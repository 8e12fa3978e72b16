"""Fan-out over a Dask cluster: ``harness run``, ``harness reference`` and ``harness stiff`` with
``--dask ADDRESS`` (a scheduler address such as ``tcp://10.0.0.5:8786``).

Dask's ``distributed`` is the engine (an existing scheduler, its workers and its failure handling, rather than
sockets written here); it is imported only by :func:`connect`, and this module only when ``--dask`` is given,
so that the CLI starts as fast without it.

The units of work, each one task:

- ``run``: one scene, :func:`harness.run.run_scene` on a worker;
- ``stiff`` (and the stiff stage of ``run``): one stiff family for every entrant, so that the oracle solves
  each case once, as in :func:`harness.stiff.measure.measure`; the client joins the families
  (:func:`harness.stiff.stability.join`) and judges them (:func:`harness.stiff.measure.outcome_of`);
- ``reference``: one tile of a scene's image rows (:func:`harness.reference.render.reference_tiles`),
  :class:`harness.reference.render.ReferenceRenderer` on a worker.

Workers compute and return data; the client writes every file, so neither the scene folder nor the reports
folder need be shared with the workers. A scene's task gets the scene and its stored reference's bytes (the
reference is first loaded and checked on the client: one that cannot be loaded is judged on the client,
where its message names the client's file), stages the reference in a temporary folder of the worker, runs
``run_scene`` there, and returns the :class:`~harness.results.SceneResult` and the custom render's EXR bytes;
a path of the staging folder in the result is given back as the client's, and the scene's own expectation
is recorded on the client, as a local run records it. A reference's task returns the tile's
:class:`~harness.records.Render` and its provenance, which the client checks and writes with
:func:`harness.references.take_reference`, as a local run does: the same EXR bits.

So the results are a local run's (the same records up to timings, the same verdict, exit code and files), and
an error is the one a local run meets first: the tasks' answers are taken in the run's order. What a worker
needs: this harness, at the client's version (checked when connecting), its dependencies, and any plugin
(``--intersector MODULE:FUNCTION``) importable as on the client (its module on the worker's ``sys.path`` or
in its working directory); a plugin a worker cannot import is one line naming the worker.

A cluster that cannot do the work is a :class:`~harness.errors.ClusterError` (exit code 2, one line): a
scheduler that cannot be reached, no worker, a worker that cannot import this harness or runs another
version of it, a task whose every worker died, a cluster left with no worker.
"""

from __future__ import annotations

import dataclasses
import logging
import os
import shutil
import tempfile
import threading
import time
from concurrent.futures import CancelledError
from contextlib import contextmanager
from pathlib import Path

from harness import __version__
from harness.blocks import TILE_PIXELS
from harness.entrants import Intersector, resolve
from harness.errors import ClusterError, HarnessError, InputError, ReferenceStoreError
from harness.outputs import temp_prefix
from harness.reference.render import reference_tiles
from harness.results import SceneResult
from harness.sandbox import DEFAULT_LIMITS, Limits
from harness.scene import Scene
from harness.stiff.measure import DEFAULT_RAYS, DEFAULT_SEED, measure, outcome_of
from harness.stiff.stability import join

CONNECT_TIMEOUT_S = 10.0
"""How long the client tries to reach the scheduler: one on the same network answers in milliseconds, and a
wrong address should fail while the user still watches (Dask's own default is 30 s)."""
FIRST_WORKER_TIMEOUT_S = 30.0
"""How long the client waits for a first worker to join a scheduler that has none: workers started with the
scheduler join within seconds."""
NO_WORKER_GRACE_S = 60.0
"""How long a run waits when its cluster has no worker left: a nanny restarts a killed worker within seconds,
and an autoscaling cluster adds one within a minute; past that the run ends rather than wait for ever."""
POLL_S = 0.05
"""How often the client looks at a task it waits for (and, every :data:`WORKERS_CHECK_S`, at the workers)."""
WORKERS_CHECK_S = 1.0

CUSTOM_NAME = "custom.exr"
REFERENCE_NAME = "reference.exr"
"""The files :func:`harness.run.run_scene` writes into a scene's folder of the run."""


@contextmanager
def connect(address: str, limits: Limits = DEFAULT_LIMITS):
    """A :class:`Fanout` to the Dask scheduler at ``address``, checked (a worker that runs this harness at
    this version), closed on leaving. ``limits``: the sandbox's, for plugins the workers start."""
    from distributed import Client
    from distributed.comm.addressing import parse_address, parse_host_port
    from distributed.comm.registry import get_backend

    try:  # before Client(): one given a malformed address is left half-made, and its cleanup hangs at exit
        scheme, location = parse_address(address)
        get_backend(scheme)
        parse_host_port(location)
    except ValueError as e:
        raise ClusterError(f"--dask {address}: not a scheduler address such as tcp://HOST:8786 ({e})") from None
    # The client's own log (reconnection attempts, their tracebacks) would bury the one line that a
    # ClusterError gives; the scheduler's and the workers' logs keep everything.
    logs = [logging.getLogger(name) for name in ("distributed", "distributed.client")]  # its config sets both
    levels = [log.level for log in logs]
    for log in logs:
        log.setLevel(logging.CRITICAL)
    try:
        try:
            client = Client(address, timeout=CONNECT_TIMEOUT_S, set_as_default=False)
        except (OSError, TimeoutError, ValueError, TypeError) as e:
            raise ClusterError(f"--dask {address}: cannot reach the scheduler ({_one_line(e)})") from None
        try:
            fanout = Fanout(client, address, limits)
            fanout.check_workers()
            yield fanout
        finally:
            client.close()
    finally:
        for log, level in zip(logs, levels):
            log.setLevel(level)


class Fanout:
    """The tasks of one command on one cluster; see the module docstring."""

    def __init__(self, client, address: str, limits: Limits):
        self.client, self.address, self.limits = client, address, limits

    # --- the cluster ----------------------------------------------------------------------------------

    def check_workers(self) -> None:
        """At least one worker, and every worker runs this harness at this version."""
        try:
            self.client.wait_for_workers(1, timeout=FIRST_WORKER_TIMEOUT_S)
        except (TimeoutError, OSError) as e:
            raise ClusterError(f"--dask {self.address}: no worker joined the scheduler within "
                               f"{FIRST_WORKER_TIMEOUT_S:g} s ({_one_line(e)})") from None
        try:
            versions = self.client.run(worker_version)
        except Exception as e:  # noqa: BLE001  (whatever a worker raised, deserialising the harness's task)
            raise ClusterError(f"--dask {self.address}: a worker cannot run this harness ({type(e).__name__}: "
                               f"{_one_line(e)}); install the same harness on every worker") from None
        for worker, version in sorted(versions.items()):
            if version != __version__:
                raise ClusterError(f"--dask {self.address}: worker {worker} runs harness {version}, this client "
                                   f"{__version__}; install the same harness on every worker")

    def _submit(self, task, label: str, *args):
        return self.client.submit(task, *args, pure=False, key=f"harness-{label}-{os.urandom(6).hex()}")

    def _answer(self, future, label: str):
        """The task's answer (``("ok", ...)`` or ``("error", message)``), waiting for it; a
        :class:`ClusterError` where the cluster cannot give it."""
        from distributed import KilledWorker

        lonely_since, checked = None, time.monotonic()
        while not future.done():
            time.sleep(POLL_S)
            now = time.monotonic()
            if now - checked < WORKERS_CHECK_S:
                continue
            checked = now
            try:
                workers = len(self.client.nthreads())
            except (OSError, TimeoutError) as e:
                raise ClusterError(f"--dask {self.address}: lost the scheduler while running {label} "
                                   f"({_one_line(e)})") from None
            lonely_since = None if workers else (lonely_since or now)
            if lonely_since is not None and now - lonely_since > NO_WORKER_GRACE_S:
                raise ClusterError(f"--dask {self.address}: no worker left for {NO_WORKER_GRACE_S:g} s while "
                                   f"running {label}")
        try:
            return future.result()
        except KilledWorker as e:
            raise ClusterError(f"--dask {self.address}: every worker that ran {label} died "
                               f"({e.allowed_failures + 1} tries); the workers' logs say why") from None
        except CancelledError as e:  # the scheduler forgot the task: it restarted, or went away
            raise ClusterError(f"--dask {self.address}: the scheduler dropped {label} ({_one_line(e)})") from None
        except (OSError, TimeoutError) as e:
            raise ClusterError(f"--dask {self.address}: lost {label} ({_one_line(e)})") from None

    def _in_order(self, futures: list, labels: list[str]):
        """Each task's result, in the order given (the order a local run meets them: its first error is the
        one raised); every task is cancelled when the caller stops."""
        try:
            for future, label in zip(futures, labels):
                answer = self._answer(future, label)
                if answer[0] == "error":
                    raise InputError(answer[1])
                yield answer[1:]
        finally:
            for future in futures:
                future.cancel()

    # --- harness run ----------------------------------------------------------------------------------

    def run_scenes(self, scenes: list[Scene], intersector: Intersector, run_dir: Path, expectations: list,
                   on_progress=None):
        """:func:`harness.run.run_scene` of each scene (with the project's expectation for it, or None) into
        ``run_dir / scene.name``, on the cluster: the results yielded one at a time in the scenes' order, so
        that the caller holds one scene's maps at a time (:mod:`harness.suite`)."""
        from harness.run import run_scene, scene_expectation
        from harness.store import open_reference, reference_path

        entrant = (intersector.name, intersector.precision, self.limits)
        results: list[SceneResult | None] = [None] * len(scenes)
        futures, remote = [], []
        for k, (scene, expectation) in enumerate(zip(scenes, expectations)):
            try:
                open_reference(scene)  # a reference that cannot be judged: its error record, on the client
            except ReferenceStoreError:
                results[k] = run_scene(scene, intersector, run_dir / scene.name, expectation=expectation)
                continue
            futures.append(self._submit(scene_task, f"scene-{scene.name}", scene, entrant, expectation,
                                        reference_path(scene).read_bytes()))
            remote.append(k)
        answers = self._in_order(futures, [f"scene {scenes[k].name}" for k in remote])
        for k, scene in enumerate(scenes):
            result, results[k] = results[k], None  # handed on, not kept: the caller drops its maps
            if result is None:  # judged on the cluster: the next answer, in the scenes' order
                result, custom = next(answers)
                if expectations[k] is None:  # the scene's own [expect], its file named as seen from here
                    result = dataclasses.replace(result, expectation=scene_expectation(scene, intersector))
                if custom is not None:
                    out_dir = run_dir / scene.name
                    out_dir.mkdir(parents=True, exist_ok=True)
                    write_bytes(out_dir / CUSTOM_NAME, custom)
                    shutil.copyfile(reference_path(scene), out_dir / REFERENCE_NAME)
            if on_progress:
                on_progress(k + 1, len(scenes), scene.name)
            yield result

    # --- the stiff stage ------------------------------------------------------------------------------

    def stiff_stage(self, entrants: list[Intersector], families: list[str] | None = None, seed: int | None = None,
                    rays: int | None = None, on_progress=None, expect=None):
        """:func:`harness.stiff.measure.stiff_stage`, a family per task."""
        from harness.stiff.families import FAMILIES

        families = list(FAMILIES) if families is None else list(families)
        seed = DEFAULT_SEED if seed is None else seed
        rays = DEFAULT_RAYS if rays is None else rays
        if not families:
            return outcome_of(measure(entrants, [], seed=seed, n_rays=rays), entrants, expect)
        # A family named twice is measured twice into the same cells, as measure() does: then one task.
        units = [[f] for f in families] if len(set(families)) == len(families) else [families]
        specs = [(e.name, e.precision, self.limits) for e in entrants]
        futures = [self._submit(stiff_task, "stiff-" + "-".join(unit), specs, unit, seed, rays) for unit in units]
        parts = []
        for done, (part,) in enumerate(self._in_order(futures, [f"stiff family {', '.join(u)}" for u in units])):
            parts.append(part)
            if on_progress:
                on_progress(done + 1, len(units), units[done][-1])
        return outcome_of(join(parts, families), entrants, expect)

    # --- harness reference ----------------------------------------------------------------------------

    def render_references(self, scenes: list[Scene], variant: str, tile_pixels: int = TILE_PIXELS) -> "Renders":
        """Every scene's reference rendered on the cluster a tile at a time, one task per tile of
        :func:`harness.reference.render.reference_tiles`, started now; :class:`Renders` gives them in order."""
        tiles = [reference_tiles(s, tile_pixels) for s in scenes]
        futures = [[self._submit(reference_task, f"reference-{s.name}-{rows.start}", s, variant, rows)
                    for rows in scene_tiles] for s, scene_tiles in zip(scenes, tiles)]
        return Renders(self, futures, tiles, [f"the reference of {s.name}" for s in scenes])


class Renders:
    """The references being rendered, taken one scene at a time in order: ``renders(k)`` is the k-th scene's
    tiles, ``(rows, render, provenance)`` top to bottom, each fetched as it is asked for (what the client holds
    is a tile); a render never taken (``reference --check`` skips an invalid reference) is dropped when the
    client closes (:func:`connect`)."""

    def __init__(self, fanout: Fanout, futures: list[list], tiles: list[list[slice]], labels: list[str]):
        self.fanout, self.futures, self.tiles, self.labels = fanout, futures, tiles, labels

    def __call__(self, k: int):
        for rows, future in zip(self.tiles[k], self.futures[k]):
            answer = self.fanout._answer(future, f"{self.labels[k]} (rows {rows.start}-{rows.stop - 1})")
            if answer[0] == "error":
                raise InputError(answer[1])
            yield (rows, *answer[1])
            future.release()  # its result is written: the worker may drop it


def write_bytes(path: Path, data: bytes) -> None:
    """``data`` to ``path`` via a temporary file and a rename, mode 0644, as :func:`harness.store.write_render`
    writes an EXR."""
    fd, tmp = tempfile.mkstemp(prefix=temp_prefix(path.name), suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _one_line(e: BaseException) -> str:
    return " ".join(str(e).split()) or type(e).__name__


# --- what the workers run (module functions: Dask sends them by name) ---------------------------------------

_ENTRANTS: dict[tuple, Intersector] = {}
"""A worker's entrants by (name, precision, limits): a plugin's sandbox starts once per worker, not per task."""
_ENTRANTS_LOCK = threading.Lock()


def worker_version() -> str:
    return __version__


def _entrant(name: str, precision: str | None, limits: Limits) -> Intersector:
    with _ENTRANTS_LOCK:
        key = (name, precision, limits)
        if key not in _ENTRANTS:
            _ENTRANTS[key] = resolve(name, precision, limits)
        return _ENTRANTS[key]


def _where() -> str:
    from distributed import get_worker

    try:
        return f" (on Dask worker {get_worker().address})"
    except ValueError:  # not in a worker: a test calling the task itself
        return ""


def scene_task(scene: Scene, entrant: tuple, expectation, reference: bytes):
    """On a worker: :func:`harness.run.run_scene` of ``scene`` with the stored reference ``reference``
    (its bytes), staged in a temporary folder; ``("ok", result, custom EXR bytes or None)`` or
    ``("error", message)``."""
    from harness.run import run_scene
    from harness.store import reference_path

    root = Path(tempfile.mkdtemp(prefix="harness-fanout-"))
    staged_dir, client_dir = str(root / "scenes"), str(scene.path.parent.parent)

    def as_client(text: str) -> str:
        return text.replace(staged_dir, client_dir)

    try:
        folder = root / "scenes" / scene.path.parent.name
        folder.mkdir(parents=True)
        staged = dataclasses.replace(scene, path=folder / scene.path.name)
        reference_path(staged).write_bytes(reference)  # reference.exr, or NAME.reference.exr beside NAME.xml
        out_dir = root / "out"
        result = run_scene(staged, _entrant(*entrant), out_dir, expectation=expectation)
        result = dataclasses.replace(result, error=as_client(result.error), fix=as_client(result.fix))
        custom = out_dir / CUSTOM_NAME
        return "ok", result, custom.read_bytes() if custom.is_file() else None
    except HarnessError as e:  # its class may not survive pickling; its message does, and its exit code is 2
        return "error", as_client(str(e)) + _where()
    finally:
        shutil.rmtree(root, ignore_errors=True)


def stiff_task(specs: list[tuple], families: list[str], seed: int, n_rays: int):
    """On a worker: :func:`harness.stiff.measure.measure` of the entrants ``specs`` names on ``families``;
    ``("ok", StabilityResult)`` or ``("error", message)``."""
    try:
        return "ok", measure([_entrant(*spec) for spec in specs], families, seed=seed, n_rays=n_rays)
    except HarnessError as e:
        return "error", str(e) + _where()


def reference_task(scene: Scene, variant: str, rows: slice):
    """On a worker: ``("ok", (render, provenance))`` of the reference at image rows ``rows``
    (:class:`harness.reference.render.ReferenceRenderer`), or ``("error", message)``."""
    from harness.reference.render import ReferenceRenderer

    try:
        return "ok", ReferenceRenderer(scene, variant).render(rows)
    except HarnessError as e:
        return "error", str(e) + _where()
