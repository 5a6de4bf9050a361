"""The pyrender adapter: oracle scenes rendered by OpenGL (Mesa llvmpipe through EGL).

pyrender is used for what it does well (an EGL context, vertex buffers, the draw loop,
camera, light and model uniforms) and patched, in a subclass of its ``Renderer``, where
its defaults would make the comparison with the oracle meaningless (facts measured on
this machine; ``shared/notes/renderers.md`` has the first set):

- Framebuffer. pyrender always draws into a 4-sample RGBA8 framebuffer and reads 8-bit
  color. The subclass draws into its own: RGBA32F color (alpha 1 where drawn, 0 for
  background, so resolved alpha is the coverage mask), an R32F attachment holding the
  eye depth, and DEPTH_COMPONENT32F; single-sample for ``point`` (and
  ``GL_MULTISAMPLE`` disabled), 4 samples for ``msaa4``; read with
  ``glReadPixels(GL_FLOAT)``. Colors are linear and unclamped.
- Orientation. llvmpipe applies its fill rule (D3D's top-left) and its 4x sample
  pattern (the D3D/Vulkan standard table) in framebuffer memory order, and GL puts the
  image's bottom row first. Rendered as pyrender does, edge samples therefore follow a
  bottom-left rule and a y-mirrored pattern in image terms (112 of 3,136 px off on a
  mesh whose edges run through pixel centers; 114 px on an msaa4 cube). The subclass
  renders upside down (``Y_FLIP @ P``), so memory row 0 is the image's top row as in
  D3D and Vulkan, and both match the oracle exactly; no row flip on readback.
- Shaders. pyrender's are a glTF PBR model with gamma 1/2.2. Its program cache is
  replaced by one reading ``shaders/pyrender/mesh.{vert,frag}``: the seed's Blinn-Phong
  at Phong, Gouraud and flat frequencies, unlit and vertex colors, linear output.
- Uniforms. pyrender's material model has no ``ka``, exponent or shading mode, so
  those travel in ``oracle_*`` uniforms the subclass sets before each draw, after
  checking that every expected uniform exists (pyrender's ``set_uniform`` ignores
  unknown names silently). Lights use pyrender's own uniforms (position, color *
  intensity, with color = I and intensity 1), the ambient intensity
  ``scene.ambient_light``, the camera ``V``, ``P`` and ``cam_pos``, the model matrix the
  node pose ``M``.
- Textures. ``Material.texture`` is the adapter's own GL texture (pyrender's Texture
  would quantize to 8 bits and call glGenerateMipmap): GL_RGB32F, rows uploaded bottom
  first (the oracle's image row 0 is the top, uv (0, 0) the bottom-left; the y-flipped
  projection mirrors the window only, not texture coordinates), the oracle's own
  pyramid (``oracle.texture.mip_pyramid``) level by level for mipmapping filters,
  the GL min / mag filter of the same name, the wrap mode on s and t, border color 0
  (the oracle's), ``TEXTURE_LOD_BIAS``; ``anisotropic`` is LINEAR_MIPMAP_LINEAR plus
  ``TEXTURE_MAX_ANISOTROPY`` (EXT/ARB_texture_filter_anisotropic, capability
  ``texture.anisotropic`` only when the GL has it). ``Mesh.uvs`` are TEXCOORD_0; the
  texture multiplies ``color`` (unlit) or ``k_d`` (Blinn-Phong; flat shading lights the
  centroid once and completes the diffuse term per fragment), as
  ``oracle.pipeline._shade_mesh`` does. Measured: NEAREST identical, LINEAR to 1.1e-6
  (llvmpipe filters float textures with float weights, not 8-bit ones); uploaded levels
  bit-identical to the oracle's. Mesa's glGenerateMipmap would agree for power-of-two
  sizes (8.4e-8) but not for odd ones (a bilinear sample per child texel center: up to
  0.45 off the oracle's area-weighted box). llvmpipe's lambda is per 2x2 quad from
  coarse differences with a piecewise-linear log2 (within GL's interval, not the
  oracle's exact per-pixel value: ``conformance.judging.texture_band`` checks it), and it
  switches to magnification at lambda <= 0 even where GL's c = 1/2 rule applies
  (LINEAR mag with NEAREST_MIPMAP_* min). ``bicubic`` and ``ewa`` are not GL filters:
  ``render`` refuses them (and the capabilities lack them, so such scenes are n/a).
- Depth. ``Frame.depth`` is the perspective-correct eye depth at the pixel center,
  written by the shader; the depth buffer decides visibility and background. With
  MSAA a resolve pass picks, per pixel, the nearest sample and its primitive's eye
  depth, the oracle's definition (a blit's depth resolve is implementation-defined;
  llvmpipe's keeps one sample, background on partly covered pixels).

- Lights and maps. Every oracle light is a pyrender point light (color = I) plus
  ``oracle_light_{kind,axis,cos}[i]``: spot (hard cone) and directional lights follow
  ``oracle.lighting.incident``. ``Material.ao``, ``normal_map``, ``bump`` and 2-D
  environment maps are level-0 RGB32F textures filtered bilinearly (or the map's
  filter) on units 9-11 (``AUX_UNITS``); normal and bump maps get per-face T, B
  (``oracle.surface.triangle_tangents``, world space) on unshared vertices in the
  tangent and color_0 slots. Cube environment maps are stacked in one 2-D texture and
  filtered with texelFetch, clamped inside each face (``envmap.cube``). Table 8.19's
  face choice runs in float32, near-ties within ``CUBE_TIE`` going to z, then y, then x;
  on envmap_cube_reflection the oracle's r has 68 exact ties (float64 gap <= 6.3e-16,
  next 7.6e-4: a rounding coin toss, and GL leaves ties to the implementation), pyrender
  takes the other face on 15 of them (up to 0.60 off) and agrees to 4.1e-5 (p99.9)
  everywhere else; the scene's pyrender SSIM bound is the worst case of all 68 flipped.
  Ray-traced shadows and solid textures are refused.
- Shadow maps (``shadow_map``, seed "Shadow mapping"; ``oracle.shadow``'s conventions,
  rewritten rather than shipped: the map is GL's own). Step 1, the adapter's shadow pass:
  every mesh's world-space triangles through the light's GL matrix
  (``light_view_projection``: gluLookAt with up +y, or +z when the light looks along y;
  gluPerspective(2 cutoff, 1, near, far) for a spot light, glOrtho(+-extent, near, far)
  from ``center - distance * direction`` for a directional one; the oracle's
  ``light_matrix`` up to its mirrored z, tested), single-sample, no culling, LESS, into an
  RG32F texture: the window depth (z_ndc + 1) / 2 and the triangle's depth slope
  ``m = |(dFdx z, dFdy z)|`` (GL 4.6 14.6.5), cleared to (1, 0). All shadowed lights share
  the texture in bands of rows (``_shadow_plan``). Step 2, in the shared Blinn-Phong
  (so at the fragment, vertex or centroid with the shading frequency):
  ``shadow_visibility`` projects the point, treats points behind the light or outside the
  map or [0, 1] as lit, and averages the k x k PCF taps from ``floor(x_w - (k - 1) / 2)``
  (clamped), each lit iff ``d <= map + constant + slope_factor * m_tap``; it multiplies the
  diffuse and specular terms. Measured: on the five library shadow scenes 0 px differ from
  the oracle's shadows (acne's 6,860 shadowed px included), max abs 1.1e-5; the maps
  themselves: 0 texels of coverage differ (64^2 and 1024^2), 1 texel where the depth tests
  picked another triangle at an edge, slopes to float32 (median 9e-5 relative).
- Supersampling (``ssaa``): ``ssaaK`` renders K times larger with one sample per pixel:
  large pixel centres are the oracle's ordered grid ``(i + 1/2) / K``
  (``oracle.raster.sample_offsets``), rows from the top as its sample order. mesh.vert
  rounds window positions to the oracle's snap grid (1 / 2^bits of an output pixel, round
  half up, in its y-up coordinates), which llvmpipe's finer 1/256 of a large pixel keeps;
  then color and coverage are box-averaged and the depth is the nearest sample's (first of
  equals), as ``oracle.pipeline.render`` resolves. Measured: coverage exact (0 px; without
  the rounding 1-13 px on a cube differ by one sample), jaggies_ssaa4 0 off; attributes
  are then interpolated on the snapped triangle (the oracle's on the exact one): color up
  to 1.6e-4, depth 2.8e-4 relative on a cube. K must give grid centres exact in
  ``subpixel_bits`` (as the oracle requires: ssaa3 is refused).

- Limits. Before the scene is built, ``_check_sizes`` compares every target and texture
  with the context's GL_MAX_RENDERBUFFER_SIZE, GL_MAX_VIEWPORT_DIMS and
  GL_MAX_TEXTURE_SIZE (16384 each on llvmpipe here): the forward framebuffer (``W K x
  H K`` under ssaaK), the shadow texture and each map's viewport, the uploaded maps. A
  scene beyond them is a ValueError naming the field and the limit, not a GL error
  (or a viewport GL silently clamps). GL objects of the shadow pass are deleted even
  when a GL call in it raises.

What remains different, measured: llvmpipe snaps vertices to 8 subpixel bits for
coverage but interpolates depth and attributes from the unsnapped float positions, so
steep (near edge-on) triangles differ from the oracle by up to ~6e-4 relative in depth
and ~8e-4 in color (against the oracle at 16 subpixel bits: 3e-6 and 7e-6); near-ties
of the depth test at silhouettes can pick the other face. With vertices off screen
llvmpipe's clipping moves edges by a fraction of a subpixel (a few samples per scene).

pyrender 0.1.45 bugs worked around without touching site-packages: ``Mesh.bounds``
uses ``np.infty`` (gone in NumPy 2), so every mesh gets its bounds precomputed; two
``OffscreenRenderer`` objects alive at once break each other (``delete()`` terminates
the shared EGL display), so the process holds exactly one, shared by all adapter
instances; integer color factors would be read as 0-255, so only floats are passed;
pyrender keeps meshes in a set and sorts them far to near, so the subclass draws them
in the scene's order (ties under the LESS depth test go to the first drawn, as in the
oracle); it keeps lights in sets too, so their order, and the float rounding of their
sum, changed between two builds of one scene: a Scene subclass orders them; it keeps
only the 4 lights nearest to each mesh, so the subclass sizes the light array to
``MAX_POINT_LIGHTS``; it stores indices as float32, exact only below 2**24 vertices.
``SpecularGlossinessMaterial`` (whose ``glossinessFactor`` getter recurses) is not
used.

Importing this module is cheap and never fails: pyrender is imported inside methods.
"""

