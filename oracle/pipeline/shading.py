"""Shading: the Blinn-Phong reflection model, assembled here once, and the shading frequency.

Course notes "Blinn-Phong Reflection Model": ``L = k_a I_a + sum over lights of
V_k (k_d (I / r^2) max(0, n . l) + k_s (I / r^2) max(0, n . h)^p)``, with ``h`` the half
vector of ``v`` and ``l`` and ``V_k`` the light's visibility (the shadow stage). The
terms are :mod:`oracle.shading`'s formulas and the incident light
:func:`oracle.lighting.incident`; an ambient-occlusion map scales the ambient term, an
image or solid texture is k_d. "Shading frequency": per face (flat: one normal and one
color per face, at its centroid), per vertex (Gouraud: colors at the vertices,
interpolated) or per pixel (Phong: normals interpolated and renormalized).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from oracle import texture as tx
from oracle.lighting import incident
from oracle.pipeline import interpolation
from oracle.pipeline.environment import detail_normal, reflection
from oracle.pipeline.records import Fragments, Vertices
from oracle.pipeline.shadows import Shadows
from oracle.pipeline.texturing import TextureSampler
from oracle.pipeline.variants import Variants, register
from oracle.scene import DirectionalLight, Light, Mesh, Scene
from oracle.shading import ambient, diffuse, face_normals, n_dot_half, specular
from oracle.surface import ambient_with_occlusion, marble, wood
from oracle.vector import normalize

# ------------------------------------------------------------------ the terms
register("shading.specular")(n_dot_half)


@register("shading.specular", "phong")
def r_dot_v(n: NDArray, v: NDArray, l: NDArray) -> NDArray:
    """Phong's reflection vector: ``r . v`` with ``r = 2 (n . l) n - l``, instead of ``n . h``."""
    r = 2.0 * np.sum(n * l, axis=-1, keepdims=True) * n - l
    return np.sum(r * v, axis=-1)


@register("shading.specular", "unnormalized_half")
def n_dot_unnormalized_half(n: NDArray, v: NDArray, l: NDArray) -> NDArray:
    """The half vector not normalized: ``n . (v + l)`` (up to 2 instead of at most 1)."""
    return np.sum(n * (v + l), axis=-1)


@register("shading.diffuse")
def lambert(kd, energy: NDArray, n_dot_l: NDArray) -> NDArray:
    """Lambert's ``k_d E max(0, n . l)`` (:func:`oracle.shading.diffuse`)."""
    return diffuse(kd, energy, 1.0, n_dot_l)


@register("shading.diffuse", "unclamped")
def lambert_unclamped(kd, energy: NDArray, n_dot_l: NDArray) -> NDArray:
    """``k_d E (n . l)`` without the clamp: surfaces facing away from a light are darkened by it."""
    return np.asarray(kd, dtype=np.float64) * energy * np.asarray(n_dot_l)[..., None]


@register("shading.exponent")
def exponent_textbook(p: float) -> float:
    """The material's shininess p as given."""
    return p


@register("shading.exponent", "clamped", param=True, default=128.0)
def exponent_clamped(p: float, param: float = 128.0) -> float:
    """The shininess clamped to ``param`` (128: the fixed-function GL limit)."""
    return min(p, float(param))


@register("shading.exponent", "offset", param=True, default=1.0)
def exponent_offset(p: float, param: float = 1.0) -> float:
    """The shininess off by ``param`` (``p + param``; 1: an exponent off by one, as from a
    loop that multiplies once too often): highlights a little narrower."""
    return p + float(param)


@register("shading.gate")
def gate_textbook(gate: bool) -> bool:
    """The specular term gated by ``n . l > 0`` where the material asks for it (``specular_gate``)."""
    return gate


@register("shading.gate", "on")
def gate_on(gate: bool) -> bool:
    """The specular term always gated by ``n . l > 0`` (OpenGL 2.1 section 2.14.1)."""
    return True


@register("shading.gate", "off")
def gate_off(gate: bool) -> bool:
    """The specular term never gated, even where the material asks for it."""
    return False


@register("shading.terms")
def terms_textbook(terms: str) -> str:
    """All three terms: ambient, diffuse and specular (``"ads"``)."""
    return terms


for _t, _what in (("a", "ambient"), ("d", "diffuse"), ("s", "specular")):
    def _without(terms: str, _t: str = _t) -> str:
        return terms.replace(_t, "")
    _without.__doc__ = f"The {_what} term missing."
    register("shading.terms", f"no_{_what}")(_without)


