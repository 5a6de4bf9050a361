"""The oracle as a renderer: :func:`oracle.pipeline.render`."""

from __future__ import annotations

from conformance.renderers.base import Renderer
from oracle import __version__
from oracle.pipeline import render
from oracle.scene import Frame, Scene


class OracleRenderer(Renderer):
    """The NumPy reference: exact coverage, float64 inside, every capability it implements."""

    name = "oracle"
    conventions = {"vertex_precision": "float64"}
    capabilities = frozenset({
        "coverage", "depth", "perspective", "orthographic", "unlit", "vertex_color",
        "blinn_phong", "phong_shading", "gouraud_shading", "flat_shading", "msaa", "ssaa", "analytic",
        "near_clip", "multiple_lights", "top_left_rule",
        "texture.nearest", "texture.bilinear", "texture.bicubic", "texture.mipmap_nearest", "texture.mipmap_linear",
        "texture.anisotropic",
        "texture.ewa", "envmap.cube", "envmap.latlong", "envmap.sphere", "bump", "normal_map", "solid_texture",
        "ao_map", "light.spot", "light.directional", "shadow_map", "shadow.ray",
    })

    def info(self) -> dict[str, str]:
        return {"version": __version__, "config": "NumPy float64, 8 subpixel bits, top-left rule"}

    def render(self, scene: Scene) -> Frame:
        return render(scene)
