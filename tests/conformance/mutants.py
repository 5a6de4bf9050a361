"""Mutant renderers: the oracle with ONE deliberate bug each, to measure the suite itself.

A conformance suite is only as good as the bugs it catches. Most classes here are the
oracle (:func:`oracle.pipeline.render`) with one named variant of one stage's formula
(:class:`VariantMutant`: ``render(scene, variant={slot: name})``, docs/PIPELINE.md); the
bugs that live before the pipeline (the Rodrigues sign and the CSG union in scene
loading, a transposed view matrix) rebuild the scene or patch the one oracle function
for the duration of ``render()``. ``tests/conformance/test_mutants.py`` runs them through
:func:`conformance.runner.run` on the canonical scenes that should catch them, asserts
the verdict ``fail`` and that :func:`conformance.judging.attribution.attribute` names the stage
the bug is in, and prints the suite's detection rate.

Each mutant's ``name`` is ``"oracle"``: the scene checks that apply to it are the
oracle's own (the strictest, most of them exact), so a miss means the suite could not
catch this bug in the oracle itself. Its ``capabilities`` are the oracle's:
:class:`conformance.renderers.oracle_renderer.OracleRenderer`'s, plus anything a canonical
scene requires (the oracle rendered every golden), so that no mutant is ``n/a`` anywhere.

Loaded by spec ``mutants:Name`` in the runner's worker processes (pytest puts this
folder on sys.path, and spawned workers inherit it).
"""

from __future__ import annotations

import contextlib
import dataclasses
import sys
from collections.abc import Iterator
from typing import ClassVar

import numpy as np

from conformance.renderers.base import Renderer
from conformance.renderers.oracle_renderer import OracleRenderer
from conformance.scene import SCENES_DIR, Check
from oracle.pipeline import render as oracle_render
from oracle.scene import Frame, Scene

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


def _scene_capabilities() -> frozenset[str]:
    caps: set[str] = set()
    for p in SCENES_DIR.glob("*.toml"):
        caps.update(tomllib.loads(p.read_text()).get("requires", []))
    return frozenset(caps)


#: What the oracle can draw: its adapter's declared set plus every capability a canonical
#: scene requires (each canonical scene's golden is an oracle render).
ORACLE_CAPABILITIES = OracleRenderer.capabilities | _scene_capabilities()


@contextlib.contextmanager
def patched(obj: object, attr: str, value: object) -> Iterator[None]:
    """Set ``obj.attr = value`` for the block, and restore the original after (always)."""
    old = getattr(obj, attr)
    setattr(obj, attr, value)
    try:
        yield
    finally:
        setattr(obj, attr, old)


class Mutant(Renderer):
    """The oracle with one bug; subclasses set ``bug``, ``stage``, ``catches``, ``patch``."""

    name: ClassVar[str] = "oracle"
    capabilities: ClassVar[frozenset[str]] = ORACLE_CAPABILITIES
    #: The oracle's declaration (its vertex transform is float64), so judged and attributed as the oracle.
    conventions: ClassVar[dict[str, str]] = dict(OracleRenderer.conventions or {})
    #: What is wrong, in one sentence.
    bug: ClassVar[str] = ""
    #: The pipeline stage :func:`conformance.judging.attribution.attribute` must name.
    stage: ClassVar[str] = ""
    #: Canonical scenes that should fail this mutant (the test runs these).
    catches: ClassVar[tuple[str, ...]] = ()
    #: Why no canonical scene catches it yet, when that is so (a hole in the suite).
    hole: ClassVar[str] = ""
    #: Scenes of PROPOSED_SCENES that would catch it (when no canonical scene can).
    proposed: ClassVar[tuple[str, ...]] = ()

    def info(self) -> dict[str, str]:
        return {"config": f"mutant {type(self).__name__}: {self.bug}"}

    def patch(self, scene: Scene) -> contextlib.AbstractContextManager:
        return contextlib.nullcontext()

    def scene_for(self, scene: Scene) -> Scene:
        return scene

    def render(self, scene: Scene) -> Frame:
        with self.patch(scene):
            return oracle_render(self.scene_for(scene))


