"""What float32, Mitsuba and the harness can represent: the limits a scene keeps, each with its reason
(:data:`LIMITS`, the README's table), and the checks of a parsed scene against them.

Both sides see the scene in float32 (the rays, the spheres and Mitsuba's scene), and each side multiplies
lengths and radiances: a value that float32 rounds to 0 or to inf, or a product that overflows, makes every
ray miss on both sides, or the reference infinite, and the scene would pass while testing nothing. So every
rendered number, the camera's frame, the light a surface can receive, and the work a scene asks for are
bounded here; :mod:`harness.scene_file` calls :func:`check_representable` and :func:`check_scene`, and every
refusal is a :class:`~harness.errors.SceneError` naming the file and the key.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from harness.errors import SceneError
from harness.plan import plan_scene
from harness.scene import Scene


@dataclass(frozen=True)
class Limit:
    name: str
    value: float
    shown: str
    """The value as the README's table and the messages write it (``2^-60``)."""
    reason: str


LIMITS = {limit.name: limit for limit in (
    Limit("float32_min", 2.0**-126, "2^-126",
          "smallest nonzero magnitude of any rendered number: float32's smallest normal number; below it float32 "
          "(both sides render in it) keeps fewer bits, and rounds 1e-50 to 0"),
    Limit("float32_max", float(np.finfo(np.float32).max), "3.4e38",
          "largest magnitude of any rendered number: float32's largest; it rounds 1e39 to inf"),
    Limit("length_min", 2.0**-28, "2^-28",
          "smallest radius, near_clip, view_width, up or light direction length: a product of four lengths, as "
          "the float32 quadratic forms them (a r^2 = |d|^2 r^2), stays a normal float32 number (2^-112 > "
          "2^-126); Mitsuba's float32 near-plane directions are off by 5e-4 at near_clip = 3e-18 (measured)"),
    Limit("length_max", 2.0**28, "2^28",
          "largest radius, near_clip, view_width, coordinate or ray direction length: every distance the "
          "renderers form (|o - c|, a shadow ray) stays below 2^30, and the degree-four products of the float32 "
          "quadratic (the textbook b'^2 and a c', RTG's a (r^2 - |f - s d|^2), Mitsuba's B^2) below 2^120, where "
          "float32 overflows at 2^128; measured on a scene scaled up: the float32 RTG form holds at 2^30, loses "
          "shadows at 2^32 and every hit at 2^34"),
    Limit("radiance_max", 2.0**40, "2^40",
          "brightest radiance a scene can give a pixel: flat colours, and at the surface nearest each light its "
          "intensity / distance^2, irradiance or environment radiance, summed; the reference's float32 "
          "per-sample variance (about radiance^2, x spp / 32 when antialiased) stays finite: 2^80 x 2^19 < 2^128"),
    Limit("frame_error_max", 2.0**-16, "2^-16 rad",
          "Mitsuba builds the camera frame in float32 from the values rounded to float32; where that frame "
          "turns from the harness's float64 one by more (eye and look_at closer than float32 resolves at "
          "their magnitude, up nearly parallel to the view, an up that underflows) the sides see different "
          "images; a sound camera errs by about 2^-24, and 2^-16 turns a 4096-pixel image by 0.03 pixel"),
    Limit("pixel_pitch_min", 2.0**-20, "2^-20",
          "neighbouring pixels' rays differ by at least this relative to the ray (perspective: the pixel pitch "
          "over the longest primary direction; orthographic: over the largest eye coordinate and half the view "
          "width): 8 to 16 float32 ulps, else neighbouring pixels round to one and the same ray"),
    Limit("max_depth_max", 100, "100",
          "each bounce is one recursion level of the numpy Whitted shader (three Python frames, of the "
          "interpreter's 1000) and one more intersector pass on every side; Mitsuba's max_depth is an int32"),
    Limit("spp_max", 2**24, "2^24",
          "spp and reference_spp: Mitsuba's film sums each pixel's sample weights in float32, exact to 2^24 "
          "samples (its sample_count is a uint32: 2^32 and more do not load)"),
    Limit("samples_max", 2**26, "2^26",
          "pixels x spp (custom) and pixels x reference_spp (Mitsuba) where a stage samples: about a minute a "
          "side on two cores (measured: the numpy renderer 0.9 M samples/s, Mitsuba's llvm path tracer "
          "1.6-3.8 M/s); 5x the largest shipped reference (12.6 M)"),
    Limit("spheres_max", 10_000, "10^4",
          "Mitsuba's scene build and the brute-force custom side: at 256 x 192 pixels with 10^4 spheres the "
          "reference takes 20 s and 2 GB, `harness run` 20 s and 0.16 GB (measured, two cores; the oracle culls "
          "with a sphere tree, the Dr.Jit kernels loop symbolically and compile in about 0.1 s at any count); "
          "80x many_spheres (120)"),
    Limit("lights_max", 64, "64",
          "the reference renders each delta light of a diffuse scene alone (a Mitsuba scene load and render "
          "each: 2.1 s for 32 lights at 16 x 12 pixels, measured) and the custom shader traces one shadow pass "
          "per light; 32x the most a shipped scene has (2)"),
    Limit("pairs_max", 2**31, "2^31",
          "pixels x spheres x (1 + lights): the ray-sphere pairs of the primary and shadow passes, which the "
          "lecture's brute-force search tests one by one (the numpy entrants about 60 M pairs/s: 2^31 pairs "
          "take about 40 s; measured at 1024 x 768 with 1024 spheres and a light, 1.6 G pairs: `harness run` "
          "53 s, Mitsuba's reference 31 s); the oracle culls, so it is not what sets this"),
    Limit("pixels_max", 2**25, "2^25",
          "8192 x 4096, held by `harness run`'s memory: it renders, judges and reports in tiles of image rows "
          "(harness.blocks.TILE_PIXELS) but keeps for every pixel the t errors at exact hits (16 bytes a hit) and "
          "the report's 8-bit rasters, and its forked workers hold a tile or a figure each: measured peaks (the "
          "process tree's summed PSS) 1,814 MiB at 8192 x 4096 shaded, 1,308 MiB at 4096 x 4096 (3.7 GB before "
          "the tiles), 801 MiB at 2048 x 1536, so twice this would pass the issue's 2 GB. "
          "`harness reference` renders Mitsuba's film cropped to the same tiles: 0.62 GB at 8192 x 4096, "
          "0.59 GB at 4096 x 4096 (3.4 GB and 6.3 GB when it rendered the whole film at once)"),
    Limit("file_bytes_max", 2**22, "4 MiB",
          "largest scene.toml read: 10^4 spheres take about 0.9 MB (`harness bench --scale`'s), and a runaway file (or /dev/zero behind a "
          "symlink) is refused before it is read into memory"),
)}
"""Every limit a scene is held to, by name."""

