"""Rasterization and depth: perspective divide, viewport, snapping, coverage, the z-buffer.

The course notes' "Screen" (viewport) and "z-buffer" steps: window positions are snapped
to fixed point (:func:`oracle.raster.snap`) and decide coverage only, with the top-left
fill rule (:mod:`oracle.raster`); depth is evaluated on the exact triangle, linear in
screen space (OpenGL 4.6 section 14.6.1), and the z-buffer keeps the smallest per sample
(``if (z < zbuffer[x, y])``, ties to the earlier triangle). The literal form
(:func:`zbuffer_literal`, triangle by triangle) and the fast one (:func:`zbuffer`, all at
once) sit together and are tested equal bit for bit.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from oracle import camera as cam
from oracle.interpolate import barycentric
from oracle.pipeline.records import Primitives, Raster
from oracle.pipeline.variants import Variants, register
from oracle.raster import BatchFragments, offsets_to_fixed, rasterize_batch, rasterize_fixed, sample_offsets, snap
from oracle.scene import Scene

Rasterizer = Callable[..., BatchFragments]


def screen_barycentric(p: NDArray, tri: NDArray) -> NDArray:
    """Screen-space barycentrics (n, 3) of points p (n, 2) in triangles tri (n, 3, 2).

    The general formula (:func:`oracle.interpolate.barycentric`) on the unsnapped window
    positions. Snapping decides coverage only: attributes and depth are evaluated on the
    exact triangle, as llvmpipe and ray tracers do (measured: evaluating them on snapped
    vertices moved uv by up to 3 texels near a horizon).
    """
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    flat = _zero_area_in_float(a, b, c)
    if not flat.any():  # the usual case: no masked copies
        return np.stack(barycentric(p, a, b, c), axis=-1)
    out = np.full((len(p), 3), 1.0 / 3.0)  # zero-area in float, not once snapped: its centroid
    ok = ~flat
    if ok.any():
        out[ok] = np.stack(barycentric(p[ok], a[ok], b[ok], c[ok]), axis=-1)
    return out


def _zero_area_in_float(a: NDArray, b: NDArray, c: NDArray) -> NDArray[np.bool_]:
    """Triangles (rows of a, b, c) that have zero area in float64 by any of the three ways
    of writing it: the cross product at A, and the denominators of
    :func:`oracle.interpolate.barycentric` (at B and at C). For a nearly collinear triangle
    (non-degenerate once snapped, so it covers samples) one can round to 0 while another
    does not; barycentric would then raise, so all three count, and such a triangle is
    evaluated at its centroid."""
    xa, ya, xb, yb, xc, yc = a[:, 0], a[:, 1], b[:, 0], b[:, 1], c[:, 0], c[:, 1]
    area2 = (xb - xa) * (yc - ya) - (yb - ya) * (xc - xa)
    den_a = -(xa - xb) * (yc - yb) + (ya - yb) * (xc - xb)
    den_b = -(xb - xc) * (ya - yc) + (yb - yc) * (xa - xc)
    return (area2 == 0.0) | (den_a == 0.0) | (den_b == 0.0)


def sample_depth(p: NDArray, tri: NDArray, d: NDArray) -> NDArray:
    """Window depth at samples: linear in screen space, ``z = sum(lambda_i d_i)``."""
    lam = screen_barycentric(p, tri)
    return lam[:, 0] * d[:, 0] + lam[:, 1] * d[:, 1] + lam[:, 2] * d[:, 2]


def sample_depth_batch(screen: NDArray, depth: NDArray, tri: NDArray, x: NDArray, y: NDArray) -> NDArray:
    """:func:`sample_depth` for fragments of many triangles: the same arithmetic, with the
    per-triangle terms of :func:`oracle.interpolate.barycentric` (vertex differences and
    denominators) computed once per triangle and gathered, not once per fragment. Bit-for-bit
    equal to the literal form (tested): each fragment sees the same operations on the same
    float64 values.

    ``screen`` (T, 3, 2) exact window positions, ``depth`` (T, 3) window depths, ``tri`` (n,)
    the triangle of each fragment, ``x``, ``y`` (n,) its sample position in pixels.
    """
    a, b, c = screen[:, 0], screen[:, 1], screen[:, 2]
    xa, ya, xb, yb, xc, yc = a[:, 0], a[:, 1], b[:, 0], b[:, 1], c[:, 0], c[:, 1]
    flat = _zero_area_in_float(a, b, c)
    den_a = np.where(flat, 1.0, -(xa - xb) * (yc - yb) + (ya - yb) * (xc - xb))
    den_b = np.where(flat, 1.0, -(xb - xc) * (ya - yc) + (yb - yc) * (xa - xc))
    k = np.stack([xb, yb, yc - yb, xc - xb, den_a, xc, yc, ya - yc, xa - xc, den_b,
                  depth[:, 0], depth[:, 1], depth[:, 2]], axis=-1)[tri]
    alpha = (-(x - k[:, 0]) * k[:, 2] + (y - k[:, 1]) * k[:, 3]) / k[:, 4]
    beta = (-(x - k[:, 5]) * k[:, 7] + (y - k[:, 6]) * k[:, 8]) / k[:, 9]
    z = alpha * k[:, 10] + beta * k[:, 11] + (1.0 - alpha - beta) * k[:, 12]
    f = flat[tri]
    if f.any():  # the literal form's centroid, with its arithmetic
        third = 1.0 / 3.0
        z[f] = third * k[f, 10] + third * k[f, 11] + third * k[f, 12]
    return z


def _sample_xy(x: NDArray, y: NDArray, s: NDArray, offs: NDArray, bits: int) -> NDArray:
    one = float(1 << bits)
    return np.stack([x + offs[s, 0] / one, y + offs[s, 1] / one], axis=-1)


def zbuffer_literal(fixed: NDArray, screen: NDArray, depth: NDArray, w_px: int, h_px: int, offs: NDArray,
                    bits: int) -> tuple[NDArray, NDArray]:
    """The course notes' z-buffer pseudo code, triangle by triangle: ``if (z < zbuffer[x, y])``.

    Coverage from the snapped triangle ``fixed``; depth from the exact one ``screen``.
    Depth buffer initialized to infinity; samples outside 0 <= z <= 1 are clipped (the
    far plane, per sample). Returns (zbuffer, primitive id) per sample, (H, W, S).
    """
    zbuf = np.full((h_px, w_px, len(offs)), np.inf)
    prim = np.full((h_px, w_px, len(offs)), -1, dtype=np.int64)
    for t in range(len(fixed)):
        fr = rasterize_fixed(fixed[t], w_px, h_px, offs, bits)
        if fr is None:
            continue
        n = len(fr.x)
        z = sample_depth(_sample_xy(fr.x, fr.y, fr.s, offs, bits), np.broadcast_to(screen[t], (n, 3, 2)),
                         np.broadcast_to(depth[t], (n, 3)))
        row = h_px - 1 - fr.y
        hit = (z < zbuf[row, fr.x, fr.s]) & (z >= 0.0) & (z <= 1.0)
        zbuf[row[hit], fr.x[hit], fr.s[hit]] = z[hit]
        prim[row[hit], fr.x[hit], fr.s[hit]] = t
    return zbuf, prim


def zbuffer(fixed: NDArray, screen: NDArray, depth: NDArray, w_px: int, h_px: int, offs: NDArray,
            bits: int, *, rasterize: Rasterizer = rasterize_batch,
            depth_offs: NDArray | None = None,
            store: Callable[[NDArray], NDArray] | None = None) -> tuple[NDArray, NDArray]:
    """Same result as :func:`zbuffer_literal`, all triangles at once.

    The sequential LESS test leaves at each sample the smallest z, and among equal z the
    earliest triangle: two unbuffered minimum reductions per sample give exactly that,
    without the loop. ``rasterize`` decides coverage (the fill rule; default
    :func:`oracle.raster.rasterize_batch`), ``depth_offs`` where depth is evaluated in
    each pixel (default: at each sample, ``offs``), ``store`` what the depth buffer keeps of
    each sample's depth (default: the float64 value itself).
    """
    n_s = len(offs)
    zbuf = np.full(h_px * w_px * n_s, np.inf)
    prim = np.full(h_px * w_px * n_s, -1, dtype=np.int64)
    fb = rasterize(fixed, w_px, h_px, offs, bits)
    if len(fb.tri):
        one = float(1 << bits)
        do = offs if depth_offs is None else depth_offs
        z = sample_depth_batch(screen, depth, fb.tri, fb.x + do[fb.s, 0] / one, fb.y + do[fb.s, 1] / one)
        keep = (z >= 0.0) & (z <= 1.0)
        if store is not None:
            z = store(z)
        sid = (((h_px - 1 - fb.y) * w_px + fb.x) * n_s + fb.s)[keep]
        z, tri = z[keep], fb.tri[keep]
        # smallest z per sample, then the earliest triangle among those at that z
        np.minimum.at(zbuf, sid, z)
        at_min = z == zbuf[sid]
        first_tri = np.full(zbuf.shape, np.iinfo(np.int64).max)
        np.minimum.at(first_tri, sid[at_min], tri[at_min])
        hit = first_tri != np.iinfo(np.int64).max
        prim[hit] = first_tri[hit]
    return zbuf.reshape(h_px, w_px, n_s), prim.reshape(h_px, w_px, n_s)


# ------------------------------------------------------------------ sample positions
@register("raster.sample_positions")
def positions_textbook(samples: str, offsets: NDArray) -> NDArray:
    """The sample positions of :func:`oracle.raster.sample_offsets`: the pixel center for
    ``point``, the Vulkan / D3D standard locations for ``msaaN``, an ordered grid for ``ssaaK``."""
    return offsets


@register("raster.sample_positions", "mirrored")
def positions_mirrored(samples: str, offsets: NDArray) -> NDArray:
    """The standard pattern mirrored vertically, ``(x, 1 - y)``: a pattern meant in image
    terms (y down) used in window terms (y up), as a GL renderer does with the bottom-left origin."""
    return np.stack([offsets[:, 0], 1.0 - offsets[:, 1]], axis=1)


@register("raster.sample_positions", "center")
def positions_center(samples: str, offsets: NDArray) -> NDArray:
    """Every sample at the pixel center (no sample pattern: multisampling antialiases nothing)."""
    return np.full_like(offsets, 0.5)


@register("raster.sample_positions", "corner")
def positions_corner(samples: str, offsets: NDArray) -> NDArray:
    """Samples half a pixel down-left, at the pixel's corner ``(x, y)`` instead of its
    center ``(x + 1/2, y + 1/2)`` (the pixel-center convention missed)."""
    return offsets - 0.5


@register("raster.sample_positions", "offset", param=True, default=(-0.5, -0.5))
def positions_offset(samples: str, offsets: NDArray, param=(-0.5, -0.5)) -> NDArray:
    """Every sample moved by ``param = (dx, dy)`` pixels (window axes, y up)."""
    return offsets + np.asarray(param, dtype=np.float64)


@register("raster.sample_positions", "positions", param=True, default=((0.5, 0.5),))
def positions_given(samples: str, offsets: NDArray, param=((0.5, 0.5),)) -> NDArray:
    """An arbitrary list of sample positions ``param`` [(x, y), ...] in [0, 1)^2 of the pixel
    (y up), e.g. a renderer's own MSAA pattern; their number replaces the scene's."""
    p = np.asarray(param, dtype=np.float64).reshape(-1, 2)
    if not np.all((p >= 0.0) & (p < 1.0)):
        raise ValueError("variant raster.sample_positions = positions: each (x, y) must be in [0, 1), "
                         f"got {p.tolist()}")
    return p


# ------------------------------------------------------------------ fill rule
@register("raster.fill_rule")
def fill_top_left(fixed: NDArray, w_px: int, h_px: int, offs: NDArray, bits: int) -> BatchFragments:
    """The top-left rule (D3D11 section 3.4.2.1, y down; :func:`oracle.raster.is_top_left`): a
    sample exactly on an edge belongs to the triangle whose top or left edge it is."""
    return rasterize_batch(fixed, w_px, h_px, offs, bits)


@register("raster.fill_rule", "inclusive")
def fill_inclusive(fixed: NDArray, w_px: int, h_px: int, offs: NDArray, bits: int) -> BatchFragments:
    """No fill rule, edges inclusive: a sample on an edge belongs to every triangle sharing it."""
    return rasterize_batch(fixed, w_px, h_px, offs, bits, top_left=False)


def _mirrored(fixed: NDArray, w_px: int, h_px: int, offs: NDArray, bits: int, axis: int) -> BatchFragments:
    """The top-left rule applied to the image mirrored along ``axis`` (0: x, 1: y), mapped back."""
    size = (w_px, h_px)[axis]
    f = fixed.copy()
    f[..., axis] = (size << bits) - f[..., axis]
    o = offs.copy()
    o[:, axis] = (1 << bits) - o[:, axis]
    fb = rasterize_batch(f, w_px, h_px, o, bits)
    if axis == 0:
        return dataclasses.replace(fb, x=size - 1 - fb.x)
    return dataclasses.replace(fb, y=size - 1 - fb.y)


@register("raster.fill_rule", "top_right")
def fill_top_right(fixed: NDArray, w_px: int, h_px: int, offs: NDArray, bits: int) -> BatchFragments:
    """The top-right rule: samples on a right edge (instead of a left one) are covered."""
    return _mirrored(fixed, w_px, h_px, offs, bits, 0)


@register("raster.fill_rule", "bottom_left")
def fill_bottom_left(fixed: NDArray, w_px: int, h_px: int, offs: NDArray, bits: int) -> BatchFragments:
    """The bottom-left rule: the top-left rule of a renderer whose y axis points the other way
    (a bottom edge, instead of a top one, owns its samples)."""
    return _mirrored(fixed, w_px, h_px, offs, bits, 1)


# ------------------------------------------------------------------ depth
@register("depth.test")
def depth_less(depth: NDArray) -> NDArray:
    """The LESS depth test: the nearest fragment wins (``if (z < zbuffer[x, y])``). The slot
    gives the key the LESS test compares: the window depth itself."""
    return depth


@register("depth.test", "greater")
def depth_greater(depth: NDArray) -> NDArray:
    """GREATER instead of LESS (or the buffer cleared to 0): the farthest fragment wins."""
    return 1.0 - depth


@register("depth.msaa_position")
def depth_at_samples(offs: NDArray, bits: int) -> NDArray:
    """Depth evaluated at each sample's own position (OpenGL 4.6 section 14.3.1)."""
    return offs


