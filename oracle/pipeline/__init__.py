"""The oracle renderer: Scene -> Frame, as public stages, building only the passes the scene needs.

The course notes' rasterization pipeline, one module per stage, each handing a typed
record (:mod:`oracle.pipeline.records`) to the next:

1. :mod:`~oracle.pipeline.setup`: model, view, projection ("MVP"); per-vertex world
   position, normal, eye-space z (``Vertices``).
2. :mod:`~oracle.pipeline.clipping`: homogeneous clipping against the near plane and a
   guard band, before the divide, only when a triangle needs it (``Primitives``).
3. :mod:`~oracle.pipeline.rasterization`: perspective divide, viewport ("Screen"),
   snapping and exact coverage of every sample (:mod:`oracle.raster`), and the z-buffer
   test per sample with depth linear in screen space (OpenGL 4.6 section 14.6.1).
   Snapping decides coverage only: depth and attributes use the exact triangle (``Raster``).
4. :mod:`~oracle.pipeline.interpolation`: one shading evaluation per (pixel, triangle)
   for MSAA at the pixel center, or per sample otherwise; perspective-correct
   barycentrics and uv derivatives (``SurfacePoints``, ``Fragments``).
5. :mod:`~oracle.pipeline.shading` (Blinn-Phong, shading frequency), with
   :mod:`~oracle.pipeline.texturing` (sampler, LOD, mip pyramids built only when a pixel
   is minified with a mipmapping filter: ``mip_pyramid:NAME``),
   :mod:`~oracle.pipeline.shadows` (``shadow_map:K:SIZE`` or ``shadow_ray:K``, only for
   shadow-casting lights) and :mod:`~oracle.pipeline.environment` (environment maps,
   bump and normal maps).
6. :mod:`~oracle.pipeline.resolve`: the average of a pixel's samples (only with more than
   one), or ``analytic_coverage`` for ``samples = "analytic"``.
7. :mod:`~oracle.pipeline.output`: the frame's encoding (linear float32).

``Frame.passes`` lists what was built and ``Frame.work`` what it cost, so a test can show
that a scene without a feature pays nothing for it. Every replaceable formula is a slot
of :mod:`oracle.pipeline.variants`: ``render(scene, variant={"shading.specular": "phong"})``
renders with one formula changed (docs/PIPELINE.md lists them); the default is the textbook.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from oracle.pipeline import output as _output  # noqa: F401  (registers its variants)
from oracle.pipeline.clipping import clip, clip_planes, guard_band_px
from oracle.pipeline.environment import detail_normal, reflection
from oracle.pipeline.interpolation import fragments, surface_points, texture_coords
from oracle.pipeline.rasterization import (
    fixed_offsets,
    rasterize,
    sample_depth,
    sample_depth_batch,
    screen_barycentric,
    zbuffer,
    zbuffer_literal,
)
from oracle.pipeline.records import Fragments, Primitives, Raster, SurfacePoints, Vertices
from oracle.pipeline.resolve import analytic
from oracle.pipeline.setup import setup, world_triangles
from oracle.pipeline.shading import blinn_phong, shade_mesh
from oracle.pipeline.shadows import Shadows
from oracle.pipeline.texturing import TextureSampler
from oracle.pipeline.variants import Variant, Variants, as_variants, catalog, registry
from oracle.raster import parse_samples
from oracle.scene import Frame, Scene
from oracle.texture import mip_level
from oracle.vector import normalize

#: The fast and literal depth formulas under their former names (the sweep's depth ladder uses them).
_sample_depth, _sample_depth_batch = sample_depth, sample_depth_batch

__all__ = [
    "Fragments", "Primitives", "Raster", "Shadows", "SurfacePoints", "TextureSampler", "Variant", "Variants",
    "Vertices", "blinn_phong", "catalog", "clip", "clip_planes", "detail_normal", "guard_band_px", "rasterize",
    "reflection", "registry", "render", "sample_depth", "sample_depth_batch", "screen_barycentric", "setup",
    "shade_mesh", "zbuffer", "zbuffer_literal",
]


def render(scene: Scene, variants: Variants | None = None, variant: Mapping[str, Any] | None = None) -> Frame:
    """Render a scene with the oracle: set-up, clipping, rasterization with the z-buffer,
    interpolation, shading, resolve and output encoding (see the module docstring).

    ``variants`` (a :class:`Variants`) or ``variant`` (the same as a mapping,
    ``{"slot": "name"}``) replace one or more stages' formulas; the default is the textbook."""
    v = as_variants(variants, variant)
    passes: list[str] = ["setup"]
    work: dict[str, int] = {}
    w_px, h_px = scene.width, scene.height
    kind, _ = parse_samples(scene.samples)
    offs = fixed_offsets(scene, v)
    n_s = len(offs)
    meshdata, clips = setup(scene, scene.camera.view(), scene.camera.projection(scene.aspect),
                            all_normals=not v.is_textbook("shading.frequency"))
    prims = clip(scene, clips, passes, v)
    passes.append("raster")
    ras = rasterize(scene, prims, offs, v)
    work["samples"] = h_px * w_px * n_s

    color = np.broadcast_to(scene.background, (h_px, w_px, n_s, 3)).copy()
    eye_depth = np.full((h_px, w_px, n_s), np.inf)
    u_aov: dict[str, NDArray] = {}  # per shading evaluation; NaN (or -1) where not defined
    pts = None
    if (ras.prim >= 0).any():
        passes.append("shade")
        pts = surface_points(scene, ras, prims, offs, v)
        color[pts.rr, pts.cc, pts.ss], eye_depth[pts.rr, pts.cc, pts.ss] = _shade(
            scene, meshdata, prims, ras, pts, v, u_aov, passes, work)

    if n_s > 1:
        passes.append("resolve")
        work["resolved_samples"] = h_px * w_px * n_s
    out_color = v.fn("resolve.average")(color)
    nearest = np.argmin(ras.zbuf, axis=2)
    out_depth = v.fn("resolve.depth")(eye_depth, ras.zbuf, scene.camera.far)
    aovs = {"mask": (ras.prim >= 0).mean(axis=2).astype(np.float32)}
    if kind == "analytic":
        out_color, aovs["mask"] = analytic(scene, ras.screen, prims, passes, work)
    if pts is not None:
        aovs.update(_nearest_aovs(u_aov, pts, nearest, h_px, w_px, n_s))
    if "face_id" in aovs:
        aovs["face_id"] = np.where(np.isnan(aovs["face_id"]), -1, aovs["face_id"]).astype(np.int64)
    out_color = v.fn("output.quantize")(v.fn("output.encoding")(out_color))
    with np.errstate(over="ignore" if v else "warn"):  # a variant's colors may exceed float32 (then inf)
        color32 = out_color.astype(np.float32)
    return Frame(color=color32, depth=out_depth.astype(np.float32), aovs=aovs, passes=passes, work=work)


