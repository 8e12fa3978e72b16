"""Render the Mitsuba 3 XML files that ``harness export --dir`` writes, with Mitsuba alone.

``harness export --dir DIR`` copies this file, unchanged, into DIR as ``render_reference.py``: it imports
Mitsuba and numpy and nothing of the harness, so what it renders is Mitsuba's own answer. Usage::

    python render_reference.py [--pixel-centres] [--variant V] [--spp N] [--seed S] FILE.xml ... -o OUT.exr

Each file is rendered and the images are summed (in float64, stored as float32 linear RGB in an EXR):

* by default, each file with ``mi.render(mi.load_file(FILE), spp=N, seed=S)``: the file's own sensor,
  sampler and box-filtered film. One file is plain ``mi.render``; several files are the harness's light-by-light
  sum (Mitsuba's ``direct`` integrator picks one emitter at random per sample, so a reference of several delta
  lights is rendered one light at a time, each exactly, and summed: ``harness/reference/render.py``);
* with ``--pixel-centres``, each pixel's N samples all start on the ray through the pixel's centre:
  ``Sensor.sample_ray`` at film position ``(x + 0.5, y + 0.5) / size``, then the file's integrator's
  ``SamplingIntegrator.sample`` with an ``independent`` sampler, averaged. This is how the harness samples a
  Monte Carlo reference (at the pixel centres, as its own renderer does); ``mi.render`` instead spreads the
  samples over each pixel's area, which changes every pixel an edge crosses. Needs a JIT variant
  (``llvm_ad_rgb``, ``cuda_ad_rgb``): the samples are one vectorized wavefront per pass.

``--spp`` defaults to each file's own ``sample_count``; ``--variant`` to ``llvm_ad_rgb`` (the harness's, which
needs a libLLVM that Dr.Jit finds: set ``DRJIT_LIBLLVM_PATH`` if it does not).
"""

from __future__ import annotations

import argparse

import numpy as np

LANES_PER_PASS = 1 << 21
"""Samples traced at once with ``--pixel-centres``: a pass's wavefront stays a few hundred MB."""


def render_file(mi, path: str, pixel_centres: bool = False, spp: int | None = None, seed: int = 0) -> np.ndarray:
    """(height, width, 3) float64 linear RGB of one XML file: ``mi.render``, or the pixel-centre mean."""
    scene = mi.load_file(str(path))
    if not pixel_centres:
        image = mi.render(scene, spp=spp or 0, seed=seed)
        return np.array(image, dtype=np.float64)
    if mi.variant().startswith("scalar"):
        raise ValueError(f"--pixel-centres needs a JIT variant (llvm_ad_rgb, cuda_ad_rgb), not {mi.variant()}")
    import drjit as dr

    sensor = scene.sensors()[0]
    width, height = (int(v) for v in sensor.film().crop_size())
    spp = spp or sensor.sampler().sample_count()
    pixels = width * height
    total = np.zeros((pixels, 3))
    per_pass = max(1, LANES_PER_PASS // pixels)
    done = pass_index = 0
    while done < spp:
        count = min(per_pass, spp - done)
        pixel = dr.arange(mi.UInt32, pixels * count) % pixels
        # As mi.render computes a film position (fmadd by the reciprocal size), at offset 0.5 in the pixel.
        x = dr.fma(mi.Float(pixel % width) + 0.5, 1.0 / width, 0.0)
        y = dr.fma(mi.Float(pixel // width) + 0.5, 1.0 / height, 0.0)
        ray, weight = sensor.sample_ray(0.0, 0.5, mi.Point2f(x, y), mi.Point2f(0.5, 0.5))
        sampler = mi.load_dict({"type": "independent"})
        sampler.seed(seed * 1_000_003 + pass_index, pixels * count)
        radiance, _, _ = scene.integrator().sample(scene, sampler, ray)
        samples = np.array(radiance * weight, dtype=np.float64).T.reshape(count, pixels, 3)
        total += samples.sum(axis=0)
        done += count
        pass_index += 1
    return (total / spp).reshape(height, width, 3)


def render(paths: list[str], pixel_centres: bool = False, variant: str = "llvm_ad_rgb", spp: int | None = None,
           seed: int = 0) -> np.ndarray:
    """(height, width, 3) float32: the sum of :func:`render_file` over ``paths``, in float64."""
    import mitsuba as mi

    mi.set_variant(variant)
    total = None
    for path in paths:
        image = render_file(mi, path, pixel_centres, spp, seed)
        total = image if total is None else total + image
    return total.astype(np.float32)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("files", nargs="+", metavar="FILE.xml")
    parser.add_argument("-o", "--output", required=True, metavar="OUT.exr")
    parser.add_argument("--pixel-centres", action="store_true", help="sample each pixel on its centre ray")
    parser.add_argument("--variant", default="llvm_ad_rgb")
    parser.add_argument("--spp", type=int, default=None, help="samples per pixel (default: each file's own)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    image = render(args.files, args.pixel_centres, args.variant, args.spp, args.seed)
    import mitsuba as mi

    mi.Bitmap(image, mi.Bitmap.PixelFormat.RGB).write(args.output)
    print(f"wrote {args.output}")


if __name__ == "__main__":
    main()