from __future__ import annotations

import atexit
import os
import threading
import time
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from conformance.renderers.base import Renderer, RendererUnavailable
from oracle.raster import parse_samples
from oracle.scene import DirectionalLight, Frame, Mesh, Scene, SpotLight
from oracle.shading import face_normals, vertex_normals
from oracle.surface import triangle_tangents

SHADER_DIR = Path(__file__).resolve().parent / "shaders"

INSTALL_HINT = (
    "install the Debian packages libegl1 libegl-mesa0 libgl1-mesa-dri (Mesa's EGL and "
    "software OpenGL) and the pip extra gfx-oracle[pyrender] (pyrender==0.1.45, trimesh, "
    "pyglet); pyrender runs headless with PYOPENGL_PLATFORM=egl"
)

#: Shading modes understood by ``oracle_mode`` in the shaders.
MODE_UNLIT, MODE_VERTEX_COLOR, MODE_PHONG, MODE_GOURAUD, MODE_FLAT = range(5)
_MODES = {"phong": MODE_PHONG, "gouraud": MODE_GOURAUD, "flat": MODE_FLAT}

#: Point lights per draw. pyrender's default is 4 and it silently keeps the 4 nearest
#: to each mesh; the subclass raises the array size and ``render`` refuses more.
MAX_POINT_LIGHTS = 64

#: MSAA sample counts the adapter renders (llvmpipe's only multisample count is 4).
MSAA_COUNTS = (4,)

#: pyrender uploads indices as float32: exact integers only below 2**24.
MAX_VERTICES = 2**24

#: Mirrors clip-space y: the adapter renders upside down so that framebuffer memory
#: row 0 is the image's top row (see ``OracleGLRenderer._get_camera_matrices``).
Y_FLIP = np.diag([1.0, -1.0, 1.0, 1.0])

#: Uniforms each program must have; a missing one would be ignored by pyrender.
_REQUIRED_UNIFORMS = (
    "M", "V", "P", "cam_pos", "ambient_light", "n_point_lights",
    "point_lights[0].color", "point_lights[0].intensity", "point_lights[0].position",
    "oracle_mode", "oracle_color", "oracle_ka", "oracle_kd", "oracle_ks",
    "oracle_shininess", "oracle_specular_gate", "oracle_textured",
    "oracle_light_kind[0]", "oracle_light_axis[0]", "oracle_light_cos[0]",
    "oracle_ao", "oracle_detail",
    "oracle_env_kind", "oracle_env_linear", "oracle_reflectivity",
    "oracle_shadow_index[0]", "oracle_shadow_vp[0]", "oracle_shadow_row0[0]",
    "oracle_shadow_size[0]", "oracle_shadow_pcf[0]", "oracle_shadow_bias[0]", "oracle_shadow_maps",
    "oracle_snap", "oracle_viewport",
)

#: Light kinds understood by ``oracle_light_kind`` in the shaders.
LIGHT_POINT, LIGHT_SPOT, LIGHT_DIRECTIONAL = range(3)

#: Units of the maps not filtered as Material.texture, by sampler uniform (each its own).
AUX_UNITS = {"oracle_ao_texture": 9, "oracle_detail_texture": 10, "oracle_env_2d": 11,
             "oracle_env_cube": 12}