class VariantMutant(Mutant):
    """The oracle rendered with one named variant of one pipeline stage
    (:mod:`oracle.pipeline.variants`): ``variant`` maps the slot to the variant's name."""

    variant: ClassVar[dict[str, str]] = {}

    def render(self, scene: Scene) -> Frame:
        return oracle_render(scene, variant=self.variant)


class Clean(Mutant):
    """No bug at all: the control (must pass every scene the mutants are run on)."""

    bug = "none (the unmodified oracle)"


# ------------------------------------------------------------------------------ coverage
class PixelCorner(VariantMutant):
    """Samples at the pixel's lower-left corner (x, y) instead of its center (x+1/2, y+1/2)."""

    bug = "samples at the pixel corner instead of the pixel center"
    stage = "coverage"
    catches = ('triangle_coverage',)
    variant = {"raster.sample_positions": "corner"}


class NoTopLeftRule(VariantMutant):
    """Edges inclusive: a sample exactly on an edge belongs to every triangle sharing it."""

    bug = "no top-left fill rule (edges inclusive)"
    stage = "coverage"
    catches = ('transform_composition_2d', 'siemens_star_point')
    variant = {"raster.fill_rule": "inclusive"}


class MsaaAtCenter(VariantMutant):
    """MSAA with every sample at the pixel center (no sample pattern: no antialiasing)."""

    bug = "MSAA samples all at the pixel center instead of the standard pattern"
    stage = "coverage"
    catches = ('jaggies_msaa4',)
    variant = {"raster.sample_positions": "center"}


# ------------------------------------------------------------------------------ geometry
class RodriguesSign(Mutant):
    """Axis-angle rotations turn the wrong way: R(axis, -angle) (a sign error in the
    cross-product term of Rodrigues' formula). The scene's model matrices are rebuilt
    from its file with the buggy rotation (render() gets the Scene, whose matrices are
    already built, so the file is looked up by the scene's name)."""

    bug = "Rodrigues rotation with the wrong sign (rotates by -angle)"
    stage = "geometry"
    catches = ("mvp_cube_perspective",)

    def scene_for(self, scene):
        import conformance.scene as cs

        orig = cs.rodrigues
        with patched(cs, "rodrigues", lambda axis, angle: orig(axis, -angle)):
            buggy = cs.load_scene(scene.name).scene
        meshes = tuple(dataclasses.replace(m, model=b.model) for m, b in zip(scene.meshes, buggy.meshes, strict=True))
        return dataclasses.replace(scene, meshes=meshes)


class ViewRotationTransposed(Mutant):
    """The view matrix's rotation block transposed (the camera basis u, v, w written as
    columns instead of rows: the camera-to-world rotation used as world-to-camera)."""

    bug = "view matrix rotation transposed (camera basis as columns instead of rows)"
    stage = "geometry"
    catches = ("cube_depth",)

    def patch(self, scene):
        import oracle.camera as cam

        orig = cam.look_at

        def look_at(eye, target, up):
            m = orig(eye, target, up).copy()
            m[:3, :3] = m[:3, :3].T.copy()
            return m

        return patched(cam, "look_at", look_at)


class SdfUnionMax(Mutant):
    """CSG union as max(a, b) (which is the intersection) instead of min(a, b); implicit
    surfaces are meshed when the scene loads, so the scene file is re-meshed with it."""

    bug = "CSG union computed as max instead of min"
    stage = "geometry"
    catches = ("csg_union",)

    def scene_for(self, scene):
        import conformance.scene as cs
        import oracle.implicit as imp

        with patched(imp, "csg_union", lambda a, b, *, return_operand=False: np.maximum(a, b)):
            buggy = cs.load_scene(scene.name).scene
        return dataclasses.replace(scene, meshes=buggy.meshes)


class NoNearClip(VariantMutant):
    """Triangles crossing the near plane are dropped instead of clipped."""

    bug = "triangles crossing the near plane dropped instead of clipped"
    stage = "geometry"
    catches = ('near_plane_crossing',)
    variant = {"clipping.triangle": "drop"}


