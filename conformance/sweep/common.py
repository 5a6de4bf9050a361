"""What every ladder shares: the job record, timing statistics, scene edits and the
band-limited references (exact area coverage or a supersampled oracle render, Lanczos-3
downsampled)."""

from __future__ import annotations

import dataclasses as dc
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from oracle import camera as cam
from oracle.raster import analytic_coverage_fast, parse_samples
from oracle.scene import Scene
from oracle.signal import downsample_filtered, resample_matrix

#: Minimum number of timed runs per point (after the warm-up); a median needs >= 5 (docs/METRICS.md).
MIN_REPEATS = 5

#: Lanczos lobes of the reference filter.
LANCZOS_A = 3


class SweepError(ValueError):
    """Bad sweep input (no sweepable scene matches, an unknown ladder): exit status 2."""


@dc.dataclass(frozen=True)
class ReferenceOptions:
    """How the band-limited references are built: the coverage ladder's fine-grid factor,
    and the texture ladder's resolution factor and sampling."""

    coverage_factor: int = 8
    texture_factor: int = 4
    texture_samples: str = "ssaa2"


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


def stats(times: list[float]) -> dict[str, Any]:
    a = np.asarray(times)
    q1, q3 = np.percentile(a, [25, 75])
    return {"time_median_s": float(np.median(a)), "time_spread_s": float(q3 - q1), "time_min_s": float(a.min()),
            "time_max_s": float(a.max()), "times_s": [float(x) for x in a], "n_runs": len(a)}


def timed(fn: Callable[[], Any], repeats: int) -> tuple[Any, list[float]]:
    res = fn()  # warm-up
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        res = fn()
        times.append(time.perf_counter() - t0)
    return res, times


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


def flat_color(scene: Scene) -> NDArray | None:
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
    color = flat_color(scene)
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


def scene_bias(scene: Scene) -> tuple[float, float]:
    s = next(light.shadow for light in scene.lights if light.shadow is not None)
    return float(s.constant_bias), float(s.slope_bias)


def n_samples(samples: str) -> int:
    """Samples per pixel of a sampling name (``ssaa2`` -> 4)."""
    return parse_samples(samples)[1]
