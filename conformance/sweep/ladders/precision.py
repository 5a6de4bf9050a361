"""Precision ladders: float32 against float64, measured in the sweep process.

- Shading (family ``sphere_blinn_phong``): the Blinn-Phong formula on the fragments of
  sphere_blinn_phong at 512^2, in float64 by the oracle (:func:`oracle.shading.blinn_phong`)
  and in float32 and float64 by one formula (:func:`blinn_phong`), scored by the maximum
  absolute difference from the oracle; the floor is the rounding of the oracle's result to
  the float32 a Frame stores.
- Raster (families ``fp_<scene>`` on the hard cases slivers_point, far_from_origin,
  fan_shared_edges, z_fighting_near_far, sphere_blinn_phong): the oracle's raster (snapped
  fixed-point coverage, depth on the exact triangle, as :func:`oracle.pipeline.render`)
  against float64 and float32 pipelines (transforms, :func:`oracle.raster.rasterize_float`
  edge functions with the top-left or the inclusive rule, barycentric depth interpolation,
  z-buffer), scored by pixels whose visible triangle differs, split into those the depth
  test decided and those coverage decided (:func:`raster_precision_points`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from conformance.scene import SceneFile
from conformance.sweep.common import MIN_REPEATS, SweepError, stats, timed
from conformance.sweep.registry import Family, Ladder, register
from oracle import camera as cam
from oracle.scene import Scene
from oracle.shading import blinn_phong as _oracle_blinn_phong

#: The hard cases of the raster precision ladder (family "fp_<scene>").
PRECISION_SCENES = ("slivers_point", "far_from_origin", "fan_shared_edges", "z_fighting_near_far",
                    "sphere_blinn_phong")


def blinn_phong(pos: NDArray, n: NDArray, eye: NDArray, light_pos: NDArray, intensity: NDArray, ka: NDArray,
                kd: NDArray, ks: NDArray, p: float, ia: NDArray, dtype=np.float64) -> NDArray:
    """Blinn-Phong (course notes "Blinn-Phong reflectance model"), ``ka Ia + kd (I/r^2)
    max(0, n.l) + ks (I/r^2) max(0, n.h)^p``, h = normalize(v + l), with every array
    converted to ``dtype`` and every operation in it.

    The one place outside :func:`oracle.shading.blinn_phong` that writes the formula out,
    on purpose: the oracle computes in float64 only, and this ladder measures what the
    same arithmetic loses in float32, so it needs the formula in a chosen precision."""
    f = np.dtype(dtype).type
    pos, n, eye, lp = (np.asarray(x, dtype=dtype) for x in (pos, n, eye, light_pos))
    to_l = lp - pos
    r2 = np.sum(to_l * to_l, axis=-1)
    l = to_l / np.sqrt(r2)[:, None]
    v = eye - pos
    v = v / np.sqrt(np.sum(v * v, axis=-1))[:, None]
    h = v + l
    h = h / np.sqrt(np.sum(h * h, axis=-1))[:, None]
    e = np.asarray(intensity, dtype=dtype) / r2[:, None]
    ndl = np.maximum(f(0), np.sum(n * l, axis=-1))[:, None]
    ndh = np.maximum(f(0), np.sum(n * h, axis=-1))[:, None]
    return (np.asarray(ka, dtype) * np.asarray(ia, dtype) + np.asarray(kd, dtype) * e * ndl
            + np.asarray(ks, dtype) * e * ndh ** f(p))


def _oracle(pos, n, eye, light_pos, intensity, ka, kd, ks, p, ia) -> NDArray:
    return _oracle_blinn_phong(n, pos, eye, light_pos, intensity, ka, kd, ks, p, ia)


def sphere_fragments(scene: Scene, size: int = 512) -> tuple[NDArray, NDArray]:
    """Positions and unit normals where the camera's pixel-center rays hit the scene's
    first mesh's bounding sphere (the icosphere's exact sphere): (n, 3) each."""
    c = scene.camera
    inv = np.linalg.inv(c.projection(1.0) @ c.view())
    xs = (np.arange(size) + 0.5) / size * 2 - 1
    gx, gy = np.meshgrid(xs, -xs)
    ndc = np.stack([gx.ravel(), gy.ravel(), np.ones(gx.size), np.ones(gx.size)], axis=1)
    p = ndc @ inv.T
    d = p[:, :3] / p[:, 3:] - c.eye
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    mesh = scene.meshes[0]
    center = mesh.model[:3, 3]
    radius = float(np.max(np.linalg.norm(mesh.positions, axis=1)) * np.cbrt(abs(np.linalg.det(mesh.model[:3, :3]))))
    oc = c.eye - center
    b = d @ oc
    disc = b * b - (oc @ oc - radius * radius)
    hit = disc > 0
    t = -b[hit] - np.sqrt(disc[hit])
    pos = c.eye + t[:, None] * d[hit]
    return pos, (pos - center) / radius


def shading_precision_points(fam: str, sf: SceneFile, repeats: int = MIN_REPEATS, quick: bool = False,
                             settings: Sequence[str] | None = None, size: int = 512) -> tuple[list[dict], dict]:
    """The float32-vs-float64 ladder on the shading stage (see the module docstring)."""
    scene = sf.scene
    light = scene.lights[0]
    mat = scene.meshes[0].material
    pos, n = sphere_fragments(scene, size)
    args = (pos, n, scene.camera.eye, light.position, light.intensity, mat.ka, mat.kd, mat.ks, mat.shininess,
            scene.ambient)
    ref = _oracle(*args)
    floor = float(np.max(np.abs(ref.astype(np.float32).astype(np.float64) - ref)))
    variants = [("float64 oracle.shading", lambda: _oracle(*args)),
                ("float64 one formula", lambda: blinn_phong(*args, dtype=np.float64)),
                ("float32 one formula", lambda: blinn_phong(*args, dtype=np.float32))]
    pts = []
    for label, fn in variants:
        res, times = timed(fn, repeats)
        err = float(np.max(np.abs(np.asarray(res, np.float64) - ref)))
        pts.append({"ladder": "precision", "family": fam, "scene": sf.name,
                    "renderer": "oracle", "series": "oracle shading stage", "setting": label, "status": "ok",
                    **stats(times), "error": err, "metric": "max_abs_vs_float64", "floor": floor,
                    "extra": {"fragments": int(len(pos)), "image": f"{size}x{size}"}})
    info = {"reference": "oracle.shading in float64 on the sphere's pixel-center fragments",
            "floor_source": "max |float32(c) - c| of the float64 result: the Frame's own float32 storage",
            "note": "the oracle has no float32 mode: every oracle function converts inputs to float64"}
    return pts, info


#: (series, setting, dtype or None for the oracle's fixed point, top-left rule)
RASTER_VARIANTS = (("fixed point (oracle)", "snapped, integer edges", None, True),
                   ("float64", "top-left", np.float64, True), ("float64", "e >= 0", np.float64, False),
                   ("float32", "top-left", np.float32, True), ("float32", "e >= 0", np.float32, False))


def _screen(scene: Scene, dtype: Any) -> tuple[NDArray, NDArray]:
    """(T, 3, 2) window xy and (T, 3) window depth of every triangle, every operation in
    ``dtype``: world = M p, clip = (P V) world (separate matrices, as a vertex shader with a
    model and a view-projection uniform), the divide, the viewport (course notes "Screen") and
    ``d = (1 - z_ndc) / 2`` (:func:`oracle.camera.window_depth`)."""
    vp = cam.viewport(scene.width, scene.height).astype(dtype)
    pv = (scene.camera.projection(scene.aspect) @ scene.camera.view()).astype(dtype)
    xy, zw = [], []
    for m in scene.meshes:
        mm = m.model.astype(dtype)
        world = m.positions.astype(dtype) @ mm[:3, :3].T + mm[:3, 3]
        clip = world @ pv[:, :3].T + pv[:, 3]
        if np.any(clip[:, 3] <= 0):
            raise SweepError(f"{scene.name}: a vertex is behind the eye (this ladder does not clip)")
        ndc = clip[:, :3] / clip[:, 3:]
        scr = ndc[:, :2] * np.diag(vp)[:2] + vp[:2, 3]
        one, two = np.asarray(1, dtype), np.asarray(2, dtype)
        xy.append(scr[m.indices])
        zw.append(((one - ndc[:, 2]) / two)[m.indices])
    return np.concatenate(xy), np.concatenate(zw)


class Visibility(NamedTuple):
    """Point-sampled visibility up to the z-buffer, image rows top first: ``winner`` (H, W)
    triangle index (-1 = background), ``count`` (H, W) how many triangles cover the pixel
    center, ``depth`` (H, W) the winner's window depth (inf = background) and ``fragments``
    the covered (pixel, triangle) pairs as ``pixel * T + triangle`` (unsorted), T =
    ``triangles``."""

    winner: NDArray[np.int64]
    count: NDArray[np.int64]
    depth: NDArray[np.float64]
    fragments: NDArray[np.int64]
    triangles: int


def _resolve(tri: NDArray, x: NDArray, y: NDArray, z: NDArray, w: int, h: int, n_tri: int) -> Visibility:
    """The seed's z-buffer (``z < zbuffer``, smallest depth wins; ties to the first
    triangle, as drawing in order with a strict test), with the oracle's per-sample depth
    clip (:func:`oracle.pipeline.zbuffer`: samples outside ``0 <= z <= 1`` are discarded).
    Coverage (``count``, ``fragments``) is the raster's, before the depth clip."""
    pix = (h - 1 - y) * w + x
    count = np.bincount(pix, minlength=w * h)
    frags = pix * n_tri + tri
    keep = (z >= 0.0) & (z <= 1.0)
    pix, tri, z = pix[keep], tri[keep], z[keep]
    order = np.lexsort((tri, z, pix))
    first = np.ones(len(order), bool)
    first[1:] = pix[order][1:] != pix[order][:-1]
    win = np.full(w * h, -1, np.int64)
    dep = np.full(w * h, np.inf)
    sel = order[first]
    win[pix[sel]] = tri[sel]
    dep[pix[sel]] = z[sel]
    return Visibility(win.reshape(h, w), count.reshape(h, w), dep.reshape(h, w), frags, n_tri)


