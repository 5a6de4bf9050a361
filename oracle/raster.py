"""Triangle rasterization: seed "Rasterization", "Sampling", "Antialiasing", "z-buffer".

The seed samples ``inside(t, x, y)`` at pixel centers with "three cross products". The
oracle does the same with the conventions a rasterizer needs to be exact and
watertight, where the seed leaves the boundary "self-defined":

* vertices snapped to ``SUBPIXEL_BITS`` fixed-point bits (round half up), as GPUs do
  (OpenGL 4.6 section 14.6, "subpixel precision"; D3D11 3.4.2 uses 8 bits);
* integer edge functions, so the sign of every cross product is exact (hard case 1);
* the top-left fill rule (D3D11 3.4.2.1), restated for y-up screens: a sample exactly on
  an edge belongs to the triangle for which that edge is a top or a left edge, so a
  sample on a shared edge is covered exactly once;
* sample patterns: ``point`` (pixel center), ``msaaN`` (Vulkan 1.3 section 28.4,
  "standard sample locations", N = 1, 2, 4, 8, 16), ``msaaN(x y, ...)`` (N samples at
  the given positions, Vulkan's convention: origin at the pixel's upper-left corner, y
  down; what VK_EXT_sample_locations sets), ``ssaaK`` (a K x K ordered grid).

Screen coordinates are y up with the origin at the bottom-left (seed "Screen"), and
results are stored image-style, row 0 at the top: sample ``(x, y)`` lives at
``mask[H - 1 - y, x]``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

SUBPIXEL_BITS = 8
#: Largest |fixed-point coordinate| for which the edge functions, products of two
#: coordinate differences, are exact in int64 (differences <= 2^31, products <= 2^62).
MAX_FIXED = 2**30

# Vulkan 1.3, Table 43 "Standard sample locations", origin at the pixel's upper-left
# corner with y down. Converted to y up by y -> 1 - y in sample_offsets().
_VULKAN_LOCATIONS: dict[int, list[tuple[float, float]]] = {
    1: [(0.5, 0.5)],
    2: [(0.75, 0.75), (0.25, 0.25)],
    4: [(0.375, 0.125), (0.875, 0.375), (0.125, 0.625), (0.625, 0.875)],
    8: [
        (0.5625, 0.3125), (0.4375, 0.6875), (0.8125, 0.5625), (0.3125, 0.1875),
        (0.1875, 0.8125), (0.0625, 0.4375), (0.6875, 0.9375), (0.9375, 0.0625),
    ],
    16: [
        (0.5625, 0.5625), (0.4375, 0.3125), (0.3125, 0.625), (0.75, 0.4375),
        (0.1875, 0.375), (0.625, 0.8125), (0.8125, 0.6875), (0.6875, 0.1875),
        (0.375, 0.875), (0.5, 0.0625), (0.25, 0.125), (0.125, 0.75),
        (0.0, 0.5), (0.9375, 0.25), (0.875, 0.9375), (0.0625, 0.0),
    ],
}

_SAMPLES_RE = re.compile(r"^(point|analytic|msaa(\d+)(?:\(([^()]*)\))?|ssaa(\d+))$")


def standard_locations(n: int) -> list[tuple[float, float]]:
    """Vulkan 1.3 Table 43's ``n`` standard sample locations (D3D11's standard patterns),
    origin at the pixel's upper-left corner, y down."""
    if n not in _VULKAN_LOCATIONS:
        raise ValueError(f"standard sample locations exist for 1, 2, 4, 8, 16 samples, not {n}")
    return list(_VULKAN_LOCATIONS[n])


def custom_samples(positions: ArrayLike) -> str:
    """The sampling name ``msaaN(x y, ...)`` of N positions (Vulkan convention, y down from
    the pixel's upper-left corner), exact: each coordinate written with ``repr``."""
    p = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
    return f"msaa{len(p)}(" + ", ".join(f"{float(x)!r} {float(y)!r}" for x, y in p) + ")"


def _custom_locations(text: str, n: int) -> list[tuple[float, float]]:
    pts = []
    for item in text.split(","):
        parts = item.split()
        try:
            x, y = (float(c) for c in parts)
        except ValueError:
            raise ValueError(f"samples: msaa{n}(...): expected 'x y' pairs separated by commas, got {item!r}") from None
        if not (0.0 <= x < 1.0 and 0.0 <= y < 1.0):
            raise ValueError(f"samples: msaa{n}(...): position ({x:g}, {y:g}) is outside [0, 1)^2")
        pts.append((x, y))
    if len(pts) != n:
        raise ValueError(f"samples: msaa{n}(...) lists {len(pts)} positions, expected {n}")
    return pts


