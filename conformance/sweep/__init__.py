"""Speed against error: quality ladders, each point timed and scored (``conformance sweep``).

Definitions: ``shared/notes/metrics.md``, "Speed against error". One polyline per renderer
(or per renderer and bias) over its quality ladder on log-log axes of time vs error, the
Pareto front highlighted and the metric floor drawn, plus equal-time (error at a fixed
budget) and equal-quality (time to reach a target) tables.

Ladders (each scene is changed programmatically with ``dataclasses.replace``; no files):

``coverage``
    jaggies / Siemens star / slivers with ``samples`` = point, msaa2..16, ssaa2/4/8 and
    analytic (exact area per pixel, the box-filtered limit), scored
    by AE (:func:`conformance.judging.metrics.aliasing_energy`, dB) against a band-limited
    reference: for flat-colored single-color scenes the exact area coverage of every
    triangle on an ``f``-times finer grid (:func:`exact_coverage`, the infinite-sample
    box integral of each fine pixel) downsampled with a Lanczos-3 kernel
    (:func:`lanczos_downsample`). metrics.md requires a reference that is not
    box-filtered (a box reference hides box aliasing) with >= 64 x 64 samples per pixel:
    the exact area is the limit of infinitely many samples, and the Lanczos-3 filter
    makes the reference band-limited; the fine grid's own 1/f-px box only scales the
    Lanczos MTF by sinc(f_c / f) (0.994 at Nyquist for f = 8). Other scenes fall back to
    the supersampled reference below.
``texture``
    texture_minification / zone_plate with min_filter nearest, linear (no mips),
    nearest-mip, trilinear, anisotropic 2/4/8/16 and EWA, scored by AE against an oracle
    render at 4x the resolution with ssaa2 (8 x 8 samples per pixel), each sample
    filtered by 16x anisotropic filtering of its 1/4-px footprint (16 bilinear probes
    along the major axis: the texture integrated over the footprint, not point sampled),
    then Lanczos-3 downsampled. EWA at that size costs ~150 s a scene here, for a filter
    that differs from the anisotropic one only inside 1/4 px.
``shadow``
    shadow maps of size 128..4096 at a few (constant, slope) biases, scored by
    misclassified pixels: pixels whose shadow state (darker than the same scene without
    the shadow, by more than :data:`SHADOW_TOL`) differs from the exact ray-traced
    visibility (``method = "ray"``). The ray-traced render is timed as a point too.
``precision``
    float32 vs float64. The oracle has no float32 mode (every function converts its
    inputs with ``np.asarray(..., dtype=np.float64)``), so this ladder times the seed's
    Blinn-Phong formula on the fragments of sphere_blinn_phong at 512^2 in float64 with
    the oracle's own functions (:mod:`oracle.shading`) and in float32 and float64 with
    one NumPy formula (:func:`blinn_phong`), scored by the maximum absolute difference
    from the oracle; the floor is the rounding of the oracle's result to the float32 a
    Frame stores.

``sphere_tracing``
    :func:`oracle.implicit.sphere_trace` over the camera's pixel-center rays on the
    SDF/implicit scenes, max_steps 8..512 x eps 1e-2..1e-6 (one series per eps; fields
    whose Lipschitz bound exceeds 1, the algebraic sphere and torus, also with lambda = 1,
    which oversteps: hard case 16). Scored by misclassified pixels (hit mask) and, in a
    ``<family>_depth`` twin plot, the mean absolute eye-depth error over pixels both hit,
    against :func:`implicit_reference`: a certified ray march of the field that uses
    neither the tracer nor a mesh (tested against closed-form ray-sphere and ray-torus);
    depth is scored only on pixels whose reference first hit is certified to
    :data:`REFERENCE_DEPTH_TOL`. Time: the trace alone, in this process.
``marching_cubes``
    the same scenes meshed by :func:`oracle.implicit.marching_cubes` at 8..256 points per
    axis and rendered by each renderer, scored like sphere tracing against the same
    reference; time = meshing (this process) + render (worker), summed run by run.
``precision`` (raster)
    on the hard cases slivers_point, far_from_origin, fan_shared_edges,
    z_fighting_near_far and sphere_blinn_phong: the oracle's raster (snapped fixed-point
    coverage, depth on the exact triangle, as :func:`oracle.pipeline.render`) against
    float64 and float32 pipelines (transforms, :func:`oracle.raster.rasterize_float` edge
    functions with the top-left or the inclusive rule, barycentric depth interpolation,
    z-buffer), scored by pixels whose visible triangle differs, split into those the depth
    test decided (float depth rounding) and those coverage decided (snapping, the edge
    rule, float edges and transforms; :func:`raster_precision_points`).

Timing: every renderer runs in its own worker process (:class:`conformance.runner.Worker`,
one renderer per process, as pyrender needs); a point is one warm-up render (shader and
kernel compilation, caches) then ``repeats`` (>= 5) renders, each timed inside the worker
around ``renderer.render(scene)`` only (no pipe transfer, no file I/O, context creation
done at start-up). ``time_median_s`` is the median, ``time_spread_s`` the interquartile
range. Renders run one at a time, never in parallel with each other.
"""

from __future__ import annotations

import dataclasses as dc
import fnmatch
import json
import math
import os
import platform
import re
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from conformance.judging import metrics
from conformance.scene import SceneError, SceneFile, load_scene, scene_names
from oracle import camera as cam
from oracle.raster import analytic_coverage_fast
from oracle.scene import Scene
from oracle.signal import downsample_filtered, resample_matrix

#: Minimum number of timed runs per point (after the warm-up); metrics.md asks for >= 5.
MIN_REPEATS = 5

#: Luminance drop that counts as "in shadow" when a render is compared with the same scene
#: unshadowed (linear units; lit pixels of the shadow scenes lose 0.05-1.0 in shadow).
SHADOW_TOL = 1e-4

#: Lanczos lobes of the reference filter.
LANCZOS_A = 3

#: ssaaK for K = 2, 4, 8 only: the oracle snaps sample positions to 8 subpixel bits, and the
#: centers (i + 1/2) / K of a K x K grid are dyadic only for K a power of two (ssaa3, 5, 6,
#: 7 raise "sample locations need more than 8 subpixel bits"; no bit count holds 1/6).
#: ``analytic`` (exact area per pixel, the box-filtered limit of infinitely many samples) ends
#: the ladder: what any box-filtered sampling converges to.
COVERAGE_SETTINGS = ("point", "msaa2", "msaa4", "msaa8", "msaa16", "ssaa2", "ssaa4", "ssaa8", "analytic")
#: (label, min_filter, max_anisotropy)
TEXTURE_SETTINGS = (
    ("nearest", "nearest", None), ("linear", "linear", None),
    ("nearest_mipmap_nearest", "nearest_mipmap_nearest", None),
    ("linear_mipmap_linear", "linear_mipmap_linear", None),
    ("anisotropic2", "anisotropic", 2.0), ("anisotropic4", "anisotropic", 4.0),
    ("anisotropic8", "anisotropic", 8.0), ("anisotropic16", "anisotropic", 16.0),
    ("ewa", "ewa", None),
)
SHADOW_SIZES = (128, 256, 512, 1024, 2048, 4096)
#: (constant, slope) biases: none (acne), the scene's own, larger, constant only (peter-panning).
SHADOW_BIASES = ((0.0, 0.0), None, (0.002, 1.5), (0.03, 0.0))

#: Short ladders for ``--quick`` and tests.
QUICK = {
    "coverage": ("point", "msaa4", "msaa16", "ssaa4"),
    "texture": ("nearest", "linear_mipmap_linear", "anisotropic16"),
    "shadow_sizes": (256, 1024),
    "shadow_biases": (None,),
    "trace_steps": (16, 128),
    "trace_eps": (1e-3,),
    "mc_res": (16, 64),
}

#: The SDF/implicit scenes of the sphere-tracing and marching-cubes ladders (the heart is
#: left out: its field is no distance bound near its cusps, so neither the tracer nor the
#: certified reference has a Lipschitz bound for it).
IMPLICIT_SCENES = ("implicit_sphere", "implicit_torus", "sdf_smooth_blend", "csg_union", "csg_intersection",
                   "csg_difference")
#: The hard cases of the raster precision ladder (family "fp_<scene>").
PRECISION_SCENES = ("slivers_point", "far_from_origin", "fan_shared_edges", "z_fighting_near_far",
                    "sphere_blinn_phong")

