"""The plugin's side of the sandbox (:mod:`harness.sandbox`): a process that runs one user's function.

The harness never calls a user's intersector in its own process: whatever the function does (``sys.exit``,
``os._exit``, a crash in native code, a hang, writing into its inputs) happens here, where the host sees it as
an ended or silent pipe and names it. Two ways in:

* ``python -m harness.sandbox_worker READ_FD WRITE_FD MEMORY_MIB``: a fresh interpreter (``harness run --intersector
  MODULE:FUNCTION``) that imports the plugin itself, so that even its import cannot end the harness;
* :func:`serve` in a forked child (``harness_gate(function)``: the function already exists in the test's
  process and may be a closure, so it is inherited, not imported).

The wire: each message is a pickle (protocol 5) behind an 8-byte little-endian length. Host to worker:
``("load", module_name, function_name, cwd)`` once (spawned workers only), then ``("call", args)`` per call.
Worker to host: ``("ready", attributes)``, ``("ok", result, seconds)``, ``("raised", type_name, message)``,
``("missing", why)`` (the plugin cannot be imported), ``("ended", how)`` (the function raised ``SystemExit`` or ``KeyboardInterrupt``: it tried to end the run) or
``("bad", message)`` (a result that is not arrays). This module imports only numpy and the standard library,
so a worker starts in a fraction of a second; numpy only where arrays are handled (and in :func:`main`, before
the memory cap), since the host's command line imports this module through :mod:`harness.sandbox` for its
limits and ``harness --help`` loads no numpy.
"""

from __future__ import annotations

import importlib
import importlib.util
import os
import pickle
import select
import signal
import struct
import sys
import time
from pathlib import Path

HEADER = struct.Struct("<Q")

ATTRIBUTES = ("PRECISION", "HANDLES_INVALID")
"""The plugin attributes the host reads (function first, then module), sent back with ``ready``."""


class NotFound(Exception):
    """The plugin's file, module or function does not exist; the message says which."""


class WireClosed(Exception):
    """The other end closed its pipe before a whole message arrived."""


class WireTimeout(Exception):
    """No whole message arrived before the deadline."""


def send(fd: int, message) -> None:
    data = pickle.dumps(message, protocol=5)
    _write_all(fd, HEADER.pack(len(data)) + data)


def receive(fd: int, deadline: float | None = None):
    """The next message on ``fd``; ``deadline`` is a :func:`time.monotonic` time, None for no limit."""
    (size,) = HEADER.unpack(_read_exactly(fd, HEADER.size, deadline))
    return pickle.loads(_read_exactly(fd, size, deadline))


def _write_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view):]


def _read_exactly(fd: int, size: int, deadline: float | None) -> bytes:
    chunks, left = [], size
    while left:
        if deadline is not None:
            remaining = deadline - time.monotonic()
            if remaining <= 0 or not select.select([fd], [], [], remaining)[0]:
                raise WireTimeout()
        chunk = os.read(fd, min(left, 1 << 20))
        if not chunk:
            raise WireClosed()
        chunks.append(chunk)
        left -= len(chunk)
    return b"".join(chunks)


def load(module_name: str, function_name: str, cwd: str):
    """The plugin's function, imported as :func:`harness.entrants.resolve` documents (a ``.py`` path, or a
    dotted module found on ``sys.path`` or in ``cwd``). Raises :class:`NotFound` with the message for the user."""
    if module_name.endswith(".py"):
        path = Path(module_name)
        if not path.is_file():
            raise NotFound(f"no such file {module_name!r}")
        module_spec = importlib.util.spec_from_file_location(path.stem, path)
        module = importlib.util.module_from_spec(module_spec)
        sys.modules[path.stem] = module  # so that pickle and dataclasses inside the plugin find their module
        module_spec.loader.exec_module(module)
    else:
        if cwd not in sys.path:
            sys.path.insert(0, cwd)
        module = importlib.import_module(module_name)
    function = getattr(module, function_name, None)
    if not callable(function):
        raise NotFound(f"module {module_name!r} has no function {function_name!r}")
    return function


