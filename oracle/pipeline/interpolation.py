"""Interpolation: where surfaces are evaluated, and with which weights.

A visibility buffer is shaded once per (pixel, triangle) for MSAA, at the pixel center
(OpenGL 4.6 section 14.3.1: one fragment shader run per pixel per primitive), or once
per sample for point and ordered-grid sampling. Attributes are interpolated
perspective-correctly (OpenGL 4.6 equation 14.9, :func:`oracle.interpolate.perspective_correct`)
from the screen-space barycentrics of the evaluation point on its raster triangle;
texture coordinates come with their exact screen derivatives
(:func:`oracle.interpolate.perspective_correct_derivatives`).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from oracle.interpolate import (
    perspective_correct,
    perspective_correct_derivatives,
    perspective_correct_derivatives_shared,
)
from oracle.pipeline.rasterization import screen_barycentric
from oracle.pipeline.records import Fragments, Primitives, Raster, SurfacePoints
from oracle.pipeline.variants import Variants, register
from oracle.raster import parse_samples
from oracle.scene import Mesh, Scene

Weights = tuple[NDArray, NDArray, NDArray]


@register("interpolation.perspective")
def perspective_textbook(lam: NDArray, tri: NDArray, w: NDArray) -> Weights:
    """Perspective-correct: the screen barycentrics ``lam``, the raster triangle ``tri`` and
    its clip ``w``, as equation 14.9 takes them (``f = sum(l_i f_i / w_i) / sum(l_i / w_i)``)."""
    return lam, tri, w


@register("interpolation.perspective", "affine")
def perspective_affine(lam: NDArray, tri: NDArray, w: NDArray) -> Weights:
    """Affine (screen-space linear) interpolation: the divide by w skipped (w = 1 at every vertex)."""
    return lam, tri, np.ones_like(w)


@register("interpolation.perspective", "divide_by_w")
def perspective_times_w(lam: NDArray, tri: NDArray, w: NDArray) -> Weights:
    """Perspective correction with w instead of 1/w: weights ``l_i w_i / sum(l_j w_j)`` (the
    reciprocal forgotten), which pulls attributes toward the far vertex instead of the near one."""
    return lam, tri, 1.0 / w


@register("interpolation.perspective", "permuted")
def perspective_permuted(lam: NDArray, tri: NDArray, w: NDArray) -> Weights:
    """Barycentric weights applied to the wrong vertices, cycled: vertex i gets the weight
    of vertex i + 1 (a mixed-up vertex order between the weights and the attributes)."""
    p = [1, 2, 0]
    return lam[:, p], tri[:, p], w[:, p]


@register("interpolation.clipped")
def clipped_textbook(weights: NDArray) -> NDArray:
    """The corners of a clipped piece as the clipper made them: a vertex on a clip plane is
    ``(1 - t) v_a + t v_b`` of its edge, for its position and its attributes alike."""
    return weights


@register("interpolation.clipped", "reversed")
def clipped_reversed(weights: NDArray) -> NDArray:
    """The attributes of each vertex made by clipping interpolated the wrong way along its
    edge, ``t f_a + (1 - t) f_b`` instead of ``(1 - t) f_a + t f_b`` (the intersection's
    parameter taken from the other endpoint); positions and depth unchanged."""
    out = np.array(weights, dtype=np.float64, copy=True)
    two = np.count_nonzero(out, axis=-1) == 2
    for idx in zip(*np.nonzero(two), strict=True):
        row = out[idx]
        nz = np.nonzero(row)[0]
        row[nz] = row[nz[::-1]]
    return out


def _attr_weights(variants: Variants, weights: NDArray) -> NDArray:
    if variants.is_textbook("interpolation.clipped"):
        return weights
    return variants.fn("interpolation.clipped")(weights)


def surface_points(scene: Scene, raster: Raster, prims: Primitives, offs: NDArray,
                   variants: Variants) -> SurfacePoints:
    """The shading evaluations of the covered samples (see the module docstring)."""
    w_px, h_px = scene.width, scene.height
    kind, _ = parse_samples(scene.samples)
    n_s = len(offs)
    bits = scene.subpixel_bits
    rr, cc, ss = np.nonzero(raster.prim >= 0)
    pid = raster.prim[rr, cc, ss]
    one = 1 << bits
    n_t = len(raster.fixed)
    if kind == "msaa" and n_s > 1:
        # one shading evaluation per (pixel, primitive), at the pixel center
        key = (rr * w_px + cc) * n_t + pid
        uniq, inv = np.unique(key, return_inverse=True)
        u_pid = uniq % n_t
        u_pix = uniq // n_t
        ex = (u_pix % w_px) * one + one // 2
        ey = (h_px - 1 - u_pix // w_px) * one + one // 2
    else:
        inv = np.arange(len(pid))
        u_pid = pid
        ex = cc * one + offs[ss, 0]
        ey = (h_px - 1 - rr) * one + offs[ss, 1]
    xy = np.stack([ex, ey], axis=-1) / float(one)
    tri_xy = raster.screen[u_pid]  # (n, 3, 2) exact window positions
    w = raster.w[u_pid]
    lam = screen_barycentric(xy, tri_xy)
    lam_v, _, w_v = _weights(variants, lam, tri_xy, w)
    beta = perspective_correct(lam_v, w_v)
    b_src = np.einsum("nk,nki->ni", beta, _attr_weights(variants, prims.weights[u_pid]))
    b_depth = b_src
    if not (variants.is_textbook("interpolation.perspective") and variants.is_textbook("interpolation.clipped")):
        # depth comes from the z-buffer, untouched
        b_depth = np.einsum("nk,nki->ni", perspective_correct(lam, w), prims.weights[u_pid])
    return SurfacePoints(rr, cc, ss, inv, u_pid, xy, lam, b_src, b_depth)


def _weights(variants: Variants, lam: NDArray, tri: NDArray, w: NDArray) -> Weights:
    if variants.is_textbook("interpolation.perspective"):
        return lam, tri, w
    return variants.fn("interpolation.perspective")(lam, tri, w)


def fragments(pts: SurfacePoints, raster: Raster, prims: Primitives, sel, variants: Variants) -> Fragments:
    """One mesh's evaluations ``sel`` as :class:`Fragments` (raster data after the variant)."""
    pid = pts.pid[sel]
    lam, tri, w = _weights(variants, pts.lam[sel], raster.screen[pid], raster.w[pid])
    return Fragments(prims.face[pid], pts.bary[sel], lam, tri, w, _attr_weights(variants, prims.weights[pid]),
                     prim=pid)


