"""The renderer adapter interface.

A renderer declares ``name`` and ``capabilities`` and implements ``render(scene)``,
returning an :class:`oracle.scene.Frame`. ``availability()`` says whether it can run on
this machine (and, if not, exactly what to install); ``info()`` reports its version and
configuration (GL renderer string, Mitsuba variant, ...) for results and reports.
``conventions`` declares how it rasterizes and at what precision (image origin, sample
positions, color format, vertex precision, subpixel bits: :mod:`conformance.judging.
conventions`, docs/CANDIDATES.md); the suite judges it by what it declares.
"""

from __future__ import annotations

from typing import Any, ClassVar

from oracle.scene import Frame, Scene

#: Every capability a scene may require (docs/SCENE_FORMAT.md, "Capabilities"): the
#: vocabulary of ``requires``, and a superset of every built-in renderer's ``capabilities``.
#: A scene that requires a name not in it is refused when it loads (with a did-you-mean)
#: rather than being n/a on every renderer.
CAPABILITIES: frozenset[str] = frozenset({
    "coverage", "depth", "perspective", "orthographic", "unlit", "vertex_color",
    "blinn_phong", "flat_shading", "gouraud_shading", "phong_shading", "multiple_lights",
    "near_clip", "top_left_rule", "msaa", "msaa2", "msaa8", "msaa16", "ssaa", "analytic",
    "texture.nearest", "texture.bilinear", "texture.bicubic", "texture.mipmap_nearest", "texture.mipmap_linear",
    "texture.anisotropic",
    "texture.ewa", "envmap.cube", "envmap.latlong", "envmap.sphere", "bump", "normal_map",
    "solid_texture", "ao_map", "light.spot", "light.directional", "shadow_map", "shadow.ray",
})


class RendererUnavailable(RuntimeError):
    """The renderer cannot start on this machine; the message says what to install."""


class Renderer:
    """Base class of all renderer adapters (subclass it, or duck-type these members)."""

    name: ClassVar[str] = "renderer"
    #: Capabilities a scene may require (see the scene format reference in the README).
    capabilities: ClassVar[frozenset[str]] = frozenset()
    #: Declared raster conventions and precision, e.g. ``{"origin": "bottom-left",
    #: "color_format": "unorm8"}``; None (or a missing key) means the defaults: origin
    #: top-left, standard sample positions, float32 color and vertices, 8 subpixel bits.
    conventions: ClassVar[dict[str, Any] | None] = None

    def availability(self) -> tuple[bool, str]:
        """(True, "") when the renderer can run here, else (False, what to install)."""
        return True, ""

    def info(self) -> dict[str, str]:
        """Version and configuration, shown in results and in the report."""
        return {}

    def render(self, scene: Scene) -> Frame:
        raise NotImplementedError

    def close(self) -> None:
        """Release contexts and processes; called once when a run is done with it."""

    def missing(self, requires: tuple[str, ...] | list[str]) -> list[str]:
        """Capabilities a scene requires that this renderer lacks (n/a when non-empty)."""
        return [r for r in requires if r not in self.capabilities]