#: family -> (ladder, scene-name prefixes, the scene the ladder starts from)
FAMILIES: dict[str, tuple[str, tuple[str, ...], str]] = {
    "jaggies": ("coverage", ("jaggies_",), "jaggies_point"),
    "siemens_star": ("coverage", ("siemens_star_",), "siemens_star_point"),
    "slivers": ("coverage", ("slivers_",), "slivers_point"),
    "texture_minification": ("texture", ("texture_minification_",), "texture_minification_trilinear"),
    "zone_plate": ("texture", ("zone_plate_",), "zone_plate_trilinear"),
    "shadow_directional": ("shadow", ("shadow_directional_", "shadow_map_resolution", "shadow_acne",
                                      "shadow_peter_panning"), "shadow_directional_map"),
    "shadow_spot": ("shadow", ("shadow_spot_",), "shadow_spot_map"),
    "sphere_blinn_phong": ("precision", ("sphere_blinn_phong",), "sphere_blinn_phong"),
}
# a scene may start several families: the implicit scenes one per implicit ladder, the hard
# cases one on the raster precision ladder (beside their own)
FAMILIES.update({f"trace_{n}": ("sphere_tracing", (n,), n) for n in IMPLICIT_SCENES})
FAMILIES.update({f"mc_{n}": ("marching_cubes", (n,), n) for n in IMPLICIT_SCENES})
FAMILIES.update({f"fp_{n}": ("precision", (n,), n) for n in PRECISION_SCENES})
LADDERS = ("coverage", "texture", "shadow", "precision", "sphere_tracing", "marching_cubes")


class SweepError(ValueError):
    """Bad sweep input (no sweepable scene matches, an unknown ladder): exit status 2."""


# =========================================================================== references
def lanczos_matrix(n: int, factor: int, a: int = LANCZOS_A) -> NDArray[np.float64]:
    """(n, n * factor) Lanczos-3 weights from a fine grid to a coarse one:
    :func:`oracle.signal.resample_matrix` (the one implementation of the filter)."""
    if a != 3:
        raise ValueError(f"lanczos_matrix: only Lanczos-3 is implemented, got a = {a}")
    return resample_matrix(n, factor, "lanczos3")


def lanczos_downsample(img: NDArray, factor: int, a: int = LANCZOS_A) -> NDArray[np.float64]:
    """Downsample an (H f, W f[, C]) image by ``factor`` with a separable Lanczos-3 filter of
    the coarse pixel: :func:`oracle.signal.downsample_filtered`."""
    if a != 3:
        raise ValueError(f"lanczos_downsample: only Lanczos-3 is implemented, got a = {a}")
    img = np.asarray(img, dtype=np.float64)
    if img.shape[0] % factor or img.shape[1] % factor:
        raise ValueError(f"lanczos_downsample: {img.shape[:2]} is not a multiple of {factor}")
    return downsample_filtered(img, factor, "lanczos3")


#: The exact area of a triangle in every pixel (H, W): the closed form of
#: :func:`oracle.raster.analytic_coverage`, now in the oracle as
#: :func:`oracle.raster.analytic_coverage_fast` (tested equal to the polygon clipping there).
exact_coverage = analytic_coverage_fast


def _flat_color(scene: Scene) -> NDArray | None:
    """The one color of a scene drawn only in unlit, untextured meshes of one color."""
    colors = set()
    for m in scene.meshes:
        mat = m.material
        if mat.kind != "unlit" or mat.needs_uvs or mat.environment is not None:
            return None
        colors.add(tuple(np.asarray(mat.color, float)))
    return np.asarray(colors.pop()) if len(colors) == 1 else None


def screen_triangles(scene: Scene, width: int, height: int) -> NDArray[np.float64] | None:
    """(T, 3, 2) window positions of every triangle (y up, pixels), as the oracle's
    pipeline computes them before snapping; None if a triangle needs clipping (behind
    the near plane or outside the depth range), which this reference does not do."""
    view, proj = scene.camera.view(), scene.camera.projection(scene.aspect)
    vp = cam.viewport(width, height)
    out = []
    for m in scene.meshes:
        hom = np.concatenate([m.positions, np.ones((len(m.positions), 1))], axis=1)
        clip = hom @ m.model.T @ view.T @ proj.T
        w = clip[:, 3]
        if np.any(w <= 0):
            return None
        ndc = clip[:, :3] / w[:, None]
        if np.any(np.abs(ndc[:, 2]) > 1):
            return None
        scr = ndc[:, :2] @ vp[:2, :2].T + vp[:2, 3]
        out.append(scr[m.indices])
    return np.concatenate(out) if out else np.zeros((0, 3, 2))


def analytic_reference(scene: Scene, factor: int = 8) -> NDArray[np.float64] | None:
    """Band-limited reference of a flat single-color scene (H, W, 3), or None if the scene
    is not one: background + (color - background) x the exact coverage of every triangle
    on a ``factor``-times finer grid (summed, clipped at 1: the triangles of these scenes
    do not overlap), Lanczos-3 downsampled."""
    color = _flat_color(scene)
    if color is None:
        return None
    wf, hf = scene.width * factor, scene.height * factor
    tris = screen_triangles(scene, wf, hf)
    if tris is None:
        return None
    cov = np.zeros((hf, wf))
    for t in tris:
        cov += exact_coverage(t, wf, hf)
    cov = np.clip(cov, 0.0, 1.0)
    fine = scene.background + cov[..., None] * (color - scene.background)
    return lanczos_downsample(fine, factor)


def supersampled_reference(scene: Scene, factor: int = 4, samples: str = "ssaa2",
                           texture_filter: tuple[str, float] | None = ("anisotropic", 16.0)) -> NDArray[np.float64]:
    """An oracle render at ``factor`` times the resolution with ``samples``, textures
    filtered with ``texture_filter`` (min_filter, max_anisotropy), Lanczos-3 downsampled."""
    from oracle.pipeline import render

    s = dc.replace(scene, width=scene.width * factor, height=scene.height * factor, samples=samples)
    if texture_filter is not None:
        s = with_texture_filter(s, *texture_filter)
    return lanczos_downsample(render(s).color, factor)


# =========================================================================== scene edits
def with_samples(scene: Scene, samples: str) -> Scene:
    return dc.replace(scene, samples=samples)


def with_texture_filter(scene: Scene, min_filter: str, max_anisotropy: float | None = None) -> Scene:
    """Every textured mesh's texture with ``min_filter`` (and ``max_anisotropy``)."""
    meshes = []
    for m in scene.meshes:
        tex = m.material.texture
        if tex is not None:
            kw: dict[str, Any] = {"min_filter": min_filter}
            if max_anisotropy is not None:
                kw["max_anisotropy"] = float(max_anisotropy)
            m = dc.replace(m, material=dc.replace(m.material, texture=dc.replace(tex, **kw)))
        meshes.append(m)
    return dc.replace(scene, meshes=tuple(meshes))


def with_shadow(scene: Scene, **changes: Any) -> Scene:
    """Every shadow-casting light's Shadow with ``changes`` (``shadow=None`` removes it)."""
    lights = []
    for light in scene.lights:
        if light.shadow is not None:
            if changes.get("shadow", 1) is None:
                light = dc.replace(light, shadow=None)
            else:
                light = dc.replace(light, shadow=dc.replace(light.shadow, **changes))
        lights.append(light)
    return dc.replace(scene, lights=tuple(lights))


def _scene_bias(scene: Scene) -> tuple[float, float]:
    s = next(light.shadow for light in scene.lights if light.shadow is not None)
    return float(s.constant_bias), float(s.slope_bias)


# =========================================================================== jobs
@dc.dataclass
class Job:
    """One point to measure: a scene variant and what the renderer must have for it."""

    ladder: str
    family: str
    scene_name: str
    series: str
    setting: str
    scene: Scene
    needs: str = ""  # a capability a non-oracle renderer must declare ("" = none)


_TEXTURE_NEEDS = {"nearest": "texture.nearest", "linear": "texture.bilinear", "anisotropic": "texture.anisotropic",
                  "ewa": "texture.ewa"}


