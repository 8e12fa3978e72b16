"""The scene model: frozen dataclasses of a scene's camera, spheres, materials,
lights, render settings, thresholds and expectations (read from
``scene.toml`` by :mod:`harness.scene_file`)."""

from __future__ import annotations

import hashlib
import json
import re
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

Vec3 = tuple[float, float, float]
RGB = tuple[float, float, float]

NAME_RE = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]{0,63}")
"""Scene (folder) and material names: they become file names and HTML ids, so
plain ASCII letters, digits, ``_ . -``, no path separators and no ``..``."""


@dataclass(frozen=True)
class Camera:
    """``perspective``: a pinhole; ``fov`` is the full angle in degrees along
    ``fov_axis``; the image plane lies ``near_clip`` in front of the eye and
    primary rays see only what lies beyond it (``t_param >= 1``).
    ``orthographic``: parallel rays along the view direction from the plane
    ``near_clip`` in front of the eye, ``view_width`` world units across."""

    eye: Vec3
    look_at: Vec3
    up: Vec3
    fov: float
    fov_axis: str
    width: int
    height: int
    near_clip: float = 1.0
    type: str = "perspective"
    view_width: float = 0.0


@dataclass(frozen=True)
class Material:
    """``flat``: constant ``color`` (radiance), seen from outside the sphere.
    ``diffuse``: Lambertian ``albedo``, lit from both sides (``two_sided``, Mitsuba's ``twosided``
    ``diffuse``) or, with ``two_sided = False``, from outside only: black where the viewer is on the back
    (inner) side, as Mitsuba's plain ``diffuse``.
    ``mirror``: ideal specular reflection scaled by ``reflectance``.
    ``dielectric``: smooth glass of index ``ior`` in air (Fresnel reflection and
    refraction); ``color`` is unused (1, 1, 1)."""

    name: str
    type: str
    color: RGB
    ior: float = 0.0
    two_sided: bool = True
    """Only ``diffuse`` may be one-sided (False); every other type is True."""

    def content(self) -> dict:
        """What the reference depends on, as :attr:`Scene.content_hash` hashes it: every field, but
        ``two_sided`` only when False, so that the hash of every two-sided material (and so every stored
        reference made before the field existed) stays what it was."""
        fields = asdict(self)
        if self.two_sided:
            del fields["two_sided"]
        return fields


@dataclass(frozen=True)
class Sphere:
    center: Vec3
    radius: float
    material: str


@dataclass(frozen=True)
class PointLight:
    """Isotropic point light; ``intensity`` in W/sr per RGB channel; falls off as 1/d^2."""

    position: Vec3
    intensity: RGB
    type: str = "point"


@dataclass(frozen=True)
class DirectionalLight:
    """Distant light arriving along ``direction`` (towards the scene, unit after
    parsing); ``irradiance`` in W/m^2 on a surface facing it."""

    direction: Vec3
    irradiance: RGB
    type: str = "directional"


@dataclass(frozen=True)
class ConstantLight:
    """Constant environment: ``radiance`` from every direction, also seen by rays that miss."""

    radiance: RGB
    type: str = "constant"


Light = PointLight | DirectionalLight | ConstantLight


@dataclass(frozen=True)
class RenderSettings:
    """``max_depth``: the longest path, counted as Mitsuba does (1: emitters seen
    directly; 2: direct light; each specular bounce adds one). ``spp``: samples
    per pixel of the custom renderer where a stage needs sampling;
    ``reference_spp``: of the stored Mitsuba reference there."""

    max_depth: int = 8
    spp: int = 64
    reference_spp: int = 1024
    antialias: bool = False
    """Integrate each pixel's area (box filter) instead of sampling its centre:
    a Monte Carlo stage on both sides."""


REACH_METRICS = ("t_rel_err_p99", "t_rel_err_max")
"""The metrics a scene may declare out of reach of a precision class."""
REFERENCE_PEER = "mitsuba"
"""The peer name of Mitsuba's own answer on the same rays: the stored reference's hits."""