class ClipFirstPieceOnly(VariantMutant):
    """A triangle clipped to a quadrilateral keeps only the first triangle of its fan."""

    bug = "clipped polygon fanned into one triangle only"
    stage = "geometry"
    catches = ('near_plane_crossing',)
    variant = {"clipping.triangle": "first_piece"}


class ClipReversedPosition(VariantMutant):
    """Clip-made vertices placed with the intersection parameter from the wrong endpoint."""

    bug = "clip-made vertices placed from the wrong endpoint (t and 1 - t swapped)"
    stage = "geometry"
    catches = ('near_plane_crossing',)
    variant = {"clipping.triangle": "reversed_position"}


# --------------------------------------------------------------------------------- depth
class DepthGreater(VariantMutant):
    """Depth test GREATER instead of LESS: the farthest surface wins."""

    bug = "inverted depth test (GREATER instead of LESS)"
    stage = "depth"
    catches = ('zbuffer_interpenetrating', 'cube_depth')
    variant = {"depth.test": "greater"}


class DepthUnorm16(VariantMutant):
    """A 16-bit depth buffer: window depths closer than 1/65535 tie (z-fighting)."""

    bug = "16-bit depth buffer"
    stage = "depth"
    catches = ("z_fighting_near_far",)
    variant = {"depth.format": "unorm16"}


class DepthAtPixelCenter(VariantMutant):
    """Under MSAA, depth evaluated once at the pixel center for every sample."""

    bug = "MSAA depth at the pixel center instead of per sample"
    stage = "depth"
    catches = ("zbuffer_interpenetrating_msaa4",)
    variant = {"depth.msaa_position": "pixel_center"}


# ------------------------------------------------------------------------- interpolation
class AffineInterpolation(VariantMutant):
    """Attributes interpolated affinely in screen space instead of perspective-correctly
    (the divide by w skipped: the same as w = 1 at every vertex). Depth stays the
    z-buffer's, which this bug does not touch."""

    bug = "affine (screen-space) attribute interpolation instead of perspective-correct"
    stage = "interpolation"
    catches = ('perspective_correct_colors', 'texture_perspective_correct')
    variant = {"interpolation.perspective": "affine"}


class PerspectiveByW(VariantMutant):
    """Perspective correction with w instead of 1/w: weights l_i w_i / sum(l_j w_j)."""

    bug = "perspective correction by w instead of 1/w"
    stage = "interpolation"
    catches = ('perspective_correct_colors',)
    variant = {"interpolation.perspective": "divide_by_w"}


class PermutedBarycentrics(VariantMutant):
    """Barycentric weights applied to the wrong vertices (cycled by one)."""

    bug = "barycentric weights cycled between the vertices"
    stage = "interpolation"
    catches = ('barycentric_colors',)
    variant = {"interpolation.perspective": "permuted"}


class ClipReversedWeights(VariantMutant):
    """The attributes of vertices made by clipping interpolated the wrong way along their edge."""

    bug = "clip-made vertices' attributes interpolated from the wrong endpoint (t and 1 - t swapped)"
    stage = "interpolation"
    catches = ('near_plane_crossing',)
    variant = {"interpolation.clipped": "reversed"}


# ------------------------------------------------------------------------------- shading
class PhongReflection(VariantMutant):
    """Phong's (r . v)^p instead of Blinn-Phong's (n . h)^p for the specular lobe."""

    bug = "reflection vector instead of half vector (Phong instead of Blinn-Phong)"
    stage = "shading"
    catches = ('sphere_blinn_phong', 'blinn_phong_specular_exponents')
    variant = {"shading.specular": "phong"}


class NoFalloff(VariantMutant):
    """Point and spot lights deliver I instead of I / r^2."""

    bug = "missing 1/r^2 falloff"
    stage = "shading"
    catches = ('light_falloff',)
    variant = {"lights.incident": "falloff:0"}


class FlatNormals(VariantMutant):
    """Per-pixel lighting with the face's geometric normal instead of the interpolated
    vertex normals (coverage is untouched)."""

    bug = "face normals instead of interpolated vertex normals"
    stage = "shading"
    catches = ('shading_phong',)
    variant = {"shading.normals": "face"}


