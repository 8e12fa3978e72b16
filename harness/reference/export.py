"""What ``harness export`` writes: the scene as Mitsuba 3 XML, and the one-line recipe that renders the stored
reference from those files with Mitsuba alone (:mod:`harness.reference.recipe`, copied beside them as
``render_reference.py``).

``NAME.xml`` is always the whole scene (every light), as :func:`~harness.reference.scene_spec.scene_spec`
describes it, each material a BSDF named by its ``id`` and shared by ``<ref>`` (so that ``harness import``
gets the same scene back), with the sampler the reference is rendered with: ``stratified``, one sample, no
jitter (the pixel centre) for a deterministic or a pixel-centre Monte Carlo scene; ``independent`` with
``reference_spp`` samples for an antialiased one (:func:`export_spec`). How the reference
is rendered (:mod:`harness.reference.render`) decides the recipe, one of :data:`KINDS`:

``plain``           ``mi.render(mi.load_file("NAME.xml"))``. Deterministic scenes with at most one light,
                    hits-only ones (their image is each hit sphere's flat colour), and antialiased Monte Carlo
                    ones: their reference is ``mi.render`` with the box filter and an ``independent``
                    sampler, the same estimator at the same spp (tests/test_export.py: z-test).
``light_by_light``  diffuse spheres under several lights (:func:`~harness.reference.render.light_by_light`):
                    Mitsuba's ``direct`` integrator picks one light at random per sample, so one sample of
                    the whole scene is one light's share, doubled; the reference renders each light alone
                    and sums. ``NAME.light_KKK.xml`` holds light ``KKK`` only; the recipe sums their renders.
``pixel_centres``   Monte Carlo scenes without antialiasing: the reference samples each pixel on its centre
                    ray (:func:`~harness.reference.render.sample_on_rays`), where ``mi.render`` spreads the
                    samples over the pixel's area, so every pixel an edge crosses has another mean. The
                    recipe samples the file's integrator on the sensor's pixel-centre rays.

The measured differences of each recipe, and of ``NAME.xml`` alone, from the stored references are in the
README ("Export to Mitsuba") and checked by tests/test_export.py.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from harness.plan import plan_scene
from harness.reference.render import light_by_light
from harness.reference.scene_spec import material_ids, scene_spec, to_xml
from harness.scene import Scene

KINDS = ("plain", "light_by_light", "pixel_centres")
RECIPE_SCRIPT = "render_reference.py"
"""The name :mod:`harness.reference.recipe` is written under."""
RECIPE_FILE = "recipe.txt"
"""The one-line recipe, written beside the files (a shell command, run in their folder)."""


@dataclass(frozen=True)
class Export:
    name: str
    kind: str
    """One of :data:`KINDS`."""
    files: dict[str, str]
    """File name -> content: ``NAME.xml`` (the whole scene) first, then the recipe's other XML files, then
    :data:`RECIPE_SCRIPT`."""
    recipe: list[str]
    """The recipe's command line (``python render_reference.py ... -o NAME.exr``), run in the files' folder."""
    note: str
    """Why ``NAME.xml`` alone does not render the reference, for kinds other than ``plain``; else empty."""

    @property
    def scene_file(self) -> str:
        return f"{self.name}.xml"

    @property
    def recipe_line(self) -> str:
        return " ".join(self.recipe)

    @property
    def recipe_files(self) -> list[str]:
        """The XML files the recipe renders (and sums), in order."""
        return [arg for arg in self.recipe if arg.endswith(".xml")]

    @property
    def pixel_centres(self) -> bool:
        return self.kind == "pixel_centres"


def export_spec(scene: Scene, light_indices: list[int] | None = None) -> dict:
    """:func:`~harness.reference.scene_spec.scene_spec` with the sampler of the reference: an ``independent``
    one with ``reference_spp`` samples where the scene is antialiased Monte Carlo (its samples cover the pixel).
    Elsewhere the spec's own, ``stratified`` with one sample and no jitter: the pixel centre, as the
    deterministic reference and a pixel-centre Monte Carlo one sample (the latter's ``reference_spp``, which
    Mitsuba's samplers cannot say together with the centre, goes on the recipe's line as ``--spp``)."""
    spec = scene_spec(scene, light_indices)
    if kind_of(scene) == "plain" and plan_scene(scene).has("monte_carlo"):
        spec["sensor"]["sampler"] = {"type": "independent", "sample_count": scene.render.reference_spp}
    return spec


def kind_of(scene: Scene) -> str:
    """Which of :data:`KINDS` renders ``scene``'s stored reference (see the module docstring)."""
    plan = plan_scene(scene)
    if plan.has("monte_carlo"):
        return "plain" if plan.has("antialiased") else "pixel_centres"
    if plan.has("shading") and light_by_light(scene):
        return "light_by_light"
    return "plain"


def recipe_source() -> str:
    """The text of :mod:`harness.reference.recipe`, written as :data:`RECIPE_SCRIPT`."""
    return (Path(__file__).parent / "recipe.py").read_text()


def export_scene(scene: Scene) -> Export:
    """Every file ``harness export --dir`` writes for ``scene``, and the recipe."""
    kind = kind_of(scene)
    name = scene.name
    ids = material_ids(scene)
    files = {f"{name}.xml": to_xml(export_spec(scene), ids)}
    rendered = [f"{name}.xml"]
    note = ""
    if kind == "light_by_light":
        rendered = [f"{name}.light_{k:03d}.xml" for k in range(len(scene.lights))]
        files.update({file: to_xml(export_spec(scene, [k]), ids) for k, file in enumerate(rendered)})
        note = (f"it holds all {len(scene.lights)} lights and Mitsuba's direct integrator picks one at random "
                f"per sample, so one sample per pixel is one light's share; the reference renders each light "
                f"alone and sums ({', '.join(rendered)})")
    elif kind == "pixel_centres":
        note = (f"the reference averages {scene.render.reference_spp} samples on each pixel's centre ray, where "
                f"mi.render spreads them over the pixel's area (box filter), which moves the mean of every pixel "
                f"an edge crosses beyond the z-test; the recipe samples the centres (--pixel-centres)")
    files[RECIPE_SCRIPT] = recipe_source()
    centres = ["--pixel-centres", "--spp", str(scene.render.reference_spp)] if kind == "pixel_centres" else []
    recipe = ["python", RECIPE_SCRIPT, *centres, *rendered, "-o", f"{name}.exr"]
    return Export(name, kind, files, recipe, note)