@register("depth.msaa_position", "pixel_center")
def depth_at_center(offs: NDArray, bits: int) -> NDArray:
    """Depth evaluated once at the pixel center and used for every sample (so intersecting
    surfaces resolve per pixel, not per sample)."""
    return np.full_like(offs, (1 << bits) // 2)


@register("depth.format")
def format_float64(z: NDArray) -> NDArray:
    """The depth buffer keeps each sample's window depth as computed (float64)."""
    return z


@register("depth.format", "float32")
def format_float32(z: NDArray) -> NDArray:
    """A D32F depth buffer: window depth rounded to float32 (about 6e-8 apart near 1)."""
    return cam.store_depth(z, "float32")


@register("depth.format", "unorm24")
def format_unorm24(z: NDArray) -> NDArray:
    """A D24 depth buffer: window depth rounded to a multiple of 1 / (2^24 - 1) (Vulkan 1.3
    section 3.9.3); depths closer than that tie and the earlier triangle wins."""
    return cam.store_depth(z, "unorm24")


@register("depth.format", "unorm16")
def format_unorm16(z: NDArray) -> NDArray:
    """A D16 depth buffer: window depth rounded to a multiple of 1 / 65535; depths closer than
    that tie and the earlier triangle wins (z-fighting)."""
    return cam.store_depth(z, "unorm16")


def sample_positions(scene: Scene, variants: Variants) -> NDArray:
    """The scene's sample offsets in the pixel (S, 2), y up, after the sample-position variant."""
    return np.asarray(variants.fn("raster.sample_positions")(scene.samples, sample_offsets(scene.samples)),
                      dtype=np.float64)


def rasterize(scene: Scene, prims: Primitives, offs: NDArray, variants: Variants) -> Raster:
    """Divide, viewport, snap, coverage and the z-buffer (the pseudo code) for every primitive."""
    bits = scene.subpixel_bits
    vp = cam.viewport(scene.width, scene.height)
    w = prims.clip[..., 3]  # (T, 3) > 0 after near clipping
    ndc = prims.clip[..., :3] / w[..., None]
    screen = np.einsum("ij,tkj->tki", vp[:2, :3], ndc) + vp[:2, 3]
    depth = cam.window_depth(ndc[..., 2])
    fixed = snap(screen, bits) if len(screen) else np.zeros((0, 3, 2), np.int64)
    key = variants.fn("depth.test")(depth)
    depth_offs = None if variants.is_textbook("depth.msaa_position") else \
        variants.fn("depth.msaa_position")(offs, bits)
    zbuf, prim = zbuffer(fixed, screen, key, scene.width, scene.height, offs, bits,
                         rasterize=variants.fn("raster.fill_rule"), depth_offs=depth_offs,
                         store=None if variants.is_textbook("depth.format") else variants.fn("depth.format"))
    return Raster(w, screen, depth, fixed, zbuf, prim)


def fixed_offsets(scene: Scene, variants: Variants) -> NDArray:
    """The sample offsets in fixed point (S, 2), as the rasterizer tests them."""
    return offsets_to_fixed(sample_positions(scene, variants), scene.subpixel_bits)