RESERVED_SCENE_NAMES = frozenset({
    "index.html", "results.json", "stability.html", "stiff_far_rel_err.png", "stiff_wrong_rates.png", "sweep",
    "index.js", "index.css", "style.css", "viewer.css", "viewer.js", "inspector.js", "suite.png", "sweep_chart.png",
})
"""What a run folder holds beside its scene folders (:mod:`harness.report` and :mod:`harness.results` write
them; ``tests/test_scene_limits.py`` keeps the list true): a scene named so would collide with the report.
Compared case-insensitively, for file systems that are."""


def value(name: str) -> float:
    return LIMITS[name].value


def _shown(name: str) -> str:
    return LIMITS[name].shown


def check_numbers(path, key: str, values, kind: str) -> None:
    """A :class:`SceneError` unless every one of ``values`` is 0 or a normal float32 number and, by ``kind``:
    ``"length"``: each within [length_min, length_max]; ``"position"``: each at most length_max in magnitude;
    ``"direction"``: the same, and the vector at least length_min long; ``"radiometric"``: nothing more
    (:func:`check_scene` bounds the light)."""
    for v in values:
        if v != 0 and not value("float32_min") <= abs(v) <= value("float32_max"):
            raise SceneError(path, key, f"{v:g} is outside float32's normal range ({_shown('float32_min')} to "
                                        f"{_shown('float32_max')}), where both sides render: float32 rounds it "
                                        + ("to inf" if abs(v) > 1 else "towards 0"))
    low, high = value("length_min"), value("length_max")
    span = f"[{_shown('length_min')}, {_shown('length_max')}] (length_min, length_max)"
    if kind == "length":
        for v in values:
            if not low <= abs(v) <= high:
                raise SceneError(path, key, f"{v:g} is outside {span}: the products of lengths that the float32 "
                                            f"quadratic forms would {'overflow' if abs(v) > 1 else 'underflow'}")
    elif kind in ("position", "direction"):
        for v in values:
            if abs(v) > high:
                raise SceneError(path, key, f"{v:g} exceeds {_shown('length_max')} (length_max): the products of "
                                            "distances that the float32 quadratic forms would overflow")
        if kind == "direction" and math.hypot(*values) < low:
            raise SceneError(path, key, f"its length {math.hypot(*values):g} is below {_shown('length_min')} "
                                        "(length_min): the camera frame or light direction would underflow in float32")


