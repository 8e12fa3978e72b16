"""Independent jobs run in forked worker processes (:class:`Jobs`), for the work on a large image that numpy
does a core at a time: the tiles of ``harness run`` (:mod:`harness.run_tiles`) and a scene's figures
(:mod:`harness.report.html`).

Why processes, not threads: numpy code holds the interpreter's lock between its many array operations, so
two threads judge a tile only 1.15 times as fast as one (measured at 2048 x 1536); Mitsuba renders the
reference on every core. Why fork: a worker inherits the jobs, the scene and the maps as they are in
memory, closures included, so that nothing but a job's index and its result crosses a pipe.
"""

from __future__ import annotations

import ctypes
import multiprocessing
import os
import signal
import threading
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor, wait


def cores() -> int:
    return len(os.sched_getaffinity(0))


def fork_is_safe() -> bool:
    """Whether this process may fork workers: not a daemonic process (a Dask worker's, which may have no
    children), and no thread but this one (a fork carries none over, and what one holds would stay held in
    the child)."""
    return not multiprocessing.current_process().daemon and threading.active_count() == 1


def release_free_heap() -> None:
    """Give the C heap's free pages back to the system (glibc's ``malloc_trim``; nothing where the C library has
    none): the freed temporaries of numpy stay in the heap otherwise (measured: 0.56 GB of the 0.68 GB a
    process held after judging an 8192 x 4096 image, 0.12 GB after the trim), and every forked worker would
    start with its share of them."""
    trim = getattr(ctypes.CDLL(None), "malloc_trim", None)
    if trim is not None:
        trim(0)


LEAVE_S = 10.0
"""Seconds a block left by an exception waits for the jobs running (a tile or a figure takes a few)."""

_JOBS: list[Callable[[], object]] = []
"""The jobs a forked worker inherits (set just before the fork)."""


def _job(k: int):
    return _JOBS[k]()


_STOPS = {signal.SIGTERM, signal.SIGINT}
"""The signals a worker is forked with blocked, until :func:`_in_worker` has made them its own."""


def _in_worker() -> None:
    # SIGTERM ends a worker at once (not through the CLI's handler, which turns it into an exception); Ctrl-C,
    # which the whole process group receives, is the parent's: it cancels what has not started and waits for
    # the jobs running (an exception raised in a worker as it sends its result back would leave the pool's
    # pipe half-written, and the pool waiting for ever). Only then are they unblocked: one that came between
    # the fork and here would otherwise have met the parent's handler, whose exception, raised before the
    # worker's own code, leaves the fork's frame and runs the parent's code on in the child (a second run).
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, _STOPS)


class Jobs:
    """``jobs`` (callables without arguments, independent of each other), run in ``workers`` forked processes,
    forked when this is made, or here, one by one as their results are asked for, where ``workers`` is 1.
    :meth:`results` gives the results in the jobs' order; an exception a job raised is raised there. Use it as
    a context manager: leaving the block cancels what has not started and waits for the jobs running (a tile
    or a figure: seconds), whatever ends the block (a job's error, Ctrl-C, SIGTERM)."""

    def __init__(self, jobs: list[Callable[[], object]], workers: int):
        self.jobs, self.pool, self.futures = jobs, None, []
        if workers > 1 and len(jobs) > 0:
            global _JOBS
            _JOBS = jobs
            release_free_heap()
            self.pool = ProcessPoolExecutor(min(workers, len(jobs)), mp_context=multiprocessing.get_context("fork"),
                                            initializer=_in_worker)
            # A worker ended early leaves the pool's pipes broken: their writes must fail, not end this process
            # (the CLI restores SIGPIPE's default action for `harness run | head`).
            self._sigpipe = signal.signal(signal.SIGPIPE, signal.SIG_IGN)
            blocked = signal.pthread_sigmask(signal.SIG_BLOCK, _STOPS)  # in this process, held until forked
            try:
                # The workers are forked at the first submit (OpenEXR's threads paused across each fork:
                # harness.store).
                self.futures = [self.pool.submit(_job, k) for k in range(len(jobs))]
            finally:
                signal.pthread_sigmask(signal.SIG_SETMASK, blocked)

    def result(self, k: int) -> object:
        """Job ``k``'s result, waited for (from any thread); run now where ``workers`` is 1."""
        return self.futures[k].result() if self.pool else self.jobs[k]()

    def results(self) -> Iterator[object]:
        for k in range(len(self.jobs)):
            yield self.result(k)

    def __enter__(self) -> Jobs:
        return self

    def __exit__(self, kind, *exc) -> None:
        global _JOBS
        if self.pool is not None:
            if kind is not None:
                for future in self.futures:
                    future.cancel()  # those not started
                # The pool takes in what the workers running are sending back before it shuts down: a pool
                # shutting down while a worker sends a result larger than a pipe holds waits for ever on
                # Python 3.11 (seen on Ctrl-C during a 4096 x 4096 run, 3 of 3 tries). Workers still busy
                # after LEAVE_S are killed (ProcessPoolExecutor has no public way to before Python 3.14).
                _, busy = wait(self.futures, timeout=LEAVE_S)
                if busy:
                    for process in list(getattr(self.pool, "_processes", {}).values()):
                        process.kill()
            self.pool.shutdown(wait=kind is None, cancel_futures=True)
            if kind is not None:
                # Its manager thread closes the pool's wake-up pipe as it ends; Python 3.11's exit hook writes
                # to that pipe unlocked, and met it half-closed ("Exception ignored ... Bad file descriptor"
                # after the one line of a Ctrl-C, seen under load). Waited for, it is closed before the exit.
                manager = getattr(self.pool, "_executor_manager_thread", None)
                if manager is not None:
                    manager.join(timeout=LEAVE_S)
            signal.signal(signal.SIGPIPE, self._sigpipe)
            _JOBS = []