def texture_coords_literal(mesh: Mesh, fr: Fragments) -> None:
    """Perspective-correct (u, v) at each evaluation and its exact screen derivatives,
    every term evaluated per evaluation (the form :func:`texture_coords` is tested against)."""
    uv_src = mesh.uvs[mesh.indices[fr.face]]  # (n, 3, 2)
    uv_raster = np.einsum("nki,nij->nkj", fr.weights, uv_src)
    fr.uv, ddx, ddy = perspective_correct_derivatives(fr.lam, fr.tri_xy, fr.w, uv_raster)
    fr.duv = np.concatenate([ddx, ddy], axis=1)


def texture_coords(mesh: Mesh, fr: Fragments) -> None:
    """:func:`texture_coords_literal` with the terms that depend only on the raster triangle
    (its vertices' (u, v), u/w, 1/w and barycentric gradients) computed once per triangle
    drawn and gathered: the same operations on the same numbers, so the same bits (tested).
    A 2-triangle textured quad over 16k fragments: 7.9 -> 2.7 ms of CPU."""
    if fr.prim is None or len(fr.prim) == 0:
        texture_coords_literal(mesh, fr)
        return
    drawn, which, first = _per_triangle(fr.prim)
    uv_src = mesh.uvs[mesh.indices[fr.face[first]]]  # (t, 3, 2), one row per triangle drawn
    uv_raster = np.einsum("nki,nij->nkj", fr.weights[first], uv_src)
    fr.uv, ddx, ddy = perspective_correct_derivatives_shared(fr.lam, which, fr.tri_xy[first], fr.w[first],
                                                             uv_raster)
    fr.duv = np.concatenate([ddx, ddy], axis=1)


def _per_triangle(prim: NDArray) -> tuple[NDArray, NDArray, NDArray]:
    """The triangles drawn, each evaluation's index among them, and each one's first evaluation."""
    present = np.zeros(int(prim.max()) + 1, dtype=bool)
    present[prim] = True
    drawn = np.flatnonzero(present)
    slot = np.zeros(len(present), dtype=np.int64)
    slot[drawn] = np.arange(len(drawn))
    which = slot[prim]
    first = np.empty(len(drawn), dtype=np.int64)
    first[which[::-1]] = np.arange(len(prim) - 1, -1, -1)
    return drawn, which, first


def interpolate(fr: Fragments, mesh: Mesh, attr: NDArray) -> NDArray:
    """A per-vertex attribute (N, k) at the fragments, with their weights."""
    return np.einsum("ni,nik->nk", fr.bary, attr[mesh.indices[fr.face]])