def check_scene(scene: Scene) -> None:
    """Every limit of :data:`LIMITS` that needs the whole scene: counts and work, the camera in float32, the
    near clip against the spheres, the light a surface can receive."""
    _check_work(scene)
    _check_camera(scene)
    _check_light(scene)


def _check_work(scene: Scene) -> None:
    path, cam = scene.path, scene.camera
    for key, count, name in (("sphere", len(scene.spheres), "spheres_max"), ("light", len(scene.lights), "lights_max")):
        if count > value(name):
            raise SceneError(path, key, f"{count} entries exceed the limit of {_shown(name)} ({name})")
    pixels = cam.width * cam.height
    pairs = pixels * len(scene.spheres) * (1 + len(scene.lights))
    if pairs > value("pairs_max"):
        raise SceneError(path, "sphere", f"{pixels} pixels x {len(scene.spheres)} spheres x (1 + "
                                         f"{len(scene.lights)} lights) = {pairs} ray-sphere pairs exceed the limit "
                                         f"of {_shown('pairs_max')} (pairs_max): fewer pixels, spheres or lights")
    if plan_scene(scene).has("monte_carlo"):
        for key in ("spp", "reference_spp"):
            samples = pixels * getattr(scene.render, key)
            if samples > value("samples_max"):
                raise SceneError(path, f"render.{key}", f"{pixels} pixels x {getattr(scene.render, key)} samples "
                                                        f"= {samples} exceed the limit of {_shown('samples_max')} "
                                                        "samples a render (samples_max)")


def _frame(eye, look_at, up, dtype) -> tuple[np.ndarray, np.ndarray]:
    """(forward, right) of :func:`harness.rays.camera_frame`, computed in ``dtype`` throughout."""
    e, t, u = (np.asarray(v, dtype=dtype) for v in (eye, look_at, up))
    with np.errstate(all="ignore"):
        forward = t - e
        forward = forward / np.sqrt(np.dot(forward, forward))
        right = np.cross(forward, u)
        right = right / np.sqrt(np.dot(right, right))
    return forward.astype(np.float64), right.astype(np.float64)


def _turn(a: np.ndarray, b: np.ndarray) -> float:
    """The angle between unit vectors ``a`` and ``b`` (rad, to first order); inf where either is not finite."""
    gap = float(np.max(np.abs(a - b)))
    return gap if math.isfinite(gap) else math.inf


