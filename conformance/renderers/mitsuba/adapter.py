"""The Mitsuba adapter's :class:`MitsubaRenderer`: availability, info and ``render``.

``render`` checks the scene (:mod:`.checks`), builds its Mitsuba scenes once
(:mod:`.scene_build`), renders one ray per pixel at each sample position of
``oracle.raster.sample_offsets`` (moving only the sensors between positions,
:mod:`.sensors`) and resolves them as the oracle does: the mean color, the coverage
fraction, the depth of the nearest sample. Mitsuba and Dr.Jit are imported on first use
(:mod:`.variant`), not by importing this module.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from conformance.renderers.base import Renderer, RendererUnavailable
from conformance.renderers.mitsuba.checks import check
from conformance.renderers.mitsuba.scene_build import prepare
from conformance.renderers.mitsuba.sensors import center_shift, sensor_placement
from conformance.renderers.mitsuba.variant import choose_variant, import_mitsuba
from oracle.raster import parse_samples, sample_offsets
from oracle.scene import Frame, Scene

#: Environment-map kinds drawn through the unshadowed integrator (not with ``direct``).
ENVMAP_CAPABILITIES = frozenset({"envmap.latlong", "envmap.sphere"})
#: Capabilities that live in the unshadowed (Python) integrator, dropped with ``direct``.
#: msaa is the 4 standard samples; msaa2/8/16 the other Vulkan counts (the sweep's ladder)
MSAA_CAPABILITIES = {"msaa", "msaa2", "msaa8", "msaa16"}
UNSHADOWED_CAPABILITIES = ENVMAP_CAPABILITIES | MSAA_CAPABILITIES
#: Integrators: ``auto`` = ``unshadowed`` in llvm variants, ``direct`` otherwise.
INTEGRATORS = ("auto", "unshadowed", "direct")


class MitsubaRenderer(Renderer):
    """Mitsuba 3 (``llvm_ad_rgb`` or ``scalar_rgb``) behind the :class:`Renderer` interface.

    ``integrator``: ``auto`` (``unshadowed`` in llvm variants, ``direct`` in scalar ones),
    ``unshadowed`` (a Python integrator: no shadow rays, as a rasterizer; not in scalar
    variants, where Python integrators crash) or ``direct`` (Mitsuba's own, with shadow
    rays: tessellated spheres self-shadow near the terminator). With ``direct``,
    ``availability()`` drops ``UNSHADOWED_CAPABILITIES`` from the instance's capabilities:
    ``envmap.latlong`` and ``envmap.sphere`` (their reflection lookups live in the Python
    integrator) and ``msaa`` (the pixel-center evaluation lives there too). Not claimed:
    ``shadow_map`` (a ray tracer has none), ``top_left_rule`` (no ties on shared edges to
    break), ``envmap.cube`` (no cube texture), ``solid_texture`` (not implemented; it
    raises), ``analytic`` coverage.
    """

    name = "mitsuba"
    capabilities = frozenset({
        "coverage", "depth", "perspective", "orthographic", "vertex_color", "unlit",
        "blinn_phong", "phong_shading", "flat_shading", "near_clip", "multiple_lights",
        "texture.nearest", "texture.bilinear", "light.spot", "light.directional", "shadow.ray",
        *MSAA_CAPABILITIES, "ssaa", "gouraud_shading", "ao_map", "normal_map", "bump", *ENVMAP_CAPABILITIES,
    })

    def __init__(self, integrator: str = "auto") -> None:
        if integrator not in INTEGRATORS:
            raise ValueError(f"integrator: expected one of {INTEGRATORS}, got {integrator!r}")
        self._integrator = integrator
        self.last_times: dict[str, float] = {}

    # ------------------------------------------------------------------ interface
    def availability(self) -> tuple[bool, str]:
        try:
            import_mitsuba()
        except RendererUnavailable as e:
            return False, str(e)
        try:
            integrator = self.integrator
        except ValueError as e:
            return False, str(e)
        if integrator == "direct":  # environment reflections and MSAA need the Python integrator
            self.capabilities = type(self).capabilities - UNSHADOWED_CAPABILITIES
        return True, ""

    def info(self) -> dict[str, str]:
        variant, reason, lib = choose_variant()
        out = {"variant": variant, "variant_reason": reason, "libllvm": lib or ""}
        try:
            mi, dr = import_mitsuba()
        except RendererUnavailable as e:
            out["error"] = str(e)
            return out
        out.update(mitsuba=mi.__version__, drjit=dr.__version__, integrator=self.integrator)
        return out

    @property
    def integrator(self) -> str:
        """The integrator in use: ``unshadowed`` or ``direct``."""
        variant = choose_variant()[0]
        scalar = variant.startswith("scalar")
        if self._integrator == "auto":
            return "direct" if scalar else "unshadowed"
        if self._integrator == "unshadowed" and scalar:
            raise ValueError(f"integrator 'unshadowed' is a Python integrator, which crashes in "
                             f"{variant}; use 'direct' or an llvm variant")
        return self._integrator

    def render(self, scene: Scene) -> Frame:
        t0 = time.perf_counter()
        mi, dr = import_mitsuba()
        integrator = self.integrator
        check(scene, integrator)
        kind, _ = parse_samples(scene.samples)
        # one render per sample position (pixel center for point sampling), resolved as the oracle does.
        # The Mitsuba scenes are built once, at the first position; the others move only the sensors
        # (and the MSAA integrator's shift): _prepare / _render_at
        offsets = sample_offsets(scene.samples)
        prepared = self._prepare(mi, scene, integrator, offsets[0], center=kind == "msaa")
        color_sum = mask_sum = depth = None
        for off in offsets:
            color_k, depth_k, mask_k = self._render_at(mi, scene, prepared, off)
            if color_sum is None:
                color_sum, mask_sum, depth = color_k, mask_k, depth_k
            else:
                color_sum += color_k
                mask_sum += mask_k
                depth = np.minimum(depth, depth_k)
        t1 = time.perf_counter()
        passes = list(prepared["passes"])
        if len(offsets) > 1:
            passes.append(f"mitsuba:samples:{scene.samples}:{len(offsets)}_renders")
            passes.append("resolve")
        # resolve: the box filter over the samples (background where a sample missed; summed in the
        # samples' order, then divided, as numpy.mean over them); depth of the nearest sample (window
        # depth is monotonic in eye depth), inf where none hit
        color = color_sum / len(offsets)
        mask = mask_sum / len(offsets)
        self.last_times = {"total_s": time.perf_counter() - t0, "mitsuba_s": t1 - t0}
        return Frame(
            color=color.astype(np.float32),
            depth=depth.astype(np.float32),
            aovs={"mask": mask.astype(np.float32)},
            passes=passes,
        )

    def _prepare(self, mi: Any, scene: Scene, integrator: str, offset: np.ndarray,
                 center: bool = False) -> dict[str, Any]:
        """The Mitsuba scenes of ``scene``, their sensors placed for rays through ``offset``
        (:func:`conformance.renderers.mitsuba.scene_build.prepare`; :meth:`_render_at` moves
        them to the other sample positions)."""
        return prepare(mi, scene, integrator, offset, center)

    def _render_at(self, mi: Any, scene: Scene, prepared: dict[str, Any],
                   offset: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Color (H, W, 3), eye depth (inf on a miss) and hit mask of one ray per pixel through the
        point ``offset`` (y up, from the pixel's bottom-left corner; (0.5, 0.5) is the center), in
        the scenes of :meth:`_prepare` (under MSAA: color and depth of the primitive the ray hits,
        evaluated at the pixel center).

        Unless ``offset`` is the one the scenes were built at, only the sensors move (the traversed
        ``principal_point_offset_x/y`` of a perspective sensor or the ``to_world`` of an
        orthographic one, the values :meth:`_sensor` would construct them with) and the MSAA
        integrator's ``shift``: rebuilding every scene per sample cost ~3.5 ms a position on a
        one-triangle scene and ~9 ms on a 1,280-triangle sphere (ssaa16 = 256 positions)."""
        if not np.array_equal(offset, prepared["offset"]):
            placement = sensor_placement(mi, scene, offset)
            for sensor in prepared["sensors"]:
                params = mi.traverse(sensor)
                for key, value in placement.items():
                    params[key] = value
                params.update()
            if prepared["integrator"] is not None:
                prepared["integrator"].move(center_shift(scene, offset).tolist())
            prepared["offset"] = np.array(offset, dtype=np.float64)
        first, *per_light = prepared["scenes"]
        out = self._image(mi, first)
        rgb = out[..., :3].copy()
        for sc in per_light:
            rgb += self._image(mi, sc)[..., :3]
        if out.shape[-1] != 11:  # R G B A, pos.XYZ, alb.RGB, hit (depth, or 1 for a hit)
            raise RuntimeError(f"mitsuba: expected 11 output channels, got {out.shape[-1]}")
        mask = out[..., 10] > 0
        pos = out[..., 4:7].astype(np.float64)
        ka = out[..., 7:10].astype(np.float64)
        color = rgb.astype(np.float64) + ka * scene.ambient
        color[~mask] = scene.background
        view = prepared["view"]
        eye_z = pos @ view[2, :3] + view[2, 3]
        depth = np.where(mask, -eye_z, np.inf)
        return color, depth, mask.astype(np.float64)


    @staticmethod
    def _image(mi: Any, scene: Any) -> np.ndarray:
        return np.array(mi.render(scene, spp=1), dtype=np.float32)