#: Shadow-mapped lights per scene (``SHADOW_SLOTS`` in the shaders) and the texture unit
#: of the map texture they share (each light's map a band of rows; see ``_shadow_plan``).
MAX_SHADOW_MAPS = 8
SHADOW_UNIT = 13

#: Material.environment kinds understood by ``oracle_env_kind``.
_ENV_KINDS = {"cube": 1, "latlong": 2, "sphere": 3}

#: The texture image unit Material.texture is bound to (pyrender's own material
#: textures, which the adapter never uses, are allocated from unit 0 up).
TEXTURE_UNIT = 8

#: EXT/ARB_texture_filter_anisotropic (core in GL 4.6): same enum values in both.
GL_TEXTURE_MAX_ANISOTROPY = 0x84FE
GL_MAX_TEXTURE_MAX_ANISOTROPY = 0x84FF
ANISOTROPY_EXTENSIONS = ("GL_EXT_texture_filter_anisotropic", "GL_ARB_texture_filter_anisotropic")

#: Texture filters and wraps GL has, by oracle name (oracle.scene.Texture). ``anisotropic``
#: is LINEAR_MIPMAP_LINEAR plus TEXTURE_MAX_ANISOTROPY; ``ewa`` (min) and ``bicubic``
#: (mag) are not GL filters: scenes using them require texture.ewa / texture.bicubic,
#: which this adapter does not claim, so they are n/a, and render() refuses them.
_GL_MIN_FILTERS = {
    "nearest": "GL_NEAREST", "linear": "GL_LINEAR",
    "nearest_mipmap_nearest": "GL_NEAREST_MIPMAP_NEAREST",
    "linear_mipmap_nearest": "GL_LINEAR_MIPMAP_NEAREST",
    "nearest_mipmap_linear": "GL_NEAREST_MIPMAP_LINEAR",
    "linear_mipmap_linear": "GL_LINEAR_MIPMAP_LINEAR",
    "anisotropic": "GL_LINEAR_MIPMAP_LINEAR",
}
_GL_MAG_FILTERS = {"nearest": "GL_NEAREST", "linear": "GL_LINEAR"}
_GL_WRAPS = {"repeat": "GL_REPEAT", "clamp_to_edge": "GL_CLAMP_TO_EDGE",
             "mirrored_repeat": "GL_MIRRORED_REPEAT", "clamp_to_border": "GL_CLAMP_TO_BORDER"}

#: Full-screen triangle for the MSAA depth resolve (no vertex buffers needed).
_RESOLVE_VERT = """#version 330 core
void main()
{
    gl_Position = vec4(gl_VertexID == 1 ? 3.0 : -1.0, gl_VertexID == 2 ? 3.0 : -1.0, 0.0, 1.0);
}
"""

#: Per pixel: the nearest sample's window depth (first of equals, as numpy.argmin) and
#: the eye depth its primitive had at the pixel center (the oracle's MSAA depth).
_RESOLVE_FRAG = """#version 330 core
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

#: Shadow pass (seed "Shadow mapping", step 1): world-space triangles through the light's
#: GL view-projection, the depth test LESS; the fragment writes its window depth and the
#: triangle's depth slope m = |(dz/dx_w, dz/dy_w)| (GL 4.6 section 14.6.5; z is linear in
#: window space over a triangle, so the quad differences are its exact gradient up to float
#: rounding, helper invocations included).
_SHADOW_VERT = """#version 330 core
layout(location = 0) in vec3 world;
uniform mat4 light_vp;
void main()
{
    gl_Position = light_vp * vec4(world, 1.0);
}
"""

_SHADOW_FRAG = """#version 330 core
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


def _shadow_plan(scene: Scene) -> dict[str, Any] | None:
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
            "triangles": _f32(np.concatenate(tris) if tris else np.zeros((0, 3)))}


# --------------------------------------------------------------------------------------
# The one OffscreenRenderer of this process
# --------------------------------------------------------------------------------------

_LOCK = threading.RLock()
_SHARED: dict[str, Any] = {}  # "osr": OffscreenRenderer, "pid": owning process
_INHERITED: list[Any] = []  # renderers from a parent process: kept, never deleted
_CLASSES: dict[str, type] = {}  # "renderer", "scene": built once pyrender is imported


def _import_pyrender():
    """Import pyrender on EGL (a headless context through Mesa; see the notes)."""
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    import pyrender

    return pyrender


def _gl():
    from OpenGL import GL

    return GL


def _scene_class() -> type:
    """pyrender's ``Scene`` iterating its lights in the oracle scene's order.

    pyrender keeps light nodes in sets, so their order (and the float sum of their
    contributions) would change from one build of the same scene to the next.
    """
    if "scene" not in _CLASSES:
        pyrender = _import_pyrender()

        class OrderedScene(pyrender.Scene):
            @property
            def light_nodes(self):
                return sorted(super().light_nodes, key=lambda n: getattr(n, "oracle_order", 0))

        _CLASSES["scene"] = OrderedScene
    return _CLASSES["scene"]


