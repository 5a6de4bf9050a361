"""``gfx_unshadowed``: a Mitsuba integrator that shades one hit as a rasterizer does.

Primary-hit emission plus every point, spot and directional light without shadow rays
(except lights with ray-traced shadows), flat faces lit once at their centroid, MSAA's
evaluation at the pixel center, and environment reflections without occlusion; see
:class:`UnshadowedIntegrator`.

Subclasses ``mi.SamplingIntegrator`` at module level, so a Mitsuba variant must be set
before this module is imported, and it must not be a scalar one (Python integrators
crash there): :func:`conformance.renderers.mitsuba.plugins.register` imports it only
in JIT variants.
"""

from __future__ import annotations

from typing import Any

import drjit as dr
import mitsuba as mi

from conformance.renderers.mitsuba.plugins import opaque, require_variant

VARIANT = require_variant(__name__)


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

