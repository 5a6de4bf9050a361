"""Interpolation across triangles: seed "Barycentric coordinates".

``(x, y) = alpha A + beta B + gamma C`` with ``alpha + beta + gamma = 1``; any vertex
attribute V interpolates as ``V = alpha V_A + beta V_B + gamma V_C``. Barycentrics are not
invariant under projection (seed), so attributes of a projected triangle are
interpolated perspective-correctly (OpenGL 4.6 section 14.6.1, equation 14.9).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]


def _pts(x: ArrayLike, name: str) -> Array:
    a = np.asarray(x, dtype=np.float64)
    if a.shape[-1] != 2:
        raise ValueError(f"{name}: expected 2-D points on the last axis, got shape {a.shape}")
    return a


def barycentric(
    p: ArrayLike, a: ArrayLike, b: ArrayLike, c: ArrayLike
) -> tuple[Array, Array, Array]:
    """Barycentric coordinates of p in triangle ABC, seed "The general formula".

    ``alpha = (-(x - x_B)(y_C - y_B) + (y - y_B)(x_C - x_B))
    / (-(x_A - x_B)(y_C - y_B) + (y_A - y_B)(x_C - x_B))``, beta likewise with
    (C, A), ``gamma = 1 - alpha - beta``. Raises ``ValueError`` for a degenerate
    (zero-area) triangle instead of returning NaN (hard case 2).

    >>> [round(float(v), 6) for v in barycentric([1, 1], [0, 0], [3, 0], [0, 3])]
    [0.333333, 0.333333, 0.333333]
    """
    p, a, b, c = _pts(p, "p"), _pts(a, "a"), _pts(b, "b"), _pts(c, "c")
    x, y = p[..., 0], p[..., 1]
    xa, ya, xb, yb, xc, yc = a[..., 0], a[..., 1], b[..., 0], b[..., 1], c[..., 0], c[..., 1]
    den_a = -(xa - xb) * (yc - yb) + (ya - yb) * (xc - xb)
    den_b = -(xb - xc) * (ya - yc) + (yb - yc) * (xa - xc)
    if np.any(den_a == 0) or np.any(den_b == 0):
        raise ValueError("barycentric: the triangle has zero area")
    alpha = (-(x - xb) * (yc - yb) + (y - yb) * (xc - xb)) / den_a
    beta = (-(x - xc) * (ya - yc) + (y - yc) * (xa - xc)) / den_b
    return alpha, beta, 1.0 - alpha - beta


def triangle_area(a: ArrayLike, b: ArrayLike, c: ArrayLike) -> Array:
    """Signed area of a 2-D triangle, ``((B - A) x (C - A)) / 2`` (positive when CCW): the
    areas A_alpha, A_beta, A_gamma of the seed's "Geometric viewpoint - proportional area"."""
    a, b, c = _pts(a, "a"), _pts(b, "b"), _pts(c, "c")
    return 0.5 * ((b[..., 0] - a[..., 0]) * (c[..., 1] - a[..., 1])
                  - (b[..., 1] - a[..., 1]) * (c[..., 0] - a[..., 0]))


def barycentric_areas(
    p: ArrayLike, a: ArrayLike, b: ArrayLike, c: ArrayLike
) -> tuple[Array, Array, Array]:
    """Barycentrics as proportional areas, seed "Geometric viewpoint".

    ``alpha = A_alpha / (A_alpha + A_beta + A_gamma)`` where ``A_alpha`` is the (signed)
    area of the sub-triangle opposite A, i.e. PBC; likewise beta (PCA), gamma (PAB).
    """
    aa, ab, ac = triangle_area(p, b, c), triangle_area(p, c, a), triangle_area(p, a, b)
    total = aa + ab + ac
    if np.any(total == 0):
        raise ValueError("barycentric_areas: the triangle has zero area")
    return aa / total, ab / total, ac / total


def interpolate(bary: ArrayLike, values: ArrayLike, dtype: type | np.dtype = np.float64) -> Array:
    """Interpolate vertex values, seed "Linear interpolate values at vertices":
    ``V = alpha V_A + beta V_B + gamma V_C``.

    ``bary`` is (..., 3); ``values`` is (3, ...) per-vertex attributes (positions,
    texture coordinates, colors, normals, depth, ...), or (..., 3, k) per fragment.
    ``dtype`` is the arithmetic (float64; float32 to measure what a float32 pipeline loses).
    """
    b = np.asarray(bary, dtype=dtype)
    v = np.asarray(values, dtype=dtype)
    if v.ndim >= 2 and v.shape[:-1] == b.shape:
        return np.einsum("...i,...ik->...k", b, v)
    return np.tensordot(b, v, axes=([-1], [0]))


