"""Admissible-interval texture checks (dEQP style): which colors may a conformant GL return?

A GL implementation does not compute one exact level of detail. GL 4.6 section 8.14.1
lets it approximate the scale factor rho by any f with ``max(m_u, m_v) <= f <= m_u + m_v``
(``m_u = max(|du/dx|, |du/dy|)``, likewise ``m_v``; :func:`oracle.texture.lod_bounds` with
``spec="gl"``), take the derivatives from 2 x 2 quad differences (GLSL 4.60 section 8.14.1:
fine or coarse, forward or backward), evaluate log2 approximately and filter with finite
precision. Khronos' dEQP (``tcuTexLookupVerifier``, ``glsTextureTestUtil``) therefore
checks each pixel against the hull of the lookups every admissible lambda allows. This
module does the same from the oracle's AOVs:

For a pixel of a textured surface (oracle ``Frame.aovs["uv"]``, ``["duv"]``):

1. Derivative candidates: the oracle's analytic derivative, and every quad difference a
   GPU may use: horizontal differences (forward and backward) on the pixel's row and the
   rows above and below (the coarse derivative of a quad uses its other row), vertical
   differences on the pixel's column and the columns beside it; 7 candidates per axis.
   Where a neighbor is not on the surface (a helper invocation outside the triangle), its
   uv is extrapolated: ``uv + 2 J o - (uv - uv[-o])`` from the mirrored neighbor (second
   order), else ``uv + J o`` (J the analytic Jacobian, o the offset).
2. LOD interval: over all candidate pairs, GL's bounds give ``[log2 f_min, log2 f_max]``
   (plus the texture's LOD bias), widened by ``lod_slack`` (see :class:`BandSettings`).
3. Texture interval: lambda anywhere in the interval. ``lambda <= c`` is magnification
   (GL 4.6 8.14: ``c = 1/2`` for LINEAR mag with NEAREST_MIPMAP_* min, else 0); the min
   filter is evaluated at the interval's ends and at every integer lambda inside (the
   level boundaries). That is exact, not a dense sampling: trilinear filtering is linear
   in lambda between integers, and NEAREST_MIPMAP_* is constant between half-integers,
   whose levels the integers and the ends reach. Each level lookup takes the exact
   min/max of the filter over a box of texture coordinates around the pixel's uv
   (position slack from vertex snapping and float32, and ``2^-subtexel_bits`` texels,
   which also covers filtering weights quantized to that many bits: a bilinear lookup
   with rounded weights is the exact lookup at a rounded coordinate). The min/max of
   NEAREST or LINEAR over a box is reached at the box corners and where the box crosses
   texel centers, which are all evaluated. The admissible set is the union of the
   per-channel boxes of the magnification lookup and of each piece of the lambda
   interval (one per mip level for NEAREST_MIPMAP_*, one per integer piece for
   *_MIPMAP_LINEAR, whose result is linear in lambda there): a pixel passes if one box
   holds all its channels (dEQP likewise accepts a result any one admissible lookup
   explains, not a per-channel mix of different lookups).
4. Color interval: the texture enters the oracle's shading linearly (unlit ``color *
   tex``, Blinn-Phong ``k_d * tex``: :func:`oracle.pipeline.shading.shade_mesh`), so per pixel
   ``color = A + B tex`` with ``A``, ``B >= 0`` from two oracle renders with the texture
   replaced by constant 0 and 1; the band is ``A + B [tex_lo, tex_hi]``, widened by
   ``color_abs + color_rel |value|``.

Anisotropic filtering (``min_filter = "anisotropic"``): EXT_texture_filter_anisotropic
leaves the footprint, the probe count and their weights to the implementation, so no
band of one filter's results is sound. What is checked is a hull: the result must be a
convex combination of texels that a filter reading within the pixel's footprint could
read, at any level between the lowest an anisotropic filter may select
(``lambda_lo - log2(min(maxAniso, 2 P_max / P_min))``) and the isotropic upper bound.
The footprint is the parallelogram ``uv + a J_x + b J_y``, ``|a|, |b| <= 1`` (the whole
derivative vectors, which contains EWA's ellipse; the minor axis lengthened to
``major / maxAniso`` as pbrt and Vulkan clamp it), plus one texel of filter support
(bilinear probes inside the footprint; EWA's regularizing +1), covered by texel
windows around a grid on the footprint (:func:`hull_band`).
That catches a wrong texture, a wrong wrap mode, gross LOD errors in smooth areas and
garbage, but not a wrong probe distribution or weights: on a high-contrast checkerboard
the hull is nearly the whole range wherever the footprint crosses a check edge. Beside
it, ``texture_aniso_outside_iso_px`` counts pixels outside the isotropic band: evidence
that anisotropic filtering happened at all (dEQP only checks "different from
isotropic"), not a conformance criterion. EWA (not a GL filter) gets the same hull;
bicubic magnification has negative lobes (not a convex combination), so such textures
are not checked.

Scope: scenes sampled at pixel centers (``point``; the AOVs are per pixel), whose
textured meshes share one Texture. Only pixels the reference fully covers and whose uv
is known are checked; coverage is another metric's job.
"""

from __future__ import annotations

import dataclasses
import weakref
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from oracle import texture as tx
from oracle.raster import parse_samples
from oracle.scene import Frame, Scene, Texture

#: The metric names :func:`band_metrics` returns (all floats).
METRICS = ("texture_band_outside_px", "texture_band_outside_frac", "texture_band_checked_px",
           "texture_band_max_excess", "texture_band_mean_width")
ANISO_METRICS = ("texture_aniso_outside_iso_px",)