def attributes(function) -> dict:
    """The :data:`ATTRIBUTES` the function or its module declares (plain values only: they cross the wire)."""
    module = sys.modules.get(getattr(function, "__module__", "") or "", None)
    out = {}
    for key in ATTRIBUTES:
        value = getattr(function, key, getattr(module, key, None))
        out[key] = value if isinstance(value, (str, bool, int, float, type(None))) else repr(value)
    return out


def _read_only(value):
    import numpy as np

    if isinstance(value, np.ndarray):
        value.setflags(write=False)
    return value


def _as_arrays(result):
    """The function's result as a tuple of numpy arrays, or a message saying why it is not one."""
    import numpy as np

    if not (isinstance(result, tuple) and len(result) in (2, 3)):
        return None, f"must return a tuple (t, index) or (t, index, normals), got {type(result).__name__}"
    arrays = []
    for name, value in zip(("t", "index", "normals"), result):
        try:
            arrays.append(np.asarray(value))
        except (ValueError, TypeError) as e:  # ragged lists, objects numpy cannot hold
            return None, f"{name} is not an array: {type(e).__name__}: {e}"
        if arrays[-1].dtype == object:
            return None, f"{name} is not a numeric array (dtype object)"
    return tuple(arrays), ""


def die_with_parent() -> None:
    """Ask Linux to SIGKILL this process when the harness ends, even by SIGKILL: a plugin that hangs is not
    left running (prctl PR_SET_PDEATHSIG; a no-op where the call does not exist)."""
    import ctypes

    try:
        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # 1: PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def limit_memory(memory_mib: int) -> None:
    """Cap this process's address space at what it holds now plus ``memory_mib`` MiB: an allocation
    beyond it fails as the plugin's own ``MemoryError`` instead of taking the machine's memory."""
    import resource

    with open("/proc/self/statm") as f:
        held_bytes = int(f.read().split()[0]) * os.sysconf("SC_PAGE_SIZE")
    cap = held_bytes + memory_mib * (1 << 20)
    resource.setrlimit(resource.RLIMIT_AS, (cap, cap))


def serve(function, read_fd: int, write_fd: int) -> None:
    """Answer ``call`` messages with ``function`` until the host closes the pipe."""
    while True:
        try:
            kind, args = receive(read_fd)
        except WireClosed:
            return
        assert kind == "call", kind
        args = tuple(_read_only(a) for a in args)
        start = time.perf_counter()
        try:
            result = function(*args)
        except (SystemExit, KeyboardInterrupt) as e:
            send(write_fd, ("ended", f"raised {type(e).__name__}({e})"))
            continue
        except BaseException as e:  # noqa: BLE001  (the user's code may raise anything; the host names it)
            send(write_fd, ("raised", type(e).__name__, str(e)))
            continue
        seconds = time.perf_counter() - start
        arrays, problem = _as_arrays(result)
        send(write_fd, ("ok", arrays, seconds) if arrays is not None else ("bad", problem))


def main(argv: list[str]) -> int:
    """The spawned worker: load the plugin the host names, then serve it."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the host's to handle: it ends this process
    read_fd, write_fd = int(argv[0]), int(argv[1])
    die_with_parent()
    import numpy  # noqa: F401  (before the cap, as when this module imported it: the cap is what the plugin adds)

    limit_memory(int(argv[2]))
    try:
        _, module_name, function_name, cwd = receive(read_fd)
    except WireClosed:
        return 0
    try:
        function = load(module_name, function_name, cwd)
    except NotFound as e:
        send(write_fd, ("missing", str(e)))
        return 0
    except (SystemExit, KeyboardInterrupt) as e:
        send(write_fd, ("ended", f"raised {type(e).__name__}({e}) while being imported"))
        return 0
    except BaseException as e:  # noqa: BLE001  (a user's module may raise anything while importing)
        send(write_fd, ("missing", f"cannot import {module_name!r}: {type(e).__name__}: {e}"))
        return 0
    send(write_fd, ("ready", attributes(function)))
    serve(function, read_fd, write_fd)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
