"""Which stages a scene needs, from its content; nothing runs that it does not need.

Stages:

``hits``         always: closest hits, judged by the exact oracle;
``shading``      with lights or non-flat materials: pixel-by-pixel radiance;
``shadows``      with lights and diffuse spheres: shadow rays;
``secondary``    with mirrors or dielectrics: reflected and refracted rays;
``antialiased``  with ``[render] antialias``: each pixel's area is integrated
                 (box filter) rather than its centre sampled;
``monte_carlo``  where the answer needs sampling (an environment lighting
                 diffuse spheres; dielectrics, whose Fresnel choice Mitsuba
                 samples; antialiasing): a stored mean and variance, and a z-test;
``stiff``        when the scene names stiff families: those families, through the oracle.

The plan also picks Mitsuba's smallest integrator: none of its radiance when
there is no shading stage; ``direct`` for diffuse spheres under lights;
``path`` with ``max_depth = 1`` for emitters seen directly, and with the
scene's ``max_depth`` when rays bounce off mirrors or through glass.
"""

from __future__ import annotations

from dataclasses import dataclass

from harness.scene import Scene

STAGES = ("hits", "shading", "shadows", "secondary", "antialiased", "monte_carlo", "stiff")


@dataclass(frozen=True)
class Plan:
    stages: tuple[str, ...]
    integrator: dict
    """Mitsuba's integrator for the reference radiance (and for ``harness export``)."""

    def has(self, stage: str) -> bool:
        return stage in self.stages

    @property
    def traces(self) -> bool:
        """It judges shadow or secondary rays, which the shader traces beyond the primary rays."""
        return self.has("shadows") or self.has("secondary")

    @property
    def deterministic_shading(self) -> bool:
        """Its radiance is compared pixel by pixel (a shading stage without a Monte Carlo estimate)."""
        return self.has("shading") and not self.has("monte_carlo")

    @property
    def reference_layers(self) -> tuple[str, ...]:
        """Layers the stored reference holds: hit layers always, RGB with
        shading, per-pixel variance with Monte Carlo."""
        return ("hits",) + (("rgb",) if self.has("shading") else ()) + (
            ("variance",) if self.has("monte_carlo") else ())


def plan_scene(scene: Scene) -> Plan:
    types = scene.material_types()
    lights = {light.type for light in scene.lights}
    specular = bool(types & {"mirror", "dielectric"})
    diffuse = "diffuse" in types
    stages = ["hits"]
    if scene.lights or types != {"flat"}:
        stages.append("shading")
    if diffuse and scene.lights:
        stages.append("shadows")
    if specular:
        stages.append("secondary")
    antialias = scene.render.antialias and "shading" in stages
    if antialias:
        stages.append("antialiased")
    if (diffuse and "constant" in lights) or "dielectric" in types or antialias:
        stages.append("monte_carlo")
    if scene.stiff:
        stages.append("stiff")

    if specular:
        integrator = {"type": "path", "max_depth": scene.render.max_depth,
                      "rr_depth": scene.render.max_depth + 1}  # no Russian roulette: mirror chains stay exact
    elif diffuse:
        integrator = {"type": "direct"}
    else:
        integrator = {"type": "path", "max_depth": 1}
    return Plan(tuple(stages), integrator)