_MIP = {
    "nearest_mipmap_nearest": ("nearest", "nearest"),
    "linear_mipmap_nearest": ("linear", "nearest"),
    "nearest_mipmap_linear": ("nearest", "linear"),
    "linear_mipmap_linear": ("linear", "linear"),
    "anisotropic": ("linear", "linear"),  # its isotropic limit (EXT: maxAniso 1)
    "ewa": ("linear", "linear"),
}
_HULL_FILTERS = ("anisotropic", "ewa")


class BandNotApplicable(ValueError):
    """The scene is outside what the band check covers (the message says why)."""


@dataclass(frozen=True)
class BandSettings:
    """Precision slack of the band; every default is justified here.

    ``lod_slack`` (0.05): llvmpipe computes ``lambda = 0.5 * log2approx(rho^2)`` with the
    piecewise-linear ``log2approx(x) = exponent + mantissa - 1``, which is below log2 by
    up to 0.0861, so lambda is low by up to 0.0431 (measured on this machine: a per-quad
    coarse-derivative model with that log2 reproduces llvmpipe's lambda to 2.5e-4;
    the error of that approximation against the exact formula is at most 0.046). Plus
    2^-8 for a lambda carried with 8 fractional bits (the trilinear weight): 0.048,
    rounded up. A GL that applied the same log2 to rho itself would need 0.09.
    ``position_ulps`` (16): the oracle evaluates uv on the exact (unsnapped) triangle, as
    GL does (snapping decides coverage only), so what remains is float32: vertex
    positions and attribute plane equations rounded at window coordinates up to
    ``max(W, H)``; the uv a pixel sees may be that of a point ``position_ulps`` float32
    ulps of ``max(W, H)`` away (``max(W, H) 2^-20`` px; measured need on the floor scenes
    without mipmaps, at up to 2^11 texels per pixel: about 2^-16 px with 8 subtexel
    bits). ``subtexel_bits`` (8): filtering weights quantized to 8 bits
    (typical GPU hardware; Vulkan's minimum subTexelPrecisionBits is 4); llvmpipe filters
    RGB32F with float weights (measured 9e-7 on pixel-aligned geometry), so 8 bits is
    conservative for it. ``coord_rel`` (2^-20): float32 texture coordinates (2^-24
    relative per rounding, a few roundings). ``color_abs`` / ``color_rel`` (1e-5 / 2e-5):
    float32 texels and arithmetic (measured 9.1e-7 for bilinear on [0, 1] texels), and
    float32 shading of ``A + B tex``.
    """

    lod_slack: float = 0.05
    position_ulps: float = 16.0
    subtexel_bits: int = 8
    coord_rel: float = 2.0**-20
    color_abs: float = 1e-5
    color_rel: float = 2e-5
    neighbor_derivatives: bool = True

    def describe(self) -> str:
        return (f"lod slack {self.lod_slack:g}, position slack {self.position_ulps:g} float32 ulps, "
                f"{self.subtexel_bits} subtexel bits, color tol {self.color_abs:g} + "
                f"{self.color_rel:g}|c|")


@dataclass
class BandResult:
    """The admissible color interval per pixel and where a test image leaves it."""

    lo: NDArray[np.float64]  # (H, W, 3), NaN where unchecked
    hi: NDArray[np.float64]
    checked: NDArray[np.bool_]  # (H, W)
    outside: NDArray[np.bool_]  # (H, W), checked and outside on some channel
    excess: NDArray[np.float64]  # (H, W), how far outside (0 inside or unchecked)
    kind: str  # "isotropic" or "footprint hull"
    lod_lo: NDArray[np.float64] = field(repr=False, default=None)  # (H, W) admissible lambda
    lod_hi: NDArray[np.float64] = field(repr=False, default=None)
    outside_iso: NDArray[np.bool_] | None = field(repr=False, default=None)  # hull kind only
    color: NDArray[np.float64] | None = field(repr=False, default=None)

    @property
    def checked_px(self) -> int:
        return int(np.count_nonzero(self.checked))

    @property
    def outside_px(self) -> int:
        return int(np.count_nonzero(self.outside))

    @property
    def outside_fraction(self) -> float:
        return self.outside_px / self.checked_px if self.checked_px else 0.0

    def metrics(self) -> dict[str, float]:
        w = (self.hi - self.lo)[self.checked]
        width = np.where(np.isfinite(w), w, 0.0).max(axis=-1) if self.checked_px else np.zeros(0)
        m = {
            "texture_band_outside_px": float(self.outside_px),
            "texture_band_outside_frac": float(self.outside_fraction),
            "texture_band_checked_px": float(self.checked_px),
            "texture_band_max_excess": float(self.excess.max()) if self.excess.size else 0.0,
            "texture_band_mean_width": float(width.mean()) if self.checked_px else 0.0,
        }
        if self.outside_iso is not None:
            m["texture_aniso_outside_iso_px"] = float(np.count_nonzero(self.outside_iso))
        return m

    def error_image(self) -> NDArray[np.float32]:
        """(H, W, 3): outside = red; inside = the test image's luminance, dimmed to 35%;
        unchecked = black."""
        img = np.zeros(self.checked.shape + (3,), np.float32)
        if self.color is not None:
            lum = np.clip(self.color @ np.array([0.2126, 0.7152, 0.0722]), 0.0, 1.0)
            img[self.checked] = 0.35 * lum[self.checked, None]
        img[self.outside] = (1.0, 0.0, 0.0)
        return img


# ------------------------------------------------------------------ scene plumbing


def scene_texture(scene: Scene) -> Texture | None:
    """The scene's one texture (None if untextured); BandNotApplicable if several."""
    texs = {id(m.material.texture): m.material.texture for m in scene.meshes
            if m.material.texture is not None}
    if not texs:
        return None
    if len(texs) > 1:
        raise BandNotApplicable(f"scene {scene.name!r}: the band check handles one texture per scene, "
                                f"found {len(texs)}")
    return next(iter(texs.values()))