def raster_visibility(scene: Scene, dtype: Any = None, top_left: bool = True) -> Visibility:
    """Point-sampled visibility of a scene up to the z-buffer (:class:`Visibility`).

    ``dtype=None`` is the oracle's own raster and depth rule (:func:`oracle.pipeline.render`):
    float64 transforms, vertices snapped to 8 subpixel bits and integer edge functions
    (:func:`oracle.raster.rasterize_batch`) for coverage only, and the window depth
    interpolated on the *unsnapped* window positions at the sample
    (``oracle.pipeline._sample_depth_batch``, the arithmetic of
    :func:`oracle.pipeline.zbuffer`; tested equal to it). A float dtype does everything in
    it: transforms (:func:`_screen`), edge functions without snapping
    (:func:`oracle.raster.rasterize_float`), barycentrics and the screen-linear depth
    interpolation (:func:`oracle.interpolate.interpolate`). Both start from the same
    float64 window positions (:func:`_screen`) when ``dtype`` is float64, so a float64
    point differs from the reference by coverage (snapping to 1/256 px, which float64 does
    not do) and by float64 rounding in the depth, nothing else.
    """
    from oracle.interpolate import interpolate
    from oracle.pipeline import _sample_depth_batch
    from oracle.raster import offsets_to_fixed, rasterize_batch, rasterize_float, sample_offsets, snap

    w, h = scene.width, scene.height
    if dtype is None:
        xy, zw = _screen(scene, np.float64)
        offs = offsets_to_fixed(sample_offsets("point"))
        one = float(1 << 8)
        f = rasterize_batch(snap(xy), w, h, offs, top_left=top_left)
        # the pipeline's depth: barycentrics of the exact triangle (winding-independent)
        z = _sample_depth_batch(xy, zw, f.tri, f.x + offs[f.s, 0] / one, f.y + offs[f.s, 1] / one)
    else:
        xy, zw = _screen(scene, dtype)
        f = rasterize_float(xy, w, h, dtype, top_left=top_left)
        zw = zw.copy()
        zw[f.swapped] = zw[f.swapped][:, [0, 2, 1]]  # the rasterized vertex order
        z = interpolate(f.barycentric, zw[f.tri][..., None], dtype=dtype)[:, 0]
    return _resolve(f.tri, f.x, f.y, np.asarray(z, dtype=np.float64), w, h, len(xy))


