"""The host's side of the sandbox: a user's intersector runs in its own process, with limits.

A plugin is the subject of the gate, so it must not be able to end the run as a pass or change what it is
judged on. :class:`IsolatedPlugin` runs it in a worker process (:mod:`harness.sandbox_worker`), sends it
read-only copies of the rays on every call, and turns every way the worker can end other than answering into
a :class:`harness.errors.PluginEnded` that names it: an exit (``sys.exit``, ``os._exit``, at import or in a
call), a signal (a crash in native code, the kernel's OOM killer), a call that outlives its time limit. Within
its memory limit (an address-space limit on the worker) an allocation that fails is the plugin's
``MemoryError``, reported as the exception it raised.

The limits are :class:`Limits`; their defaults and reasons are :data:`DEFAULT_LIMITS`. The pytest fixture's
function (maybe a closure of the test) is served by a forked child, every other plugin by a fresh
interpreter that imports it. Registered entrants stay in the harness's process: they are the harness's own
code.
"""

from __future__ import annotations

import atexit
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from harness import sandbox_worker as wire
from harness.errors import PluginEnded, PluginError


@dataclass(frozen=True)
class Limits:
    """What one plugin may use."""

    call_seconds: float
    """Wall-clock seconds one call (and the import) may take before the worker is killed."""
    memory_mib: int
    """Address space (MiB) the worker may add to what it holds when it starts."""


DEFAULT_LIMITS = Limits(call_seconds=300.0, memory_mib=8192)
"""``call_seconds``: the largest call the harness makes is a 640x480 image's primary rays against its
spheres, about 0.1 s for a vectorised numpy plugin and about 60 s for a pure-Python loop over rays on these
machines, so 300 s passes any working plugin and still ends a hang within five minutes. ``memory_mib``: 8 GiB
is more than 100 times the arrays of that call (48 bytes in, 24 bytes out per ray), and leaves a shared CI
machine its memory when a plugin allocates without bound."""

_LIVE: set = set()
"""Every plugin whose worker may run: ended at exit, since a worker holds the harness's stdout and stderr
open (a caller reading them would wait for it)."""


def _close_all() -> None:
    for plugin in list(_LIVE):
        plugin.close()


atexit.register(_close_all)


def signal_name(number: int) -> str:
    try:
        return signal.Signals(number).name
    except ValueError:
        return f"signal {number}"


class IsolatedPlugin:
    """A plugin function behind a worker process; calling it has the plugin's signature.

    ``spec`` names it in every message. Make one with :func:`spawn` or :func:`fork`. The worker starts
    again on the call after one that killed it, so a caller that tolerates a broken call (the stiff stage
    tolerates a contract error) is not left with a dead plugin."""

    def __init__(self, spec: str, limits: Limits, start):
        self.spec, self.limits, self._start = spec, limits, start
        self._lock = threading.Lock()
        self._worker = None  # (pid, read_fd, write_fd, wait) while running
        self.attributes: dict = {}
        self.seconds = 0.0
        """The plugin's own time in its calls, measured in the worker: what a timing of the plugin means."""
        _LIVE.add(self)
        self._ensure()

    # --- the worker's life -------------------------------------------------------------------------------

    def _ensure(self):
        if self._worker is None:
            self._worker = self._start(self)
        return self._worker

    def _end(self) -> str:
        """Kill the worker if it still runs; how it ended, in words."""
        pid, read_fd, write_fd, wait = self._worker
        self._worker = None
        for fd in (read_fd, write_fd):
            try:
                os.close(fd)
            except OSError:
                pass
        status = wait(timeout=0.5)
        if status is None:  # still running: a hang, or a worker that outlived its pipe
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            status = wait(timeout=None)
            return "was killed"
        if status < 0:
            return f"was killed by {signal_name(-status)}"
        return f"exited with code {status}"

    def close(self) -> None:
        with self._lock:
            if self._worker is not None:
                self._end()
            _LIVE.discard(self)

    def _exchange(self, message, what: str):
        """Send ``message``, return the answer; a worker that ends or outlives its limit is a PluginEnded."""
        _, read_fd, write_fd, _ = self._ensure()
        deadline = time.monotonic() + self.limits.call_seconds
        try:
            if message is not None:
                wire.send(write_fd, message)
            return wire.receive(read_fd, deadline)
        except wire.WireTimeout:
            self._end()
            raise PluginEnded(f"plugin {self.spec!r} did not return from {what} within "
                              f"{self.limits.call_seconds:g} s (the limit: --plugin-timeout)") from None
        except (wire.WireClosed, BrokenPipeError):
            how = self._end()
            raise PluginEnded(f"plugin {self.spec!r}: its process {how} during {what}; a plugin must "
                              "return its answer, never end the process") from None

    def _answer(self, reply, what: str):
        kind = reply[0]
        if kind == "ended":
            self.close_quietly()
            raise PluginEnded(f"plugin {self.spec!r} tried to end the run during {what}: {reply[1]}")
        if kind == "raised":
            extra = (f" (its memory limit is {self.limits.memory_mib} MiB: --plugin-memory)"
                     if reply[1] == "MemoryError" else "")
            raise PluginError(f"plugin {self.spec!r} raised {reply[1]}: {reply[2]}{extra}")
        if kind == "bad":
            raise PluginError(f"plugin {self.spec!r} {reply[1]}")
        if kind == "missing":
            raise PluginError(f"plugin {self.spec!r}: {reply[1]}")
        return reply

    def close_quietly(self) -> None:
        if self._worker is not None:
            self._end()

    # --- calls -------------------------------------------------------------------------------------------

    def __call__(self, origins, directions, centers, radii, tmin, tmax):
        with self._lock:
            reply = self._exchange(("call", (origins, directions, centers, radii, float(tmin), float(tmax))),
                                   "a call")
            _, arrays, seconds = self._answer(reply, "a call")
            self.seconds += seconds
            return arrays


