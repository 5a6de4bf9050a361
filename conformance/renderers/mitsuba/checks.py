"""Refusals of the Mitsuba adapter: scenes it cannot render as the oracle defines them.

Each is a ``ValueError`` naming the scene, mesh, light or texture and what Mitsuba (or
the chosen integrator) lacks: shadow maps, analytic coverage, MSAA or environment
reflections without the unshadowed integrator, Gouraud with shadowed lights, solid
textures, cube maps, mipmapped or bicubic textures, ``clamp_to_border``.
"""

from __future__ import annotations

from conformance.renderers.mitsuba.geometry import reflects
from conformance.renderers.mitsuba.textures import FILTER_TYPES, WRAP_MODES
from oracle.raster import parse_samples
from oracle.scene import Scene


def check(scene: Scene, integrator: str) -> None:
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
            if detail is not None and detail.wrap not in WRAP_MODES:
                raise ValueError(f"texture {detail.name!r}: wrap {detail.wrap!r} has no Mitsuba counterpart "
                                 f"(bitmap wraps: {', '.join(WRAP_MODES)})")
        if reflects(m):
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
        if tex.mag_filter not in FILTER_TYPES:
            raise ValueError(f"texture {tex.name!r}: mag_filter {tex.mag_filter!r} is not supported by the "
                             "mitsuba adapter (bitmap has nearest and bilinear only)")
        if tex.wrap not in WRAP_MODES:
            raise ValueError(f"texture {tex.name!r}: wrap {tex.wrap!r} has no Mitsuba counterpart "
                             f"(bitmap wraps: {', '.join(WRAP_MODES)})")
