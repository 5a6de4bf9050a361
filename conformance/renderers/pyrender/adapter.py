"""The pyrender adapter's :class:`PyrenderRenderer`: availability, info and ``render``.

``render`` checks the scene against the adapter's and the GL's limits, builds the
pyrender scene (:mod:`.scene_build`), draws it with the process's one context
(:mod:`.context`, :mod:`.gl_renderer`) and resolves ssaa (:mod:`.sampling`) into a
:class:`~oracle.scene.Frame`. pyrender and OpenGL are imported on first use, not by
importing this module.
"""

from __future__ import annotations

import os
import time
from typing import ClassVar

import numpy as np

from conformance.renderers.base import Renderer, RendererUnavailable
from conformance.renderers.pyrender import context
from conformance.renderers.pyrender.context import LOCK, gl, import_pyrender, shared_offscreen
from conformance.renderers.pyrender.lights import MAX_POINT_LIGHTS
from conformance.renderers.pyrender.limits import check_sizes, check_texture, gl_texture_limits
from conformance.renderers.pyrender.sampling import gl_sampling
from conformance.renderers.pyrender.scene_build import build
from conformance.renderers.pyrender.shadow_pass import shadow_plan
from conformance.renderers.pyrender.uniforms import SHADER_DIR
from conformance.renderers.supersample import box_downsample
from oracle.scene import Frame, Scene

INSTALL_HINT = (
    "install the Debian packages libegl1 libegl-mesa0 libgl1-mesa-dri (Mesa's EGL and "
    "software OpenGL) and the pip extra gfx-oracle[pyrender] (pyrender==0.1.45, trimesh, "
    "pyglet); pyrender runs headless with PYOPENGL_PLATFORM=egl"
)