class NoSpecularGate(VariantMutant):
    """The specular term is not gated by n . l > 0 even where a material asks for it."""

    bug = "specular_gate ignored (specular light on surfaces facing away from the light)"
    stage = "shading"
    catches = ('blinn_phong_specular_gate',)
    variant = {"shading.gate": "off"}


class UnnormalizedHalfVector(VariantMutant):
    """The half vector not normalized: (n . (v + l))^p."""

    bug = "unnormalized half vector"
    stage = "shading"
    catches = ('sphere_blinn_phong',)
    variant = {"shading.specular": "unnormalized_half"}


class UnclampedLambert(VariantMutant):
    """The Lambert term n . l not clamped at 0: lights darken surfaces facing away."""

    bug = "unclamped Lambert term"
    stage = "shading"
    catches = ('sphere_blinn_phong',)
    variant = {"shading.diffuse": "unclamped"}


class LightLeftOut(VariantMutant):
    """The second light of the scene not evaluated (an off-by-one in the light loop)."""

    bug = "a light left out (the light loop stops one short)"
    stage = "shading"
    catches = ('multiple_lights',)
    variant = {"lights.count": "missing:1"}


class GouraudLitPerFragment(VariantMutant):
    """Gouraud materials lit per fragment (normals interpolated) instead of per vertex."""

    bug = "per-fragment lighting for a Gouraud material"
    stage = "shading"
    catches = ('shading_gouraud',)
    variant = {"shading.frequency": "phong"}


class ReversedDirectionalLight(VariantMutant):
    """A directional light's direction taken as pointing toward the light."""

    bug = "directional light direction reversed"
    stage = "shading"
    catches = ('shadow_directional_map',)
    variant = {"lights.incident": "reversed_directional"}


class LinearFalloff(VariantMutant):
    """Point and spot lights falling off as I / r instead of I / r^2."""

    bug = "1/r falloff instead of 1/r^2"
    stage = "shading"
    catches = ('light_falloff',)
    variant = {"lights.incident": "falloff:1"}


# ------------------------------------------------------------------------------- texture
class LodBiasPlusOne(VariantMutant):
    """The level of detail one too coarse (lambda + 1: a factor-2 error in rho)."""

    bug = "mip level of detail off by one (lambda + 1)"
    stage = "texture"
    # zone_plate_trilinear would not do: its footprints are axis-aligned and isotropic, where
    # GL 4.6 8.14.1 allows rho up to m_u + m_v = 2 rho, so lambda + 1 is admissible there
    catches = ('texture_minification_trilinear', 'texture_grazing')
    variant = {"texturing.lod": "bias:1"}


class NoMipmaps(VariantMutant):
    """Mipmapped min filters sampled on level 0 only (min filter LINEAR / NEAREST)."""

    bug = "no mipmaps (minification samples the base level)"
    stage = "texture"
    catches = ('texture_minification_trilinear', 'zone_plate_trilinear')
    variant = {"texturing.mip_filter": "none"}


class TextureVFlip(VariantMutant):
    """Texture origin at the top-left (v not flipped): uv (0, 0) reads the image's top row."""

    bug = "texture v axis flipped (origin at the top-left instead of the bottom-left)"
    stage = "texture"
    catches = ('texture_magnification_nearest',)
    variant = {"texturing.coords": "v_flip"}


class NearestMagnification(VariantMutant):
    """Magnification always NEAREST, whatever the texture's mag filter."""

    bug = "magnification filter NEAREST instead of the texture's LINEAR"
    stage = "texture"
    catches = ('texture_magnification_bilinear',)
    variant = {"texturing.mag_filter": "nearest"}


class ClampWrap(VariantMutant):
    """Every texture wrapped CLAMP_TO_EDGE, whatever its wrap mode."""

    bug = "wrap mode clamp_to_edge instead of the texture's repeat"
    stage = "texture"
    catches = ('texture_tiling',)
    variant = {"texturing.wrap": "clamp_to_edge"}


