"""The pygfx adapter: oracle scenes rasterized by WebGPU (wgpu-py) on Mesa's lavapipe.

The device is pygfx's shared one (``pygfx.renderers.wgpu.get_shared``) on the Vulkan
adapter (lavapipe, ``mesa-vulkan-drivers``); the passes are drawn with wgpu-py, the GPU
layer pygfx is built on, not with pygfx's own renderer (whose internal color target is
8-bit sRGB and which has no MSAA: docs/RENDERERS.md).

- Conventions, declared (``PygfxRenderer.conventions``) rather than corrected: WebGPU's
  framebuffer origin is the top-left (row 0 is the image's top row, no flip), its 4x
  sample positions Vulkan's standard ones, its vertex transform float32, lavapipe's
  subpixel precision 8 bits; color is rendered into rgba32float.
- Matrices: the scene's own view and projection, composed in float64 and converted to
  WebGPU's clip depth ``0 <= z <= w`` by ``CLIP_DEPTH`` (``z' = (w - z) / 2``: the depth
  buffer holds the oracle's window depth), depth test ``less``, no culling, meshes in
  the scene's order.
- Shaders: ``shaders/mesh.wgsl`` (the seed's Blinn-Phong at Phong, Gouraud and flat
  frequencies, unlit, vertex colors, point / spot / directional lights, the texture as
  ``color`` or ``k_d``, AO, normal, bump and environment maps, shadow-map lookups with
  PCF; linear output), ``shaders/shadow.wgsl`` (each shadowed light's depth and slope
  map) and ``shaders/resolve.wgsl`` (mean color and coverage, the nearest sample's eye
  depth), with 1 or 4 samples; ssaaK as a K-times larger render on the oracle's snap
  grid, box-averaged.

Modules: :mod:`.adapter` (the renderer: device, pipelines, passes, readback),
:mod:`.scene_data` (the scene as uniform, storage and vertex arrays; what is refused),
:mod:`.textures` (textures and samplers). Importing the package imports neither pygfx
nor wgpu.
"""

from conformance.renderers.pygfx.adapter import SHADER_DIR, PygfxRenderer
from conformance.renderers.pygfx.scene_data import CLIP_DEPTH, check_scene, index_array, vertex_array

__all__ = ["PygfxRenderer", "CLIP_DEPTH", "SHADER_DIR", "vertex_array", "index_array", "check_scene"]
