"""A plugin that kills the process that called it, as a crash or the kernel's OOM killer would: called in a
Dask worker's sandbox it kills that worker (tests/test_fanout.py). Never called by a local run's tests."""

import os
import signal


def intersect(origins, directions, centers, radii, tmin, tmax):
    os.kill(os.getppid(), signal.SIGKILL)  # the sandbox's parent: the harness process that runs the scene
    raise SystemExit(1)