class PyrenderRenderer(Renderer):
    """Oracle scenes rendered by pyrender 0.1.45 on OpenGL (Mesa llvmpipe via EGL)."""

    name: ClassVar[str] = "pyrender"
    # top_left_rule: with the y-flipped projection, llvmpipe's fill rule owns exactly the
    # oracle's samples on edges through pixel centers (test_pyrender: 0 of 3,136 px differ).
    # texture.*: GL's own filters on RGB32F textures with the oracle's mip levels
    # (test_pyrender, test_texture_band). texture.anisotropic is added per instance by
    # availability() when the GL has an anisotropy extension (ANISOTROPY_EXTENSIONS);
    # never texture.bicubic or texture.ewa (not GL filters): such scenes are n/a.
    # light.*, ao_map, normal_map, bump, envmap.latlong/sphere: mesh.frag mirrors oracle.lighting.
    # incident and oracle.pipeline's maps (test_pyrender). shadow_map: the adapter's depth
    # pass and the shaders' lookup (oracle.shadow's conventions; test_pyrender section 7).
    # ssaa: K-times larger point sampling, box-averaged (section 8). No ray-traced shadows,
    # no solid textures (render() refuses both). envmap.cube: on envmap_cube_reflection only
    # px where the oracle's own r is a float64 tie between two faces differ (15 of its 68;
    # test_pyrender::test_cube_envmap_differs_only_on_ties; the scene's pyrender check
    # counts them).
    capabilities: frozenset[str] = frozenset({
        "coverage", "depth", "perspective", "orthographic", "vertex_color", "unlit",
        "blinn_phong", "phong_shading", "gouraud_shading", "flat_shading", "msaa",
        "near_clip", "multiple_lights", "top_left_rule",
        "texture.nearest", "texture.bilinear", "texture.mipmap_nearest", "texture.mipmap_linear",
        "light.spot", "light.directional", "ao_map", "normal_map", "bump",
        "envmap.latlong", "envmap.sphere", "envmap.cube", "shadow_map", "ssaa",
    })

    def __init__(self) -> None:
        self._info: dict[str, str] | None = None
        self.last_timings: dict[str, float] = {}

    # -- availability and info ---------------------------------------------------------

    def availability(self) -> tuple[bool, str]:
        """Import pyrender and create (and keep) the EGL context; say what is missing."""
        platform = os.environ.get("PYOPENGL_PLATFORM", "egl")
        extra = ("" if platform == "egl" else
                 f" (PYOPENGL_PLATFORM={platform!r}; this adapter needs 'egl')")
        try:
            import_pyrender()
        except Exception as e:  # ImportError, or PyOpenGL failing to load a platform
            return False, (f"pyrender does not import{extra} ({type(e).__name__}: {e}); "
                           f"{INSTALL_HINT}")
        try:
            with LOCK:
                osr = shared_offscreen(8, 8)
                osr._platform.make_current()
                version = gl().glGetString(gl().GL_VERSION)
                limits = gl_texture_limits() if version else {}
            if not version:
                raise RuntimeError("glGetString(GL_VERSION) returned nothing")
            if limits["anisotropic"]:
                self.capabilities = type(self).capabilities | {"texture.anisotropic"}
        except RendererUnavailable as e:
            return False, str(e)
        except Exception as e:
            return False, (f"pyrender cannot create an OpenGL context{extra} "
                           f"({type(e).__name__}: {e}); {INSTALL_HINT}")
        return True, ""

    def info(self) -> dict[str, str]:
        """pyrender and PyOpenGL versions, GL strings and the sampling configuration."""
        if self._info is not None:
            return dict(self._info)
        ok, why = self.availability()
        if not ok:
            raise RendererUnavailable(why)
        pyrender = import_pyrender()
        import OpenGL

        GL = gl()
        with LOCK:
            osr = shared_offscreen(8, 8)
            osr._platform.make_current()

            def s(name: int) -> str:
                v = GL.glGetString(name)
                return v.decode() if isinstance(v, bytes) else str(v)

            def i(name: int) -> str:
                return str(int(np.asarray(GL.glGetIntegerv(name)).ravel()[0]))

            max_samples, subpixel_bits = i(GL.GL_MAX_SAMPLES), i(GL.GL_SUBPIXEL_BITS)
            limits = gl_texture_limits()
            positions = self._sample_positions(osr)
        self._info = {
            "pyrender": pyrender.__version__,
            "PyOpenGL": OpenGL.__version__,
            "platform": os.environ.get("PYOPENGL_PLATFORM", ""),
            "GL_VENDOR": s(GL.GL_VENDOR),
            "GL_RENDERER": s(GL.GL_RENDERER),
            "GL_VERSION": s(GL.GL_VERSION),
            "framebuffer": "RGBA32F color + DEPTH_COMPONENT32F, glReadPixels GL_FLOAT",
            "msaa": ("point: single-sample framebuffer, GL_MULTISAMPLE disabled; msaa4: "
                     "4-sample framebuffer, GL_MULTISAMPLE enabled, one shader run per "
                     "pixel, color resolved by glBlitFramebuffer, depth by a "
                     "nearest-sample pass; rendered y-mirrored so that the fill rule and "
                     "the sample pattern match D3D/Vulkan in image order"),
            "msaa4_sample_positions": positions + " (GL_SAMPLE_POSITION, memory order)",
            "GL_MAX_SAMPLES": max_samples,
            "GL_SUBPIXEL_BITS": subpixel_bits,
            "shaders": str(SHADER_DIR),
            "textures": ("GL_RGB32F (linear float, no 8-bit quantization), the oracle's mip "
                         "pyramid uploaded level by level (not glGenerateMipmap), GL filters, "
                         "wrap modes, TEXTURE_LOD_BIAS, border color 0; bicubic and EWA are "
                         "not GL filters (n/a)"),
            "shadows": ("map: the adapter's own depth pass per light (RG32F depth + slope, "
                        "DEPTH_COMPONENT32F test, single-sample), nearest-texel tests with "
                        "constant + slope-scaled bias and k x k PCF in mesh.vert/mesh.frag; "
                        "ray: n/a"),
            "ssaa": ("ssaaK: K-times larger single-sample render, vertices rounded to the "
                     "oracle's subpixel grid in mesh.vert, box-averaged color and coverage, "
                     "nearest-sample depth"),
            "anisotropy": (f"{limits['anisotropy_extension']}, GL_MAX_TEXTURE_MAX_ANISOTROPY "
                           f"{limits['max_anisotropy']:g}"),
            "GL_MAX_TEXTURE_LOD_BIAS": f"{limits['max_lod_bias']:g}",
        }
        return dict(self._info)

    @staticmethod
    def _sample_positions(osr) -> str:
        """GL_SAMPLE_POSITION of a 4-sample framebuffer (x, y up, from the bottom-left)."""
        GL = gl()
        r = osr._renderer
        saved = r.oracle_samples
        r.oracle_samples = 4
        r.viewport_width = r.viewport_height = 8
        try:
            r._configure_main_framebuffer()
            GL.glBindFramebuffer(GL.GL_DRAW_FRAMEBUFFER, r._main_fb_ms)
            pts = []
            for i in range(4):
                xy = np.zeros(2, dtype=np.float32)  # PyOpenGL 3.1.0 needs the out array
                GL.glGetMultisamplefv(GL.GL_SAMPLE_POSITION, i, xy)
                pts.append((float(xy[0]), float(xy[1])))
        finally:
            r.oracle_samples = saved
            r._delete_main_framebuffer()
        return " ".join(f"({x:g},{y:g})" for x, y in pts)

    # -- rendering ---------------------------------------------------------------------

    def render(self, scene: Scene) -> Frame:
        """Render ``scene`` (docs/RENDERERS.md says what is patched in pyrender and why)."""
        samples, grid = gl_sampling(scene)  # grid: ssaaK renders K times larger
        if len(scene.lights) > MAX_POINT_LIGHTS:
            raise ValueError(
                f"scene {scene.name!r}: {len(scene.lights)} lights; the pyrender adapter "
                f"draws at most {MAX_POINT_LIGHTS} point lights")
        plan = shadow_plan(scene)
        for mesh in scene.meshes:
            if mesh.material.solid is not None:
                raise ValueError(
                    f"mesh {mesh.name!r}: solid textures are not rendered by the pyrender adapter")
        t0 = time.perf_counter()
        import_pyrender()
        from pyrender.constants import RenderFlags

        w, h = scene.width * grid, scene.height * grid
        with LOCK:
            try:
                osr = shared_offscreen(w, h)
            except RendererUnavailable:
                raise
            except Exception as e:  # no context: say what to install, as availability()
                raise RendererUnavailable(
                    f"pyrender cannot create an OpenGL context ({type(e).__name__}: {e}); "
                    f"{INSTALL_HINT}") from e
            osr._platform.make_current()
            limits = gl_texture_limits()
            # before the scene is built or anything allocated: a too large target is a
            # ValueError naming the field, not a GL error (or a clamped viewport) mid-render
            check_sizes(scene, grid, samples, plan, limits)
            for mesh in scene.meshes:
                check_texture(mesh, limits)
            t1 = time.perf_counter()
            pscene = build(scene, plan)
            t2 = time.perf_counter()
            osr._renderer.oracle_samples = samples
            osr._renderer.oracle_snap = grid / float(1 << scene.subpixel_bits) if grid > 1 else 0.0
            rgba, eye, window_depth = osr.render(
                pscene, RenderFlags.SKIP_CULL_FACES | RenderFlags.RGBA)
        t3 = time.perf_counter()
        depth = np.where(window_depth >= 1.0, np.float32(np.inf), window_depth)
        if grid > 1:
            rgba, eye, depth = box_downsample(rgba, eye, depth, grid)
        frame = Frame(
            color=np.ascontiguousarray(rgba[..., :3], dtype=np.float32),
            depth=np.where(np.isinf(depth), np.float32(np.inf), eye).astype(np.float32),
            aovs={"mask": np.ascontiguousarray(rgba[..., 3], dtype=np.float32)},
            passes=["upload",
                    *(f"shadow_map:{s['light']}:{s['size']}" for s in (plan["slots"] if plan else ())),
                    "forward", *(["resolve"] if samples > 1 else []),
                    *([f"downsample:{grid}x{grid}"] if grid > 1 else []), "readback"],
        )
        self.last_timings = {"import": t1 - t0, "build": t2 - t1, "gl": t3 - t2,
                             "total": time.perf_counter() - t0}
        return frame

    def close(self) -> None:
        """Delete the process's OffscreenRenderer (a later render creates a new one)."""
        context.delete_shared()
        self._info = None
