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

``harness bench --scale`` (:mod:`harness.bench.scale`) measures the harness's own
commands instead: ``harness run`` against ``harness reference`` on generated scenes
over an image-size and a sphere-count ladder, the Dr.Jit kernel's compile time by
sphere count and the sphere count where Mitsuba's BVH overtakes the brute-force kernel.
"""

from harness.bench.measure import run_bench
from harness.bench.tables import format_tables, plot

__all__ = ["format_tables", "plot", "run_bench"]