def _shade(scene: Scene, meshdata: list[Vertices], prims: Primitives, ras: Raster, pts: SurfacePoints,
           v: Variants, u_aov: dict[str, NDArray], passes: list[str],
           work: dict[str, int]) -> tuple[NDArray, NDArray]:
    """Color and eye depth of every covered sample, mesh by mesh; fills the per-evaluation AOVs."""
    u_pid = pts.pid
    n_u = len(u_pid)
    u_col = np.zeros((n_u, 3))
    u_depth = np.zeros(n_u)
    offsets = np.cumsum([0] + [len(m.indices) for m in scene.meshes])
    u_aov["face_id"] = (offsets[prims.mesh[u_pid]] + prims.face[u_pid])[:, None].astype(np.float64)
    u_aov["bary"] = pts.bary
    work["shaded"] = n_u
    sampler = TextureSampler(passes, work, v)
    shadows = None
    if any(light.shadow is not None for light in scene.lights):
        shadows = Shadows(scene, world_triangles(scene, meshdata), passes, work, v)
    for m, mesh in enumerate(scene.meshes):
        sel = np.nonzero(prims.mesh[u_pid] == m)[0]
        if not len(sel):
            continue
        if len(sel) == n_u:  # one mesh has every evaluation: views, not gathered copies
            sel = slice(None)
        frs = fragments(pts, ras, prims, sel, v)
        if mesh.material.needs_uvs:
            texture_coords(mesh, frs)
            _put(u_aov, "uv", sel, frs.uv, n_u)
            _put(u_aov, "duv", sel, frs.duv, n_u)
            tex = mesh.material.texture
            if tex is not None:
                size = np.array(tex.image.shape[1::-1] * 2, dtype=np.float64)
                d = frs.duv * size  # in texels: du/dx, dv/dx, du/dy, dv/dy
                _put(u_aov, "lod", sel, mip_level(d[:, 0], d[:, 1], d[:, 2], d[:, 3], tex.lod_bias)[:, None], n_u)
        if meshdata[m].normals is not None:  # the AOV is the shading normal before bump/normal maps
            frs.normal = normalize(np.einsum("ni,nik->nk", pts.bary[sel], meshdata[m].normals[mesh.indices[frs.face]]))
            _put(u_aov, "normal", sel, frs.normal, n_u)
        u_col[sel] = shade_mesh(scene, mesh, meshdata[m], frs, sampler, shadows, v)
        u_depth[sel] = -np.einsum("ni,ni->n", pts.bary_depth[sel], meshdata[m].eye_z[mesh.indices[frs.face]])
    return u_col[pts.inv], u_depth[pts.inv]


def _nearest_aovs(u_aov: dict[str, NDArray], pts: SurfacePoints, nearest: NDArray, h_px: int, w_px: int,
                  n_s: int) -> dict[str, NDArray]:
    """Per-pixel AOVs of the nearest sample: face_id (-1 background), bary, normal, uv, duv, lod."""
    out = {}
    rr, cc, ss, inv = pts.rr, pts.cc, pts.ss, pts.inv
    for name, vals in u_aov.items():
        if n_s == 1:  # the nearest sample is the only one: write per pixel
            near = np.full((h_px, w_px, vals.shape[1]), np.nan)
            near[rr, cc] = vals[inv]
        else:
            per_sample = np.full((h_px, w_px, n_s, vals.shape[1]), np.nan)
            per_sample[rr, cc, ss] = vals[inv]
            near = np.take_along_axis(per_sample, nearest[..., None, None], axis=2)[:, :, 0]
        out[name] = near[..., 0] if vals.shape[1] == 1 else near
    return out


def _put(aovs: dict[str, NDArray], name: str, sel, values: NDArray, n: int) -> None:
    """Write one mesh's values of an AOV into the per-evaluation array (NaN elsewhere)."""
    if name not in aovs:
        aovs[name] = np.full((n, values.shape[1]), np.nan)
    aovs[name][sel] = values
