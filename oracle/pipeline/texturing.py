"""Texturing: from uv and its screen derivatives to a color (the sampler and the LOD).

Course notes "Texture mapping" / "Applying textures": for each evaluation, (u, v) and
``texcolor = texture.sample(u, v)``. The level of detail comes from the analytic
derivatives of the perspective-correct uv, in texels: the scale factor L and D = log2 L
(GL 4.6 equation 8.11). Magnification (``lambda <= 0``) uses the magnification filter on
level 0 (GL 4.6 section 8.14: the switch-over constant c is 0 here, as for every filter
pair except LINEAR mag with NEAREST_MIPMAP min, which ``texture.sample_mipmap`` handles).
A texture's mip pyramid is built once, and only when a fragment is minified with a
mipmapping filter (``mip_pyramid:NAME`` in ``Frame.passes``).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from numpy.typing import NDArray

from oracle import texture as tx
from oracle.pipeline.variants import Variants, register
from oracle.scene import MAG_FILTERS, MIN_FILTERS, WRAPS, Texture

_GL_MIN = {
    "nearest_mipmap_nearest": ("nearest", "nearest"),
    "linear_mipmap_nearest": ("linear", "nearest"),
    "nearest_mipmap_linear": ("nearest", "linear"),
    "linear_mipmap_linear": ("linear", "linear"),
}


def _filter(image: NDArray, name: str, s: NDArray, t: NDArray, wrap: str, cubic_a: float = -0.5) -> NDArray:
    if name == "nearest":
        return tx.sample_nearest(image, s, t, wrap)
    if name == "linear":
        return tx.sample_bilinear(image, s, t, wrap)
    return tx.sample_bicubic(image, s, t, wrap, a=cubic_a)


@register("texturing.bicubic")
def bicubic_textbook() -> float:
    """Keys' cubic convolution with a = -1/2 (:func:`oracle.texture.cubic_kernel`), the one
    that reproduces quadratics."""
    return -0.5


@register("texturing.bicubic", "a", param=True, default=-0.75)
def bicubic_a(param: float = -0.75) -> float:
    """Keys' kernel with another free parameter ``a`` (default -0.75, a common GPU and
    image-library choice): a sharper, ringing magnification."""
    return float(param)


# ------------------------------------------------------------------ level of detail
@register("texturing.lod")
def lod_textbook(dudx: NDArray, dvdx: NDArray, dudy: NDArray, dvdy: NDArray, bias: float) -> NDArray:
    """``lambda = log2 rho + bias`` with ``rho = max(|d(u,v)/dx|, |d(u,v)/dy|)`` in texels
    (GL 4.6 section 8.14.1; :func:`oracle.texture.mip_level`)."""
    return tx.mip_level(dudx, dvdx, dudy, dvdy, bias=bias)


@register("texturing.lod", "sum")
def lod_sum(dudx: NDArray, dvdx: NDArray, dudy: NDArray, dvdy: NDArray, bias: float) -> NDArray:
    """rho as the sum of the two derivative lengths instead of their maximum (up to one
    level too coarse: twice rho on isotropic footprints)."""
    with np.errstate(divide="ignore"):
        return np.log2(np.hypot(dudx, dvdx) + np.hypot(dudy, dvdy)) + bias


@register("texturing.lod", "bias", param=True, default=1.0)
def lod_bias(dudx: NDArray, dvdx: NDArray, dudy: NDArray, dvdy: NDArray, bias: float,
             param: float = 1.0) -> NDArray:
    """The level of detail off by ``param`` levels (lambda + param; +1 is a factor-2 error in rho)."""
    return tx.mip_level(dudx, dvdx, dudy, dvdy, bias=bias + float(param))


# ------------------------------------------------------------------ filters and wrap
def _keep(value: str) -> str:
    return value


register("texturing.mip_filter")(_keep)
register("texturing.mag_filter")(_keep)
register("texturing.min_filter")(_keep)
register("texturing.wrap")(_keep)
_keep.__doc__ = "The texture's own setting (its mip, magnification or minification filter, or wrap mode)."


@register("texturing.mip_filter", "none")
def mip_none(min_filter: str) -> str:
    """No mipmaps: a mipmapping min filter samples the base level (LINEAR / NEAREST)."""
    if min_filter in ("nearest", "linear"):
        return min_filter
    return "nearest" if min_filter.startswith("nearest") else "linear"


@register("texturing.mip_filter", "nearest_mip")
def mip_nearest(min_filter: str) -> str:
    """The nearest mip level instead of a blend of two (``*_MIPMAP_NEAREST`` for ``*_MIPMAP_LINEAR``)."""
    return min_filter.replace("_mipmap_linear", "_mipmap_nearest")


@register("texturing.mip_filter", "trilinear")
def mip_trilinear(min_filter: str) -> str:
    """Trilinear (``LINEAR_MIPMAP_LINEAR``) for every mipmapping GL filter (an API whose only
    mipmapped filter is trilinear)."""
    return "linear_mipmap_linear" if min_filter in _GL_MIN else min_filter


def _setter(value: str, what: str):
    def fn(current: str) -> str:
        return value
    fn.__doc__ = f"{what} {value}, whatever the texture asks for."
    return fn


for _f in MAG_FILTERS:
    register("texturing.mag_filter", _f)(_setter(_f, "Magnification filter"))
for _f in MIN_FILTERS:
    register("texturing.min_filter", _f)(_setter(_f, "Minification filter"))
for _f in WRAPS:
    register("texturing.wrap", _f)(_setter(_f, "Wrap mode"))


# ------------------------------------------------------------------ coordinates
@register("texturing.coords")
def coords_textbook(uv: NDArray, ddx: NDArray, ddy: NDArray, size: NDArray) -> tuple[NDArray, NDArray, NDArray]:
    """uv as interpolated: (0, 0) the image's bottom-left corner, texel centers at (i + 1/2) / N."""
    return uv, ddx, ddy


