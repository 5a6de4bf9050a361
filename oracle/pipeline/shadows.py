"""Shadows: the shadow passes a scene needs, and each light's visibility at shading points.

Course notes "Shadow mapping": step 1 renders depth from the light (a depth map per light
with ``method = "map"``: ``shadow_map:K:SIZE`` in ``Frame.passes``); step 2 projects each
shading point to the light and compares depths, with a constant and a slope-scaled bias
and optional PCF. ``method = "ray"`` traces exact shadow rays instead (``shadow_ray:K``),
offset by 1e-6 from the surface so that a point does not shadow itself.

The depth map is rendered texel by texel as step 2 reads it (:class:`oracle.shadow.DepthMapTexels`:
the texels the shading points' PCF blocks take, the same bits as :func:`oracle.shadow.depth_map`).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from numpy.typing import NDArray

from oracle import shadow as sh
from oracle.lighting import light_matrix
from oracle.pipeline.variants import Variants, register
from oracle.scene import DirectionalLight, Light, Scene, SpotLight

#: How far shadow rays start from the surface (absolute distance, scene units).
RAY_OFFSET = 1e-6


@register("shadows.bias")
def bias_textbook(constant: float, slope: float) -> tuple[float, float]:
    """The light's own constant and slope-scaled depth bias."""
    return constant, slope


@register("shadows.bias", "none")
def bias_none(constant: float, slope: float) -> tuple[float, float]:
    """No depth bias at all (constant and slope 0): self-shadowing, "shadow acne"."""
    return 0.0, 0.0


@register("shadows.ray_offset")
def ray_offset_textbook(offset: float) -> float:
    """Shadow rays start :data:`RAY_OFFSET` from the surface."""
    return offset


@register("shadows.ray_offset", "none")
def ray_offset_none(offset: float) -> float:
    """Shadow rays start on the surface itself (no offset): they can hit their own triangle."""
    return 0.0


@register("shadows.light_matrix")
def matrix_textbook(light: Light) -> NDArray:
    """The light's view-projection (:func:`oracle.lighting.light_matrix`): a spot light's
    frustum spans its whole cone (fov 2 cutoff), a directional light's its extent."""
    return light_matrix(light)


@register("shadows.light_matrix", "fov_halved")
def matrix_fov_halved(light: Light) -> NDArray:
    """The shadow map's field of view halved (a spot light's cutoff taken as the full fov,
    a directional light's extent halved): points outside it are lit."""
    if isinstance(light, SpotLight):
        return light_matrix(dataclasses.replace(light, cutoff=0.5 * light.cutoff))
    if isinstance(light, DirectionalLight):
        return light_matrix(dataclasses.replace(light, shadow=dataclasses.replace(
            light.shadow, extent=0.5 * light.shadow.extent)))
    return light_matrix(light)


@register("shadows.pcf")
def pcf_textbook(kernel: int) -> int:
    """The light's own PCF kernel size (k x k comparisons averaged; 1: a single test)."""
    return kernel


@register("shadows.pcf", "none")
def pcf_none(kernel: int) -> int:
    """The PCF kernel ignored: one comparison per point (hard shadow edges)."""
    return 1


@register("shadows.visibility")
def visibility_textbook(k: int, vis: NDArray | None) -> NDArray | None:
    """Each light's visibility as the shadow test gives it."""
    return vis


@register("shadows.visibility", "lit", param=True, default=0)
def visibility_lit(k: int, vis: NDArray | None, param: int = 0) -> NDArray | None:
    """Light ``param`` reaches every point (its shadow test skipped; the others unchanged)."""
    return np.ones_like(vis) if (vis is not None and k == int(param)) else vis


@register("shadows.visibility", "dark", param=True, default=0)
def visibility_dark(k: int, vis: NDArray | None, param: int = 0) -> NDArray | None:
    """Light ``param`` reaches no point (the others unchanged)."""
    return np.zeros_like(vis) if (vis is not None and k == int(param)) else vis


class Shadows:
    """The scene's shadow passes, built on construction; ``passes`` says which were built."""

    def __init__(self, scene: Scene, world_triangles: NDArray, passes: list[str],
                 work: dict[str, int] | None = None, variants: Variants | None = None) -> None:
        self.tris = world_triangles
        self.work = work if work is not None else {}
        self.variants = variants or Variants()
        self.maps: dict[int, tuple[NDArray, sh.DepthMapTexels]] = {}
        for k, light in enumerate(scene.lights):
            if light.shadow is None:
                continue
            if light.shadow.method == "map":
                vp = self.variants.fn("shadows.light_matrix")(light)
                smap = sh.DepthMapTexels(self.tris, vp, light.shadow.size)
                self.maps[k] = (vp, smap)
                passes.append(f"shadow_map:{k}:{light.shadow.size}")
                self.work["shadow_map_texels"] = self.work.get("shadow_map_texels", 0) + smap.depth.size
            else:
                passes.append(f"shadow_ray:{k}")

    def visibility(self, k: int, light: Light, x: NDArray) -> NDArray | None:
        """Fraction of light k reaching points x (n,), or None when it casts no shadow.

        Step 2 of shadow mapping: project the points to the light and compare depths
        (``method = "map"``), or trace shadow rays (``"ray"``, the truth)."""
        return self.variants.fn("shadows.visibility")(k, self._test(k, light, x))

    def _test(self, k: int, light: Light, x: NDArray) -> NDArray | None:
        s = light.shadow
        if s is None:
            return None
        if s.method == "map":
            vp, smap = self.maps[k]
            cb, sb = self.variants.fn("shadows.bias")(s.constant_bias, s.slope_bias)
            kernel = self.variants.fn("shadows.pcf")(s.pcf)
            smap.require_points(x, kernel)  # the texels read below, drawn now (the map's bits)
            return sh.shadow_map_visibility(x, vp, smap.depth, smap.slope, cb, sb, kernel)
        self.work["shadow_rays"] = self.work.get("shadow_rays", 0) + int(np.prod(x.shape[:-1]))
        off = self.variants.fn("shadows.ray_offset")(RAY_OFFSET)
        if isinstance(light, DirectionalLight):
            vis = sh.ray_visible(x, light.direction, self.tris, kind="directional", offset=off)
        else:
            vis = sh.ray_visible(x, light.position, self.tris, kind="point", offset=off)
        return vis.astype(np.float64)