def _renderer_class() -> type:
    """pyrender's ``Renderer`` with the adapter's framebuffer, shaders and draw order.

    Built on first use so that importing this module does not import pyrender.
    """
    if "renderer" in _CLASSES:
        return _CLASSES["renderer"]
    pyrender = _import_pyrender()
    from pyrender.constants import MAX_N_LIGHTS, RenderFlags
    from pyrender.shader_program import ShaderProgramCache

    GL = _gl()

    class OracleGLRenderer(pyrender.Renderer):
        """Renders into RGBA32F / DEPTH32F targets with the oracle's shaders."""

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
            self._oracle_gl_textures: dict[int, int] = {}  # id(oracle Texture) -> GL name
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
            Vulkan, whose conventions the oracle follows (measured: see the module
            docstring). The readback then needs no row flip.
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

        # -- textures -----------------------------------------------------------------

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

        # -- shadow maps --------------------------------------------------------------

        def _shadow_program(self) -> int:
            if self._oracle_shadow_program is None:
                from OpenGL.GL import shaders

                vao = int(GL.glGenVertexArrays(1))
                GL.glBindVertexArray(vao)  # compileProgram validates against a bound VAO
                try:
                    prog = shaders.compileProgram(
                        shaders.compileShader(_SHADOW_VERT, GL.GL_VERTEX_SHADER),
                        shaders.compileShader(_SHADOW_FRAG, GL.GL_FRAGMENT_SHADER))
                finally:
                    GL.glBindVertexArray(0)
                    GL.glDeleteVertexArrays(1, [vao])
                self._oracle_shadow_program = int(prog)
            return self._oracle_shadow_program

        def _oracle_shadow_pass(self, plan: dict[str, Any]) -> None:
            """Render every slot's depth image from its light (seed "Shadow mapping", step 1)
            into one RG32F texture (depth, slope), cleared to (1, 0) as glClearDepth's 1.0.

            Single-sample, GL_MULTISAMPLE off, no culling (either winding, as the oracle's
            ``depth_map``), LESS (ties to the first drawn: the scene's order). Each slot is
            drawn with its viewport and scissor on its band of rows, so ``x_w = (x_ndc + 1)
            N / 2`` and ``y_w = (y_ndc + 1) N / 2 + row0`` and nothing spills into a neighbour.
            GL clips to the light's whole frustum; the oracle clips to near and far and drops
            texels outside the map: the same texels.
            """
            prog = self._shadow_program()
            w, h = plan["width"], plan["height"]
            tex = int(GL.glGenTextures(1))
            self._oracle_shadow_tex = tex
            GL.glBindTexture(GL.GL_TEXTURE_2D, tex)
            GL.glTexImage2D(GL.GL_TEXTURE_2D, 0, GL.GL_RG32F, w, h, 0, GL.GL_RG, GL.GL_FLOAT, None)
            GL.glTexParameteri(GL.GL_TEXTURE_2D, GL.GL_TEXTURE_BASE_LEVEL, 0)
            GL.glTexParameteri(GL.GL_TEXTURE_2D, GL.GL_TEXTURE_MAX_LEVEL, 0)
            for pname in (GL.GL_TEXTURE_MIN_FILTER, GL.GL_TEXTURE_MAG_FILTER):
                GL.glTexParameteri(GL.GL_TEXTURE_2D, pname, GL.GL_NEAREST)
            GL.glBindTexture(GL.GL_TEXTURE_2D, 0)
            # 0 = not yet created; every name made inside the try is deleted by its finally,
            # whichever GL call raises (the texture is render()'s to delete)
            rb = fbo = vao = vbo = 0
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
                        GL.glUniformMatrix4fv(loc, 1, GL.GL_TRUE, _f32(slot["vp"]))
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

        def oracle_read_shadow_maps(self) -> np.ndarray:
            """The current shadow texture as (H, W, 2) float32, row 0 at the bottom (tests)."""
            GL.glBindTexture(GL.GL_TEXTURE_2D, self._oracle_shadow_tex)
            GL.glPixelStorei(GL.GL_PACK_ALIGNMENT, 1)
            w = int(np.asarray(GL.glGetTexLevelParameteriv(GL.GL_TEXTURE_2D, 0, GL.GL_TEXTURE_WIDTH)).ravel()[0])
            h = int(np.asarray(GL.glGetTexLevelParameteriv(GL.GL_TEXTURE_2D, 0, GL.GL_TEXTURE_HEIGHT)).ravel()[0])
            out = np.zeros((h, w, 2), dtype=np.float32)  # PyOpenGL 3.1.0 has no GL_RG read helper
            GL.glGetTexImage(GL.GL_TEXTURE_2D, 0, GL.GL_RG, GL.GL_FLOAT, out)
            GL.glBindTexture(GL.GL_TEXTURE_2D, 0)
            return out

        def _oracle_texture(self, tex) -> int:
            """The GL texture of an oracle ``Texture``, uploaded on first use in a render.

            RGB32F (linear floats, no 8-bit quantization) from the oracle's own pyramid
            (``oracle.texture.mip_pyramid``) level by level, not glGenerateMipmap, so the
            level contents are the oracle's; rows bottom first (GL's t = 0 is the first
            row; the oracle's image row 0 is the top, uv (0, 0) its bottom-left). The
            y-flipped projection mirrors only the window, not texture coordinates.
            """
            key = id(tex)
            if key in self._oracle_gl_textures:
                return self._oracle_gl_textures[key]
            from oracle.texture import mip_pyramid

            levels = mip_pyramid(tex.image) if tex.mipmapped else [tex.image]
            name = int(GL.glGenTextures(1))
            self._oracle_gl_textures[key] = name
            GL.glBindTexture(GL.GL_TEXTURE_2D, name)
            GL.glPixelStorei(GL.GL_UNPACK_ALIGNMENT, 1)
            for level, img in enumerate(levels):
                data = np.ascontiguousarray(img[::-1], dtype=np.float32)
                GL.glTexImage2D(GL.GL_TEXTURE_2D, level, GL.GL_RGB32F, data.shape[1],
                                data.shape[0], 0, GL.GL_RGB, GL.GL_FLOAT, data)
            GL.glTexParameteri(GL.GL_TEXTURE_2D, GL.GL_TEXTURE_BASE_LEVEL, 0)
            GL.glTexParameteri(GL.GL_TEXTURE_2D, GL.GL_TEXTURE_MAX_LEVEL, len(levels) - 1)
            GL.glTexParameteri(GL.GL_TEXTURE_2D, GL.GL_TEXTURE_MIN_FILTER,
                               getattr(GL, _GL_MIN_FILTERS[tex.min_filter]))
            GL.glTexParameteri(GL.GL_TEXTURE_2D, GL.GL_TEXTURE_MAG_FILTER,
                               getattr(GL, _GL_MAG_FILTERS[tex.mag_filter]))
            wrap = getattr(GL, _GL_WRAPS[tex.wrap])
            GL.glTexParameteri(GL.GL_TEXTURE_2D, GL.GL_TEXTURE_WRAP_S, wrap)
            GL.glTexParameteri(GL.GL_TEXTURE_2D, GL.GL_TEXTURE_WRAP_T, wrap)
            # the oracle's clamp_to_border color is 0 (oracle.texture: border=0.0)
            GL.glTexParameterfv(GL.GL_TEXTURE_2D, GL.GL_TEXTURE_BORDER_COLOR,
                                np.zeros(4, dtype=np.float32))
            GL.glTexParameterf(GL.GL_TEXTURE_2D, GL.GL_TEXTURE_LOD_BIAS, float(tex.lod_bias))
            if tex.min_filter == "anisotropic":
                limits = _gl_texture_limits()
                GL.glTexParameterf(GL.GL_TEXTURE_2D, GL_TEXTURE_MAX_ANISOTROPY,
                                   float(min(tex.max_anisotropy, limits["max_anisotropy"])))
            GL.glBindTexture(GL.GL_TEXTURE_2D, 0)
            return name

        def _oracle_aux_texture(self, image: np.ndarray, wrap_s: str, wrap_t: str,
                                filt: str, layers: bool = False) -> int:
            """A level-0-only RGB32F texture filtered ``filt`` (nearest / linear) for
            min and mag, as ``oracle.texture.sample_bilinear`` and ``oracle.envmap``
            sample: ``Material.ao``, ``bump``, ``normal_map`` and 2-D environment maps
            rows bottom first (t = 0 is the image's bottom row); a cube map's six faces
            (``layers``) stacked in one 2-D texture, face f's row j (as stored: oracle.envmap's
            face row ``j = floor(t N)`` counts from the first row in memory) at texel row
            ``f N + j``, sampled by texelFetch in mesh.frag."""
            key = ("aux", id(image), wrap_s, wrap_t, filt, layers)
            if key in self._oracle_gl_textures:
                return self._oracle_gl_textures[key]
            target = GL.GL_TEXTURE_2D
            name = int(GL.glGenTextures(1))
            self._oracle_gl_textures[key] = name
            GL.glBindTexture(target, name)
            GL.glPixelStorei(GL.GL_UNPACK_ALIGNMENT, 1)
            if layers:
                data = np.ascontiguousarray(image.reshape(-1, *image.shape[2:]), dtype=np.float32)
            else:
                data = np.ascontiguousarray(image[::-1], dtype=np.float32)
            GL.glTexImage2D(target, 0, GL.GL_RGB32F, data.shape[1], data.shape[0], 0,
                            GL.GL_RGB, GL.GL_FLOAT, data)
            GL.glTexParameteri(target, GL.GL_TEXTURE_BASE_LEVEL, 0)
            GL.glTexParameteri(target, GL.GL_TEXTURE_MAX_LEVEL, 0)
            f = GL.GL_NEAREST if filt == "nearest" else GL.GL_LINEAR
            GL.glTexParameteri(target, GL.GL_TEXTURE_MIN_FILTER, f)
            GL.glTexParameteri(target, GL.GL_TEXTURE_MAG_FILTER, f)
            GL.glTexParameteri(target, GL.GL_TEXTURE_WRAP_S, getattr(GL, _GL_WRAPS[wrap_s]))
            GL.glTexParameteri(target, GL.GL_TEXTURE_WRAP_T, getattr(GL, _GL_WRAPS[wrap_t]))
            GL.glTexParameterfv(target, GL.GL_TEXTURE_BORDER_COLOR, np.zeros(4, dtype=np.float32))
            GL.glBindTexture(target, 0)
            return name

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
                    need = _REQUIRED_UNIFORMS + (("oracle_texture",) if tex is not None else ()) + (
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
                        GL.glUniformMatrix4fv(loc, 1, GL.GL_TRUE, _f32(value))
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
                    shaders.compileShader(_RESOLVE_VERT, GL.GL_VERTEX_SHADER),
                    shaders.compileShader(_RESOLVE_FRAG, GL.GL_FRAGMENT_SHADER))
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

    _CLASSES["renderer"] = OracleGLRenderer
    return OracleGLRenderer


