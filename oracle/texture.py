"""Texture mapping: seed "Texture mapping", "Bilinear interpolation", "Mipmap",
"Computing mipmap level D", "Trilinear interpolation", "Anisotropic Filtering",
"Ripmaps and summed area tables", "EWA filtering".

The seed gives the ideas (``texcolor = texture.sample(u, v)``; bilinear by three lerps;
a mipmap for "fast, approximate, square range queries", its level ``D = log2 L``;
trilinear between levels; ripmaps / summed-area tables for axis-aligned rectangles; EWA
for irregular footprints). Where it is silent the oracle follows the specs:

* coordinates (docs/CONVENTIONS.md, "Textures"): uv ``(0, 0)`` is the image's bottom-left, ``s``
  across, ``t`` up. Texture arrays are (H, W) or (H, W, C) floats stored image-style,
  row 0 at the top, so the texel with integer coordinates ``(i, j)`` (``j`` counted
  from the bottom) is ``texture[H - 1 - j, i]``;
* texel selection per OpenGL 4.6 section 8.14.2: ``u = s * w``; NEAREST
  ``i = floor(u)``; LINEAR ``i0 = floor(u - 1/2)``, ``i1 = i0 + 1``,
  ``alpha = frac(u - 1/2)``; then the wrap mode of GL 4.6 Table 8.20 on each integer
  index (:func:`wrap_index`);
* mip level selection per GL 4.6 section 8.14.1 (scale factor rho and lambda) and
  8.14.3 (mipmapping), anisotropy per EXT_texture_filter_anisotropic with the Vulkan
  rules (Vulkan 1.3 "Scale Factor Operation") for degenerate footprints, EWA as in
  pbrt-v4 ``MIPMap::EWA`` (Heckbert 1989).

All derivative arguments (``dudx, dvdx, dudy, dvdy``) are in texels of level 0
(``u = s * w_0``, ``v = t * h_0``), as GL defines them. Samplers take ``s`` and ``t``
as broadcastable arrays and return ``shape`` (for an (H, W) texture) or
``shape + (C,)``. Everything is float64; bad input raises ``ValueError`` naming the
argument; no sampler returns NaN.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]
IArray = NDArray[np.int64]

#: Wrap modes of GL 4.6 Table 8.20 (``mirror_clamp_to_edge`` is GL 4.4+).
WRAP_MODES = ("repeat", "clamp_to_edge", "mirrored_repeat", "clamp_to_border", "mirror_clamp_to_edge")
FILTERS = ("nearest", "linear")

# Indices beyond this magnitude are reduced before conversion to int64 (the reduction
# does not change the wrapped result; see _wrap_float).
_BIG = float(2**40)


# ----------------------------------------------------------------------- validation


def _wrap_name(mode: object, name: str = "wrap") -> str:
    m = str(mode).lower()
    if m.startswith("gl_"):
        m = m[3:]
    if m not in WRAP_MODES:
        raise ValueError(f"{name}: expected one of {', '.join(WRAP_MODES)}, got {mode!r}")
    return m


def _wrap_pair(wrap: str | Sequence[str]) -> tuple[str, str]:
    if isinstance(wrap, str):
        m = _wrap_name(wrap)
        return m, m
    w = tuple(wrap)
    if len(w) != 2:
        raise ValueError(f"wrap: expected a mode or a pair (wrap_s, wrap_t), got {wrap!r}")
    return _wrap_name(w[0], "wrap_s"), _wrap_name(w[1], "wrap_t")


def _filter_name(f: object, name: str) -> str:
    if f not in FILTERS:
        raise ValueError(f"{name}: expected 'nearest' or 'linear', got {f!r}")
    return str(f)


def _tex(texture: ArrayLike, name: str = "texture") -> tuple[Array, bool]:
    """(H, W, C) float64 view of a texture and whether it had no channel axis."""
    a = np.asarray(texture, dtype=np.float64)
    if a.ndim not in (2, 3) or 0 in a.shape:
        raise ValueError(f"{name}: expected a non-empty (H, W) or (H, W, C) array, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: texel values must be finite")
    return (a[..., None], True) if a.ndim == 2 else (a, False)


def _border(border: ArrayLike, channels: int) -> Array:
    b = np.asarray(border, dtype=np.float64)
    if b.ndim == 0:
        b = np.full(channels, float(b))
    if b.shape != (channels,) or not np.all(np.isfinite(b)):
        raise ValueError(f"border: expected a finite scalar or {channels} values, got {border!r}")
    return b


def _coords(*arrays: ArrayLike, names: Sequence[str] = ("s", "t")) -> list[Array]:
    out = [np.asarray(a, dtype=np.float64) for a in arrays]
    for a, n in zip(out, names, strict=True):
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{n}: coordinates must be finite")
    return [np.array(a) for a in np.broadcast_arrays(*out)]


def _derivs(*ds: ArrayLike) -> list[Array]:
    names = ("dudx", "dvdx", "dudy", "dvdy")
    out = [np.asarray(d, dtype=np.float64) for d in ds]
    for d, n in zip(out, names, strict=True):
        if np.any(np.isnan(d)):
            raise ValueError(f"{n}: derivatives must not be NaN (+-inf is allowed)")
    return [np.array(d) for d in np.broadcast_arrays(*out)]


def _lod_range(lod_min: float, lod_max: float) -> tuple[float, float]:
    lo, hi = float(lod_min), float(lod_max)
    if np.isnan(lo) or np.isnan(hi) or lo > hi:
        raise ValueError(f"lod_min, lod_max: need lod_min <= lod_max, got {lo}, {hi}")
    return lo, hi


def _out(values: Array, squeeze: bool) -> Array:
    return values[..., 0] if squeeze else values


# ------------------------------------------------------------------- wrap and fetch


def _mirror(a: IArray) -> IArray:
    return np.where(a >= 0, a, -(1 + a))


def wrap_index(i: ArrayLike, size: int, mode: str = "repeat") -> IArray:
    """Apply a wrap mode to integer texel indices, GL 4.6 Table 8.20 (Vulkan "Wrapping
    Operation" is the same table):

    * ``repeat``: ``i mod size``;
    * ``mirrored_repeat``: ``(size - 1) - mirror((i mod 2 size) - size)``;
    * ``clamp_to_edge``: ``clamp(i, 0, size - 1)``;
    * ``clamp_to_border``: ``clamp(i, -1, size)``; -1 and ``size`` select the border color;
    * ``mirror_clamp_to_edge``: ``clamp(mirror(i), 0, size - 1)``;

    with ``mirror(a) = a`` for ``a >= 0`` and ``-(1 + a)`` otherwise.

    >>> wrap_index([-1, 0, 4], 4, "repeat").tolist()
    [3, 0, 0]
    >>> wrap_index([-1, 4, 5], 4, "mirrored_repeat").tolist()
    [0, 3, 2]
    >>> wrap_index([-2, 4], 4, "clamp_to_border").tolist()
    [-1, 4]
    """
    if isinstance(size, bool) or not isinstance(size, (int, np.integer)) or size < 1:
        raise ValueError(f"size: expected an integer >= 1, got {size!r}")
    mode = _wrap_name(mode, "mode")
    ii = np.asarray(i)
    if ii.dtype.kind not in "iu":
        raise ValueError(f"i: expected integer texel indices, got dtype {ii.dtype}")
    return _wrap_int(ii.astype(np.int64), size, mode)


def _mod(ii: IArray, n: int | IArray, pow2: bool | None = None) -> IArray:
    """``ii mod n`` (>= 0); for a power of two n the same integers by a bit mask. ``n``
    may be one size per index (int64), as for queries on different mip levels; ``pow2``
    says whether every n is a power of two (None: find out)."""
    if pow2 is None:
        pow2 = not np.any(n & (n - 1))
    return ii & (n - 1) if pow2 else np.mod(ii, n)


def _wrap_int(ii: IArray, size: int | IArray, mode: str, pow2: bool | None = None) -> IArray:
    """:func:`wrap_index` on int64 indices with a validated mode (``size`` one or per
    index; ``pow2`` as for :func:`_mod`)."""
    if mode == "repeat":
        return _mod(ii, size, pow2)
    if mode == "mirrored_repeat":
        return (size - 1) - _mirror(_mod(ii, 2 * size, pow2) - size)
    if mode == "clamp_to_edge":
        return np.clip(ii, 0, size - 1)
    if mode == "clamp_to_border":
        return np.clip(ii, -1, size)
    return np.clip(_mirror(ii), 0, size - 1)


def _wrap_float(fi: Array, size: int | IArray, mode: str, pow2: bool | None = None) -> IArray:
    """wrap_index of integer-valued floats; huge values are first reduced by a whole
    number of periods (repeat modes) or clamped (clamp modes), which leaves the wrapped
    index unchanged and keeps the int64 conversion exact."""
    if mode in ("repeat", "mirrored_repeat"):
        big = np.abs(fi) > _BIG
        if big.any():
            fi = np.where(big, np.mod(fi, 2.0 * size), fi)
    else:
        fi = np.clip(fi, -(size + 1.0), size + 1.0)
    return _wrap_int(fi.astype(np.int64), size, mode, pow2)


def _lookup(tex3: Array, i: IArray, j: IArray, border: Array) -> Array:
    """Texels at wrapped indices (j from the bottom); indices outside select ``border``."""
    h, w = tex3.shape[:2]
    if (i.size and tex3.flags.c_contiguous and i.min() >= 0 and i.max() < w
            and j.min() >= 0 and j.max() < h):  # all inside: one gather by flat index
        return tex3.reshape(h * w, tex3.shape[2])[(h - 1 - j) * w + i]
    inside = (i >= 0) & (i < w) & (j >= 0) & (j < h)
    vals = tex3[h - 1 - np.clip(j, 0, h - 1), np.clip(i, 0, w - 1)]
    if np.all(inside):
        return vals
    return np.where(inside[..., None], vals, border)


def fetch(
    texture: ArrayLike,
    i: ArrayLike,
    j: ArrayLike,
    wrap: str | Sequence[str] = "repeat",
    border: ArrayLike = 0.0,
) -> Array:
    """The texel ``tau_ij`` after wrapping: column ``i`` from the left, row ``j`` from the
    bottom (``texture[H - 1 - j, i]``), GL 4.6 section 8.14.2; ``clamp_to_border``
    indices -1 and ``size`` give ``border``.

    >>> tex = np.array([[1.0, 2.0], [3.0, 4.0]])   # row 0 is the top
    >>> fetch(tex, [0, 1, 2], [0, 0, 1]).tolist()
    [3.0, 4.0, 1.0]
    """
    tex3, squeeze = _tex(texture)
    ws, wt = _wrap_pair(wrap)
    h, w = tex3.shape[:2]
    ii, jj = np.broadcast_arrays(np.asarray(i), np.asarray(j))
    vals = _lookup(tex3, wrap_index(ii, w, ws), wrap_index(jj, h, wt), _border(border, tex3.shape[2]))
    return _out(vals, squeeze)


def texel_index_nearest(s: ArrayLike, size: int) -> IArray:
    """Unwrapped NEAREST texel index ``i = floor(s * size)`` (GL 4.6 section 8.14.2).

    Hard case 13: at ``s = 1`` this is ``size``, one past the last texel, which the
    wrap mode must then map (repeat: 0, clamp_to_edge: ``size - 1``, border: border).

    >>> texel_index_nearest([0.0, 0.5, 1.0], 4).tolist()
    [0, 2, 4]
    """
    (sv,) = _coords(s, names=("s",))
    u = np.floor(sv * size)
    if np.any(np.abs(u) > 2.0**62):
        raise ValueError("s: |s * size| must be below 2**62")
    return u.astype(np.int64)


def texel_index_linear(s: ArrayLike, size: int) -> tuple[IArray, IArray, Array]:
    """Unwrapped LINEAR texel indices and weight, GL 4.6 section 8.14.2:
    ``i0 = floor(u - 1/2)``, ``i1 = i0 + 1``, ``alpha = frac(u - 1/2)``, ``u = s * size``.

    Hard case 13: at ``s = 0``, ``i0 = -1`` and ``alpha = 1/2``: half of the result comes
    from the texel the wrap mode puts left of texel 0.

    >>> i0, i1, a = texel_index_linear(0.0, 4)
    >>> int(i0), int(i1), float(a)
    (-1, 0, 0.5)
    """
    (sv,) = _coords(s, names=("s",))
    u = sv * size - 0.5
    f = np.floor(u)
    if np.any(np.abs(f) > 2.0**62):
        raise ValueError("s: |s * size| must be below 2**62")
    return f.astype(np.int64), f.astype(np.int64) + 1, u - f


# ------------------------------------------------------------------------- samplers


def lerp(x: ArrayLike, v0: ArrayLike, v1: ArrayLike) -> Array:
    """The seed's linear interpolation ``lerp(x, v0, v1) = v0 + x (v1 - v0)``."""
    x, v0, v1 = (np.asarray(a, dtype=np.float64) for a in (x, v0, v1))
    return v0 + x * (v1 - v0)


def _clip_coord(a: Array) -> Array:
    # Beyond 2**52 a float has no fraction left; clipping only affects which texel a
    # repeat mode lands on for coordinates that carry no position information anyway.
    return np.clip(a, -(2.0**52), 2.0**52)


def _nearest(tex3: Array, s: Array, t: Array, ws: str, wt: str, border: Array) -> Array:
    h, w = tex3.shape[:2]
    i = _wrap_float(np.floor(_clip_coord(s * w)), w, ws)
    j = _wrap_float(np.floor(_clip_coord(t * h)), h, wt)
    return _lookup(tex3, i, j, border)


def _bilinear(tex3: Array, s: Array, t: Array, ws: str, wt: str, border: Array) -> Array:
    h, w = tex3.shape[:2]
    u = _clip_coord(s * w) - 0.5
    v = _clip_coord(t * h) - 0.5
    fi, fj = np.floor(u), np.floor(v)
    alpha = (u - fi)[..., None]
    beta = (v - fj)[..., None]
    i0, i1 = _wrap_float(fi, w, ws), _wrap_float(fi + 1.0, w, ws)
    j0, j1 = _wrap_float(fj, h, wt), _wrap_float(fj + 1.0, h, wt)
    u00 = _lookup(tex3, i0, j0, border)
    u10 = _lookup(tex3, i1, j0, border)
    u01 = _lookup(tex3, i0, j1, border)
    u11 = _lookup(tex3, i1, j1, border)
    u0 = lerp(alpha, u00, u10)
    u1 = lerp(alpha, u01, u11)
    return lerp(beta, u0, u1)


def _filter(tex3: Array, s: Array, t: Array, filt: str, ws: str, wt: str, border: Array) -> Array:
    return (_bilinear if filt == "linear" else _nearest)(tex3, s, t, ws, wt, border)


def sample_nearest(
    texture: ArrayLike,
    s: ArrayLike,
    t: ArrayLike,
    wrap: str | Sequence[str] = "repeat",
    border: ArrayLike = 0.0,
) -> Array:
    """NEAREST: the texel containing ``(u, v) = (s w, t h)``: ``tau_ij`` with
    ``i = wrap(floor(u))``, ``j = wrap(floor(v))`` (GL 4.6 section 8.14.2).

    ``wrap`` is one mode or a pair ``(wrap_s, wrap_t)``; ``border`` is the
    ``clamp_to_border`` color (scalar or one value per channel).

    >>> tex = np.array([[1.0, 2.0], [3.0, 4.0]])   # v = 0 is the bottom row [3, 4]
    >>> sample_nearest(tex, [0.25, 0.75], [0.25, 0.75]).tolist()
    [3.0, 2.0]
    """
    tex3, squeeze = _tex(texture)
    ws, wt = _wrap_pair(wrap)
    sv, tv = _coords(s, t)
    return _out(_nearest(tex3, sv, tv, ws, wt, _border(border, tex3.shape[2])), squeeze)


def sample_bilinear(
    texture: ArrayLike,
    s: ArrayLike,
    t: ArrayLike,
    wrap: str | Sequence[str] = "repeat",
    border: ArrayLike = 0.0,
) -> Array:
    """Bilinear interpolation, seed "Bilinear interpolation": of the 4 nearest texels
    ``u00, u10, u01, u11``, ``u0 = lerp(s, u00, u10)``, ``u1 = lerp(s, u01, u11)``,
    ``f = lerp(t, u0, u1)``, where the seed's fractional offsets ``(s, t)`` are GL's
    ``alpha = frac(u - 1/2)``, ``beta = frac(v - 1/2)`` and the texels are
    ``tau_{i0 j0}, tau_{i1 j0}, tau_{i0 j1}, tau_{i1 j1}`` with
    ``i0 = wrap(floor(u - 1/2))``, ``i1 = wrap(floor(u - 1/2) + 1)`` (GL 4.6 8.14.2).

    >>> tex = np.array([[0.0, 0.0], [0.0, 4.0]])   # bottom-right texel is 4
    >>> float(sample_bilinear(tex, 0.5, 0.5)), float(sample_bilinear(tex, 0.75, 0.25))
    (1.0, 4.0)
    """
    tex3, squeeze = _tex(texture)
    ws, wt = _wrap_pair(wrap)
    sv, tv = _coords(s, t)
    return _out(_bilinear(tex3, sv, tv, ws, wt, _border(border, tex3.shape[2])), squeeze)


def cubic_kernel(x: ArrayLike, a: float = -0.5) -> Array:
    """Keys' cubic convolution kernel (Keys 1981):
    ``(a+2)|x|^3 - (a+3)|x|^2 + 1`` for ``|x| <= 1``,
    ``a|x|^3 - 5a|x|^2 + 8a|x| - 4a`` for ``1 < |x| < 2``, else 0.

    ``a = -1/2`` is the Catmull-Rom spline (VK_EXT_filter_cubic's default cubic), which
    reproduces quadratics exactly.
    """
    ax = np.abs(np.asarray(x, dtype=np.float64))
    a = float(a)
    near = ((a + 2.0) * ax - (a + 3.0)) * ax * ax + 1.0
    far = ((a * ax - 5.0 * a) * ax + 8.0 * a) * ax - 4.0 * a
    return np.where(ax <= 1.0, near, np.where(ax < 2.0, far, 0.0))


def sample_bicubic(
    texture: ArrayLike,
    s: ArrayLike,
    t: ArrayLike,
    wrap: str | Sequence[str] = "repeat",
    border: ArrayLike = 0.0,
    a: float = -0.5,
) -> Array:
    """Bicubic (seed "Nearest / Bilinear / Bicubic"): Keys cubic convolution with
    ``a = -1/2`` (Catmull-Rom) by default, separable over the 4 x 4 texels
    ``i0 - 1 .. i0 + 2`` with ``i0 = floor(u - 1/2)`` and weights
    ``W(1 + alpha), W(alpha), W(1 - alpha), W(2 - alpha)``, ``alpha = frac(u - 1/2)``
    (VK_EXT_filter_cubic's texel selection), each index wrapped.
    """
    tex3, squeeze = _tex(texture)
    ws, wt = _wrap_pair(wrap)
    sv, tv = _coords(s, t)
    b = _border(border, tex3.shape[2])
    h, w = tex3.shape[:2]
    u = _clip_coord(sv * w) - 0.5
    v = _clip_coord(tv * h) - 0.5
    fi, fj = np.floor(u), np.floor(v)
    al, be = u - fi, v - fj
    out = np.zeros(sv.shape + (tex3.shape[2],))
    for dj in range(-1, 3):
        wj = cubic_kernel(be - dj, a)
        j = _wrap_float(fj + dj, h, wt)
        for di in range(-1, 3):
            wi = cubic_kernel(al - di, a)
            i = _wrap_float(fi + di, w, ws)
            out += (wi * wj)[..., None] * _lookup(tex3, i, j, b)
    return _out(out, squeeze)


# --------------------------------------------------------------------- mip pyramid


def mip_level_sizes(width: int, height: int) -> list[tuple[int, int]]:
    """Level sizes ``(w_i, h_i)`` of a full mipmap, GL 4.6 section 8.14.3:
    ``floor(log2 max(w, h)) + 1`` levels, ``w_i = max(1, floor(w / 2^i))`` (same for h).

    >>> mip_level_sizes(5, 3)
    [(5, 3), (2, 1), (1, 1)]
    """
    for v, n in ((width, "width"), (height, "height")):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
            raise ValueError(f"{n}: expected an integer >= 1, got {v!r}")
    n = int(max(width, height)).bit_length()  # floor(log2 m) + 1
    return [(max(1, int(width) >> i), max(1, int(height) >> i)) for i in range(n)]


def mip_storage_overhead(width: int, height: int) -> float:
    """Total texels of the pyramid over the texels of level 0, seed "The storage
    overhead of mipmap is 4/3" (the limit for large square textures:
    ``sum 4^-i = 4/3``; a finite ``2^k`` square gives ``(4^(k+1) - 1) / (3 4^k)``).

    >>> mip_storage_overhead(2, 2)
    1.25
    """
    sizes = mip_level_sizes(width, height)
    return sum(w * h for w, h in sizes) / (width * height)


def _downsample_axis(img: Array, axis: int, new_n: int) -> Array:
    """Area-weighted box: child ``k`` averages the parent interval
    ``[k n / new_n, (k + 1) n / new_n)`` (the 2-tap box for even n, 3 taps for odd).
    Halving an even axis takes :func:`_halve_axis`; the same values as
    :func:`_downsample_axis_literal` (bit for bit)."""
    n = img.shape[axis]
    if new_n == n:
        return img
    if n == 2 * new_n:
        return _halve_axis(img, axis)
    return _downsample_axis_literal(img, axis, new_n)


def _halve_axis(img: Array, axis: int) -> Array:
    """The 2-tap box of an even axis, ``x_{2k} / 2 + x_{2k+1} / 2 + 0``: bit for bit
    :func:`_downsample_axis_literal`'s ``((0 + x_{2k} / 2) + x_{2k+1} / 2) + 0 x_{2k+2}``
    (its weights are 1/2, 1/2 and 0 here). Both leading ``0 +`` and the last ``+ 0`` only
    turn a -0 into +0, and the literal sum before its last term is never -0, so a
    ``+ (-0)`` there changes nothing."""
    even = [slice(None)] * img.ndim
    odd = list(even)
    even[axis], odd[axis] = slice(0, None, 2), slice(1, None, 2)
    out = np.multiply(img[tuple(even)], 0.5)
    out += img[tuple(odd)] * 0.5
    out += 0.0
    return out


def _downsample_axis_literal(img: Array, axis: int, new_n: int) -> Array:
    """:func:`_downsample_axis` for any ``new_n <= n``: every child's 3 taps with their
    overlap weights (the literal form :func:`_halve_axis` is tested against)."""
    n = img.shape[axis]
    if new_n == n:
        return img
    k = np.arange(new_n)[:, None]
    p = (k * n) // new_n + np.arange(3)[None, :]  # each child overlaps <= 3 parents
    # overlap of child [k n, (k+1) n] with parent [p new_n, (p+1) new_n], in 1/new_n units
    ov = np.minimum((k + 1) * n, (p + 1) * new_n) - np.maximum(k * n, p * new_n)
    wts = np.clip(ov, 0, None) / n
    p = np.clip(p, 0, n - 1)
    shape = [1] * img.ndim
    out = 0.0
    for tap in range(3):
        shape[axis] = new_n
        out = out + wts[:, tap].reshape(shape) * np.take(img, p[:, tap], axis=axis)
    return np.asarray(out, dtype=np.float64)


def downsample(image: ArrayLike, width: int | None = None, height: int | None = None) -> Array:
    """One mip step: box-filter an image to ``(width, height)`` (default: the next level
    ``max(1, floor(w/2)) x max(1, floor(h/2))``).

    Even sizes: the 2 x 2 box (seed "Mipmap hierarchy"; GL leaves the filter to the
    implementation and recommends a box). Odd sizes: each child texel averages exactly
    the parent area it covers (``n / floor(n/2)`` parent texels, so a 3-tap filter with
    weights like 2/5, 2/5, 1/5), which keeps every level's mean equal to the image's
    mean, instead of dropping the last row or column.
    """
    img3, squeeze = _tex(image, "image")
    h, w = img3.shape[:2]
    nw = max(1, w // 2) if width is None else int(width)
    nh = max(1, h // 2) if height is None else int(height)
    if not (1 <= nw <= w and 1 <= nh <= h):
        raise ValueError(f"width, height: expected 1..{w} and 1..{h}, got {nw}, {nh}")
    out = _downsample_axis(_downsample_axis(img3, 1, nw), 0, nh)
    return _out(out, squeeze)


def mip_pyramid(image: ArrayLike) -> list[Array]:
    """The mipmap hierarchy, seed "Mipmap": level 0 is the image, level ``i + 1`` is
    :func:`downsample` of level ``i``, with the GL sizes of :func:`mip_level_sizes`
    (down to 1 x 1). Returns float64 arrays shaped like the image.

    Even sizes use the 2 x 2 box. Odd sizes (``n -> floor(n/2)``) use the area-weighted
    box of :func:`downsample` (3 taps), so every level, and the final 1 x 1 texel, has
    exactly the image's mean.

    >>> [p.shape for p in mip_pyramid(np.ones((4, 8)))]
    [(4, 8), (2, 4), (1, 2), (1, 1)]
    """
    img3, squeeze = _tex(image, "image")
    h, w = img3.shape[:2]
    levels = [img3]
    for lw, lh in mip_level_sizes(w, h)[1:]:
        prev = levels[-1]
        levels.append(_downsample_axis(_downsample_axis(prev, 1, lw), 0, lh))
    return [_out(lv, squeeze) for lv in levels]


def _pyramid(pyramid: Sequence[ArrayLike] | ArrayLike) -> tuple[list[Array], bool]:
    if isinstance(pyramid, np.ndarray):
        pyramid = mip_pyramid(pyramid)
    if not isinstance(pyramid, (list, tuple)) or len(pyramid) == 0:
        raise ValueError("pyramid: expected a non-empty list of levels (see mip_pyramid)")
    levels = []
    squeeze = False
    for k, lv in enumerate(pyramid):
        a, sq = _tex(lv, f"pyramid[{k}]")
        levels.append(a)
        squeeze = sq if k == 0 else squeeze
    h, w = levels[0].shape[:2]
    sizes = mip_level_sizes(w, h)
    if len(levels) > len(sizes):
        raise ValueError(f"pyramid: a {w}x{h} texture has at most {len(sizes)} levels")
    for k, (a, (lw, lh)) in enumerate(zip(levels, sizes, strict=False)):
        if a.shape[:2] != (lh, lw) or a.shape[2] != levels[0].shape[2]:
            raise ValueError(
                f"pyramid[{k}]: expected shape {(lh, lw)} with {levels[0].shape[2]} channels"
                f" (GL level sizes), got {a.shape}"
            )
    return levels, squeeze


# -------------------------------------------------------------------- level of detail


def _norm2(a: Array, b: Array) -> Array:
    """``sqrt(a^2 + b^2)`` without overflow, exact under scaling by powers of two."""
    a, b = np.abs(a), np.abs(b)
    m = np.maximum(a, b)
    with np.errstate(invalid="ignore", divide="ignore"):
        r = m * np.sqrt((a / m) ** 2 + (b / m) ** 2)
    r = np.where(m == 0.0, 0.0, r)
    return np.where(np.isinf(m), np.inf, r)


def _log2(x: Array) -> Array:
    with np.errstate(divide="ignore"):
        return np.log2(x)


def scale_factor(dudx: ArrayLike, dvdx: ArrayLike, dudy: ArrayLike, dvdy: ArrayLike) -> Array:
    """The scale factor, seed "Computing mipmap level D":
    ``L = max(sqrt((du/dx)^2 + (dv/dx)^2), sqrt((du/dy)^2 + (dv/dy)^2))``, GL 4.6
    section 8.14.1's rho (derivatives in texels of level 0)."""
    a, b, c, d = _derivs(dudx, dvdx, dudy, dvdy)
    return np.maximum(_norm2(a, b), _norm2(c, d))


def mip_level(
    dudx: ArrayLike,
    dvdx: ArrayLike,
    dudy: ArrayLike,
    dvdy: ArrayLike,
    bias: float = 0.0,
    lod_min: float = -np.inf,
    lod_max: float = np.inf,
) -> Array:
    """Level of detail ``lambda``: seed "D = log2 L" with L from :func:`scale_factor`;
    GL 4.6 section 8.14.1: ``lambda_base = log2 rho``, ``lambda' = lambda_base + bias``,
    ``lambda = clamp(lambda', lod_min, lod_max)``.

    ``lambda <= 0`` is magnification (seed "texture too small"). All-zero derivatives give
    ``-inf`` (a point footprint: magnification, never NaN, hard case 12); infinite
    derivatives give ``+inf`` before the clamp. GL also clamps the bias to
    ``+-MAX_TEXTURE_LOD_BIAS``; pass an already-clamped bias.

    >>> float(mip_level(2.0, 0.0, 0.0, 2.0)), float(mip_level(0, 0, 0, 0))
    (1.0, -inf)
    """
    lo, hi = _lod_range(lod_min, lod_max)
    bias = float(bias)
    if not np.isfinite(bias):
        raise ValueError(f"bias: expected a finite number, got {bias}")
    lam = _log2(scale_factor(dudx, dvdx, dudy, dvdy)) + bias
    return np.clip(lam, lo, hi)


def lod_bounds(
    dudx: ArrayLike,
    dvdx: ArrayLike,
    dudy: ArrayLike,
    dvdy: ArrayLike,
    spec: str = "gl",
    bias: float = 0.0,
    lod_min: float = -np.inf,
    lod_max: float = np.inf,
) -> tuple[Array, Array]:
    """The interval of ``lambda`` a conformant implementation may produce, from the
    approximations of rho each spec allows (no derivative or log2 precision terms):

    * ``spec="gl"`` (GL 4.6 section 8.14.1, used by dEQP's ``tcuTexLookupVerifier``):
      ``max(m_u, m_v) <= f <= m_u + m_v`` with ``m_u = max(|du/dx|, |du/dy|)``,
      ``m_v = max(|dv/dx|, |dv/dy|)``;
    * ``spec="vulkan"`` (Vulkan 1.3 "Scale Factor Operation"), per axis
      ``max(|du/dx|, |dv/dx|) <= f_x <= sqrt(2) (|du/dx| + |dv/dx|)``, likewise ``f_y``,
      and ``rho = max(f_x, f_y)``.

    Both contain the exact rho of :func:`mip_level`. Returns ``(lambda_lo, lambda_hi)``
    after bias and clamp.

    >>> [float(x) for x in lod_bounds(1.0, 0.0, 0.0, 1.0)]
    [0.0, 1.0]
    >>> [float(x) for x in lod_bounds(1.0, 0.0, 0.0, 1.0, spec="vulkan")]
    [0.0, 0.5]
    """
    a, b, c, d = (np.abs(x) for x in _derivs(dudx, dvdx, dudy, dvdy))
    lo_r, hi_r = _lod_range(lod_min, lod_max)
    if spec == "gl":
        mu, mv = np.maximum(a, c), np.maximum(b, d)
        lam_lo, lam_hi = _log2(np.maximum(mu, mv)), _log2(mu + mv)
    elif spec == "vulkan":
        lam_lo = _log2(np.maximum(np.maximum(a, b), np.maximum(c, d)))
        lam_hi = 0.5 + _log2(np.maximum(a + b, c + d))  # log2(sqrt(2) x)
    else:
        raise ValueError(f"spec: expected 'gl' or 'vulkan', got {spec!r}")
    bias = float(bias)
    if not np.isfinite(bias):
        raise ValueError(f"bias: expected a finite number, got {bias}")
    return np.clip(lam_lo + bias, lo_r, hi_r), np.clip(lam_hi + bias, lo_r, hi_r)


def select_level_nearest(lod: ArrayLike, q: int) -> IArray:
    """The mip level of ``*_MIPMAP_NEAREST``, GL 4.6 section 8.14.3 (Vulkan
    "Image Level(s) Selection", preferred rounding): ``d = ceil(lambda + 1/2) - 1``
    clamped to ``[0, q]`` (so ``d = 0`` for ``lambda <= 1/2``; ties round down).

    >>> select_level_nearest([-5, 0.5, 0.51, 1.5, 1.51, np.inf], 3).tolist()
    [0, 0, 1, 1, 2, 3]
    """
    lam = np.asarray(lod, dtype=np.float64)
    if np.any(np.isnan(lam)):
        raise ValueError("lod: must not be NaN")
    d = np.clip(lam, 0.0, float(q))
    return (np.ceil(d + 0.5) - 1.0).astype(np.int64)


def select_levels_linear(lod: ArrayLike, q: int) -> tuple[IArray, IArray, Array]:
    """The two levels and weight of ``*_MIPMAP_LINEAR``, GL 4.6 section 8.14.3:
    ``d1 = floor(lambda)``, ``d2 = d1 + 1`` (both ``q`` once ``lambda >= q``), and
    ``tau = (1 - frac(lambda)) tau_1 + frac(lambda) tau_2``; ``lambda`` clamped to
    ``[0, q]`` first (Vulkan's ``d'``). Returns ``(d1, d2, frac)``.

    >>> d1, d2, f = select_levels_linear([0.25, 2.0, 9.0], 3)
    >>> d1.tolist(), d2.tolist(), f.tolist()
    ([0, 2, 3], [1, 3, 3], [0.25, 0.0, 0.0])
    """
    lam = np.asarray(lod, dtype=np.float64)
    if np.any(np.isnan(lam)):
        raise ValueError("lod: must not be NaN")
    d = np.clip(lam, 0.0, float(q))
    d1 = np.floor(d)
    return d1.astype(np.int64), np.minimum(d1 + 1.0, q).astype(np.int64), d - d1


def _per_level(levels: list[Array], d: IArray, s: Array, t: Array, filt: str,
               ws: str, wt: str, border: Array) -> Array:
    out = np.empty(s.shape + (levels[0].shape[2],))
    for lvl in np.unique(d):
        m = d == lvl
        out[m] = _filter(levels[int(lvl)], s[m], t[m], filt, ws, wt, border)
    return out


def _sample_mipmap(levels: list[Array], s: Array, t: Array, lam: Array, min_filter: str,
                   mip_filter: str, mag_filter: str, ws: str, wt: str, border: Array) -> Array:
    q = len(levels) - 1
    c = 0.5 if (mag_filter == "linear" and min_filter == "nearest" and mip_filter != "none") else 0.0
    out = np.empty(s.shape + (levels[0].shape[2],))
    mag = lam <= c
    if np.any(mag):
        out[mag] = _filter(levels[0], s[mag], t[mag], mag_filter, ws, wt, border)
    mi = ~mag
    if not np.any(mi):
        return out
    sm, tm, lm = s[mi], t[mi], lam[mi]
    if mip_filter == "none":
        out[mi] = _filter(levels[0], sm, tm, min_filter, ws, wt, border)
    elif mip_filter == "nearest":
        out[mi] = _per_level(levels, select_level_nearest(lm, q), sm, tm, min_filter, ws, wt, border)
    else:
        d1, d2, f = select_levels_linear(lm, q)
        t1 = _per_level(levels, d1, sm, tm, min_filter, ws, wt, border)
        t2 = _per_level(levels, d2, sm, tm, min_filter, ws, wt, border)
        out[mi] = (1.0 - f)[:, None] * t1 + f[:, None] * t2
    return out


def sample_mipmap(
    pyramid: Sequence[ArrayLike] | ArrayLike,
    s: ArrayLike,
    t: ArrayLike,
    lod: ArrayLike,
    min_filter: str = "linear",
    mip_filter: str = "linear",
    mag_filter: str = "linear",
    wrap: str | Sequence[str] = "repeat",
    border: ArrayLike = 0.0,
) -> Array:
    """Mipmapped texture lookup at level of detail ``lod`` (GL 4.6 sections 8.14-8.14.3).

    ``lambda <= c`` is magnification: ``mag_filter`` on level 0, with ``c = 1/2`` when
    ``mag_filter`` is linear and ``min_filter`` nearest with mipmapping
    (``NEAREST_MIPMAP_*``), else ``c = 0`` (GL 4.6 section 8.14). Otherwise
    ``mip_filter``: ``"none"`` (plain NEAREST / LINEAR on level 0), ``"nearest"``
    (:func:`select_level_nearest`) or ``"linear"`` (:func:`select_levels_linear`), each
    level filtered with ``min_filter``. ``pyramid`` is a list from :func:`mip_pyramid`
    (a prefix is fine, as with ``TEXTURE_MAX_LEVEL``) or an image, whose pyramid is
    then built. ``lod`` may be +-inf, not NaN.
    """
    levels, squeeze = _pyramid(pyramid)
    min_filter = _filter_name(min_filter, "min_filter")
    mag_filter = _filter_name(mag_filter, "mag_filter")
    if mip_filter not in ("none", "nearest", "linear"):
        raise ValueError(f"mip_filter: expected 'none', 'nearest' or 'linear', got {mip_filter!r}")
    ws, wt = _wrap_pair(wrap)
    b = _border(border, levels[0].shape[2])
    sv, tv = _coords(s, t)
    lam = np.asarray(lod, dtype=np.float64)
    if np.any(np.isnan(lam)):
        raise ValueError("lod: must not be NaN (+-inf is allowed)")
    sv, tv, lam = (np.array(a) for a in np.broadcast_arrays(sv, tv, lam))
    shape = sv.shape
    out = _sample_mipmap(levels, sv.ravel(), tv.ravel(), lam.ravel(), min_filter, mip_filter,
                         mag_filter, ws, wt, b)
    return _out(out.reshape(shape + (levels[0].shape[2],)), squeeze)


def sample_nearest_mipmap(
    pyramid: Sequence[ArrayLike] | ArrayLike,
    s: ArrayLike,
    t: ArrayLike,
    lod: ArrayLike,
    filter: str = "linear",
    wrap: str | Sequence[str] = "repeat",
    border: ArrayLike = 0.0,
) -> Array:
    """``LINEAR_MIPMAP_NEAREST`` (``filter="linear"``) or ``NEAREST_MIPMAP_NEAREST``: one
    level ``d = ceil(lambda + 1/2) - 1`` clamped to ``[0, q]`` (seed "D needs to round
    to the nearest integer level"; GL 4.6 section 8.14.3), filtered within the level.
    The magnification filter is ``filter`` too."""
    return sample_mipmap(pyramid, s, t, lod, filter, "nearest", filter, wrap, border)


def sample_trilinear(
    pyramid: Sequence[ArrayLike] | ArrayLike,
    s: ArrayLike,
    t: ArrayLike,
    lod: ArrayLike,
    wrap: str | Sequence[str] = "repeat",
    border: ArrayLike = 0.0,
) -> Array:
    """``LINEAR_MIPMAP_LINEAR``, seed "Trilinear interpolation: linear interpolation
    based on continuous D value": bilinear on levels ``floor(lambda)`` and
    ``floor(lambda) + 1`` (clamped to q), then ``(1 - frac) tau_1 + frac tau_2``;
    bilinear on level 0 when ``lambda <= 0`` (GL 4.6 section 8.14.3).

    >>> pyr = mip_pyramid(np.array([[0.0, 4.0], [4.0, 0.0]]))   # level 1 is [[2]]
    >>> float(sample_trilinear(pyr, 0.25, 0.75, 0.5))
    1.0
    """
    return sample_mipmap(pyramid, s, t, lod, "linear", "linear", "linear", wrap, border)


# ---------------------------------------------------------------------- anisotropy


class Anisotropy(NamedTuple):
    """Per-sample anisotropic footprint (see :func:`anisotropy`)."""

    n: IArray  #: number of probes
    ratio: Array  #: the divisor of ``P_max`` in the level of detail (N or eta)
    lod: Array  #: ``log2(P_max / ratio)`` before bias and clamp
    major_x: NDArray[np.bool_]  #: probes along the x derivative (``P_x > P_y``)
    p_max: Array
    p_min: Array


def anisotropy(
    dudx: ArrayLike,
    dvdx: ArrayLike,
    dudy: ArrayLike,
    dvdy: ArrayLike,
    max_anisotropy: float = 16.0,
    spec: str = "ext",
) -> Anisotropy:
    """Degree of anisotropy, EXT_texture_filter_anisotropic (GL 4.6 core):
    ``P_x = |(du/dx, dv/dx)|``, ``P_y = |(du/dy, dv/dy)|``, ``P_max``, ``P_min`` their max
    and min, ``N = min(ceil(P_max / P_min), maxAniso)``, ``lambda' = log2(P_max / N)``.

    ``spec="vulkan"`` uses Vulkan's ``eta = min(P_max / P_min, maxAniso)``,
    ``N = ceil(eta)``, ``lambda = log2(P_max / eta)``. Degenerate footprints follow
    Vulkan's rules in both (hard case 12): ``P_max = P_min = 0`` (a point) gives
    ``eta = 1`` (one probe, ``lambda = -inf``: magnification); ``P_min = 0 < P_max`` (a
    line) gives ``eta = maxAniso``. The probe count is ``ceil(N)`` for a non-integer
    ``maxAniso``. No NaN: ratios are formed only where defined.

    >>> a = anisotropy(8.0, 0.0, 0.0, 2.0)
    >>> int(a.n), float(a.lod), bool(a.major_x)
    (4, 1.0, True)
    """
    if spec not in ("ext", "vulkan"):
        raise ValueError(f"spec: expected 'ext' or 'vulkan', got {spec!r}")
    ma = float(max_anisotropy)
    if not np.isfinite(ma) or ma < 1.0:
        raise ValueError(f"max_anisotropy: expected a finite number >= 1, got {max_anisotropy!r}")
    a, b, c, d = _derivs(dudx, dvdx, dudy, dvdy)
    px, py = _norm2(a, b), _norm2(c, d)
    pmax, pmin = np.maximum(px, py), np.minimum(px, py)
    point = pmax == 0.0
    line = (pmin == 0.0) & ~point
    both_inf = np.isinf(pmin)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        r = pmax / pmin
    r = np.where(point | both_inf, 1.0, np.where(line, np.inf, r))
    ratio = np.minimum(np.ceil(r), ma) if spec == "ext" else np.minimum(r, ma)
    n = np.ceil(ratio).astype(np.int64)
    with np.errstate(divide="ignore"):
        lod = np.log2(pmax / ratio)
    return Anisotropy(n, ratio, lod, px > py, pmax, pmin)


class _Footprint(NamedTuple):
    """:func:`sample_anisotropic`'s validated inputs and per-query probe line."""

    levels: list[Array]
    squeeze: bool
    shape: tuple[int, ...]
    s: Array  #: (m,) texture coordinates of the queries
    t: Array
    lam: Array  #: (m,) ``lambda'`` after bias and clamp
    ds: Array  #: (m,) the major axis in texture units (``du / w_0``, ``dv / h_0``)
    dt: Array
    n: IArray  #: (m,) probes per query
    ws: str
    wt: str
    border: Array


def _footprint(pyramid: Sequence[ArrayLike] | ArrayLike, s: ArrayLike, t: ArrayLike, dudx: ArrayLike,
               dvdx: ArrayLike, dudy: ArrayLike, dvdy: ArrayLike, max_anisotropy: float, bias: float,
               lod_min: float, lod_max: float, spec: str, mip_filter: str,
               wrap: str | Sequence[str], border: ArrayLike) -> _Footprint:
    """The arguments of :func:`sample_anisotropic` checked, and each query's probe count,
    ``lambda'`` and major axis (:func:`anisotropy`), flattened."""
    levels, squeeze = _pyramid(pyramid)
    if mip_filter not in ("nearest", "linear"):
        raise ValueError(f"mip_filter: expected 'nearest' or 'linear', got {mip_filter!r}")
    lo, hi = _lod_range(lod_min, lod_max)
    ws, wt = _wrap_pair(wrap)
    b = _border(border, levels[0].shape[2])
    sv, tv = _coords(s, t)
    a, bb, c, d = _derivs(dudx, dvdx, dudy, dvdy)
    sv, tv, a, bb, c, d = (np.array(x) for x in np.broadcast_arrays(sv, tv, a, bb, c, d))
    an = anisotropy(a, bb, c, d, max_anisotropy, spec)
    lam = np.clip(an.lod + float(bias), lo, hi).ravel()
    h0, w0 = levels[0].shape[:2]
    ds = np.where(an.major_x, a, c).ravel() / w0
    dt = np.where(an.major_x, bb, d).ravel() / h0
    ds = np.where(np.isfinite(ds), ds, 0.0)  # infinite footprints land on the last level
    dt = np.where(np.isfinite(dt), dt, 0.0)
    return _Footprint(levels, squeeze, sv.shape, sv.ravel(), tv.ravel(), lam, ds, dt, an.n.ravel(),
                      ws, wt, b)


def sample_anisotropic(
    pyramid: Sequence[ArrayLike] | ArrayLike,
    s: ArrayLike,
    t: ArrayLike,
    dudx: ArrayLike,
    dvdx: ArrayLike,
    dudy: ArrayLike,
    dvdy: ArrayLike,
    max_anisotropy: float = 16.0,
    bias: float = 0.0,
    lod_min: float = -np.inf,
    lod_max: float = np.inf,
    spec: str = "ext",
    mip_filter: str = "linear",
    wrap: str | Sequence[str] = "repeat",
    border: ArrayLike = 0.0,
) -> Array:
    """Anisotropic filtering, seed "Anisotropic Filtering", as the
    EXT_texture_filter_anisotropic example (and the Vulkan note) describe it: ``N``
    trilinear probes at ``lambda'`` (:func:`anisotropy`, plus bias and clamp) along the
    major axis,

    ``tau = 1/N sum_{i=1..N} tau(u(x - 1/2 + i/(N+1), y), v(x - 1/2 + i/(N+1), y))``

    when ``P_x > P_y``, else the same along y: probe ``i`` sits at
    ``(s, t) + (-1/2 + i/(N+1)) (du/dx / w_0, dv/dx / h_0)``. One probe at (s, t) for
    isotropic footprints, so the result is then :func:`sample_trilinear` at
    ``log2 P_max``. ``mip_filter`` ``"nearest"`` gives the LINEAR_MIPMAP_NEAREST variant.

    The same values as :func:`sample_anisotropic_literal` (bit for bit): only the probes
    that exist are formed, and every probe's bilinear lookups on its levels
    (GL 4.6 section 8.14.3) are one pass over all levels at once (:func:`_mipmap_probes`)
    instead of one pass per level, on chunks of about ``_PROBE_CHUNK`` probes.
    """
    fp = _footprint(pyramid, s, t, dudx, dvdx, dudy, dvdy, max_anisotropy, bias, lod_min, lod_max,
                    spec, mip_filter, wrap, border)
    flat = _flat_pyramid(fp.levels, fp.border)
    n, nc = fp.n, fp.levels[0].shape[2]
    k = int(n.max()) if n.size else 1
    out = np.empty((nc, n.size))
    ends = np.cumsum(n)
    start = 0
    while start < n.size:  # queries in chunks of about _PROBE_CHUNK probes
        before = ends[start] - n[start]
        stop = start + max(1, int(np.searchsorted(ends[start:] - before, _PROBE_CHUNK, side="right")))
        sl = slice(start, stop)
        out[:, sl] = _anisotropic_queries(flat, fp.s[sl], fp.t[sl], fp.lam[sl], fp.ds[sl], fp.dt[sl], n[sl],
                                          k, mip_filter, fp.ws, fp.wt)
        start = stop
    return _out(np.ascontiguousarray(out.T).reshape(fp.shape + (nc,)), fp.squeeze)


#: Probes per pass of :func:`sample_anisotropic`: its temporaries stay in cache and are reused.
_PROBE_CHUNK = 1 << 13


def _anisotropic_queries(flat: _FlatPyramid, s: Array, t: Array, lam: Array, ds: Array, dt: Array,
                         n: IArray, k: int, mip_filter: str, ws: str, wt: str) -> Array:
    """The EXT sum of :func:`sample_anisotropic` for some queries, as (C, m): the probes
    ``i = 1..N`` of each query in order, sampled by :func:`_mipmap_probes`, put in the
    literal form's ``k`` slots (the same ``k = max N`` of the whole batch: numpy's sum
    over them, sequential or pairwise by layout, is then the same) and divided by N."""
    q = np.repeat(np.arange(n.size), n)  # the query of each probe
    first = np.cumsum(n) - n
    i = np.arange(q.size) - first[q] + 1
    off = -0.5 + i / (n[q] + 1.0)
    ps = s[q] + off * ds[q]
    pt = t[q] + off * dt[q]
    acc = np.zeros((n.size, k, flat.table.shape[0]))  # the literal form's slots, summed as it does
    acc[q, i - 1] = _mipmap_probes(flat, _clip_coord(ps), _clip_coord(pt), lam[q], mip_filter, ws, wt).T
    return (acc.sum(axis=1) / n[:, None]).T


def sample_anisotropic_literal(
    pyramid: Sequence[ArrayLike] | ArrayLike,
    s: ArrayLike,
    t: ArrayLike,
    dudx: ArrayLike,
    dvdx: ArrayLike,
    dudy: ArrayLike,
    dvdy: ArrayLike,
    max_anisotropy: float = 16.0,
    bias: float = 0.0,
    lod_min: float = -np.inf,
    lod_max: float = np.inf,
    spec: str = "ext",
    mip_filter: str = "linear",
    wrap: str | Sequence[str] = "repeat",
    border: ArrayLike = 0.0,
) -> Array:
    """:func:`sample_anisotropic` written as the EXT sum: every query's ``k = max N``
    probe slots ``i = 1..k`` (slots past its ``N`` stay 0), the valid probes sampled with
    :func:`sample_mipmap`'s level by level lookup, and ``1/N`` times the sum over the
    slots (kept as the literal form the fast one is tested against)."""
    fp = _footprint(pyramid, s, t, dudx, dvdx, dudy, dvdy, max_anisotropy, bias, lod_min, lod_max,
                    spec, mip_filter, wrap, border)
    n, nc = fp.n, fp.levels[0].shape[2]
    k = int(n.max()) if n.size else 1
    i = np.arange(1, k + 1)[None, :]
    valid = i <= n[:, None]
    off = -0.5 + i / (n[:, None] + 1.0)
    ps = fp.s[:, None] + off * fp.ds[:, None]
    pt = fp.t[:, None] + off * fp.dt[:, None]
    lamk = np.broadcast_to(fp.lam[:, None], valid.shape)
    acc = np.zeros(valid.shape + (nc,))
    acc[valid] = _sample_mipmap(fp.levels, _clip_coord(ps[valid]), _clip_coord(pt[valid]),
                                lamk[valid], "linear", mip_filter, "linear", fp.ws, fp.wt, fp.border)
    out = acc.sum(axis=1) / n[:, None]
    return _out(out.reshape(fp.shape + (nc,)), fp.squeeze)


class _FlatPyramid(NamedTuple):
    """Every level's texels in one table, channel by channel: ``table[c]`` holds each
    level row by row as stored (row 0 at the top) from ``start[l]``, then the border
    color as the last entry."""

    table: Array  #: (C, sum w_l h_l + 1)
    width: IArray
    height: IArray
    start: IArray
    pow2: bool  #: every width and height a power of two


def _flat_pyramid(levels: list[Array], border: Array) -> _FlatPyramid:
    nc = levels[0].shape[2]
    sizes = [lv.shape[0] * lv.shape[1] for lv in levels]
    start = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    table = np.empty((nc, start[-1] + 1))
    for lv, a, b in zip(levels, start[:-1], start[1:], strict=True):
        table[:, a:b] = lv.reshape(-1, nc).T
    table[:, -1] = border
    width = np.array([lv.shape[1] for lv in levels], np.int64)
    height = np.array([lv.shape[0] for lv in levels], np.int64)
    pow2 = not (np.any(width & (width - 1)) or np.any(height & (height - 1)))
    return _FlatPyramid(table, width, height, start[:-1], pow2)


def _bilinear_levels(fp: _FlatPyramid, lvl: IArray, s: Array, t: Array, ws: str, wt: str,
                     buffers: tuple[Array, Array, Array]) -> Array:
    """:func:`_bilinear` of query ``k`` on level ``lvl[k]``, all queries at once: the same
    operations on the same values, with each query's level size (``w``, ``h``) and texels
    from the flat table. Returns (C, m) in the last of ``buffers`` (three (C, m) arrays,
    the others scratch): ``lerp(x, v0, v1) = v0 + x (v1 - v0)`` is done in place (IEEE
    sums and products commute), which spares fresh temporaries."""
    w, h = fp.width[lvl], fp.height[lvl]
    u = _clip_coord(s * w) - 0.5
    v = _clip_coord(t * h) - 0.5
    fi, fj = np.floor(u), np.floor(v)
    alpha = u - fi
    beta = v - fj
    i0, i1 = _wrap_float(fi, w, ws, fp.pow2), _wrap_float(fi + 1.0, w, ws, fp.pow2)
    j0, j1 = _wrap_float(fj, h, wt, fp.pow2), _wrap_float(fj + 1.0, h, wt, fp.pow2)
    start = fp.start[lvl]
    row0, row1 = start + (h - 1 - j0) * w, start + (h - 1 - j1) * w

    def texels(row: IArray, i: IArray, j: IArray, into: Array) -> Array:
        idx = row + i
        if "clamp_to_border" in (ws, wt):  # indices -1 and size select the border (_lookup)
            idx = np.where((i >= 0) & (i < w) & (j >= 0) & (j < h), idx, fp.table.shape[1] - 1)
        return np.take(fp.table, idx, axis=1, out=into)

    def lerp_into(x: Array, v0: Array, v1: Array) -> Array:  # v1 <- v0 + x (v1 - v0)
        np.subtract(v1, v0, out=v1)
        np.multiply(v1, x, out=v1)
        return np.add(v1, v0, out=v1)

    a, b, c = buffers
    u0 = lerp_into(alpha, texels(row0, i0, j0, a), texels(row0, i1, j0, b))  # u00, u10 -> u0 in b
    u1 = lerp_into(alpha, texels(row1, i0, j1, a), texels(row1, i1, j1, c))  # u01, u11 -> u1 in c
    return lerp_into(beta, u0, u1)


def _mipmap_probes(fp: _FlatPyramid, s: Array, t: Array, lam: Array, mip_filter: str,
                   ws: str, wt: str) -> Array:
    """``_sample_mipmap(levels, s, t, lam, "linear", mip_filter, "linear", ...)`` (GL 4.6
    sections 8.14 and 8.14.3, LINEAR within levels) in one pass over all levels, as
    (C, m): ``lambda <= 0`` is bilinear on level 0; else ``mip_filter`` ``"nearest"`` is
    bilinear on level :func:`select_level_nearest`, ``"linear"`` is
    ``(1 - frac) tau_1 + frac tau_2`` on the levels of :func:`select_levels_linear`."""
    q = len(fp.width) - 1
    bufs = [np.empty((fp.table.shape[0], s.size)) for _ in range(4)]
    if mip_filter == "nearest":  # level 0 for lambda <= 1/2, magnification included
        return _bilinear_levels(fp, select_level_nearest(lam, q), s, t, ws, wt, (bufs[0], bufs[1], bufs[2]))
    d1, d2, f = select_levels_linear(lam, q)  # d1 = 0 for lambda <= 0
    t1 = _bilinear_levels(fp, d1, s, t, ws, wt, (bufs[0], bufs[1], bufs[2]))
    t2 = _bilinear_levels(fp, d2, s, t, ws, wt, (bufs[0], bufs[1], bufs[3]))
    mag = np.flatnonzero(lam <= 0.0)
    tau_mag = t1[:, mag]
    np.multiply(t1, 1.0 - f, out=t1)
    np.multiply(t2, f, out=t2)
    np.add(t1, t2, out=t1)
    t1[:, mag] = tau_mag
    return t1


# ------------------------------------------------------------------------- ripmaps


def ripmap(image: ArrayLike) -> list[list[Array]]:
    """Ripmap, seed "Ripmaps and summed area tables: can look up axis-aligned
    rectangular zones": every combination of separate halvings in x and y.

    ``rip[j][i]`` has width ``max(1, floor(w / 2^i))`` and height
    ``max(1, floor(h / 2^j))`` for ``i <= floor(log2 w)``, ``j <= floor(log2 h)``,
    box-filtered like :func:`downsample` (the diagonal ``rip[k][k]`` is the mip pyramid
    for square textures). Storage approaches 4x the image.
    """
    img3, squeeze = _tex(image, "image")
    h, w = img3.shape[:2]
    nx, ny = w.bit_length(), h.bit_length()
    row0 = [img3]
    for i in range(1, nx):
        row0.append(_downsample_axis(row0[-1], 1, max(1, w >> i)))
    rows = [row0]
    for j in range(1, ny):
        rows.append([_downsample_axis(lv, 0, max(1, h >> j)) for lv in rows[-1]])
    return [[_out(lv, squeeze) for lv in row] for row in rows]


def sample_ripmap(
    rip: Sequence[Sequence[ArrayLike]],
    s: ArrayLike,
    t: ArrayLike,
    dudx: ArrayLike,
    dvdx: ArrayLike,
    dudy: ArrayLike,
    dvdy: ArrayLike,
    wrap: str | Sequence[str] = "repeat",
    border: ArrayLike = 0.0,
) -> Array:
    """Anisotropic ripmap lookup: separate levels of detail per axis from the footprint's
    axis-aligned bounding box, ``W_u = |du/dx| + |du/dy|``, ``W_v = |dv/dx| + |dv/dy|``
    (texels of level 0; for an axis-aligned footprint these are its side lengths),
    ``lambda_u = log2 W_u`` clamped to ``[0, floor(log2 w)]``, likewise ``lambda_v``;
    bilinear lookups in the 4 neighboring levels ``(floor, floor + 1)`` per axis, blended
    by the fractions (trilinear in each axis). Diagonal footprints are over-blurred
    (seed: "diagonal footprints still a problem").
    """
    if not isinstance(rip, (list, tuple)) or not rip or not isinstance(rip[0], (list, tuple)):
        raise ValueError("rip: expected a ripmap (list of rows of levels, see ripmap())")
    grid = [[_tex(lv, f"rip[{j}][{i}]") for i, lv in enumerate(row)] for j, row in enumerate(rip)]
    squeeze = grid[0][0][1]
    lv = [[g[0] for g in row] for row in grid]
    h, w = lv[0][0].shape[:2]
    nx, ny = w.bit_length(), h.bit_length()
    if len(lv) != ny or any(len(row) != nx for row in lv):
        raise ValueError(f"rip: a {w}x{h} ripmap has {ny} rows of {nx} levels")
    for j in range(ny):
        for i in range(nx):
            if lv[j][i].shape[:2] != (max(1, h >> j), max(1, w >> i)):
                raise ValueError(f"rip[{j}][{i}]: wrong shape {lv[j][i].shape}")
    ws, wt = _wrap_pair(wrap)
    b = _border(border, lv[0][0].shape[2])
    sv, tv = _coords(s, t)
    a, bb, c, d = _derivs(dudx, dvdx, dudy, dvdy)
    sv, tv, a, bb, c, d = (np.array(x).ravel() for x in np.broadcast_arrays(sv, tv, a, bb, c, d))
    shape = np.broadcast_shapes(np.shape(s), np.shape(t), np.shape(dudx), np.shape(dvdx),
                                np.shape(dudy), np.shape(dvdy))
    lu = np.clip(_log2(np.abs(a) + np.abs(c)), 0.0, nx - 1.0)
    lvv = np.clip(_log2(np.abs(bb) + np.abs(d)), 0.0, ny - 1.0)
    iu, jv = np.floor(lu), np.floor(lvv)
    fu, fv = lu - iu, lvv - jv
    iu, jv = iu.astype(np.int64), jv.astype(np.int64)
    out = np.zeros(sv.shape + (lv[0][0].shape[2],))
    for dj, wj in ((0, 1.0 - fv), (1, fv)):
        for di, wi in ((0, 1.0 - fu), (1, fu)):
            ii = np.minimum(iu + di, nx - 1)
            jj = np.minimum(jv + dj, ny - 1)
            wgt = wi * wj
            for key in np.unique(jj * nx + ii):
                m = (jj * nx + ii) == key
                tex = lv[int(key) // nx][int(key) % nx]
                out[m] += wgt[m][:, None] * _bilinear(tex, sv[m], tv[m], ws, wt, b)
    return _out(out.reshape(shape + (lv[0][0].shape[2],)), squeeze)


# ------------------------------------------------------------- summed-area tables


def summed_area_table(image: ArrayLike) -> Array:
    """Summed-area table (Crow 1984), seed "Ripmaps and summed area tables", in float64
    and zero-padded: ``S[r, c] = sum(image[:r, :c])`` in array order (row 0 at the top),
    shape (H + 1, W + 1[, C]), so ``S[0, :] = S[:, 0] = 0``.

    float64 regardless of the input dtype (hard case 18: a float32 table of a large
    texture holds sums ~1e6 whose spacing, ~0.1, swamps a single texel's value).

    >>> summed_area_table([[1, 2], [3, 4]]).tolist()
    [[0.0, 0.0, 0.0], [0.0, 1.0, 3.0], [0.0, 4.0, 10.0]]
    """
    img3, squeeze = _tex(image, "image")
    h, w, c = img3.shape
    sat = np.zeros((h + 1, w + 1, c))
    np.cumsum(np.cumsum(img3, axis=0, dtype=np.float64), axis=1, dtype=np.float64,
              out=sat[1:, 1:])
    return _out(sat, squeeze)


def _sat_at(sat3: Array, y: Array, x: Array) -> Array:
    """The SAT at real corner positions, bilinear between the integer corners: the
    exact integral of the piecewise-constant image over ``[0, y) x [0, x)``."""
    h, w = sat3.shape[0] - 1, sat3.shape[1] - 1
    # floor clipped to [0, n]: integer corners (also y = h, x = w) are read exactly
    y0 = np.clip(np.floor(y), 0, h).astype(np.int64)
    x0 = np.clip(np.floor(x), 0, w).astype(np.int64)
    fy, fx = (y - y0)[..., None], (x - x0)[..., None]
    y1, x1 = np.minimum(y0 + 1, h), np.minimum(x0 + 1, w)
    top = sat3[y0, x0] + fx * (sat3[y0, x1] - sat3[y0, x0])
    bot = sat3[y1, x0] + fx * (sat3[y1, x1] - sat3[y1, x0])
    return top + fy * (bot - top)


def _sat(sat: ArrayLike) -> tuple[Array, bool]:
    a = np.asarray(sat, dtype=np.float64)
    if a.ndim not in (2, 3) or a.shape[0] < 2 or a.shape[1] < 2:
        raise ValueError(f"sat: expected a (H+1, W+1[, C]) summed-area table, got {a.shape}")
    return (a[..., None], True) if a.ndim == 2 else (a, False)


def sat_box_sum(
    sat: ArrayLike, x0: ArrayLike, y0: ArrayLike, x1: ArrayLike, y1: ArrayLike
) -> Array:
    """Sum of the image over columns ``[x0, x1)`` and rows ``[y0, y1)`` (array order):
    ``S[y1, x1] - S[y0, x1] - S[y1, x0] + S[y0, x0]``, four lookups for any size.

    Real-valued corners are allowed: the table is interpolated bilinearly between
    integer corners, which gives the exact integral of the image taken as constant over
    each texel. Corners must satisfy ``0 <= x0 <= x1 <= W``, ``0 <= y0 <= y1 <= H``.
    """
    sat3, squeeze = _sat(sat)
    h, w = sat3.shape[0] - 1, sat3.shape[1] - 1
    c = [np.asarray(v, dtype=np.float64) for v in (x0, y0, x1, y1)]
    for v, n in zip(c, ("x0", "y0", "x1", "y1"), strict=True):
        if not np.all(np.isfinite(v)):
            raise ValueError(f"{n}: must be finite")
    xa, ya, xb, yb = np.broadcast_arrays(*c)
    if np.any(xa < 0) or np.any(xb > w) or np.any(xa > xb):
        raise ValueError(f"x0, x1: need 0 <= x0 <= x1 <= {w}")
    if np.any(ya < 0) or np.any(yb > h) or np.any(ya > yb):
        raise ValueError(f"y0, y1: need 0 <= y0 <= y1 <= {h}")
    total = _sat_at(sat3, yb, xb) - _sat_at(sat3, ya, xb) - _sat_at(sat3, yb, xa) + _sat_at(
        sat3, ya, xa
    )
    return _out(total, squeeze)


def sat_box_average(
    sat: ArrayLike, x0: ArrayLike, y0: ArrayLike, x1: ArrayLike, y1: ArrayLike
) -> Array:
    """Mean of the image over the box of :func:`sat_box_sum` (which must have positive
    area): the sum divided by ``(x1 - x0) (y1 - y0)``.

    >>> sat = summed_area_table(np.arange(16.0).reshape(4, 4))
    >>> float(sat_box_average(sat, 1, 1, 3, 3))   # mean of 5, 6, 9, 10
    7.5
    """
    area = (np.asarray(x1, dtype=np.float64) - x0) * (np.asarray(y1, dtype=np.float64) - y0)
    if np.any(area <= 0):
        raise ValueError("x0, y0, x1, y1: the box must have positive area")
    total = sat_box_sum(sat, x0, y0, x1, y1)
    return total / (area[..., None] if total.ndim > np.ndim(area) else area)


def sample_summed_area(
    sat: ArrayLike,
    s: ArrayLike,
    t: ArrayLike,
    dudx: ArrayLike,
    dvdx: ArrayLike,
    dudy: ArrayLike,
    dvdy: ArrayLike,
) -> Array:
    """Box-filtered lookup with a summed-area table (Crow 1984): the mean of the texture
    over the footprint's axis-aligned bounding box, ``W_u = |du/dx| + |du/dy|`` by
    ``W_v = |dv/dx| + |dv/dy|`` texels (each at least 1 texel), centered at
    ``(s w, t h)``; ``s, t`` are clamped to ``[0, 1]`` and the box is clipped to the
    texture (no wrap). Texel coordinates are uv (t up); the table is in array order.
    """
    sat3, squeeze = _sat(sat)
    h, w = sat3.shape[0] - 1, sat3.shape[1] - 1
    sv, tv = _coords(s, t)
    a, b, c, d = _derivs(dudx, dvdx, dudy, dvdy)
    sv, tv, a, b, c, d = (np.array(x) for x in np.broadcast_arrays(sv, tv, a, b, c, d))
    wu = np.clip(np.abs(a) + np.abs(c), 1.0, 4.0 * w)
    wv = np.clip(np.abs(b) + np.abs(d), 1.0, 4.0 * h)
    u = np.clip(sv, 0.0, 1.0) * w
    y = (1.0 - np.clip(tv, 0.0, 1.0)) * h  # rows from the top
    x0, x1 = np.clip(u - wu / 2, 0, w), np.clip(u + wu / 2, 0, w)
    y0, y1 = np.clip(y - wv / 2, 0, h), np.clip(y + wv / 2, 0, h)
    out = sat_box_average(sat3, x0, y0, x1, y1)
    return _out(out, squeeze)


# ----------------------------------------------------------------------------- EWA

_EWA_ALPHA = 2.0
_EWA_LUT_SIZE = 128
_EWA_LUT = np.exp(-_EWA_ALPHA * np.arange(_EWA_LUT_SIZE) / (_EWA_LUT_SIZE - 1)) - np.exp(-_EWA_ALPHA)


def _ewa_weight(r2: Array, lut: bool) -> Array:
    if lut:
        idx = np.minimum((r2 * _EWA_LUT_SIZE).astype(np.int64), _EWA_LUT_SIZE - 1)
        return _EWA_LUT[np.clip(idx, 0, _EWA_LUT_SIZE - 1)]
    return np.exp(-_EWA_ALPHA * r2) - np.exp(-_EWA_ALPHA)


def _ewa_level(tex3: Array, s: Array, t: Array, du0: Array, dv0: Array, du1: Array, dv1: Array,
               ws: str, wt: str, border: Array, lut: bool) -> Array:
    """pbrt-v4 MIPMap::EWA on one level; derivatives already in this level's texels."""
    h, w = tex3.shape[:2]
    nc = tex3.shape[2]
    if h == 1 and w == 1 and "clamp_to_border" not in (ws, wt):
        return np.broadcast_to(tex3[0, 0], s.shape + (nc,)).copy()
    u = s * w - 0.5
    v = t * h - 0.5
    A = dv0 * dv0 + dv1 * dv1 + 1.0
    B = -2.0 * (du0 * dv0 + du1 * dv1)
    C = du0 * du0 + du1 * du1 + 1.0
    inv_f = 1.0 / (A * C - B * B * 0.25)
    A, B, C = A * inv_f, B * inv_f, C * inv_f
    det = -B * B + 4.0 * A * C
    inv_det = 1.0 / det
    hs = 2.0 * inv_det * np.sqrt(np.maximum(det * C, 0.0))
    ht = 2.0 * inv_det * np.sqrt(np.maximum(A * det, 0.0))
    s0, s1 = np.ceil(u - hs), np.floor(u + hs)
    t0, t1 = np.ceil(v - ht), np.floor(v + ht)
    out = np.empty(s.shape + (nc,))
    ks = np.maximum(s1 - s0 + 1, 0).astype(np.int64)
    n = ks * np.maximum(t1 - t0 + 1, 0).astype(np.int64)
    budget = 1 << 21
    start = 0
    while start < s.size:  # queries in chunks of about `budget` box texels
        stop = start + max(1, int(np.searchsorted(np.cumsum(n[start:]), budget, side="right")))
        sl = slice(start, stop)
        out[sl] = _ewa_box_sums(tex3, n[sl], ks[sl], u[sl], v[sl], A[sl], B[sl], C[sl], s0[sl],
                                t0[sl], ws, wt, border, lut)
        start = stop
    return out


def _ewa_box_sums(tex3: Array, n: IArray, ks: IArray, u: Array, v: Array, A: Array, B: Array,
                  C: Array, s0: Array, t0: Array, ws: str, wt: str, border: Array,
                  lut: bool) -> Array:
    """EWA's weighted mean for m queries: every texel of each query's own bounding box
    (``n`` texels, ``ks`` per row) row by row, t outer and s inner, as pbrt's loop visits
    them; only texels inside the ellipse are fetched, and both sums accumulate in that
    visiting order (np.bincount adds its weights in input order), as
    :func:`sample_ewa_literal` does."""
    h, w = tex3.shape[:2]
    m = n.size
    kt = np.where(ks > 0, n // np.maximum(ks, 1), 0)
    row_q = np.repeat(np.arange(m), kt)  # one entry per box row
    row_j = t0[row_q] + (np.arange(row_q.size) - np.repeat(np.cumsum(kt) - kt, kt))
    row_n = ks[row_q]
    q = np.repeat(row_q, row_n)
    fi = s0[q] + (np.arange(q.size) - np.repeat(np.cumsum(row_n) - row_n, row_n))
    fj = np.repeat(row_j, row_n)
    ss = fi - u[q]
    tt = fj - v[q]
    r2 = A[q] * ss * ss + B[q] * ss * tt + C[q] * tt * tt
    inside = np.flatnonzero(r2 < 1.0)
    q, wgt = q[inside], _ewa_weight(r2[inside], lut)
    texels = _lookup(tex3, _wrap_float(fi[inside], w, ws), _wrap_float(fj[inside], h, wt), border)
    den = np.bincount(q, weights=wgt, minlength=m)
    num = np.stack([np.bincount(q, weights=wgt * texels[:, c], minlength=m)
                    for c in range(tex3.shape[2])], axis=-1)
    return num / den[:, None]


def _ewa_axes(a: Array, b: Array, c: Array, d: Array, max_anisotropy: float):
    """pbrt's major/minor choice and eccentricity clamp (level-0 texels)."""
    px, py = _norm2(a, b), _norm2(c, d)  # pbrt compares squared lengths (may overflow)
    swap = px < py
    du0, dv0 = np.where(swap, c, a), np.where(swap, d, b)
    du1, dv1 = np.where(swap, a, c), np.where(swap, b, d)
    longer, shorter = np.maximum(px, py), np.where(swap, px, py)
    clamp = (shorter * max_anisotropy < longer) & (shorter > 0)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        scale = np.where(clamp, longer / (shorter * max_anisotropy), 1.0)
        # an infinite scale only occurs with an infinite major axis, which never reads
        # the minor vector (the lookup is the last level's texel)
        return du0, dv0, du1 * scale, dv1 * scale, shorter * scale


def sample_ewa(
    pyramid: Sequence[ArrayLike] | ArrayLike,
    s: ArrayLike,
    t: ArrayLike,
    dudx: ArrayLike,
    dvdx: ArrayLike,
    dudy: ArrayLike,
    dvdy: ArrayLike,
    max_anisotropy: float = 8.0,
    wrap: str | Sequence[str] = "repeat",
    border: ArrayLike = 0.0,
    lut: bool = False,
) -> Array:
    """EWA filtering (Heckbert 1989), seed "EWA filtering: use multiple lookups, weighted
    average, mipmap hierarchy still helps, can handle irregular footprints", as pbrt-v4's
    ``MIPMap::Filter`` / ``MIPMap::EWA`` do it:

    1. the longer of the derivative vectors ``(du/dx, dv/dx)``, ``(du/dy, dv/dy)`` is the
       major axis; if ``minor * max_anisotropy < major`` the minor vector is scaled up
       to ``major / max_anisotropy`` (clamp the eccentricity);
    2. a zero minor axis (a point or a line footprint) falls back to bilinear on level 0;
    3. ``lod = max(0, log2 |minor|)``, and the result is
       ``lerp(frac(lod), EWA(floor(lod)), EWA(floor(lod) + 1))``; a level past the last
       gives the last (1 x 1) level's texel;
    4. on a level, with the axes in its texels, ``A = dv0^2 + dv1^2 + 1``,
       ``B = -2 (du0 dv0 + du1 dv1)``, ``C = du0^2 + du1^2 + 1`` (the ``+1`` regularizes
       degenerate ellipses, hard case 15), divided by ``F = AC - B^2/4``; every texel
       ``(i, j)`` in the ellipse's bounding box with
       ``r^2 = A ds^2 + B ds dt + C dt^2 < 1`` (``ds = i - (s w - 1/2)``, likewise dt)
       gets the Gaussian weight ``e^{-2 r^2} - e^{-2}``, and the result is the weighted
       mean.

    Differences from pbrt: float64; the weight is evaluated exactly unless
    ``lut=True`` (pbrt's 128-entry table); derivatives are in texels of level 0
    (pbrt's are in [0,1] texture units and its lod adds ``levels - 1``: the same for
    square power-of-two textures); t is up (pbrt flips t before the lookup). A 1 x 1
    level returns its texel directly unless a wrap mode is ``clamp_to_border``.
    :func:`sample_ewa_literal` is the per-texel loop.
    """
    levels, squeeze = _pyramid(pyramid)
    ma = float(max_anisotropy)
    if not np.isfinite(ma) or ma < 1.0:
        raise ValueError(f"max_anisotropy: expected a finite number >= 1, got {max_anisotropy!r}")
    ws, wt = _wrap_pair(wrap)
    b = _border(border, levels[0].shape[2])
    sv, tv = _coords(s, t)
    a, bb, c, d = _derivs(dudx, dvdx, dudy, dvdy)
    sv, tv, a, bb, c, d = (np.array(x) for x in np.broadcast_arrays(sv, tv, a, bb, c, d))
    shape = sv.shape
    sv, tv, a, bb, c, d = (x.ravel() for x in (sv, tv, a, bb, c, d))
    nc = levels[0].shape[2]
    h0, w0 = levels[0].shape[:2]
    nl = len(levels)
    out = np.empty(sv.shape + (nc,))
    du0, dv0, du1, dv1, shorter = _ewa_axes(a, bb, c, d, ma)
    fall = (shorter == 0.0) | ~np.isfinite(shorter)
    huge = np.isinf(shorter)
    if np.any(fall):
        out[fall] = _bilinear(levels[0], sv[fall], tv[fall], ws, wt, b)
    if np.any(huge):
        out[huge] = levels[-1][0, 0]
    ok = ~fall
    if np.any(ok):
        lod = np.maximum(0.0, np.log2(shorter[ok]))
        ilod = np.floor(lod)
        frac = lod - ilod
        ilod = np.minimum(ilod, nl).astype(np.int64)
        acc = np.zeros((int(ok.sum()), nc))
        for step, wgt in ((0, 1.0 - frac), (1, frac)):
            lvl_idx = ilod + step
            for lvl in np.unique(lvl_idx):
                m = lvl_idx == lvl
                idx = np.nonzero(ok)[0][m]
                if lvl >= nl:
                    val = np.broadcast_to(levels[-1][0, 0], (idx.size, nc))
                else:
                    tex = levels[int(lvl)]
                    lh, lw = tex.shape[:2]
                    sx, sy = lw / w0, lh / h0
                    val = _ewa_level(tex, sv[idx], tv[idx], du0[idx] * sx, dv0[idx] * sy,
                                     du1[idx] * sx, dv1[idx] * sy, ws, wt, b, lut)
                acc[m] += wgt[m][:, None] * val
        out[ok] = acc
    return _out(out.reshape(shape + (nc,)), squeeze)


def sample_ewa_literal(
    pyramid: Sequence[ArrayLike] | ArrayLike,
    s: ArrayLike,
    t: ArrayLike,
    dudx: ArrayLike,
    dvdx: ArrayLike,
    dudy: ArrayLike,
    dvdy: ArrayLike,
    max_anisotropy: float = 8.0,
    wrap: str | Sequence[str] = "repeat",
    border: ArrayLike = 0.0,
    lut: bool = False,
) -> Array:
    """:func:`sample_ewa` written as pbrt-v4's loops, one query and one texel at a time
    (slow; kept as the literal form the vectorized one is tested against)."""
    levels, squeeze = _pyramid(pyramid)
    ws, wt = _wrap_pair(wrap)
    bcol = _border(border, levels[0].shape[2])
    sv, tv = _coords(s, t)
    a, bb, c, d = _derivs(dudx, dvdx, dudy, dvdy)
    arrs = np.broadcast_arrays(sv, tv, a, bb, c, d)
    shape = arrs[0].shape
    flat = [x.ravel().tolist() for x in arrs]
    h0, w0 = levels[0].shape[:2]
    nl = len(levels)
    nc = levels[0].shape[2]
    res = []

    def texel(lvl: int, i: int, j: int) -> Array:
        tex = levels[lvl]
        hh, ww = tex.shape[:2]
        ii = int(wrap_index(i, ww, ws))
        jj = int(wrap_index(j, hh, wt))
        if 0 <= ii < ww and 0 <= jj < hh:
            return tex[hh - 1 - jj, ii]
        return bcol

    def ewa(lvl: int, st: tuple[float, float], d0: list[float], d1: list[float]) -> Array:
        if lvl >= nl:
            return levels[-1][0, 0]
        tex = levels[lvl]
        lh, lw = tex.shape[:2]
        if lh == 1 and lw == 1 and "clamp_to_border" not in (ws, wt):
            return tex[0, 0]
        x = st[0] * lw - 0.5
        y = st[1] * lh - 0.5
        u0, v0 = d0[0] * lw / w0, d0[1] * lh / h0
        u1, v1 = d1[0] * lw / w0, d1[1] * lh / h0
        A = v0 * v0 + v1 * v1 + 1
        B = -2 * (u0 * v0 + u1 * v1)
        C = u0 * u0 + u1 * u1 + 1
        inv_f = 1 / (A * C - B * B * 0.25)
        A, B, C = A * inv_f, B * inv_f, C * inv_f
        det = -B * B + 4 * A * C
        inv_det = 1 / det
        u_sqrt, v_sqrt = np.sqrt(max(det * C, 0.0)), np.sqrt(max(A * det, 0.0))
        s0, s1 = int(np.ceil(x - 2 * inv_det * u_sqrt)), int(np.floor(x + 2 * inv_det * u_sqrt))
        t0, t1 = int(np.ceil(y - 2 * inv_det * v_sqrt)), int(np.floor(y + 2 * inv_det * v_sqrt))
        total = np.zeros(nc)
        sum_w = 0.0
        for it in range(t0, t1 + 1):
            tt = it - y
            for is_ in range(s0, s1 + 1):
                ss = is_ - x
                r2 = A * ss * ss + B * ss * tt + C * tt * tt
                if r2 < 1:
                    wgt = float(_ewa_weight(np.array(r2), lut))
                    total = total + wgt * texel(lvl, is_, it)
                    sum_w += wgt
        return total / sum_w

    for s_, t_, a_, b_, c_, d_ in zip(*flat, strict=True):
        d0, d1 = [a_, b_], [c_, d_]
        if d0[0] ** 2 + d0[1] ** 2 < d1[0] ** 2 + d1[1] ** 2:
            d0, d1 = d1, d0
        longer = float(np.hypot(*d0))
        shorter = float(np.hypot(*d1))
        if shorter * max_anisotropy < longer and shorter > 0:
            scale = longer / (shorter * max_anisotropy)
            d1 = [d1[0] * scale, d1[1] * scale]
            shorter *= scale
        if shorter == 0:
            res.append(_bilinear(levels[0], np.array([s_]), np.array([t_]), ws, wt, bcol)[0])
            continue
        lod = max(0.0, float(np.log2(shorter)))
        ilod = int(np.floor(lod))
        f = lod - ilod
        res.append((1 - f) * ewa(ilod, (s_, t_), d0, d1) + f * ewa(ilod + 1, (s_, t_), d0, d1))
    out = np.array(res, dtype=np.float64).reshape(shape + (nc,))
    return _out(out, squeeze)


# ------------------------------------------------------------------- derivatives


def uv_derivatives_quad(
    uv: ArrayLike, texture_size: tuple[int, int] | None = None, mode: str = "fine"
) -> tuple[Array, Array, Array, Array]:
    """Screen-space derivatives of texture coordinates by 2 x 2 quad differences, as GPUs
    compute ``dFdx`` / ``dFdy`` (GL 4.6 section 8.14.1 allows them; GLSL 4.60 section 8.14
    "dFdxFine / dFdxCoarse").

    ``uv`` is an (H, W, 2) image of ``(s, t)`` per pixel, stored image-style (row 0 at the
    top; window y is up). Quads are the 2 x 2 blocks at even window ``(x, y)``.
    ``mode="fine"``: ``ddx`` at a pixel is (right - left) within its own quad row,
    ``ddy`` is (upper - lower) within its own quad column; ``"coarse"``: every pixel of a
    quad uses the quad's bottom row for ``ddx`` and its left column for ``ddy``. An odd
    last row or column (a quad cut by the image edge) uses the one-sided difference with
    its inside neighbor; a 1-pixel-wide image has zero derivative along that axis.
    ``texture_size = (w, h)`` scales to texels (``du = w ds``, ``dv = h dt``) for
    :func:`mip_level`. Returns ``(dudx, dvdx, dudy, dvdy)``, each (H, W).
    """
    a = np.asarray(uv, dtype=np.float64)
    if a.ndim != 3 or a.shape[2] != 2 or 0 in a.shape:
        raise ValueError(f"uv: expected an (H, W, 2) image of texture coordinates, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError("uv: coordinates must be finite")
    if mode not in ("fine", "coarse"):
        raise ValueError(f"mode: expected 'fine' or 'coarse', got {mode!r}")
    if texture_size is not None and (
        len(texture_size) != 2 or not all(np.isfinite(v) and v > 0 for v in texture_size)
    ):
        raise ValueError(f"texture_size: expected (w, h) > 0, got {texture_size!r}")
    p = a[::-1]  # p[y, x], window y up
    h, w = p.shape[:2]

    def pair(n: int) -> tuple[IArray, IArray]:
        i0 = (np.arange(n) // 2) * 2
        i1 = i0 + 1
        cut = i1 >= n
        i0 = np.where(cut, n - 2, i0)
        i1 = np.where(cut, n - 1, i1)
        if n == 1:
            i0 = i1 = np.zeros(1, np.int64)
        return i0, i1

    x0, x1 = pair(w)
    y0, y1 = pair(h)
    if mode == "fine":
        ddx = p[:, x1] - p[:, x0]
        ddy = p[y1, :] - p[y0, :]
    else:
        yq = (np.arange(h) // 2) * 2  # the quad's bottom row
        xq = (np.arange(w) // 2) * 2  # the quad's left column
        ddx = (p[:, x1] - p[:, x0])[yq, :]
        ddy = (p[y1, :] - p[y0, :])[:, xq]
    ddx, ddy = ddx[::-1], ddy[::-1]
    sw, sh = (1.0, 1.0) if texture_size is None else (float(texture_size[0]), float(texture_size[1]))
    return ddx[..., 0] * sw, ddx[..., 1] * sh, ddy[..., 0] * sw, ddy[..., 1] * sh
