"""mini_raster: an example candidate renderer for the gfx-oracle conformance suite.

Written the way an outside user would write one: the rasterizer is
:mod:`mini_raster_core` (pure NumPy, no gfx-oracle imports); this module only adapts it
to the suite's Python interface, a :class:`conformance.renderers.base.Renderer` taking an
:class:`oracle.scene.Scene` and returning an :class:`oracle.scene.Frame`.

Ways to run it (see ``examples/mini_raster/README.md``):

* class spec: ``conformance run --renderer mini_raster:MiniRaster``
* entry point, once installed (``pip install -e examples/mini_raster``):
  ``conformance run --renderer mini``
* command protocol, no Python API at all: ``conformance run --renderer
  "cmd:python examples/mini_raster/cmd_render.py"``

``MiniRasterPixelCorner`` and ``MiniRasterAffine`` are deliberately broken copies.
"""

from __future__ import annotations

import math

import mini_raster_core as core
import numpy as np

from conformance.renderers.base import Renderer
from oracle.scene import Frame, Scene

__version__ = "0.1.0"


def _l(a) -> list:
    return np.asarray(a, dtype=np.float64).tolist()


def scene_data(scene: Scene) -> dict:
    """The Scene as the plain data the core reads (the command protocol's layout)."""
    c = scene.camera
    return {
        "image": {"width": scene.width, "height": scene.height, "samples": scene.samples,
                  "subpixel_bits": scene.subpixel_bits},
        "background": _l(scene.background), "ambient": _l(scene.ambient),
        "camera": {"kind": c.kind, "eye": _l(c.eye), "target": _l(c.target), "up": _l(c.up),
                   "fov_y": c.fov_y, "fov_y_deg": math.degrees(c.fov_y), "near": c.near, "far": c.far,
                   "ortho_height": c.ortho_height},
        "meshes": [{"name": m.name, "positions": m.positions, "indices": m.indices,
                    "normals": m.normals, "colors": m.colors, "model": m.model,
                    "material": {"kind": m.material.kind, "color": m.material.color, "ka": m.material.ka,
                                 "kd": m.material.kd, "ks": m.material.ks, "shininess": m.material.shininess,
                                 "shading": m.material.shading, "specular_gate": m.material.specular_gate}}
                   for m in scene.meshes],
        "lights": [{"type": type(lt).__name__.removesuffix("Light").lower(), "position": getattr(lt, "position", None),
                    "intensity": lt.intensity} for lt in scene.lights],
    }


class MiniRaster(Renderer):
    """Point-sampled edge-function rasterizer with a z-buffer and per-pixel Blinn-Phong."""

    name = "mini"
    capabilities = frozenset(core.CAPABILITIES)
    bug = ""

    def info(self) -> dict[str, str]:
        return {"version": __version__, "config": f"NumPy, point sampling{', bug: ' + self.bug if self.bug else ''}"}

    def render(self, scene: Scene) -> Frame:
        color, depth, mask = core.render(scene_data(scene), bug=self.bug)
        return Frame(color=color, depth=depth, aovs={"mask": mask}, passes=["raster", "shade"])


class MiniRasterPixelCorner(MiniRaster):
    """Broken on purpose: samples at pixel corners (x, y) instead of centers (x + 0.5, y + 0.5)."""

    name = "mini-pixel-corner"
    bug = "pixel_corner"


class MiniRasterAffine(MiniRaster):
    """Broken on purpose: affine (screen-space linear) instead of perspective-correct attributes."""

    name = "mini-affine"
    bug = "affine"