def _shared_offscreen(width: int, height: int):
    """The process's single OffscreenRenderer, created on first use, resized as asked.

    A process forked after the context was made cannot render: llvmpipe's rasterizer
    threads stay in the parent, and a new context in the child hangs in glReadPixels
    (measured). That raises RendererUnavailable instead; the inherited renderer is kept
    (its ``__del__`` would terminate the parent's EGL display) and never used.
    """
    with _LOCK:
        osr = _SHARED.get("osr")
        if _INHERITED or (osr is not None and _SHARED.get("pid") != os.getpid()):
            if osr is not None:
                _INHERITED.append(osr)
                _SHARED.clear()
            raise RendererUnavailable(
                "pyrender: this process was forked after its parent created the OpenGL "
                "context, and Mesa's llvmpipe does not survive fork (rendering would hang); "
                "start workers with multiprocessing's 'spawn' method, or create the "
                "renderer only after forking")
        if osr is None:
            pyrender = _import_pyrender()
            cls = _renderer_class()
            osr = pyrender.OffscreenRenderer(width, height)
            osr._renderer = cls(width, height)
            _SHARED.update(osr=osr, pid=os.getpid())
        osr.viewport_width, osr.viewport_height = width, height
        return osr


def _gl_texture_limits() -> dict[str, Any]:
    """What the current context offers for textures and targets (queried once per context):
    ``anisotropic`` (an anisotropy extension, or GL 4.6), ``max_anisotropy``
    (GL_MAX_TEXTURE_MAX_ANISOTROPY, 1 without it), ``max_lod_bias``, and the sizes
    ``_check_sizes`` compares against: ``max_texture_size`` (GL_MAX_TEXTURE_SIZE),
    ``max_renderbuffer_size`` (GL_MAX_RENDERBUFFER_SIZE), ``max_viewport_dims``
    (GL_MAX_VIEWPORT_DIMS, width and height)."""
    with _LOCK:
        if "limits" in _SHARED:
            return _SHARED["limits"]
        GL = _gl()
        n = int(np.asarray(GL.glGetIntegerv(GL.GL_NUM_EXTENSIONS)).ravel()[0])
        names = set()
        for i in range(n):
            e = GL.glGetStringi(GL.GL_EXTENSIONS, i)
            names.add(e.decode() if isinstance(e, bytes) else str(e))
        version = GL.glGetString(GL.GL_VERSION)
        version = version.decode() if isinstance(version, bytes) else str(version)
        major_minor = tuple(int(x) for x in version.split()[0].split(".")[:2])
        found = [e for e in ANISOTROPY_EXTENSIONS if e in names]
        aniso = bool(found) or major_minor >= (4, 6)
        max_aniso = float(np.asarray(GL.glGetFloatv(GL_MAX_TEXTURE_MAX_ANISOTROPY)).ravel()[0]) if aniso else 1.0
        limits = {
            "anisotropic": aniso,
            "anisotropy_extension": found[0] if found else ("core GL 4.6" if aniso else "none"),
            "max_anisotropy": max_aniso,
            "max_lod_bias": float(np.asarray(GL.glGetFloatv(GL.GL_MAX_TEXTURE_LOD_BIAS)).ravel()[0]),
            "max_texture_size": int(np.asarray(GL.glGetIntegerv(GL.GL_MAX_TEXTURE_SIZE)).ravel()[0]),
            "max_renderbuffer_size": int(np.asarray(GL.glGetIntegerv(GL.GL_MAX_RENDERBUFFER_SIZE)).ravel()[0]),
            "max_viewport_dims": tuple(int(v) for v in np.asarray(
                GL.glGetIntegerv(GL.GL_MAX_VIEWPORT_DIMS)).ravel()[:2]),
        }
        _SHARED["limits"] = limits
        return limits


def _delete_shared() -> None:
    with _LOCK:
        _SHARED.pop("limits", None)
        osr = _SHARED.pop("osr", None)
        pid = _SHARED.pop("pid", None)
        if osr is not None and pid == os.getpid():
            osr.delete()


atexit.register(_delete_shared)


# --------------------------------------------------------------------------------------
# Scene translation
# --------------------------------------------------------------------------------------


def _f32(a) -> np.ndarray:
    return np.ascontiguousarray(np.asarray(a, dtype=np.float64), dtype=np.float32)


def _mesh_uniforms(mesh: Mesh) -> dict[str, Any]:
    m = mesh.material
    mode = {"unlit": MODE_UNLIT, "vertex_color": MODE_VERTEX_COLOR}.get(m.kind)
    if mode is None:
        mode = _MODES[m.shading]
    return {
        "oracle_mode": mode,
        "oracle_color": _f32(m.color),
        "oracle_ka": _f32(m.ka),
        "oracle_kd": _f32(m.kd),
        "oracle_ks": _f32(m.ks),
        "oracle_shininess": float(m.shininess),
        "oracle_specular_gate": int(bool(m.specular_gate)),
        "oracle_textured": int(m.texture is not None),
        "oracle_ao": int(m.ao is not None),
        "oracle_detail": 1 if m.normal_map is not None else (2 if m.bump is not None else 0),
        "oracle_bump_scale": float(m.bump_scale),
        "oracle_bump_texel": (_f32([1.0 / m.bump.image.shape[1], 1.0 / m.bump.image.shape[0]])
                              if m.bump is not None else _f32([0.0, 0.0])),
        "oracle_env_kind": _ENV_KINDS[m.environment.kind] if m.environment is not None else 0,
        "oracle_reflectivity": _f32(m.reflectivity),
        "oracle_env_linear": int(m.environment is not None and m.environment.filter == "linear"),
    }