class MipDecimation(VariantMutant):
    """The mip pyramid built by decimation instead of a box filter."""

    bug = "mip pyramid by decimation"
    stage = "texture"
    catches = ('texture_minification_trilinear',)
    variant = {"texturing.pyramid": "decimation"}


# --------------------------------------------------------------------------- environment
class MirroredCubeFace(VariantMutant):
    """The cube map's +x face mirrored left to right."""

    bug = "a mirrored cube-map face"
    stage = "environment"
    catches = ('envmap_cube_reflection',)
    variant = {"environment.cube": "mirrored_face"}


class LatlongAzimuthShift(VariantMutant):
    """The lat-long map's azimuth origin moved by 90 degrees."""

    bug = "lat-long azimuth origin shifted"
    stage = "environment"
    catches = ('envmap_latlong',)
    variant = {"environment.latlong": "azimuth_shift"}


class SphereMapWorldSpace(VariantMutant):
    """The sphere map indexed by the world-space reflection vector (the view rotation forgotten)."""

    bug = "sphere map looked up in world space instead of eye space"
    stage = "environment"
    catches = ('envmap_sphere_map',)
    variant = {"environment.sphere": "world_space"}


# -------------------------------------------------------------------------------- shadow
class ShadowNoBias(VariantMutant):
    """Shadow-map comparison without the depth bias (constant and slope both 0): acne."""

    bug = "shadow map compared without bias"
    stage = "shadow"
    catches = ('shadow_directional_map',)
    variant = {"shadows.bias": "none"}


class ShadowRayNoOffset(VariantMutant):
    """Shadow rays start on the surface (no offset): they hit their own triangle."""

    bug = "shadow rays without the self-intersection offset"
    stage = "shadow"
    catches = ('shadow_directional_exact',)
    variant = {"shadows.ray_offset": "none"}


class ShadowFovHalved(VariantMutant):
    """The spot light's shadow map with half its field of view: points outside it are lit."""

    bug = "shadow map with half the field of view"
    stage = "shadow"
    catches = ('shadow_spot_map',)
    variant = {"shadows.light_matrix": "fov_halved"}


class ShadowNoPcf(VariantMutant):
    """The light's PCF kernel ignored: one depth comparison per point (hard edges)."""

    bug = "PCF kernel ignored"
    stage = "shadow"
    catches = ('shadow_pcf',)
    variant = {"shadows.pcf": "none"}


# ------------------------------------------------------------------------------- resolve
class GammaResolveMsaa(VariantMutant):
    """MSAA samples resolved in gamma space: mean(c^2.2)^(1/2.2) instead of the linear mean."""

    bug = "MSAA resolve in gamma space"
    stage = "coverage"
    catches = ('jaggies_msaa4',)
    variant = {"resolve.average": "gamma"}


class GammaResolveSsaa(VariantMutant):
    """Supersamples resolved in gamma space."""

    bug = "SSAA resolve in gamma space"
    stage = "coverage"
    catches = ('jaggies_ssaa4',)
    variant = {"resolve.average": "gamma"}


class DepthResolveAverage(VariantMutant):
    """MSAA depth resolved by averaging the samples (uncovered ones as the far plane)."""

    bug = "MSAA depth resolved by averaging"
    stage = "depth"
    catches = ('sphere_msaa4',)
    variant = {"resolve.depth": "average"}


# -------------------------------------------------------------------------------- output
class SrgbOutput(VariantMutant):
    """The frame sRGB-encoded instead of linear."""

    bug = "sRGB-encoded output"
    stage = "output"
    catches = ('sphere_blinn_phong',)
    variant = {"output.encoding": "srgb"}


class Unorm8Output(VariantMutant):
    """The frame quantized to 8 bits."""

    bug = "8-bit output"
    stage = "output"
    catches = ('sphere_blinn_phong',)
    variant = {"output.quantize": "unorm8"}


class GammaOutput(VariantMutant):
    """The frame encoded with a pure power law c^(1/2.2) instead of linear."""

    bug = "gamma-encoded output (c^(1/2.2))"
    stage = "output"
    catches = ('sphere_blinn_phong',)
    variant = {"output.encoding": "gamma"}