# --- the two ways to start a worker ---------------------------------------------------------------------

def spawn(module_name: str, function_name: str, spec: str, limits: Limits = DEFAULT_LIMITS) -> IsolatedPlugin:
    """The plugin ``module_name:function_name`` imported and served by a fresh interpreter."""

    def start(plugin: IsolatedPlugin):
        to_worker_r, to_worker_w = os.pipe()
        from_worker_r, from_worker_w = os.pipe()
        process = subprocess.Popen(
            [sys.executable, "-m", "harness.sandbox_worker", str(to_worker_r), str(from_worker_w),
             str(limits.memory_mib)],
            pass_fds=(to_worker_r, from_worker_w), stdin=subprocess.DEVNULL, env={**os.environ, **_worker_path()})
        os.close(to_worker_r)
        os.close(from_worker_w)

        def wait(timeout):
            try:
                return process.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                return None

        plugin._worker = (process.pid, from_worker_r, to_worker_w, wait)
        reply = plugin._answer(plugin._exchange(("load", module_name, function_name, os.getcwd()),
                                                "its import"), "its import")
        plugin.attributes = reply[1]
        return plugin._worker

    return IsolatedPlugin(spec, limits, start)


def _worker_path() -> dict:
    """PYTHONPATH for the worker: the folder this harness is imported from first, so that a checkout
    run with ``PYTHONPATH`` serves plugins with its own worker."""
    root = str(Path(__file__).resolve().parent.parent)
    rest = os.environ.get("PYTHONPATH", "")
    return {"PYTHONPATH": os.pathsep.join(p for p in (root, rest) if p)}


def fork(function, spec: str, limits: Limits = DEFAULT_LIMITS) -> IsolatedPlugin:
    """``function`` (any callable of this process, a closure too) served by a forked child."""

    def start(plugin: IsolatedPlugin):
        to_worker_r, to_worker_w = os.pipe()
        from_worker_r, from_worker_w = os.pipe()
        pid = os.fork()
        if pid == 0:  # the child: never returns into the caller's code (pytest's, the harness's)
            code = 0
            try:
                signal.signal(signal.SIGINT, signal.SIG_IGN)
                signal.signal(signal.SIGTERM, signal.SIG_DFL)
                wire.die_with_parent()
                os.close(to_worker_w)
                os.close(from_worker_r)
                wire.limit_memory(limits.memory_mib)
                wire.serve(function, to_worker_r, from_worker_w)
            except BaseException:  # noqa: BLE001  (a broken pipe: the host is gone)
                code = 1
            finally:
                os._exit(code)
        os.close(to_worker_r)
        os.close(from_worker_w)

        def wait(timeout):
            end = None if timeout is None else time.monotonic() + timeout
            while True:
                done, status = os.waitpid(pid, 0 if end is None else os.WNOHANG)
                if done:
                    return os.waitstatus_to_exitcode(status)
                if time.monotonic() >= end:
                    return None
                time.sleep(0.01)

        return (pid, from_worker_r, to_worker_w, wait)

    return IsolatedPlugin(spec, limits, start)