@register("lights.incident")
def incident_textbook(light: Light, x: NDArray) -> tuple[NDArray, NDArray]:
    """The unit direction to the light and the energy arriving, I / r^2 (:func:`oracle.lighting.incident`)."""
    return incident(light, x)


@register("lights.incident", "reversed_directional")
def incident_reversed(light: Light, x: NDArray) -> tuple[NDArray, NDArray]:
    """A directional light's direction reversed (taken as pointing toward the light)."""
    l, e = incident(light, x)
    return (-l, e) if isinstance(light, DirectionalLight) else (l, e)


@register("lights.incident", "falloff", param=True, default=0.0)
def incident_falloff(light: Light, x: NDArray, param: float = 0.0) -> tuple[NDArray, NDArray]:
    """Point and spot lights falling off as ``I / r^q`` with ``q = param`` instead of 2
    (default 0: no falloff at all)."""
    l, e = incident(light, x)
    if isinstance(light, DirectionalLight):
        return l, e
    r2 = np.sum((light.position - x) ** 2, axis=-1)
    return l, e * (r2 ** (1.0 - float(param) / 2.0))[..., None]


@register("lights.count")
def count_textbook(n: int) -> list[int]:
    """Every light of the scene, in order (the indices of the lights that are evaluated)."""
    return list(range(n))


@register("lights.count", "first", param=True, default=1)
def count_first(n: int, param: int = 1) -> list[int]:
    """Only the first ``param`` lights evaluated (default 1: a renderer with a single light, or
    a light limit below the scene's count)."""
    return list(range(min(n, int(param))))


@register("lights.count", "missing", param=True, default=0)
def count_missing(n: int, param: int = 0) -> list[int]:
    """Light ``param`` (default 0) left out, the others evaluated (an off-by-one in the light loop)."""
    return [k for k in range(n) if k != int(param)]


# ------------------------------------------------------------------ frequency and normals
@register("shading.frequency")
def frequency_textbook(shading: str) -> str:
    """The material's own shading frequency (flat, Gouraud or Phong)."""
    return shading


for _f, _what in (("flat", "per face (one normal and one color per face)"),
                  ("gouraud", "per vertex (colors interpolated)"),
                  ("phong", "per fragment (normals interpolated)")):
    def _freq(shading: str, _f: str = _f) -> str:
        return _f
    _freq.__doc__ = f"Every lit material shaded {_what}, whatever it asks for."
    register("shading.frequency", _f)(_freq)


@register("shading.normals")
def normals_textbook(raw: NDArray, face: NDArray) -> NDArray:
    """Interpolated vertex normals, renormalized (course notes: "... should normalize")."""
    return normalize(raw)


@register("shading.normals", "face")
def normals_face(raw: NDArray, face: NDArray) -> NDArray:
    """Per-pixel lighting with the face's geometric normal instead of interpolated vertex normals."""
    return face


@register("shading.normals", "unnormalized")
def normals_unnormalized(raw: NDArray, face: NDArray) -> NDArray:
    """Interpolated vertex normals not renormalized (shorter than 1 inside triangles)."""
    return raw


def _safe_face_normals(world: NDArray, vidx: NDArray) -> NDArray:
    n = face_normals(world, vidx, normalized=False)
    ln = np.linalg.norm(n, axis=1, keepdims=True)
    return np.where(ln > 0, n / np.where(ln > 0, ln, 1.0), [0.0, 0.0, 1.0])


# ------------------------------------------------------------------ the model
def blinn_phong(scene: Scene, mat, pos: NDArray, n: NDArray, shadows: Shadows | None = None,
                occlusion: NDArray | None = None, variants: Variants | None = None) -> NDArray:
    """Course notes "Blinn-Phong Reflection Model": ``k_a I_a`` (times an ambient-occlusion
    map's value, when given) plus, per light, the diffuse and specular terms times the
    light's visibility (course notes "Shadow mapping"). ``mat.kd`` may be per point (a texture)."""
    v_ = variants or Variants()
    terms = v_.fn("shading.terms")("ads")
    if "a" in terms:
        out = np.broadcast_to(ambient(mat.ka, scene.ambient), pos.shape).copy()
        if occlusion is not None:
            out = ambient_with_occlusion(mat.ka, scene.ambient, occlusion)
    else:
        out = np.zeros(pos.shape)
    if not scene.lights:
        return out
    spec_cos, lambert_term = v_.fn("shading.specular"), v_.fn("shading.diffuse")
    light_at, p = v_.fn("lights.incident"), v_.fn("shading.exponent")(mat.shininess)
    gate = v_.fn("shading.gate")(mat.specular_gate)
    v = normalize(scene.camera.eye - pos)
    for k in v_.fn("lights.count")(len(scene.lights)):
        light = scene.lights[k]
        l, energy = light_at(light, pos)  # energy = I / r^2 (or a directional irradiance)
        n_dot_l = np.sum(n * l, axis=-1)
        d = lambert_term(mat.kd, energy, n_dot_l) if "d" in terms else 0.0
        s = specular(mat.ks, energy, 1.0, spec_cos(n, v, l), p, n_dot_l if gate else None) if "s" in terms else 0.0
        term = d + s
        vis = shadows.visibility(k, light, pos) if shadows is not None else None
        out += term if vis is None else term * vis[..., None]
    return out