def ladder_jobs(family: str, sf: SceneFile, renderer: str, quick: bool = False,
                settings: Sequence[str] | None = None, meshed: Sequence[tuple] | None = None) -> list[Job]:
    """The jobs of one family's ladder for one renderer. ``settings`` limits the ladder
    (coverage: sample names; texture: labels of :data:`TEXTURE_SETTINGS`; shadow:
    ``sizeN`` / ``ray``); ``meshed`` is the marching-cubes ladder's
    :func:`meshed_variants` (built once for every renderer)."""
    ladder = FAMILIES[family][0]
    base = sf.scene
    jobs: list[Job] = []

    def keep(label: str) -> bool:
        return settings is None or label in settings

    if ladder == "coverage":
        for smp in (QUICK["coverage"] if quick else COVERAGE_SETTINGS):
            if keep(smp):
                # `msaa` is the 4 standard samples (docs/SCENE_FORMAT.md); other counts are their own knob
                need = {"point": "coverage", "analytic": "analytic", "msaa4": "msaa"}.get(
                    smp, smp if smp.startswith("msaa") else smp.rstrip("0123456789"))
                jobs.append(Job(ladder, family, sf.name, renderer, smp, with_samples(base, smp), need))
    elif ladder == "texture":
        for label, filt, aniso in TEXTURE_SETTINGS:
            if (quick and label not in QUICK["texture"]) or not keep(label):
                continue
            need = _TEXTURE_NEEDS.get(filt, "texture.mipmap")
            jobs.append(Job(ladder, family, sf.name, renderer, label, with_texture_filter(base, filt, aniso), need))
    elif ladder == "shadow":
        sizes = QUICK["shadow_sizes"] if quick else SHADOW_SIZES
        biases = QUICK["shadow_biases"] if quick else SHADOW_BIASES
        for bias in biases:
            c, s = _scene_bias(base) if bias is None else bias
            series = f"{renderer} bias {c:g}+{s:g}m"
            for size in sizes:
                if keep(f"size{size}"):
                    sc = with_shadow(base, method="map", size=size, constant_bias=c, slope_bias=s)
                    jobs.append(Job(ladder, family, sf.name, series, f"size{size}", sc, "shadow_map"))
        if keep("ray"):
            jobs.append(Job(ladder, family, sf.name, f"{renderer} exact", "ray", with_shadow(base, method="ray"),
                            "shadow.ray"))
    elif ladder == "marching_cubes":
        for setting, scene, _, _ in (meshed if meshed is not None else meshed_variants(sf, MIN_REPEATS, quick)):
            if keep(setting):
                jobs.append(Job(ladder, family, sf.name, renderer, setting, scene))
    return jobs


# =========================================================================== measuring
def _stats(times: list[float]) -> dict[str, Any]:
    a = np.asarray(times)
    q1, q3 = np.percentile(a, [25, 75])
    return {"time_median_s": float(np.median(a)), "time_spread_s": float(q3 - q1), "time_min_s": float(a.min()),
            "time_max_s": float(a.max()), "times_s": [float(x) for x in a], "n_runs": len(a)}


def measure_renderer(spec: str, jobs: list[Job], repeats: int = MIN_REPEATS, timeout: float = 600.0,
                     log: Callable[[str], None] | None = None) -> tuple[dict, list[tuple[Job, dict, Any]]]:
    """Time every job on one renderer in its own worker process, one render at a time.

    Returns the worker's ``{available, reason, info, capabilities}`` and, per job,
    ``(job, record, frame-or-None)`` where the record holds the time statistics or a
    ``status`` of ``skipped`` / ``error`` with the reason.
    """
    from conformance.runner import Worker

    w = Worker(spec)
    w.start()
    meta = {"name": w.name, "available": w.available, "reason": w.reason, "info": w.info,
            "capabilities": w.capabilities}
    out: list[tuple[Job, dict, Any]] = []
    try:
        for job in jobs:
            if not w.available:
                out.append((job, {"status": "skipped", "message": f"unavailable: {w.reason}"}, None))
                continue
            # the oracle adapter under-declares (it renders every ladder); others must claim the knob
            if spec != "oracle" and job.needs and job.needs not in w.capabilities:
                out.append((job, {"status": "skipped", "message": f"renderer lacks: {job.needs}"}, None))
                continue
            times: list[float] = []
            frame = None
            rec: dict[str, Any] = {}
            for i in range(repeats + 1):  # run 0 is the warm-up
                kind, payload, dt = w.render(job.scene, timeout)
                if kind != "frame":
                    first = str(payload).strip().splitlines()
                    rec = {"status": "skipped" if i == 0 else "error", "message": first[0] if first else kind}
                    break
                if i == 0:
                    frame = payload
                else:
                    times.append(dt)
            if times and len(times) == repeats:
                rec = {"status": "ok", **_stats(times)}
            out.append((job, rec, frame))
            if log:
                t = f"{rec['time_median_s'] * 1e3:9.2f} ms" if rec.get("status") == "ok" else rec.get("message", "")
                log(f"  {spec:<9} {job.family:<22} {job.series:<28} {job.setting:<24} {t}")
    finally:
        w.stop()
    return meta, out


# =========================================================================== scoring
class Scorer:
    """Error of a frame for one family: AE against the band-limited reference, or
    misclassified shadow pixels against exact visibility. References are built once."""

    def __init__(self, family: str, sf: SceneFile, coverage_factor: int = 8, texture_factor: int = 4,
                 texture_samples: str = "ssaa2") -> None:
        from oracle.pipeline import render

        self.family, self.ladder = family, FAMILIES[family][0]
        self.info: dict[str, Any] = {}
        t0 = time.perf_counter()
        base = sf.scene
        if self.ladder in ("coverage", "texture"):
            ref = analytic_reference(base, coverage_factor) if self.ladder == "coverage" else None
            if ref is not None:
                self.info["reference"] = (f"exact triangle coverage on a {coverage_factor}x finer grid, "
                                          f"Lanczos-{LANCZOS_A} downsampled")
            else:
                ref = supersampled_reference(base, texture_factor, texture_samples)
                k = int(round(math.sqrt(_n_samples(texture_samples))))
                self.info["reference"] = (f"oracle at {texture_factor}x resolution, {texture_samples} "
                                          f"({texture_factor * k}x{texture_factor * k} samples per pixel), textures "
                                          f"anisotropic 16x, Lanczos-{LANCZOS_A} downsampled")
            self.ref = ref
            self.mtf = metrics.lanczos_mtf(LANCZOS_A)
            self.metric = "ae_db"
            self.floor = metrics.aliasing_floor(ref, ref_mtf=self.mtf).ae_db
            self.info["floor_source"] = "aliasing_floor: the reference against itself shifted by (1/4, 1/4) px"
        elif self.ladder == "marching_cubes":
            self.implicit = implicit_reference_of(sf)
            self.metric = "misclassified_px"
            self.floor = float(self.implicit.uncertain)
            self.depth_floor = self.implicit.depth_floor
            self.info.update(self.implicit.info)
        elif self.ladder == "shadow":
            self.exact = render(with_shadow(base, method="ray")).color
            self.unshadowed = render(with_shadow(base, shadow=None)).color
            self.shadow_ref = self._shadowed(self.exact)
            self.metric = "misclassified_px"
            self.floor = 0.0
            self.info["reference"] = "oracle with exact ray-traced visibility (method 'ray')"
            self.info["shadowed_px_exact"] = int(self.shadow_ref.sum())
            self.info["floor_source"] = "0 px: the exact method scored against itself"
        self.info["reference_time_s"] = time.perf_counter() - t0

    def _shadowed(self, color: NDArray) -> NDArray[np.bool_]:
        return metrics.luminance(self.unshadowed) - metrics.luminance(color) > SHADOW_TOL

    def score_frame(self, frame: Any) -> tuple[float, dict[str, float]]:
        """The error of a Frame: :meth:`score` of its color, or for the marching-cubes
        ladder its depth (inf = background) against the implicit reference."""
        if self.ladder == "marching_cubes":
            if frame.depth is None:
                raise ValueError("the renderer returned no depth")
            return self.implicit.score_depth(frame.depth)
        return self.score(np.asarray(frame.color, dtype=np.float64))

    def score(self, color: NDArray) -> tuple[float, dict[str, float]]:
        if self.ladder == "shadow":
            mask = self._shadowed(color)
            iou = metrics.shadow_iou(mask, self.shadow_ref)
            return float(np.count_nonzero(mask != self.shadow_ref)), {"shadow_iou": iou}
        r = metrics.aliasing_energy(color, self.ref, ref_mtf=self.mtf)
        return r.ae_db, {"lsi_db": r.lsi_db}


def _n_samples(samples: str) -> int:
    from oracle.raster import parse_samples

    return parse_samples(samples)[1]


# =========================================================================== precision
def blinn_phong(pos: NDArray, n: NDArray, eye: NDArray, light_pos: NDArray, intensity: NDArray, ka: NDArray,
                kd: NDArray, ks: NDArray, p: float, ia: NDArray, dtype=np.float64) -> NDArray:
    """The seed's Blinn-Phong, ``ka Ia + kd (I/r^2) max(0, n.l) + ks (I/r^2) max(0, n.h)^p``,
    h = normalize(v + l), every array converted to ``dtype`` and every operation in it."""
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


def _oracle_blinn_phong(pos, n, eye, light_pos, intensity, ka, kd, ks, p, ia) -> NDArray:
    from oracle.shading import ambient, diffuse, n_dot_half, specular
    from oracle.vector import normalize

    to_l = light_pos - pos
    r2 = np.sum(to_l * to_l, axis=-1)
    l = normalize(to_l)
    v = normalize(eye - pos)
    ndl = np.sum(n * l, axis=-1)
    return ambient(ka, ia) + diffuse(kd, intensity, r2, ndl) + specular(ks, intensity, r2, n_dot_half(n, v, l), p)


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