def parse_samples(samples: str) -> tuple[str, int]:
    """Split a sampling name into (kind, sample count): ``point`` (seed "Sampling": one sample at
    the pixel center), ``msaaN`` (seed "Supersampling (MSAA)"; Vulkan 1.3 section 28.4) or
    ``ssaaK`` (a K x K ordered grid: the seed's supersampling)."""
    m = _SAMPLES_RE.match(samples) if isinstance(samples, str) else None
    if not m:
        raise ValueError(
            f"samples: expected 'point', 'analytic', 'msaaN' (N in 1, 2, 4, 8, 16), 'msaaN(x y, ...)' "
            f"or 'ssaaK' (K in 1..16), got {samples!r}"
        )
    if m.group(1) in ("point", "analytic"):
        return m.group(1), 1
    if m.group(2) is not None:
        n = int(m.group(2))
        if n not in _VULKAN_LOCATIONS:
            raise ValueError(f"samples: msaa count must be 1, 2, 4, 8 or 16, got {n}")
        if m.group(3) is not None:
            _custom_locations(m.group(3), n)
        return "msaa", n
    k = int(m.group(4))
    if not 1 <= k <= 16:
        raise ValueError(f"samples: ssaa grid size must be in 1..16, got {k}")
    return "ssaa", k * k


def sample_offsets(samples: str = "point") -> NDArray[np.float64]:
    """Sample positions inside a pixel, (S, 2), y up, relative to its bottom-left corner.

    ``point`` is the pixel center (0.5, 0.5) (seed "Pixel (x, y) is centered at
    (x+0.5, y+0.5)"); ``msaaN`` the Vulkan standard locations; ``ssaaK`` the centers of a
    K x K grid of subpixels (ordered-grid supersampling); ``msaaN(x y, ...)`` the positions
    given (y down from the upper-left corner, as Vulkan's table), converted the same way.
    """
    kind, n = parse_samples(samples)
    if kind in ("point", "analytic"):  # analytic coverage still evaluates depth at the center
        return np.array([[0.5, 0.5]])
    if kind == "msaa":
        m = _SAMPLES_RE.match(samples)
        loc = np.array(_custom_locations(m.group(3), n) if m.group(3) is not None else _VULKAN_LOCATIONS[n],
                       dtype=np.float64)
        return np.stack([loc[:, 0], 1.0 - loc[:, 1]], axis=1)
    k = int(round(np.sqrt(n)))
    c = (np.arange(k) + 0.5) / k
    gx, gy = np.meshgrid(c, c[::-1])
    return np.stack([gx.ravel(), gy.ravel()], axis=1)


def snap(xy: ArrayLike, bits: int = SUBPIXEL_BITS) -> NDArray[np.int64]:
    """Snap screen positions to fixed point with ``bits`` fractional bits (round half up).

    OpenGL 4.6 section 14.6: window coordinates are "converted to fixed point with a
    specified number of bits" of subpixel precision before rasterization.
    """
    a = np.asarray(xy, dtype=np.float64)
    if not np.all(np.isfinite(a)):
        raise ValueError("snap: screen positions must be finite")
    lim = 2.0 ** (62 - bits) / 4
    if np.any(np.abs(a) > lim):
        raise ValueError(f"snap: screen positions must be within +-{lim:g} px (clip first)")
    return np.floor(a * (1 << bits) + 0.5).astype(np.int64)


def edge_function(a: ArrayLike, b: ArrayLike, p: ArrayLike) -> NDArray:
    """The 2-D cross product ``AB x AP`` (z component): > 0 when P is left of A->B.

    Seed "Determine left/right, inside/outside" (three cross products). Exact when the
    inputs are integers (int64 keeps products of 30-bit coordinates exact).
    """
    a, b, p = np.asarray(a), np.asarray(b), np.asarray(p)
    return (b[..., 0] - a[..., 0]) * (p[..., 1] - a[..., 1]) - (b[..., 1] - a[..., 1]) * (
        p[..., 0] - a[..., 0]
    )


