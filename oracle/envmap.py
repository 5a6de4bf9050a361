"""Environment maps: seed "Applications of textures / Environment lighting".

The seed stores the light arriving from infinitely far away in a spherical map ("prone to
distortion") or a cube map ("a vector maps to cube point along that direction; the cube
is textured with 6 square texture maps"). It gives no formulas; the oracle uses:

* cube maps: OpenGL 4.6 section 8.13, Table 8.19 (face selection and ``(s, t)``), with
  ties between equal major axes broken Z, then Y, then X (D3D11; docs/CONVENTIONS.md;
  hard case 14 of docs/HARD_CASES.md);
* the latitude-longitude (equirectangular) map, convention stated in :func:`latlong_uv`;
* the classic sphere map: OpenGL 2.1 section 2.11.4 (``GL_SPHERE_MAP``).

Directions are 3-vectors on the last axis, right-handed, y up (docs/CONVENTIONS.md). They need not
be unit length; a zero direction raises ``ValueError``.

Image layouts. Cube faces are (N, N[, C]) arrays stored image-style (row 0 = top) as
cube-map face images are distributed, and per GL the face texel row is
``j = floor(t N)`` counted from the first row in memory: cube faces are *not* flipped
(GL's cube-map ``t`` runs down the image as seen from inside the cube). The
latitude-longitude and sphere-map images follow the 2-D texture convention of docs/CONVENTIONS.md:
``(s, t) = (0, 0)`` is the image's bottom-left, texel row ``j`` lives at ``img[H-1-j]``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from oracle.vector import normalize

Array = NDArray[np.float64]

#: GL face order (TEXTURE_CUBE_MAP_POSITIVE_X + i) and names.
FACES = ("+x", "-x", "+y", "-y", "+z", "-z")

# Table 8.19 as (axis of ma, (component, sign) for sc, (component, sign) for tc) per face.
_TABLE = {
    0: (0, (2, -1.0), (1, -1.0)),  # +x: sc = -rz, tc = -ry, ma = rx
    1: (0, (2, +1.0), (1, -1.0)),  # -x: sc = +rz, tc = -ry, ma = rx
    2: (1, (0, +1.0), (2, +1.0)),  # +y: sc = +rx, tc = +rz, ma = ry
    3: (1, (0, +1.0), (2, -1.0)),  # -y: sc = +rx, tc = -rz, ma = ry
    4: (2, (0, +1.0), (1, -1.0)),  # +z: sc = +rx, tc = -ry, ma = rz
    5: (2, (0, -1.0), (1, -1.0)),  # -z: sc = -rx, tc = -ry, ma = rz
}


def _dirs(d: ArrayLike, name: str = "direction") -> Array:
    a = np.asarray(d, dtype=np.float64)
    if a.ndim == 0 or a.shape[-1] != 3:
        raise ValueError(f"{name}: expected 3 components on the last axis, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: components must be finite")
    if np.any(np.max(np.abs(a), axis=-1) == 0.0):
        raise ValueError(f"{name}: must be a nonzero vector (a zero direction selects no face)")
    return a


# --------------------------------------------------------------------------- reflection
def reflect(i: ArrayLike, n: ArrayLike) -> Array:
    """Mirror reflection ``r = i - 2 (n . i) n`` (GL 2.1 section 2.11.4, GLSL ``reflect``).

    ``i`` is the incident direction (pointing *towards* the surface; for an environment
    lookup use ``i = -v`` with v towards the viewer), ``n`` the surface normal,
    normalized here (a zero n raises). ``|r| = |i|`` and the angle between r and n
    equals the angle between -i and n.

    >>> reflect([1.0, -1.0, 0.0], [0.0, 1.0, 0.0]).tolist()
    [1.0, 1.0, 0.0]
    """
    i = np.asarray(i, dtype=np.float64)
    n = normalize(n)
    return i - 2.0 * np.sum(n * i, axis=-1, keepdims=True) * n


# --------------------------------------------------------------------------- cube maps
def cube_face_index(direction: ArrayLike, tie_rtol: float = 0.0) -> tuple[NDArray[np.int64], Array, Array]:
    """Vectorized cube-map face selection, GL 4.6 section 8.13, Table 8.19.

    The major axis is the component of largest magnitude; ties go to z, then y, then x
    (``|rz| >= |ry|, |rx|`` selects z; else ``|ry| >= |rx|`` selects y; else x). Returns
    ``(face, s, t)``: face index in GL order (:data:`FACES`), and
    ``s = (sc / |ma| + 1) / 2``, ``t = (tc / |ma| + 1) / 2`` in [0, 1].

    ``tie_rtol``: magnitudes within ``tie_rtol * max(|r|)`` of each other count as equal,
    so a direction computed with rounding error below that bound selects the same face
    whatever the rounding (hard case 14); 0 compares the magnitudes exactly.
    """
    r = _dirs(direction)
    ax = np.abs(r)
    tol = tie_rtol * ax.max(axis=-1) if tie_rtol else 0.0
    axis = np.where(
        (ax[..., 2] >= ax[..., 1] - tol) & (ax[..., 2] >= ax[..., 0] - tol),
        2,
        np.where(ax[..., 1] >= ax[..., 0] - tol, 1, 0),
    )
    ma = np.take_along_axis(r, axis[..., None], axis=-1)[..., 0]
    face = 2 * axis + (ma < 0)
    sc = np.zeros(r.shape[:-1])
    tc = np.zeros(r.shape[:-1])
    for f, (_, (si, ss), (ti, ts)) in _TABLE.items():
        m = face == f
        sc = np.where(m, ss * r[..., si], sc)
        tc = np.where(m, ts * r[..., ti], tc)
    am = np.abs(ma)
    s = np.clip(0.5 * (sc / am + 1.0), 0.0, 1.0)  # clip: only rounding can leave [0, 1]
    t = np.clip(0.5 * (tc / am + 1.0), 0.0, 1.0)
    return face.astype(np.int64), s, t


def cube_face(direction: ArrayLike) -> tuple[str, float, float]:
    """Cube-map face for one direction: ``(name, s, t)``, GL 4.6 Table 8.19.

    Ties broken Z, then Y, then X (hard case 14).

    >>> cube_face([1.0, 0.0, 0.0])
    ('+x', 0.5, 0.5)
    >>> cube_face([1.0, 1.0, 0.0])[0]
    '+y'
    """
    r = _dirs(direction)
    if r.shape != (3,):
        raise ValueError(f"direction: expected one 3-vector, got shape {r.shape} "
                         "(use cube_face_index for arrays)")
    f, s, t = cube_face_index(r)
    return FACES[int(f)], float(s), float(t)


def cube_direction(face: ArrayLike | str, s: ArrayLike, t: ArrayLike) -> Array:
    """Inverse of Table 8.19: the (unnormalized, ``|ma| = 1``) direction for face, s, t.

    ``sc = 2 s - 1``, ``tc = 2 t - 1``; e.g. +x gives ``(1, -tc, -sc)``. Useful to render
    the six faces (the texel center of texel (i, j) is ``s = (i + 1/2) / N``).

    >>> cube_direction('+z', 0.5, 0.5).tolist()
    [0.0, 0.0, 1.0]
    """
    if isinstance(face, str):
        if face not in FACES:
            raise ValueError(f"face: expected one of {FACES}, got {face!r}")
        face = FACES.index(face)
    f = np.asarray(face)
    if not np.all(np.isin(f, np.arange(6))):
        raise ValueError(f"face: expected indices 0..5, got {face!r}")
    sc = 2.0 * np.asarray(s, dtype=np.float64) - 1.0
    tc = 2.0 * np.asarray(t, dtype=np.float64) - 1.0
    f, sc, tc = np.broadcast_arrays(f, sc, tc)
    out = np.zeros(f.shape + (3,))
    for fi, (axis, (si, ss), (ti, ts)) in _TABLE.items():
        m = f == fi
        v = np.zeros(f.shape + (3,))
        v[..., axis] = 1.0 if fi % 2 == 0 else -1.0
        v[..., si] = ss * sc + 0.0  # + 0.0: no negative zeros
        v[..., ti] = ts * tc + 0.0
        out = np.where(m[..., None], v, out)
    return out


def _faces_array(faces) -> Array:
    if isinstance(faces, dict):
        missing = [k for k in FACES if k not in faces]
        if missing:
            raise ValueError(f"faces: missing {missing}; expected keys {FACES}")
        arr = np.stack([np.asarray(faces[k], dtype=np.float64) for k in FACES])
    else:
        arr = np.asarray(faces, dtype=np.float64)
    if arr.ndim not in (3, 4) or arr.shape[0] != 6 or arr.shape[1] != arr.shape[2]:
        raise ValueError(f"faces: expected 6 square (N, N[, C]) images, got shape {arr.shape}")
    if arr.shape[1] < 1:
        raise ValueError("faces: images must be at least 1 x 1")
    return arr


def _fetch_filter(img_rows, s, t, w, h, filt, wrap_s, wrap_t):
    """GL 4.6 8.14.2 texel selection on one or many (rows, cols) images.

    ``img_rows(i, j)`` returns texels at integer coordinates (already wrapped).
    NEAREST: ``i = floor(s w)``; LINEAR: ``i0 = floor(s w - 1/2)``, ``alpha = frac(...)``.
    """

    def wrap(i, n, mode):
        return np.mod(i, n) if mode == "repeat" else np.clip(i, 0, n - 1)

    u = s * w
    v = t * h
    if filt == "nearest":
        i = wrap(np.floor(u).astype(np.int64), w, wrap_s)
        j = wrap(np.floor(v).astype(np.int64), h, wrap_t)
        return img_rows(i, j)
    if filt != "linear":
        raise ValueError(f"filter: expected 'nearest' or 'linear', got {filt!r}")
    u0, v0 = np.floor(u - 0.5), np.floor(v - 0.5)
    a, b = u - 0.5 - u0, v - 0.5 - v0
    i0, j0 = u0.astype(np.int64), v0.astype(np.int64)
    i0w, i1w = wrap(i0, w, wrap_s), wrap(i0 + 1, w, wrap_s)
    j0w, j1w = wrap(j0, h, wrap_t), wrap(j0 + 1, h, wrap_t)
    t00, t10 = img_rows(i0w, j0w), img_rows(i1w, j0w)
    t01, t11 = img_rows(i0w, j1w), img_rows(i1w, j1w)
    if t00.ndim > a.ndim:  # channels
        a, b = a[..., None], b[..., None]
    return (1 - a) * (1 - b) * t00 + a * (1 - b) * t10 + (1 - a) * b * t01 + a * b * t11


def cube_lookup(faces, direction: ArrayLike, filter: str = "linear", tie_rtol: float = 0.0) -> Array:
    """Sample a cube map in a direction: Table 8.19, then a 2-D lookup in the face.

    ``faces`` is a dict ``{"+x": img, ...}`` or an array (6, N, N[, C]) in GL order, each
    face image-style with row ``j = floor(t N)`` from the top (see the module docstring).
    ``filter`` is ``"nearest"`` or ``"linear"`` (bilinear, GL 8.14.2) with
    CLAMP_TO_EDGE inside each face: GL's non-seamless cube maps (seamless filtering
    across faces, GL 4.6 8.13.1, is not modeled). ``tie_rtol`` as in
    :func:`cube_face_index`. Returns (..., C) or (...) values.
    """
    arr = _faces_array(faces)
    face, s, t = cube_face_index(direction, tie_rtol)
    n = arr.shape[1]

    def fetch(i, j):
        return arr[face, j, i]

    return _fetch_filter(fetch, s, t, n, n, filter, "clamp_to_edge", "clamp_to_edge")


# --------------------------------------------------------------------------- lat-long
def latlong_uv(direction: ArrayLike) -> tuple[Array, Array]:
    """Direction to latitude-longitude (equirectangular) ``(u, v)`` in [0, 1].

    The seed's "spherical map" (no formula given). Convention (y up, docs/CONVENTIONS.md): azimuth
    ``phi = atan2(x, -z)`` measured from -z (the default camera's view direction) towards
    +x, polar angle ``theta`` from +y; ``u = 1/2 + phi / (2 pi)``, ``v = 1 - theta / pi``.
    So the image centre is -z, u grows to the right (+x at u = 3/4), the top row is +y.
    ``theta = atan2(sqrt(x^2 + z^2), y)`` avoids acos (hard case 9). At the poles u = 1/2.

    >>> [round(float(c), 6) for c in latlong_uv([0.0, 0.0, -1.0])]
    [0.5, 0.5]
    """
    d = _dirs(direction)
    x, y, z = d[..., 0], d[..., 1], d[..., 2]
    phi = np.arctan2(x, 0.0 - z)  # 0.0 - z: no -0.0, so the poles get u = 1/2
    theta = np.arctan2(np.hypot(x, z), y)
    return 0.5 + phi / (2.0 * np.pi), 1.0 - theta / np.pi


def latlong_direction(u: ArrayLike, v: ArrayLike) -> Array:
    """Inverse of :func:`latlong_uv`: the unit direction at ``(u, v)``.

    ``phi = 2 pi (u - 1/2)``, ``theta = pi (1 - v)``;
    ``(sin theta sin phi, cos theta, -sin theta cos phi)``.
    """
    phi = 2.0 * np.pi * (np.asarray(u, dtype=np.float64) - 0.5)
    theta = np.pi * (1.0 - np.asarray(v, dtype=np.float64))
    st = np.sin(theta)
    return np.stack([st * np.sin(phi), np.cos(theta), -st * np.cos(phi)], axis=-1)


def _image(img: ArrayLike, name: str) -> Array:
    a = np.asarray(img, dtype=np.float64)
    if a.ndim not in (2, 3) or a.shape[0] < 1 or a.shape[1] < 1:
        raise ValueError(f"{name}: expected an (H, W[, C]) image, got shape {a.shape}")
    return a


def _lookup2d(img: Array, s: Array, t: Array, filt: str, wrap_s: str, wrap_t: str) -> Array:
    h, w = img.shape[:2]

    def fetch(i, j):
        return img[h - 1 - j, i]  # docs/CONVENTIONS.md: t = 0 is the bottom row

    return _fetch_filter(fetch, s, t, w, h, filt, wrap_s, wrap_t)


def latlong_lookup(image: ArrayLike, direction: ArrayLike, filter: str = "linear") -> Array:
    """Sample a latitude-longitude map (:func:`latlong_uv`): u repeats, v clamps to edge."""
    img = _image(image, "image")
    u, v = latlong_uv(direction)
    return _lookup2d(img, u, v, filter, "repeat", "clamp_to_edge")


# --------------------------------------------------------------------------- sphere map
def sphere_map_uv(r: ArrayLike) -> tuple[Array, Array]:
    """GL sphere map coordinates, OpenGL 2.1 section 2.11.4 (``GL_SPHERE_MAP``).

    ``r`` is the eye-space reflection vector (GL: ``r = u - 2 n^T (n u)``, see
    :func:`reflect`), normalized here. ``m = 2 sqrt(rx^2 + ry^2 + (rz + 1)^2)``,
    ``s = rx / m + 1/2``, ``t = ry / m + 1/2``. The direction ``r = (0, 0, -1)`` (straight
    away from the viewer) maps to the disc's rim everywhere at once (m = 0) and raises.

    >>> [float(c) for c in sphere_map_uv([0.0, 0.0, 1.0])]
    [0.5, 0.5]
    """
    r = normalize(_dirs(r, "r"))
    m = 2.0 * np.sqrt(r[..., 0] ** 2 + r[..., 1] ** 2 + (r[..., 2] + 1.0) ** 2)
    if np.any(m < 1e-12):
        raise ValueError("r: the sphere map is singular at r = (0, 0, -1) (m = 0)")
    return r[..., 0] / m + 0.5, r[..., 1] / m + 0.5


def sphere_map_direction(s: ArrayLike, t: ArrayLike) -> Array:
    """Inverse of :func:`sphere_map_uv` on the disc ``(2s - 1)^2 + (2t - 1)^2 <= 1``.

    The sphere's normal there is ``n = (x, y, z)`` with ``x = 2s - 1``, ``y = 2t - 1``,
    ``z = sqrt(1 - x^2 - y^2)``, and ``r = reflect((0, 0, -1), n) = (2zx, 2zy, 2z^2 - 1)``.
    """
    x = 2.0 * np.asarray(s, dtype=np.float64) - 1.0
    y = 2.0 * np.asarray(t, dtype=np.float64) - 1.0
    q = 1.0 - x * x - y * y
    if np.any(q < -1e-12):
        raise ValueError("s, t: must lie on the sphere map's disc (2s-1)^2 + (2t-1)^2 <= 1")
    z = np.sqrt(np.maximum(q, 0.0))
    return np.stack(np.broadcast_arrays(2 * z * x, 2 * z * y, 2 * z * z - 1.0), axis=-1)


def sphere_map_lookup(image: ArrayLike, r: ArrayLike, filter: str = "linear") -> Array:
    """Sample a GL sphere map image at eye-space reflection vectors (clamp to edge)."""
    img = _image(image, "image")
    s, t = sphere_map_uv(r)
    return _lookup2d(img, s, t, filter, "clamp_to_edge", "clamp_to_edge")