def precision_points(sf: SceneFile, repeats: int = MIN_REPEATS, size: int = 512) -> tuple[list[dict], dict]:
    """The float32-vs-float64 ladder on the shading stage (see the module docstring)."""
    scene = sf.scene
    light = scene.lights[0]
    mat = scene.meshes[0].material
    pos, n = sphere_fragments(scene, size)
    args = (pos, n, scene.camera.eye, light.position, light.intensity, mat.ka, mat.kd, mat.ks, mat.shininess,
            scene.ambient)
    ref = _oracle_blinn_phong(*args)
    floor = float(np.max(np.abs(ref.astype(np.float32).astype(np.float64) - ref)))
    variants = [("float64 oracle.shading", lambda: _oracle_blinn_phong(*args)),
                ("float64 one formula", lambda: blinn_phong(*args, dtype=np.float64)),
                ("float32 one formula", lambda: blinn_phong(*args, dtype=np.float32))]
    pts = []
    for label, fn in variants:
        fn()  # warm-up
        times, res = [], None
        for _ in range(repeats):
            t0 = time.perf_counter()
            res = fn()
            times.append(time.perf_counter() - t0)
        err = float(np.max(np.abs(np.asarray(res, np.float64) - ref)))
        pts.append({"ladder": "precision", "family": "sphere_blinn_phong", "scene": sf.name,
                    "renderer": "oracle", "series": "oracle shading stage", "setting": label, "status": "ok",
                    **_stats(times), "error": err, "metric": "max_abs_vs_float64", "floor": floor,
                    "extra": {"fragments": int(len(pos)), "image": f"{size}x{size}"}})
    info = {"reference": "oracle.shading in float64 on the sphere's pixel-center fragments",
            "floor_source": "max |float32(c) - c| of the float64 result: the Frame's own float32 storage",
            "note": "the oracle has no float32 mode: every oracle function converts inputs to float64"}
    return pts, info


# =========================================================================== implicit surfaces
TRACE_STEPS = (8, 16, 32, 64, 128, 256, 512)
TRACE_EPS = (1e-2, 1e-3, 1e-4, 1e-6)
MC_RESOLUTIONS = (8, 16, 32, 64, 128, 256)
#: Sample spacing (scene units) of the reference's ray march and its refinement factor.
REFERENCE_DT = 0.01
REFERENCE_SUB = 32
#: Lipschitz steps :func:`implicit_reference` takes to certify a hit (or a miss) the samples
#: alone cannot (each shrinks the distance to the root by 1 - |f'| / L along the ray: slow
#: on the algebraic fields, whose bound L is 3-9x their gradient at the surface; measured on
#: the torus, 512 steps leave 1,135 hits uncertified to 1e-9, 4096 leave 18, for +1.4 s), and
#: the certified bound on the first hit ``t - lower`` below which a ray's depth is scored
#: (1e-9: 1/1000 of the smallest sphere-tracing eps on the ladder).
REFERENCE_STEPS = 4096
REFERENCE_DEPTH_TOL = 1e-9

_SDF_NAMES = ("sphere", "box", "round_box", "torus", "plane", "capsule", "union", "intersection", "difference",
              "smooth_union", "smooth_intersection", "smooth_difference")


@dc.dataclass
class ImplicitSurface:
    """The field of a scene's implicit mesh: ``f`` (inside f < 0), its expression and
    bounds, and ``lipschitz``, a bound of ``|grad f|`` on the region the camera's rays cross
    before they reach the surface (see :func:`lipschitz_bound`)."""

    f: Callable[[NDArray], NDArray]
    expr: str
    bounds: NDArray[np.float64]
    resolution: int
    lipschitz: float


def lipschitz_bound(expr: str, bounds: NDArray, eye: NDArray) -> float | None:
    """A Lipschitz bound of the field ``expr`` over the ball around its center that holds
    the bounds and the eye, or None if this module knows none.

    Exact SDFs and their CSG (min / max / negation) and Quilez's polynomial smooth
    minimum (a convex combination of the gradients) have Lipschitz constant 1 (Hart 1996,
    section 3). ``algebraic_sphere(c, r) = |p - c|^2 - r^2`` has ``|grad f| = 2 |p - c|``
    and ``algebraic_torus(c, R, r)`` has ``|grad f| = 2 dist(p, tube circle) <= 2 (|p - c| +
    R)``: bounded on a ball of radius ``rho = max(|eye - c|, |corner - c|)``, the region a
    ray from the eye crosses until it reaches the surface or its closest approach.
    """
    names = set(re.findall(r"([A-Za-z_]\w*)\s*\(", expr))
    if names and names <= set(_SDF_NAMES):
        return 1.0
    m = re.fullmatch(r"\s*(algebraic_sphere|algebraic_torus)\s*\(\s*\[([^\]]*)\]\s*,([^)]*)\)\s*", expr)
    if not m:
        return None
    c = np.array([float(x) for x in m.group(2).split(",")])
    args = [float(x) for x in m.group(3).split(",")]
    corners = np.array([[bounds[i][0], bounds[j][1], bounds[k][2]] for i in (0, 1) for j in (0, 1) for k in (0, 1)])
    rho = max(float(np.linalg.norm(eye - c)), float(np.max(np.linalg.norm(corners - c, axis=1))))
    return 2.0 * rho if m.group(1) == "algebraic_sphere" else 2.0 * (rho + args[0])


def implicit_surface(sf: SceneFile) -> ImplicitSurface:
    """The implicit mesh of a scene (its first mesh with ``primitive = "implicit"``)."""
    from conformance.scene.implicit_expr import parse

    raw = next((m for m in sf.raw.get("meshes", []) if m.get("primitive") == "implicit"), None)
    if raw is None or len(sf.scene.meshes) != 1:
        raise SweepError(f"{sf.name}: the implicit ladders need a scene of one implicit mesh")
    if not np.allclose(sf.scene.meshes[0].model, np.eye(4)):
        raise SweepError(f"{sf.name}: the implicit ladders need an untransformed implicit mesh")
    bounds = np.array(raw["bounds"], dtype=np.float64)
    lam = lipschitz_bound(raw["implicit"], bounds, sf.scene.camera.eye)
    if lam is None:
        raise SweepError(f"{sf.name}: no Lipschitz bound known for {raw['implicit']!r}")
    return ImplicitSurface(parse(raw["implicit"]), raw["implicit"], bounds, int(raw["resolution"]), lam)


def pixel_rays(scene: Scene) -> tuple[NDArray, NDArray, NDArray]:
    """Eye rays through the pixel centers: ``(eye (3,), unit directions (H W, 3), cos)`` in
    image-row order (row 0 at the top), ``cos`` = direction . gaze, so that eye depth (the
    Frame's depth, distance along -z) is ``t cos`` for a hit at distance ``t``. Unprojects
    the NDC pixel centers ``((x + 1/2) / W 2 - 1, (y + 1/2) / H 2 - 1)`` (seed "Screen",
    y up) on the far plane with ``(P V)^-1`` (:mod:`oracle.camera`)."""
    c = scene.camera
    inv = np.linalg.inv(c.projection(scene.aspect) @ c.view())
    xs = (np.arange(scene.width) + 0.5) / scene.width * 2 - 1
    ys = (np.arange(scene.height) + 0.5) / scene.height * 2 - 1
    gx, gy = np.meshgrid(xs, ys[::-1])
    ndc = np.stack([gx.ravel(), gy.ravel(), -np.ones(gx.size), np.ones(gx.size)], axis=1)  # NDC z -1: far
    p = ndc @ inv.T
    d = p[:, :3] / p[:, 3:] - c.eye
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    gaze = (c.target - c.eye) / np.linalg.norm(c.target - c.eye)
    return np.asarray(c.eye, dtype=np.float64), d, d @ gaze


class ImplicitHits(NamedTuple):
    """What :func:`implicit_reference` certifies per ray.

    ``t``: the reported first hit (inf: none found). ``lower``: the ray is certified free
    of roots on ``[t0, lower)`` (t0 = the box entry): for a hit, ``lower <= first root <=
    t``; for a miss, inf when the miss is certified, else the first point the reference
    could not certify (the ray may or may not hit beyond it)."""

    t: NDArray[np.float64]
    lower: NDArray[np.float64]

    @property
    def uncertain_miss(self) -> NDArray[np.bool_]:
        """Rays reported as misses that may hit: their hit / miss state is not certified."""
        return ~np.isfinite(self.t) & np.isfinite(self.lower)

    @property
    def uncertain(self) -> int:
        """How many rays' hit / miss state is not certified (the misclassification floor)."""
        return int(np.count_nonzero(self.uncertain_miss))

    @property
    def width(self) -> NDArray[np.float64]:
        """``t - lower`` for hits, the certified bound on the first-hit error (0 for misses)."""
        hit = np.isfinite(self.t)
        return np.where(hit, self.t - np.where(hit, self.lower, 0.0), 0.0)


