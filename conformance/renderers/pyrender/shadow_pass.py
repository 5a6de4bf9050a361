"""Shadow maps (course notes, "Shadow mapping"): the light's GL matrix, the plan of a
scene's maps, and the depth pass that renders them.

Step 1 of the technique runs here: every mesh's world-space triangles through each
shadowed light's GL view-projection (:func:`light_view_projection`), single-sample, no
culling, depth test LESS, into one RG32F texture holding the window depth and the
triangle's depth slope. Step 2, the lookup with bias and PCF, is in the shaders
(``shadow_visibility`` in ``shaders/mesh.frag``). The GL calls import PyOpenGL on use;
the plan and the matrices are plain NumPy.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from conformance.renderers.pyrender.uniforms import f32
from oracle.scene import DirectionalLight, Scene, SpotLight

#: Shadow-mapped lights per scene (``SHADOW_SLOTS`` in the shaders); their maps share one
#: texture, each a band of rows (see :func:`shadow_plan`).
MAX_SHADOW_MAPS = 8

#: World-space triangles through the light's GL view-projection, the depth test LESS.
SHADOW_VERT = """#version 330 core
layout(location = 0) in vec3 world;
uniform mat4 light_vp;
void main()
{
    gl_Position = light_vp * vec4(world, 1.0);
}
"""

#: The fragment's window depth and the triangle's depth slope m = |(dz/dx_w, dz/dy_w)|
#: (GL 4.6 section 14.6.5; z is linear in window space over a triangle, so the quad
#: differences are its exact gradient up to float rounding, helper invocations included).
SHADOW_FRAG = """#version 330 core
layout(location = 0) out vec2 depth_slope;
void main()
{
    float z = gl_FragCoord.z;
    depth_slope = vec2(z, length(vec2(dFdx(z), dFdy(z))));
}
"""


def _look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray) -> np.ndarray:
    """gluLookAt: rows ``s = f x up / |f x up|``, ``u = s x f``, ``-f`` with
    ``f = (target - eye) / |target - eye|``, then a translation by ``-eye``."""
    f = (target - eye) / np.linalg.norm(target - eye)
    s = np.cross(f, up)
    s = s / np.linalg.norm(s)
    u = np.cross(s, f)
    m = np.eye(4)
    m[0, :3], m[1, :3], m[2, :3] = s, u, -f
    m[:3, 3] = -m[:3, :3] @ eye
    return m


def light_view_projection(light) -> np.ndarray:
    """The GL view-projection of a light's shadow pass (float64, row-major ``P @ V``).

    ``V = gluLookAt(eye, target, up)`` with ``up`` world +y, or +z when the light looks
    within ``|d_y| > 0.999`` of the y axis (``d`` the unit view direction). A spot light
    looks from its position at its target through ``gluPerspective(2 cutoff, 1, near,
    far)``: its frustum is the cone's bounding square. A directional light looks at
    ``Shadow.center`` from ``center - distance * direction`` through ``glOrtho(-extent,
    extent, -extent, extent, near, far)`` (parallel rays). Window depth is GL's
    ``(z_ndc + 1) / 2``. The oracle (``oracle.lighting.light_matrix``) writes the same
    matrix with z mirrored (``z_ndc = +1`` at near, depth ``(1 - z_ndc) / 2``): the two agree
    up to ``diag(1, 1, -1, 1)``, so their window depths are the same numbers.
    """
    s = light.shadow
    near, far = float(s.near), float(s.far)
    if isinstance(light, SpotLight):
        eye, target = np.asarray(light.position, float), np.asarray(light.target, float)
        f = 1.0 / np.tan(float(light.cutoff))
        proj = np.array([[f, 0, 0, 0], [0, f, 0, 0],
                         [0, 0, (far + near) / (near - far), 2 * far * near / (near - far)],
                         [0, 0, -1, 0]], dtype=np.float64)
    elif isinstance(light, DirectionalLight):
        d = np.asarray(light.direction, float)
        target = np.asarray(s.center, float)
        eye = target - d * float(s.distance)
        e = float(s.extent)
        proj = np.array([[1 / e, 0, 0, 0], [0, 1 / e, 0, 0],
                         [0, 0, -2 / (far - near), -(far + near) / (far - near)],
                         [0, 0, 0, 1]], dtype=np.float64)
    else:
        raise ValueError("point lights have no shadow map (the oracle traces them: method 'ray')")
    view_dir = (target - eye) / np.linalg.norm(target - eye)
    up = np.array([0.0, 0.0, 1.0]) if abs(view_dir[1]) > 0.999 else np.array([0.0, 1.0, 0.0])
    return proj @ _look_at(eye, target, up)


def shadow_plan(scene: Scene) -> dict[str, Any] | None:
    """The shadow maps ``scene`` needs, or None: one slot per light with ``method = "map"``.

    The maps share one texture, light after light in bands of rows (slot s's N x N map at
    rows ``row0 .. row0 + N - 1``), so that the shaders index them with plain integers
    (GLSL 3.30 indexes sampler arrays only with constants). ``triangles``: every mesh's
    triangles in world space (the oracle's ``world_tris``: the occluders are all meshes),
    in the scene's order, three unshared float32 vertices each.
    """
    slots = []
    row0 = 0
    for k, light in enumerate(scene.lights):
        s = light.shadow
        if s is None:
            continue
        if s.method != "map":
            raise ValueError(
                f"scene {scene.name!r}: light {k} casts ray-traced shadows (method 'ray'), "
                f"which a rasterizer does not render (the pyrender adapter renders 'map')")
        slots.append({"light": k, "vp": light_view_projection(light), "size": int(s.size),
                      "row0": row0, "pcf": int(s.pcf),
                      "bias": (float(s.constant_bias), float(s.slope_bias))})
        row0 += int(s.size)
    if not slots:
        return None
    if len(slots) > MAX_SHADOW_MAPS:
        raise ValueError(f"scene {scene.name!r}: {len(slots)} shadow-mapped lights; the pyrender "
                         f"adapter draws at most {MAX_SHADOW_MAPS}")
    tris = []
    for mesh in scene.meshes:
        hom = np.concatenate([mesh.positions, np.ones((len(mesh.positions), 1))], axis=1)
        world_h = hom @ np.asarray(mesh.model, dtype=np.float64).T
        tris.append((world_h[:, :3] / world_h[:, 3:])[mesh.indices].reshape(-1, 3))
    return {"slots": slots, "width": max(s["size"] for s in slots), "height": row0,
            "triangles": f32(np.concatenate(tris) if tris else np.zeros((0, 3)))}


def compile_program() -> int:
    """The shadow pass's GL program (needs the current context)."""
    from OpenGL import GL
    from OpenGL.GL import shaders

    vao = int(GL.glGenVertexArrays(1))
    GL.glBindVertexArray(vao)  # compileProgram validates against a bound VAO
    try:
        prog = shaders.compileProgram(
            shaders.compileShader(SHADOW_VERT, GL.GL_VERTEX_SHADER),
            shaders.compileShader(SHADOW_FRAG, GL.GL_FRAGMENT_SHADER))
    finally:
        GL.glBindVertexArray(0)
        GL.glDeleteVertexArrays(1, [vao])
    return int(prog)


def allocate_maps(width: int, height: int) -> int:
    """A new ``width x height`` RG32F texture for the maps (level 0 only, NEAREST)."""
    from OpenGL import GL

    tex = int(GL.glGenTextures(1))
    GL.glBindTexture(GL.GL_TEXTURE_2D, tex)
    GL.glTexImage2D(GL.GL_TEXTURE_2D, 0, GL.GL_RG32F, width, height, 0, GL.GL_RG, GL.GL_FLOAT, None)
    GL.glTexParameteri(GL.GL_TEXTURE_2D, GL.GL_TEXTURE_BASE_LEVEL, 0)
    GL.glTexParameteri(GL.GL_TEXTURE_2D, GL.GL_TEXTURE_MAX_LEVEL, 0)
    for pname in (GL.GL_TEXTURE_MIN_FILTER, GL.GL_TEXTURE_MAG_FILTER):
        GL.glTexParameteri(GL.GL_TEXTURE_2D, pname, GL.GL_NEAREST)
    GL.glBindTexture(GL.GL_TEXTURE_2D, 0)
    return tex


def draw_maps(prog: int, plan: dict[str, Any], tex: int) -> None:
    """Render every slot's depth image from its light into ``tex`` (:func:`allocate_maps`):
    (depth, slope), cleared to (1, 0) as glClearDepth's 1.0.

    Single-sample, GL_MULTISAMPLE off, no culling (either winding, as the oracle's
    ``depth_map``), LESS (ties to the first drawn: the scene's order). Each slot is
    drawn with its viewport and scissor on its band of rows, so ``x_w = (x_ndc + 1)
    N / 2`` and ``y_w = (y_ndc + 1) N / 2 + row0`` and nothing spills into a neighbour.
    GL clips to the light's whole frustum; the oracle clips to near and far and drops
    texels outside the map: the same texels. Every GL name made here is deleted here,
    whichever GL call raises (``tex`` is the caller's to delete).
    """
    from OpenGL import GL

    w, h = plan["width"], plan["height"]
    rb = fbo = vao = vbo = 0  # 0 = not yet created
    try:
        rb = int(GL.glGenRenderbuffers(1))
        GL.glBindRenderbuffer(GL.GL_RENDERBUFFER, rb)
        GL.glRenderbufferStorage(GL.GL_RENDERBUFFER, GL.GL_DEPTH_COMPONENT32F, w, h)
        GL.glBindRenderbuffer(GL.GL_RENDERBUFFER, 0)
        fbo = int(GL.glGenFramebuffers(1))
        vao = int(GL.glGenVertexArrays(1))
        vbo = int(GL.glGenBuffers(1))
        GL.glBindFramebuffer(GL.GL_DRAW_FRAMEBUFFER, fbo)
        GL.glFramebufferTexture2D(GL.GL_DRAW_FRAMEBUFFER, GL.GL_COLOR_ATTACHMENT0,
                                  GL.GL_TEXTURE_2D, tex, 0)
        GL.glFramebufferRenderbuffer(GL.GL_DRAW_FRAMEBUFFER, GL.GL_DEPTH_ATTACHMENT,
                                     GL.GL_RENDERBUFFER, rb)
        GL.glDrawBuffers(1, [GL.GL_COLOR_ATTACHMENT0])
        status = GL.glCheckFramebufferStatus(GL.GL_DRAW_FRAMEBUFFER)
        if status != GL.GL_FRAMEBUFFER_COMPLETE:
            raise RuntimeError(f"pyrender: shadow framebuffer incomplete (status {status})")
        GL.glDisable(GL.GL_MULTISAMPLE)
        GL.glDisable(GL.GL_CULL_FACE)
        GL.glDisable(GL.GL_BLEND)
        GL.glDisable(GL.GL_SCISSOR_TEST)
        GL.glEnable(GL.GL_DEPTH_TEST)
        GL.glDepthFunc(GL.GL_LESS)
        GL.glDepthMask(GL.GL_TRUE)
        GL.glViewport(0, 0, w, h)
        GL.glClearColor(1.0, 0.0, 0.0, 0.0)
        GL.glClearDepth(1.0)
        GL.glClear(GL.GL_COLOR_BUFFER_BIT | GL.GL_DEPTH_BUFFER_BIT)
        tris = plan["triangles"]
        if len(tris):
            GL.glBindVertexArray(vao)
            GL.glBindBuffer(GL.GL_ARRAY_BUFFER, vbo)
            GL.glBufferData(GL.GL_ARRAY_BUFFER, tris.nbytes, tris, GL.GL_STATIC_DRAW)
            GL.glEnableVertexAttribArray(0)
            GL.glVertexAttribPointer(0, 3, GL.GL_FLOAT, GL.GL_FALSE, 0, None)
            GL.glUseProgram(prog)
            loc = GL.glGetUniformLocation(prog, "light_vp")
            GL.glEnable(GL.GL_SCISSOR_TEST)
            for slot in plan["slots"]:
                n, row0 = slot["size"], slot["row0"]
                GL.glViewport(0, row0, n, n)
                GL.glScissor(0, row0, n, n)
                GL.glUniformMatrix4fv(loc, 1, GL.GL_TRUE, f32(slot["vp"]))
                GL.glDrawArrays(GL.GL_TRIANGLES, 0, len(tris))
    finally:
        GL.glDisable(GL.GL_SCISSOR_TEST)
        GL.glUseProgram(0)
        GL.glBindVertexArray(0)
        GL.glBindBuffer(GL.GL_ARRAY_BUFFER, 0)
        GL.glBindFramebuffer(GL.GL_DRAW_FRAMEBUFFER, 0)
        GL.glBindRenderbuffer(GL.GL_RENDERBUFFER, 0)
        if vbo:
            GL.glDeleteBuffers(1, [vbo])
        if vao:
            GL.glDeleteVertexArrays(1, [vao])
        if fbo:
            GL.glDeleteFramebuffers(1, [fbo])
        if rb:
            GL.glDeleteRenderbuffers(1, [rb])


def read_maps(tex: int) -> np.ndarray:
    """The shadow texture ``tex`` as (H, W, 2) float32, row 0 at the bottom (for tests)."""
    from OpenGL import GL

    GL.glBindTexture(GL.GL_TEXTURE_2D, tex)
    GL.glPixelStorei(GL.GL_PACK_ALIGNMENT, 1)
    w = int(np.asarray(GL.glGetTexLevelParameteriv(GL.GL_TEXTURE_2D, 0, GL.GL_TEXTURE_WIDTH)).ravel()[0])
    h = int(np.asarray(GL.glGetTexLevelParameteriv(GL.GL_TEXTURE_2D, 0, GL.GL_TEXTURE_HEIGHT)).ravel()[0])
    out = np.zeros((h, w, 2), dtype=np.float32)  # PyOpenGL 3.1.0 has no GL_RG read helper
    GL.glGetTexImage(GL.GL_TEXTURE_2D, 0, GL.GL_RG, GL.GL_FLOAT, out)
    GL.glBindTexture(GL.GL_TEXTURE_2D, 0)
    return out