def _check_camera(scene: Scene) -> None:
    path, cam = scene.path, scene.camera
    near = cam.near_clip
    farthest = max(math.dist(cam.eye, s.center) + s.radius for s in scene.spheres)
    if near >= farthest:
        raise SceneError(path, "camera.near_clip", f"{near:g} lies beyond every sphere (the farthest surface is "
                                                   f"{farthest:g} from the eye): nothing would be seen")
    forward64, right64 = _frame(cam.eye, cam.look_at, cam.up, np.float64)
    forward32, right32 = _frame(cam.eye, cam.look_at, cam.up, np.float32)
    tolerance = value("frame_error_max")
    turn = _turn(forward32, forward64)
    if turn > tolerance:
        how = ("they round to one float32 point" if math.isinf(turn) else
               f"the view direction rounded to float32 turns by {turn:.3g} rad (limit {_shown('frame_error_max')})")
        raise SceneError(path, "camera.look_at", f"must differ from eye in float32: {how}")
    turn = _turn(right32, right64)
    if turn > tolerance:
        raise SceneError(path, "camera.up", f"nearly parallel to the view direction (look_at - eye) in float32: "
                                            f"the camera frame turns by {turn:.3g} rad (limit "
                                            f"{_shown('frame_error_max')})")
    _check_pixels(scene)


def _check_pixels(scene: Scene) -> None:
    """Rays that float32 resolves: neighbouring pixels apart, every direction a rendered number."""
    path, cam = scene.path, scene.camera
    aspect = cam.width / cam.height
    if cam.type == "orthographic":
        half_w = cam.view_width / 2
        pitch, scale, key = cam.view_width / cam.width, max(max(map(abs, cam.eye)), half_w), "camera.view_width"
    else:
        tangent = math.tan(math.radians(cam.fov) / 2)
        half_w = near_w = cam.near_clip * tangent * (1 if cam.fov_axis == "x" else aspect)
        longest = math.hypot(cam.near_clip, near_w, near_w / aspect)
        if longest > value("length_max"):
            raise SceneError(path, "camera.near_clip", f"the corner pixel's ray direction is {longest:g} long, above "
                                                       f"{_shown('length_max')} (length_max)")
        pitch, scale, key = 2 * half_w / cam.width, longest, "camera.fov"
    if pitch < value("pixel_pitch_min") * scale:
        raise SceneError(path, key, f"neighbouring pixels' rays differ by {pitch / scale:.3g} of the ray, below "
                                    f"{_shown('pixel_pitch_min')} (pixel_pitch_min): float32 rounds them to one ray")


def _check_light(scene: Scene) -> None:
    """The brightest radiance any pixel can get stays within radiance_max (see :data:`LIMITS`)."""
    path = scene.path
    parts: list[tuple[float, str]] = [(max(m.color), f"material.{m.name}.color")
                                      for m in scene.materials.values() if m.type == "flat"]
    for k, light in enumerate(scene.lights):
        if light.type == "point":
            surfaces = [abs(math.dist(light.position, s.center) - s.radius) for s in scene.spheres]
            nearest = min(range(len(surfaces)), key=surfaces.__getitem__)
            if surfaces[nearest] == 0:
                raise SceneError(path, f"light[{k}].position", f"lies on the surface of sphere[{nearest}]: the "
                                                               "irradiance there, intensity / distance^2, is infinite")
            parts.append((max(light.intensity) / surfaces[nearest] ** 2, f"light[{k}].intensity"))
        elif light.type == "directional":
            parts.append((max(light.irradiance), f"light[{k}].irradiance"))
        else:
            parts.append((max(light.radiance), f"light[{k}].radiance"))
    total = sum(v for v, _ in parts)
    if total > value("radiance_max"):
        brightest = max(parts)[1]
        raise SceneError(path, brightest, f"the scene can give a pixel a radiance of {total:.3g}, above "
                                          f"{_shown('radiance_max')} (radiance_max: intensity / distance^2 at the "
                                          "nearest surface, summed over the lights): the reference would overflow")