def implicit_reference(f: Callable[[NDArray], NDArray], origin: NDArray, dirs: NDArray, bounds: NDArray,
                       lipschitz: float, dt: float = REFERENCE_DT, sub: int = REFERENCE_SUB,
                       iters: int = 60, steps: int = REFERENCE_STEPS, chunk: int = 2048) -> ImplicitHits:
    """First hit ``t`` of each ray (inf for a miss) with ``f = 0`` inside ``bounds``, by a
    march independent of sphere tracing, and how far each answer is certified
    (:class:`ImplicitHits`).

    The ray's segment inside the box (slab test) is sampled every ``dt``. With
    ``|grad f| <= L`` the field on an interval ``[a, a + dt]`` is at least ``(f(a) +
    f(a + dt) - L dt) / 2``, so only intervals with ``f(a) + f(a + dt) <= L dt`` (or a sign
    change) can hold a root; the others are certified root-free. Each candidate, first to
    last, is resampled ``sub`` times finer, and the same bound certifies fine
    sub-intervals; the first sample with ``f <= 0`` brackets a hit ``t``, refined by
    ``iters`` bisections (to float64 rounding). A root can still hide in the uncertified
    sub-intervals before the bracket (a dip below the surface of less than ``L dt / (2
    sub)`` in f, as a ray grazing one surface before it crosses another) or inside the
    bracket itself. So from the first point not certified root-free (the first uncertified
    sub-interval before the bracket, else the bracket's start) the reference takes up to
    ``steps`` Lipschitz steps ``s <- s + f(s) / L`` (Hart 1996, section 3: within ``f(s) /
    L`` of ``s`` the field cannot reach 0), which never pass the first root: ``lower <=
    first root <= t``. A step landing on ``f <= 0`` has found the first root itself (``t
    <- s``). A ray without a hit whose steps stop before the box exit has an uncertain
    hit / miss state: :attr:`ImplicitHits.uncertain` is the misclassification floor, and
    callers score depth only where ``t - lower`` is small (:data:`REFERENCE_DEPTH_TOL`).
    These steps bound the answer; the answer itself is the bracketed, bisected sample.
    """
    o = np.asarray(origin, dtype=np.float64).reshape(1, 3)
    d = np.asarray(dirs, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / d
        ta, tb = (bounds[0] - o) * inv, (bounds[1] - o) * inv
    t0 = np.maximum(np.nanmax(np.minimum(ta, tb), axis=1), 0.0)
    t1 = np.nanmin(np.maximum(ta, tb), axis=1)
    t_hit = np.full(len(d), np.inf)
    lower = np.full(len(d), np.inf)
    live = np.nonzero(t1 > t0)[0]
    fine_dt = dt / sub
    for s in range(0, len(live), chunk):
        rows = live[s:s + chunk]
        n_s = int(np.ceil((t1[rows] - t0[rows]).max() / dt)) + 2
        ts = t0[rows, None] + dt * np.arange(n_s)[None, :]
        vals = np.asarray(f(o[:, None, :] + ts[..., None] * d[rows, None, :]), dtype=np.float64)
        ok = ts[:, :-1] <= t1[rows, None]
        pend = ok & ((vals[:, 1:] <= 0) | (vals[:, :-1] <= 0) | (vals[:, :-1] + vals[:, 1:] <= lipschitz * dt))
        doubt = np.full(len(rows), np.inf)  # where certification first fails, per ray of the chunk
        bracket = np.full(len(rows), np.inf)  # the bracket's start, for hits
        act = np.nonzero(pend.any(axis=1))[0]
        while act.size:
            k = np.argmax(pend[act], axis=1)
            a = ts[act, k]
            ft = a[:, None] + fine_dt * np.arange(sub + 1)[None, :]
            fv = np.asarray(f(o[:, None, :] + ft[..., None] * d[rows[act], None, :]), dtype=np.float64)
            neg = fv <= 0
            found = neg.any(axis=1)
            j = np.argmax(neg, axis=1)
            # uncertified fine sub-intervals: before the bracket [j - 1, j] (all, without a hit)
            lim = np.where(found, j - 1, sub)
            unres = (fv[:, :-1] + fv[:, 1:] <= lipschitz * fine_dt) & (np.arange(sub)[None, :] < lim[:, None])
            has = unres.any(axis=1)
            first = ft[np.arange(len(act)), np.argmax(unres, axis=1)]
            doubt[act[has]] = np.minimum(doubt[act[has]], first[has])
            fr = np.nonzero(found)[0]
            at0 = fr[j[fr] == 0]
            t_hit[rows[act[at0]]] = ft[at0, 0]
            bracket[act[at0]] = ft[at0, 0]
            br = fr[j[fr] > 0]
            lo, hi = ft[br, j[br] - 1], ft[br, j[br]]
            bracket[act[br]] = lo
            dd = d[rows[act[br]]]
            for _ in range(iters):  # bisection on every bracket at once
                mid = 0.5 * (lo + hi)
                inside = np.asarray(f(o + mid[:, None] * dd), dtype=np.float64) <= 0
                hi, lo = np.where(inside, mid, hi), np.where(inside, lo, mid)
            t_hit[rows[act[br]]] = hi
            pend[act, k] = False
            act = act[~found]
            act = act[pend[act].any(axis=1)]
        th = t_hit[rows]
        hit = np.isfinite(th)
        lb = np.minimum(doubt, bracket)  # inf: a miss certified by the samples alone
        cap = np.where(hit, th, t1[rows])
        lb = np.minimum(lb, cap)
        todo = np.nonzero(np.isfinite(lb) & (lb < cap))[0]
        # (1 - 2^-40): the step's own rounding must not carry it past the root
        shrink = 1.0 - 2.0 ** -40
        for _ in range(steps):
            if not todo.size:
                break
            fl = np.asarray(f(o + lb[todo, None] * d[rows[todo]]), dtype=np.float64)
            root = fl <= 0  # s is on or past a root, and no root lies before s: the first root
            th[todo[root]] = lb[todo[root]]
            cap[todo[root]] = lb[todo[root]]
            nxt = np.minimum(lb[todo] + np.maximum(fl, 0.0) / lipschitz * shrink, cap[todo])
            moved = nxt > lb[todo]
            lb[todo] = nxt
            todo = todo[~root & moved & (lb[todo] < cap[todo])]
        hit = np.isfinite(th)
        t_hit[rows] = th
        # a miss whose steps reached the box exit (to 2 ulps) is certified
        done = ~hit & (lb >= cap - 2 * np.spacing(np.abs(cap)))
        lower[rows] = np.where(done | ~np.isfinite(lb), np.inf, lb)
    return ImplicitHits(t_hit, lower)


class ImplicitReference:
    """Hit mask and eye depth of a scene's implicit surface at the pixel centers, from
    :func:`implicit_reference` (which does not use the mesh or the tracer), and how
    frames and traces score against it: misclassified pixels (hit where the reference
    misses or the reverse; the floor is the rays whose hit / miss state the reference
    cannot certify) and the mean absolute eye-depth error over pixels both hit whose
    reference depth is certified to :data:`REFERENCE_DEPTH_TOL` (``depth_ok``); the others
    are left out of the depth score and counted as ``depth_uncertain_px``."""

    def __init__(self, sf: SceneFile) -> None:
        t0 = time.perf_counter()
        self.surface = implicit_surface(sf)
        self.eye, self.dirs, self.cos = pixel_rays(sf.scene)
        res = implicit_reference(self.surface.f, self.eye, self.dirs, self.surface.bounds, self.surface.lipschitz)
        t = res.t
        self.uncertain = res.uncertain
        self.hit = np.isfinite(t)
        self.depth = np.where(self.hit, t * self.cos, np.inf)
        width = res.width
        self.depth_ok = self.hit & (width <= REFERENCE_DEPTH_TOL)
        self.shape = (sf.scene.height, sf.scene.width)
        # eye depth t cos with cos <= 1: the certified bound on t (t - lower) and the rounding
        # of the bisected t (2 ulps of the largest t) bound its error, cos only shrinks it
        rounding = float(np.spacing(np.max(np.where(self.hit, t, 0.0)))) * 2
        w_ok = width[self.depth_ok] * self.cos[self.depth_ok]
        self.depth_floor = (float(w_ok.mean()) if w_ok.size else 0.0) + rounding
        self.info = {"reference": (f"certified ray march of the field inside its bounds: samples every "
                                   f"{REFERENCE_DT:g}, candidate intervals (Lipschitz bound "
                                   f"{self.surface.lipschitz:.3g}) resampled {REFERENCE_SUB}x finer, "
                                   "hits bisected to float64 rounding, up to "
                                   f"{REFERENCE_STEPS} Lipschitz steps certify the first hit; no mesh, "
                                   "no sphere tracing"),
                     "lipschitz": self.surface.lipschitz, "implicit": self.surface.expr,
                     "uncertain_px": self.uncertain, "hit_px": int(self.hit.sum()),
                     "depth_uncertain_px": int(np.count_nonzero(self.hit & ~self.depth_ok)),
                     "depth_bound_mean": float(w_ok.mean()) if w_ok.size else 0.0,
                     "depth_bound_max": float(w_ok.max()) if w_ok.size else 0.0,
                     "floor_source": "misclassified: rays whose hit / miss the reference cannot certify; depth: "
                                     "the mean certified bound on the first hit (t - lower) times cos over "
                                     f"the scored pixels (bound <= {REFERENCE_DEPTH_TOL:g}), plus float64 "
                                     "rounding of the bisected hit",
                     "reference_time_s": time.perf_counter() - t0}

    def score_depth(self, depth: NDArray) -> tuple[float, dict[str, float]]:
        """(misclassified px, extra) of an eye-depth image or vector (inf = miss). The depth
        error is over pixels both hit whose reference depth is certified (``depth_ok``)."""
        z = np.asarray(depth, dtype=np.float64).ravel()
        hit = np.isfinite(z)
        both = hit & self.hit
        scored = both & self.depth_ok
        err = np.abs(z[scored] - self.depth[scored])
        extra = {"both_hit_px": int(np.count_nonzero(both)), "depth_scored_px": int(np.count_nonzero(scored)),
                 "false_hit_px": int(np.count_nonzero(hit & ~self.hit)),
                 "missed_px": int(np.count_nonzero(~hit & self.hit)),
                 "depth_mean_abs": float(err.mean()) if err.size else 0.0,
                 "depth_max_abs": float(err.max()) if err.size else 0.0,
                 "depth_p99_abs": float(np.percentile(err, 99)) if err.size else 0.0}
        return float(np.count_nonzero(hit != self.hit)), extra


_REFERENCES: dict[tuple[str, str], ImplicitReference] = {}


def implicit_reference_of(sf: SceneFile) -> ImplicitReference:
    """:class:`ImplicitReference` of a scene, built once per scene and sweep process (the
    sphere-tracing and marching-cubes ladders share it)."""
    key = (sf.name, sf.sha256)
    if key not in _REFERENCES:
        _REFERENCES[key] = ImplicitReference(sf)
    return _REFERENCES[key]


def _depth_twin(p: dict, floor: float) -> dict:
    """The depth-error point of a misclassification point: same run, own plot."""
    q = {**p, "family": p["family"] + "_depth", "metric": "depth_mean_abs", "floor": floor}
    if p.get("status") == "ok" and p.get("extra"):
        if p["extra"]["depth_scored_px"] == 0:  # no pixel to measure depth on: no depth error, not 0
            q.update(status="no_hits", message="no pixel hit by both the reference (depth certified) and this "
                                               "point", error=None)
        else:
            q["error"] = p["extra"]["depth_mean_abs"]
    return q


def _timed(fn: Callable[[], Any], repeats: int) -> tuple[Any, list[float]]:
    res = fn()  # warm-up
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        res = fn()
        times.append(time.perf_counter() - t0)
    return res, times


def sphere_tracing_points(fam: str, sf: SceneFile, repeats: int = MIN_REPEATS, quick: bool = False,
                          settings: Sequence[str] | None = None,
                          eps_values: Sequence[float] | None = None) -> tuple[list[dict], dict]:
    """The (max_steps, eps) ladder of :func:`oracle.implicit.sphere_trace` over the camera's
    pixel-center rays, timed in this process (the trace only: rays built before) and scored
    against :class:`ImplicitReference`. Fields with a Lipschitz bound above 1 (the algebraic
    sphere and torus) are traced twice: with lambda = 1, which oversteps (hard case 16), and
    with their bound. ``settings`` limits the step budgets (``stepsN``), ``eps_values`` the
    epsilons."""
    from oracle.implicit import sphere_trace

    ref = implicit_reference_of(sf)
    lam = ref.surface.lipschitz
    lams = (1.0,) if lam == 1.0 else (1.0, lam)
    steps = QUICK["trace_steps"] if quick else TRACE_STEPS
    epss = tuple(eps_values) if eps_values is not None else (QUICK["trace_eps"] if quick else TRACE_EPS)
    t_max = float(sf.scene.camera.far)
    pts = []
    for lm in lams:
        for eps in epss:
            series = f"eps {eps:g}" if len(lams) == 1 else (f"lambda {lm:.3g} ({'bound' if lm == lam else 'oversteps'})"
                                                            f", eps {eps:g}")
            for n in steps:
                setting = f"steps{n}"
                if settings is not None and setting not in settings:
                    continue
                (t, hit, nst), times = _timed(lambda lm=lm, eps=eps, n=n: sphere_trace(
                    ref.surface.f, ref.eye, ref.dirs, lipschitz=lm, max_steps=n, eps=eps, t_max=t_max), repeats)
                err, extra = ref.score_depth(np.where(hit, t * ref.cos, np.inf))
                extra.update(mean_steps=float(nst.mean()), rays=int(len(nst)))
                pts.append({"ladder": "sphere_tracing", "family": fam, "scene": sf.name, "renderer": "oracle",
                            "series": series, "setting": setting, "status": "ok", **_stats(times), "error": err,
                            "metric": "misclassified_px", "floor": float(ref.uncertain), "extra": extra,
                            "params": {"max_steps": n, "eps": eps, "lipschitz": lm}})
    pts += [_depth_twin(p, ref.depth_floor) for p in list(pts)]
    info = {**ref.info, "timing": "sphere_trace(f, eye, pixel-center directions) only, in the sweep process",
            "image": f"{sf.scene.width}x{sf.scene.height}", "t_max": t_max}
    return pts, info


def meshed_variants(sf: SceneFile, repeats: int = MIN_REPEATS, quick: bool = False,
                    settings: Sequence[str] | None = None) -> list[tuple[str, Scene, list[float], int]]:
    """``(setting, scene, meshing times, triangles)`` for each marching-cubes resolution:
    the scene's implicit mesh rebuilt by :func:`oracle.implicit.marching_cubes` at that
    resolution (the scene loader's own call), meshing timed here (one warm-up, ``repeats``
    runs; field sampling on the grid included)."""
    from oracle.implicit import marching_cubes

    surf = implicit_surface(sf)
    out = []
    for res in (QUICK["mc_res"] if quick else MC_RESOLUTIONS):
        setting = f"res{res}"
        if settings is not None and setting not in settings:
            continue
        (pos, idx, nrm), times = _timed(lambda res=res: marching_cubes(surf.f, surf.bounds, res), repeats)
        mesh = dc.replace(sf.scene.meshes[0], positions=pos, indices=idx, normals=nrm)
        out.append((setting, dc.replace(sf.scene, meshes=(mesh,)), times, int(len(idx))))
    return out


# =========================================================================== raster precision
#: (series, setting, dtype or None for the oracle's fixed point, top-left rule)
RASTER_VARIANTS = (("fixed point (oracle)", "snapped, integer edges", None, True),
                   ("float64", "top-left", np.float64, True), ("float64", "e >= 0", np.float64, False),
                   ("float32", "top-left", np.float32, True), ("float32", "e >= 0", np.float32, False))


def _screen(scene: Scene, dtype: Any) -> tuple[NDArray, NDArray]:
    """(T, 3, 2) window xy and (T, 3) window depth of every triangle, every operation in
    ``dtype``: world = M p, clip = (P V) world (separate matrices, as a vertex shader with a
    model and a view-projection uniform), the divide, the viewport (seed "Screen") and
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
def raster_precision_points(fam: str, sf: SceneFile, repeats: int = MIN_REPEATS) -> tuple[list[dict], dict]:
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
        var, times = _timed(lambda dtype=dtype, tl=tl: raster_visibility(scene, dtype, tl), repeats)
        same = (var.winner == ref.winner) & (var.winner >= 0)
        rel = np.abs(var.depth[same] - ref.depth[same]) / np.abs(ref.depth[same])
        extra = {"uncovered_px": int(np.count_nonzero((ref.count > 0) & (var.count == 0))),
                 "double_hit_px": int(np.count_nonzero(var.count > ref.count)),
                 "coverage_diff_px": int(np.count_nonzero((var.count > 0) != (ref.count > 0))),
                 **visibility_differences(ref, var),
                 "depth_max_rel": float(rel.max()) if rel.size else 0.0,
                 "triangles": ref.triangles}
        pts.append({"ladder": "precision", "family": fam, "scene": sf.name, "renderer": "oracle",
                    "series": series, "setting": setting, "status": "ok", **_stats(times),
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


# =========================================================================== analysis
def pareto(points: list[dict]) -> list[int]:
    """Indices of the points no other point beats in both time and error (ties kept)."""
    idx = []
    for i, p in enumerate(points):
        dominated = any(q["time_median_s"] <= p["time_median_s"] and q["error"] <= p["error"]
                        and (q["time_median_s"] < p["time_median_s"] or q["error"] < p["error"])
                        for j, q in enumerate(points) if j != i)
        if not dominated:
            idx.append(i)
    return idx


def _groups(points: list[dict]) -> dict[tuple[str, str], list[dict]]:
    g: dict[tuple[str, str], list[dict]] = {}
    for p in points:
        if p.get("status") == "ok" and p.get("error") is not None:
            g.setdefault((p["ladder"], p["family"]), []).append(p)
    return g


def mark_pareto(points: list[dict]) -> None:
    """Set ``pareto`` (on the front of its plot) and ``pareto_series`` (of its series)."""
    for p in points:
        p["pareto"] = p["pareto_series"] = False
    for pts in _groups(points).values():
        for i in pareto(pts):
            pts[i]["pareto"] = True
        series: dict[str, list[dict]] = {}
        for p in pts:
            series.setdefault(p["series"], []).append(p)
        for sp in series.values():
            for i in pareto(sp):
                sp[i]["pareto_series"] = True


_BUDGETS = (0.001, 0.003, 0.01, 0.03, 0.1, 0.3, 1.0, 3.0, 10.0)


def _targets(ladder: str, floor: float, errs: list[float], metric: str = "") -> list[tuple[str, float]]:
    if metric == "misclassified_px" or ladder == "shadow":
        return [(f"<= {t:g} px", float(t)) for t in (1000, 100, 10, 0) if t <= max(errs) and t >= floor]
    if metric == "depth_mean_abs":
        return [(f"<= {t:.0e}", t) for t in (1e-2, 1e-3, 1e-4, 1e-6) if t >= floor]
    if ladder == "precision":
        return [(f"<= {t:.0e}", t) for t in (1e-4, 1e-6, 1e-8) if t >= floor] + [("<= floor", floor)]
    lo, hi = min(errs), max(errs)
    out = [(f"<= {t:g} dB", float(t)) for t in (-10, -15, -20, -25, -30, -35) if lo <= t <= hi + 3]
    return out + [(f"<= floor + 3 dB ({floor + 3:.1f})", floor + 3.0)]


def tables(points: list[dict]) -> dict[str, dict]:
    """Equal-time (lowest error within a budget) and equal-quality (least time to reach a
    target) tables per plot: ``{"ladder/family": {"equal_time": ..., "equal_quality": ...}}``."""
    out = {}
    for (ladder, family), pts in _groups(points).items():
        series = sorted({p["series"] for p in pts})
        times = [p["time_median_s"] for p in pts]
        budgets = [b for b in _BUDGETS if min(times) <= b <= max(times) * 3]
        eq_t = {}
        for b in budgets:
            row = {}
            for s in series:
                ok = [p for p in pts if p["series"] == s and p["time_median_s"] <= b]
                best = min(ok, key=lambda p: p["error"]) if ok else None
                row[s] = None if best is None else {"error": best["error"], "setting": best["setting"]}
            eq_t[f"{b:g} s"] = row
        eq_q = {}
        for label, target in _targets(ladder, pts[0]["floor"], [p["error"] for p in pts], pts[0]["metric"]):
            row = {}
            for s in series:
                ok = [p for p in pts if p["series"] == s and p["error"] <= target]
                best = min(ok, key=lambda p: p["time_median_s"]) if ok else None
                row[s] = None if best is None else {"time_s": best["time_median_s"], "setting": best["setting"]}
            eq_q[label] = row
        out[f"{ladder}/{family}"] = {"metric": pts[0]["metric"], "floor": pts[0]["floor"], "series": series,
                                     "equal_time": eq_t, "equal_quality": eq_q}
    return out


def _fmt_err(metric: str, v: float) -> str:
    if metric == "misclassified_px":
        return f"{v:.0f} px"
    if metric == "ae_db":
        return f"{v:.1f} dB"
    return f"{v:.2e}"


def _fmt_t(t: float) -> str:
    return f"{t * 1e3:.3g} ms" if t < 1 else f"{t:.3g} s"


def tables_markdown(tab: dict[str, dict], meta: dict) -> str:
    lines = ["# Speed against error: equal-time and equal-quality tables", "",
             f"Machine: {meta['machine']['platform']}, {meta['machine']['cpu']}, {meta['machine']['cpus']} CPUs; "
             f"load average {meta['machine']['load_before']} before, {meta['machine']['load_after']} after. "
             f"{meta['date']}, commit {meta['git_commit']}.",
             f"Times: median of {meta['repeats']} runs after one warm-up: renders inside the renderer's worker "
             "process (marching cubes: plus the meshing, timed in the sweep process); sphere tracing and precision: "
             "the traced or computed stage alone, in the sweep process.",
             ""]
    for key, t in tab.items():
        m = t["metric"]
        lines += [f"## {key} ({m}, floor {_fmt_err(m, t['floor'])})", "", "Equal time: lowest error within the budget.",
                  "", "| budget | " + " | ".join(t["series"]) + " |", "|---|" + "---|" * len(t["series"])]
        for b, row in t["equal_time"].items():
            cells = ["-" if row[s] is None else f"{_fmt_err(m, row[s]['error'])} ({row[s]['setting']})"
                     for s in t["series"]]
            lines.append(f"| {b} | " + " | ".join(cells) + " |")
        lines += ["", "Equal quality: least time to reach the target.", "",
                  "| target | " + " | ".join(t["series"]) + " |", "|---|" + "---|" * len(t["series"])]
        for label, row in t["equal_quality"].items():
            cells = ["not reached" if row[s] is None else f"{_fmt_t(row[s]['time_s'])} ({row[s]['setting']})"
                     for s in t["series"]]
            lines.append(f"| {label} | " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


def plot(points: list[dict], out: Path, meta: dict) -> list[Path]:
    """One log-log figure per (ladder, family): a polyline per series (ordered by time),
    Pareto-front points filled (others hollow), the global front as a thick step line,
    the metric floor as a dashed line (AE: with the +3 dB "alias-free" band)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    files = []
    for (ladder, family), pts in _groups(points).items():
        fig, ax = plt.subplots(figsize=(7.5, 5.0))
        floor, metric = pts[0]["floor"], pts[0]["metric"]
        if metric == "ae_db":
            def y(v):
                return v
            ax.set_ylabel("AE (dB; 10 log10 of the aliasing energy ratio, so a log axis of AE)")
        else:
            pos = [p["error"] for p in pts if p["error"] > 0]
            clip = 0.5 if metric == "misclassified_px" else (floor if floor > 0 else min(pos, default=1.0)) / 10.0

            def y(v, clip=clip):
                return max(v, clip)
            ax.set_yscale("log")
            ax.set_ylabel(f"{metric} (log; 0 drawn at {clip:g})")
        ax.set_xscale("log")
        ax.set_xlabel("time per frame (s, median; bars: interquartile range)")
        for k, s in enumerate(sorted({p["series"] for p in pts})):
            sp = sorted((p for p in pts if p["series"] == s), key=lambda p: p["time_median_s"])
            color = f"C{k % 10}"
            xs = [p["time_median_s"] for p in sp]
            ys = [y(p["error"]) for p in sp]
            ax.plot(xs, ys, "-", color=color, lw=1, alpha=0.7, label=s)
            for p, xv, yv in zip(sp, xs, ys, strict=True):
                lo = p["time_median_s"] - np.percentile(p["times_s"], 25)
                hi = np.percentile(p["times_s"], 75) - p["time_median_s"]
                ax.errorbar([xv], [yv], xerr=[[max(lo, 0)], [max(hi, 0)]], fmt="none", ecolor=color, lw=0.8)
                ax.plot([xv], [yv], "o", ms=6, color=color, mfc=color if p["pareto_series"] else "white")
                ax.annotate(p["setting"], (xv, yv), textcoords="offset points", xytext=(4, 3), fontsize=6,
                            color=color)
        front = sorted((p for p in pts if p["pareto"]), key=lambda p: p["time_median_s"])
        if front:
            ax.step([p["time_median_s"] for p in front], [y(p["error"]) for p in front], where="post", color="k",
                    lw=2.5, alpha=0.35, label="Pareto front (all series)")
        if metric == "ae_db":
            ax.axhline(floor, color="gray", ls="--", lw=1, label=f"floor {floor:.1f} dB (null test)")
            ax.axhspan(floor, floor + 3, color="gray", alpha=0.12, label="within 3 dB of the floor: alias-free")
        else:
            ax.axhline(y(floor), color="gray", ls="--", lw=1, label=f"floor {_fmt_err(metric, floor)}")
        ax.set_title(f"{ladder}: {family} ({pts[0]['scene']})\n{meta['machine']['cpu']}, "
                     f"{meta['machine']['cpus']} CPUs", fontsize=9)
        ax.grid(True, which="both", alpha=0.25)
        ax.legend(fontsize=7, loc="best")
        fig.tight_layout()
        for ext in ("png", "svg"):
            f = out / f"sweep_{ladder}_{family}.{ext}"
            fig.savefig(f, dpi=120)
            files.append(f)
        plt.close(fig)
    return files


# =========================================================================== entry point
def select_families(patterns: Sequence[str] | None, ladders: Sequence[str] | None = None) -> dict[str, SceneFile]:
    """family -> the scene its ladders start from, for the scenes ``patterns`` match
    (names or globs of canonical scenes, or .toml paths whose name starts like a family)."""
    ladders = tuple(ladders or LADDERS)
    bad = [x for x in ladders if x not in LADDERS]
    if bad:
        raise SweepError(f"unknown ladder {bad[0]!r}; use {', '.join(LADDERS)}")
    names = scene_names()
    chosen: dict[str, SceneFile] = {}

    def families_of(name: str) -> list[str]:
        return [fam for fam, (_, prefixes, _) in FAMILIES.items()
                if any(name == p or name.startswith(p) for p in prefixes)]

    if not patterns:
        for fam, (ladder, _, base) in FAMILIES.items():
            if ladder in ladders:
                chosen[fam] = load_scene(base)
        return chosen
    for pat in patterns:
        if pat.endswith(".toml"):
            sf = load_scene(pat)
            fams = families_of(sf.name)
            if not fams:
                raise SweepError(f"--scene {pat}: {sf.name!r} is not a sweepable scene; families: "
                                 f"{', '.join(FAMILIES)}")
            for fam in fams:
                if FAMILIES[fam][0] in ladders:
                    chosen.setdefault(fam, sf)
            continue
        hits = [n for n in names if fnmatch.fnmatchcase(n, pat)]
        if not hits:
            raise SweepError(f"--scene {pat!r} matches no scene")
        for n in hits:
            for fam in families_of(n):
                if FAMILIES[fam][0] not in ladders or fam in chosen:
                    continue
                base = FAMILIES[fam][2]
                chosen[fam] = load_scene(base if base in hits else n)
    if not chosen:
        raise SweepError(f"--scene {' '.join(patterns)}: no sweepable scene (families: "
                         f"{', '.join(f + '*' for f in FAMILIES)})")
    return chosen


def _machine() -> dict[str, Any]:
    cpu = platform.processor() or ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"platform": platform.platform(), "python": platform.python_version(), "numpy": np.__version__,
            "cpu": cpu or "unknown CPU", "cpus": os.cpu_count()}


