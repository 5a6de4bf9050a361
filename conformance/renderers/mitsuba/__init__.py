"""Mitsuba 3 adapter: renders an :class:`oracle.scene.Scene` with a real ray tracer.

How the oracle's rasterization conventions are reproduced (measured on Mitsuba 3.9.1 /
Dr.Jit 1.5.0, see ``tests/conformance/test_mitsuba.py``):

* Pixel-center sampling: sampler ``stratified`` with ``sample_count=1`` and
  ``jitter=False`` and a ``box`` reconstruction filter: one ray through the center of each
  pixel, so coverage equals a rasterizer's point sampling and the image does not depend on
  a seed.
* Sample patterns (``msaaN``, ``ssaaK``): one render per sample position of
  :func:`oracle.raster.sample_offsets` (Vulkan's standard locations, an ordered grid), the
  rays moved off the pixel center by a shifted principal point (perspective:
  ``principal_point_offset = (dx / W, -dy / H)``, Mitsuba's film y runs down) or a camera
  translated by the offset in world units (orthographic). The Mitsuba scenes are built
  once per render; each further position changes only the sensors' traversed parameters
  (and the MSAA integrator's shift), bit-identical to rebuilding the scene there (tested),
  1.4-1.9x faster (jaggies_ssaa4 44 -> 32 ms, sphere_msaa4 36 -> 24 ms, sphere at ssaa16:
  2.3 -> 1.2 s; what remains, ~2 ms a position, is mostly Mitsuba re-tracing the Python
  integrator per ``mi.render``). Resolved as the oracle does:
  the mean color (background where a sample misses), the coverage fraction, the depth of
  the nearest sample. MSAA shades each primitive once per pixel at the pixel center
  (OpenGL 4.6 14.3.1), so under ``msaaN`` the integrator cuts the center ray with the
  plane of the triangle each sample hit and evaluates color, ka and depth there
  (barycentrics extrapolated beyond the triangle where the center is outside it): a
  ``PreliminaryIntersection`` at that point, Mitsuba's own ``compute_surface_interaction``
  (unshadowed integrator only; ``msaa`` is dropped with ``direct``). ``ssaaK`` shades each
  sample. Measured: jaggies msaa4/ssaa4 exact, zbuffer_interpenetrating_msaa4 6e-8 with depth
  1e-7 relative (per-sample depth was 2e-3 off), sphere_msaa4 p99 3e-7. What differs is the
  oracle's vertex snapping to 1/256 px, which a ray tracer does not do: a sample within
  ~1/512 px of an edge can fall the other way (slivers_msaa4: 2 px off by one sample of 4,
  both agreeing with the oracle at 16 subpixel bits). The top-left rule (ties exactly on
  a shared edge) has no ray-tracing counterpart: ``top_left_rule`` is not claimed.
* Camera: ``perspective`` with ``fov_axis='y'`` and ``to_world = look_at(eye, target, up)``
  is the GL/oracle camera (unmirrored, row 0 at the top). Rays start on the near plane and
  end on the far plane, so near/far clipping is planar as in GL. ``orthographic`` views
  the camera-space square [-1, 1] wide and 2/aspect tall, so ``to_world`` is scaled in x
  and y by ``ortho_height * aspect / 2``.
* Depth: linear eye depth of a world position times the view matrix. The unshadowed
  integrator reports the point where it evaluated the color (the hit, or under MSAA the
  pixel center on the hit primitive), ka there and a hit flag as its own AOVs
  (``cpos``, ``calb``, ``hit``). With ``direct`` they come from the ``aov`` integrator's
  ``position`` and ``albedo``, and the hit mask is where its ``depth`` AOV (ray distance,
  0 for a miss; not eye z) is positive; the film's alpha is not usable: in scalar variants
  ``path`` with ``max_depth=1`` exits before it marks non-emitting hits valid.
* ``unlit`` and ``vertex_color``: the mesh is an ``area`` emitter whose radiance is a
  constant or a ``mesh_attribute`` texture, with a black BSDF. An area emitter is
  one-sided, so faces are re-wound to face the camera (a planar triangle is seen from one
  side only) because the oracle draws both sides.
* ``blinn_phong``: a Python BSDF whose ``eval`` returns ``kd max(0, n.l) + ks max(0, n.h)^p``
  (the seed's bracket already multiplied by cos(theta_o); no 1/pi), so that ``point``
  emitters of intensity I give the seed's ``kd (I/r^2) max(0, n.l) + ks (I/r^2) max(0,
  n.h)^p``. No ``cos(theta_i) > 0`` gate (a rasterizer shades silhouette pixels whose
  interpolated normal faces away); the specular gate only with ``material.specular_gate``.
  Ambient ``ka Ia`` has no Mitsuba counterpart: the BSDF reports ``ka`` as its diffuse
  reflectance, read back as an AOV (above), and ``ka Ia`` is added afterwards.
  Phong shading = Mitsuba's interpolated vertex normals; flat shading = no vertex normals
  (Mitsuba's face normal). For orthographic cameras the BSDF takes v towards the eye
  point (``viewer``), as the oracle does, not the ray's constant reverse direction.
  Gouraud shading (seed "Gouraud"): the lighting is the adapter's own per-vertex code,
  not Mitsuba's: :func:`gouraud_colors` evaluates the seed's formula at each vertex
  (float64, the oracle's world normals, every light kind and the specular gate; tested
  against hand-computed closed forms), and Mitsuba only interpolates: the mesh is an area
  emitter whose radiance is that ``mesh_attribute``, interpolated by Mitsuba's barycentrics
  (perspective-correct, as the oracle's); ambient is in the vertex colors (the black BSDF
  reports ka = 0). So for Gouraud scenes a Mitsuba match checks interpolation and coverage,
  not an independent lighting implementation. Not with shadowed lights (visibility at the
  vertices is not traced: raises).
* Detail maps (phong meshes; the oracle filters them bilinearly on level 0, so do the
  bitmaps, whatever the texture's filters): an AO map multiplies the reported ka (``ka Ia
  AO``); a normal map or a height map (bump) replaces the BSDF's shading normal at the hit's
  uv, in the tangent frame of per-face ``dp/du``, ``dp/dv`` (:func:`face_tangents`,
  Lengyel's formula on world positions and uvs) orthonormalized against the interpolated
  normal (Gram-Schmidt, B's sign from dp/dv): ``normalize(TBN (2 rgb - 1))``, or the seed's
  ``normalize(N - c (h(u + 1/w) - h) T - c (h(v + 1/h) - h) B)`` (one texel forward
  differences of the bilinear height, three bitmap lookups). Measured against the
  oracle's scenes: 3.2e-6 (bump), 9.3e-6 (normal map), 2.3e-5 (AO).
* Textures (magnification, and minification without mipmaps: all that ``bitmap`` can do):
  ``Material.texture`` becomes a ``bitmap`` from the in-memory image, premultiplied by
  ``kd`` (``blinn_phong``: the BSDF's ``kd_texture`` replaces kd; ambient stays ``ka Ia``,
  as in the oracle) or by ``color`` (``unlit``: the area emitter's radiance), ``raw`` (no
  sRGB decoding), rows flipped so that uv (0, 0) is the bottom-left; ``Mesh.uvs`` are the
  mesh's texcoords unchanged. Dr.Jit's texture addresses texels as GL does: nearest
  ``floor(u w)``, bilinear ``i0 = floor(u w - 1/2)`` with weight ``frac(u w - 1/2)``
  (float32), and ``repeat`` / ``clamp`` / ``mirror`` are GL's repeat / clamp_to_edge /
  mirrored_repeat. ``filter_type`` comes from ``mag_filter``; bitmap has one filter for
  every lookup, so a texture whose ``min_filter`` differs (e.g. mag nearest, min linear)
  matches only where it is magnified. Mipmapping min filters, bicubic and
  ``clamp_to_border`` raise ``ValueError``. Texels are looked up at the exact ray hit:
  the oracle's vertices are snapped to 1/2^subpixel_bits px, which moves its uvs by up to
  3 texels where a pixel spans 2^11 texels (texture_minification_none), so under heavy
  minification Mitsuba matches an unsnapped lookup, not the snapped golden.
* Light transport: with ``llvm_ad_rgb`` a small Python integrator (``gfx_unshadowed``)
  sums every point, spot and directional light without shadow rays, as a rasterizer does,
  and lights each flat-shaded face once at its centroid, as the oracle does (one color per
  face). ``direct`` (used in ``scalar_rgb``, where Python integrators crash, or on request)
  always traces shadow rays, so a tessellated sphere shadows itself near the geometric
  terminator (this also cuts the ungated specular term there), and it lights flat faces
  at the hit point. It also picks one emitter at random per sample (area emitters
  included), so the adapter renders one ``path`` pass with ``max_depth=1`` for the
  emitting meshes and one ``direct`` pass per light, and sums them.
* Lights: ``point`` (intensity I: I / r^2 arrives), ``spot`` with ``cutoff_angle`` =
  ``beam_width`` = the cutoff (Mitsuba ramps the intensity linearly from beam_width to
  cutoff_angle; equal, it is the oracle's hard cone: 1 for cos > cos(cutoff), else 0)
  and ``directional`` (irradiance E along ``direction``, no falloff).
* Shadows (``Shadow.method = "ray"``, the oracle's exact visibility): the unshadowed
  integrator traces Mitsuba's own shadow ray for those lights only (``ray_test`` of
  ``spawn_ray_to`` the light sample: the origin is offset along the geometric normal by
  ``(1 + max|p|) * RayEpsilon``, 1.6e-4 to 3.1e-4 here, where the oracle starts at t = 1e-6
  along the ray, so a shadow ray that grazes an occluder within that offset may decide
  differently: 1 of 1,329 shadowed px in a test). ``direct`` shadows every light.
  Shadow maps (``method = "map"``) are a rasterizer's approximation that a ray tracer
  does not make: they raise ``ValueError`` (capability ``shadow_map`` not claimed).
* Environment reflection (``Material.environment``: lat-long maps with the linear filter and
  sphere maps; unshadowed integrator only): ``reflectivity`` times an ``envmap`` emitter's radiance in
  the mirror direction ``r = 2 (n.v) n - v`` (n the interpolated vertex normal, v towards
  the eye) is added per pixel, with no ray traced (the oracle's lookup has no
  occlusion), on phong and unlit meshes (the oracle skips flat and vertex_color ones).
  The emitter is Mitsuba's own lat-long parameterization and bilinear filter; the image
  is re-laid out so that it equals the oracle's (:func:`latlong_for_mitsuba`: a half-turn
  ``to_world`` about y and 2H + 1 rows; exact up to float32, except at the two exact
  poles, where atan2(+-0, +-0) picks a different u). GL sphere maps (OpenGL 2.1 2.11.4):
  no emitter either, so the integrator computes the coordinates itself from the seed's
  formula, r taken to eye space by the view rotation, ``m = 2 sqrt(rx^2 + ry^2 + (rz +
  1)^2)``, ``(s, t) = (rx / m + 1/2, ry / m + 1/2)``, and reads a ``bitmap`` texture of the
  map there (clamp to edge, the map's nearest or bilinear filter, GL texel addressing):
  measured 1.0e-5 on envmap_sphere_map. Cube maps are not drawn: Mitsuba has no cube
  texture, and resampling one to lat-long would use the oracle's own lookup (circular)
  and filter twice (measured: SSIM 0.9954 with 100 px > 1e-2 on the seams, where the
  oracle's tie rule decides).
* Kernels: material values and the eye are ``dr.opaque`` so that a new scene reuses the
  compiled llvm kernels (else each new material recompiles, ~0.1 s).
* Variant: ``llvm_ad_rgb`` when libLLVM 19 is found and a child process renders with it
  (``DRJIT_LIBLLVM_PATH`` is set before Dr.Jit is imported; older Debian libLLVM abort the
  process in kernel compilation, hence the child), else ``scalar_rgb``;
  ``GFX_ORACLE_MITSUBA_VARIANT`` forces a variant. Decided once per process; the Python
  plugins are registered once per variant.
"""