def screen_barycentric_gradients(tri_xy: ArrayLike) -> tuple[Array, Array]:
    """d(alpha, beta, gamma)/dx and /dy of screen-space barycentrics: constants per triangle.

    From the seed's general formula: the numerator of alpha is linear in (x, y) with
    coefficients ``-(y_C - y_B)`` and ``(x_C - x_B)``; likewise beta with (A, C); gamma's
    are minus the sum. ``tri_xy`` is (..., 3, 2); returns two (..., 3) arrays.
    """
    t = np.asarray(tri_xy, dtype=np.float64)
    a, b, c = t[..., 0, :], t[..., 1, :], t[..., 2, :]
    den = (b[..., 0] - a[..., 0]) * (c[..., 1] - a[..., 1]) - (b[..., 1] - a[..., 1]) * (c[..., 0] - a[..., 0])
    if np.any(den == 0):
        raise ValueError("screen_barycentric_gradients: the triangle has zero area")
    dx = np.stack([-(c[..., 1] - b[..., 1]), -(a[..., 1] - c[..., 1]), -(b[..., 1] - a[..., 1])], -1)
    dy = np.stack([c[..., 0] - b[..., 0], a[..., 0] - c[..., 0], b[..., 0] - a[..., 0]], -1)
    return dx / den[..., None], dy / den[..., None]


def perspective_correct_derivatives(
    bary: ArrayLike, tri_xy: ArrayLike, w: ArrayLike, values: ArrayLike
) -> tuple[Array, Array, Array]:
    """A perspective-correct attribute and its exact screen-space derivatives.

    With screen barycentrics l_i (linear in x, y), ``f = A / B``, ``A = sum l_i f_i / w_i``,
    ``B = sum l_i / w_i`` (OpenGL 4.6 eq. 14.9), so ``df/dx = (A_x B - A B_x) / B^2``.
    These are the analytic texture-coordinate derivatives (du/dx, dv/dx, ...) from which
    the seed's mipmap level L is computed; GPUs approximate them by 2x2 differences.
    ``bary`` (..., 3) screen barycentrics, ``tri_xy`` (..., 3, 2), ``w`` (..., 3) clip w,
    ``values`` (..., 3, k), batched together. Returns ``(f, df/dx, df/dy)``, each (..., k).
    """
    lam = np.asarray(bary, dtype=np.float64)
    w = np.asarray(w, dtype=np.float64)
    v = np.asarray(values, dtype=np.float64)
    gx, gy = screen_barycentric_gradients(tri_xy)
    q = v / w[..., :, None]
    inv_w = 1.0 / w

    def lin(c: Array, x: Array) -> Array:
        return np.einsum("...i,...ik->...k", c, x)

    a = lin(lam, q)
    b = np.sum(lam * inv_w, axis=-1)[..., None]
    ax, ay = lin(gx, q), lin(gy, q)
    bx, by = np.sum(gx * inv_w, -1)[..., None], np.sum(gy * inv_w, -1)[..., None]
    return a / b, (ax * b - a * bx) / b**2, (ay * b - a * by) / b**2


def perspective_correct_derivatives_shared(
    bary: ArrayLike, which: ArrayLike, tri_xy: ArrayLike, w: ArrayLike, values: ArrayLike
) -> tuple[Array, Array, Array]:
    """:func:`perspective_correct_derivatives` for points that share their triangles.

    ``tri_xy`` (t, 3, 2), ``w`` (t, 3) and ``values`` (t, 3, k) are given once per
    triangle and ``which`` (n,) names each point's; ``bary`` is (n, 3). The terms of one
    triangle (``q = f_i / w_i``, ``1 / w_i``, the barycentric gradients and ``A_x``,
    ``B_x``, ...) are computed once and gathered, the per-point ones as in the literal
    form: the same operations on the same numbers, so the same results bit for bit (tested).
    """
    lam = np.asarray(bary, dtype=np.float64)
    idx = np.asarray(which, dtype=np.int64)
    w = np.asarray(w, dtype=np.float64)
    v = np.asarray(values, dtype=np.float64)
    gx, gy = screen_barycentric_gradients(tri_xy)
    q = v / w[..., :, None]
    inv_w = 1.0 / w

    def lin(c: Array, x: Array) -> Array:
        return np.einsum("...i,...ik->...k", c, x)

    a = lin(lam, q[idx])
    b = np.sum(lam * inv_w[idx], axis=-1)[..., None]
    ax, ay = lin(gx, q)[idx], lin(gy, q)[idx]
    bx, by = np.sum(gx * inv_w, -1)[idx, None], np.sum(gy * inv_w, -1)[idx, None]
    return a / b, (ax * b - a * bx) / b**2, (ay * b - a * by) / b**2


def perspective_correct(bary: ArrayLike, w: ArrayLike, dtype: type | np.dtype = np.float64) -> Array:
    """Perspective-correct barycentrics from screen-space ones and clip w.

    OpenGL 4.6 equation 14.9: ``f = (a f_a / w_a + b f_b / w_b + c f_c / w_c) /
    (a / w_a + b / w_b + c / w_c)``; the weights of f are returned, so
    ``interpolate(perspective_correct(bary, w), values)`` is the attribute. Example
    (hard case 19): w = (1, 1, 10) at the screen centroid gives the far vertex
    ``(1/30) / (1/3 + 1/3 + 1/30) = 0.0476``, not 1/3.

    ``dtype`` is the arithmetic (float64; float32 to measure what a float32 pipeline loses).

    >>> [round(float(v), 4) for v in perspective_correct([1/3, 1/3, 1/3], [1, 1, 10])]
    [0.4762, 0.4762, 0.0476]
    """
    b = np.asarray(bary, dtype=dtype)
    w = np.asarray(w, dtype=dtype)
    if np.any(w <= 0):
        raise ValueError("perspective_correct: clip w must be > 0 (clip before the divide)")
    q = b / w
    return q / np.sum(q, axis=-1, keepdims=True)