def _load() -> str:
    try:
        return " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        return "n/a"


def run_sweep(out: Path, patterns: Sequence[str] | None = None, renderers: Sequence[str] = ("oracle", "pyrender"),
              repeats: int = MIN_REPEATS, quick: bool = False, ladders: Sequence[str] | None = None,
              settings: dict[str, Sequence[str]] | None = None, coverage_factor: int = 8, texture_factor: int = 4,
              texture_samples: str = "ssaa2", log: Callable[[str], None] | None = None) -> dict:
    """Run the ladders, write ``out/sweep.json``, the plots and ``out/tables.md``; return
    the sweep.json content. ``settings`` limits a ladder (``{"coverage": ["point", ...]}``)."""
    from conformance.runner import git_commit

    if repeats < MIN_REPEATS:
        raise SweepError(f"--repeats must be >= {MIN_REPEATS} (metrics.md: median of >= 5 runs), got {repeats}")
    try:
        fams = select_families(patterns, ladders)
    except SceneError as e:
        raise SweepError(str(e)) from None
    out.mkdir(parents=True, exist_ok=True)
    settings = settings or {}
    meta: dict[str, Any] = {"date": time.strftime("%Y-%m-%d %H:%M:%S %Z"), "git_commit": git_commit(),
                            "machine": {**_machine(), "load_before": _load()}, "repeats": repeats,
                            "timing": ("median and interquartile range of `repeats` renders after one warm-up, "
                                       "timed inside the renderer's worker process around render(scene) only"),
                            "renderers": {}, "references": {}}
    points: list[dict] = []
    scorers: dict[str, Scorer] = {}
    meshed: dict[str, list[tuple]] = {}
    for fam, sf in fams.items():
        ladder = FAMILIES[fam][0]
        if ladder in ("precision", "sphere_tracing"):
            if log:
                log(f"{ladder} {fam} ({sf.name}) ...")
            if ladder == "sphere_tracing":
                pts, info = sphere_tracing_points(fam, sf, repeats, quick, settings.get(ladder))
            elif fam == "sphere_blinn_phong":
                pts, info = precision_points(sf, repeats)
            else:
                pts, info = raster_precision_points(fam, sf, repeats)
            points += pts
            meta["references"][fam] = info
            continue
        if ladder == "marching_cubes":
            if log:
                log(f"meshing {fam} ({sf.name}) ...")
            meshed[fam] = meshed_variants(sf, repeats, quick, settings.get(ladder))
        if log:
            log(f"reference for {fam} ({sf.name}) ...")
        sc = Scorer(fam, sf, coverage_factor, texture_factor, texture_samples)
        scorers[fam] = sc
        meta["references"][fam] = {**sc.info, "floor": sc.floor, "metric": sc.metric}
    for spec in renderers:
        jobs = [j for fam, sf in fams.items() if FAMILIES[fam][0] not in ("precision", "sphere_tracing")
                for j in ladder_jobs(fam, sf, spec, quick, settings.get(FAMILIES[fam][0]), meshed.get(fam))]
        if not jobs:
            continue
        rmeta, measured = measure_renderer(spec, jobs, repeats, log=log)
        meta["renderers"][spec] = rmeta
        for job, rec, frame in measured:
            p = {"ladder": job.ladder, "family": job.family, "scene": job.scene_name, "renderer": spec,
                 "series": job.series, "setting": job.setting, **rec}
            sc = scorers[job.family]
            p["metric"], p["floor"] = sc.metric, sc.floor
            if rec.get("status") == "ok":
                try:
                    p["error"], p["extra"] = sc.score_frame(frame)
                except Exception as e:  # noqa: BLE001 - a frame the metric cannot score is that point's error
                    p.update(status="error", message=f"cannot score: {type(e).__name__}: {e}", error=None)
            else:
                p["error"] = None
            points.append(p)
            if job.ladder == "marching_cubes":
                _add_meshing(p, meshed[job.family])
                points.append(_depth_twin(p, sc.depth_floor))
    mark_pareto(points)
    meta["machine"]["load_after"] = _load()
    tab = tables(points)
    doc = {**meta, "points": points, "tables": tab}
    (out / "sweep.json").write_text(json.dumps(_finite(doc), indent=1, sort_keys=True, default=_json_default,
                                               allow_nan=False) + "\n")
    (out / "tables.md").write_text(tables_markdown(tab, meta))
    doc["plots"] = [str(p) for p in plot(points, out, meta)]
    return doc


def _add_meshing(p: dict, meshed: list[tuple]) -> None:
    """Time = meshing + render: the i-th meshing run plus the i-th timed render, per run."""
    setting, _, mesh_times, ntri = next(m for m in meshed if m[0] == p["setting"])
    p.setdefault("extra", {})
    p["extra"].update(triangles=ntri, mesh_median_s=float(np.median(mesh_times)))
    if p.get("status") == "ok":
        p["extra"]["render_median_s"] = p["time_median_s"]
        p.update(_stats([a + b for a, b in zip(mesh_times, p["times_s"], strict=True)]))


def _finite(v: Any) -> Any:
    """Strict JSON: non-finite floats become null (NaN) or the strings "inf" / "-inf"."""
    if isinstance(v, float) and not math.isfinite(v):
        return None if math.isnan(v) else ("inf" if v > 0 else "-inf")
    if isinstance(v, dict):
        return {k: _finite(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_finite(x) for x in v]
    return v


def _json_default(o: Any) -> Any:
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON serializable: {type(o).__name__}")