from __future__ import annotations

import glob
import importlib.util
import math
import os
import subprocess
import sys
import time
from typing import Any

import numpy as np

from conformance.renderers.base import Renderer, RendererUnavailable
from oracle.raster import parse_samples, sample_offsets
from oracle.scene import DirectionalLight, EnvironmentMap, Frame, Mesh, PointLight, Scene, SpotLight, Texture
from oracle.shading import vertex_normals
from oracle.transform import normal_matrix

VARIANT_ENV = "GFX_ORACLE_MITSUBA_VARIANT"
LLVM_VARIANT = "llvm_ad_rgb"
SCALAR_VARIANT = "scalar_rgb"
INSTALL_HINT = (
    "install Mitsuba 3 with `pip install 'gfx-oracle[mitsuba]'` (mitsuba>=3.5, drjit>=1.0); "
    "for the fast llvm_ad_rgb variant also the Debian package libllvm19"
)
#: Where libLLVM 19 is looked for (any architecture directory under /usr/lib).
LIBLLVM19_PATTERNS = (
    "/usr/lib/llvm-19/lib/libLLVM.so.19*",
    "/usr/lib/llvm-19/lib/libLLVM-19.so*",
    "/usr/lib/*/libLLVM.so.19*",
    "/usr/lib/*/libLLVM-19.so*",
    "/usr/lib/libLLVM.so.19*",
    "/usr/lib/libLLVM-19.so*",
)
#: Environment-map kinds drawn through the unshadowed integrator (not with ``direct``).
ENVMAP_CAPABILITIES = frozenset({"envmap.latlong", "envmap.sphere"})
#: Capabilities that live in the unshadowed (Python) integrator, dropped with ``direct``.
#: msaa is the 4 standard samples; msaa2/8/16 the other Vulkan counts (the sweep's ladder)
MSAA_CAPABILITIES = {"msaa", "msaa2", "msaa8", "msaa16"}
UNSHADOWED_CAPABILITIES = ENVMAP_CAPABILITIES | MSAA_CAPABILITIES
#: Integrators: ``auto`` = ``unshadowed`` in llvm variants, ``direct`` otherwise.
INTEGRATORS = ("auto", "unshadowed", "direct")

_BSDF_PLUGIN = "gfx_blinn_phong"
_INTEGRATOR_PLUGIN = "gfx_unshadowed"
#: Texture.mag_filter -> bitmap ``filter_type``; Texture.wrap -> bitmap ``wrap_mode``.
_FILTER_TYPES = {"nearest": "nearest", "linear": "bilinear"}
_WRAP_MODES = {"repeat": "repeat", "clamp_to_edge": "clamp", "mirrored_repeat": "mirror"}

# Per-process caches: the variant decision and the variants with registered plugins.
_VARIANT: tuple[str, str, str | None] | None = None
_REGISTERED: set[str] = set()

_PROBE = """
import mitsuba as mi, drjit as dr
mi.set_variant({variant!r})
x = dr.minimum(mi.Float([1.0, 2.0, 3.0]), mi.Float(2.5)) + dr.maximum(mi.Float(0.5), 1.0)
dr.eval(x)
s = mi.load_dict({{'type': 'scene', 'integrator': {{'type': 'direct'}},
    's': {{'type': 'sphere'}}, 'l': {{'type': 'point', 'position': [0, 0, 3]}}, 'sensor': {{'type': 'perspective',
    'film': {{'type': 'hdrfilm', 'width': 4, 'height': 4}}}}}})
img = mi.render(s, spp=1)
dr.eval(img)
print('ok')
"""


def find_libllvm19() -> str | None:
    """Path of a libLLVM 19 shared library under /usr/lib, or None."""
    for pattern in LIBLLVM19_PATTERNS:
        for path in sorted(glob.glob(pattern)):
            if os.path.isfile(path):
                return os.path.realpath(path)
    return None


def _probe_variant(variant: str, env: dict[str, str]) -> tuple[bool, str]:
    """Try a variant in a child process (a bad libLLVM aborts the process, not raises)."""
    try:
        r = subprocess.run([sys.executable, "-c", _PROBE.format(variant=variant)],
                           env=env, capture_output=True, text=True, timeout=120)
    except (OSError, subprocess.TimeoutExpired) as e:
        return False, f"probe of {variant} failed: {e}"
    if r.returncode != 0:
        tail = (r.stderr or r.stdout).strip().splitlines()[-1:] or [f"exit {r.returncode}"]
        return False, f"probe of {variant} exited with {r.returncode}: {tail[0]}"
    return True, ""


def choose_variant() -> tuple[str, str, str | None]:
    """``(variant, reason, libllvm_path)``, decided once per process.

    ``GFX_ORACLE_MITSUBA_VARIANT`` forces a variant. Otherwise ``llvm_ad_rgb`` when libLLVM
    19 is found and a child process renders with it, else ``scalar_rgb``. Sets
    ``DRJIT_LIBLLVM_PATH`` for the llvm variant (unless already set).
    """
    global _VARIANT
    if _VARIANT is not None:
        return _VARIANT
    forced = os.environ.get(VARIANT_ENV, "").strip()
    preset = os.environ.get("DRJIT_LIBLLVM_PATH")
    lib = preset if preset and os.path.isfile(preset) else find_libllvm19()
    if forced:
        if forced.startswith("llvm") and lib and not preset:
            os.environ["DRJIT_LIBLLVM_PATH"] = lib
        _VARIANT = (forced, f"forced by {VARIANT_ENV}={forced}", lib)
        return _VARIANT
    if importlib.util.find_spec("mitsuba") is None:
        _VARIANT = (SCALAR_VARIANT, "mitsuba is not installed", None)
        return _VARIANT
    if lib is None:
        _VARIANT = (SCALAR_VARIANT, "libLLVM 19 not found under /usr/lib (install the Debian "
                    "package libllvm19 for llvm_ad_rgb); using scalar_rgb", None)
        return _VARIANT
    env = dict(os.environ, DRJIT_LIBLLVM_PATH=lib)
    ok, why = _probe_variant(LLVM_VARIANT, env)
    if not ok:
        _VARIANT = (SCALAR_VARIANT, f"libLLVM 19 found at {lib} but {why}; using scalar_rgb",
                    None)
        return _VARIANT
    if not preset:
        os.environ["DRJIT_LIBLLVM_PATH"] = lib
    how = "DRJIT_LIBLLVM_PATH already set" if preset else "DRJIT_LIBLLVM_PATH set"
    if "drjit" in sys.modules and not preset:
        how += " (after drjit was imported: it may not take effect)"
    _VARIANT = (LLVM_VARIANT, f"libLLVM 19 found at {lib} ({how})", lib)
    return _VARIANT


