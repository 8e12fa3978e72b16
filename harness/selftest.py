"""Mutation self-test: seeded faults that the gate must catch, each on the
scenes and with the stage it must fail.

Intersector faults are plugin functions (the contract of
:mod:`harness.entrants`) built on the float64 RTG intersector, which passes
every shipped scene; renderer faults replace one piece of the custom renderer
(:class:`harness.custom.render.CustomRenderer`: its shader, or one part of
:class:`harness.custom.shade.NumpyShader`, or its camera rays), passed in to
the run, never patched in. A fault that passes is a bug in the harness.
``harness selftest`` runs them all; the test suite runs it too.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from harness.custom import shade
from harness.custom.intersect import INTERSECTORS
from harness.custom.render import CustomRenderer
from harness.entrants import Intersector
from harness.rays import rays_through
from harness.results import FAIL, SceneResult
from harness.run import run_scene
from harness.scene import Scene

GOOD = INTERSECTORS["rtg-f64"]


@dataclass(frozen=True)
class Fault:
    name: str
    summary: str
    scene: str
    stage: str
    intersector: Intersector = GOOD
    renderer: CustomRenderer | None = None
    """The custom side with the fault in it (default: ``intersector`` with its shader)."""


def _intersector(name: str, function) -> Intersector:
    return Intersector(f"selftest:{name}", function, name)


def _per_sphere(root_rule):
    """Brute-force closest hit where ``root_rule(t0, t1, tmin, tmax)`` picks each sphere's root (float64)."""
    def intersect(origins, directions, centers, radii, tmin, tmax):
        o, d = origins.astype(np.float64), directions.astype(np.float64)
        best_t, best_i = np.full(len(o), np.inf), np.full(len(o), -1, dtype=np.int32)
        for k, (c, r) in enumerate(zip(centers.astype(np.float64), radii.astype(np.float64))):
            f = o - c
            a, b = np.einsum("ij,ij->i", d, d), np.einsum("ij,ij->i", f, d)
            disc = b * b - a * (np.einsum("ij,ij->i", f, f) - r * r)
            with np.errstate(invalid="ignore"):
                root = np.sqrt(disc)
                t = root_rule((-b - root) / a, (-b + root) / a, tmin, tmax, disc, b, a)
            closer = np.isfinite(t) & (t < best_t)
            best_t[closer], best_i[closer] = t[closer], k
        return best_t, best_i
    return intersect


def _in_range(t, tmin, tmax):
    return np.where((t >= tmin) & (t <= tmax), t, np.inf)


def _far_root(t0, t1, tmin, tmax, disc, b, a):
    return _in_range(t1, tmin, tmax)


def _no_tmin(t0, t1, tmin, tmax, disc, b, a):
    return np.where(t0 <= tmax, t0, np.inf)  # the near root even behind the origin


def _drop_tangent(t0, t1, tmin, tmax, disc, b, a):
    near = _in_range(t0, tmin, tmax)
    return np.where(disc < 1e-3 * b * b, np.inf, np.where(np.isfinite(near), near, _in_range(t1, tmin, tmax)))


def _sign_error(origins, directions, centers, radii, tmin, tmax):
    t, index = GOOD(origins, -directions, centers, radii, tmin, tmax)  # b' = f.d with the sign flipped
    return t, index


def _float16_t(origins, directions, centers, radii, tmin, tmax):
    t, index = GOOD(origins, directions, centers, radii, tmin, tmax)
    return t.astype(np.float16).astype(np.float64), index


def _wrong_index(origins, directions, centers, radii, tmin, tmax):
    t, index = GOOD(origins, directions, centers, radii, tmin, tmax)
    swap = (index >= 0) & (np.arange(len(index)) % 7 == 0)
    return t, np.where(swap, (index + 1) % len(radii), index).astype(np.int32)


class _CornerRays(CustomRenderer):
    """Primary rays through the pixels' top-left corners instead of their centres."""

    def render(self, scene, rays=None, **kw):
        corner = rays_through(scene.camera, np.zeros((scene.camera.width * scene.camera.height, 2)))
        return super().render(scene, corner, **kw)


def _swapped_channels(*args, **kw):
    return shade.shade(*args, **kw)[:, ::-1]