def _constant_texture_scene(scene: Scene, value: float) -> Scene:
    meshes = []
    for m in scene.meshes:
        tex = m.material.texture
        if tex is not None:
            const = Texture(tex.name, np.full((1, 1, 3), value), min_filter="nearest",
                            mag_filter="nearest", wrap="repeat")
            m = dataclasses.replace(m, material=dataclasses.replace(m.material, texture=const))
        meshes.append(m)
    return dataclasses.replace(scene, meshes=tuple(meshes))


def shading_affine(scene: Scene) -> tuple[NDArray, NDArray, Frame]:
    """``A``, ``B`` (H, W, 3) with oracle color = A + B tex per pixel, and the frame of the
    constant-0 render (which carries the ``uv``, ``duv`` and ``mask`` AOVs)."""
    from oracle.pipeline import render

    f0 = render(_constant_texture_scene(scene, 0.0))
    f1 = render(_constant_texture_scene(scene, 1.0))
    a = f0.color.astype(np.float64)
    return a, np.maximum(f1.color.astype(np.float64) - a, 0.0), f0


# ---------------------------------------------------------- derivative candidates


def _shift(img: NDArray, dc: int, dr: int) -> NDArray:
    """img[r + dr, c + dc], NaN outside."""
    h, w = img.shape[:2]
    out = np.full_like(img, np.nan)
    r0, r1 = max(0, -dr), min(h, h - dr)
    c0, c1 = max(0, -dc), min(w, w - dc)
    out[r0:r1, c0:c1] = img[r0 + dr:r1 + dr, c0 + dc:c1 + dc]
    return out


def derivative_candidates(uv: NDArray, duv: NDArray, neighbors: bool = True) -> tuple[NDArray, NDArray]:
    """Screen derivatives of uv a GL may use, per pixel: ``(X, Y)``, each (H, W, K, 2) in uv
    units per pixel (window x right, y up): the analytic one (index 0), then, with
    ``neighbors``, the forward and backward differences of the pixel's row and the rows
    above and below (X), of its column and the columns beside it (Y). Missing neighbors
    are extrapolated (see the module docstring)."""
    jx, jy = duv[..., 0:2], duv[..., 2:4]
    if not neighbors:
        return jx[:, :, None, :], jy[:, :, None, :]
    valid = np.all(np.isfinite(uv), axis=-1)
    nb: dict[tuple[int, int], NDArray] = {(0, 0): uv}
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            if dc == 0 and dr == 0:
                continue
            jo = jx * dc + jy * (-dr)  # image row +1 is window y - 1
            n = _shift(uv, dc, dr)
            mirror = _shift(uv, -dc, -dr)
            est = np.where(np.all(np.isfinite(mirror), axis=-1, keepdims=True),
                           uv + 2.0 * jo - (uv - mirror), uv + jo)
            nb[(dc, dr)] = np.where(np.all(np.isfinite(n), axis=-1, keepdims=True), n, est)
    xs, ys = [jx], [jy]
    for dr in (-1, 0, 1):
        xs += [nb[(1, dr)] - nb[(0, dr)], nb[(0, dr)] - nb[(-1, dr)]]
    for dc in (-1, 0, 1):
        ys += [nb[(dc, -1)] - nb[(dc, 0)], nb[(dc, 0)] - nb[(dc, 1)]]
    x, y = np.stack(xs, axis=2), np.stack(ys, axis=2)
    x[~valid], y[~valid] = np.nan, np.nan
    return x, y


def lod_interval(x: NDArray, y: NDArray, size: tuple[int, int], bias: float = 0.0,
                 slack: float = 0.0) -> tuple[NDArray, NDArray]:
    """GL's admissible lambda over all pairs of derivative candidates ``x``, ``y``
    ((..., K, 2) uv per pixel; ``size = (w, h)`` of level 0): GL 4.6 8.14.1
    ``max(m_u, m_v) <= f <= m_u + m_v``, then ``log2``, the bias, and ``-+ slack``."""
    w, h = size
    xa = np.abs(x) * (w, h)
    ya = np.abs(y) * (w, h)
    f_lo = np.maximum(np.min(np.max(xa, axis=-1), axis=-1), np.min(np.max(ya, axis=-1), axis=-1))
    mu = np.maximum(xa[..., :, None, 0], ya[..., None, :, 0])
    mv = np.maximum(xa[..., :, None, 1], ya[..., None, :, 1])
    f_hi = np.max(mu + mv, axis=(-2, -1))
    with np.errstate(divide="ignore"):
        return np.log2(f_lo) + bias - slack, np.log2(f_hi) + bias + slack


# ------------------------------------------------------------- isotropic band


def _axis_points(u: NDArray, half: NDArray) -> NDArray:
    """(n, K): the ends of [u - half, u + half] and every texel center k + 1/2 inside
    (padded with the upper end)."""
    lo, hi = u - half, u + half
    first = np.ceil(lo - 0.5) + 0.5
    count = np.floor(hi - 0.5) - np.ceil(lo - 0.5) + 1.0
    k = int(max(0.0, float(np.max(count)))) if u.size else 0
    lines = np.minimum(first[:, None] + np.arange(k)[None, :], hi[:, None])
    return np.concatenate([lo[:, None], hi[:, None], lines], axis=1)


