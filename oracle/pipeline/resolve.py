"""Resolve: a pixel's color from its samples, and the analytic-coverage alternative.

With more than one sample, a pixel is the average of its samples (a box filter over the
pixel: course notes "Antialiasing by supersampling"); ``samples = "analytic"`` instead
averages the scene over the pixel's area exactly (:func:`analytic`).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from oracle.pipeline.records import Primitives
from oracle.pipeline.variants import register
from oracle.raster import analytic_coverage_fast
from oracle.scene import Scene


@register("resolve.average")
def average_linear(color: NDArray) -> NDArray:
    """The mean of a pixel's samples (H, W, S, 3) -> (H, W, 3), in linear RGB."""
    return color.mean(axis=2)


@register("resolve.average", "gamma", param=True, default=2.2)
def average_gamma(color: NDArray, param: float = 2.2) -> NDArray:
    """An MSAA resolve in gamma space: the samples taken as gamma-encoded, linearized
    (``c^g``, ``g = param``) before averaging and the mean re-encoded, ``mean(c^g)^(1/g)``:
    1 of 4 white samples reads 0.25^(1/2.2) = 0.533 instead of 0.25."""
    g = float(param)
    return np.mean(np.clip(color, 0.0, None) ** g, axis=2) ** (1.0 / g)


@register("resolve.depth")
def depth_nearest(eye_depth: NDArray, zbuf: NDArray, far: float) -> NDArray:
    """A pixel's depth is its nearest sample's (the smallest window depth), (H, W, S) -> (H, W);
    inf where no sample is covered."""
    nearest = np.argmin(zbuf, axis=2)
    return np.take_along_axis(eye_depth, nearest[..., None], axis=2)[..., 0]


@register("resolve.depth", "average")
def depth_average(eye_depth: NDArray, zbuf: NDArray, far: float) -> NDArray:
    """The depth samples averaged like colors, an uncovered sample counting as the far plane
    (a depth attachment resolved by averaging it after clearing it to 1): silhouette pixels
    read far behind the surface. inf where no sample is covered."""
    covered = np.isfinite(zbuf)
    mean = np.where(covered, eye_depth, float(far)).mean(axis=2)
    return np.where(covered.any(axis=2), mean, np.inf)


def analytic(scene: Scene, screen: NDArray, prims: Primitives, passes: list[str],
             work: dict[str, int]) -> tuple[NDArray, NDArray]:
    """Course notes "Antialiasing by averaging values in pixel area": each pixel is the
    average of the scene over its area, the box-filtered limit of infinitely many samples.

    Exact for flat-colored (unlit, untextured) triangles that do not overlap on screen,
    which is what it is for (edges, fans, stars): ``color = sum_t a_t c_t + (1 - sum a_t) bg``
    with ``a_t`` the exact area of triangle t in the pixel. The area comes from
    :func:`oracle.raster.analytic_coverage_fast` (closed form per pixel column; 20-40x faster
    on the canonical scenes, docs/BENCHMARKS.md), which ``tests/oracle/test_raster.py``
    holds equal to the literal polygon clipping of :func:`oracle.raster.analytic_coverage`
    to 1e-12 for vertices within about 100 px of the image; both are float64 formulas whose
    rounding grows with the coordinates (about 1e-10 apart, and from the exact area, at 1e6
    px). Overlapping triangles would need hidden-surface removal inside each pixel; the
    oracle refuses them (sum of areas > 1) rather than approximate.
    """
    for mesh in scene.meshes:
        if mesh.material.kind != "unlit" or mesh.material.texture is not None or mesh.material.environment:
            raise ValueError(f"samples 'analytic': mesh {mesh.name!r} must be unlit and untextured")
    passes.append("analytic_coverage")
    h, w = scene.height, scene.width
    area = np.zeros((h, w))
    color = np.zeros((h, w, 3))
    for t in range(len(screen)):
        a = analytic_coverage_fast(screen[t], w, h)
        area += a
        color += a[..., None] * scene.meshes[prims.mesh[t]].material.color
        work["analytic_pixels"] = work.get("analytic_pixels", 0) + int(np.count_nonzero(a))
    if np.any(area > 1.0 + 1e-9):
        raise ValueError("samples 'analytic': triangles overlap on screen (a pixel's areas sum to "
                         f"{area.max():.6g} > 1); use ssaaK for overlapping geometry")
    color += (1.0 - np.minimum(area, 1.0))[..., None] * scene.background
    return color, area.astype(np.float32)