class _LinearFalloff(shade.NumpyShader):
    falloff = staticmethod(lambda distance2: 1.0 / np.sqrt(distance2))


class _NoShadowOffset(shade.NumpyShader):
    ray_epsilon = 0.0


class _ShadowsPastLight(shade.NumpyShader):
    def visible(self, origins, directions, tmax):
        return super().visible(origins, directions, np.inf)


def _one_minus_fresnel(cos_i, eta):
    f, cos_t = shade.fresnel_dielectric(cos_i, eta)
    return np.where(f < 1, 1 - f, f), cos_t  # reflect where it should refract


class _WrongFresnel(shade.NumpyShader):
    fresnel = staticmethod(_one_minus_fresnel)


class _MirrorReflectanceIgnored(shade.NumpyShader):
    def mirror(self, d, p, n, reflectance, ior, depth):
        return super().mirror(d, p, n, np.ones_like(reflectance), ior, depth)


def _shader(shader_class: type[shade.NumpyShader]) -> CustomRenderer:
    return CustomRenderer(GOOD, functools.partial(shade.shade, shader_class=shader_class))


FAULTS: tuple[Fault, ...] = (
    Fault("far-root", "the far root instead of the near one", "far_sphere", "hits",
          _intersector("far-root", _per_sphere(_far_root))),
    Fault("tmin-ignored", "roots below tmin accepted", "camera_inside_sphere", "hits",
          _intersector("tmin-ignored", _per_sphere(_no_tmin))),
    Fault("sign-b", "a sign error in b", "single_flat_sphere", "hits", _intersector("sign-b", _sign_error)),
    Fault("float16-t", "t rounded to float16", "close_wide_camera", "hits", _intersector("float16-t", _float16_t)),
    Fault("wrong-index", "the next sphere's index on every 7th ray", "three_overlapping_spheres", "hits",
          _intersector("wrong-index", _wrong_index)),
    Fault("tangent-dropped", "near-tangent rays (disc < 1e-3 b^2) dropped", "far_sphere", "hits",
          _intersector("tangent-dropped", _per_sphere(_drop_tangent))),
    Fault("half-pixel", "primary rays through pixel corners, not centres", "close_wide_camera", "hits",
          renderer=_CornerRays(GOOD)),
    Fault("falloff-1/d", "point-light falloff 1/d instead of 1/d^2", "diffuse_shadows_ground", "shading",
          renderer=_shader(_LinearFalloff)),
    Fault("no-shadow-offset", "shadow rays start on the surface (acne)", "far_sphere", "shading",
          renderer=_shader(_NoShadowOffset)),
    Fault("shadow-past-light", "shadow rays run past the light", "camera_inside_sphere", "shading",
          renderer=_shader(_ShadowsPastLight)),
    Fault("swapped-channels", "red and blue swapped", "diffuse_shadows_ground", "shading",
          renderer=CustomRenderer(GOOD, _swapped_channels)),
    Fault("wrong-fresnel", "1 - F instead of F", "glass_ball", "monte_carlo", renderer=_shader(_WrongFresnel)),
    Fault("mirror-reflectance", "mirror reflectance ignored (1 instead of 0.9)", "mirror_ball", "secondary",
          renderer=_shader(_MirrorReflectanceIgnored)),
)


@dataclass(frozen=True)
class Outcome:
    fault: Fault
    result: SceneResult

    @property
    def caught(self) -> bool:
        return self.result.status == FAIL and self.fault.stage in self.result.verdict.failed_stages

    def line(self) -> str:
        verdict = "caught" if self.caught else "MISSED"
        stages = ", ".join(self.result.verdict.failed_stages) or "none"
        return (f"{self.fault.name}: {verdict} on {self.fault.scene} (expected stage {self.fault.stage}; "
                f"failed stages: {stages}) - {self.fault.summary}")


def run_selftest(scenes: dict[str, Scene], out_dir: Path, faults=FAULTS, on_progress=None) -> list[Outcome]:
    outcomes = []
    for done, fault in enumerate(faults):
        if on_progress:
            on_progress(done, len(faults), fault.name)
        result = run_scene(scenes[fault.scene], fault.intersector, out_dir / fault.name, renderer=fault.renderer)
        outcomes.append(Outcome(fault, result))
    if on_progress:
        on_progress(len(faults), len(faults), "done")
    return outcomes