def visibility_differences(ref: Visibility, var: Visibility) -> dict[str, int]:
    """Why the visible triangle differs from the reference, pixel by pixel.

    ``depth_decided_px``: both rasters cover the pixel with both the reference's winner and
    the variant's, so the depth test alone chose differently (the depth arithmetic: the
    reference evaluates the same formula on the same unsnapped positions). ``coverage_decided_px``:
    the rest, where one winner (or the background) is not covered in the other raster: the
    outline or a shared edge moved (snapping, the edge rule, float edge functions or float
    transforms)."""
    if ref.triangles != var.triangles or ref.winner.shape != var.winner.shape:
        raise ValueError("visibility_differences: the two rasters are of different scenes")
    t = ref.triangles
    rw, vw = ref.winner.ravel(), var.winner.ravel()
    pix = np.nonzero(rw != vw)[0]
    a, b = rw[pix], vw[pix]

    def covers(frags: NDArray, tri: NDArray) -> NDArray[np.bool_]:
        return (tri >= 0) & np.isin(pix * t + tri, frags)

    both = covers(ref.fragments, a) & covers(ref.fragments, b) & covers(var.fragments, a) & covers(var.fragments, b)
    return {"depth_decided_px": int(np.count_nonzero(both)), "coverage_decided_px": int(np.count_nonzero(~both))}