def _import_mitsuba() -> tuple[Any, Any]:
    """Import mitsuba and drjit (after the variant decision) and set the variant."""
    variant, _, _ = choose_variant()
    try:
        import drjit as dr
        import mitsuba as mi
    except Exception as e:  # ImportError, or a broken native library
        raise RendererUnavailable(f"mitsuba cannot be imported ({type(e).__name__}: {e}); "
                                  f"{INSTALL_HINT}") from e
    rgb = [v for v in mi.variants() if v.endswith("_rgb")]
    if variant not in rgb:
        raise RendererUnavailable(
            f"Mitsuba variant {variant!r} is not an RGB variant of this build (the adapter "
            f"needs one of {', '.join(rgb)}); unset {VARIANT_ENV} or pick one of these")
    if mi.variant() != variant:
        mi.set_variant(variant)
    _register_plugins(mi, dr, variant)
    return mi, dr


def _register_plugins(mi: Any, dr: Any, variant: str) -> None:
    """Define and register the Python BSDF (and, outside scalar, the integrator) once."""
    if variant in _REGISTERED:
        return

    def opaque(tp: Any, values: Any) -> Any:
        # JIT variants: opaque, so new material values reuse the compiled kernels
        if not dr.is_jit_v(mi.Float):
            return tp(*values)
        comps = [dr.opaque(mi.Float, float(c)) for c in values]
        return comps[0] if tp is mi.Float else tp(*comps)

    class BlinnPhongBSDF(mi.BSDF):
        """Seed Blinn-Phong as a BSDF: ``eval = kd max(0, cos_o) + ks max(0, n.h)^p``.

        Times the point emitter's I/r^2 that is the seed's diffuse plus specular term.
        ``viewer`` (optional): a world-space eye point; then v = normalize(viewer - p)
        instead of the ray's reverse direction (needed for orthographic cameras, where the
        oracle still takes v towards the eye point).
        """

        def __init__(self, props: Any) -> None:
            mi.BSDF.__init__(self, props)
            self.kd = opaque(mi.Color3f, [float(c) for c in props.get("kd", [0.7] * 3)])
            # optional: a texture that replaces kd (the adapter premultiplies it by kd)
            self.kd_texture = props.get("kd_texture", None)
            self.ks = opaque(mi.Color3f, [float(c) for c in props.get("ks", [0.5] * 3)])
            self.ka = opaque(mi.Color3f, [float(c) for c in props.get("ka", [0.0] * 3)])
            self.p_value = float(props.get("shininess", 32.0))
            self.p = opaque(mi.Float, [self.p_value])
            self.gate = bool(props.get("specular_gate", False))
            self.viewer = (opaque(mi.Point3f, [float(c) for c in props.get("viewer")])
                           if "viewer" in props else None)
            # optional detail maps (bilinear bitmaps at the hit's uv): an AO map scales ka; a
            # normal map or a height map (bump) replaces the shading normal (face_t / face_b tangents)
            self.ao_texture = props.get("ao_texture", None)
            self.normal_texture = props.get("normal_texture", None)
            self.bump_texture = props.get("bump_texture", None)
            self.bump_scale = opaque(mi.Float, [float(props.get("bump_scale", 1.0))])
            self.bump_du = opaque(mi.Float, [float(props.get("bump_du", 0.0))])
            self.bump_dv = opaque(mi.Float, [float(props.get("bump_dv", 0.0))])
            flags = (mi.BSDFFlags.DiffuseReflection | mi.BSDFFlags.GlossyReflection
                     | mi.BSDFFlags.FrontSide | mi.BSDFFlags.BackSide)
            self.m_flags = flags
            self.m_components = [flags]

        def _lookup(self, tex: Any, si: Any, du: Any, dv: Any, active: Any) -> Any:
            """A texture at ``uv + (du, dv)`` (bitmap textures read only ``si.uv``)."""
            at = dr.zeros(mi.SurfaceInteraction3f, dr.width(si.uv))
            at.uv = si.uv + mi.Point2f(du, dv)
            return tex.eval(at, active)

        def _detail_normal(self, si: Any, active: Any) -> Any:
            """The shading normal in the local frame: (0, 0, 1), or the normal or bump map's.

            Tangent frame (Gram-Schmidt): ``T = normalize(t - (N.t) N)``, ``B = w N x T`` with
            ``w = sign((N x T) . b)``, ``t``, ``b`` the face's ``dp/du``, ``dp/dv``. Normal map:
            ``normalize(TBN (2 rgb - 1) normalized)``. Bump (seed "Bump mapping", 3D form):
            ``normalize(N - c (h(u + 1/w, v) - h) T - c (h(u, v + 1/h) - h) B)``, one texel
            forward differences of the bilinearly filtered height.
            """
            if self.normal_texture is None and self.bump_texture is None:
                return mi.Vector3f(0.0, 0.0, 1.0)
            t = mi.Vector3f(si.shape.eval_attribute_3("face_t", si, active))
            b = mi.Vector3f(si.shape.eval_attribute_3("face_b", si, active))
            n = mi.Vector3f(0.0, 0.0, 1.0)
            t = si.to_local(t)
            b = si.to_local(b)
            t = dr.normalize(t - dr.dot(n, t) * n)
            bb = dr.cross(n, t)
            bb = dr.select(dr.dot(bb, b) < 0, -bb, bb)
            if self.normal_texture is not None:
                c = mi.Vector3f(self._lookup(self.normal_texture, si, 0.0, 0.0, active))
                local = dr.normalize(2.0 * c - 1.0)
                return dr.normalize(t * local.x + bb * local.y + n * local.z)
            h0 = self._lookup(self.bump_texture, si, 0.0, 0.0, active).x
            hu = self._lookup(self.bump_texture, si, self.bump_du, 0.0, active).x
            hv = self._lookup(self.bump_texture, si, 0.0, self.bump_dv, active).x
            return dr.normalize(n - self.bump_scale * (hu - h0) * t - self.bump_scale * (hv - h0) * bb)

        def _value(self, si: Any, wo: Any, active: Any = True) -> Any:
            wi = si.wi if self.viewer is None else si.to_local(dr.normalize(self.viewer - si.p))
            nl = self._detail_normal(si, active)
            cos_o = dr.dot(nl, wo)
            s = wi + wo
            s2 = dr.squared_norm(s)
            n_dot_h = dr.select(s2 > 0, dr.dot(nl, s) * dr.rsqrt(dr.maximum(s2, 1e-30)), 0.0)
            n_dot_h = dr.maximum(n_dot_h, 0.0)
            if self.p_value == 0:
                lobe = mi.Float(1.0)  # max(0, n.h)^0 = 1 (NumPy's 0**0)
            else:
                lobe = dr.select(n_dot_h > 0, dr.power(n_dot_h, self.p), 0.0)
            if self.gate:
                lobe = dr.select(cos_o > 0, lobe, 0.0)
            kd = self.kd if self.kd_texture is None else self.kd_texture.eval(si, active)
            return kd * dr.maximum(cos_o, 0.0) + self.ks * lobe

        def eval(self, ctx: Any, si: Any, wo: Any, active: Any = True) -> Any:
            return dr.select(active, self._value(si, wo, active), 0.0)

        def pdf(self, ctx: Any, si: Any, wo: Any, active: Any = True) -> Any:
            return dr.select(active, mi.warp.square_to_cosine_hemisphere_pdf(wo), 0.0)

        def eval_pdf(self, ctx: Any, si: Any, wo: Any, active: Any = True) -> Any:
            return self.eval(ctx, si, wo, active), self.pdf(ctx, si, wo, active)

        def sample(self, ctx: Any, si: Any, sample1: Any, sample2: Any, active: Any = True) -> Any:
            bs = mi.BSDFSample3f()
            bs.wo = mi.warp.square_to_cosine_hemisphere(sample2)
            bs.pdf = mi.warp.square_to_cosine_hemisphere_pdf(bs.wo)
            bs.eta = 1.0
            bs.sampled_type = mi.UInt32(+mi.BSDFFlags.DiffuseReflection)
            bs.sampled_component = 0
            value = self._value(si, bs.wo, active)
            weight = dr.select(active & (bs.pdf > 0), value / dr.maximum(bs.pdf, 1e-30), 0.0)
            return bs, weight

        def eval_diffuse_reflectance(self, si: Any, active: Any = True) -> Any:
            # Read back as the ambient coefficient ka (times the AO map's value: k_a I_a AO)
            ka = self.ka if self.ao_texture is None else self.ka * self._lookup(self.ao_texture, si, 0.0, 0.0,
                                                                                active).x
            return dr.select(active, ka, 0.0)

        def to_string(self) -> str:
            return f"BlinnPhongBSDF[kd={self.kd}, ks={self.ks}, p={self.p_value}, gate={self.gate}]"

        def traverse(self, callback: Any) -> None:
            pass

        def parameters_changed(self, keys: Any) -> None:
            pass

    mi.register_bsdf(_BSDF_PLUGIN, lambda props: BlinnPhongBSDF(props))

    if not variant.startswith("scalar"):

        class UnshadowedIntegrator(mi.SamplingIntegrator):
            """Primary-hit emission, every point, spot and directional light, and a mirror
            lookup in each material's environment, as a rasterizer shades one hit.

            Lights are summed without shadow rays, except the emitters named in
            ``shadowed`` (comma-separated ids: the lights whose ``Shadow.method`` is
            ``ray``), which get Mitsuba's own shadow ray (``ray_test`` of
            ``spawn_ray_to`` the light sample). Faces of flat-shaded meshes (face attribute
            ``face_flat`` = 1) are lit once, at their centroid (``face_centroid``) seen from
            ``eye``, as the oracle does (one color per face); other faces at the hit point.
            ``env_0`` ... ``env_{n-1}`` (``env_count`` = n): ``envmap`` emitters, not part
            of the scene (or, where ``env_kind_k`` is ``sphere``, bitmap textures read at the
            GL sphere-map coordinates of r in eye space, rows ``view_0..2``); where a face's
            ``face_env`` is k, ``face_reflectivity`` times
            env_k's radiance in the mirror direction ``r = 2 (n.v) n - v`` is added (``n``
            the interpolated ``vertex_env_normal``, ``v`` towards ``eye``). No ray is
            traced for it: the oracle's environment lookup has no occlusion.
            """

            def __init__(self, props: Any) -> None:
                mi.SamplingIntegrator.__init__(self, props)
                self.eye = opaque(mi.Point3f, [float(c) for c in props.get("eye", [0.0] * 3)])
                self.shadowed = {x for x in str(props.get("shadowed", "")).split(",") if x}
                self.envs = [props.get(f"env_{k}") for k in range(int(props.get("env_count", 0)))]
                # per environment: "latlong" (an envmap emitter) or "sphere" (a bitmap texture)
                self.env_kinds = [str(props.get(f"env_kind_{k}", "latlong")) for k in range(len(self.envs))]
                self.view_rows = [opaque(mi.Vector3f, [float(c) for c in props.get(f"view_{i}", [0.0] * 3)])
                                  for i in range(3)]
                # MSAA: evaluate at the pixel center on the primitive the sample ray hit
                self.center = bool(props.get("center", False))
                self.ortho = bool(props.get("ortho", False))
                self.fwd = opaque(mi.Vector3f, [float(c) for c in props.get("fwd", [0.0, 0.0, -1.0])])
                self.move(props.get("shift", [0.0] * 3))

            def move(self, shift: Any) -> None:
                """A new sample position for MSAA's center ray (opaque: the kernel is reused)."""
                self.shift = opaque(mi.Vector3f, [float(c) for c in shift])

            def _at_center(self, ray: Any, si: Any, valid: Any) -> Any:
                """The hit primitive's surface interaction at the pixel center's ray (extrapolated
                beyond the triangle where the center lies outside it), as a rasterizer's MSAA
                shades a primitive once per pixel at the center (OpenGL 4.6 14.3.1): the center
                ray ``d / (d . fwd) - shift`` from the eye (perspective: ``shift`` is the sample's
                offset from the center on the plane at unit distance) or ``o - shift`` along
                ``d`` (orthographic), cut with the triangle's plane; barycentrics
                ``p - p0 = b1 e1 + b2 e2`` by the normal equations."""
                p0 = mi.Point3f(si.shape.eval_attribute_3("face_p0", si, valid))
                e1 = mi.Vector3f(si.shape.eval_attribute_3("face_e1", si, valid))
                e2 = mi.Vector3f(si.shape.eval_attribute_3("face_e2", si, valid))
                if self.ortho:
                    o, d = ray.o - self.shift, mi.Vector3f(ray.d)
                else:
                    o, d = mi.Point3f(self.eye), dr.normalize(ray.d / dr.dot(ray.d, self.fwd) - self.shift)
                ng = dr.cross(e1, e2)
                denom = dr.dot(d, ng)
                ok = valid & (dr.abs(denom) > 1e-20)
                t = dr.dot(p0 - o, ng) / dr.select(ok, denom, 1.0)
                r = o + t * d - p0
                d11, d12, d22 = dr.dot(e1, e1), dr.dot(e1, e2), dr.dot(e2, e2)
                r1, r2 = dr.dot(r, e1), dr.dot(r, e2)
                det = d11 * d22 - d12 * d12
                ok &= det > 0
                det = dr.select(ok, det, 1.0)
                pi = dr.zeros(mi.PreliminaryIntersection3f, dr.width(t))
                pi.valid = ok
                pi.t = t
                pi.prim_uv = mi.Point2f((d22 * r1 - d12 * r2) / det, (d11 * r2 - d12 * r1) / det)
                pi.prim_index = si.prim_index
                pi.shape = si.shape
                si_c = pi.compute_surface_interaction(mi.Ray3f(o, d), mi.RayFlags.All, ok)
                return dr.select(ok, si_c, si)

            def sample(self, scene: Any, sampler: Any, ray: Any, medium: Any = None,
                       active: Any = True) -> Any:
                si = scene.ray_intersect(mi.Ray3f(ray), active)
                valid = mi.Bool(active) & si.is_valid()
                if self.center:
                    si = self._at_center(ray, si, valid)
                result = mi.Spectrum(0.0)
                emitter = si.emitter(scene, valid)
                result += dr.select(valid, emitter.eval(si, valid), 0.0)
                if self.envs:
                    result += self._reflection(si, valid)
                bsdf = si.bsdf(ray)
                # where the color is evaluated (the hit, or the pixel center under MSAA) and the
                # BSDF's ambient coefficient there: the adapter's depth and ka I_a
                pos = dr.select(valid, si.p, 0.0)
                alb = dr.select(valid, bsdf.eval_diffuse_reflectance(si, valid), 0.0)
                flat = valid & (si.shape.eval_attribute_1("face_flat", si, valid) > 0.5)
                centroid = mi.Point3f(si.shape.eval_attribute_3("face_centroid", si, valid))
                si.p = dr.select(flat, centroid, si.p)
                si.wi = dr.select(flat, si.to_local(dr.normalize(self.eye - centroid)), si.wi)
                ctx = mi.BSDFContext()
                for em in scene.emitters():
                    if not (mi.has_flag(em.flags(), mi.EmitterFlags.DeltaPosition)
                            or mi.has_flag(em.flags(), mi.EmitterFlags.DeltaDirection)):
                        continue  # area emitters: emission only, added above
                    ds, weight = em.sample_direction(si, mi.Point2f(0.5, 0.5), valid)
                    value = bsdf.eval(ctx, si, si.to_local(ds.d), valid) * weight
                    if em.id() in self.shadowed:
                        lit = valid & ~scene.ray_test(si.spawn_ray_to(ds.p), valid)
                    else:
                        lit = valid
                    result += dr.select(lit, value, 0.0)
                hit = dr.select(valid, 1.0, 0.0)
                return result, valid, [pos.x, pos.y, pos.z, alb.x, alb.y, alb.z, hit]

            def _reflection(self, si: Any, valid: Any) -> Any:
                env_id = si.shape.eval_attribute_1("face_env", si, valid)
                refl = mi.Color3f(si.shape.eval_attribute_3("face_reflectivity", si, valid))
                n = dr.normalize(mi.Vector3f(si.shape.eval_attribute_3("vertex_env_normal", si, valid)))
                v = dr.normalize(self.eye - si.p)
                r = dr.normalize(2.0 * dr.dot(n, v) * n - v)
                look = dr.zeros(mi.SurfaceInteraction3f)
                look.wi = -r  # an envmap emitter is evaluated in direction -si.wi (world space)
                if "sphere" in self.env_kinds:
                    # GL sphere map (OpenGL 2.1 2.11.4), own code: r in eye space,
                    # m = 2 sqrt(rx^2 + ry^2 + (rz + 1)^2), (s, t) = (rx / m, ry / m) + 1/2
                    re = mi.Vector3f(*(dr.dot(row, r) for row in self.view_rows))
                    m = 2.0 * dr.sqrt(re.x * re.x + re.y * re.y + (re.z + 1.0) * (re.z + 1.0))
                    m = dr.select(m > 0, m, 1.0)  # r = (0, 0, -1) has no sphere-map point
                    look.uv = mi.Point2f(re.x / m + 0.5, re.y / m + 0.5)
                out = mi.Spectrum(0.0)
                for k, env in enumerate(self.envs):
                    sel = valid & (env_id == float(k))
                    out += dr.select(sel, refl * env.eval(look, sel), 0.0)
                return out

            def aov_names(self) -> list[str]:
                return ["cpos.X", "cpos.Y", "cpos.Z", "calb.R", "calb.G", "calb.B", "hit.T"]

            def to_string(self) -> str:
                return "UnshadowedIntegrator[]"

        mi.register_integrator(_INTEGRATOR_PLUGIN, lambda props: UnshadowedIntegrator(props))
    _REGISTERED.add(variant)