def is_top_left(a: ArrayLike, b: ArrayLike) -> bool:
    """Whether the directed edge a->b of a counterclockwise (y-up) triangle is top or left.

    D3D11 3.4.2.1 (y down): a top edge is horizontal with the interior below it; a left
    edge is not horizontal and on the left side of the triangle. With y up and the
    interior left of every edge, a top edge runs in -x (``dy == 0, dx < 0``) and a left
    edge runs downward (``dy < 0``).
    """
    dx = int(b[0]) - int(a[0])
    dy = int(b[1]) - int(a[1])
    return (dy == 0 and dx < 0) or dy < 0


def _check_exact(v: NDArray[np.int64]) -> None:
    if v.size and int(np.abs(v).max()) > MAX_FIXED:
        raise ValueError(f"rasterize: fixed-point coordinates must be within +-2^30 (got {int(np.abs(v).max())}), "
                         "else the int64 edge functions overflow; clip to a guard band first "
                         "(oracle.pipeline.guard_band_px)")


@dataclass(frozen=True)
class Fragments:
    """Samples covered by one triangle.

    ``x``, ``y``: pixel indices (y up); ``s``: sample index; ``e``: (n, 3) integer edge
    values, ``e[:, i]`` opposite vertex i (so ``e / area2`` are the screen-space
    barycentrics); ``area2``: twice the signed area in fixed-point units squared;
    ``order``: the vertex order actually rasterized (clockwise input is swapped to
    counterclockwise, so it is (0, 1, 2) or (0, 2, 1)).
    """

    x: NDArray[np.int64]
    y: NDArray[np.int64]
    s: NDArray[np.int64]
    e: NDArray[np.int64]
    area2: int
    order: tuple[int, int, int]

    @property
    def barycentric(self) -> NDArray[np.float64]:
        """Screen-space barycentrics (n, 3) of the covered samples, in ``order``."""
        return self.e / float(self.area2)


def rasterize_fixed(
    v: NDArray[np.int64],
    width: int,
    height: int,
    offsets_fixed: NDArray[np.int64],
    bits: int = SUBPIXEL_BITS,
    top_left: bool = True,
) -> Fragments | None:
    """Rasterize one triangle given in fixed point; return its covered samples or None.

    Bounding-box traversal (seed "bounding box: faster in some case") over the pixels
    that can hold a sample, then ``inside`` by three exact edge functions. A zero-area
    triangle covers nothing (hard case 2). Clockwise triangles are rasterized with two
    vertices swapped so the fill rule is decided by geometry, not winding.
    """
    v = np.asarray(v, dtype=np.int64).reshape(3, 2)
    _check_exact(v)
    area2 = int(edge_function(v[0], v[1], v[2]))
    if area2 == 0:
        return None
    order = (0, 1, 2) if area2 > 0 else (0, 2, 1)
    v = v[list(order)]
    area2 = abs(area2)
    one = 1 << bits
    x0 = max(0, int(v[:, 0].min()) >> bits)
    x1 = min(width - 1, int(v[:, 0].max()) >> bits)
    y0 = max(0, int(v[:, 1].min()) >> bits)
    y1 = min(height - 1, int(v[:, 1].max()) >> bits)
    if x0 > x1 or y0 > y1:
        return None
    px, py = np.meshgrid(np.arange(x0, x1 + 1), np.arange(y0, y1 + 1), indexing="xy")
    sx = (px.reshape(-1, 1) * one + offsets_fixed[:, 0]).ravel()
    sy = (py.reshape(-1, 1) * one + offsets_fixed[:, 1]).ravel()
    p = np.stack([sx, sy], axis=-1)
    # e[:, i] is the edge opposite vertex i: e0 = edge(v1, v2), e1 = edge(v2, v0), ...
    edges = ((1, 2), (2, 0), (0, 1))
    e = np.stack([edge_function(v[a], v[b], p) for a, b in edges], axis=-1)
    if top_left:
        bias = np.array([0 if is_top_left(v[a], v[b]) else 1 for a, b in edges], np.int64)
    else:
        bias = np.zeros(3, np.int64)
    inside = np.all(e - bias >= 0, axis=-1)
    if not inside.any():
        return None
    n_s = len(offsets_fixed)
    idx = np.nonzero(inside)[0]
    pix = idx // n_s
    return Fragments(
        x=px.ravel()[pix].astype(np.int64),
        y=py.ravel()[pix].astype(np.int64),
        s=(idx % n_s).astype(np.int64),
        e=e[idx],
        area2=area2,
        order=order,
    )


