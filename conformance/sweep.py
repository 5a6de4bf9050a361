"""Speed against error: quality ladders, each point timed and scored (``conformance sweep``).

Definitions: ``shared/notes/metrics.md``, "Speed against error". One polyline per renderer
(or per renderer and bias) over its quality ladder on log-log axes of time vs error, the
Pareto front highlighted and the metric floor drawn, plus equal-time (error at a fixed
budget) and equal-quality (time to reach a target) tables.

Ladders (each scene is changed programmatically with ``dataclasses.replace``; no files):

``coverage``
    jaggies / Siemens star / slivers with ``samples`` = point, msaa2..16, ssaa2/4/8 and
    analytic (exact area per pixel, the box-filtered limit), scored
    by AE (:func:`conformance.metrics.aliasing_energy`, dB) against a band-limited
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
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from conformance import metrics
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
}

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
LADDERS = ("coverage", "texture", "shadow", "precision")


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
                settings: Sequence[str] | None = None) -> list[Job]:
    """The jobs of one family's ladder for one renderer. ``settings`` limits the ladder
    (coverage: sample names; texture: labels of :data:`TEXTURE_SETTINGS`; shadow:
    ``sizeN`` / ``ray``)."""
    ladder = FAMILIES[family][0]
    base = sf.scene
    jobs: list[Job] = []

    def keep(label: str) -> bool:
        return settings is None or label in settings

    if ladder == "coverage":
        for smp in (QUICK["coverage"] if quick else COVERAGE_SETTINGS):
            if keep(smp):
                need = {"point": "coverage", "analytic": "analytic"}.get(smp, smp.rstrip("0123456789"))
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


def _targets(ladder: str, floor: float, errs: list[float]) -> list[tuple[str, float]]:
    if ladder == "shadow":
        return [(f"<= {t:g} px", float(t)) for t in (1000, 100, 10, 0) if t <= max(errs)]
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
        for label, target in _targets(ladder, pts[0]["floor"], [p["error"] for p in pts]):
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
             f"Times: median of {meta['repeats']} renders after one warm-up, inside the renderer's worker process.",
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

    def family_of(name: str) -> str | None:
        for fam, (_, prefixes, _) in FAMILIES.items():
            if any(name == p or name.startswith(p) for p in prefixes):
                return fam
        return None

    if not patterns:
        for fam, (ladder, _, base) in FAMILIES.items():
            if ladder in ladders:
                chosen[fam] = load_scene(base)
        return chosen
    for pat in patterns:
        if pat.endswith(".toml"):
            sf = load_scene(pat)
            fam = family_of(sf.name)
            if fam is None:
                raise SweepError(f"--scene {pat}: {sf.name!r} is not a sweepable scene; families: "
                                 f"{', '.join(FAMILIES)}")
            if FAMILIES[fam][0] in ladders:
                chosen.setdefault(fam, sf)
            continue
        hits = [n for n in names if fnmatch.fnmatchcase(n, pat)]
        if not hits:
            raise SweepError(f"--scene {pat!r} matches no scene")
        for n in hits:
            fam = family_of(n)
            if fam is None or FAMILIES[fam][0] not in ladders or fam in chosen:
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
    for fam, sf in fams.items():
        ladder = FAMILIES[fam][0]
        if ladder == "precision":
            pts, info = precision_points(sf, repeats)
            points += pts
            meta["references"][fam] = info
            continue
        if log:
            log(f"reference for {fam} ({sf.name}) ...")
        sc = Scorer(fam, sf, coverage_factor, texture_factor, texture_samples)
        scorers[fam] = sc
        meta["references"][fam] = {**sc.info, "floor": sc.floor, "metric": sc.metric}
    for spec in renderers:
        jobs = [j for fam, sf in fams.items() if FAMILIES[fam][0] != "precision"
                for j in ladder_jobs(fam, sf, spec, quick, settings.get(FAMILIES[fam][0]))]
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
                    p["error"], p["extra"] = sc.score(np.asarray(frame.color, dtype=np.float64))
                except Exception as e:  # noqa: BLE001 - a frame the metric cannot score is that point's error
                    p.update(status="error", message=f"cannot score: {type(e).__name__}: {e}", error=None)
            else:
                p["error"] = None
            points.append(p)
    mark_pareto(points)
    meta["machine"]["load_after"] = _load()
    tab = tables(points)
    doc = {**meta, "points": points, "tables": tab}
    (out / "sweep.json").write_text(json.dumps(_finite(doc), indent=1, sort_keys=True, default=_json_default,
                                               allow_nan=False) + "\n")
    (out / "tables.md").write_text(tables_markdown(tab, meta))
    doc["plots"] = [str(p) for p in plot(points, out, meta)]
    return doc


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
