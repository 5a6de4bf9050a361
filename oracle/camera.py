"""Viewing: view, orthographic and perspective projection, viewport, clipping.

Seed section "Viewing transformation" (model, view, projection; then "Screen").

Conventions (docs/CONVENTIONS.md): right-handed, the camera at the origin looking down -z with +y
up. ``orthographic`` and ``persp_to_ortho`` take the seed's signed plane positions
``0 > n > f``. ``perspective`` takes positive distances and returns the seed's
``M_ortho @ M_persp->ortho`` times -1, the same projective map but with clip
``w = -z_eye > 0``, so homogeneous clipping works. NDC z is +1 at near, -1 at far.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from oracle.transform import compose, translate
from oracle.vector import cross, normalize

Array = NDArray[np.float64]


def _point3(x: ArrayLike, name: str) -> Array:
    a = np.asarray(x, dtype=np.float64).reshape(-1)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: expected 3 finite numbers, got {x!r}")
    return a


def view_matrix(eye: ArrayLike, gaze: ArrayLike, up: ArrayLike) -> Array:
    """The view (camera) transformation, seed "View / Camera transformation".

    ``M_view = R_view T_view``: translate e to the origin, then rotate g to -z, t to +y and
    g x t to +x. The rows of ``R_view`` are ``g x t``, ``t``, ``-g`` (the transpose of the
    seed's ``R_view^-1``). The seed assumes ``t`` perpendicular to ``g``; here ``t`` is
    re-orthogonalized (``t' = (g x t) x g``), as gluLookAt does.

    Raises ``ValueError`` when ``gaze`` has zero length or is parallel to ``up``
    (hard case 8).
    """
    e = _point3(eye, "eye")
    g = _point3(gaze, "gaze")
    t = _point3(up, "up")
    if np.linalg.norm(g) < 1e-12:
        raise ValueError("view_matrix: gaze must have nonzero length")
    if np.linalg.norm(t) < 1e-12:
        raise ValueError("view_matrix: up must have nonzero length")
    g = normalize(g)
    gxt = cross(g, normalize(t))
    if np.linalg.norm(gxt) < 1e-9:
        raise ValueError("view_matrix: up must not be parallel to the gaze direction")
    u = normalize(gxt)
    v = cross(u, g)
    r = np.eye(4)
    r[0, :3], r[1, :3], r[2, :3] = u, v, -g
    return r @ translate(-e[0], -e[1], -e[2])


def look_at(eye: ArrayLike, target: ArrayLike, up: ArrayLike) -> Array:
    """View matrix from an eye point and a target point, seed "View / Camera transformation"
    with ``g = target - e``: ``view_matrix(e, target - e, t)``; equal to gluLookAt /
    glm::lookAtRH (tested against PyGLM)."""
    e = _point3(eye, "eye")
    return view_matrix(e, _point3(target, "target") - e, up)


def orthographic(l: float, r: float, b: float, t: float, n: float, f: float) -> Array:
    """Orthographic projection, seed "Orthographic projection": ``M_ortho = scale @ translate``.

    Maps the cuboid ``[l, r] x [b, t] x [f, n]`` to ``[-1, 1]^3`` with ``z = n -> +1`` and
    ``z = f -> -1``. ``n`` and ``f`` are the signed z of the planes, ``0 > n > f`` for a
    camera looking down -z (any ``n != f`` is accepted: the seed's formula is general).
    """
    if r == l or t == b or n == f:
        raise ValueError(f"orthographic: need l != r, b != t, n != f, got {(l, r, b, t, n, f)}")
    s = np.diag([2.0 / (r - l), 2.0 / (t - b), 2.0 / (n - f), 1.0])
    return s @ translate(-(r + l) / 2.0, -(t + b) / 2.0, -(n + f) / 2.0)


def persp_to_ortho(n: float, f: float) -> Array:
    """Squish the frustum into a cuboid, seed "Perspective projection, step 1".

    ``[[n, 0, 0, 0], [0, n, 0, 0], [0, 0, n + f, -n f], [0, 0, 1, 0]]``, from the boundary
    conditions that points on the near plane do not move and the far plane's z does not
    change (``A n + B = n^2``, ``A f + B = f^2``). The seed's worked boundary conditions:

    >>> from oracle.transform import apply
    >>> m = persp_to_ortho(-1.0, -10.0)
    >>> apply(m, [0.3, 0.2, -1.0]).tolist()   # on the near plane: unchanged
    [0.3, 0.2, -1.0]
    >>> float(apply(m, [0.0, 0.0, -10.0])[2])  # on the far plane: z unchanged
    -10.0
    """
    if n == 0 or n == f:
        raise ValueError(f"persp_to_ortho: need n != 0 and n != f, got n={n}, f={f}")
    return np.array(
        [[n, 0, 0, 0], [0, n, 0, 0], [0, 0, n + f, -n * f], [0, 0, 1, 0]], dtype=np.float64
    )


def frustum_extent(fov_y: float, aspect: float, near: float) -> tuple[float, float]:
    """Half extents (r, t) of the near plane: ``tan(fovY/2) = t/|n|``, ``aspect = r/t``.

    Seed "Choose the near plane" (symmetric: ``l = -r``, ``b = -t``).
    """
    t = math.tan(fov_y / 2.0) * abs(near)
    return aspect * t, t


def _check_perspective(fov_y: float, aspect: float, near: float, far: float) -> None:
    if not (0.0 < fov_y < math.pi):
        raise ValueError(f"perspective: fov_y must be in (0, pi) radians, got {fov_y!r}")
    if not (aspect > 0.0 and math.isfinite(aspect)):
        raise ValueError(f"perspective: aspect must be a positive finite number, got {aspect!r}")
    if not (near > 0.0 and far > near and math.isfinite(far)):
        raise ValueError(
            f"perspective: need 0 < near < far < inf (distances), got near={near!r}, far={far!r}"
        )


def perspective(fov_y: float, aspect: float, near: float, far: float) -> Array:
    """Perspective projection from fovY and aspect, seed "Perspective projection".

    ``M_persp = M_ortho M_persp->ortho`` with ``n = -near``, ``f = -far`` and the near
    plane from :func:`frustum_extent`, multiplied by -1: a homogeneous matrix and its
    negative are the same projective map, and the negation makes clip ``w = -z_eye``
    positive for visible points (hard case 3). NDC z is +1 at near and -1 at far;
    ``diag(1, 1, -1, 1) @ perspective(...)`` equals OpenGL's glm::perspectiveRH_NO.

    ``fov_y`` in radians, ``near`` and ``far`` positive distances.
    """
    _check_perspective(fov_y, aspect, near, far)
    n, f = -float(near), -float(far)
    r, t = frustum_extent(fov_y, aspect, n)
    return -compose(orthographic(-r, r, -t, t, n, f), persp_to_ortho(n, f))


def viewport(width: int, height: int) -> Array:
    """Viewport transform, seed "Screen": ``[-1, 1]^2 -> [0, width] x [0, height]``.

    ``[[w/2, 0, 0, w/2], [0, h/2, 0, h/2], [0, 0, 1, 0], [0, 0, 0, 1]]``: y up, origin at
    the bottom-left corner, pixel (x, y) centered at (x + 0.5, y + 0.5). z passes through.
    """
    if width <= 0 or height <= 0:
        raise ValueError(f"viewport: width and height must be positive, got {width}x{height}")
    w, h = float(width), float(height)
    return np.array(
        [[w / 2, 0, 0, w / 2], [0, h / 2, 0, h / 2], [0, 0, 1, 0], [0, 0, 0, 1]], dtype=np.float64
    )


def window_depth(z_ndc: ArrayLike) -> Array:
    """Window depth ``d = (1 - z_ndc) / 2`` in [0, 1], small = closer.

    The seed's z-buffer stores "small z -> closer"; with NDC z = +1 at near this is the
    same number as OpenGL's default window depth (glDepthRange(0, 1)).
    """
    return (1.0 - np.asarray(z_ndc, dtype=np.float64)) / 2.0


# --------------------------------------------------------------------------- clipping
#: Clip planes as (a, b, c, d): a point is inside when a x + b y + c z + d w >= 0.
NEAR_PLANE = np.array([0.0, 0.0, -1.0, 1.0])  # z_ndc <= 1  <=>  w - z >= 0
FAR_PLANE = np.array([0.0, 0.0, 1.0, 1.0])  # z_ndc >= -1 <=>  w + z >= 0


def guard_band_planes(guard: float) -> list[NDArray[np.float64]]:
    """The four planes ``|x|, |y| <= guard * w`` of a guard band around the screen.

    Not in the seed: GPUs clip only far outside the viewport (a guard band) so that fixed-
    point screen coordinates stay in range (D3D11 section 15.3 "Guard band"); the oracle
    does the same so its int64 edge functions stay exact."""
    return [
        np.array([-1.0, 0.0, 0.0, guard]),
        np.array([1.0, 0.0, 0.0, guard]),
        np.array([0.0, -1.0, 0.0, guard]),
        np.array([0.0, 1.0, 0.0, guard]),
    ]


def clip_polygon(
    clip: ArrayLike, weights: ArrayLike, plane: ArrayLike
) -> tuple[Array, Array]:
    """Clip a convex polygon against one plane in homogeneous space (Sutherland-Hodgman).

    Not in the seed (it stops at the canonical cube); OpenGL 4.6 section 13.7 ("Primitive
    clipping"): clipping happens in clip coordinates, before the divide, and an attribute
    of a new vertex is ``t a_1 + (1 - t) a_2`` with the same t as its position.

    ``clip`` is (k, 4) clip-space vertices, ``weights`` (k, m) the vertices' weights on
    the original triangle's vertices (carried along so any attribute can be rebuilt).
    Returns the clipped polygon's (clip, weights); empty when fully outside.
    """
    p = np.asarray(clip, dtype=np.float64)
    wts = np.asarray(weights, dtype=np.float64)
    d = p @ np.asarray(plane, dtype=np.float64)
    out_p: list[Array] = []
    out_w: list[Array] = []
    k = len(p)
    for i in range(k):
        j = (i + 1) % k
        if d[i] >= 0:
            out_p.append(p[i])
            out_w.append(wts[i])
        if (d[i] >= 0) != (d[j] >= 0):
            t = d[i] / (d[i] - d[j])
            out_p.append(p[i] + t * (p[j] - p[i]))
            out_w.append(wts[i] + t * (wts[j] - wts[i]))
    if len(out_p) < 3:
        return np.zeros((0, 4)), np.zeros((0, wts.shape[1]))
    return np.array(out_p), np.array(out_w)


def clip_triangle(
    clip: ArrayLike, planes: list[NDArray[np.float64]] | None = None
) -> list[tuple[Array, Array]]:
    """Clip one clip-space triangle against planes; return its fan of triangles.

    Each result is ``(clip (3, 4), weights (3, 3))`` where ``weights`` are the new
    vertices' barycentric weights on the input triangle (rows sum to 1). Default planes:
    the near plane only (OpenGL 4.6 section 13.7: clip before the divide, so a triangle behind
    or straddling the eye renders correctly). A triangle wholly inside comes back unchanged with identity weights.
    """
    c = np.asarray(clip, dtype=np.float64).reshape(3, 4)
    planes = [NEAR_PLANE] if planes is None else planes
    poly, wts = c, np.eye(3)
    for plane in planes:
        d = poly @ plane
        if np.all(d >= 0):
            continue
        poly, wts = clip_polygon(poly, wts, plane)
        if len(poly) == 0:
            return []
    return [
        (poly[[0, i, i + 1]], wts[[0, i, i + 1]]) for i in range(1, len(poly) - 1)
    ]


DEPTH_FORMATS = ("float64", "float32", "float32_reversed", "unorm24", "unorm16")


def store_depth(d: ArrayLike, fmt: str = "float64") -> Array:
    """Window depth as a depth buffer of format ``fmt`` would store it, for comparisons.

    Not in the seed ("z always positive, small z closer"); the formats GPUs offer:
    ``float32`` (D32F), ``float32_reversed`` (reversed-Z: store ``1 - d`` in D32F, so the
    floats' density near 0 serves the far range), ``unorm24`` / ``unorm16`` (fixed point,
    round to nearest: Vulkan 1.3 section 3.9.3). Returned as float64 in the same ordering
    as d (reversed values are mapped back with ``1 - x`` after rounding).
    """
    x = np.asarray(d, dtype=np.float64)
    if fmt == "float64":
        return x.copy()
    if fmt == "float32":
        return x.astype(np.float32).astype(np.float64)
    if fmt == "float32_reversed":
        return 1.0 - (1.0 - x).astype(np.float32).astype(np.float64)
    if fmt in ("unorm24", "unorm16"):
        n = float(2 ** int(fmt[5:]) - 1)
        return np.round(np.clip(x, 0.0, 1.0) * n) / n
    raise ValueError(f"store_depth: fmt must be one of {', '.join(DEPTH_FORMATS)}, got {fmt!r}")
