"""Ray Tracing in One Weekend, v4: ``sphere::hit`` and ``hittable_list::hit``, as a plugin intersector.

Source
    Peter Shirley, Trevor David Black, Steve Hollasch, *Ray Tracing in One Weekend*, v4 code,
    repository RayTracing/raytracing.github.io, branch ``dev`` (the v4 line), commit
    d3e5bf95bd10414f840b184e4f57e52e4c54a493 (2024-03-25; ``sphere.h`` last changed there by
    9f0234b029a61410aa1d26cd43b3a0ca418cf5e4):

    - ``src/InOneWeekend/sphere.h``: ``sphere::sphere`` (the constructor, ``radius(fmax(0,radius))``)
      and ``sphere::hit``;
    - ``src/InOneWeekend/hittable_list.h``: ``hittable_list::hit`` (the closest-hit loop);
    - ``src/InOneWeekend/interval.h``: ``interval::surrounds`` (``min < x && x < max``, strict).

    The ``release`` branch at the same time (94b510c2, v4.0.0-alpha.2) still has the older
    ``oc = origin - center``, ``half_b`` form; the v4 form ported here (``oc = center - origin``,
    ``h = dot(d, oc)``, roots ``(h -+ sqrt(h*h - a*c)) / a``) is the one the v4 book prints.

The routine, per sphere, all in double (``double`` / ``auto`` of ``double``)::

    oc = center - origin;  a = |d|^2;  h = dot(d, oc);  c = |oc|^2 - radius^2
    disc = h*h - a*c;  if (disc < 0) miss
    root = (h - sqrt(disc)) / a;  if (!ray_t.surrounds(root)) root = (h + sqrt(disc)) / a
    if (!ray_t.surrounds(root)) miss;  else hit at root

and ``hittable_list::hit`` calls every object in list order with ``interval(ray_t.min,
closest_so_far)``, ``closest_so_far`` starting at ``ray_t.max`` and becoming each accepted ``t``.

What was adapted, and why
    - Vectorized over rays with numpy; the loop over the spheres stays, in list order, with the
      per-ray closest-so-far passed as the next sphere's interval max, exactly as
      ``hittable_list::hit`` does (brute force: the book's first volume has no BVH).
    - The contract's ``tmin``/``tmax`` are ``ray_t = interval(tmin, tmax)``. (The book's camera
      passes ``interval(0.001, infinity)``; that is the caller's choice, here the harness's.)
      Because ``surrounds`` is strict, a root exactly at ``tmin`` or ``tmax`` is not a hit.
    - Exact tie between two spheres: the next sphere's root must be ``< closest_so_far``
      (strict), so the earlier sphere in the list (lower index) keeps the hit.
    - Inputs are float32 and are widened exactly to float64 (``vec3``/``point3`` are double).
      ``vec3::length_squared`` and ``dot`` sum left to right, ``(x*x' + y*y') + z*z'``, each
      product rounded (no FMA contraction: the default x86-64 build).
    - The constructor clamps the radius with ``fmax(0, radius)``: a negative radius becomes a
      zero-radius sphere, and so does a NaN radius (``fmax`` returns the non-NaN operand),
      mirrored with ``np.fmax``. ``hit`` has no ``radius > 0`` test, so a ray aimed through the
      centre of a zero-radius sphere hits it there whenever ``h*h - a*c`` rounds to >= 0 (the
      stiff ``invalid`` family's zero-radius kind shows it). There is no other validation: NaN/inf
      inputs fall through the comparisons (``disc < 0`` and ``surrounds`` are false for NaN, so NaN roots miss).
    - Only ``t`` and the sphere index are returned; the hit record's point and normal are the
      harness's business. A miss is ``t = inf``, index ``-1``.
"""

from __future__ import annotations

import numpy as np

PRECISION = "f64"
EXPECTED = "pass"
WHY = ("Sound float64 code: the textbook discriminant h*h - a*c cancels only near silhouettes and for "
       "spheres millions of radii away, which float64's precision absorbs on the shipped scenes, and "
       "both roots are tried, so rays from inside a sphere find the far root.")
EXPECTED_STIFF = "pass"
"""The verdict of ``harness stiff`` (every family): every required float64 envelope: its first errors, at
distance/radius 1e5 and 1e7 and radius 1e-5, lie beyond them."""
SOURCE = ("RayTracing/raytracing.github.io, src/InOneWeekend/sphere.h (sphere::hit) + hittable_list.h "
          "(hittable_list::hit) + interval.h (surrounds), commit d3e5bf95bd10414f840b184e4f57e52e4c54a493 "
          "(branch dev, v4)")


def _dot(u, v):
    # vec3.h: u.e[0]*v.e[0] + u.e[1]*v.e[1] + u.e[2]*v.e[2], evaluated left to right.
    return u[:, 0] * v[:, 0] + u[:, 1] * v[:, 1] + u[:, 2] * v[:, 2]


def intersect(origins, directions, centers, radii, tmin, tmax):
    """The contract of ``harness run --intersector``; see the module docstring."""
    origin = np.asarray(origins, dtype=np.float32).astype(np.float64)
    direction = np.asarray(directions, dtype=np.float32).astype(np.float64)
    center_all = np.asarray(centers, dtype=np.float32).astype(np.float64).reshape(-1, 3)
    # sphere::sphere: radius(fmax(0, radius)).
    radius_all = np.fmax(0.0, np.asarray(radii, dtype=np.float32).astype(np.float64).reshape(-1))
    n = len(origin)
    ray_min = float(tmin)
    closest_so_far = np.full(n, float(tmax), dtype=np.float64)   # auto closest_so_far = ray_t.max
    index = np.full(n, -1, dtype=np.int64)
    a = _dot(direction, direction)                                # r.direction().length_squared()
    with np.errstate(invalid="ignore", over="ignore", divide="ignore", under="ignore"):
        for k in range(len(radius_all)):
            radius = radius_all[k]
            oc = center_all[k][None, :] - origin                  # vec3 oc = center - r.origin()
            h = _dot(direction, oc)                               # dot(r.direction(), oc)
            c = _dot(oc, oc) - radius * radius                    # oc.length_squared() - radius*radius
            discriminant = h * h - a * c
            considered = ~(discriminant < 0)                      # if (discriminant < 0) return false
            sqrtd = np.sqrt(discriminant)
            # interval(ray_t.min, closest_so_far).surrounds(root): min < root && root < max
            near = (h - sqrtd) / a
            near_ok = (ray_min < near) & (near < closest_so_far)
            far = (h + sqrtd) / a
            far_ok = (ray_min < far) & (far < closest_so_far)
            hit = considered & (near_ok | far_ok)
            root = np.where(near_ok, near, far)
            closest_so_far[hit] = root[hit]                       # closest_so_far = temp_rec.t
            index[hit] = k
    t = np.where(index >= 0, closest_so_far, np.inf)
    return t, index