def box_extremes(image: NDArray, s: NDArray, t: NDArray, half_u: NDArray, half_v: NDArray,
                 filt: str, wrap: str, chunk: int = 1 << 21) -> tuple[NDArray, NDArray]:
    """Exact per-channel min and max of NEAREST or LINEAR lookups of ``image`` over the
    boxes ``[s w +- half_u] x [t h +- half_v]`` (texels of this image): (n, C) each.

    Both filters are bilinear (or constant) inside each cell between texel centers, so
    the extremes are at the box corners and where the box crosses texel-center lines."""
    h, w = image.shape[:2]
    sample = tx.sample_bilinear if filt == "linear" else tx.sample_nearest
    n = s.size
    lo = np.empty((n, image.shape[2]))
    hi = np.empty((n, image.shape[2]))
    pu_all = _axis_points(s * w, half_u)
    pv_all = _axis_points(t * h, half_v)
    step = max(1, chunk // (pu_all.shape[1] * pv_all.shape[1]))
    for a in range(0, n, step):
        sl = slice(a, a + step)
        pu, pv = pu_all[sl] / w, pv_all[sl] / h
        ss = np.broadcast_to(pu[:, :, None], (pu.shape[0], pu.shape[1], pv.shape[1]))
        tt = np.broadcast_to(pv[:, None, :], ss.shape)
        vals = sample(image, ss, tt, wrap)
        lo[sl] = vals.min(axis=(1, 2))
        hi[sl] = vals.max(axis=(1, 2))
    return lo, hi


def _level_halves(tex: Texture, size_l: tuple[int, int], s: NDArray, t: NDArray,
                  foot_u: NDArray, foot_v: NDArray, st: BandSettings, slack_px: float
                  ) -> tuple[NDArray, NDArray]:
    """Box half-widths in texels of a level: position slack (px) times the pixel
    footprint, subtexel precision, float32 coordinates."""
    h0, w0 = tex.image.shape[:2]
    wl, hl = size_l
    q = 2.0 ** -st.subtexel_bits
    hu = slack_px * foot_u * (wl / w0) + q + st.coord_rel * np.abs(s * wl)
    hv = slack_px * foot_v * (hl / h0) + q + st.coord_rel * np.abs(t * hl)
    return hu, hv


Boxes = list[tuple[NDArray, NDArray, NDArray]]  # (lo (n, C), hi (n, C), valid (n,))


def isotropic_band(tex: Texture, s: NDArray, t: NDArray, lam_lo: NDArray, lam_hi: NDArray,
                   foot_u: NDArray, foot_v: NDArray, st: BandSettings, slack_px: float,
                   pyramid: list[NDArray] | None = None) -> Boxes:
    """The admissible lookups of the texture's GL filter over lambda in [lam_lo, lam_hi]
    and the coordinate box, as a union of per-channel boxes ``(lo, hi, valid)`` (a lookup
    is admissible if it lies in some valid box on every channel); ``foot_u``, ``foot_v``
    = ``|du/dx| + |du/dy|`` (texels of level 0 per pixel) times ``slack_px`` is the
    position slack.

    Boxes: magnification (where ``lam_lo <= c``); NEAREST / LINEAR without mipmaps: one;
    ``*_MIPMAP_NEAREST``: one per level the interval reaches; ``*_MIPMAP_LINEAR``: one per
    piece of the interval between consecutive integers, the hull of its two ends (the
    result is linear in lambda there, so its segment lies inside)."""
    if tex.mag_filter not in ("nearest", "linear"):
        raise BandNotApplicable(f"texture {tex.name!r}: mag_filter {tex.mag_filter!r} is not a convex "
                                "filter; the band check covers nearest and linear")
    n = s.size
    boxes: Boxes = []
    mip = _MIP.get(tex.min_filter)
    within = mip[0] if mip else tex.min_filter
    c = 0.5 if (tex.mag_filter == "linear" and mip is not None and within == "nearest") else 0.0
    levels = (pyramid if pyramid is not None else tx.mip_pyramid(tex.image)) if mip else [tex.image]
    q = len(levels) - 1

    def level_box(k: int, filt: str, sel: NDArray) -> tuple[NDArray, NDArray]:
        img = levels[k]
        hu, hv = _level_halves(tex, (img.shape[1], img.shape[0]), s[sel], t[sel], foot_u[sel], foot_v[sel],
                               st, slack_px)
        return box_extremes(img, s[sel], t[sel], hu, hv, filt, tex.wrap)

    def full(sel: NDArray, a: NDArray, b: NDArray) -> tuple[NDArray, NDArray, NDArray]:
        lo, hi = np.full((n, 3), np.nan), np.full((n, 3), np.nan)
        lo[sel], hi[sel] = a, b
        return lo, hi, sel.copy()

    mag = lam_lo <= c
    if mag.any():
        boxes.append(full(mag, *level_box(0, tex.mag_filter, mag)))
    mi = lam_hi > c
    if not mi.any():
        return boxes
    if mip is None:
        boxes.append(full(mi, *level_box(0, tex.min_filter, mi)))
        return boxes
    idx = np.nonzero(mi)[0]
    a_l = np.maximum(lam_lo[idx], c + 1e-9)  # just above c (nextafter(0.5) + 0.5 rounds to 1.0)
    b_l = lam_hi[idx]
    # per-level box extremes for the pixels that may read the level
    if mip[1] == "linear":
        d_min, d_max = tx.select_levels_linear(a_l, q)[0], tx.select_levels_linear(b_l, q)[1]
    else:
        d_min, d_max = tx.select_level_nearest(a_l, q), tx.select_level_nearest(b_l, q)
    lv_lo = np.full((q + 1, idx.size, 3), np.nan)
    lv_hi = np.full((q + 1, idx.size, 3), np.nan)
    for k in range(q + 1):
        need = (d_min <= k) & (k <= d_max)
        if need.any():
            sel = np.zeros(n, bool)
            sel[idx[need]] = True
            lv_lo[k, need], lv_hi[k, need] = level_box(k, within, sel)
    # breakpoints in increasing order: a, clip(0), clip(1), ..., clip(q), b
    cands = [a_l] + [np.clip(float(k), a_l, b_l) for k in range(q + 1)] + [b_l]
    ar = np.arange(idx.size)

    def at(lam: NDArray) -> tuple[NDArray, NDArray]:
        if mip[1] == "linear":
            d1, d2, f = tx.select_levels_linear(lam, q)
            f = f[:, None]
            return ((1.0 - f) * lv_lo[d1, ar] + f * lv_lo[d2, ar],
                    (1.0 - f) * lv_hi[d1, ar] + f * lv_hi[d2, ar])
        d = tx.select_level_nearest(lam, q)
        return lv_lo[d, ar], lv_hi[d, ar]

    ends = [at(lam) for lam in cands]
    if mip[1] == "linear":
        pieces = [(np.minimum(ends[i][0], ends[i + 1][0]), np.maximum(ends[i][1], ends[i + 1][1]))
                  for i in range(len(ends) - 1)]
    else:
        pieces = ends
    for lo_k, hi_k in pieces:
        boxes.append(full(mi, lo_k, hi_k))
    return boxes


# ---------------------------------------------------------- footprint hull band

_NDI_MODE = {"repeat": "wrap", "mirrored_repeat": "reflect", "clamp_to_edge": "nearest",
             "clamp_to_border": "constant"}


def _window_extremes(img: NDArray, r: int, wrap: str) -> tuple[NDArray, NDArray, int]:
    """Per-texel min and max over (2r+1)^2 windows (wrapped as the texture), and the pad
    added to indices (1 for clamp_to_border, whose border texels are 0)."""
    pad = 1 if wrap == "clamp_to_border" else 0
    a = np.pad(img, ((pad, pad), (pad, pad), (0, 0))) if pad else img
    size = (2 * r + 1, 2 * r + 1, 1)
    mode = _NDI_MODE[wrap]
    return (ndimage.minimum_filter(a, size=size, mode=mode, cval=0.0),
            ndimage.maximum_filter(a, size=size, mode=mode, cval=0.0), pad)


def _texel_index(i: NDArray, size: int, wrap: str, pad: int) -> NDArray:
    ii = np.clip(i, -(2.0**40), 2.0**40).astype(np.int64)
    if wrap == "clamp_to_border":
        return np.clip(ii, -1, size) + pad
    return tx.wrap_index(ii, size, wrap)


def hull_band(tex: Texture, s: NDArray, t: NDArray, jx: NDArray, jy: NDArray, l_lo: NDArray,
              l_hi: NDArray, st: BandSettings, slack_px: float, pyramid: list[NDArray],
              grid_step: float = 1.0, budget: int = 1 << 21) -> tuple[NDArray, NDArray]:
    """Min and max (n, 3) of the texels a convex filter reading within the footprint
    ``uv + a jx + b jy`` (``|a|, |b| <= 1``; jx, jy (n, 2) in texels of level 0) may read
    on levels ``l_lo .. l_hi`` (n,) (see the module docstring).

    On each level the footprint is covered by a grid with steps of at most ``grid_step``
    texels along both axes (Chebyshev), so every footprint point is within ``grid_step``
    of a grid point. A filter reads texel centers within 1 texel of the footprint: a
    bilinear probe inside it reads centers less than 1 away; EWA's ellipse regularized
    with +1 (pbrt) has support ``sqrt(|M^T n|^2 + 1) <= |M^T n| + 1`` in every direction
    n, within the parallelogram's plus 1. With the coordinate slack, and the nearest
    texel of a grid point within 1/2 of it, windows of radius
    ``floor(grid_step + 1.5 + slack)`` texels around the grid points' texels cover
    everything such a filter reads. Pixels' grids are ragged (flattened)."""
    n = s.size
    lo = np.full((n, 3), np.inf)
    hi = np.full((n, 3), -np.inf)
    h0, w0 = tex.image.shape[:2]
    for k in range(int(l_lo.min(initial=0)), int(l_hi.max(initial=-1)) + 1):
        need = np.nonzero((l_lo <= k) & (k <= l_hi))[0]
        if not need.size:
            continue
        img = pyramid[k]
        hl, wl = img.shape[:2]
        sc = np.array([wl / w0, hl / h0])
        ax, ay = jx[need] * sc, jy[need] * sc
        foot_u = np.abs(ax[:, 0]) + np.abs(ay[:, 0])
        foot_v = np.abs(ax[:, 1]) + np.abs(ay[:, 1])
        hu, hv = _level_halves(tex, (wl, hl), s[need], t[need], foot_u / sc[0], foot_v / sc[1], st, slack_px)
        r = int(np.floor(grid_step + 1.5 + max(float(hu.max()), float(hv.max()))))
        mn, mx, pad = _window_extremes(img, r, tex.wrap)
        na = np.ceil(2.0 * np.max(np.abs(ax), axis=1) / grid_step).astype(np.int64)
        nb = np.ceil(2.0 * np.max(np.abs(ay), axis=1) / grid_step).astype(np.int64)
        counts = (na + 1) * (nb + 1)
        ends = np.cumsum(counts)
        a0 = 0
        while a0 < need.size:
            # pixels a0..a1-1, about `budget` grid points
            base = ends[a0] - counts[a0]
            a1 = max(a0 + 1, int(np.searchsorted(ends, base + budget, side="right")))
            sl = slice(a0, a1)
            c = counts[sl]
            owner = np.repeat(np.arange(a1 - a0), c)
            local = np.arange(int(c.sum())) - np.repeat(np.cumsum(c) - c, c)
            nbs = nb[sl][owner] + 1
            ia, ib = local // nbs, local % nbs
            na_o, nb_o = na[sl][owner], nb[sl][owner]
            fa = np.where(na_o > 0, 2.0 * ia / np.maximum(na_o, 1) - 1.0, 0.0)  # a in [-1, 1]
            fb = np.where(nb_o > 0, 2.0 * ib / np.maximum(nb_o, 1) - 1.0, 0.0)
            pix = need[sl][owner]
            u = s[pix] * wl + fa * ax[sl][owner, 0] + fb * ay[sl][owner, 0]
            v = t[pix] * hl + fa * ax[sl][owner, 1] + fb * ay[sl][owner, 1]
            i = _texel_index(np.floor(u), wl, tex.wrap, pad)
            j = _texel_index(np.floor(v), hl, tex.wrap, pad)
            rows = mn.shape[0] - 1 - j  # j counts from the bottom
            starts = np.cumsum(c) - c
            dst = need[sl]
            lo[dst] = np.minimum(lo[dst], np.minimum.reduceat(mn[rows, i], starts, axis=0))
            hi[dst] = np.maximum(hi[dst], np.maximum.reduceat(mx[rows, i], starts, axis=0))
            a0 = a1
    return lo, hi


def _clamped_axes(jx: NDArray, jy: NDArray, max_aniso: float) -> tuple[NDArray, NDArray]:
    """The footprint's axes with the minor one lengthened to ``major / max_aniso`` (pbrt's
    and Vulkan's eccentricity clamp); a zero minor axis becomes perpendicular."""
    lx, ly = np.hypot(jx[:, 0], jx[:, 1]), np.hypot(jy[:, 0], jy[:, 1])
    major = np.maximum(lx, ly)
    want = major / max_aniso
    out = []
    for vec, ln, other in ((jx, lx, jy), (jy, ly, jx)):
        short = ln < want
        perp = np.stack([-other[:, 1], other[:, 0]], axis=1)
        base = np.where((ln > 0)[:, None], vec, perp)
        bl = np.where(ln > 0, ln, np.hypot(perp[:, 0], perp[:, 1]))
        with np.errstate(divide="ignore", invalid="ignore"):
            scale = np.where(short & (bl > 0), want / bl, 1.0)
        out.append(np.where(short[:, None], base * scale[:, None], vec))
    return out[0], out[1]


# --------------------------------------------------------------------- the check


@dataclass
class _Boxes:
    """What :func:`band` computes without the tested color: the checked pixels, their
    lambda interval and the texel-space boxes (``boxes``, with the hull for anisotropic
    and EWA textures; ``iso``: the isotropic ones alone)."""

    checked: NDArray[np.bool_]
    rr: NDArray[np.int64]
    cc: NDArray[np.int64]
    lam_lo: NDArray[np.float64]
    lam_hi: NDArray[np.float64]
    boxes: Boxes
    iso: Boxes
    kind: str


#: Per Scene object (weakly) and band settings: its derivative candidates and lambda
#: interval, and the boxes of each set of checked pixels met (a run judges each scene
#: with several renderers; the boxes do not depend on the tested color, and the color
#: tolerances apply after them).
_BOX_CACHE: dict[tuple, tuple[weakref.ref, tuple, list[_Boxes]]] = {}
_BOX_CACHE_SETS = 4


def _geometry_key(st: BandSettings) -> tuple:
    """The settings the boxes depend on (all but the color tolerances)."""
    return tuple((f.name, getattr(st, f.name)) for f in dataclasses.fields(st)
                 if f.name not in ("color_abs", "color_rel"))


def _lambda_terms(scene: Scene, tex: Texture, uv: NDArray, duv: NDArray, st: BandSettings) -> tuple:
    """Derivative candidates and lambda interval per pixel: ``(xc, yc, lam_lo, lam_hi)``."""
    h0, w0 = tex.image.shape[:2]
    xc, yc = derivative_candidates(uv, duv, st.neighbor_derivatives)
    lam_lo, lam_hi = lod_interval(xc, yc, (w0, h0), tex.lod_bias, st.lod_slack)
    return xc, yc, lam_lo, lam_hi


def _boxes(scene: Scene, tex: Texture, st: BandSettings, f0: Frame, b_img: NDArray,
           test_mask: NDArray | None, cache: bool) -> _Boxes:
    """The frame-independent part of :func:`band` (``cache``: reuse it for the same Scene
    object, settings and checked pixels, as computed before)."""
    uv, duv = f0.aovs["uv"], f0.aovs["duv"]
    key = (id(scene), _geometry_key(st))
    hit = _BOX_CACHE.get(key) if cache else None
    if hit is not None and hit[0]() is scene:
        terms, sets = hit[1], hit[2]
    else:
        terms, sets = _lambda_terms(scene, tex, uv, duv, st), []
        if cache:
            for k in [k for k, (ref, _, _) in _BOX_CACHE.items() if ref() is None]:
                del _BOX_CACHE[k]
            _BOX_CACHE[key] = (weakref.ref(scene), terms, sets)
    xc, yc, lam_lo, lam_hi = terms
    # the texture must reach the pixel: B > 0 on some channel (not another mesh's uv, a bump
    # map's or a solid texture's, and not an unlit black or unlit-by-any-light surface)
    checked = ((f0.aovs["mask"] >= 1.0) & np.all(np.isfinite(uv), axis=-1) & np.all(np.isfinite(duv), axis=-1)
               & np.any(b_img > 0, axis=-1))
    if test_mask is not None:
        checked &= np.asarray(test_mask) > 0
    checked &= ~np.isnan(lam_lo) & ~np.isnan(lam_hi)
    for known in sets:
        if np.array_equal(known.checked, checked):
            return known
    h0, w0 = tex.image.shape[:2]
    rr, cc = np.nonzero(checked)
    s, t = uv[rr, cc, 0], uv[rr, cc, 1]
    xs, ys = xc[rr, cc], yc[rr, cc]  # (n, K, 2)
    foot_u = (np.max(np.abs(xs[..., 0]), axis=1) + np.max(np.abs(ys[..., 0]), axis=1)) * w0
    foot_v = (np.max(np.abs(xs[..., 1]), axis=1) + np.max(np.abs(ys[..., 1]), axis=1)) * h0
    mipmapped = tex.min_filter in _MIP
    pyramid = tx.mip_pyramid(tex.image) if mipmapped else None
    iso_tex = tex if tex.min_filter not in _HULL_FILTERS else dataclasses.replace(
        tex, min_filter="linear_mipmap_linear")
    slack_px = st.position_ulps * 2.0**-24 * max(scene.width, scene.height)
    iso_boxes = isotropic_band(iso_tex, s, t, lam_lo[rr, cc], lam_hi[rr, cc], foot_u, foot_v, st, slack_px,
                               pyramid)
    boxes = list(iso_boxes)
    kind_name = "isotropic"
    if tex.min_filter in _HULL_FILTERS:
        kind_name = "footprint hull"
        hull = _hull_boxes(tex, pyramid, s, t, xs, ys, duv[rr, cc], lam_lo[rr, cc], lam_hi[rr, cc], (w0, h0), st,
                           slack_px)
        if hull is not None:
            boxes.append(hull)
    out = _Boxes(checked, rr, cc, lam_lo, lam_hi, boxes, iso_boxes, kind_name)
    if cache:
        if len(sets) >= _BOX_CACHE_SETS:
            sets.pop(0)
        sets.append(out)
    return out


def band(scene: Scene, color: NDArray, *, test_mask: NDArray | None = None,
         settings: BandSettings | None = None, affine: tuple[NDArray, NDArray, Frame] | None = None,
         cache: bool = False) -> BandResult:
    """The admissible color interval of every textured pixel of ``scene`` and where
    ``color`` (H, W, 3, linear) leaves it. ``test_mask``: the tested frame's coverage
    (pixels it does not cover are not checked). ``affine``: :func:`shading_affine` of the
    scene, if already computed. ``cache``: keep and reuse the work that does not depend
    on ``color`` (the lambda interval and the texel boxes) for this Scene object, these
    settings and the same checked pixels. Raises :class:`BandNotApplicable` outside the
    scope."""
    st = settings or BandSettings()
    tex = scene_texture(scene)
    if tex is None:
        raise BandNotApplicable(f"scene {scene.name!r} has no texture")
    kind, n_s = parse_samples(scene.samples)
    if n_s != 1:
        raise BandNotApplicable(f"scene {scene.name!r}: samples {scene.samples!r}; the band check needs "
                                "one sample per pixel at its center (the uv AOV is per pixel)")
    if tex.mag_filter not in ("nearest", "linear"):
        raise BandNotApplicable(f"texture {tex.name!r}: mag_filter {tex.mag_filter!r} has negative lobes; "
                                "the band check covers nearest and linear")
    a_img, b_img, f0 = affine if affine is not None else shading_affine(scene)
    uv, duv = f0.aovs.get("uv"), f0.aovs.get("duv")
    col = np.asarray(color, dtype=np.float64)
    if uv is None or duv is None:
        raise BandNotApplicable(f"scene {scene.name!r}: the oracle frame has no uv AOV")
    if col.shape != a_img.shape:
        raise ValueError(f"color: expected shape {a_img.shape}, got {col.shape}")
    bx = _boxes(scene, tex, st, f0, b_img, test_mask, cache)
    checked, rr, cc, lam_lo, lam_hi = bx.checked, bx.rr, bx.cc, bx.lam_lo, bx.lam_hi
    boxes, iso_boxes, kind_name = bx.boxes, bx.iso, bx.kind
    a, b = a_img[rr, cc], b_img[rr, cc]
    v = col[rr, cc]

    def to_color(lo_t: NDArray, hi_t: NDArray) -> tuple[NDArray, NDArray]:
        c_lo, c_hi = a + b * lo_t, a + b * hi_t
        c_lo = c_lo - st.color_abs - st.color_rel * np.abs(c_lo)
        c_hi = c_hi + st.color_abs + st.color_rel * np.abs(c_hi)
        # a channel the texture does not reach (B = 0) is shading, not texturing: unchecked
        return np.where(b > 0, c_lo, -np.inf), np.where(b > 0, c_hi, np.inf)

    def distance(bx: Boxes) -> tuple[NDArray, NDArray, NDArray]:
        """Per pixel: how far v is from the nearest box (max over channels), and the hull."""
        dist = np.full(rr.size, np.inf)
        h_lo, h_hi = np.full((rr.size, 3), np.inf), np.full((rr.size, 3), -np.inf)
        for lo_t, hi_t, valid in bx:
            c_lo, c_hi = to_color(lo_t, hi_t)
            d = np.maximum(np.maximum(c_lo - v, v - c_hi), 0.0).max(axis=1)
            dist = np.where(valid, np.minimum(dist, d), dist)
            h_lo = np.where(valid[:, None], np.minimum(h_lo, c_lo), h_lo)
            h_hi = np.where(valid[:, None], np.maximum(h_hi, c_hi), h_hi)
        return dist, h_lo, h_hi

    ex, c_lo, c_hi = distance(boxes)
    shape = checked.shape
    lo_img = np.full(shape + (3,), np.nan)
    hi_img = np.full(shape + (3,), np.nan)
    lo_img[rr, cc], hi_img[rr, cc] = c_lo, c_hi
    excess = np.zeros(shape)
    excess[rr, cc] = ex
    outside = np.zeros(shape, bool)
    outside[rr, cc] = ex > 0
    outside_iso = None
    if kind_name != "isotropic":
        outside_iso = np.zeros(shape, bool)
        outside_iso[rr, cc] = distance(iso_boxes)[0] > 0
    return BandResult(lo=lo_img, hi=hi_img, checked=checked.copy(), outside=outside, excess=excess,
                      kind=kind_name, lod_lo=np.where(checked, lam_lo, np.nan),
                      lod_hi=np.where(checked, lam_hi, np.nan), outside_iso=outside_iso, color=col)


def _hull_boxes(tex: Texture, pyramid: list[NDArray], s: NDArray, t: NDArray, xs: NDArray, ys: NDArray,
                duv: NDArray, lam_lo: NDArray, lam_hi: NDArray, size: tuple[int, int], st: BandSettings,
                slack_px: float) -> tuple[NDArray, NDArray, NDArray] | None:
    """The anisotropic filters' box per checked pixel (:func:`hull_band` over the footprint
    hull), as ``(lo, hi, valid)``, or None when no pixel is minified. ``xs``, ``ys``: the
    candidate uv derivatives (n, K, 2); ``duv``: the analytic ones (n, 4)."""
    w0, h0 = size
    q = len(pyramid) - 1
    ma = float(tex.max_anisotropy)
    px = np.hypot(xs[..., 0] * w0, xs[..., 1] * h0)  # candidate lengths, texels (n, K)
    py = np.hypot(ys[..., 0] * w0, ys[..., 1] * h0)
    pmax = np.maximum(px.max(axis=1), py.max(axis=1))
    pmin = np.minimum(px.min(axis=1), py.min(axis=1))
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(pmin > 0, np.minimum(ma, 2.0 * pmax / pmin), ma)
    lam_aniso = lam_lo - np.log2(np.maximum(ratio, 1.0))
    l_lo = np.clip(np.floor(lam_aniso), 0, q).astype(np.int64)
    l_hi = np.clip(np.floor(lam_hi) + 1, 0, q).astype(np.int64)
    mi = lam_hi > 0
    if not mi.any():
        return None
    # the footprint axes: analytic directions, lengthened to the longest candidate
    jx = duv[:, 0:2] * (w0, h0)
    jy = duv[:, 2:4] * (w0, h0)
    lx, ly = np.hypot(jx[:, 0], jx[:, 1]), np.hypot(jy[:, 0], jy[:, 1])
    with np.errstate(divide="ignore", invalid="ignore"):
        jx = jx * np.where(lx > 0, px.max(axis=1) / lx, 1.0)[:, None]
        jy = jy * np.where(ly > 0, py.max(axis=1) / ly, 1.0)[:, None]
    jx, jy = _clamped_axes(jx, jy, ma)
    h_lo, h_hi = hull_band(tex, s[mi], t[mi], jx[mi], jy[mi], l_lo[mi], l_hi[mi], st, slack_px, pyramid)
    lo_full, hi_full = np.full((s.size, 3), np.nan), np.full((s.size, 3), np.nan)
    lo_full[mi], hi_full[mi] = h_lo, h_hi
    return lo_full, hi_full, mi


_AFFINE_CACHE: dict[int, tuple[weakref.ref, tuple[NDArray, NDArray, Frame]]] = {}


def _affine_cached(scene: Scene) -> tuple[NDArray, NDArray, Frame]:
    """:func:`shading_affine`, computed once per Scene object (a run judges each scene
    with several renderers)."""
    hit = _AFFINE_CACHE.get(id(scene))
    if hit is not None and hit[0]() is scene:
        return hit[1]
    aff = shading_affine(scene)
    for k in [k for k, (ref, _) in _AFFINE_CACHE.items() if ref() is None]:
        del _AFFINE_CACHE[k]
    _AFFINE_CACHE[id(scene)] = (weakref.ref(scene), aff)
    return aff


def band_metrics(scene: Scene, frame: Frame, settings: BandSettings | None = None
                 ) -> tuple[dict[str, float], str]:
    """The band metrics (:data:`METRICS`, plus :data:`ANISO_METRICS` for anisotropic and
    EWA textures) of a renderer's frame for a textured scene, or ``({}, why not)``.

    For the runner: call it for every scene with a textured mesh. It renders the oracle
    itself, twice per Scene object (constant textures: the shading and the uv AOVs), so
    golden frames, which keep no uv AOV, are fine as the run's reference."""
    try:
        if scene_texture(scene) is None:
            return {}, "scene has no texture"
        kind, n_s = parse_samples(scene.samples)
        if n_s != 1:
            raise BandNotApplicable(f"samples {scene.samples!r}: the band check needs one sample per pixel")
        tex = scene_texture(scene)
        if tex.mag_filter not in ("nearest", "linear"):
            raise BandNotApplicable(f"texture {tex.name!r}: mag_filter {tex.mag_filter!r} is not checked")
        res = band(scene, frame.color, test_mask=frame.aovs.get("mask"), settings=settings,
                   affine=_affine_cached(scene), cache=True)
    except BandNotApplicable as e:
        return {}, str(e)
    return res.metrics(), ""


__all__ = ["ANISO_METRICS", "METRICS", "BandNotApplicable", "BandResult", "BandSettings", "band",
           "band_metrics", "box_extremes", "derivative_candidates", "hull_band", "isotropic_band",
           "lod_interval", "scene_texture", "shading_affine"]