def raster_precision_points(fam: str, sf: SceneFile, repeats: int = MIN_REPEATS, quick: bool = False,
                            settings: Sequence[str] | None = None) -> tuple[list[dict], dict]:
    """float32 vs float64 vs the oracle's fixed point, in raster and depth, on a hard case:
    each variant of :data:`RASTER_VARIANTS` timed (transform, raster, depth interpolation and
    z-buffer, in this process) and scored by the pixels whose visible triangle (or
    background) differs from the reference, the oracle's raster (``raster_visibility(scene)``:
    snapped coverage, depth on the exact triangle, as :func:`oracle.pipeline.render`).

    What a point measures: the fixed-point point is the reference itself (0 px; its time).
    The reference's depth is the float variants' formula on the same float64 window
    positions, so a difference has one of two causes, split in ``extra``
    (:func:`visibility_differences`): ``depth_decided_px``, the depth test chose differently
    between two triangles both rasters cover there (float rounding of the depth: 0 expected
    in float64, whose depth differs from the reference's by rounding only, see
    ``depth_max_rel``), and ``coverage_decided_px``, a winner not covered in the other
    raster. Coverage is a separate effect from precision: the float rasters do not snap,
    so float64 top-left's coverage differences are the oracle's 1/256 px snapping alone,
    ``e >= 0`` adds the edge rule (shared edges covered twice), and float32 adds float32
    transforms and edge functions on top of both. Also in ``extra``: uncovered pixels (the
    fixed point covers them, no triangle does here), double hits (covered more often than
    by the fixed point), pixels whose covered / uncovered state differs, and the largest
    relative depth difference where both pick the same triangle."""
    scene = sf.scene
    ref = raster_visibility(scene)
    pts = []
    for series, setting, dtype, tl in RASTER_VARIANTS:
        var, times = timed(lambda dtype=dtype, tl=tl: raster_visibility(scene, dtype, tl), repeats)
        same = (var.winner == ref.winner) & (var.winner >= 0)
        rel = np.abs(var.depth[same] - ref.depth[same]) / np.abs(ref.depth[same])
        extra = {"uncovered_px": int(np.count_nonzero((ref.count > 0) & (var.count == 0))),
                 "double_hit_px": int(np.count_nonzero(var.count > ref.count)),
                 "coverage_diff_px": int(np.count_nonzero((var.count > 0) != (ref.count > 0))),
                 **visibility_differences(ref, var),
                 "depth_max_rel": float(rel.max()) if rel.size else 0.0,
                 "triangles": ref.triangles}
        pts.append({"ladder": "precision", "family": fam, "scene": sf.name, "renderer": "oracle",
                    "series": series, "setting": setting, "status": "ok", **stats(times),
                    "error": float(np.count_nonzero(var.winner != ref.winner)), "metric": "misclassified_px",
                    "floor": 0.0, "extra": extra})
    info = {"reference": "the oracle's raster: float64 transforms, 8-bit snapping and integer edge functions "
                         "(top-left rule) for coverage, depth interpolated on the unsnapped triangle "
                         "(oracle.pipeline's depth rule)",
            "floor_source": "0 px: the fixed-point raster against itself",
            "scoring": "extra.depth_decided_px: float depth rounding; extra.coverage_decided_px: snapping "
                       "(float64 top-left), plus the edge rule (e >= 0), plus float32 transforms and edges",
            "timing": "transform + raster + depth interpolation + z-buffer, in the sweep process",
            "image": f"{scene.width}x{scene.height}"}
    return pts, info


@register
class PrecisionLadder(Ladder):
    name = "precision"
    in_process = True

    def families(self) -> list[Family]:
        return [Family("sphere_blinn_phong", self.name, ("sphere_blinn_phong",), "sphere_blinn_phong",
                       points=shading_precision_points),
                *(Family(f"fp_{n}", self.name, (n,), n, points=raster_precision_points) for n in PRECISION_SCENES)]
