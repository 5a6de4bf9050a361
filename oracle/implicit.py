"""Implicit geometry: seed "Geometry / Implicit" (algebraic surfaces, CSG, distance functions).

A field ``f`` maps points ``p`` (..., 3) to values (...); the surface is ``f(p) = 0`` and,
as in the seed's worked example, **inside is** ``f < 0`` (strictly; ``f = 0`` is on the
surface, neither inside nor outside). Fields are plain callables taking and returning
float64 arrays with the point on the last axis.

Signed distance functions (SDFs) follow Inigo Quilez, "distance functions"
(iquilezles.org/articles/distfunctions): every primitive here is *exact* (``|grad f| = 1``
almost everywhere, ``|f|`` is the Euclidean distance to the surface). Operators that only
give a *bound* (``|f| <= distance``, still safe for sphere tracing) say so.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from oracle.vector import normalize

Array = NDArray[np.float64]
Field = Callable[[Array], Array]


def _points(p: ArrayLike, name: str = "p") -> Array:
    a = np.asarray(p, dtype=np.float64)
    if a.ndim == 0 or a.shape[-1] != 3:
        raise ValueError(f"{name}: expected points with 3 components on the last axis, "
                         f"got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: coordinates must be finite")
    return a


def _positive(x: float, name: str, allow_zero: bool = False) -> float:
    v = float(x)
    ok = (v >= 0.0) if allow_zero else (v > 0.0)
    if not (ok and np.isfinite(v)):
        rng = "[0, inf)" if allow_zero else "(0, inf)"
        raise ValueError(f"{name}: must be a finite number in {rng}, got {x!r}")
    return v


# --------------------------------------------------------------------------- basics
def inside(f: Field, p: ArrayLike) -> NDArray[np.bool_]:
    """Inside test, seed "Implicit": a point is inside when ``f(p) < 0``.

    Strict: points with ``f(p) = 0`` lie on the surface and are not inside (the open set
    ``{f < 0}``; see :func:`csg_difference` for what that means at coincident surfaces).

    >>> bool(inside(algebraic_sphere, [3/4, 1/2, 1/4]))
    True
    >>> bool(inside(algebraic_sphere, [1.0, 0.0, 0.0]))
    False
    """
    return np.asarray(f(_points(p))) < 0


# --------------------------------------------------------------------------- algebraic
def algebraic_sphere(p: ArrayLike, r: float = 1.0) -> Array:
    """Algebraic sphere, seed "Implicit": ``f(x, y, z) = x^2 + y^2 + z^2 - r^2``.

    The seed's example (r = 1): ``f(3/4, 1/2, 1/4) = -1/8 < 0``, inside.

    >>> float(algebraic_sphere([3/4, 1/2, 1/4]))
    -0.125
    """
    p = _points(p)
    r = _positive(r, "r")
    return np.sum(p * p, axis=-1) - r * r


def algebraic_torus(p: ArrayLike, R: float = 1.0, r: float = 0.25) -> Array:
    """Algebraic torus, seed "Algebraic Surface": ``(R - sqrt(x^2 + y^2))^2 + z^2 - r^2``.

    The seed's torus lies around the **z axis** (its tube centre circle has radius R in the
    z = 0 plane, tube radius r); compare :func:`sdf_torus`, which follows Quilez around y.
    Negative inside the tube. Requires ``R > 0``, ``r > 0``.

    >>> float(algebraic_torus([1.0, 0.0, 0.0], 1.0, 0.25))
    -0.0625
    """
    p = _points(p)
    R = _positive(R, "R")
    r = _positive(r, "r")
    q = R - np.hypot(p[..., 0], p[..., 1])
    return q * q + p[..., 2] ** 2 - r * r


def algebraic_heart(p: ArrayLike) -> Array:
    """Taubin's heart surface, seed "Algebraic Surface".

    ``(x^2 + 9 y^2 / 4 + z^2 - 1)^3 - x^2 z^3 - 9 y^2 z^3 / 80 = 0``, written as
    ``f = lhs - rhs`` so that the bounded interior (e.g. the origin, ``f = -1``) is
    negative. The surface is not smooth everywhere (it has cusps on the z axis, where the
    gradient vanishes), so it is an implicit function, not a distance.

    >>> float(algebraic_heart([0.0, 0.0, 0.0]))
    -1.0
    """
    p = _points(p)
    x2, y2, z = p[..., 0] ** 2, p[..., 1] ** 2, p[..., 2]
    z3 = z * z * z
    return (x2 + 2.25 * y2 + z * z - 1.0) ** 3 - x2 * z3 - (9.0 / 80.0) * y2 * z3


# --------------------------------------------------------------------------- CSG
def _csg(op: str, a, b, return_operand: bool):
    if callable(a) and callable(b):
        fa, fb = a, b

        def field(p: ArrayLike):
            return _csg(op, fa(p), fb(p), return_operand)

        return field
    if callable(a) or callable(b):
        raise ValueError(f"csg_{op}: a and b must both be fields (callables) or both values")
    va = np.asarray(a, dtype=np.float64)
    vb = np.asarray(b, dtype=np.float64)
    if op == "difference":
        vb = -vb
    if op == "union":
        pick_b = vb < va  # ties (a == b) keep a
        out = np.where(pick_b, vb, va)
    else:  # intersection, difference
        pick_b = vb > va  # ties (a == b, or a == -b for the difference) keep a
        out = np.where(pick_b, vb, va)
    if return_operand:
        return out, pick_b.astype(np.int8)
    return out


def csg_union(a, b, *, return_operand: bool = False):
    """CSG union, seed "Constructive Solid Geometry": ``min(a, b)``.

    ``a`` and ``b`` are field values (arrays, broadcast) or fields (callables; the result
    is then a field). Exact SDFs give an exact SDF outside and a bound inside.

    Tie rule (hard case 17): where ``a == b`` (coincident surfaces) the value is the same
    either way; the *operand* (which surface supplies the normal or material) is ``a``,
    the first argument. ``return_operand=True`` also returns that choice (0 = a, 1 = b).
    """
    return _csg("union", a, b, return_operand)


def csg_intersection(a, b, *, return_operand: bool = False):
    """CSG intersection: ``max(a, b)`` (a bound when a and b are exact SDFs).

    Tie rule as :func:`csg_union`: where ``a == b`` the operand is ``a``.
    """
    return _csg("intersection", a, b, return_operand)


def csg_difference(a, b, *, return_operand: bool = False):
    """CSG difference A minus B: ``max(a, -b)`` = intersection of A with the complement of B.

    A bound when a and b are exact SDFs. Tie rule (hard case 17), for coincident surfaces
    (``a == -b``, e.g. both 0 on a shared face):

    * the value is ``a`` and the operand reported is ``a`` (A's surface and outward normal);
    * classification is strict, ``inside iff max(a, -b) < 0``, i.e. ``a < 0 and b > 0``:
      the result is interior(A) minus closure(B). A point on a face shared by A and B is
      *not* inside the difference;
    * where B's face coincides with A's face from the inside, the field touches 0 on the
      whole face without changing sign (a zero-thickness "skin" that a sphere tracer with
      a hit threshold reports as a surface). The remedy is geometric: let the cutter B
      overshoot A's face by more than the tracer's epsilon.
    """
    return _csg("difference", a, b, return_operand)


def csg_complement(a):
    """Complement (outside becomes inside): ``-a``; a field if ``a`` is a field."""
    if callable(a):
        fa = a
        return lambda p: -np.asarray(fa(p), dtype=np.float64)
    return -np.asarray(a, dtype=np.float64)


# --------------------------------------------------------------------------- smooth CSG
def smooth_union(a: ArrayLike, b: ArrayLike, k: float) -> Array:
    """Polynomial smooth minimum (Quilez, "smooth minimum", quadratic polynomial).

    ``h = max(k - |a - b|, 0) / k``; ``smin = min(a, b) - h^2 k / 4``. Equal to Quilez's
    ``opSmoothUnion``: ``h = clamp(1/2 + (b - a) / (2k), 0, 1)``,
    ``mix(b, a, h) - k h (1 - h)``.

    **k convention**: k is the *blend width* in distance units: the result differs from
    ``min(a, b)`` only where ``|a - b| < k``, by at most ``k / 4`` (at ``a = b``). (Quilez's
    newer normalized form multiplies k by 4 so that k is that maximal deviation.)
    ``smooth_union <= min(a, b)``; ``k = 0`` gives ``min`` exactly. The result is a bound,
    not an exact SDF.
    """
    k = _positive(k, "k", allow_zero=True)
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    m = np.minimum(a, b)
    if k == 0.0:
        return m
    h = np.maximum(k - np.abs(a - b), 0.0) / k
    return m - h * h * k * 0.25


def smooth_intersection(a: ArrayLike, b: ArrayLike, k: float) -> Array:
    """Smooth maximum: ``-smooth_union(-a, -b, k)`` (Quilez's ``opSmoothIntersection``).

    Same k convention as :func:`smooth_union`; ``>= max(a, b)``.
    """
    return -smooth_union(-np.asarray(a, dtype=np.float64), -np.asarray(b, dtype=np.float64), k)


def smooth_difference(a: ArrayLike, b: ArrayLike, k: float) -> Array:
    """Smooth A minus B: ``smooth_intersection(a, -b, k)``.

    Quilez's ``opSmoothSubtraction(d1, d2, k)`` subtracts its *first* argument from the
    second; here, as in :func:`csg_difference`, ``b`` is subtracted from ``a``.
    """
    return smooth_intersection(a, -np.asarray(b, dtype=np.float64), k)


# --------------------------------------------------------------------------- SDFs
def sdf_sphere(p: ArrayLike, r: float = 1.0) -> Array:
    """Sphere SDF (exact), Quilez ``sdSphere``: ``|p| - r``.

    >>> float(sdf_sphere([3.0, 4.0, 0.0], 1.0))
    4.0
    """
    p = _points(p)
    return np.sqrt(np.sum(p * p, axis=-1)) - _positive(r, "r")


def _half_extents(b: ArrayLike, name: str = "half_extents") -> Array:
    b = np.asarray(b, dtype=np.float64)
    if b.shape != (3,) or not np.all(np.isfinite(b)) or np.any(b < 0):
        raise ValueError(f"{name}: expected 3 finite numbers >= 0, got {b!r}")
    return b


def _box(p: Array, b: Array) -> Array:
    q = np.abs(p) - b
    outside = np.sqrt(np.sum(np.maximum(q, 0.0) ** 2, axis=-1))
    return outside + np.minimum(np.max(q, axis=-1), 0.0)


def sdf_box(p: ArrayLike, half_extents: ArrayLike) -> Array:
    """Axis-aligned box SDF (exact), Quilez ``sdBox``, centred at the origin.

    ``q = |p| - b``; ``length(max(q, 0)) + min(max(q.x, q.y, q.z), 0)``.

    >>> float(sdf_box([2.0, 0.0, 0.0], [1.0, 1.0, 1.0]))
    1.0
    """
    return _box(_points(p), _half_extents(half_extents))


def sdf_round_box(p: ArrayLike, half_extents: ArrayLike, r: float) -> Array:
    """Rounded box SDF (exact), Quilez ``sdRoundBox`` (current form).

    ``q = |p| - b + r``; ``length(max(q, 0)) + min(max(q.x, q.y, q.z), 0) - r``: the box
    keeps its outer half extents ``b`` and its edges are rounded with radius r
    (``0 <= r <= min(b)``). (Quilez's older form ``sdBox(p, b) - r`` grows the box by r.)
    """
    b = _half_extents(half_extents)
    r = _positive(r, "r", allow_zero=True)
    if r > np.min(b):
        raise ValueError(f"r: must be in [0, min(half_extents)] = [0, {np.min(b):g}], got {r}")
    return _box(_points(p), b - r) - r


def sdf_torus(p: ArrayLike, R: float = 1.0, r: float = 0.25) -> Array:
    """Torus SDF (exact), Quilez ``sdTorus(p, t = (R, r))``, around the **y axis**.

    ``q = (length(p.xz) - R, p.y)``; ``length(q) - r``. Quilez's torus lies in the
    xz plane (around y), the seed's algebraic torus (:func:`algebraic_torus`) around z.
    On the axis the distance is ``sqrt(R^2 + y^2) - r``.
    """
    p = _points(p)
    R = _positive(R, "R")
    r = _positive(r, "r")
    qx = np.hypot(p[..., 0], p[..., 2]) - R
    return np.hypot(qx, p[..., 1]) - r


def sdf_plane(p: ArrayLike, n: ArrayLike, h: float = 0.0) -> Array:
    """Plane SDF (exact), Quilez ``sdPlane``: ``dot(p, n) + h`` with n a unit normal.

    n is normalized here (Quilez requires it normalized; a zero n raises). The plane is
    ``{p : p . n = -h}``; the half space the normal points into is outside (positive).
    """
    p = _points(p)
    n = normalize(np.asarray(n, dtype=np.float64).reshape(3))
    return p @ n + float(h)


def sdf_capsule(p: ArrayLike, a: ArrayLike, b: ArrayLike, r: float) -> Array:
    """Capsule (segment a-b swept by a sphere of radius r) SDF (exact), Quilez ``sdCapsule``.

    ``h = clamp(dot(p - a, b - a) / dot(b - a, b - a), 0, 1)``; ``|p - a - h (b - a)| - r``.
    A degenerate segment (a = b) is a sphere (h = 0) instead of Quilez's 0/0.
    """
    p = _points(p)
    a = _points(np.asarray(a, dtype=np.float64).reshape(3), "a")
    b = _points(np.asarray(b, dtype=np.float64).reshape(3), "b")
    r = _positive(r, "r")
    pa, ba = p - a, b - a
    bb = float(ba @ ba)
    h = np.zeros(p.shape[:-1]) if bb == 0.0 else np.clip((pa @ ba) / bb, 0.0, 1.0)
    d = pa - h[..., None] * ba
    return np.sqrt(np.sum(d * d, axis=-1)) - r


# --------------------------------------------------------------------------- normals
def gradient_normal(f: Field, p: ArrayLike, eps: float = 1e-5) -> Array:
    """Surface normal from the field gradient by central differences, normalized.

    ``n = normalize((f(p + e_x) - f(p - e_x), f(p + e_y) - f(p - e_y),
    f(p + e_z) - f(p - e_z)) / (2 eps))``: the gradient points to increasing f, i.e.
    outward (inside is f < 0). Raises ``ValueError`` where the gradient vanishes
    (e.g. the heart's cusps): there is no normal there.
    """
    p = _points(p)
    eps = _positive(eps, "eps")
    offsets = np.concatenate([np.eye(3), -np.eye(3)]) * eps  # (6, 3)
    pts = p[None, ...] + offsets.reshape((6,) + (1,) * (p.ndim - 1) + (3,))
    v = np.asarray(f(pts), dtype=np.float64)
    g = np.moveaxis(v[:3] - v[3:], 0, -1) / (2.0 * eps)
    try:
        return normalize(g)
    except ValueError as exc:
        raise ValueError(f"gradient_normal: the field gradient vanishes at some p ({exc})") from exc


# --------------------------------------------------------------------------- tracing
def sphere_trace(
    f: Field,
    origin: ArrayLike,
    direction: ArrayLike,
    lipschitz: float = 1.0,
    max_steps: int = 256,
    eps: float = 1e-6,
    t_max: float = 100.0,
) -> tuple[Array, NDArray[np.bool_], NDArray[np.int64]]:
    """Sphere tracing (Hart 1996, "Sphere tracing", Fig. 1), vectorized over rays.

    Not in the seed (it only says implicit surfaces are "good for ray-to-surface
    intersection"). Along ``r(t) = o + t d`` (d normalized here), starting at t = 0:
    ``d_i = f(r(t_i))``; a hit when ``d_i < eps``; else ``t_{i+1} = t_i + d_i / lambda``.
    With ``lambda`` a Lipschitz bound of f (``|f(x) - f(y)| <= lambda |x - y|``) the step
    never passes the surface; for an exact SDF ``lambda = 1``. A field like
    ``sdf + A sin(k x)`` needs ``lambda = 1 + A k`` (hard case 16), else it oversteps.

    Returns ``(t, hit, steps)``: t is the hit distance along the unit direction (``inf`` for
    misses: t exceeded ``t_max`` or ``max_steps`` ran out), ``steps`` the number of field
    evaluations per ray. A ray starting inside (``f(o) < eps``) hits at t = 0.
    """
    o = _points(origin, "origin")
    d = normalize(_points(direction, "direction"))
    o, d = np.broadcast_arrays(o, d)
    lam = _positive(lipschitz, "lipschitz")
    eps = _positive(eps, "eps")
    t_max = _positive(t_max, "t_max")
    if int(max_steps) < 1:
        raise ValueError(f"max_steps: must be an integer >= 1, got {max_steps!r}")
    shape = o.shape[:-1]
    o2, d2 = o.reshape(-1, 3), d.reshape(-1, 3)
    n = o2.shape[0]
    t = np.zeros(n)
    hit = np.zeros(n, dtype=bool)
    steps = np.zeros(n, dtype=np.int64)
    active = np.arange(n)
    for _ in range(int(max_steps)):
        if active.size == 0:
            break
        dist = np.asarray(f(o2[active] + t[active, None] * d2[active]), dtype=np.float64)
        steps[active] += 1
        if not np.all(np.isfinite(dist)):
            raise ValueError("sphere_trace: the field returned a non-finite value")
        done = dist < eps
        hit[active[done]] = True
        go = active[~done]
        t[go] += dist[~done] / lam
        active = go[t[go] <= t_max]
    t = np.where(hit, t, np.inf)
    return t.reshape(shape), hit.reshape(shape), steps.reshape(shape)


# --------------------------------------------------------------------------- meshing
def marching_cubes(
    f: Field,
    bounds: ArrayLike,
    resolution: int | tuple[int, int, int] = 64,
) -> tuple[Array, NDArray[np.int64], Array]:
    """Triangle mesh of ``f = 0`` by marching cubes (skimage.measure.marching_cubes, Lewiner).

    Not in the seed; for renderers that only take meshes (docs/CONVENTIONS.md, "Implicit geometry"). ``f`` is sampled on
    a regular grid of ``resolution`` points per axis (int or 3 ints, >= 2) spanning
    ``bounds = ((xmin, ymin, zmin), (xmax, ymax, zmax))``, grid points included.

    Returns ``(vertices (V, 3) world coordinates, faces (F, 3), normals (V, 3))``. Faces are
    counterclockwise seen from outside (``cross(v1 - v0, v2 - v0)`` points to ``f > 0``),
    and vertex normals (skimage's, from the sampled gradient) point outward. Vertices are
    linear interpolants on grid edges: ``|f(v)|`` is of the order of the grid spacing
    squared times f's curvature, not zero.
    """
    from skimage import measure  # local: importing skimage is slow

    bnd = np.asarray(bounds, dtype=np.float64)
    if bnd.shape != (2, 3) or not np.all(np.isfinite(bnd)) or np.any(bnd[1] <= bnd[0]):
        raise ValueError(f"bounds: expected ((xmin, ymin, zmin), (xmax, ymax, zmax)) with "
                         f"min < max, got {bounds!r}")
    res = np.broadcast_to(np.asarray(resolution), (3,))
    if not np.all(np.equal(np.mod(res, 1), 0)) or np.any(res < 2):
        raise ValueError(f"resolution: expected an int >= 2 (or 3 of them), got {resolution!r}")
    res = res.astype(int)
    axes = [np.linspace(bnd[0, i], bnd[1, i], res[i]) for i in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
    vol = np.asarray(f(grid), dtype=np.float64)
    if vol.shape != tuple(res):
        raise ValueError(f"f: expected values of shape {tuple(res)} on the grid, got {vol.shape}")
    if not np.all(np.isfinite(vol)):
        raise ValueError("f: the field is not finite on the grid")
    if not (vol.min() < 0.0 < vol.max()):
        raise ValueError("bounds: the surface f = 0 does not cross the sampled grid "
                         f"(f in [{vol.min():g}, {vol.max():g}])")
    spacing = tuple((bnd[1] - bnd[0]) / (res - 1))
    # skimage 0.2x with gradient_direction="descent" orders faces so that their geometric
    # normals point to the larger values (f > 0, outside) and returns vertex normals that
    # point to the smaller ones. Both are checked against the field below instead of
    # being trusted.
    verts, faces, normals, _ = measure.marching_cubes(
        vol, level=0.0, spacing=spacing, gradient_direction="descent"
    )
    verts = verts + bnd[0]
    faces = faces.astype(np.int64)
    tri = verts[faces]
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    # Orientation vote: does f increase along the face normals at the face centroids?
    c = tri.mean(axis=1)
    h = 0.25 * min(spacing)
    unit = fn / np.maximum(np.linalg.norm(fn, axis=-1, keepdims=True), 1e-300)
    s = np.asarray(f(c + h * unit), dtype=np.float64) - np.asarray(f(c - h * unit))
    if np.sum(s > 0) < np.sum(s < 0):
        faces, fn = faces[:, ::-1].copy(), -fn
    # Vertex normals: skimage's (sampled-gradient) directions, signed to agree with the
    # outward face normals around each vertex.
    acc = np.zeros_like(verts)
    for j in range(3):
        np.add.at(acc, faces[:, j], fn)
    flip = np.sum(acc * normals, axis=-1) < 0
    normals = np.where(flip[:, None], -normals, normals).astype(np.float64)
    return verts, faces, normals
