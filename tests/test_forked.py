"""harness.forked: jobs run in forked workers give their results in the jobs' order, closures and all, as
they do here; a job's exception is raised in the parent; a thread alive makes forking unsafe."""

import os
import threading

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


def test_leaving_by_an_exception_ends_the_workers(tmp_path):
    """Ctrl-C (or any exception) in the parent while workers run: they are ended, not waited for (each job
    would write its file after 30 s)."""
    import time

    def slow(k):
        def job():
            time.sleep(30)
            (tmp_path / f"done-{k}").write_text("finished")
        return job

    with pytest.raises(KeyboardInterrupt):
        with Jobs([slow(k) for k in range(2)], 2) as jobs:
            workers = list(jobs.pool._processes.values())
            raise KeyboardInterrupt
    assert all(not p.is_alive() for p in workers) and not list(tmp_path.iterdir())