@dataclass(frozen=True)
class BatchFragments:
    """Samples covered by many triangles at once (the fast form of :func:`rasterize_fixed`).

    ``tri``: which triangle (index into the input); ``x``, ``y``, ``s`` as in
    :class:`Fragments`; ``e``: (n, 3) edge values in the triangle's rasterized order;
    ``area2``: (T,) twice the absolute area; ``swapped``: (T,) whether vertices 1 and 2
    were swapped to make the triangle counterclockwise.
    """

    tri: NDArray[np.int64]
    x: NDArray[np.int64]
    y: NDArray[np.int64]
    s: NDArray[np.int64]
    e: NDArray[np.int64]
    area2: NDArray[np.int64]
    swapped: NDArray[np.bool_]


def rasterize_batch(
    v: NDArray[np.int64],
    width: int,
    height: int,
    offsets_fixed: NDArray[np.int64],
    bits: int = SUBPIXEL_BITS,
    top_left: bool = True,
    chunk_rows: int = 1 << 20,
) -> BatchFragments:
    """Rasterize T fixed-point triangles (T, 3, 2) together; same samples as the loop.

    The literal form is :func:`rasterize_fixed`, one triangle at a time over its bounding
    box. This one walks rows: along a row of sample points (one triangle, one pixel row
    y, one sample s) each edge function is linear in the pixel index x,
    ``e(x) = A x + K`` with ``A = -dy 2^bits`` and ``K = dx (s_y - a_y) - dy (o_x - a_x)``,
    so the x that pass ``e - bias >= 0`` form an interval whose end is one exact integer
    division; the row's covered span is the intersection of the three intervals and the
    bounding box, and only covered samples are generated. The edge values are then
    evaluated at those samples, as the literal form does. ``chunk_rows`` bounds how
    many rows are handled at once (memory). ``tests/oracle/test_raster.py`` checks that
    both forms cover exactly the same samples with the same edge values.
    """
    v = np.asarray(v, dtype=np.int64).reshape(-1, 3, 2)
    _check_exact(v)
    area = edge_function(v[:, 0], v[:, 1], v[:, 2])
    swapped = area < 0
    v = v.copy()
    v[swapped] = v[swapped][:, [0, 2, 1]]
    area = np.abs(area)
    x0 = np.maximum(0, v[..., 0].min(axis=1) >> bits)
    x1 = np.minimum(width - 1, v[..., 0].max(axis=1) >> bits)
    y0 = np.maximum(0, v[..., 1].min(axis=1) >> bits)
    y1 = np.minimum(height - 1, v[..., 1].max(axis=1) >> bits)
    live = np.nonzero((area > 0) & (x0 <= x1) & (y0 <= y1))[0]
    n_s = len(offsets_fixed)
    rows = (y1 - y0 + 1)[live] * n_s  # (triangle, pixel row, sample) rows per live triangle
    out: list[tuple[NDArray, ...]] = []
    start = 0
    while start < len(live):  # chunks of whole triangles holding at most chunk_rows rows
        ends = np.cumsum(rows[start:])
        stop = start + max(1, int(np.searchsorted(ends, chunk_rows, side="right")))
        out.append(_row_spans(v, live[start:stop], rows[start:stop], x0, x1, y0, offsets_fixed, bits, top_left))
        start = stop
    if not out:
        z = np.zeros(0, np.int64)
        return BatchFragments(z, z, z, z, np.zeros((0, 3), np.int64), area, swapped)
    cat = [np.concatenate(parts) for parts in zip(*out, strict=True)]
    return BatchFragments(cat[0], cat[1], cat[2], cat[3], cat[4], area, swapped)


