"""The Mitsuba 3 adapter: oracle scenes rendered by a real ray tracer.

:class:`MitsubaRenderer` (in :mod:`.adapter`) reproduces the oracle's rasterization
conventions with one ray per sample position, the adapter's own Blinn-Phong BSDF and
an integrator that shades one hit as a rasterizer does. The modules, one purpose each:

- :mod:`.adapter`: the :class:`~conformance.renderers.base.Renderer` (availability,
  info, render and the resolve of the sample positions);
- :mod:`.variant`: which Mitsuba variant (``llvm_ad_rgb`` or ``scalar_rgb``) and
  importing Mitsuba in it;
- :mod:`.plugins`: the Python plugins' names and registration; the plugin classes,
  each at module level in its own module, :mod:`.bsdf` and :mod:`.integrator` (they
  subclass Mitsuba's classes, which need a variant set first: imported on first render
  only);
- :mod:`.scene_build`: an oracle scene as Mitsuba scenes (meshes, emitters, integrator);
- :mod:`.sensors`: the camera and the rays through a sample position;
- :mod:`.geometry`, :mod:`.textures`, :mod:`.gouraud`: world-space meshes and tangents,
  bitmaps and environment maps, per-vertex lighting for Gouraud shading;
- :mod:`.checks`: the scenes the adapter refuses, and why.

docs/RENDERERS.md has what was measured against the oracle, how, and on which
versions. Importing this package does not import Mitsuba or Dr.Jit.
"""

from conformance.renderers.mitsuba.adapter import MitsubaRenderer

__all__ = ["MitsubaRenderer"]