@dataclass(frozen=True)
class OutOfReach:
    """A scene's ``[reach.<precision>]``: metrics its conditioning puts out of reach of every form of that
    precision class (measured on the registered formulations and Mitsuba, the ``evidence``), so that there an
    entrant of that class is judged against what the sound forms (``peers``) achieve on the same rays: a
    limit of ``margin`` times the worst of them (:mod:`harness.compare.reach`)."""

    precision: str
    metrics: tuple[str, ...]
    peers: tuple[str, ...]
    """Registered entrant names, and :data:`REFERENCE_PEER` for Mitsuba's stored answer."""
    margin: float
    reason: str
    evidence: dict[str, dict[str, float]]
    """metric -> peer (or other measured entrant) -> value, as measured when the scene was written; a test
    keeps it true."""


@dataclass(frozen=True)
class Scene:
    name: str
    path: Path
    description: str
    camera: Camera
    spheres: tuple[Sphere, ...]
    materials: dict[str, Material]
    lights: tuple[Light, ...]
    gates: dict[str, dict[str, float]]
    """Per precision class (``f32``, ``f64``), every threshold of :data:`harness.gate.THRESHOLDS`, the
    scene's overrides applied."""
    expect: dict[str, str] = field(default_factory=dict)
    """Expected verdict ('pass' or 'fail') per entrant name, from ``[expect]``: a stiff scene records which
    formulations it is known to defeat. The names are data here; :func:`harness.scene_folder.load_scenes`
    checks them against the entrant registry."""
    render: RenderSettings = field(default_factory=RenderSettings)
    stiff: tuple[str, ...] = ()
    reach: dict[str, OutOfReach] = field(default_factory=dict)
    """Per precision class, what the scene puts out of its reach (``[reach.f32]``), if anything."""
    """Stiff families (harness.stiff.families) this scene stands for; marks it stiff."""
    tests_misses: bool = False
    """``tests_misses = true``: the scene means its primary rays to miss every sphere, so that no exact hit is
    not an error (:func:`harness.run.require_exact_hit`)."""

    def expected(self, entrant) -> str:
        """The expected verdict of ``entrant`` (an :class:`harness.entrants.Intersector`) here: 'pass' unless
        ``[expect]`` says otherwise under one of its :attr:`~harness.entrants.Intersector.expectation_names`
        (its own, then, for a Dr.Jit intersector, its numpy twin's), the first one present deciding."""
        for name in entrant.expectation_names:
            if name in self.expect:
                return self.expect[name]
        return "pass"

    def sphere_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """Sphere centres (M, 3) and radii (M,) as float32: what every entrant and the oracle are given."""
        centers = np.array([s.center for s in self.spheres], dtype=np.float32).reshape(-1, 3)
        radii = np.array([s.radius for s in self.spheres], dtype=np.float32)
        return centers, radii

    def material_types(self) -> set[str]:
        return {self.material_of(i).type for i in range(len(self.spheres))}

    def lights_of(self, kind: str) -> list:
        return [light for light in self.lights if light.type == kind]

    def material_of(self, sphere_index: int) -> Material:
        return self.materials[self.spheres[sphere_index].material]

    @property
    def has_diffuse(self) -> bool:
        return any(self.material_of(i).type == "diffuse" for i in range(len(self.spheres)))

    @property
    def needs_surface(self) -> bool:
        """Whether shading needs hit points and normals: to light diffuse spheres,
        or to reflect and refract."""
        types = self.material_types()
        return bool(types & {"mirror", "dielectric"}) or (self.has_diffuse and bool(self.lights))

    @property
    def content_hash(self) -> str:
        """SHA-256 of what the reference depends on: camera, spheres, the
        materials they use and lights, as canonical JSON. Editing the
        description, the gate or comments does not make a reference stale."""
        used = sorted({s.material for s in self.spheres})
        content = {
            "camera": asdict(self.camera),
            "spheres": [asdict(s) for s in self.spheres],
            "materials": {n: self.materials[n].content() for n in used},
            "lights": [asdict(light) for light in self.lights],
            "max_depth": self.render.max_depth,
            "reference_spp": self.render.reference_spp,
            **({"antialias": True} if self.render.antialias else {}),
        }
        blob = json.dumps(content, sort_keys=True, separators=(",", ":")).encode()
        return hashlib.sha256(blob).hexdigest()