def _row_spans(v: NDArray, ts: NDArray, rows: NDArray, x0: NDArray, x1: NDArray, y0: NDArray,
               offsets_fixed: NDArray, bits: int, top_left: bool) -> tuple[NDArray, ...]:
    """The covered samples of triangles ``ts`` (counterclockwise, fixed point), row by row."""
    one = 1 << bits
    n_s = len(offsets_fixed)
    rt = np.repeat(ts, rows)  # the triangle of each row
    k = np.arange(len(rt)) - np.repeat(np.cumsum(rows) - rows, rows)
    ry, rs = y0[rt] + k // n_s, k % n_s
    sy = ry * one + offsets_fixed[rs, 1]
    ox = offsets_fixed[rs, 0]
    lo, hi = x0[rt], x1[rt]
    lines = []
    for a, b in ((1, 2), (2, 0), (0, 1)):  # e[:, i] is the edge opposite vertex i
        ax, ay = v[rt, a, 0], v[rt, a, 1]
        dx, dy = v[rt, b, 0] - ax, v[rt, b, 1] - ay
        slope = -dy * one
        icept = dx * (sy - ay) - dy * (ox - ax)
        bias = np.where(((dy == 0) & (dx < 0)) | (dy < 0), 0, 1) if top_left else 0
        need = bias - icept  # covered where slope * x >= need
        up, down = slope > 0, slope < 0
        lo = np.where(up, np.maximum(lo, -(-need // np.where(up, slope, 1))), lo)  # ceil(need / slope)
        hi = np.where(down, np.minimum(hi, -need // np.where(down, -slope, 1)), hi)  # floor(need / slope)
        hi = np.where((slope == 0) & (need > 0), lo - 1, hi)  # an edge parallel to the row, row outside
        lines.append((slope, icept))
    n = np.maximum(hi - lo + 1, 0)
    (nz,) = np.nonzero(n)
    cnt = n[nz]
    idx = np.repeat(nz, cnt)
    x = lo[idx] + np.arange(len(idx)) - np.repeat(np.cumsum(cnt) - cnt, cnt)
    e = np.stack([slope[idx] * x + icept[idx] for slope, icept in lines], -1)
    return rt[idx], x, ry[idx], rs[idx], e


def offsets_to_fixed(offsets: ArrayLike, bits: int = SUBPIXEL_BITS) -> NDArray[np.int64]:
    """Sample offsets in fixed point (OpenGL 4.6 section 14.6: sample positions are on the
    subpixel grid); raises if a location is not representable exactly."""
    o = np.asarray(offsets, dtype=np.float64) * (1 << bits)
    if not np.all(o == np.round(o)):
        raise ValueError(f"sample locations need more than {bits} subpixel bits")
    return o.astype(np.int64)


def inside(tri_xy: ArrayLike, x: ArrayLike, y: ArrayLike, bits: int = SUBPIXEL_BITS) -> NDArray:
    """The seed's sampling function ``inside(t, x, y)``: 1 if (x, y) is in triangle t.

    Seed "2D Sampling": three cross products with the same sign. Here exactly, on the
    snapped triangle and the snapped sample positions, with the top-left rule on edges.
    Returns an int array (0 or 1) shaped like ``x``.
    """
    v = snap(np.asarray(tri_xy, dtype=np.float64).reshape(3, 2), bits)
    _check_exact(v)
    area2 = int(edge_function(v[0], v[1], v[2]))
    xs = np.asarray(x, dtype=np.float64)
    out = np.zeros(np.broadcast(xs, np.asarray(y)).shape, dtype=np.int64)
    if area2 == 0:
        return out
    if area2 < 0:
        v = v[[0, 2, 1]]
    p = snap(np.stack(np.broadcast_arrays(xs, np.asarray(y, dtype=np.float64)), -1), bits)
    _check_exact(p)
    res = np.ones(out.shape, dtype=bool)
    for a, b in ((1, 2), (2, 0), (0, 1)):
        e = edge_function(v[a], v[b], p)
        res &= (e > 0) | ((e == 0) & is_top_left(v[a], v[b]))
    return res.astype(np.int64)


def coverage_mask(
    tri_xy: ArrayLike,
    width: int,
    height: int,
    samples: str = "point",
    bits: int = SUBPIXEL_BITS,
    top_left: bool = True,
) -> NDArray[np.bool_]:
    """Coverage of one triangle: bool (H, W, S), image-row order (row 0 at the top).

    ``tri_xy`` is (3, 2) screen positions in pixels (y up; pixel (x, y) centered at
    (x + 0.5, y + 0.5)); vertices may lie off screen. Seed "Rasterization" + the
    conventions in this module's docstring.

    >>> m = coverage_mask([[0, 0], [5, 0], [5, 5]], 5, 5)
    >>> int(m.sum())
    15
    """
    if width <= 0 or height <= 0:
        raise ValueError(f"coverage_mask: width and height must be positive, got {width}x{height}")
    offs = offsets_to_fixed(sample_offsets(samples), bits)
    mask = np.zeros((height, width, len(offs)), dtype=bool)
    f = rasterize_fixed(snap(np.asarray(tri_xy, dtype=np.float64).reshape(3, 2), bits),
                        width, height, offs, bits, top_left)
    if f is not None:
        mask[height - 1 - f.y, f.x, f.s] = True
    return mask


def _clip_halfplane(poly: NDArray, axis: int, bound: float, keep_below: bool) -> NDArray:
    """Clip a convex polygon (k, 2) to ``x[axis] <= bound`` (or ``>=``)."""
    if len(poly) == 0:
        return poly
    d = (bound - poly[:, axis]) if keep_below else (poly[:, axis] - bound)
    out = []
    k = len(poly)
    for i in range(k):
        j = (i + 1) % k
        if d[i] >= 0:
            out.append(poly[i])
        if (d[i] >= 0) != (d[j] >= 0):
            t = d[i] / (d[i] - d[j])
            out.append(poly[i] + t * (poly[j] - poly[i]))
    return np.array(out) if len(out) >= 3 else np.zeros((0, 2))


def _polygon_area(poly: NDArray) -> float:
    if len(poly) < 3:
        return 0.0
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def analytic_coverage(tri_xy: ArrayLike, width: int, height: int) -> NDArray[np.float64]:
    """Exact area of triangle-and-pixel for every pixel: float (H, W), image-row order.

    Seed "Antialiasing by averaging values in pixel area": convolving
    ``inside(triangle, x, y)`` with a 1-pixel box and sampling at pixel centers gives the
    covered area of each pixel. This is that limit, computed by clipping the triangle
    to each column strip and then each pixel row (exact up to float64 rounding), on the
    unsnapped triangle.
    """
    t = np.asarray(tri_xy, dtype=np.float64).reshape(3, 2)
    if not np.all(np.isfinite(t)):
        raise ValueError("analytic_coverage: triangle vertices must be finite")
    out = np.zeros((height, width))
    x0 = max(0, int(np.floor(t[:, 0].min())))
    x1 = min(width - 1, int(np.ceil(t[:, 0].max())) - 1)
    for x in range(x0, x1 + 1):
        strip = _clip_halfplane(_clip_halfplane(t, 0, x, False), 0, x + 1, True)
        if len(strip) == 0:
            continue
        y0 = max(0, int(np.floor(strip[:, 1].min())))
        y1 = min(height - 1, int(np.ceil(strip[:, 1].max())) - 1)
        for y in range(y0, y1 + 1):
            cell = _clip_halfplane(_clip_halfplane(strip, 1, y, False), 1, y + 1, True)
            out[height - 1 - y, x] = _polygon_area(cell)
    return out


def depth_test_less(z: NDArray, zbuffer: NDArray) -> NDArray[np.bool_]:
    """The z-buffer test, seed "z-buffer": ``if (z < zbuffer[x, y])`` (small z = closer).

    Initialize the buffer to infinity; with MSAA the test runs per sample (seed: "the
    depth is comparing between each sampling points, not pixel").
    """
    return z < zbuffer


# --------------------------------------------------------------------------- appended
def _clamp_mean(ta: NDArray, tb: NDArray) -> NDArray:
    """Mean of clamp(t, 0, 1) over t uniform in [ta, tb] (either order), exactly."""

    def prim(t: NDArray) -> NDArray:  # antiderivative of clamp(t, 0, 1)
        return np.where(t <= 0, 0.0, np.where(t >= 1, t - 0.5, 0.5 * t * t))

    d = tb - ta
    lo, hi = np.minimum(ta, tb), np.maximum(ta, tb)
    general = (prim(tb) - prim(ta)) / np.where(d == 0, 1.0, d)
    mid = np.clip(0.5 * (ta + tb), 0.0, 1.0)
    # a segment that stays on one linear piece of the clamp: its mean is the value at its
    # midpoint, and the difference quotient above would only add rounding (or divide by 0)
    flat = (hi <= 0) | (lo >= 1) | ((lo >= 0) & (hi <= 1)) | (np.abs(d) < 1e-12)
    return np.where(flat, np.where(hi <= 0, 0.0, np.where(lo >= 1, 1.0, mid)), general)


def analytic_coverage_fast(tri_xy: ArrayLike, width: int, height: int) -> NDArray[np.float64]:
    """Exact area of triangle-and-pixel for every pixel, (H, W) image-row order: the fast,
    vectorized form of :func:`analytic_coverage` (seed "Antialiasing by averaging values in
    pixel area"), equal to it up to float64 rounding (``tests/oracle/test_raster.py``).

    By Green's theorem the area of polygon-and-pixel is ``-sum_edges int chi(x)
    clamp(y(x) - y0, 0, 1) dx`` (signed by the edge's direction in x) for a
    counterclockwise polygon and the pixel ``[x0, x0 + 1] x [y0, y0 + 1]``; each edge's
    integral over a pixel column is the column's x-overlap times the mean of a clamped
    linear function, in closed form. Screen space y up, on the unsnapped triangle.
    """
    t = np.asarray(tri_xy, dtype=np.float64).reshape(3, 2)
    if not np.all(np.isfinite(t)):
        raise ValueError("analytic_coverage_fast: triangle vertices must be finite")
    out = np.zeros((height, width))
    cross = (t[1, 0] - t[0, 0]) * (t[2, 1] - t[0, 1]) - (t[1, 1] - t[0, 1]) * (t[2, 0] - t[0, 0])
    if cross == 0:
        return out
    x0, x1 = max(0, int(np.floor(t[:, 0].min()))), min(width - 1, int(np.ceil(t[:, 0].max())) - 1)
    y0, y1 = max(0, int(np.floor(t[:, 1].min()))), min(height - 1, int(np.ceil(t[:, 1].max())) - 1)
    if x0 > x1 or y0 > y1:
        return out
    cols = np.arange(x0, x1 + 1, dtype=np.float64)[None, :]  # (1, nx)
    rows = np.arange(y0, y1 + 1, dtype=np.float64)[:, None]  # (ny, 1)
    acc = np.zeros((y1 - y0 + 1, x1 - x0 + 1))
    for i in range(3):
        (xa, ya), (xb, yb) = t[i], t[(i + 1) % 3]
        if xa == xb:  # a vertical edge bounds no area under itself
            continue
        lo = np.maximum(cols, min(xa, xb))
        hi = np.minimum(cols + 1.0, max(xa, xb))
        width_x = np.maximum(hi - lo, 0.0)
        m = (yb - ya) / (xb - xa)
        ylo, yhi = ya + m * (lo - xa), ya + m * (hi - xa)
        acc += np.sign(xb - xa) * width_x * _clamp_mean(ylo - rows, yhi - rows)
    acc *= -np.sign(cross)
    # below the triangle's lowest row the clamp is 1 for every edge, which sums to 0: the
    # bounding box is exact. Rows are y up: row y lives at out[height - 1 - y].
    out[height - 1 - y1:height - y0, x0:x1 + 1] = np.clip(acc, 0.0, 1.0)[::-1]
    return out


@dataclass(frozen=True)
class FloatFragments:
    """Pixel centers covered by triangles under :func:`rasterize_float`.

    ``tri``: which triangle; ``x``, ``y``: pixel indices (y up); ``e``: (n, 3) edge values
    in the working dtype, in the triangle's rasterized (counterclockwise) order;
    ``area2``: (T,) twice the absolute area in that dtype; ``swapped``: (T,) whether
    vertices 1 and 2 were swapped.
    """

    tri: NDArray[np.int64]
    x: NDArray[np.int64]
    y: NDArray[np.int64]
    e: NDArray[np.floating]
    area2: NDArray[np.floating]
    swapped: NDArray[np.bool_]

    @property
    def barycentric(self) -> NDArray[np.floating]:
        """Screen-space barycentrics ``e_i / (e_0 + e_1 + e_2)`` (n, 3), in the working dtype
        (the sum, not ``area2``: what a float rasterizer without exact arithmetic divides by)."""
        return self.e / np.sum(self.e, axis=-1, keepdims=True)


def rasterize_float(
    tri_xy: ArrayLike,
    width: int,
    height: int,
    dtype: type | np.dtype = np.float32,
    top_left: bool = False,
    chunk_samples: int = 1 << 22,
) -> FloatFragments:
    """Point-sample T triangles (T, 3, 2) with floating-point edge functions in ``dtype``.

    What a naive renderer does, for measuring the oracle's exact fixed-point raster against
    it: seed "Triangle rasterization" (``image[x, y] = inside(tri, x + 0.5, y + 0.5)``, "use
    three cross products"), with the vertices and the pixel centers rounded to ``dtype``
    and every edge function ``(B - A) x (P - A)`` computed in it (NumPy keeps float32
    arithmetic in float32, without fused multiply-add). No snapping. A sample is inside when
    all three values are ``>= 0`` (``top_left=False``: a sample on a shared edge is covered
    by both triangles) or, with ``top_left=True``, ``> 0`` or ``== 0`` on a top or left edge
    (D3D11 3.4.2.1, as :func:`is_top_left`). A triangle whose ``dtype`` area is 0 covers
    nothing; clockwise ones are swapped to counterclockwise as in :func:`rasterize_batch`.
    Screen y up; fragments as :class:`FloatFragments`.
    """
    dt = np.dtype(dtype)
    if dt.kind != "f":
        raise ValueError(f"rasterize_float: dtype must be a floating type, got {dt}")
    t64 = np.asarray(tri_xy, dtype=np.float64).reshape(-1, 3, 2)
    if not np.all(np.isfinite(t64)):
        raise ValueError("rasterize_float: triangle vertices must be finite")
    v = t64.astype(dt)
    area = edge_function(v[:, 0], v[:, 1], v[:, 2])
    swapped = area < 0
    v = v.copy()
    v[swapped] = v[swapped][:, [0, 2, 1]]
    area = np.abs(area)
    # the box only bounds the search; pixel centers outside the triangle fail the test anyway
    vx, vy = v[..., 0].astype(np.float64), v[..., 1].astype(np.float64)
    x0 = np.maximum(0, np.floor(vx.min(axis=1) - 0.5)).astype(np.int64)
    x1 = np.minimum(width - 1, np.ceil(vx.max(axis=1) - 0.5)).astype(np.int64)
    y0 = np.maximum(0, np.floor(vy.min(axis=1) - 0.5)).astype(np.int64)
    y1 = np.minimum(height - 1, np.ceil(vy.max(axis=1) - 0.5)).astype(np.int64)
    live = np.nonzero((area > 0) & (x0 <= x1) & (y0 <= y1))[0]
    half = dt.type(0.5)
    out: list[tuple[NDArray, ...]] = []
    bw, bh = x1 - x0 + 1, y1 - y0 + 1
    order = live[np.argsort((bw * bh)[live], kind="stable")]  # similar sizes share padding
    start = 0
    while start < len(order):
        gw, gh = int(bw[order[start]]), int(bh[order[start]])
        stop = start + 1
        while stop < len(order):
            k = order[stop]
            nw, nh = max(gw, int(bw[k])), max(gh, int(bh[k]))
            if (stop - start + 1) * nw * nh > chunk_samples:
                break
            gw, gh, stop = nw, nh, stop + 1
        ts = order[start:stop]
        start = stop
        gx, gy = np.meshgrid(np.arange(gw), np.arange(gh), indexing="xy")
        px = x0[ts, None] + gx.ravel()[None, :]  # (c, P)
        py = y0[ts, None] + gy.ravel()[None, :]
        inside = (px <= x1[ts, None]) & (py <= y1[ts, None])
        sx, sy = px.astype(dt) + half, py.astype(dt) + half
        vt = v[ts]
        es = []
        for a, b in ((1, 2), (2, 0), (0, 1)):
            ax, ay = vt[:, a, 0, None], vt[:, a, 1, None]
            dx, dy = (vt[:, b, 0] - vt[:, a, 0])[:, None], (vt[:, b, 1] - vt[:, a, 1])[:, None]
            e = dx * (sy - ay) - dy * (sx - ax)
            if top_left:
                tl = ((dy == 0) & (dx < 0)) | (dy < 0)
                inside &= (e > 0) | ((e == 0) & tl)
            else:
                inside &= e >= 0
            es.append(e)
        c, p = np.nonzero(inside)
        out.append((ts[c], px[c, p], py[c, p], np.stack([e[c, p] for e in es], -1)))
    if not out:
        z = np.zeros(0, np.int64)
        return FloatFragments(z, z, z, np.zeros((0, 3), dt), area, swapped)
    cat = [np.concatenate(parts) for parts in zip(*out, strict=True)]
    return FloatFragments(cat[0].astype(np.int64), cat[1].astype(np.int64), cat[2].astype(np.int64), cat[3],
                          area, swapped)