def _light_uniforms(scene: Scene, plan: dict[str, Any] | None = None) -> dict[str, Any]:
    """Per-light kind, axis and cos(cutoff) (the rest travels as a pyrender point light),
    and each light's shadow slot (-1: unshadowed) with the slots' matrices and parameters."""
    out: dict[str, Any] = {}
    slot_of = {}
    for s, slot in enumerate(plan["slots"] if plan is not None else ()):
        slot_of[slot["light"]] = s
        out[f"oracle_shadow_vp[{s}]"] = slot["vp"]
        out[f"oracle_shadow_row0[{s}]"] = slot["row0"]
        out[f"oracle_shadow_size[{s}]"] = slot["size"]
        out[f"oracle_shadow_pcf[{s}]"] = slot["pcf"]
        out[f"oracle_shadow_bias[{s}]"] = _f32(slot["bias"])
    for i, light in enumerate(scene.lights):
        if isinstance(light, SpotLight):
            kind, axis, cos = LIGHT_SPOT, light.axis, float(np.cos(light.cutoff))
        elif isinstance(light, DirectionalLight):
            kind, axis, cos = LIGHT_DIRECTIONAL, light.direction, 0.0
        else:
            kind, axis, cos = LIGHT_POINT, np.zeros(3), 0.0
        out[f"oracle_light_kind[{i}]"] = kind
        out[f"oracle_light_axis[{i}]"] = _f32(axis)
        out[f"oracle_light_cos[{i}]"] = cos
        out[f"oracle_shadow_index[{i}]"] = slot_of.get(i, -1)
    return out


def _aux_maps(m) -> dict[str, tuple]:
    """Sampler uniform -> ``_oracle_aux_texture`` arguments for the material's maps."""
    aux: dict[str, tuple] = {}
    if m.ao is not None:
        aux["oracle_ao_texture"] = (m.ao.image, m.ao.wrap, m.ao.wrap, "linear", False)
    detail = m.normal_map if m.normal_map is not None else m.bump
    if detail is not None:
        aux["oracle_detail_texture"] = (detail.image, detail.wrap, detail.wrap, "linear", False)
    e = m.environment
    if e is not None:
        if e.kind == "cube":
            aux["oracle_env_cube"] = (e.image, "clamp_to_edge", "clamp_to_edge", e.filter, True)
        elif e.kind == "latlong":
            aux["oracle_env_2d"] = (e.image, "repeat", "clamp_to_edge", e.filter, False)
        else:
            aux["oracle_env_2d"] = (e.image, "clamp_to_edge", "clamp_to_edge", e.filter, False)
    return aux


def _check_texture(mesh: Mesh, limits: dict[str, Any]) -> None:
    """Refuse textures GL cannot sample as the oracle defines them (ValueError)."""
    tex = mesh.material.texture
    if tex is None:
        return
    where = f"mesh {mesh.name!r}, texture {tex.name!r}"
    if tex.min_filter not in _GL_MIN_FILTERS:
        raise ValueError(f"{where}: min_filter {tex.min_filter!r} is not an OpenGL filter "
                         f"(the pyrender adapter supports {', '.join(_GL_MIN_FILTERS)})")
    if tex.mag_filter not in _GL_MAG_FILTERS:
        raise ValueError(f"{where}: mag_filter {tex.mag_filter!r} is not an OpenGL filter "
                         f"(the pyrender adapter supports {', '.join(_GL_MAG_FILTERS)})")
    if tex.min_filter == "anisotropic" and not limits["anisotropic"]:
        raise ValueError(f"{where}: anisotropic filtering needs "
                         f"{' or '.join(ANISOTROPY_EXTENSIONS)}, which this GL lacks")
    if abs(tex.lod_bias) > limits["max_lod_bias"]:
        raise ValueError(f"{where}: lod_bias {tex.lod_bias:g} is beyond this GL's "
                         f"MAX_TEXTURE_LOD_BIAS {limits['max_lod_bias']:g} (GL would clamp it)")


def _check_sizes(scene: Scene, grid: int, samples: int, plan: dict[str, Any] | None,
                 limits: dict[str, Any]) -> None:
    """Refuse (ValueError, naming the scene field and the GL limit) a scene whose targets or
    textures this GL cannot allocate, before anything is allocated.

    GL 4.6 raises INVALID_VALUE for a renderbuffer beyond GL_MAX_RENDERBUFFER_SIZE
    (9.2.4) and a texture beyond GL_MAX_TEXTURE_SIZE (8.5, multisample ones included,
    8.8), and silently clamps a viewport to GL_MAX_VIEWPORT_DIMS (13.6.1), which would
    draw into part of the image only. Checked: the forward framebuffer ``width x height``
    times the ssaa grid ``K`` (ssaaK renders ``W K x H K``; single-sample color, eye depth and
    depth are renderbuffers, ``msaa4``'s eye depth and depth multisample textures), the
    shadow texture and its depth renderbuffer (``max shadow.size`` wide, the sum of the
    shadowed lights' ``shadow.size`` tall, see ``_shadow_plan``) and each map's viewport
    (``shadow.size`` square), and every uploaded image (``Material.texture`` level 0, the
    AO, normal, bump and environment maps; a cube map's six faces stacked as 6 N rows).
    """
    vw, vh = limits["max_viewport_dims"]
    rb, tx = limits["max_renderbuffer_size"], limits["max_texture_size"]
    w, h = scene.width * grid, scene.height * grid
    lim_w, lim_h = min(rb, vw), min(rb, vh)
    names = f"GL_MAX_RENDERBUFFER_SIZE {rb}, GL_MAX_VIEWPORT_DIMS {vw}x{vh}"
    if samples > 1:
        lim_w, lim_h = min(lim_w, tx), min(lim_h, tx)
        names += f", GL_MAX_TEXTURE_SIZE {tx} (multisample depth textures)"
    if w > lim_w or h > lim_h:
        size = (f"width x height {scene.width}x{scene.height} x the {scene.samples} grid {grid} = {w}x{h}"
                if grid > 1 else f"width x height {w}x{h}")
        raise ValueError(f"scene {scene.name!r}: {size} is beyond this GL's framebuffer limit "
                         f"{lim_w}x{lim_h} ({names})")
    if plan is not None:
        for slot in plan["slots"]:
            if slot["size"] > min(vw, vh):
                raise ValueError(f"scene {scene.name!r}: light {slot['light']}: shadow.size {slot['size']} is "
                                 f"beyond this GL's GL_MAX_VIEWPORT_DIMS {vw}x{vh}")
        lim = min(tx, rb)
        if plan["width"] > lim or plan["height"] > lim:
            sizes = " + ".join(str(s["size"]) for s in plan["slots"])
            raise ValueError(f"scene {scene.name!r}: the shadow maps (shadow.size {sizes}, one band of rows "
                             f"each) need a {plan['width']}x{plan['height']} texture, beyond this GL's limit "
                             f"{lim} (GL_MAX_TEXTURE_SIZE {tx}, GL_MAX_RENDERBUFFER_SIZE {rb})")
    for mesh in scene.meshes:
        m = mesh.material
        images = [("texture", m.texture.image if m.texture is not None else None)]
        images += [(k, getattr(m, k).image if getattr(m, k) is not None else None)
                   for k in ("ao", "normal_map", "bump")]
        if m.environment is not None:
            img = m.environment.image
            images.append(("environment", img.reshape(-1, *img.shape[2:]) if m.environment.kind == "cube"
                           else img))
        for field_name, img in images:
            if img is not None and max(img.shape[0], img.shape[1]) > tx:
                raise ValueError(f"mesh {mesh.name!r}: material.{field_name} is {img.shape[1]}x{img.shape[0]} "
                                 f"texels (as uploaded), beyond this GL's GL_MAX_TEXTURE_SIZE {tx}")