@register("texturing.coords", "v_flip")
def coords_v_flip(uv: NDArray, ddx: NDArray, ddy: NDArray, size: NDArray) -> tuple[NDArray, NDArray, NDArray]:
    """The v axis flipped: uv (0, 0) reads the image's top-left corner (row 0 first)."""
    flip = np.array([1.0, -1.0])
    return uv * flip + np.array([0.0, 1.0]), ddx * flip, ddy * flip


@register("texturing.coords", "half_texel")
def coords_half_texel(uv: NDArray, ddx: NDArray, ddy: NDArray,
                      size: NDArray) -> tuple[NDArray, NDArray, NDArray]:
    """Texel centers taken at integers (i / N instead of (i + 1/2) / N): lookups half a texel
    off toward +u, +v (the D3D9 half-texel offset)."""
    return uv + 0.5 / size, ddx, ddy


# ------------------------------------------------------------------ pyramid
@register("texturing.pyramid")
def pyramid_box(image: NDArray) -> list[NDArray]:
    """The box-filtered mipmap hierarchy (course notes "Mipmap"; :func:`oracle.texture.mip_pyramid`)."""
    return tx.mip_pyramid(image)


@register("texturing.pyramid", "decimation")
def pyramid_decimation(image: NDArray) -> list[NDArray]:
    """Each level by decimation (every other texel of the level above) instead of a box
    filter: the same sizes, aliased levels."""
    levels = [np.asarray(image, dtype=np.float64)]
    for lw, lh in tx.mip_level_sizes(image.shape[1], image.shape[0])[1:]:
        prev = levels[-1]
        levels.append(prev[::2, ::2][:lh, :lw].copy())
    return levels


