"""The pyrender adapter: oracle scenes rendered by OpenGL (Mesa llvmpipe through EGL).

:class:`PyrenderRenderer` (in :mod:`.adapter`) drives pyrender 0.1.45 with its own
framebuffer, shaders (``shaders/mesh.{vert,frag}``), textures and shadow pass, patched
in a subclass of pyrender's ``Renderer`` (:mod:`.gl_renderer`). The modules, one
purpose each:

- :mod:`.adapter`: the :class:`~conformance.renderers.base.Renderer` (availability,
  info, render);
- :mod:`.context`: the process's one OffscreenRenderer and EGL context;
- :mod:`.gl_renderer`: pyrender's ``Renderer`` and ``Scene`` subclassed (imports
  pyrender and OpenGL: imported on first render only);
- :mod:`.scene_build`: an oracle scene as a pyrender scene;
- :mod:`.uniforms`, :mod:`.lights`: what the shaders read;
- :mod:`.textures`: the oracle's textures and maps as GL textures;
- :mod:`.shadow_pass`: shadow maps (the light's matrix, the plan, the depth pass);
- :mod:`.sampling`: point, msaa4 and ssaaK as GL renders them;
- :mod:`.limits`: the GL's limits and the refusals of scenes beyond them.

docs/RENDERERS.md has what was measured against the oracle, how, and on which
versions. Importing this package is cheap and never fails: pyrender is imported on
first use.
"""

from conformance.renderers.pyrender.adapter import PyrenderRenderer
from conformance.renderers.pyrender.lights import MAX_POINT_LIGHTS
from conformance.renderers.pyrender.uniforms import SHADER_DIR

__all__ = ["PyrenderRenderer", "MAX_POINT_LIGHTS", "SHADER_DIR"]
