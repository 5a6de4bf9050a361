"""Typed records passed between the pipeline's stages (one dataclass per hand-over).

``Vertices`` (set-up) -> ``Primitives`` (clipping) -> ``Raster`` (rasterization and depth)
-> ``SurfacePoints`` (interpolation: one per shading evaluation) -> ``Fragments`` (what
shading sees of one mesh's evaluations) -> colors -> resolve -> output encoding.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray


@dataclass
class Vertices:
    """One mesh after set-up (N vertices): world position, eye-space z and, when the
    material needs them, unit world-space vertex normals."""

    world: NDArray[np.float64]  # (N, 3)
    eye_z: NDArray[np.float64]  # (N,)
    normals: NDArray[np.float64] | None  # (N, 3) world space, unit


@dataclass
class Primitives:
    """Screen-ready triangles after clipping (T of them), each a piece of one source face."""

    clip: NDArray[np.float64]  # (T, 3, 4) clip-space vertices
    weights: NDArray[np.float64]  # (T, 3, 3) weights on the source face's vertices
    mesh: NDArray[np.int64]  # (T,) mesh index
    face: NDArray[np.int64]  # (T,) face index in that mesh


@dataclass
class Raster:
    """The rasterization and depth stage's result: window-space triangles and, per sample
    (H, W, S), the z-buffer and the id of the primitive that won it (-1: none)."""

    w: NDArray[np.float64]  # (T, 3) clip w (> 0 after near clipping)
    screen: NDArray[np.float64]  # (T, 3, 2) exact window positions, pixels
    depth: NDArray[np.float64]  # (T, 3) window depth in [0, 1]
    fixed: NDArray[np.int64]  # (T, 3, 2) snapped window positions (fixed point)
    zbuf: NDArray[np.float64]  # (H, W, S)
    prim: NDArray[np.int64]  # (H, W, S)


@dataclass
class SurfacePoints:
    """The shading evaluations (n of them: one per covered sample, or one per (pixel,
    primitive) under MSAA) and where each is written (``inv``: evaluation of each covered
    sample ``rr, cc, ss``)."""

    rr: NDArray[np.int64]  # covered samples: rows, columns, sample indices
    cc: NDArray[np.int64]
    ss: NDArray[np.int64]
    inv: NDArray[np.int64]  # (covered,) evaluation index of each covered sample
    pid: NDArray[np.int64]  # (n,) primitive of each evaluation
    xy: NDArray[np.float64]  # (n, 2) window position of each evaluation, pixels
    lam: NDArray[np.float64]  # (n, 3) screen-space barycentrics on the raster triangle
    bary: NDArray[np.float64]  # (n, 3) interpolation weights on the source face's vertices
    bary_depth: NDArray[np.float64]  # (n, 3) perspective-correct weights (eye depth uses these)


@dataclass
class Fragments:
    """What shading needs to know about one mesh's (pixel, primitive) evaluations."""

    face: NDArray[np.int64]  # (n,) source face
    bary: NDArray[np.float64]  # (n, 3) interpolation weights on the source face
    lam: NDArray[np.float64]  # (n, 3) screen-space barycentrics on the raster triangle
    tri_xy: NDArray[np.float64]  # (n, 3, 2) raster triangle, pixels (exact)
    w: NDArray[np.float64]  # (n, 3) clip w of the raster triangle
    weights: NDArray[np.float64]  # (n, 3, 3) raster vertices as weights of source vertices
    prim: NDArray[np.int64] | None = None  # (n,) raster triangle (tri_xy, w, weights are its own)
    uv: NDArray[np.float64] | None = None  # (n, 2) texture coordinates, when textured
    duv: NDArray[np.float64] | None = None  # (n, 4) du/dx, dv/dx, du/dy, dv/dy (uv units per pixel)
    normal: NDArray[np.float64] | None = None  # (n, 3) interpolated vertex normal, normalized
