"""``gfx_blinn_phong``: the course notes' Blinn-Phong as a Mitsuba BSDF (the adapter's own).

``eval = kd max(0, n.l) + ks max(0, n.h)^p``: the bracket of the notes' "Blinn-Phong
reflectance model" already multiplied by cos(theta_o), no 1/pi, so that ``point``
emitters of intensity I give ``kd (I/r^2) max(0, n.l) + ks (I/r^2) max(0, n.h)^p``.
Written here on purpose rather than taken from ``oracle.shading``: a Mitsuba match is
then an independent implementation agreeing with the oracle, not the oracle compared
with itself.

Subclasses ``mi.BSDF`` at module level, so a Mitsuba variant must be set before this
module is imported (:func:`conformance.renderers.mitsuba.plugins.register` imports it).
"""

from __future__ import annotations

from typing import Any

import drjit as dr
import mitsuba as mi

from conformance.renderers.mitsuba.plugins import opaque, require_variant

VARIANT = require_variant(__name__)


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
