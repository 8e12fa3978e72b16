"""harness.forked: jobs run in forked workers give their results in the jobs' order, closures and all, as
they do here; a job's exception is raised in the parent; a thread alive makes forking unsafe."""

import os
import threading
from pathlib import Path

import pytest

from harness import forked
from harness.forked import Jobs


def _jobs(values):
    # Closures over values the workers inherit: nothing but an index and a result crosses the pipe.
    return [lambda v=v: (v, os.getpid()) for v in values]


@pytest.mark.parametrize("workers", [1, 2])
def test_results_come_in_the_jobs_order(workers):
    values = list(range(7))
    with Jobs(_jobs(values), workers) as jobs:
        results = list(jobs.results())
    assert [v for v, _ in results] == values, f"{workers} workers"
    pids = {pid for _, pid in results}
    assert pids == {os.getpid()} if workers == 1 else os.getpid() not in pids, pids


def test_one_jobs_result_is_waited_for_from_another_thread_in_any_order():
    """What the report's viewer-data thread does (harness.report.html): job 3's result first, from a thread,
    while this one takes them all in order."""
    from concurrent.futures import ThreadPoolExecutor

    values = list(range(5))
    with Jobs(_jobs(values), 2) as jobs, ThreadPoolExecutor(1) as beside:
        third = beside.submit(jobs.result, 3)
        assert [v for v, _ in jobs.results()] == values
        assert third.result()[0] == 3


def test_a_jobs_error_is_raised_in_the_parent():
    def fails():
        raise ValueError("job 1 failed")

    with Jobs([lambda: 0, fails, lambda: 2], 2) as jobs:
        results = jobs.results()
        assert next(results) == 0
        with pytest.raises(ValueError, match="job 1 failed"):
            next(results)


def test_another_thread_makes_forking_unsafe():
    release = threading.Event()
    thread = threading.Thread(target=release.wait)
    thread.start()
    try:
        assert not forked.fork_is_safe()
    finally:
        release.set()
        thread.join()


def test_leaving_by_an_exception_cancels_what_has_not_started(tmp_path):
    """Ctrl-C (or any exception) in the parent while workers run: the jobs not yet started never run, those
    running finish (each job writes its file after 0.3 s)."""
    import time

    def job(k):
        def write():
            time.sleep(0.3)
            (tmp_path / f"done-{k}").write_text("finished")
        return write

    with pytest.raises(KeyboardInterrupt):
        with Jobs([job(k) for k in range(8)], 2):
            raise KeyboardInterrupt
    done = len(list(tmp_path.iterdir()))
    assert done <= 3, f"{done} of 8 ran: 2 workers, and one job queued ahead"


ENDED_AT_ONCE = """
import os, signal, sys, time
import harness.forked
from harness.forked import Jobs

own = harness.forked._in_worker

def slow_start():  # a worker slow to reach its own code: the parent's SIGTERM handler is still in place
    time.sleep(0.5)
    own()

harness.forked._in_worker = slow_start

class Terminated(BaseException):
    pass

def terminate(signum, frame):  # as the CLI's handler does
    raise Terminated()

signal.signal(signal.SIGTERM, terminate)
signal.signal(signal.SIGPIPE, signal.SIG_DFL)  # as the CLI sets it
try:
    with Jobs([lambda: time.sleep(30)] * 2, 2) as jobs:
        workers = list(jobs.pool._processes.values())
        for worker in workers:  # at once: the workers have not reached their own code yet
            worker.terminate()
        for worker in workers:
            worker.join()
except Exception as e:  # the pool, broken
    print("pool", type(e).__name__, flush=True)
print("left", os.getpid(), [p.exitcode for p in workers], flush=True)
"""


def test_workers_ended_as_they_start_do_not_run_the_parents_code(tmp_path):
    """Workers sent SIGTERM right after the fork (a kill of the process group), before they have set their own
    signal handlers, under a SIGTERM handler that raises (the CLI's): each dies of the signal (the handler's
    exception would end one quietly, or, raised before the worker's code, run the parent's code on in it: a
    second "left"), and the parent leaves."""
    import subprocess
    import sys

    done = subprocess.run([sys.executable, "-c", ENDED_AT_ONCE], capture_output=True, text=True, timeout=120,
                          cwd=tmp_path, env={**os.environ, "PYTHONPATH": str(Path(__file__).parent.parent)})
    lines = [line for line in done.stdout.splitlines() if line.startswith("left")]
    assert done.returncode == 0 and len(lines) == 1, done.stdout + done.stderr  # 141: killed by SIGPIPE
    assert lines[0].endswith("[-15, -15]"), done.stdout + done.stderr
