"""Camera model: a scene's camera -> one float32 ray per pixel centre.

The lecture's perspective camera: the ray of pixel (row, col) starts at the eye
and its direction ``d`` runs from the eye to the pixel's centre on the image
plane, ``near_clip`` in front of the eye. ``d`` is not normalized, so the image
plane is at ``t_param = 1`` and primary rays search ``[1, inf)``: what lies
between the eye and the image plane is not seen. Mitsuba's ``perspective``
sensor with the same ``near_clip`` starts its rays on that plane, so both sides
mean the same thing (``tests/test_rays.py`` checks the directions against it).

Frame: ``forward = normalize(look_at - eye)``, ``right = normalize(forward x
up)``, ``up' = right x forward``. Pixel (0, 0) is top-left; columns run along
``right``, rows against ``up'``. ``fov`` is the full angle along ``fov_axis``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from harness.records import Query
from harness.scene import Camera

PRIMARY_T_MIN = 1.0
"""Primary rays start at the image plane (``t_param = 1``)."""


@dataclass(frozen=True)
class Rays:
    """``origins`` and ``directions``: float32 (N, 3), world space, row-major pixels."""

    origins: np.ndarray
    directions: np.ndarray
    t_min: float
    t_max: float

    def __len__(self) -> int:
        return len(self.origins)

    def against(self, centers: np.ndarray, radii: np.ndarray) -> Query:
        """These rays against the spheres ``centers``, ``radii``, over ``[t_min, t_max]``."""
        return Query(self.origins, self.directions, centers, radii, self.t_min, self.t_max)


def camera_frame(camera: Camera) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(forward, right, up) unit vectors of the camera, float64."""
    eye, look_at, up = (np.asarray(v, dtype=np.float64) for v in (camera.eye, camera.look_at, camera.up))
    forward = look_at - eye
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, up)
    right /= np.linalg.norm(right)
    return forward, right, np.cross(right, forward)


def image_plane_half_extent(camera: Camera) -> tuple[float, float]:
    """Half width and half height of the image plane at distance ``near_clip``."""
    aspect = camera.width / camera.height
    if camera.type == "orthographic":
        return camera.view_width / 2, camera.view_width / 2 / aspect
    half = camera.near_clip * np.tan(np.radians(camera.fov) / 2)
    if camera.fov_axis == "x":
        return half, half / aspect
    return half * aspect, half


RAYS_BLOCK = 1 << 18
"""Pixels whose rays are computed at a time."""


def primary_rays(camera: Camera, rows: slice | None = None) -> Rays:
    """One ray through each pixel centre (see :func:`rays_through`); ``rows``: of those image rows only
    (default: all), the same bits as those rows of the whole image's rays."""
    return rays_through(camera, _centres(camera), rows)


def primary_rays_at(camera: Camera, pixels: np.ndarray) -> Rays:
    """The rays of :func:`primary_rays` of the pixels ``pixels`` (row-major indices), the same bits."""
    pixels = np.asarray(pixels, dtype=np.int64)
    return _rays_at(camera, _centres(camera), (pixels[s:s + RAYS_BLOCK] for s in range(0, len(pixels), RAYS_BLOCK)),
                    len(pixels))


def _centres(camera: Camera) -> np.ndarray:
    return np.broadcast_to(np.array([0.5, 0.5]), (camera.width * camera.height, 2))  # no copy per pixel


def rays_through(camera: Camera, pixel_offsets: np.ndarray, rows: slice | None = None) -> Rays:
    """One ray per pixel, through ``pixel_offsets`` (N = width * height rows of
    (x, y) in [0, 1) within the pixel, row-major pixels; 0.5 is the centre),
    computed in float64 and rounded to float32. ``rows``: the rays of those image rows only (default: all).

    Orthographic: the ray of a pixel starts beside the eye, at the pixel's offset
    in the camera plane, with ``d = near_clip * forward``, so that here too the
    image plane is at ``t_param = 1``."""
    first, stop = (0, camera.height) if rows is None else rows.indices(camera.height)[:2]
    first, stop = first * camera.width, stop * camera.width
    pixel_blocks = (np.arange(start, min(start + RAYS_BLOCK, stop)) for start in range(first, stop, RAYS_BLOCK))
    return _rays_at(camera, pixel_offsets, pixel_blocks, stop - first)


def _rays_at(camera: Camera, pixel_offsets: np.ndarray, pixel_blocks, count: int) -> Rays:
    """The rays of :func:`rays_through` of the pixels of ``pixel_blocks`` (arrays of row-major indices,
    ``count`` in all), in that order."""
    forward, right, up = camera_frame(camera)
    half_w, half_h = image_plane_half_extent(camera)
    eye = np.asarray(camera.eye, dtype=np.float64)
    origins, directions = np.empty((count, 3), dtype=np.float32), np.empty((count, 3), dtype=np.float32)
    # Block by block: the float64 temporaries (about 100 bytes a pixel) stay the size of a block; every value
    # is elementwise, so the rays are the same bits as in one pass.
    done = 0
    for pixel in pixel_blocks:
        row, col = np.divmod(pixel, camera.width)
        x = (col + pixel_offsets[pixel, 0]) / camera.width
        y = (row + pixel_offsets[pixel, 1]) / camera.height
        u = (2 * x - 1) * half_w
        v = (1 - 2 * y) * half_h
        offsets = u[:, None] * right + v[:, None] * up
        out = slice(done, done + len(pixel))
        if camera.type == "orthographic":
            origins[out] = eye + offsets
            directions[out] = camera.near_clip * forward
        else:
            directions[out] = camera.near_clip * forward + offsets
            origins[out] = eye
        done += len(pixel)
    return Rays(origins, directions, PRIMARY_T_MIN, np.inf)