class TextureSampler:
    """Samples one scene's textures, building each mip pyramid at most once and only when
    a fragment is minified with a mipmapping filter; ``passes`` records what was built.
    ``variants`` picks the LOD rule, filters, wrap, coordinate convention and pyramid."""

    def __init__(self, passes: list[str], work: dict[str, int] | None = None,
                 variants: Variants | None = None) -> None:
        self.passes = passes
        self.work = work if work is not None else {}
        self.variants = variants or Variants()
        self._pyramids: dict[tuple[int, str], tuple[NDArray, list[NDArray]]] = {}
        self._effective: dict[int, tuple[Texture, Texture]] = {}

    def pyramid(self, tex: Texture) -> list[NDArray]:
        """The texture's mip pyramid (course notes "Mipmap"), built on first use only."""
        key = (id(tex.image), tex.name)
        if key not in self._pyramids:  # the image is kept with its pyramid, so its id stays its own
            levels = self.variants.fn("texturing.pyramid")(tex.image)
            self._pyramids[key] = (tex.image, levels)
            self.passes.append(f"mip_pyramid:{tex.name}")
            self.work["pyramid_texels"] = self.work.get("pyramid_texels", 0) + sum(
                lv.shape[0] * lv.shape[1] for lv in levels[1:])
        return self._pyramids[key][1]

    def texture(self, tex: Texture) -> Texture:
        """The texture as the variants sample it (its own filters and wrap by default)."""
        key = id(tex)
        if key not in self._effective:
            v = self.variants
            changes = {"min_filter": v.fn("texturing.min_filter")(v.fn("texturing.mip_filter")(tex.min_filter)),
                       "mag_filter": v.fn("texturing.mag_filter")(tex.mag_filter),
                       "wrap": v.fn("texturing.wrap")(tex.wrap)}
            changes = {k: c for k, c in changes.items() if c != getattr(tex, k)}
            self._effective[key] = (tex, dataclasses.replace(tex, **changes) if changes else tex)
        return self._effective[key][1]

    def sample(self, tex: Texture, uv: NDArray, duv_dx: NDArray, duv_dy: NDArray) -> NDArray:
        """Colors (n, 3) at texture coordinates ``uv`` (n, 2) with screen derivatives (n, 2)."""
        tex = self.texture(tex)
        h, w = tex.image.shape[:2]
        if not self.variants.is_textbook("texturing.coords"):
            uv, duv_dx, duv_dy = self.variants.fn("texturing.coords")(uv, duv_dx, duv_dy, np.array([w, h], float))
        s, t = uv[:, 0], uv[:, 1]
        dudx, dvdx = duv_dx[:, 0] * w, duv_dx[:, 1] * h
        dudy, dvdy = duv_dy[:, 0] * w, duv_dy[:, 1] * h
        lam = self.variants.fn("texturing.lod")(dudx, dvdx, dudy, dvdy, tex.lod_bias)
        out = np.empty((len(s), 3))
        mag = lam <= 0.0
        if mag.any():
            out[mag] = _filter(tex.image, tex.mag_filter, s[mag], t[mag], tex.wrap,
                               self.variants.fn("texturing.bicubic")())
        m = ~mag
        if not m.any():
            return out
        if not tex.mipmapped:
            out[m] = _filter(tex.image, tex.min_filter, s[m], t[m], tex.wrap)
        elif tex.min_filter in _GL_MIN:
            within, between = _GL_MIN[tex.min_filter]
            # the magnification filter matters here too: GL's switch-over c = 1/2 for LINEAR mag
            # with NEAREST_MIPMAP_* min (bicubic has no GL counterpart: treated as LINEAR)
            mag = "nearest" if tex.mag_filter == "nearest" else "linear"
            out[m] = tx.sample_mipmap(self.pyramid(tex), s[m], t[m], lam[m], within, between, mag, tex.wrap)
        elif tex.min_filter == "anisotropic":
            bias = tex.lod_bias + (float(self.variants.param("texturing.lod"))
                                   if self.variants.name("texturing.lod") == "bias" else 0.0)
            out[m] = tx.sample_anisotropic(self.pyramid(tex), s[m], t[m], dudx[m], dvdx[m], dudy[m], dvdy[m],
                                           max_anisotropy=tex.max_anisotropy, bias=bias, wrap=tex.wrap)
        else:
            out[m] = tx.sample_ewa(self.pyramid(tex), s[m], t[m], dudx[m], dvdx[m], dudy[m], dvdy[m],
                                   max_anisotropy=tex.max_anisotropy, wrap=tex.wrap)
        return out