def _box_downsample(rgba: np.ndarray, eye: np.ndarray, depth: np.ndarray,
                    k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """ssaaK from a K-times larger point-sampled render (oracle.pipeline.render's resolve).

    Pixel (X, Y) of the large image is centred at ``((X + 0.5) / K, (Y + 0.5) / K)`` output
    pixels: exactly the ordered grid of ``oracle.raster.sample_offsets("ssaaK")``, its
    samples in the oracle's order (rows from the top, then columns). Color and coverage
    (alpha) are the box average of the K x K samples (float64 sum, as numpy.mean); depth is
    the sample with the smallest window depth (the first of equals, as numpy.argmin), with
    the eye depth of that sample (the oracle's Frame.depth). ``depth``: window depth, inf
    where empty. Returns (rgba, eye depth, window depth) at the output size.
    """
    hk, wk = depth.shape
    h, w = hk // k, wk // k

    def blocks(a: np.ndarray) -> np.ndarray:  # (h, w, k * k, ...) in sample order
        b = a.reshape(h, k, w, k, *a.shape[2:]).swapaxes(1, 2)
        return b.reshape(h, w, k * k, *a.shape[2:])

    out_rgba = blocks(rgba.astype(np.float64)).mean(axis=2).astype(np.float32)
    d = blocks(depth)
    nearest = np.argmin(d, axis=2)[..., None]
    out_eye = np.take_along_axis(blocks(eye), nearest, axis=2)[..., 0]
    out_depth = np.take_along_axis(d, nearest, axis=2)[..., 0]
    return out_rgba, out_eye, out_depth


def _primitive_arrays(mesh: Mesh) -> dict[str, np.ndarray]:
    """Vertex arrays for one mesh, in model space.

    Flat shading needs one normal and one shading point per face, which a vertex
    shader only sees if the vertices are unshared: each face gets its own three
    vertices carrying the face normal and (in the tangent slot) the face centroid.
    Both are computed from world positions, as the oracle does, and mapped back to
    model space so that the shader's inverse-transpose and model matrix return them.
    """
    m = mesh.material
    if m.kind == "blinn_phong" and m.shading == "flat":
        model = mesh.model
        hom = np.concatenate([mesh.positions, np.ones((len(mesh.positions), 1))], axis=1)
        world_h = hom @ model.T
        world = world_h[:, :3] / world_h[:, 3:]
        fn_world = face_normals(world, mesh.indices)  # (F, 3)
        fn_model = fn_world @ model[:3, :3]  # M3^T n: the normal matrix maps it back
        centroid_world = world[mesh.indices].mean(axis=1)
        centroid_model = np.concatenate(
            [centroid_world, np.ones((len(centroid_world), 1))], axis=1
        ) @ np.linalg.inv(model).T
        out = {
            "positions": mesh.positions[mesh.indices].reshape(-1, 3),
            "normals": np.repeat(fn_model, 3, axis=0),
            "tangents": np.repeat(centroid_model, 3, axis=0),
            "indices": np.arange(3 * len(mesh.indices)).reshape(-1, 3),
        }
        if m.texture is not None:
            out["texcoord_0"] = mesh.uvs[mesh.indices].reshape(-1, 2)
        return out
    if m.bump is not None or m.normal_map is not None:
        # per-face tangent frames (oracle.pipeline._detail_normal) on unshared vertices
        model = mesh.model
        hom = np.concatenate([mesh.positions, np.ones((len(mesh.positions), 1))], axis=1)
        world_h = hom @ model.T
        world = (world_h[:, :3] / world_h[:, 3:])[mesh.indices]
        uv = mesh.uvs[mesh.indices]
        t, b = triangle_tangents(world[:, 0], world[:, 1], world[:, 2],
                                 uv[:, 0], uv[:, 1], uv[:, 2])
        normals = (mesh.normals if mesh.normals is not None
                   else vertex_normals(mesh.positions, mesh.indices))
        ones = np.ones((3 * len(t), 1))
        return {
            "positions": mesh.positions[mesh.indices].reshape(-1, 3),
            "normals": normals[mesh.indices].reshape(-1, 3),
            "texcoord_0": uv.reshape(-1, 2),
            "tangents": np.concatenate([np.repeat(t, 3, axis=0), ones], axis=1),
            "color_0": np.concatenate([np.repeat(b, 3, axis=0), ones], axis=1),
            "indices": np.arange(3 * len(mesh.indices)).reshape(-1, 3),
        }
    out = {"positions": mesh.positions, "indices": mesh.indices}
    if m.needs_uvs:
        out["texcoord_0"] = mesh.uvs
    if m.kind == "blinn_phong" or m.environment is not None:
        out["normals"] = (mesh.normals if mesh.normals is not None
                          else vertex_normals(mesh.positions, mesh.indices))
    if m.kind == "vertex_color":
        out["color_0"] = np.concatenate([mesh.colors, np.ones((len(mesh.colors), 1))], axis=1)
    return out


# --------------------------------------------------------------------------------------
# The adapter
# --------------------------------------------------------------------------------------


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
        "texture.nearest", "texture.bilinear", "texture.mipmap",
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
            _import_pyrender()
        except Exception as e:  # ImportError, or PyOpenGL failing to load a platform
            return False, (f"pyrender does not import{extra} ({type(e).__name__}: {e}); "
                           f"{INSTALL_HINT}")
        try:
            with _LOCK:
                osr = _shared_offscreen(8, 8)
                osr._platform.make_current()
                version = _gl().glGetString(_gl().GL_VERSION)
                limits = _gl_texture_limits() if version else {}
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
        pyrender = _import_pyrender()
        import OpenGL

        GL = _gl()
        with _LOCK:
            osr = _shared_offscreen(8, 8)
            osr._platform.make_current()

            def s(name: int) -> str:
                v = GL.glGetString(name)
                return v.decode() if isinstance(v, bytes) else str(v)

            def i(name: int) -> str:
                return str(int(np.asarray(GL.glGetIntegerv(name)).ravel()[0]))

            max_samples, subpixel_bits = i(GL.GL_MAX_SAMPLES), i(GL.GL_SUBPIXEL_BITS)
            limits = _gl_texture_limits()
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
        GL = _gl()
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
        """Render ``scene``; see the module docstring for what is patched and why."""
        kind, n_samples = parse_samples(scene.samples)
        grid = 1  # ssaaK: K x K pixels of a K-times larger point-sampled image per pixel
        if kind == "point" or (kind == "msaa" and n_samples == 1):
            samples = 1
        elif kind == "msaa" and n_samples in MSAA_COUNTS:
            samples = n_samples
        elif kind == "ssaa":
            samples, grid = 1, int(round(np.sqrt(n_samples)))
            if (1 << scene.subpixel_bits) % (2 * grid):
                # the oracle's rule (oracle.raster.offsets_to_fixed): the grid's centres
                # (i + 1/2) / K must be exact in subpixel_bits bits
                raise ValueError(
                    f"scene {scene.name!r}: samples {scene.samples!r}: sample locations need "
                    f"more than {scene.subpixel_bits} subpixel bits")
        else:
            raise ValueError(
                f"scene {scene.name!r}: samples {scene.samples!r} is not supported by the "
                f"pyrender adapter (point, msaa4 or ssaaK)")
        if len(scene.lights) > MAX_POINT_LIGHTS:
            raise ValueError(
                f"scene {scene.name!r}: {len(scene.lights)} lights; the pyrender adapter "
                f"draws at most {MAX_POINT_LIGHTS} point lights")
        plan = _shadow_plan(scene)
        for mesh in scene.meshes:
            if mesh.material.solid is not None:
                raise ValueError(
                    f"mesh {mesh.name!r}: solid textures are not rendered by the pyrender adapter")
        t0 = time.perf_counter()
        pyrender = _import_pyrender()
        from pyrender.constants import RenderFlags

        w, h = scene.width * grid, scene.height * grid
        with _LOCK:
            try:
                osr = _shared_offscreen(w, h)
            except RendererUnavailable:
                raise
            except Exception as e:  # no context: say what to install, as availability()
                raise RendererUnavailable(
                    f"pyrender cannot create an OpenGL context ({type(e).__name__}: {e}); "
                    f"{INSTALL_HINT}") from e
            osr._platform.make_current()
            limits = _gl_texture_limits()
            # before the scene is built or anything allocated: a too large target is a
            # ValueError naming the field, not a GL error (or a clamped viewport) mid-render
            _check_sizes(scene, grid, samples, plan, limits)
            for mesh in scene.meshes:
                _check_texture(mesh, limits)
            t1 = time.perf_counter()
            pscene = self._build(pyrender, scene, plan)
            t2 = time.perf_counter()
            osr._renderer.oracle_samples = samples
            osr._renderer.oracle_snap = grid / float(1 << scene.subpixel_bits) if grid > 1 else 0.0
            rgba, eye, window_depth = osr.render(
                pscene, RenderFlags.SKIP_CULL_FACES | RenderFlags.RGBA)
        t3 = time.perf_counter()
        depth = np.where(window_depth >= 1.0, np.float32(np.inf), window_depth)
        if grid > 1:
            rgba, eye, depth = _box_downsample(rgba, eye, depth, grid)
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

    @staticmethod
    def _build(pyrender, scene: Scene, plan: dict[str, Any] | None = None):
        """A pyrender.Scene mirroring ``scene`` (with the shadow plan for the shadow pass)."""
        bg = [float(c) for c in scene.background] + [0.0]  # alpha 0: the mask is alpha
        ps = _scene_class()(bg_color=bg, ambient_light=[float(c) for c in scene.ambient])
        c = scene.camera
        if c.kind == "perspective":
            camera = pyrender.PerspectiveCamera(
                yfov=float(c.fov_y), znear=float(c.near), zfar=float(c.far),
                aspectRatio=float(scene.aspect))
        else:
            ymag = float(c.ortho_height) / 2.0
            camera = pyrender.OrthographicCamera(
                xmag=ymag * scene.aspect, ymag=ymag, znear=float(c.near), zfar=float(c.far))
        ps.add(camera, pose=np.linalg.inv(c.view()))
        for order, light in enumerate(scene.lights):
            pose = np.eye(4)
            if not isinstance(light, DirectionalLight):  # a directional light's is unused
                pose[:3, 3] = light.position
            # color carries I exactly (float, any magnitude); intensity 1.0
            node = ps.add(pyrender.PointLight(color=_f32(light.intensity), intensity=1.0),
                          pose=pose)
            node.oracle_order = order
        ps.oracle_shadow = plan
        light_uniforms = _light_uniforms(scene, plan)
        for order, mesh in enumerate(scene.meshes):
            if len(mesh.indices) == 0:
                continue
            arrays = _primitive_arrays(mesh)
            if len(arrays["positions"]) > MAX_VERTICES:
                raise ValueError(
                    f"mesh {mesh.name!r}: {len(arrays['positions'])} vertices; pyrender "
                    f"stores indices as float32, exact only up to {MAX_VERTICES}")
            prim = pyrender.Primitive(
                positions=_f32(arrays["positions"]),
                normals=_f32(arrays["normals"]) if "normals" in arrays else None,
                tangents=_f32(arrays["tangents"]) if "tangents" in arrays else None,
                texcoord_0=_f32(arrays["texcoord_0"]) if "texcoord_0" in arrays else None,
                color_0=_f32(arrays["color_0"]) if "color_0" in arrays else None,
                indices=np.asarray(arrays["indices"], dtype=np.uint32),
                material=pyrender.MetallicRoughnessMaterial(doubleSided=True),
                mode=pyrender.constants.GLTF.TRIANGLES,
            )
            prim.oracle_uniforms = {**_mesh_uniforms(mesh), **light_uniforms}
            prim.oracle_aux = _aux_maps(mesh.material)
            prim.oracle_texture = mesh.material.texture
            pm = pyrender.Mesh([prim], name=mesh.name)
            pos = prim.positions
            pm._bounds = np.array([pos.min(axis=0), pos.max(axis=0)])  # np.infty bug
            node = ps.add(pm, pose=np.asarray(mesh.model, dtype=np.float64))
            node.oracle_order = order
        return ps

    def close(self) -> None:
        """Delete the process's OffscreenRenderer (a later render creates a new one)."""
        _delete_shared()
        self._info = None


__all__ = ["PyrenderRenderer", "MAX_POINT_LIGHTS", "SHADER_DIR"]
