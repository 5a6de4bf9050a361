"""Shading: seed "Shading" (Blinn-Phong reflectance model) and "Shading frequency".

``L = L_a + L_d + L_s = k_a I_a + k_d (I / r^2) max(0, n . l) + k_s (I / r^2) max(0, n . h)^p``
with ``h = (v + l) / ||v + l||``. Colors are linear RGB; coefficients and intensities
may be per channel. The seed does not gate the specular term by ``n . l > 0``; the
option ``specular_gate`` does (as OpenGL 2.1 fixed-function lighting, section 2.14.1).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from oracle.vector import normalize

Array = NDArray[np.float64]


def half_vector(v: ArrayLike, l: ArrayLike) -> Array:
    """Half vector, seed "Specular term": ``h = bisection(v, l) = (v + l) / ||v + l||``.

    v and l are unit vectors towards the viewer and the light. When they are exactly
    opposite the half vector does not exist and ``normalize`` raises.
    """
    return normalize(np.asarray(v, dtype=np.float64) + np.asarray(l, dtype=np.float64))


def n_dot_half(n: ArrayLike, v: ArrayLike, l: ArrayLike) -> Array:
    """``n . h`` with ``h = (v + l) / ||v + l||``, vectorized.

    Where v and l are exactly opposite (the light straight behind the point as the
    viewer sees it) h does not exist; the specular term is then taken as 0 there (n . h
    := 0 and the term is gated off), rather than raising for a valid scene.
    """
    s = np.asarray(v, dtype=np.float64) + np.asarray(l, dtype=np.float64)
    length = np.sqrt(np.sum(s * s, axis=-1))
    ok = length > 1e-12
    out = np.sum(np.asarray(n, dtype=np.float64) * s, axis=-1) / np.where(ok, length, 1.0)
    return np.where(ok, out, -1.0)


def ambient(ka: ArrayLike, ia: ArrayLike) -> Array:
    """Ambient term, seed: ``L_a = k_a I_a``."""
    return np.asarray(ka, dtype=np.float64) * np.asarray(ia, dtype=np.float64)


def diffuse(kd: ArrayLike, intensity: ArrayLike, r2: ArrayLike, n_dot_l: ArrayLike) -> Array:
    """Lambertian diffuse term, seed: ``L_d = k_d (I / r^2) max(0, n . l)``.

    Independent of the view direction (seed: "NOTICE!!").
    """
    e = np.asarray(intensity, dtype=np.float64) / np.asarray(r2, dtype=np.float64)[..., None]
    return np.asarray(kd, dtype=np.float64) * e * np.maximum(0.0, n_dot_l)[..., None]


def specular(
    ks: ArrayLike,
    intensity: ArrayLike,
    r2: ArrayLike,
    n_dot_h: ArrayLike,
    p: float,
    n_dot_l: ArrayLike | None = None,
) -> Array:
    """Blinn-Phong specular term, seed: ``L_s = k_s (I / r^2) max(0, n . h)^p``.

    Increasing p narrows the lobe. With ``n_dot_l`` given, the term is zero where
    ``n . l <= 0`` (the OpenGL gate; the seed has no gate).
    """
    e = np.asarray(intensity, dtype=np.float64) / np.asarray(r2, dtype=np.float64)[..., None]
    s = np.maximum(0.0, np.asarray(n_dot_h, dtype=np.float64)) ** p
    if n_dot_l is not None:
        s = np.where(np.asarray(n_dot_l) > 0, s, 0.0)
    return np.asarray(ks, dtype=np.float64) * e * s[..., None]


def blinn_phong(
    n: ArrayLike,
    position: ArrayLike,
    eye: ArrayLike,
    light_position: ArrayLike,
    light_intensity: ArrayLike,
    ka: ArrayLike,
    kd: ArrayLike,
    ks: ArrayLike,
    p: float,
    ia: ArrayLike,
    specular_gate: bool = False,
) -> Array:
    """The Blinn-Phong reflection model for one point light, seed "L = L_a + L_d + L_s".

    ``n``: (..., 3) unit normals; ``position``: (..., 3) shading points; ``eye`` and
    ``light_position``: (3,). ``r`` is the distance from the shading point to the light;
    ``l = (light - x) / r``, ``v = normalize(eye - x)``. Returns (..., 3) linear RGB.

    >>> L = blinn_phong([0, 0, 1], [0, 0, 0], [0, 0, 2], [0, 0, 2], [4, 4, 4],
    ...                 ka=0.1, kd=0.5, ks=0.25, p=8, ia=1.0)
    >>> [round(float(c), 6) for c in L]   # 0.1 + 0.5 * 1 + 0.25 * 1
    [0.85, 0.85, 0.85]
    """
    n = np.asarray(n, dtype=np.float64)
    x = np.asarray(position, dtype=np.float64)
    to_light = np.asarray(light_position, dtype=np.float64) - x
    r2 = np.sum(to_light * to_light, axis=-1)
    if np.any(r2 <= 0):
        raise ValueError("blinn_phong: a shading point coincides with the light")
    l = to_light / np.sqrt(r2)[..., None]
    v = normalize(np.asarray(eye, dtype=np.float64) - x)
    n_dot_l = np.sum(n * l, axis=-1)
    n_dot_h = n_dot_half(n, v, l)
    la = np.broadcast_to(ambient(ka, ia), n.shape[:-1] + (3,))
    ld = diffuse(kd, light_intensity, r2, n_dot_l)
    ls = specular(ks, light_intensity, r2, n_dot_h, p, n_dot_l if specular_gate else None)
    return la + ld + ls


def face_normals(positions: ArrayLike, indices: ArrayLike, normalized: bool = True) -> Array:
    """Face normals ``(B - A) x (C - A)`` of counterclockwise triangles, seed "Flat shading:
    triangle face is flat - one normal vector" (and the N_i of "average surrounding face normals").

    Unnormalized, their length is twice the face's area (used by area weighting).
    """
    v = np.asarray(positions, dtype=np.float64)
    f = np.asarray(indices, dtype=np.int64)
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    n = np.cross(b - a, c - a)
    return normalize(n) if normalized else n


def vertex_normals(
    positions: ArrayLike, indices: ArrayLike, weighting: str = "uniform"
) -> Array:
    """Vertex normals from face normals, seed "Gouraud shading": ``N_v = sum N_i / ||sum N_i||``.

    ``weighting``: ``uniform`` (the seed's simple average of unit face normals),
    ``area`` (faces weighted by area) or ``angle`` (by the corner angle at the vertex,
    Thuermer and Wuethrich 1998).

    Zero-area faces have no normal and take no part in the sums (a mesh may hold them:
    they cover no sample). A vertex whose sum is zero (only zero-area faces around it, or
    faces that cancel exactly) gets +z: no covered sample interpolates it with weight
    from a face of nonzero area unless that face is one of its own.
    """
    v = np.asarray(positions, dtype=np.float64)
    f = np.asarray(indices, dtype=np.int64)
    if weighting not in ("uniform", "area", "angle"):
        raise ValueError(f"vertex_normals: weighting must be uniform, area or angle, got {weighting!r}")
    raw = face_normals(v, f, normalized=False)
    length = np.sqrt(np.sum(raw * raw, axis=-1))
    ok = length > 0
    unit = np.where(ok[:, None], raw / np.where(ok, length, 1.0)[:, None], 0.0)
    fn = raw if weighting == "area" else unit
    w = np.ones((len(f), 3))
    if weighting == "angle":
        for k in range(3):
            e1 = v[f[:, (k + 1) % 3]] - v[f[:, k]]
            e2 = v[f[:, (k + 2) % 3]] - v[f[:, k]]
            den = np.linalg.norm(e1, axis=-1) * np.linalg.norm(e2, axis=-1)
            cosang = np.sum(e1 * e2, -1) / np.where(den > 0, den, 1.0)
            w[:, k] = np.where(den > 0, np.arccos(np.clip(cosang, -1.0, 1.0)), 0.0)
    acc = np.zeros_like(v)
    for k in range(3):
        np.add.at(acc, f[:, k], fn * w[:, k : k + 1])
    n = np.sqrt(np.sum(acc * acc, axis=-1, keepdims=True))
    good = n[:, 0] > 0
    out = np.tile([0.0, 0.0, 1.0], (len(v), 1))
    out[good] = acc[good] / n[good]
    return out


def normal_matrix_robust(model: ArrayLike) -> Array:
    """The normal matrix ``(M_3x3^-1)^T`` (OpenGL 2.1 section 2.12.1) up to a positive factor,
    for any scale: ``M`` and ``M / s`` carry normals the same way for ``s > 0``, so when the
    inverse is singular (``det < 1e-300``, e.g. a uniform scale of 1e-101) or its entries are
    tiny (a scale of 1e13), ``M_3x3`` is divided by its largest entry first and the result
    by its own. Raises ``ValueError`` when even that is singular (axis scales differing by
    more than about 1e100)."""
    from oracle.transform import normal_matrix

    m = np.asarray(model, dtype=np.float64)
    try:
        nm = normal_matrix(m)
        if np.max(np.abs(nm)) >= 1e-10:
            return nm
    except ValueError:
        pass
    m3 = m[:3, :3] / np.max(np.abs(m[:3, :3]))
    nm = normal_matrix(m3)
    return nm / np.max(np.abs(nm))


def transform_normals(n: ArrayLike, model: ArrayLike) -> Array:
    """Unit normals ``normalize(N n)`` with ``N`` :func:`normal_matrix_robust` of ``model``."""
    return normalize(np.asarray(n, dtype=np.float64) @ normal_matrix_robust(model).T)


SHADING_FREQUENCIES = ("flat", "gouraud", "phong")
"""Seed "To sum up": shading per face (flat), per vertex (Gouraud), per pixel (Phong)."""