class _PerFragmentKd:
    """A material view whose k_d varies per fragment (a texture), other fields as given."""

    def __init__(self, mat, kd: NDArray) -> None:
        self._mat, self.kd = mat, kd

    def __getattr__(self, name: str):
        return getattr(self._mat, name)


def _with_kd(mat, texcolor: NDArray):
    return _PerFragmentKd(mat, mat.kd * texcolor)


def solid_kd(mat, pos: NDArray) -> NDArray:
    """Course notes "3D procedural noise + solid modeling": the solid texture's color at the
    point (a blend of ``solid_colors`` by marble or wood), which multiplies k_d."""
    f = marble if mat.solid == "marble" else wood
    t = f(pos * mat.solid_scale)[..., None]
    return mat.solid_colors[0] + t * (mat.solid_colors[1] - mat.solid_colors[0])


def shade_mesh(scene: Scene, mesh: Mesh, md: Vertices, fr: Fragments, sampler: TextureSampler,
               shadows: Shadows | None, variants: Variants | None = None) -> NDArray:
    """The color (n, 3) of one mesh's fragments: unlit, vertex colors, or Blinn-Phong at the
    material's shading frequency, with textures, detail normals and the environment term."""
    v_ = variants or Variants()
    mat = mesh.material
    face = fr.face
    vidx = mesh.indices[face]  # (n, 3)

    def interp(attr: NDArray) -> NDArray:
        return interpolation.interpolate(fr, mesh, attr)

    texcolor = sampler.sample(mat.texture, fr.uv, fr.duv[:, :2], fr.duv[:, 2:]) if mat.texture is not None else None
    if mat.kind == "unlit":
        base = np.broadcast_to(mat.color, (len(face), 3))
        base = base * texcolor if texcolor is not None else base.copy()
        if mat.environment is not None:
            base = base + reflection(scene, mat, interp(md.world), normalize(interp(md.normals)), v_)
        return base
    if mat.kind == "vertex_color":
        return interp(mesh.colors)
    freq = v_.fn("shading.frequency")(mat.shading)
    if texcolor is not None:
        # the texture is k_d, so lighting is evaluated per sample whatever the frequency
        mat = _with_kd(mat, texcolor)
        if freq == "gouraud" and mesh.material.shading != "gouraud":
            freq = "phong"  # a per-fragment k_d cannot be lit at the vertices: the variant leaves it
    if freq == "flat":
        # one normal and one color per face (course notes "Flat shading"); where a face's color is
        # evaluated is not said: the oracle uses the face centroid (so it is constant per face)
        fn = face_normals(md.world, mesh.indices[face])
        centroid = md.world[vidx].mean(axis=1)
        return blinn_phong(scene, mat, centroid, fn, shadows, variants=v_)
    if freq == "gouraud":
        # colors computed at vertices, interpolated across the triangle (course notes "Gouraud")
        vcol = blinn_phong(scene, mat, md.world, md.normals, shadows, variants=v_)
        return interp(vcol)
    pos = interp(md.world)
    if v_.is_textbook("shading.normals"):
        n = fr.normal if fr.normal is not None else normalize(interp(md.normals))  # "... should normalize"
    else:
        n = v_.fn("shading.normals")(interp(md.normals), _safe_face_normals(md.world, vidx))
    if mat.bump is not None or mat.normal_map is not None:
        n = detail_normal(mesh, md.world, vidx, fr.uv, n, face)
    if mat.solid is not None:
        mat = _with_kd(mat, solid_kd(mat, pos))  # multiplies k_d, as an image texture does
    occ = None
    if mat.ao is not None:
        occ = tx.sample_bilinear(mat.ao.image[..., 0], fr.uv[:, 0], fr.uv[:, 1], mat.ao.wrap)
    color = blinn_phong(scene, mat, pos, n, shadows, occ, v_)
    if mat.environment is not None:
        color = color + reflection(scene, mat, pos, n, v_)
    return color