#: Every mutant, in pipeline order (Clean, the control, is not one).
MUTANTS: tuple[type[Mutant], ...] = (
    PixelCorner, NoTopLeftRule, MsaaAtCenter,
    RodriguesSign, ViewRotationTransposed, SdfUnionMax, NoNearClip, ClipFirstPieceOnly, ClipReversedPosition,
    DepthGreater, DepthUnorm16, DepthAtPixelCenter,
    AffineInterpolation, PerspectiveByW, PermutedBarycentrics, ClipReversedWeights,
    PhongReflection, NoFalloff, FlatNormals, NoSpecularGate, UnnormalizedHalfVector, UnclampedLambert,
    LightLeftOut, GouraudLitPerFragment, ReversedDirectionalLight, LinearFalloff,
    LodBiasPlusOne, NoMipmaps, TextureVFlip, NearestMagnification, ClampWrap, MipDecimation,
    MirroredCubeFace, LatlongAzimuthShift, SphereMapWorldSpace,
    ShadowNoBias, ShadowRayNoOffset, ShadowFovHalved, ShadowNoPcf,
    GammaResolveMsaa, GammaResolveSsaa, DepthResolveAverage,
    SrgbOutput, Unorm8Output, GammaOutput,
)


_ORACLE_REGRESSION = ("the oracle against its own golden: bit-identical here (conformance golden verify); "
                      "0.999 as on the shading scenes")

#: Checks that would close the holes (test_mutants verifies that the clean oracle passes them
#: and the hole mutants fail them): scene -> checks to add to its file.
PROPOSED_CHECKS: dict[str, tuple[Check, ...]] = {
    "shadow_directional_map": (Check("ssim", 0.999, None, _ORACLE_REGRESSION, ("oracle",)),),
}

#: New scene files that would close holes no check on an existing scene can (name -> TOML).
PROPOSED_SCENES: dict[str, str] = {"blinn_phong_specular_gate": """\
# blinn_phong_specular_gate: a shiny sphere lit from behind, with the OpenGL specular gate.
topic = "Shading: Blinn-Phong specular term; the n.l > 0 gate (OpenGL 2.1 section 2.14.1)"
description = \"\"\"A shiny sphere lit from behind and above with a broad lobe (p = 4): without \\
the gate, max(0, n.h)^p stays positive past the terminator (n.l <= 0) and lights a rim the \\
light cannot reach; the material sets specular_gate = true, which zeroes it there.\"\"\"
requires = ["blinn_phong", "phong_shading", "perspective"]
ambient = [1.0, 1.0, 1.0]
background = [0.0, 0.0, 0.0]

[image]
width = 128
height = 128
samples = "point"

[camera]
type = "perspective"
eye = [0.0, 0.0, 3.2]
target = [0.0, 0.0, 0.0]
up = [0.0, 1.0, 0.0]
fov_y_deg = 45.0
near = 0.1
far = 50.0

[[lights]]
type = "point"
position = [-1.0, 2.0, -3.0]
intensity = [14.0, 14.0, 14.0]

[materials.gated]
type = "blinn_phong"
ka = [0.05, 0.05, 0.05]
kd = [0.5, 0.3, 0.2]
ks = [0.6, 0.6, 0.6]
shininess = 4.0
shading = "phong"
specular_gate = true

[[meshes]]
name = "sphere"
primitive = "icosphere"
subdivisions = 3
radius = 1.0
material = "gated"

[[checks]]
metric = "ssim"
min = 0.999
source = "the suite's structural bar for pyrender: SSIM >= 0.999 (docs/METRICS.md)"
renderers = ["oracle", "pyrender"]

[[checks]]
metric = "color_p99_abs"
max = 0.01
source = "the gate is exact: without it the rim past the terminator gets up to ks I/r^2 of specular"
renderers = ["*"]
"""}


def spec(cls: type[Mutant]) -> str:
    """The runner spec that loads a mutant class (``mutants:Name``)."""
    return f"mutants:{cls.__name__}"
