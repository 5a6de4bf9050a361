"""pyrender's ``Renderer`` and ``Scene`` subclassed: the adapter's framebuffer, shaders and order.

Importing this module imports pyrender and PyOpenGL (the adapter imports it on first
render, through :func:`conformance.renderers.pyrender.context.shared_offscreen`).
pyrender is used for what it does well (an EGL context, vertex buffers, the draw loop,
camera, light and model uniforms); :class:`OracleGLRenderer` overrides its private
methods where its defaults would make the comparison with the oracle meaningless:

- its own float framebuffer (RGBA32F color, alpha = coverage; R32F eye depth;
  DEPTH_COMPONENT32F), single-sample or 4 samples, read with ``glReadPixels(GL_FLOAT)``;
  under MSAA a resolve pass takes the nearest sample's depth (the oracle's definition);
- rendered y-mirrored (:data:`Y_FLIP`) so that llvmpipe's fill rule and sample pattern
  match D3D / Vulkan in image order, as the oracle's;
- its shader program cache reads ``shaders/mesh.{vert,frag}`` (Blinn-Phong at the
  oracle's frequencies, linear output) and each draw sets the ``oracle_*`` uniforms
  (:mod:`.uniforms`), textures (:mod:`.textures`) and shadow maps (:mod:`.shadow_pass`);
- meshes are drawn in the scene's order and lights iterated in it
  (:class:`OrderedScene`), all of a scene's point lights in one pass.

docs/RENDERERS.md has what was measured and why each override exists.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from conformance.renderers.pyrender import shadow_pass
from conformance.renderers.pyrender.context import gl, import_pyrender
from conformance.renderers.pyrender.lights import MAX_POINT_LIGHTS
from conformance.renderers.pyrender.textures import upload_aux_texture, upload_texture
from conformance.renderers.pyrender.uniforms import (
    AUX_UNITS,
    REQUIRED_UNIFORMS,
    SHADER_DIR,
    SHADOW_UNIT,
    TEXTURE_UNIT,
    f32,
)

# pyrender first: it sets PYOPENGL_PLATFORM=egl (unless set) before OpenGL is imported
pyrender = import_pyrender()
GL = gl()
MAX_N_LIGHTS = pyrender.constants.MAX_N_LIGHTS
RenderFlags = pyrender.constants.RenderFlags
ShaderProgramCache = pyrender.shader_program.ShaderProgramCache

#: Mirrors clip-space y: the adapter renders upside down so that framebuffer memory
#: row 0 is the image's top row (see ``OracleGLRenderer._get_camera_matrices``).
Y_FLIP = np.diag([1.0, -1.0, 1.0, 1.0])

#: Full-screen triangle for the MSAA depth resolve (no vertex buffers needed).
RESOLVE_VERT = """#version 330 core
void main()
{
    gl_Position = vec4(gl_VertexID == 1 ? 3.0 : -1.0, gl_VertexID == 2 ? 3.0 : -1.0, 0.0, 1.0);
}
"""

#: Per pixel: the nearest sample's window depth (first of equals, as numpy.argmin) and
#: the eye depth its primitive had at the pixel center (the oracle's MSAA depth).
RESOLVE_FRAG = """#version 330 core
uniform sampler2DMS window_depth_ms;
uniform sampler2DMS eye_depth_ms;
uniform int n_samples;
layout(location = 0) out float eye_out;
void main()
{
    ivec2 p = ivec2(gl_FragCoord.xy);
    float best = 1.0;
    float eye = 0.0;
    for (int i = 0; i < n_samples; i++) {
        float d = texelFetch(window_depth_ms, p, i).r;
        if (d < best) {
            best = d;
            eye = texelFetch(eye_depth_ms, p, i).r;
        }
    }
    eye_out = eye;
    gl_FragDepth = best;
}
"""


class OrderedScene(pyrender.Scene):
    """pyrender's ``Scene`` iterating its lights in the oracle scene's order.

    pyrender keeps light nodes in sets, so their order (and the float sum of their
    contributions) would change from one build of the same scene to the next.
    """

    @property
    def light_nodes(self):
        return sorted(super().light_nodes, key=lambda n: getattr(n, "oracle_order", 0))


class OracleGLRenderer(pyrender.Renderer):
    """pyrender's ``Renderer`` drawing into RGBA32F / DEPTH32F targets with the oracle's
    shaders, in the scene's order; ``oracle_samples`` (1 or 4) and ``oracle_snap`` (ssaaK:
    K / 2^subpixel_bits, else 0) are set by the adapter before each render."""

    def __init__(self, viewport_width: int, viewport_height: int) -> None:
        super().__init__(viewport_width, viewport_height)
        self._program_cache = ShaderProgramCache(shader_dir=str(SHADER_DIR))
        self.oracle_samples = 1
        self.oracle_snap = 0.0  # ssaaK: K / 2^bits (see mesh.vert), 0 otherwise
        self._oracle_fb_key: tuple[int, int, int] | None = None
        self._oracle_fbs: list[int] = []
        self._oracle_rbs: list[int] = []
        self._oracle_texs: list[int] = []
        self._oracle_ms_tex: dict[int, int] = {}
        self._oracle_resolve: tuple[int, int] | None = None
        self._oracle_checked: set[int] = set()
        self._oracle_locs: dict[tuple[int, str], int] = {}
        self._oracle_gl_textures: dict[Any, int] = {}  # id(oracle Texture) or map key -> GL name
        self._oracle_shadow_program: int | None = None
        self._oracle_shadow_tex = 0  # the current render's shadow maps (0: none)

    # -- shaders ------------------------------------------------------------------

    def _compute_max_n_lights(self, flags):
        """All of a scene's point lights in one pass (see ``MAX_POINT_LIGHTS``)."""
        return [MAX_N_LIGHTS, MAX_N_LIGHTS, MAX_POINT_LIGHTS]

    def _get_camera_matrices(self, scene):
        """pyrender's V and P, with P mirrored in y (``Y_FLIP @ P``).

        llvmpipe applies its fill rule (D3D's top-left) and its standard sample
        pattern in framebuffer memory order, and GL stores the image bottom row
        first; mirrored, memory row 0 holds the image's top row, as in D3D and
        Vulkan, whose conventions the oracle follows (measured: docs/RENDERERS.md,
        "Orientation"). The readback then needs no row flip.
        """
        V, P = super()._get_camera_matrices(scene)
        return V, Y_FLIP @ P

    def _sorted_mesh_nodes(self, scene):
        """The oracle's draw order (pyrender's is far-to-near over a set)."""
        return sorted(scene.mesh_nodes, key=lambda n: getattr(n, "oracle_order", 0))

    def _location(self, program_id: int, name: str) -> int:
        key = (program_id, name)
        if key not in self._oracle_locs:
            self._oracle_locs[key] = GL.glGetUniformLocation(program_id, name)
        return self._oracle_locs[key]

    # -- the render: shadow pass, then pyrender's ----------------------------------

    def render(self, scene, flags, seg_node_map=None):
        """The shadow pass (when the scene has maps), then pyrender's render; the
        textures uploaded for them are deleted afterwards."""
        try:
            plan = getattr(scene, "oracle_shadow", None)
            if plan is not None:
                self._oracle_shadow_pass(plan)
            return super().render(scene, flags, seg_node_map=seg_node_map)
        finally:
            if self._oracle_gl_textures:
                GL.glDeleteTextures(list(self._oracle_gl_textures.values()))
                self._oracle_gl_textures = {}
            if self._oracle_shadow_tex:
                GL.glDeleteTextures([self._oracle_shadow_tex])
                self._oracle_shadow_tex = 0

    # -- shadow maps and textures -------------------------------------------------

    def _shadow_program(self) -> int:
        if self._oracle_shadow_program is None:
            self._oracle_shadow_program = shadow_pass.compile_program()
        return self._oracle_shadow_program

    def _oracle_shadow_pass(self, plan: dict[str, Any]) -> None:
        """Render every slot's depth image from its light (course notes, "Shadow mapping",
        step 1) into one new RG32F texture (``shadow_pass.draw_maps``), which ``render``
        deletes afterwards, even when a GL call of the pass raises."""
        prog = self._shadow_program()
        self._oracle_shadow_tex = shadow_pass.allocate_maps(plan["width"], plan["height"])
        shadow_pass.draw_maps(prog, plan, self._oracle_shadow_tex)

    def oracle_read_shadow_maps(self) -> np.ndarray:
        """The current shadow texture as (H, W, 2) float32, row 0 at the bottom (tests)."""
        return shadow_pass.read_maps(self._oracle_shadow_tex)

    def _oracle_texture(self, tex) -> int:
        """The GL texture of an oracle ``Texture``, uploaded on first use in a render
        (``textures.upload_texture``: RGB32F, the oracle's own mip levels)."""
        key = id(tex)
        if key in self._oracle_gl_textures:
            return self._oracle_gl_textures[key]
        from conformance.renderers.pyrender.limits import gl_texture_limits

        max_aniso = gl_texture_limits()["max_anisotropy"] if tex.min_filter == "anisotropic" else 1.0
        return upload_texture(tex, max_aniso, self._oracle_gl_textures, key)

    def _oracle_aux_texture(self, image: np.ndarray, wrap_s: str, wrap_t: str,
                            filt: str, layers: bool = False) -> int:
        """The GL texture of an AO, normal, bump or environment map, uploaded on first use
        in a render (``textures.upload_aux_texture``: level 0, RGB32F)."""
        key = ("aux", id(image), wrap_s, wrap_t, filt, layers)
        if key in self._oracle_gl_textures:
            return self._oracle_gl_textures[key]
        return upload_aux_texture(self._oracle_gl_textures, key, image, wrap_s, wrap_t, filt, layers)

    def _bind_aux(self, pid: int, aux: dict[str, tuple]) -> None:
        """Bind the maps of ``aux`` (sampler name -> upload arguments) to their units."""
        for sampler, unit in AUX_UNITS.items():
            GL.glUniform1i(self._location(pid, sampler), unit)
            if sampler in aux:
                args = aux[sampler]
                GL.glActiveTexture(GL.GL_TEXTURE0 + unit)
                GL.glBindTexture(GL.GL_TEXTURE_2D, self._oracle_aux_texture(*args))
        GL.glActiveTexture(GL.GL_TEXTURE0)

    def _bind_and_draw_primitive(self, primitive, pose, program, flags):
        """Set the oracle uniforms, texture and sampling state, then let pyrender draw.

        Runs after pyrender's ``glEnable(GL_MULTISAMPLE)`` in ``_forward_pass``,
        so the sampling state set here is the one the draw uses.
        """
        uniforms = getattr(primitive, "oracle_uniforms", None)
        tex = getattr(primitive, "oracle_texture", None)
        if uniforms is not None and not flags & RenderFlags.DEPTH_ONLY:
            pid = program._program_id
            if pid not in self._oracle_checked:
                need = REQUIRED_UNIFORMS + (("oracle_texture",) if tex is not None else ()) + (
                # the compiler drops them from programs without tangents and uvs
                ("oracle_bump_scale", "oracle_bump_texel") if uniforms["oracle_detail"] else ())
                missing = [n for n in need if self._location(pid, n) < 0]
                if missing:
                    raise RuntimeError(
                        f"pyrender shaders in {SHADER_DIR} lack uniforms {missing}")
                self._oracle_checked.add(pid)
            for name, value in uniforms.items():
                loc = self._location(pid, name)
                if np.shape(value) == (4, 4):  # row-major numpy: transpose on upload
                    GL.glUniformMatrix4fv(loc, 1, GL.GL_TRUE, f32(value))
                elif isinstance(value, int):
                    GL.glUniform1i(loc, value)
                elif isinstance(value, float):
                    GL.glUniform1f(loc, value)
                elif len(value) == 2:
                    GL.glUniform2fv(loc, 1, np.asarray(value, dtype=np.float32))
                else:
                    GL.glUniform3fv(loc, 1, np.asarray(value, dtype=np.float32))
            GL.glUniform1i(self._location(pid, "oracle_texture"), TEXTURE_UNIT)
            self._bind_aux(pid, getattr(primitive, "oracle_aux", {}))
            GL.glUniform1i(self._location(pid, "oracle_shadow_maps"), SHADOW_UNIT)
            GL.glUniform1f(self._location(pid, "oracle_snap"), float(self.oracle_snap))
            GL.glUniform2f(self._location(pid, "oracle_viewport"), float(self.viewport_width),
                           float(self.viewport_height))
            GL.glActiveTexture(GL.GL_TEXTURE0 + SHADOW_UNIT)
            GL.glBindTexture(GL.GL_TEXTURE_2D, self._oracle_shadow_tex)
            GL.glActiveTexture(GL.GL_TEXTURE0)
            if tex is not None:
                name = self._oracle_texture(tex)
                GL.glActiveTexture(GL.GL_TEXTURE0 + TEXTURE_UNIT)
                GL.glBindTexture(GL.GL_TEXTURE_2D, name)
                GL.glActiveTexture(GL.GL_TEXTURE0)
                GL.glUniform1i(self._location(pid, "oracle_texture"), TEXTURE_UNIT)
        if self.oracle_samples > 1:
            GL.glEnable(GL.GL_MULTISAMPLE)
        else:
            GL.glDisable(GL.GL_MULTISAMPLE)
        super()._bind_and_draw_primitive(primitive, pose, program, flags)

    # -- framebuffers -------------------------------------------------------------
    #
    # Single-sample (``point``): one FBO, drawn and read. Attachments: 0 RGBA32F
    # color (alpha = coverage), 1 R32F eye depth written by mesh.frag, DEPTH32F.
    # ``msaa4``: pyrender draws into a 4-sample FBO (RGBA32F renderbuffer, R32F and
    # DEPTH32F multisample textures); color is resolved by glBlitFramebuffer (the
    # average of the samples), and a small resolve pass writes, per pixel, the
    # window depth of the nearest sample and the eye depth that sample's primitive
    # had at the pixel center: the oracle's definition of a multisampled depth
    # (GL leaves the depth resolve of a blit to the implementation; llvmpipe keeps
    # one sample, background where that sample is empty).

    def _storage(self, fmt: int, w: int, h: int, samples: int, texture: bool) -> int:
        if texture:
            tex = int(GL.glGenTextures(1))
            self._oracle_texs.append(tex)
            GL.glBindTexture(GL.GL_TEXTURE_2D_MULTISAMPLE, tex)
            GL.glTexImage2DMultisample(GL.GL_TEXTURE_2D_MULTISAMPLE, samples, fmt, w, h,
                                       GL.GL_TRUE)
            got = GL.glGetTexLevelParameteriv(GL.GL_TEXTURE_2D_MULTISAMPLE, 0,
                                              GL.GL_TEXTURE_SAMPLES)
            GL.glBindTexture(GL.GL_TEXTURE_2D_MULTISAMPLE, 0)
        else:
            rb = int(GL.glGenRenderbuffers(1))
            self._oracle_rbs.append(rb)
            GL.glBindRenderbuffer(GL.GL_RENDERBUFFER, rb)
            if samples:
                GL.glRenderbufferStorageMultisample(GL.GL_RENDERBUFFER, samples, fmt, w, h)
            else:
                GL.glRenderbufferStorage(GL.GL_RENDERBUFFER, fmt, w, h)
            got = GL.glGetRenderbufferParameteriv(GL.GL_RENDERBUFFER,
                                                  GL.GL_RENDERBUFFER_SAMPLES)
        got = int(np.asarray(got).ravel()[0])
        if got != samples:  # the oracle's sample pattern assumes exactly this count
            raise RuntimeError(f"pyrender: asked for {samples} samples, the GL gave {got}")
        return rb if not texture else tex

    def _make_fbo(self, w: int, h: int, samples: int) -> int:
        ms = samples > 1
        fbo = int(GL.glGenFramebuffers(1))
        self._oracle_fbs.append(fbo)
        GL.glBindFramebuffer(GL.GL_DRAW_FRAMEBUFFER, fbo)
        GL.glFramebufferRenderbuffer(
            GL.GL_DRAW_FRAMEBUFFER, GL.GL_COLOR_ATTACHMENT0, GL.GL_RENDERBUFFER,
            self._storage(GL.GL_RGBA32F, w, h, samples if ms else 0, False))
        for att, fmt in ((GL.GL_COLOR_ATTACHMENT1, GL.GL_R32F),
                         (GL.GL_DEPTH_ATTACHMENT, GL.GL_DEPTH_COMPONENT32F)):
            if ms:
                tex = self._storage(fmt, w, h, samples, True)
                GL.glFramebufferTexture2D(GL.GL_DRAW_FRAMEBUFFER, att,
                                          GL.GL_TEXTURE_2D_MULTISAMPLE, tex, 0)
                self._oracle_ms_tex[att] = tex
            else:
                GL.glFramebufferRenderbuffer(GL.GL_DRAW_FRAMEBUFFER, att,
                                             GL.GL_RENDERBUFFER,
                                             self._storage(fmt, w, h, 0, False))
        GL.glDrawBuffers(2, [GL.GL_COLOR_ATTACHMENT0, GL.GL_COLOR_ATTACHMENT1])
        status = GL.glCheckFramebufferStatus(GL.GL_DRAW_FRAMEBUFFER)
        if status != GL.GL_FRAMEBUFFER_COMPLETE:
            raise RuntimeError(f"pyrender: float framebuffer incomplete (status {status})")
        return fbo

    def _configure_main_framebuffer(self):
        """Float targets; pyrender draws into ``_main_fb_ms`` and we read ``_main_fb``."""
        key = (self.viewport_width, self.viewport_height, self.oracle_samples)
        if self._main_fb is not None and key == self._oracle_fb_key:
            return
        self._delete_main_framebuffer()
        w, h, s = key
        self._main_fb = self._make_fbo(w, h, 1)
        self._main_fb_ms = self._make_fbo(w, h, s) if s > 1 else self._main_fb
        self._main_fb_dims = (w, h)
        self._oracle_fb_key = key

    def _delete_main_framebuffer(self):
        if self._oracle_fbs:
            GL.glDeleteFramebuffers(len(self._oracle_fbs), self._oracle_fbs)
        if self._oracle_rbs:
            GL.glDeleteRenderbuffers(len(self._oracle_rbs), self._oracle_rbs)
        if self._oracle_texs:
            GL.glDeleteTextures(self._oracle_texs)
        self._oracle_fbs, self._oracle_rbs, self._oracle_texs = [], [], []
        self._oracle_ms_tex = {}
        self._main_fb = self._main_fb_ms = None
        self._main_cb = self._main_db = self._main_cb_ms = self._main_db_ms = None
        self._main_fb_dims = (None, None)
        self._oracle_fb_key = None

    def _resolve_program(self) -> int:
        if self._oracle_resolve is None:
            from OpenGL.GL import shaders

            vao = int(GL.glGenVertexArrays(1))
            GL.glBindVertexArray(vao)  # compileProgram validates against a bound VAO
            prog = shaders.compileProgram(
                shaders.compileShader(RESOLVE_VERT, GL.GL_VERTEX_SHADER),
                shaders.compileShader(RESOLVE_FRAG, GL.GL_FRAGMENT_SHADER))
            GL.glBindVertexArray(0)
            self._oracle_resolve = (int(prog), vao)
        return self._oracle_resolve[0]

    def _resolve_depth(self, w: int, h: int) -> None:
        """Nearest-sample window depth and its eye depth into the single-sample FBO."""
        prog = self._resolve_program()
        GL.glBindFramebuffer(GL.GL_DRAW_FRAMEBUFFER, self._main_fb)
        GL.glDrawBuffers(1, [GL.GL_COLOR_ATTACHMENT1])
        GL.glViewport(0, 0, w, h)
        GL.glDisable(GL.GL_BLEND)
        GL.glDisable(GL.GL_CULL_FACE)
        GL.glEnable(GL.GL_DEPTH_TEST)  # depth writes need the test on: ALWAYS passes
        GL.glDepthFunc(GL.GL_ALWAYS)
        GL.glDepthMask(GL.GL_TRUE)
        GL.glUseProgram(prog)
        for unit, (att, name) in enumerate(((GL.GL_DEPTH_ATTACHMENT, "window_depth_ms"),
                                            (GL.GL_COLOR_ATTACHMENT1, "eye_depth_ms"))):
            GL.glActiveTexture(GL.GL_TEXTURE0 + unit)
            GL.glBindTexture(GL.GL_TEXTURE_2D_MULTISAMPLE, self._oracle_ms_tex[att])
            GL.glUniform1i(GL.glGetUniformLocation(prog, name), unit)
        GL.glUniform1i(GL.glGetUniformLocation(prog, "n_samples"), self.oracle_samples)
        GL.glBindVertexArray(self._oracle_resolve[1])
        GL.glDrawArrays(GL.GL_TRIANGLES, 0, 3)
        GL.glBindVertexArray(0)
        GL.glUseProgram(0)
        for unit in (1, 0):
            GL.glActiveTexture(GL.GL_TEXTURE0 + unit)
            GL.glBindTexture(GL.GL_TEXTURE_2D_MULTISAMPLE, 0)
        GL.glDepthFunc(GL.GL_LESS)
        GL.glDrawBuffers(2, [GL.GL_COLOR_ATTACHMENT0, GL.GL_COLOR_ATTACHMENT1])

    def _read_main_framebuffer(self, scene, flags):
        """(RGBA, eye depth, window depth), float32, (H, W), row 0 at the image top."""
        w, h = self._main_fb_dims
        if self._main_fb_ms != self._main_fb:
            GL.glBindFramebuffer(GL.GL_READ_FRAMEBUFFER, self._main_fb_ms)
            GL.glReadBuffer(GL.GL_COLOR_ATTACHMENT0)
            GL.glBindFramebuffer(GL.GL_DRAW_FRAMEBUFFER, self._main_fb)
            GL.glDrawBuffers(1, [GL.GL_COLOR_ATTACHMENT0])
            # resolve: "the samples ... are converted to a single sample" (average)
            GL.glBlitFramebuffer(0, 0, w, h, 0, 0, w, h, GL.GL_COLOR_BUFFER_BIT,
                                 GL.GL_NEAREST)
            self._resolve_depth(w, h)
        GL.glBindFramebuffer(GL.GL_READ_FRAMEBUFFER, self._main_fb)
        GL.glPixelStorei(GL.GL_PACK_ALIGNMENT, 1)
        GL.glReadBuffer(GL.GL_COLOR_ATTACHMENT0)
        rgba = GL.glReadPixels(0, 0, w, h, GL.GL_RGBA, GL.GL_FLOAT)
        GL.glReadBuffer(GL.GL_COLOR_ATTACHMENT1)
        eye = GL.glReadPixels(0, 0, w, h, GL.GL_RED, GL.GL_FLOAT)
        depth = GL.glReadPixels(0, 0, w, h, GL.GL_DEPTH_COMPONENT, GL.GL_FLOAT)
        GL.glReadBuffer(GL.GL_COLOR_ATTACHMENT0)
        # Memory row 0 is the image's top row (see _get_camera_matrices).
        return tuple(np.frombuffer(a, dtype=np.float32).reshape(shape).copy()
                     for a, shape in ((rgba, (h, w, 4)), (eye, (h, w)), (depth, (h, w))))

    def delete(self):
        """pyrender's cleanup, plus the resolve program."""
        if self._oracle_resolve is not None:
            prog, vao = self._oracle_resolve
            GL.glDeleteProgram(prog)
            GL.glDeleteVertexArrays(1, [vao])
            self._oracle_resolve = None
        if self._oracle_shadow_program is not None:
            GL.glDeleteProgram(self._oracle_shadow_program)
            self._oracle_shadow_program = None
        super().delete()