def _camera_axes(scene: Scene) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unit right, up and forward vectors of the camera (``look_at``'s frame)."""
    cam = scene.camera
    fwd = cam.target - cam.eye
    fwd = fwd / np.linalg.norm(fwd)
    right = np.cross(fwd, cam.up)
    right /= np.linalg.norm(right)
    return right, np.cross(right, fwd), fwd


def _sensor_placement(mi: Any, scene: Scene, offset: np.ndarray) -> dict[str, Any]:
    """The sensor parameters that send each pixel's ray through ``offset`` (px, y up, from the
    pixel's bottom-left corner) instead of its center, ``(dx, dy) = offset - 1/2``, by the names
    both the plugin and ``mi.traverse`` use. Perspective: ``to_world = look_at(eye, target, up)``
    and the principal point shifted by ``(dx / W, -dy / H)`` film widths and heights (Mitsuba's
    film y runs down). Orthographic (Mitsuba's sensor sees x in [-1, 1], y in [-1/aspect,
    1/aspect]): ``to_world = T(px (dx right + dy up)) look_at scale(s, s, 1)``, ``s = ortho_height
    aspect / 2``, ``px = ortho_height / H`` the world size of a (square) pixel."""
    cam = scene.camera
    dx, dy = float(offset[0]) - 0.5, float(offset[1]) - 0.5
    look = mi.ScalarTransform4f.look_at(origin=cam.eye.tolist(), target=cam.target.tolist(), up=cam.up.tolist())
    if cam.kind == "perspective":
        return {"to_world": look, "principal_point_offset_x": dx / scene.width,
                "principal_point_offset_y": -dy / scene.height}
    s = cam.ortho_height * scene.aspect / 2.0
    right, upv, _ = _camera_axes(scene)
    px = cam.ortho_height / scene.height
    shift = mi.ScalarTransform4f.translate((px * (dx * right + dy * upv)).tolist())
    return {"to_world": shift @ look @ mi.ScalarTransform4f.scale([s, s, 1.0])}


def _center_shift(scene: Scene, offset: np.ndarray) -> np.ndarray:
    """The sample's offset from the pixel center in the camera's right / up plane: at unit
    distance (perspective, the plane the MSAA integrator's center ray is built on) or in world
    units (orthographic), ``px ((x - 1/2) right + (y - 1/2) up)`` with ``px`` one square pixel."""
    right, upv, _ = _camera_axes(scene)
    cam = scene.camera
    px = (2.0 * math.tan(cam.fov_y / 2.0) if cam.kind == "perspective" else cam.ortho_height) / scene.height
    return px * ((offset[0] - 0.5) * right + (offset[1] - 0.5) * upv)


def _world_normals(mesh: Mesh) -> np.ndarray:
    """Unit world-space vertex normals, as the oracle computes them (given or averaged)."""
    n = mesh.normals if mesh.normals is not None else vertex_normals(mesh.positions,
                                                                     mesh.indices)
    n = n @ normal_matrix(mesh.model).T
    length = np.linalg.norm(n, axis=-1, keepdims=True)
    if np.any(length == 0):
        raise ValueError(f"mesh {mesh.name!r}: a vertex normal has zero length")
    return n / length


def _world(mesh: Mesh) -> tuple[np.ndarray, np.ndarray | None]:
    """World-space positions, and unit world-space vertex normals (Phong meshes only)."""
    hom = np.concatenate([mesh.positions, np.ones((len(mesh.positions), 1))], axis=1)
    world = hom @ mesh.model.T
    pos = world[:, :3] / world[:, 3:]
    mat = mesh.material
    if mat.kind != "blinn_phong" or mat.shading != "phong":
        return pos, None
    return pos, _world_normals(mesh)


def _reflects(mesh: Mesh) -> bool:
    """Whether the oracle adds an environment reflection to this mesh (phong or unlit only:
    its flat and vertex_color paths return before the lookup)."""
    mat = mesh.material
    return mat.environment is not None and (
        mat.kind == "unlit" or (mat.kind == "blinn_phong" and mat.shading == "phong"))


def latlong_for_mitsuba(img: np.ndarray) -> np.ndarray:
    """An oracle lat-long image re-laid out for Mitsuba's ``envmap`` emitter, so that the
    emitter's bilinear lookup equals the oracle's (GL-style) bilinear lookup.

    Mitsuba (``envmap.cpp``): ``u = atan2(x, -z) / 2 pi`` (mod 1), ``v = acos(y) / pi`` from
    the top row, texel column i at ``u = (i + 1/2) / W`` (repeat), but row j at
    ``v = j / (H' - 1)``: the first and last rows sit on the poles. The oracle:
    ``u = 1/2 + atan2(x, -z) / 2 pi``, row r (from the top) at ``(r + 1/2) / H``, clamped
    at the poles. Horizontally the half-turn is the emitter's ``to_world``
    (diag(-1, 1, -1), exact). Vertically the oracle's piecewise-linear profile has its
    knots at odd multiples of 1/2H and is flat beyond the first and last: sampled at all
    multiples of 1/2H (H' = 2H + 1 rows: the rows, the midpoints between them, and the
    edge rows at the poles) it is reproduced exactly by linear interpolation.
    """
    a = np.asarray(img, np.float64)
    h, w = a.shape[:2]
    out = np.empty((2 * h + 1, w, 3))
    out[1::2] = a
    out[2:-1:2] = 0.5 * (a[:-1] + a[1:])
    out[0], out[-1] = a[0], a[-1]
    if w == 1:  # the emitter needs 2 columns; a constant row repeats the same
        out = np.repeat(out, 2, axis=1)
    return out


#: The envmap emitter's ``to_world``: a half-turn about +y (Mitsuba's u = 0 is the oracle's 1/2).
ENV_TO_WORLD = np.diag([-1.0, 1.0, -1.0, 1.0])


def _bitmap(mi: Any, tex: Texture, scale: np.ndarray, filt: str | None = None) -> dict[str, Any]:
    """A ``bitmap`` texture of ``scale * tex.image`` (float32, ``raw``: linear, no sRGB).

    Rows are flipped: Mitsuba's v = 0 is the stored image's row 0, the oracle's is the
    image's bottom row, so the oracle's uvs can be used as texcoords unchanged. An axis of
    size 1 is repeated to 2 (bitmap resamples anything smaller than 2 x 2 with a tent
    filter; a repeated axis gives every wrap mode and both filters the same values). An
    in-memory ``mi.Bitmap`` rather than a ``data`` tensor: load_dict probes tensors with a
    leading dimension of 3 as colors and prints nanobind conversion warnings.
    """
    img = np.asarray(tex.image, np.float64)
    if img.ndim == 2 or img.shape[-1] == 1:  # one channel (height, AO): the same in r, g and b
        img = np.repeat(img.reshape(img.shape[0], img.shape[1], 1), 3, axis=-1)
    img = (img * scale)[::-1]
    if img.shape[0] == 1:
        img = np.repeat(img, 2, axis=0)
    if img.shape[1] == 1:
        img = np.repeat(img, 2, axis=1)
    return {"type": "bitmap", "bitmap": mi.Bitmap(np.ascontiguousarray(img, np.float32)), "raw": True,
            "filter_type": _FILTER_TYPES[filt or tex.mag_filter], "wrap_mode": _WRAP_MODES[tex.wrap]}


def gouraud_colors(scene: Scene, mat: Any, pos: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """Per-vertex colors of the seed's Blinn-Phong (the adapter's own code, float64):
    ``ka Ia + sum_lights kd E max(0, n.l) + ks E max(0, n.h)^p``, ``h = normalize(v + l)``,
    ``v`` towards the eye point; ``E = I / r^2`` (point; spot inside its hard cone
    ``-l . axis >= cos(cutoff)``, else 0) or the irradiance (directional, ``l = -direction``).
    Where ``v + l = 0`` there is no h and the specular term is 0; with ``specular_gate`` it
    is 0 where ``n.l <= 0``."""
    out = np.broadcast_to(mat.ka * scene.ambient, pos.shape).copy()
    to_eye = scene.camera.eye - pos
    v = to_eye / np.linalg.norm(to_eye, axis=-1, keepdims=True)
    for light in scene.lights:
        if isinstance(light, DirectionalLight):
            l_dir = np.broadcast_to(-light.direction / np.linalg.norm(light.direction), pos.shape)
            energy = np.broadcast_to(light.intensity, pos.shape)
        else:
            to_l = light.position - pos
            r2 = np.sum(to_l * to_l, axis=-1, keepdims=True)
            l_dir = to_l / np.sqrt(r2)
            energy = light.intensity / r2
            if isinstance(light, SpotLight):
                energy = energy * (np.sum(-l_dir * light.axis, axis=-1, keepdims=True) >= math.cos(light.cutoff))
        n_dot_l = np.sum(normals * l_dir, axis=-1, keepdims=True)
        half = v + l_dir
        length = np.linalg.norm(half, axis=-1, keepdims=True)
        n_dot_h = np.where(length > 1e-12, np.sum(normals * half, axis=-1, keepdims=True)
                           / np.maximum(length, 1e-300), 0.0)
        lobe = np.maximum(n_dot_h, 0.0) ** mat.shininess
        if mat.specular_gate:
            lobe = np.where(n_dot_l > 0, lobe, 0.0)
        out += mat.kd * energy * np.maximum(n_dot_l, 0.0) + mat.ks * energy * lobe
    return out


def face_tangents(p: np.ndarray, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-face ``dp/du``, ``dp/dv`` (F, 3) from world triangles p (F, 3, 3) and their uvs
    (F, 3, 2): ``[T B] = [e1 e2] [[du1, du2], [dv1, dv2]]^-1`` (Lengyel 2001), ``e1 = p1 - p0``,
    ``e2 = p2 - p0``. Raises where a face's uv area is zero (no tangent frame)."""
    e1, e2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    d1, d2 = uv[:, 1] - uv[:, 0], uv[:, 2] - uv[:, 0]
    det = d1[:, 0] * d2[:, 1] - d2[:, 0] * d1[:, 1]
    if np.any(det == 0):
        raise ValueError("mesh uvs: a face has zero uv area, so a normal or bump map has no tangent frame")
    t = (e1 * d2[:, 1:2] - e2 * d1[:, 1:2]) / det[:, None]
    b = (e2 * d1[:, 0:1] - e1 * d2[:, 0:1]) / det[:, None]
    return t, b


def _facing_camera(scene: Scene, pos: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Faces re-wound so that their geometric normal points towards the camera."""
    a, b, c = pos[faces[:, 0]], pos[faces[:, 1]], pos[faces[:, 2]]
    n = np.cross(b - a, c - a)
    cam = scene.camera
    if cam.kind == "perspective":
        to_eye = cam.eye - (a + b + c) / 3.0
    else:
        to_eye = np.broadcast_to(cam.eye - cam.target, n.shape)
    back = np.einsum("ij,ij->i", n, to_eye) < 0
    out = faces.copy()
    out[back, 1], out[back, 2] = faces[back, 2], faces[back, 1]
    return out


def _environments(scene: Scene) -> list[EnvironmentMap]:
    """The distinct environment maps (by identity) that the scene's meshes reflect."""
    out: list[EnvironmentMap] = []
    for mesh in scene.meshes:
        env = mesh.material.environment
        if _reflects(mesh) and len(mesh.indices) and not any(e is env for e in out):
            out.append(env)
    return out


def _emitter(mi: Any, light: Any) -> dict[str, Any]:
    """The Mitsuba emitter of an oracle light (RGB intensity or irradiance).

    ``point``: intensity I, so I / r^2 arrives. ``spot``: Mitsuba ramps linearly from
    ``beam_width`` to ``cutoff_angle``; with both equal to the cutoff it is the oracle's
    hard cone (1 inside, 0 outside, no angular falloff). ``directional``: irradiance E
    arriving along ``direction``, no falloff.
    """
    rgb = {"type": "rgb", "value": light.intensity.tolist()}
    if isinstance(light, PointLight):
        return {"type": "point", "position": light.position.tolist(), "intensity": rgb}
    if isinstance(light, SpotLight):
        axis = light.axis
        up = [0.0, 0.0, 1.0] if abs(axis[1]) > 0.9 else [0.0, 1.0, 0.0]  # any up off the axis
        deg = math.degrees(light.cutoff)
        return {"type": "spot", "intensity": rgb, "cutoff_angle": deg, "beam_width": deg,
                "to_world": mi.ScalarTransform4f.look_at(origin=light.position.tolist(),
                                                         target=light.target.tolist(), up=up)}
    if isinstance(light, DirectionalLight):
        return {"type": "directional", "direction": light.direction.tolist(), "irradiance": rgb}
    raise ValueError(f"light type {type(light).__name__} not supported by the mitsuba adapter")


class MitsubaRenderer(Renderer):
    """Mitsuba 3 (``llvm_ad_rgb`` or ``scalar_rgb``) behind the :class:`Renderer` interface.

    ``integrator``: ``auto`` (``unshadowed`` in llvm variants, ``direct`` in scalar ones),
    ``unshadowed`` (a Python integrator: no shadow rays, as a rasterizer; not in scalar
    variants, where Python integrators crash) or ``direct`` (Mitsuba's own, with shadow
    rays: tessellated spheres self-shadow near the terminator). With ``direct``,
    ``availability()`` drops ``UNSHADOWED_CAPABILITIES`` from the instance's capabilities:
    ``envmap.latlong`` and ``envmap.sphere`` (their reflection lookups live in the Python
    integrator) and ``msaa`` (the pixel-center evaluation lives there too). Not claimed:
    ``shadow_map`` (a ray tracer has none), ``top_left_rule`` (no ties on shared edges to
    break), ``envmap.cube`` (no cube texture), ``solid_texture`` (not implemented; it
    raises), ``analytic`` coverage.
    """

    name = "mitsuba"
    capabilities = frozenset({
        "coverage", "depth", "perspective", "orthographic", "vertex_color", "unlit",
        "blinn_phong", "phong_shading", "flat_shading", "near_clip", "multiple_lights",
        "texture.nearest", "texture.bilinear", "light.spot", "light.directional", "shadow.ray",
        *MSAA_CAPABILITIES, "ssaa", "gouraud_shading", "ao_map", "normal_map", "bump", *ENVMAP_CAPABILITIES,
    })

    def __init__(self, integrator: str = "auto") -> None:
        if integrator not in INTEGRATORS:
            raise ValueError(f"integrator: expected one of {INTEGRATORS}, got {integrator!r}")
        self._integrator = integrator
        self.last_times: dict[str, float] = {}

    # ------------------------------------------------------------------ interface
    def availability(self) -> tuple[bool, str]:
        try:
            _import_mitsuba()
        except RendererUnavailable as e:
            return False, str(e)
        try:
            integrator = self.integrator
        except ValueError as e:
            return False, str(e)
        if integrator == "direct":  # environment reflections and MSAA need the Python integrator
            self.capabilities = type(self).capabilities - UNSHADOWED_CAPABILITIES
        return True, ""

    def info(self) -> dict[str, str]:
        variant, reason, lib = choose_variant()
        out = {"variant": variant, "variant_reason": reason, "libllvm": lib or ""}
        try:
            mi, dr = _import_mitsuba()
        except RendererUnavailable as e:
            out["error"] = str(e)
            return out
        out.update(mitsuba=mi.__version__, drjit=dr.__version__, integrator=self.integrator)
        return out

    @property
    def integrator(self) -> str:
        """The integrator in use: ``unshadowed`` or ``direct``."""
        variant = choose_variant()[0]
        scalar = variant.startswith("scalar")
        if self._integrator == "auto":
            return "direct" if scalar else "unshadowed"
        if self._integrator == "unshadowed" and scalar:
            raise ValueError(f"integrator 'unshadowed' is a Python integrator, which crashes in "
                             f"{variant}; use 'direct' or an llvm variant")
        return self._integrator

    def render(self, scene: Scene) -> Frame:
        t0 = time.perf_counter()
        mi, dr = _import_mitsuba()
        integrator = self.integrator
        self._check(scene, integrator)
        kind, _ = parse_samples(scene.samples)
        # one render per sample position (pixel center for point sampling), resolved as the oracle does.
        # The Mitsuba scenes are built once, at the first position; the others move only the sensors
        # (and the MSAA integrator's shift): _prepare / _render_at
        offsets = sample_offsets(scene.samples)
        prepared = self._prepare(mi, scene, integrator, offsets[0], center=kind == "msaa")
        color_sum = mask_sum = depth = None
        for off in offsets:
            color_k, depth_k, mask_k = self._render_at(mi, scene, prepared, off)
            if color_sum is None:
                color_sum, mask_sum, depth = color_k, mask_k, depth_k
            else:
                color_sum += color_k
                mask_sum += mask_k
                depth = np.minimum(depth, depth_k)
        t1 = time.perf_counter()
        passes = list(prepared["passes"])
        if len(offsets) > 1:
            passes.append(f"mitsuba:samples:{scene.samples}:{len(offsets)}_renders")
            passes.append("resolve")
        # resolve: the box filter over the samples (background where a sample missed; summed in the
        # samples' order, then divided, as numpy.mean over them); depth of the nearest sample (window
        # depth is monotonic in eye depth), inf where none hit
        color = color_sum / len(offsets)
        mask = mask_sum / len(offsets)
        self.last_times = {"total_s": time.perf_counter() - t0, "mitsuba_s": t1 - t0}
        return Frame(
            color=color.astype(np.float32),
            depth=depth.astype(np.float32),
            aovs={"mask": mask.astype(np.float32)},
            passes=passes,
        )

    def _prepare(self, mi: Any, scene: Scene, integrator: str, offset: np.ndarray,
                 center: bool = False) -> dict[str, Any]:
        """The Mitsuba scenes of ``scene``, their sensors placed for rays through ``offset`` (see
        :meth:`_render_at`): ``unshadowed``: one scene with the Python integrator (``center``:
        MSAA's pixel-center evaluation); ``direct``: the emitting meshes under ``aov`` + ``path``
        (max_depth 1), then one ``direct`` scene per light. Returns ``scenes`` (in that order),
        ``sensors`` (one per scene), ``integrator`` (the Python integrator object, or None),
        ``offset``, ``passes`` and ``view`` (the camera's view matrix, for the eye depth)."""
        sensor = self._sensor(mi, scene, offset)
        passes: list[str] = []
        envs = _environments(scene)
        scenes = []
        inner_obj = None
        if integrator == "unshadowed":
            shapes = self._shapes(mi, scene, emitting=True, envs=envs)
            lights = self._lights(mi, scene.lights)
            shadowed = [f"light_{k}" for k, light in enumerate(scene.lights) if light.shadow is not None]
            cam = scene.camera
            inner: dict[str, Any] = {"type": _INTEGRATOR_PLUGIN, "eye": cam.eye.tolist(),
                                     "shadowed": ",".join(shadowed), "env_count": len(envs),
                                     "center": center, "ortho": cam.kind == "orthographic",
                                     "fwd": _camera_axes(scene)[2].tolist(),
                                     "shift": _center_shift(scene, offset).tolist()}
            view = scene.camera.view()
            inner.update({f"view_{i}": view[i, :3].tolist() for i in range(3)})
            for k, env in enumerate(envs):
                inner[f"env_{k}"] = self._envmap(mi, env)
                inner[f"env_kind_{k}"] = env.kind
                passes.append(f"mitsuba:envmap:{k}:{env.kind}")
            # the integrator's own AOVs: position and ka where it evaluated the color, and the hit
            inner_obj = mi.load_dict(inner)
            scenes.append(self._load(mi, sensor, {**shapes, **lights}, inner_obj))
            passes.append("mitsuba:gfx_unshadowed")
            passes.extend(f"mitsuba:shadow_ray:{s.removeprefix('light_')}" for s in shadowed)
        else:
            shapes = self._shapes(mi, scene, emitting=True)
            scenes.append(self._load(mi, sensor, shapes, {
                "type": "aov", "aovs": "pos:position,alb:albedo,hit:depth",
                "integrator": {"type": "path", "max_depth": 1}}))
            passes.append("mitsuba:aov+path(max_depth=1)")
            for k, light in enumerate(scene.lights):
                shapes_k = self._shapes(mi, scene, emitting=False)
                scenes.append(self._load(mi, sensor, {**shapes_k, **self._lights(mi, (light,))}, {
                    "type": "direct", "emitter_samples": 1, "bsdf_samples": 0}))
                passes.append(f"mitsuba:direct(light {k})")
        return {"scenes": scenes, "sensors": [sc.sensors()[0] for sc in scenes], "integrator": inner_obj,
                "offset": np.array(offset, dtype=np.float64), "passes": passes, "view": scene.camera.view()}

    def _render_at(self, mi: Any, scene: Scene, prepared: dict[str, Any],
                   offset: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Color (H, W, 3), eye depth (inf on a miss) and hit mask of one ray per pixel through the
        point ``offset`` (y up, from the pixel's bottom-left corner; (0.5, 0.5) is the center), in
        the scenes of :meth:`_prepare` (under MSAA: color and depth of the primitive the ray hits,
        evaluated at the pixel center).

        Unless ``offset`` is the one the scenes were built at, only the sensors move (the traversed
        ``principal_point_offset_x/y`` of a perspective sensor or the ``to_world`` of an
        orthographic one, the values :meth:`_sensor` would construct them with) and the MSAA
        integrator's ``shift``: rebuilding every scene per sample cost ~3.5 ms a position on a
        one-triangle scene and ~9 ms on a 1,280-triangle sphere (ssaa16 = 256 positions)."""
        if not np.array_equal(offset, prepared["offset"]):
            placement = _sensor_placement(mi, scene, offset)
            for sensor in prepared["sensors"]:
                params = mi.traverse(sensor)
                for key, value in placement.items():
                    params[key] = value
                params.update()
            if prepared["integrator"] is not None:
                prepared["integrator"].move(_center_shift(scene, offset).tolist())
            prepared["offset"] = np.array(offset, dtype=np.float64)
        first, *per_light = prepared["scenes"]
        out = self._image(mi, first)
        rgb = out[..., :3].copy()
        for sc in per_light:
            rgb += self._image(mi, sc)[..., :3]
        if out.shape[-1] != 11:  # R G B A, pos.XYZ, alb.RGB, hit (depth, or 1 for a hit)
            raise RuntimeError(f"mitsuba: expected 11 output channels, got {out.shape[-1]}")
        mask = out[..., 10] > 0
        pos = out[..., 4:7].astype(np.float64)
        ka = out[..., 7:10].astype(np.float64)
        color = rgb.astype(np.float64) + ka * scene.ambient
        color[~mask] = scene.background
        view = prepared["view"]
        eye_z = pos @ view[2, :3] + view[2, 3]
        depth = np.where(mask, -eye_z, np.inf)
        return color, depth, mask.astype(np.float64)

    # ------------------------------------------------------------------ helpers
    @staticmethod
    def _check(scene: Scene, integrator: str) -> None:
        if parse_samples(scene.samples)[0] == "msaa" and integrator != "unshadowed":
            raise ValueError(f"scene {scene.name!r}: samples {scene.samples!r} (MSAA: shading at the pixel center) "
                             f"needs the unshadowed integrator (an llvm variant), not {integrator!r}")
        if parse_samples(scene.samples)[0] == "analytic":
            raise ValueError(f"scene {scene.name!r}: samples 'analytic' (exact pixel-area coverage) is not "
                             "supported by the mitsuba adapter (point, msaaN and ssaaK: one ray per sample)")
        for k, light in enumerate(scene.lights):
            if light.shadow is not None and light.shadow.method != "ray":
                raise ValueError(f"light {k}: shadow method {light.shadow.method!r} is a rasterizer's "
                                 "shadow map; the mitsuba adapter traces shadow rays only (method 'ray')")
        for m in scene.meshes:
            mat = m.material
            if mat.kind == "blinn_phong" and mat.shading == "gouraud" and any(
                    light.shadow is not None for light in scene.lights):
                raise ValueError(f"mesh {m.name!r}: shading 'gouraud' with shadowed lights is not supported by "
                                 "the mitsuba adapter (it lights vertices without visibility)")
            if mat.solid is not None:
                raise ValueError(f"mesh {m.name!r}: solid not supported by the mitsuba adapter")
            for k in ("bump", "normal_map", "ao"):
                detail = getattr(mat, k)
                if detail is not None and detail.wrap not in _WRAP_MODES:
                    raise ValueError(f"texture {detail.name!r}: wrap {detail.wrap!r} has no Mitsuba counterpart "
                                     f"(bitmap wraps: {', '.join(_WRAP_MODES)})")
            if _reflects(m):
                if mat.environment.kind not in ("latlong", "sphere"):
                    raise ValueError(f"environment {mat.environment.name!r}: kind {mat.environment.kind!r} not "
                                     "supported (Mitsuba's envmap emitter is a latitude-longitude map; a "
                                     "cube map would have to be resampled by the oracle's own lookup)")
                if mat.environment.kind == "latlong" and mat.environment.filter != "linear":
                    raise ValueError(f"environment {mat.environment.name!r}: filter {mat.environment.filter!r} "
                                     "not supported (Mitsuba's envmap emitter interpolates bilinearly only)")
                if integrator != "unshadowed":
                    raise ValueError(f"mesh {m.name!r}: environment reflections need the unshadowed "
                                     f"integrator (an llvm variant), not {integrator!r}")
            tex = m.material.texture
            if tex is None:
                continue
            if tex.mipmapped:
                raise ValueError(f"texture {tex.name!r}: min_filter {tex.min_filter!r} needs mipmaps, which "
                                 "Mitsuba's bitmap texture lacks (min_filter nearest or linear only)")
            if tex.mag_filter not in _FILTER_TYPES:
                raise ValueError(f"texture {tex.name!r}: mag_filter {tex.mag_filter!r} is not supported by the "
                                 "mitsuba adapter (bitmap has nearest and bilinear only)")
            if tex.wrap not in _WRAP_MODES:
                raise ValueError(f"texture {tex.name!r}: wrap {tex.wrap!r} has no Mitsuba counterpart "
                                 f"(bitmap wraps: {', '.join(_WRAP_MODES)})")

    @staticmethod
    def _sensor(mi: Any, scene: Scene, offset: np.ndarray | None = None) -> dict[str, Any]:
        """The camera, its rays through ``offset`` (px, y up, from each pixel's bottom-left corner;
        default the center) instead of the pixel center (:func:`_sensor_placement`)."""
        cam = scene.camera
        film = {"type": "hdrfilm", "width": int(scene.width), "height": int(scene.height),
                "rfilter": {"type": "box"}, "pixel_format": "rgba"}
        sampler = {"type": "stratified", "sample_count": 1, "jitter": False}
        sensor: dict[str, Any] = {"near_clip": float(cam.near), "far_clip": float(cam.far),
                                  "film": film, "sampler": sampler,
                                  **_sensor_placement(mi, scene, np.array([0.5, 0.5]) if offset is None else offset)}
        if cam.kind == "perspective":
            sensor.update(type="perspective", fov_axis="y", fov=math.degrees(cam.fov_y))
        else:
            sensor.update(type="orthographic")
        return sensor

    @staticmethod
    def _lights(mi: Any, lights: Any) -> dict[str, Any]:
        return {f"light_{k}": _emitter(mi, light) for k, light in enumerate(lights)}

    @staticmethod
    def _envmap(mi: Any, env: EnvironmentMap) -> Any:
        """An ``envmap`` emitter (not added to the scene) showing ``env`` in oracle directions,
        or for a sphere map a ``bitmap`` texture of its image (clamp to edge, the map's filter,
        rows flipped: t = 0 is the bottom row) that the integrator reads at (s, t)."""
        if env.kind == "sphere":
            img = np.asarray(env.image, np.float64)[::-1]
            if img.shape[0] == 1:
                img = np.repeat(img, 2, axis=0)
            if img.shape[1] == 1:
                img = np.repeat(img, 2, axis=1)
            return mi.load_dict({"type": "bitmap", "bitmap": mi.Bitmap(np.ascontiguousarray(img, np.float32)),
                                 "raw": True, "filter_type": _FILTER_TYPES[env.filter], "wrap_mode": "clamp"})
        img = latlong_for_mitsuba(env.image)
        return mi.load_dict({"type": "envmap", "bitmap": mi.Bitmap(np.ascontiguousarray(img, np.float32)),
                             "to_world": mi.ScalarTransform4f(ENV_TO_WORLD.tolist())})

    def _shapes(self, mi: Any, scene: Scene, emitting: bool,
                envs: list[EnvironmentMap] | None = None) -> dict[str, Any]:
        shapes: dict[str, Any] = {}
        for k, mesh in enumerate(scene.meshes):
            if len(mesh.indices) == 0:
                continue
            env_id = -1
            if envs and _reflects(mesh):
                env_id = next(i for i, e in enumerate(envs) if e is mesh.material.environment)
            shapes[f"mesh_{k}"] = self._mesh(mi, scene, mesh, k, emitting, env_id)
        return shapes

    @staticmethod
    def _mesh(mi: Any, scene: Scene, mesh: Mesh, k: int, emitting: bool, env_id: int = -1) -> Any:
        mat = mesh.material
        pos, normals = _world(mesh)
        faces = mesh.indices
        tex = mat.texture
        props = mi.Properties()
        gouraud = mat.kind == "blinn_phong" and mat.shading == "gouraud"
        if mat.kind == "blinn_phong" and not gouraud:
            bsdf: dict[str, Any] = {
                "type": _BSDF_PLUGIN, "kd": mat.kd.tolist(), "ks": mat.ks.tolist(),
                "ka": mat.ka.tolist(), "shininess": float(mat.shininess),
                "specular_gate": bool(mat.specular_gate)}
            if tex is not None:
                bsdf["kd_texture"] = _bitmap(mi, tex, mat.kd)
            # the oracle filters detail maps bilinearly on level 0, whatever the texture's filters
            if mat.ao is not None:
                bsdf["ao_texture"] = _bitmap(mi, mat.ao, np.ones(3), "linear")
            if mat.normal_map is not None:
                bsdf["normal_texture"] = _bitmap(mi, mat.normal_map, np.ones(3), "linear")
            if mat.bump is not None:
                hgt, wid = mat.bump.image.shape[:2]
                bsdf.update(bump_texture=_bitmap(mi, mat.bump, np.ones(3), "linear"),
                            bump_scale=float(mat.bump_scale), bump_du=1.0 / wid, bump_dv=1.0 / hgt)
            if scene.camera.kind == "orthographic":
                bsdf["viewer"] = scene.camera.eye.tolist()
            props["bsdf"] = mi.load_dict(bsdf)
        else:
            props["bsdf"] = mi.load_dict({"type": "diffuse",
                                          "reflectance": {"type": "rgb", "value": [0.0] * 3}})
            faces = _facing_camera(scene, pos, faces)
            if emitting:
                radiance: dict[str, Any] = (
                    {"type": "mesh_attribute", "name": "vertex_color"} if mat.kind == "vertex_color" or gouraud
                    else _bitmap(mi, tex, mat.color) if tex is not None
                    else {"type": "rgb", "value": mat.color.tolist()})
                props["emitter"] = mi.load_dict({"type": "area", "radiance": radiance})
        uvs = mesh.uvs if mat.needs_uvs else None
        m = mi.Mesh(f"{mesh.name}#{k}", len(pos), len(faces), props=props,
                    has_vertex_normals=normals is not None, has_vertex_texcoords=uvs is not None)
        if mat.kind == "vertex_color":
            m.add_attribute("vertex_color", 3, mesh.colors.astype(np.float32).ravel())
        if gouraud:  # seed "Gouraud shading": lit at the vertices, the colors interpolated
            m.add_attribute("vertex_color", 3, gouraud_colors(scene, mat, pos, _world_normals(mesh))
                            .astype(np.float32).ravel())
        if mat.normal_map is not None or mat.bump is not None:
            t, b = face_tangents(pos[faces], mesh.uvs[faces])
            m.add_attribute("face_t", 3, t.astype(np.float32).ravel())
            m.add_attribute("face_b", 3, b.astype(np.float32).ravel())
        # read by the unshadowed integrator (every mesh needs them: a missing attribute raises)
        flat = mat.kind == "blinn_phong" and mat.shading == "flat"
        m.add_attribute("face_flat", 1, np.full(len(faces), 1.0 if flat else 0.0, np.float32))
        m.add_attribute("face_centroid", 3, pos[faces].mean(axis=1).astype(np.float32).ravel())
        # the triangle (p0, p1 - p0, p2 - p0): MSAA's pixel-center evaluation extrapolates on its plane
        tri = pos[faces]
        for name, arr in (("face_p0", tri[:, 0]), ("face_e1", tri[:, 1] - tri[:, 0]),
                          ("face_e2", tri[:, 2] - tri[:, 0])):
            m.add_attribute(name, 3, arr.astype(np.float32).ravel())
        # environment reflection (face_env = -1: none); normals as the oracle interpolates them
        m.add_attribute("face_env", 1, np.full(len(faces), float(env_id), np.float32))
        m.add_attribute("face_reflectivity", 3, np.tile(mat.reflectivity, len(faces)).astype(np.float32))
        env_n = _world_normals(mesh) if env_id >= 0 else np.zeros_like(pos)
        m.add_attribute("vertex_env_normal", 3, env_n.astype(np.float32).ravel())
        params = mi.traverse(m)
        for key, arr in (("vertex_positions", pos.astype(np.float32)),
                         ("faces", faces.astype(np.uint32)),
                         ("vertex_normals", None if normals is None else normals.astype(np.float32)),
                         ("vertex_texcoords", None if uvs is None else uvs.astype(np.float32))):
            if arr is None:
                continue
            params[key] = type(params[key])(arr.ravel())
        params.update()
        return m

    @staticmethod
    def _load(mi: Any, sensor: dict[str, Any], shapes: dict[str, Any], integrator: Any) -> Any:
        return mi.load_dict({"type": "scene", "integrator": integrator, "sensor": sensor, **shapes})

    @staticmethod
    def _image(mi: Any, scene: Any) -> np.ndarray:
        return np.array(mi.render(scene, spp=1), dtype=np.float32)
