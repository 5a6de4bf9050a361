"""Shadow mapping: seed "Shadow mapping", and the exact ray-traced visibility it approximates.

Seed: "the point NOT in shadow must be seen BOTH by the light and by the camera".
Step 1: render the depth image from the light (:func:`depth_map`). Step 2: project the
points visible from the eye back to the light (:func:`project_to_light`) and compare
their light depth with the map (:func:`shadow_test`): equal means visible, larger means
blocked. The seed's problem 3 ("equality comparison of floating point depth values ...
scale, bias, tolerance"; shadow acne) is handled with GL's depth offset: visible iff
``d_light <= map + bias``, ``bias = constant + slope_factor * m`` (OpenGL 4.6 section
14.6.5, eq. 14.13; docs/CONVENTIONS.md), optionally filtered by percentage-closer filtering
(:func:`pcf`, Reeves, Salesin and Cook 1987).

The truth the map is measured against is :func:`ray_visible`: a shadow ray per point,
with the watertight ray-triangle test of Woop, Benthin and Wald (JCGT 2013) and a tie
rule that makes a ray through a shared edge or vertex hit exactly one triangle.

Conventions (docs/CONVENTIONS.md): light window coordinates like the camera's: x right, y up,
``[-1, 1]^2 -> [0, W] x [0, H]``, texel (x, y) centred at ``(x + 0.5, y + 0.5)``, depth
``d = (1 - z_ndc) / 2`` in [0, 1] (small = closer); maps are stored image-style,
``map[H - 1 - y, x]``, cleared to 1.0 (glClearDepth's default).
"""

from __future__ import annotations

import hashlib

import numpy as np
from numpy.typing import ArrayLike, NDArray

from oracle.camera import FAR_PLANE, NEAR_PLANE, clip_triangle, look_at, orthographic, perspective
from oracle.vector import normalize

Array = NDArray[np.float64]
Bool = NDArray[np.bool_]


def _size(size) -> tuple[int, int]:
    if np.isscalar(size):
        w = h = size
    else:
        if len(size) != 2:
            raise ValueError(f"size: expected an int or (width, height), got {size!r}")
        w, h = size
    if int(w) != w or int(h) != h or int(w) < 1 or int(h) < 1:
        raise ValueError(f"size: width and height must be integers >= 1, got {size!r}")
    return int(w), int(h)


def _vec3(x: ArrayLike, name: str) -> Array:
    a = np.asarray(x, dtype=np.float64)
    if a.ndim == 0 or a.shape[-1] != 3:
        raise ValueError(f"{name}: expected 3 components on the last axis, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: components must be finite")
    return a


def _triangles(tris: ArrayLike) -> Array:
    t = np.asarray(tris, dtype=np.float64)
    if t.ndim == 2 and t.shape == (3, 3):
        t = t[None]
    if t.ndim != 3 or t.shape[1:] != (3, 3):
        raise ValueError(f"triangles: expected shape (T, 3, 3), got {t.shape}")
    if not np.all(np.isfinite(t)):
        raise ValueError("triangles: coordinates must be finite")
    return t


def _auto_up(direction: Array) -> Array:
    """World +y, or +z when the light looks (nearly) straight along y."""
    d = direction / np.linalg.norm(direction)
    return np.array([0.0, 0.0, 1.0]) if abs(d[1]) > 0.999 else np.array([0.0, 1.0, 0.0])


# --------------------------------------------------------------------------- pass 1
def light_view_projection(
    kind: str,
    eye: ArrayLike,
    target: ArrayLike,
    up: ArrayLike | None = None,
    *,
    near: float,
    far: float,
    half_size: float | tuple[float, float] | None = None,
    fov_y: float | None = None,
    aspect: float = 1.0,
) -> Array:
    """The light's view-projection matrix ``P @ V`` for the shadow pass (seed step 1).

    ``V = camera.look_at(eye, target, up)``: the light looks from ``eye`` towards
    ``target`` (``up`` defaults to +y, or +z when the light looks along y).

    * ``kind="directional"``: orthographic (parallel rays), ``P = camera.orthographic(
      -hx, hx, -hy, hy, -near, -far)`` with ``half_size = h`` or ``(hx, hy)``; the eye is
      any point behind the scene along the light direction.
    * ``kind="spot"``: perspective from a point light,
      ``P = camera.perspective(fov_y, aspect, near, far)`` (fov_y in radians).

    ``near`` and ``far`` are positive distances from the eye along the view direction.
    """
    e = _vec3(eye, "eye").reshape(3)
    tg = _vec3(target, "target").reshape(3)
    if np.linalg.norm(tg - e) < 1e-12:
        raise ValueError("target: must differ from eye (the light needs a view direction)")
    u = _auto_up(tg - e) if up is None else _vec3(up, "up").reshape(3)
    if not (0.0 <= near < far and np.isfinite(far)):
        raise ValueError(f"near, far: need 0 <= near < far < inf, got near={near}, far={far}")
    v = look_at(e, tg, u)
    if kind == "directional":
        if half_size is None:
            raise ValueError("half_size: required for a directional light (ortho half extent)")
        hx, hy = (half_size, half_size) if np.isscalar(half_size) else half_size
        if not (hx > 0 and hy > 0):
            raise ValueError(f"half_size: must be > 0, got {half_size!r}")
        p = orthographic(-hx, hx, -hy, hy, -float(near), -float(far))
    elif kind == "spot":
        if fov_y is None:
            raise ValueError("fov_y: required for a spot light (radians, in (0, pi))")
        if near <= 0:
            raise ValueError(f"near: must be > 0 for a spot light, got {near}")
        p = perspective(fov_y, aspect, near, far)
    else:
        raise ValueError(f"kind: expected 'directional' or 'spot', got {kind!r}")
    return p @ v


def _to_window(clip: Array, w: int, h: int) -> Array:
    ndc = clip[..., :3] / clip[..., 3:4]
    return np.stack(
        [(ndc[..., 0] + 1.0) * 0.5 * w, (ndc[..., 1] + 1.0) * 0.5 * h, (1.0 - ndc[..., 2]) * 0.5],
        axis=-1,
    )


def project_to_light(
    points: ArrayLike, light_vp: ArrayLike, size
) -> tuple[Array, Bool]:
    """Project world points into the light's window, seed "Step 2: project to light".

    Returns ``(coords, in_frustum)``: coords (..., 3) = ``(x_w, y_w, d)`` with
    ``x_w = (x_ndc + 1) W / 2``, ``y_w = (y_ndc + 1) H / 2`` and ``d = (1 - z_ndc) / 2``;
    ``in_frustum`` is False for points behind a spot light (clip ``w <= 0``) or outside the
    map or its depth range; their coords are meaningless (finite, not NaN).
    """
    p = _vec3(points, "points")
    m = np.asarray(light_vp, dtype=np.float64)
    if m.shape != (4, 4):
        raise ValueError(f"light_vp: expected a 4x4 matrix, got shape {m.shape}")
    w, h = _size(size)
    clip = np.concatenate([p, np.ones(p.shape[:-1] + (1,))], axis=-1) @ m.T
    ok = clip[..., 3] > 0
    safe = np.where(ok[..., None], clip, np.array([0.0, 0.0, 0.0, 1.0]))
    win = _to_window(safe, w, h)
    inside = (
        ok
        & (win[..., 0] >= 0) & (win[..., 0] < w)
        & (win[..., 1] >= 0) & (win[..., 1] < h)
        & (win[..., 2] >= 0) & (win[..., 2] <= 1)
    )
    return win, inside


def depth_map(
    triangles: ArrayLike, light_vp: ArrayLike, size, *, literal: bool = False
) -> tuple[Array, Array]:
    """Render the shadow map: the depth image from the light (seed "Step 1").

    A small z-buffer rasterizer, not the pipeline's: triangles are clipped against the
    near and far planes in homogeneous space (:func:`oracle.camera.clip_triangle`), then
    every texel centre ``(x + 0.5, y + 0.5)`` inside or *on the edge of* a triangle (either
    winding; float64 edge functions) receives the triangle's window depth, interpolated
    linearly in screen space, if it is less than the stored one (LESS). Counting edge
    samples for every triangle that touches them (instead of a top-left rule) leaves no
    gaps on shared edges; the depth test keeps the nearest. Zero-area triangles (edge-on
    to the light) produce no texels and no NaN.

    Returns ``(depth, slope)``, both (H, W) image-style: depth cleared to 1.0, and ``m``,
    the maximum depth slope of the winning triangle in depth units per texel,
    ``m = sqrt((dz/dx_w)^2 + (dz/dy_w)^2)`` (GL 4.6 section 14.6.5), 0 where empty.
    """
    win, w, h = _light_window_triangles(triangles, light_vp, size)
    depth = np.ones((h, w))
    slope = np.zeros((h, w))
    _draw_depth(win, depth, slope, literal)
    return depth, slope


def _draw_depth(win: Array, depth: Array, slope: Array, literal: bool = False) -> None:
    """Draw the window triangles ``win`` (n, 3, 3) in order into the maps (:func:`depth_map`)."""
    if literal or not np.all(np.abs(win) < 1e100):
        for v in win:
            _raster_depth(v, depth, slope)
        return
    # in drawing order: runs of small triangles at once, large ones over their boxes
    box = (np.ptp(win[..., 0], axis=1) + 1.0) * (np.ptp(win[..., 1], axis=1) + 1.0)
    large = np.nonzero(box > _BATCH_MAX_BOX)[0]
    start = 0
    for i in [*large.tolist(), len(win)]:
        if i > start:
            _raster_depth_batch(win[start:i], depth, slope)
        if i < len(win):
            _raster_depth_banded(win[i], depth, slope)
        start = i + 1


def _light_window_triangles(triangles: ArrayLike, light_vp: ArrayLike, size) -> tuple[Array, int, int]:
    """The triangles of :func:`depth_map` in the light's window, in drawing order: those
    inside the near and far planes, then the pieces :func:`oracle.camera.clip_triangle`
    leaves of the others; with the map's width and height."""
    tris = _triangles(triangles)
    m = np.asarray(light_vp, dtype=np.float64)
    if m.shape != (4, 4):
        raise ValueError(f"light_vp: expected a 4x4 matrix, got shape {m.shape}")
    w, h = _size(size)
    clip = np.concatenate([tris, np.ones(tris.shape[:2] + (1,))], axis=-1) @ m.T  # (T, 3, 4)
    inside_all = np.all((clip @ NEAR_PLANE >= 0) & (clip @ FAR_PLANE >= 0), axis=1)
    pieces: list[Array] = list(clip[inside_all])
    for c in clip[~inside_all]:
        pieces.extend(piece for piece, _ in clip_triangle(c, [NEAR_PLANE, FAR_PLANE]))
    return _to_window(np.array(pieces).reshape(-1, 3, 4), w, h), w, h


#: :meth:`DepthMapTexels.require` draws the whole map (:func:`depth_map`'s way) when
#: asked for more than 1 / this of its texels at once (repeats counted).
_WHOLE_MAP_SHARE = 8


class DepthMapTexels:
    """:func:`depth_map`'s two maps, each texel computed when it is first asked for.

    Step 2 reads only the texels the shading points project to (and their PCF
    neighbours, :func:`pcf_texels`): a few thousand of a 1024^2 map. :meth:`require`
    fills ``depth`` and ``slope`` (H, W) at the texels given, to the bit what
    :func:`depth_map` stores there (tested, ties and edge samples included); the other
    texels keep the clear values 1.0 and 0 and must not be read.

    Per texel the z-buffer loop's result is the first fragment in drawing order whose
    depth is the minimum over the texel's fragments, if below the clear value 1.0 (LESS
    against the stored minimum so far); the fragments are those of the exact row spans
    (:func:`_row_spans`, the coverage test ``e_k >= 0`` of :func:`_raster_depth`) that
    hold a required texel, with the same operations for their edge values and depth.
    """

    def __init__(self, triangles: ArrayLike, light_vp: ArrayLike, size) -> None:
        self.win, w, h = _light_window_triangles(triangles, light_vp, size)
        self.light_vp = np.asarray(light_vp, dtype=np.float64)
        self.shape = (h, w)
        self.depth = np.ones((h, w))
        self.slope = np.zeros((h, w))
        self.known = np.zeros(h * w, dtype=bool)
        self.complete = False  # every texel known: the whole map was drawn
        self._small = bool(np.all(np.abs(self.win) < 1e100))  # no product overflows
        self._spans: tuple | None = None

    def require_points(self, points: ArrayLike, kernel: int = 1) -> None:
        """Make the maps exact at the texels :func:`shadow_map_visibility` reads for world
        ``points`` (..., 3) with a k x k PCF kernel: :func:`pcf_texels` of their
        :func:`project_to_light` coordinates (the whole map at once when those are many)."""
        if self.complete:
            return
        h, w = self.shape
        if np.prod(np.shape(points)[:-1]) * int(kernel) ** 2 * _WHOLE_MAP_SHARE >= h * w:
            self._draw_whole()
            return
        coords, _ = project_to_light(points, self.light_vp, (w, h))
        self.require(pcf_texels(coords, (w, h), kernel))

    def require(self, texels: ArrayLike) -> None:
        """Make ``depth`` and ``slope`` exact at ``texels``: flat indices into the
        image-style (H, W) maps, ``(H - 1 - y) W + x`` for texel (x, y), any shape."""
        if self.complete:
            return
        h, w = self.shape
        asked = np.asarray(texels, dtype=np.int64).reshape(-1)
        if asked.size * _WHOLE_MAP_SHARE >= h * w or not self._small:
            self._draw_whole()  # much of the map asked for (or products could overflow)
            return
        flat = np.unique(asked)
        flat = flat[~self.known[flat]]
        if flat.size == 0:
            return
        self.known[flat] = True
        if self._spans is None:
            self._spans = (_row_spans(self.win, w, h) if len(self.win) else None) or ()
        if not self._spans:
            return
        d, m = _depth_at_texels(self.win, self._spans, w, h, flat)
        self.depth.reshape(-1)[flat], self.slope.reshape(-1)[flat] = d, m

    def _draw_whole(self) -> None:
        """Every texel, :func:`depth_map`'s way."""
        self.depth[:], self.slope[:] = 1.0, 0.0
        _draw_depth(self.win, self.depth, self.slope)
        self.known[:], self.complete = True, True


def _depth_at_texels(v: Array, spans: tuple, w: int, h: int, flat: NDArray[np.int64]) -> tuple[Array, Array]:
    """Depth and slope at the sorted, distinct flat texels ``flat`` of the triangles ``v``
    (n, 3, 3) drawn in order into a cleared w x h map (see :class:`DepthMapTexels`)."""
    area2, tri, row, coef, left, right = spans
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    base = (h - 1 - row) * w  # the flat index of the row's texel x = 0
    a = np.searchsorted(flat, base + left, side="left")
    cnt = np.maximum(np.searchsorted(flat, base + right, side="right") - a, 0)
    fr = np.repeat(np.arange(tri.size), cnt)  # the (triangle, row) of each fragment
    pos = np.repeat(a - (np.cumsum(cnt) - cnt), cnt) + np.arange(fr.size)  # its texel in flat
    px = flat[pos] - base[fr] + 0.5
    e = [s_[fr] * (c[fr] - b[fr] * (px - xa[fr])) for s_, c, b, xa in coef]
    ft = tri[fr]
    zz = (e[0] * z[ft, 0] + e[1] * z[ft, 1] + e[2] * z[ft, 2]) / np.abs(area2[ft])
    ok = np.nonzero(zz < 1.0)[0]  # LESS against the clear value
    best = np.full(flat.size, np.inf)
    np.minimum.at(best, pos[ok], zz[ok])
    ok = ok[zz[ok] == best[pos[ok]]]
    first = np.full(flat.size, fr.size)
    np.minimum.at(first, pos[ok], ok)  # fragments are in drawing order
    hit = np.nonzero(first < fr.size)[0]
    wf = first[hit]
    t = ft[wf]
    dzdx = ((z[t, 1] - z[t, 0]) * (y[t, 2] - y[t, 0]) - (z[t, 2] - z[t, 0]) * (y[t, 1] - y[t, 0])) / area2[t]
    dzdy = ((z[t, 2] - z[t, 0]) * (x[t, 1] - x[t, 0]) - (z[t, 1] - z[t, 0]) * (x[t, 2] - x[t, 0])) / area2[t]
    depth, slope = np.ones(flat.size), np.zeros(flat.size)
    depth[hit] = zz[wf]
    slope[hit] = np.hypot(dzdx, dzdy)
    return depth, slope


def depth_map_literal(triangles: ArrayLike, light_vp: ArrayLike, size) -> tuple[Array, Array]:
    """:func:`depth_map` drawn one triangle at a time over its whole bounding box (the
    literal form of the z-buffer loop; the fast form is tested equal to it bit for bit)."""
    return depth_map(triangles, light_vp, size, literal=True)


_EDGES = ((1, 2), (2, 0), (0, 1))  # edge k is opposite vertex k: from vertex A to vertex B
#: Triangles whose bounding box holds more texels than this are drawn over the whole box
#: (:func:`_raster_depth`: dense broadcast passes beat gathers there; measured on the
#: shadow-map scenes: 14 large triangles 29 ms that way, 113 ms row-walked; the 320 small
#: ones 18 ms one at a time, 8 ms row-walked together).
_BATCH_MAX_BOX = 4096.0


def _row_spans(v: Array, w: int, h: int):
    """Per (triangle, row) of ``v`` (n, 3, 3) in window coordinates of a w x h map: the
    triangle, the row, its edge coefficients and the exact covered columns
    ``left..right`` (empty when ``left > right``) that :func:`_raster_depth`'s test
    ``e_k >= 0`` gives; None when no triangle has a texel. The edge value along a row
    is ``e = s (c - b (p_x - x_A))``, with ``s`` the orientation and ``c``, ``b``
    constant along the row, as :func:`_raster_depth` computes it in floating point;
    rows are bisected with that expression (see :func:`_raster_depth_batch`)."""
    x, y = v[..., 0], v[..., 1]
    area2 = (x[:, 1] - x[:, 0]) * (y[:, 2] - y[:, 0]) - (x[:, 2] - x[:, 0]) * (y[:, 1] - y[:, 0])
    x0 = np.maximum(np.ceil(x.min(axis=1) - 0.5), 0).astype(np.int64)
    x1 = np.minimum(np.floor(x.max(axis=1) - 0.5), w - 1).astype(np.int64)
    y0 = np.maximum(np.ceil(y.min(axis=1) - 0.5), 0).astype(np.int64)
    y1 = np.minimum(np.floor(y.max(axis=1) - 0.5), h - 1).astype(np.int64)
    keep = np.nonzero((area2 != 0.0) & (x0 <= x1) & (y0 <= y1))[0]
    if keep.size == 0:
        return None
    rows = y1[keep] - y0[keep] + 1
    tri = np.repeat(keep, rows)  # one entry per (triangle, row)
    row = np.arange(tri.size) - np.repeat(np.cumsum(rows) - rows, rows) + y0[tri]
    py, sr = row + 0.5, np.where(area2[tri] > 0, 1.0, -1.0)
    lo, hi = x0[tri], x1[tri]
    coef = []
    for ia, ib in _EDGES:
        xa = x[tri, ia]
        coef.append((sr, (x[tri, ib] - xa) * (py - y[tri, ia]), y[tri, ib] - y[tri, ia], xa))
    left, right = lo.copy(), hi.copy()
    for s_, c, b, xa in coef:
        f_lo = s_ * (c - b * (lo + 0.5 - xa)) >= 0
        f_hi = s_ * (c - b * (hi + 0.5 - xa)) >= 0
        ia, ib = lo.copy(), hi.copy()  # on split rows: pred(ia) == f_lo != pred(ib)
        act = np.nonzero((f_lo != f_hi) & (hi - lo > 1))[0]
        while act.size:
            mid = (ia[act] + ib[act]) // 2
            same = (s_[act] * (c[act] - b[act] * (mid + 0.5 - xa[act])) >= 0) == f_lo[act]
            ia[act[same]], ib[act[~same]] = mid[same], mid[~same]
            act = act[ib[act] - ia[act] > 1]
        # this edge's columns on the row: [lo, hi], none, [lo, ia] or [ib, hi]
        left = np.maximum(left, np.where(f_lo, lo, np.where(f_hi, ib, hi + 1)))
        right = np.minimum(right, np.where(f_lo, np.where(f_hi, hi, ia), np.where(f_hi, hi, lo - 1)))
    return area2, tri, row, coef, left, right


def _raster_depth_batch(v: Array, depth: Array, slope: Array) -> None:
    """:func:`_raster_depth` for every triangle of ``v`` (n, 3, 3) in turn, computed at
    once (coordinates below 1e100, which the caller checks, so no product overflows).

    Row walk over exact spans: along a row of texel centres each edge value, as
    :func:`_raster_depth` computes it in floating point,
    ``e = s ((x_B - x_A)(p_y - y_A) - (y_B - y_A)(p_x - x_A))``, is monotone in the column
    (the rounded ``p_x - x_A`` is monotone, and a product with a constant and a
    difference from a constant keep it so), so ``e_k >= 0`` holds on one interval of the
    row's columns, found by bisection with that expression; the row's covered texels are
    the intersection of the three intervals. Only those are generated, with the same
    operations as the literal form for their edge values and depth. The z-test LESS in
    drawing order keeps, per texel, the first fragment whose depth equals the minimum
    over its fragments, if below the depth already stored; its triangle gives the slope."""
    h, w = depth.shape
    sp = _row_spans(v, w, h) if v.shape[0] else None
    if sp is None:
        return
    area2, tri, row, coef, left, right = sp
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    cnt = np.maximum(right - left + 1, 0)
    fr = np.repeat(np.arange(tri.size), cnt)  # the row of each fragment
    px = (np.arange(fr.size) - np.repeat(np.cumsum(cnt) - cnt, cnt) + left[fr]) + 0.5
    e = [s_[fr] * (c[fr] - b[fr] * (px - xa[fr])) for s_, c, b, xa in coef]
    ft = tri[fr]
    zz = (e[0] * z[ft, 0] + e[1] * z[ft, 1] + e[2] * z[ft, 2]) / np.abs(area2[ft])
    texel = (h - 1 - row[fr]) * w + (px - 0.5).astype(np.int64)
    flat_depth, flat_slope = depth.reshape(-1), slope.reshape(-1)
    ok = np.nonzero(zz < flat_depth[texel])[0]  # LESS against what earlier triangles left
    best = np.full(h * w, np.inf)
    np.minimum.at(best, texel[ok], zz[ok])
    ok = ok[zz[ok] == best[texel[ok]]]
    first = np.full(h * w, fr.size)
    np.minimum.at(first, texel[ok], ok)
    hit = np.nonzero(first < fr.size)[0]
    wf = first[hit]
    t = ft[wf]
    dzdx = ((z[t, 1] - z[t, 0]) * (y[t, 2] - y[t, 0]) - (z[t, 2] - z[t, 0]) * (y[t, 1] - y[t, 0])) / area2[t]
    dzdy = ((z[t, 2] - z[t, 0]) * (x[t, 1] - x[t, 0]) - (z[t, 1] - z[t, 0]) * (x[t, 2] - x[t, 0])) / area2[t]
    flat_depth[hit] = zz[wf]
    flat_slope[hit] = np.hypot(dzdx, dzdy)


def _raster_depth_banded(v: Array, depth: Array, slope: Array, band: int = 32) -> None:
    """:func:`_raster_depth` of one large triangle, each band of ``band`` rows over the
    columns its exact row spans (:func:`_row_spans`) reach instead of the whole box: the
    texels left out are ones the triangle does not cover, so the maps are the same."""
    h, w = depth.shape
    sp = _row_spans(v[None], w, h)
    if sp is None:
        return
    _, _, row, _, left, right = sp
    for r0 in range(0, row.size, band):
        sl = slice(r0, r0 + band)
        full = left[sl] <= right[sl]
        if np.any(full):
            rr = row[sl][full]
            _raster_depth(v, depth, slope, (int(left[sl][full].min()), int(right[sl][full].max()),
                                            int(rr.min()), int(rr.max())))


def _raster_depth(v: Array, depth: Array, slope: Array, box: tuple[int, int, int, int] | None = None) -> None:
    """Draw triangle ``v`` (3, 3) (window x, y, depth) into the maps: the texel centres
    of its bounding box (or of ``box = (x0, x1, y0, y1)``, inside it) on or inside its
    edges get its depth where it is less than the stored one (LESS), and its slope."""
    h, w = depth.shape
    x, y, z = v[:, 0], v[:, 1], v[:, 2]
    area2 = (x[1] - x[0]) * (y[2] - y[0]) - (x[2] - x[0]) * (y[1] - y[0])
    if area2 == 0.0 or not np.isfinite(area2):
        return  # edge-on: no fragments (hard case 2 / 11)
    x0 = max(int(np.ceil(np.min(x) - 0.5)), 0)
    x1 = min(int(np.floor(np.max(x) - 0.5)), w - 1)
    y0 = max(int(np.ceil(np.min(y) - 0.5)), 0)
    y1 = min(int(np.floor(np.max(y) - 0.5)), h - 1)
    if box is not None:
        x0, x1, y0, y1 = max(x0, box[0]), min(x1, box[1]), max(y0, box[2]), min(y1, box[3])
    if x0 > x1 or y0 > y1:
        return
    px = (np.arange(x0, x1 + 1) + 0.5)[None, :]  # broadcast: (1, W) and (H, 1), not meshgrid copies
    py = (np.arange(y0, y1 + 1) + 0.5)[:, None]
    s = 1.0 if area2 > 0 else -1.0
    e0 = s * ((x[2] - x[1]) * (py - y[1]) - (y[2] - y[1]) * (px - x[1]))  # opposite v0
    e1 = s * ((x[0] - x[2]) * (py - y[2]) - (y[0] - y[2]) * (px - x[2]))  # opposite v1
    e2 = s * ((x[1] - x[0]) * (py - y[0]) - (y[1] - y[0]) * (px - x[0]))  # opposite v2
    cov = (e0 >= 0) & (e1 >= 0) & (e2 >= 0)
    if not np.any(cov):
        return
    a = abs(area2)
    zz = (e0 * z[0] + e1 * z[1] + e2 * z[2]) / a
    dzdx = ((z[1] - z[0]) * (y[2] - y[0]) - (z[2] - z[0]) * (y[1] - y[0])) / area2
    dzdy = ((z[2] - z[0]) * (x[1] - x[0]) - (z[1] - z[0]) * (x[2] - x[0])) / area2
    # image rows are y-down: row i of these views is y0 + i (views, so writes land in the maps)
    dv = depth[h - 1 - y1:h - y0, x0:x1 + 1][::-1]
    sv = slope[h - 1 - y1:h - y0, x0:x1 + 1][::-1]
    win = cov & (zz < dv)
    dv[win] = zz[win]
    sv[win] = np.hypot(dzdx, dzdy)


# --------------------------------------------------------------------------- pass 2
def depth_bias(
    constant_bias: float = 0.0,
    slope_bias: float = 0.0,
    slope: ArrayLike = 0.0,
    clamp: float = 0.0,
) -> Array:
    """Depth offset, OpenGL 4.6 eq. 14.13: ``o = m * factor + r * units``, then clamped.

    Here ``constant_bias`` is ``r * units`` already in depth units and ``slope_bias`` is
    the factor. The slope term is applied **only when its factor is nonzero** (hard case
    11: edge-on triangles have ``m = inf`` and ``0 * inf`` would be NaN). ``clamp > 0``
    gives ``min(o, clamp)``, ``clamp < 0`` gives ``max(o, clamp)``, 0 no clamp (GL's
    glPolygonOffsetClamp). A NaN slope with a nonzero factor raises.
    """
    o = np.asarray(float(constant_bias), dtype=np.float64)
    if slope_bias != 0.0:
        m = np.asarray(slope, dtype=np.float64)
        if np.any(np.isnan(m)):
            raise ValueError("slope: NaN depth slope with a nonzero slope_bias")
        if np.any(m < 0):
            raise ValueError("slope: the depth slope m must be >= 0")
        o = o + float(slope_bias) * m
    if clamp > 0:
        o = np.minimum(o, clamp)
    elif clamp < 0:
        o = np.maximum(o, clamp)
    return o


def shadow_test(
    d_light: ArrayLike,
    map_depth: ArrayLike,
    constant_bias: float = 0.0,
    slope_bias: float = 0.0,
    slope: ArrayLike = 0.0,
    clamp: float = 0.0,
) -> Bool:
    """Seed's depth comparison with GL's offset: visible iff ``d_light <= map + bias``.

    ``bias`` from :func:`depth_bias`. Without bias, a lit surface compares its own depth
    at the point against its depth at the texel centre and fails about half the time on
    sloped surfaces (shadow acne, the seed's "noise on the green image").
    """
    d = np.asarray(d_light, dtype=np.float64)
    mp = np.asarray(map_depth, dtype=np.float64)
    return d <= mp + depth_bias(constant_bias, slope_bias, slope, clamp)


def _texel_index(coords: Array, w: int, h: int) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    i = np.clip(np.floor(coords[..., 0]).astype(np.int64), 0, w - 1)
    j = np.clip(np.floor(coords[..., 1]).astype(np.int64), 0, h - 1)
    return i, j


def shadow_lookup(
    coords: ArrayLike,
    shadow_map: ArrayLike,
    slope_map: ArrayLike | None = None,
    constant_bias: float = 0.0,
    slope_bias: float = 0.0,
    clamp: float = 0.0,
) -> Bool:
    """Nearest-texel shadow test at light window coords from :func:`project_to_light`.

    Texel ``(floor(x_w), floor(y_w))`` (clamped to the map), compared with
    :func:`shadow_test`; the slope ``m`` is the map texel's (the occluder's, as
    glPolygonOffset applies it when rendering the map), 0 without ``slope_map``.
    """
    c = _vec3(coords, "coords")
    mp = np.asarray(shadow_map, dtype=np.float64)
    h, w = mp.shape
    i, j = _texel_index(c, w, h)
    m = 0.0 if slope_map is None else np.asarray(slope_map, dtype=np.float64)[h - 1 - j, i]
    return shadow_test(c[..., 2], mp[h - 1 - j, i], constant_bias, slope_bias, m, clamp)


def pcf(
    coords: ArrayLike,
    shadow_map: ArrayLike,
    kernel: int = 3,
    slope_map: ArrayLike | None = None,
    constant_bias: float = 0.0,
    slope_bias: float = 0.0,
    clamp: float = 0.0,
) -> Array:
    """Percentage-closer filtering (Reeves, Salesin, Cook 1987) over a k x k kernel.

    The fraction of the k x k texels nearest the point that pass :func:`shadow_test`
    (filter the *results* of the comparisons, never the depths). The block starts at
    ``floor(x_w - (k - 1) / 2)`` (k = 1: the nearest texel; k = 2: GL LINEAR's 2x2
    footprint, here with box weights), clamped to the map's edge. Each tap's bias uses
    that texel's slope from ``slope_map``. Returns values in [0, 1] (1 = lit).
    """
    if int(kernel) != kernel or kernel < 1:
        raise ValueError(f"kernel: must be an integer >= 1, got {kernel!r}")
    k = int(kernel)
    c = _vec3(coords, "coords")
    mp = np.asarray(shadow_map, dtype=np.float64)
    sm = None if slope_map is None else np.asarray(slope_map, dtype=np.float64)
    h, w = mp.shape
    i0 = np.floor(c[..., 0] - (k - 1) / 2.0).astype(np.int64)
    j0 = np.floor(c[..., 1] - (k - 1) / 2.0).astype(np.int64)
    acc = np.zeros(c.shape[:-1])
    for dj in range(k):
        for di in range(k):
            i = np.clip(i0 + di, 0, w - 1)
            j = np.clip(j0 + dj, 0, h - 1)
            m = 0.0 if sm is None else sm[h - 1 - j, i]
            acc += shadow_test(c[..., 2], mp[h - 1 - j, i], constant_bias, slope_bias, m, clamp)
    return acc / (k * k)


def pcf_texels(coords: ArrayLike, size, kernel: int = 1) -> NDArray[np.int64]:
    """The texels :func:`pcf` reads for light window coords (..., 3) and a k x k kernel:
    (..., k * k) flat indices ``(H - 1 - j) W + i`` into the image-style (H, W) map, the
    block from ``floor(x_w - (k - 1) / 2)`` clamped to the map's edge, as :func:`pcf`
    takes it (what :meth:`DepthMapTexels.require` needs before the test)."""
    if int(kernel) != kernel or kernel < 1:
        raise ValueError(f"kernel: must be an integer >= 1, got {kernel!r}")
    k = int(kernel)
    c = _vec3(coords, "coords")
    w, h = _size(size)
    i0 = np.floor(c[..., 0] - (k - 1) / 2.0).astype(np.int64)
    j0 = np.floor(c[..., 1] - (k - 1) / 2.0).astype(np.int64)
    taps = [(h - 1 - np.clip(j0 + dj, 0, h - 1)) * w + np.clip(i0 + di, 0, w - 1)
            for dj in range(k) for di in range(k)]
    return np.stack(taps, axis=-1)


def shadow_map_visibility(
    points: ArrayLike,
    light_vp: ArrayLike,
    shadow_map: ArrayLike,
    slope_map: ArrayLike | None = None,
    constant_bias: float = 0.0,
    slope_bias: float = 0.0,
    kernel: int = 1,
    clamp: float = 0.0,
) -> Array:
    """Both passes' step 2 for world points: project, then test (kernel 1) or PCF.

    Points outside the light's frustum are lit (1.0), as with a CLAMP_TO_BORDER shadow
    map whose border depth is 1 (GL's usual setup). Returns (...) in [0, 1].
    """
    mp = np.asarray(shadow_map, dtype=np.float64)
    if mp.ndim != 2:
        raise ValueError(f"shadow_map: expected an (H, W) depth image, got shape {mp.shape}")
    h, w = mp.shape
    coords, ok = project_to_light(points, light_vp, (w, h))
    v = pcf(coords, mp, kernel, slope_map, constant_bias, slope_bias, clamp)
    return np.where(ok, v, 1.0)


# --------------------------------------------------------------------------- ray tracing
def ray_triangle_hits(
    origins: ArrayLike,
    directions: ArrayLike,
    triangles: ArrayLike,
    t_min: float = 0.0,
    t_max: float = np.inf,
) -> tuple[Bool, Array]:
    """Watertight ray-triangle intersection (Woop, Benthin, Wald, JCGT 2(1) 2013).

    Per ray: ``kz = argmax |d|``, ``kx, ky`` the next axes (swapped when ``d_kz < 0`` to
    keep the winding); vertices relative to the origin are sheared so the ray becomes
    the +z axis: ``A_x = A_kx - S_x A_kz`` with ``S_x = d_kx / d_kz`` (same for y,
    ``S_z = 1 / d_kz``). The 2-D edge functions ``U = C_x B_y - C_y B_x``,
    ``V = A_x C_y - A_y C_x``, ``W = B_x A_y - B_y A_x`` are evaluated from per-vertex
    values shared by every triangle on an edge, so neighbours see exactly opposite signs:
    no gaps. Hit when U, V, W have one sign and ``det = U + V + W != 0``;
    ``t = (U A_z + V B_z + W C_z) / det`` must lie in ``(t_min, t_max)``.

    Edge-on rule (beyond the paper): ``det = 0`` is tested as ``|det| <= EDGE_ON_RTOL
    (m_A m_B + m_B m_C + m_C m_A)``, ``m_K = |K_kx| + |K_ky| + (|S_x| + |S_y|) |K_kz|`` for the
    vertices relative to the origin (a bound of the rounding of ``det``). A ray in the
    triangle's plane projects the triangle onto a line through its own origin, so U, V
    and W are all rounding noise of either sign (the shear and the products round), and
    their signs, not geometry, would decide a hit anywhere along the plane; such a
    zero-area occluder is a miss on every machine.

    Tie rule (hard case 10, beyond the paper, which allows double hits on edges): a zero
    edge function is decided by a symbolic perturbation of the ray's 2-D position by
    ``(eps, eps^2)``: the edge (e.g. ``U`` with ``e = s (B - C)``, s = sign(det)) counts as
    inside iff ``e_y < 0``, or ``e_y = 0`` and ``e_x > 0``. Neighbours across an edge have
    opposite e, and a consistent perturbation lies in exactly one triangle of a fan, so a
    ray through a shared edge or vertex of a surface hits exactly one triangle.

    ``t`` is in units of ``|d|`` (directions are not normalized). Returns ``(hit (N, T),
    t (N, T))`` for rays (N, 3) and triangles (T, 3, 3); t is inf where there is no hit.
    Either winding is accepted (no culling).
    """
    o = _vec3(origins, "origins").reshape(-1, 3)
    d = _vec3(directions, "directions").reshape(-1, 3)
    o, d = np.broadcast_arrays(o, d)
    if np.any(np.max(np.abs(d), axis=-1) == 0):
        raise ValueError("directions: must be nonzero")
    tris = _triangles(triangles)
    n, nt = o.shape[0], tris.shape[0]
    hit = np.zeros((n, nt), dtype=bool)
    tt = np.full((n, nt), np.inf)
    chunk = max(1, int(2_000_000 // max(nt, 1)))
    for s0 in range(0, n, chunk):
        sl = slice(s0, min(n, s0 + chunk))
        hit[sl], tt[sl] = _woop(o[sl], d[sl], tris, float(t_min), float(t_max))
    return hit, tt


def _edge_ok(val: Array, ex: Array, ey: Array, s: Array) -> Bool:
    """Edge test with the perturbation tie rule; ``val`` already multiplied by s."""
    ex, ey = s * ex, s * ey
    tie = (ey < 0) | ((ey == 0) & (ex > 0))
    return (val > 0) | ((val == 0) & tie)


def _axes(d: Array) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64], Array, Array, Array]:
    """Woop's per-ray axes and shear: ``kz = argmax |d|`` (the first on ties), ``kx, ky``
    the next axes, swapped when ``d_kz < 0``; ``S = (d_kx / d_kz, d_ky / d_kz, 1 / d_kz)``."""
    kz = np.argmax(np.abs(d), axis=-1)
    kx = (kz + 1) % 3
    ky = (kx + 1) % 3
    dkz = np.take_along_axis(d, kz[:, None], axis=1)[:, 0]
    swap = dkz < 0
    kx, ky = np.where(swap, ky, kx), np.where(swap, kx, ky)
    dkx = np.take_along_axis(d, kx[:, None], axis=1)[:, 0]
    dky = np.take_along_axis(d, ky[:, None], axis=1)[:, 0]
    return kx, ky, kz, dkx / dkz, dky / dkz, 1.0 / dkz


#: A (ray, triangle) pair is edge-on, and a miss, when ``|det| <= EDGE_ON_RTOL (m_A m_B +
#: m_B m_C + m_C m_A)`` (64 float64 eps), ``m_K = |K_kx| + |K_ky| + (|S_x| + |S_y|) |K_kz|``
#: for the vertices relative to the origin: a bound of the rounding of U + V + W (the shear's
#: and the products'), under which their signs are noise (exactly, det = 0: the paper's
#: miss; hard case 20). Only triangles within about 1e-14 rad of the ray's plane are affected.
EDGE_ON_RTOL = 64 * float(np.finfo(np.float64).eps)


def _woop_core(rel: list[tuple[Array, Array, Array]], sx: Array, sy: Array, sz: Array,
               t_min: float, t_max: float | Array) -> tuple[Bool, Array]:
    """The watertight test from the vertices relative to the ray origin, ``rel[k] =
    (V_kx - o_kx, V_ky - o_ky, V_kz - o_kz)`` for the vertices A, B, C (any common shape,
    the shear broadcast against it). One sequence of float operations, shared by the
    all-pairs form (:func:`ray_triangle_hits`) and the candidate-pair form
    (:func:`ray_visible`), so both give the same bits for the same (ray, triangle)."""
    (ax, ay, az), (bx, by, bz), (cx, cy, cz) = (
        (vx - sx * vz, vy - sy * vz, sz * vz) for vx, vy, vz in rel
    )
    u = cx * by - cy * bx
    v = ax * cy - ay * cx
    w = bx * ay - by * ax
    det = u + v + w
    s = np.where(det < 0, -1.0, 1.0)
    # edge-on: det within rounding of 0 (the ray lies in the triangle's plane); m_k bounds
    # |V_x| + |V_y| of a sheared vertex by its terms before the shear rounds them
    ssh = np.abs(sx) + np.abs(sy)
    ma, mb, mc = (np.abs(vx) + np.abs(vy) + ssh * np.abs(vz) for vx, vy, vz in rel)
    inside = (
        (np.abs(det) > EDGE_ON_RTOL * (ma * mb + mb * mc + mc * ma))
        & _edge_ok(s * u, bx - cx, by - cy, s)
        & _edge_ok(s * v, cx - ax, cy - ay, s)
        & _edge_ok(s * w, ax - bx, ay - by, s)
    )
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (u * az + v * bz + w * cz) / det
    hit = inside & (t > t_min) & (t < t_max)
    return hit, np.where(hit, t, np.inf)


def _woop(o: Array, d: Array, tris: Array, t_min: float, t_max: float) -> tuple[Bool, Array]:
    kx, ky, kz, sx, sy, sz = _axes(d)

    def rel(v: Array) -> tuple[Array, Array, Array]:
        r = v[None, :, :] - o[:, None, :]  # (N, T, 3)
        return tuple(np.take_along_axis(r, k[:, None, None], axis=2)[..., 0] for k in (kx, ky, kz))

    return _woop_core([rel(tris[:, k]) for k in range(3)], sx[:, None], sy[:, None], sz[:, None],
                      t_min, t_max)


class ShadowRayGrid:
    """Which triangles a shadow ray may hit, from a 2-D grid over the rays' *lines*.

    Every shadow ray of one light lies on a line of a 2-parameter family: parallel to the
    light's direction (``kind="directional"``: the line's point on the plane through the
    origin normal to it, in an orthonormal basis ``e1, e2`` of that plane), or through the
    light's position ``L`` (``kind="point"``: the direction ``w = p - L`` on a cube map, face
    ``(a, sign)`` of its largest component, coordinates ``(w_b, w_c) / |w_a|`` in
    [-1, 1]^2). Each triangle is entered in every cell its footprint's bounding box
    touches: its projected vertices' box (a gnomonic projection maps a triangle in front
    of the face's plane to the triangle of its projected vertices), grown by a margin;
    a triangle within ``thr = 1e-3 (1 + max |w|)`` of a face's plane through L is entered
    in the whole face, and rays from points within ``thr`` of L, or farther than ``1e4 (1 +
    max |coordinate|)`` from L or the origin (where rounding would outgrow the margins), are
    tested against every triangle. :meth:`candidates` returns the (ray, triangle) pairs of the ray's cell.

    Why no hit is skipped: when the watertight test reports a hit, the ray's line passes
    within a few ulps of the triangle's coordinates (a reported hit has a ``det`` above
    its rounding bound, the edge-on rule of :func:`ray_triangle_hits`, so at most two of
    U, V, W are rounding noise: the origin is near an edge or a vertex of the sheared
    triangle, or inside it), far less than the margins (``1e-7 (1 +
    max |coordinate|)`` in world units, ``1e-6 (1 + |q|)`` on a cube face), so the line's
    point lies in the triangle's grown box; and cell indices are monotone in the
    coordinate, so a point inside a box falls in one of the box's cells.
    """

    def __init__(self, triangles: Array, kind: str, light: Array) -> None:
        self.kind, self.light = kind, light
        self.ntri = len(triangles)
        self.spheres = TriangleSpheres(triangles, light if kind == "point" else np.zeros(3))
        self.side = int(min(256, max(1, np.ceil(2.0 * np.sqrt(self.ntri)))))
        if kind == "directional":
            d = light / np.linalg.norm(light)
            a = np.zeros(3)
            a[int(np.argmin(np.abs(d)))] = 1.0
            e1 = normalize(np.cross(d, a))
            self.basis = np.stack([e1, np.cross(d, e1)])
            q = triangles @ self.basis.T  # (T, 3, 2)
            self.far = 1e4 * (1.0 + float(np.max(np.abs(triangles))))
            m = 1e-7 * (1.0 + float(np.max(np.abs(triangles))))
            lo, hi = q.min(axis=1) - m, q.max(axis=1) + m
            self.bounds = (lo.min(axis=0), hi.max(axis=0))
            self._index(np.zeros(self.ntri, np.int64), np.arange(self.ntri), lo, hi, 1)
            return
        w = triangles - light  # (T, 3, 3)
        self.thr = 1e-3 * (1.0 + float(np.max(np.abs(w))))
        self.far = 1e4 * (1.0 + float(np.max(np.abs(w))))
        self.bounds = (np.full(2, -1.0), np.full(2, 1.0))
        faces, tris, los, his = [], [], [], []
        for f in range(6):
            ax, sign = f // 2, (1.0 if f % 2 == 0 else -1.0)
            other = [k for k in range(3) if k != ax]
            wa = sign * w[..., ax]  # (T, 3)
            front = wa.min(axis=1) > self.thr
            near = ~front & (wa.max(axis=1) >= -self.thr)
            with np.errstate(divide="ignore", invalid="ignore"):
                q = w[..., other] / wa[..., None]
            lo, hi = q.min(axis=1), q.max(axis=1)
            lo = np.where(front[:, None], lo - 1e-6 * (1.0 + np.abs(lo)), -1.0)
            hi = np.where(front[:, None], hi + 1e-6 * (1.0 + np.abs(hi)), 1.0)
            keep = (front | near) & np.all((lo <= 1.0) & (hi >= -1.0), axis=1)
            faces.append(np.full(int(keep.sum()), f))
            tris.append(np.flatnonzero(keep))
            los.append(lo[keep])
            his.append(hi[keep])
        self._index(np.concatenate(faces), np.concatenate(tris), np.concatenate(los),
                    np.concatenate(his), 6)

    def _cell(self, q: Array) -> NDArray[np.int64]:
        """(i, j) grid indices of face coordinates q (..., 2), clamped to the grid."""
        lo, hi = self.bounds
        g = self.side
        ext = np.where(hi > lo, hi - lo, 1.0)
        return np.clip(np.floor((q - lo) / ext * g), 0, g - 1).astype(np.int64)

    def _index(self, face: NDArray[np.int64], tri: NDArray[np.int64], lo: Array, hi: Array,
               nfaces: int) -> None:
        """Cell lists (CSR): the triangles of cell c are ``tri_of[start[c]:start[c + 1]]``."""
        g = self.side
        c0, c1 = self._cell(lo), self._cell(hi)
        nx, ny = c1[:, 0] - c0[:, 0] + 1, c1[:, 1] - c0[:, 1] + 1
        n = nx * ny
        k = np.arange(int(n.sum())) - np.repeat(np.cumsum(n) - n, n)
        i = np.repeat(c0[:, 0], n) + k // np.repeat(ny, n)
        j = np.repeat(c0[:, 1], n) + k % np.repeat(ny, n)
        cell = (np.repeat(face, n) * g + i) * g + j
        order = np.argsort(cell, kind="stable")
        self.tri_of = np.repeat(tri, n)[order]
        self.start = np.concatenate([[0], np.cumsum(np.bincount(cell, minlength=nfaces * g * g))])

    def candidates(self, o: Array) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
        """(ray index, triangle index) pairs to test exactly for shadow rays from points o."""
        g = self.side
        everything = np.zeros(len(o), dtype=bool)
        if self.kind == "directional":
            everything = np.max(np.abs(o), axis=1) > self.far
            cell = self._cell(o @ self.basis.T)
            cid = cell[:, 0] * g + cell[:, 1]
        else:
            w = o - self.light
            ax = np.argmax(np.abs(w), axis=1)
            wa = np.take_along_axis(w, ax[:, None], axis=1)[:, 0]
            other = np.array([[1, 2], [0, 2], [0, 1]])[ax]
            with np.errstate(divide="ignore", invalid="ignore"):
                q = np.take_along_axis(w, other, axis=1) / np.abs(wa)[:, None]
            everything = (np.abs(wa) <= self.thr) | (np.abs(wa) > self.far)
            q = np.where(everything[:, None], 0.0, q)
            cell = self._cell(q)
            cid = ((2 * ax + (wa < 0)) * g + cell[:, 0]) * g + cell[:, 1]
        b, e = self.start[cid], self.start[cid + 1]
        b = np.where(everything, 0, b)
        c = np.where(everything, 0, e - b)
        ri = np.repeat(np.arange(len(o)), c)
        ti = self.tri_of[np.repeat(b - np.cumsum(c) + c, c) + np.arange(int(c.sum()))]
        if np.any(everything):
            r_all = np.flatnonzero(everything)
            ri = np.concatenate([ri, np.repeat(r_all, self.ntri)])
            ti = np.concatenate([ti, np.tile(np.arange(self.ntri), len(r_all))])
        return ri, ti


class TriangleSpheres:
    """A per-pair test that the watertight test cannot hit: the ray's line passes far from
    the triangle's bounding sphere, and not so close to parallel to its plane that
    rounding could make the edge functions agree.

    Per triangle: centre ``c = (A + B + C) / 3``, radius ``R = max_k |V_k - c|``, area
    vector ``a = (B - A) x (C - A) / 2`` (length the area, along the normal). The pair
    (ray o + t d, triangle) is ruled out when the distance from c to the ray's line,
    ``dist = |(c - o) x d| / |d|``, exceeds

        ``R + M + G |d| / |a . d|``,  ``M = 1e-7 (1 + S)``,  ``G = 1e-10 (1 + S)^3``,

    S the largest coordinate of the triangles, the light and the origins. For one common
    direction (a directional light) ``(c - o) x d = c x d - o x d``: per triangle and per
    ray, and the bound per triangle.

    Why no hit is ruled out (u = 2^-53; vertices relative to o, their sheared 2-D
    images at most ``D <= 11 S`` from the origin): each edge function :func:`_woop_core`
    computes has the sign of the exact one of the computed sheared vertices up to ``u
    D^2``, so a reported hit puts the origin at barycentrics ``>= -u D^2 / (2 A2)``,
    within ``3 u D^3 / A2`` of that 2-D triangle, A2 its area ``>= |a . d| / |d|`` (the
    projection along d onto the plane ``kz = 0`` divides areas by ``|d_kz| / |d| <= 1``);
    ``3 u D^3 / A2 < 4.5e-13 S^3 |d| / |a . d| < G |d| / |a . d|``. The computed vertices
    and shear are within a few ``u D`` of the exact ones, and rounding in dist within a
    few ``u S`` (<< M); a line's distance to a point is at most the 2-D distance of the
    point's sheared image. Near-parallel pairs (``|a . d|`` within rounding of 0, where a
    ray in the plane of a triangle could "hit" it far outside but for the edge-on rule of
    :func:`ray_triangle_hits`) get a bound beyond any distance (or inf) and are never ruled out, nor are degenerate
    triangles (``a = 0``). The ShadowRayGrid rules pairs out before this test (its own
    margins); this test only removes pairs from its lists.
    """

    def __init__(self, triangles: Array, light: Array) -> None:
        c = triangles.mean(axis=1)
        a = 0.5 * np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])
        self.centre = [np.ascontiguousarray(c[:, k]) for k in range(3)]  # columns: 1-D gathers
        self.area = [np.ascontiguousarray(a[:, k]) for k in range(3)]
        self.radius = np.max(np.linalg.norm(triangles - c[:, None, :], axis=2), axis=1)
        self.scale = max(float(np.max(np.abs(triangles))), float(np.max(np.abs(light))))

    def rays(self, o: Array, d: Array) -> tuple:
        """What :meth:`may_hit` needs of the rays (o, d) (N >= 1, 3): ``M``, ``G max|d|``
        (for ``|d|`` in the bound) and per ray the columns of d and ``|d|^2``; or, when
        all rays share one direction d (a directional light), per ray ``o x d`` and per
        triangle ``c x d`` and ``(R + M + G |d| / |a . d|)^2 |d|^2``. Huge coordinates
        make G inf: nothing is ruled out."""
        s = np.float64(1.0 + max(self.scale, float(np.max(np.abs(o)))))
        dd = np.einsum("ij,ij->i", d, d)
        with np.errstate(over="ignore"):
            m, g = 1e-7 * s, 1e-10 * s**3 * np.sqrt(np.max(dd))
        if np.all(d == d[0]):
            d0 = d[0]
            c = np.stack(self.centre, axis=1)
            a = np.stack(self.area, axis=1)
            with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
                reach = self.radius + m + g / np.abs(a @ d0)
            mc = np.cross(c, d0)
            return ("parallel", _columns(np.cross(o, d0)), _columns(mc), reach * reach * (d0 @ d0))
        return ("general", m, g, _columns(d), dd)

    def may_hit(self, rays: tuple, o: list[Array], ri: NDArray[np.int64], ti: NDArray[np.int64]) -> Bool:
        """False for the (ray ri, triangle ti) pairs that cannot hit (see the class); ``rays``
        from :meth:`rays`, ``o`` the columns of the origins."""
        if rays[0] == "parallel":
            _, mo, mc, reach2_dd = rays  # (c - o) x d = c x d - o x d
            with np.errstate(over="ignore", invalid="ignore"):
                ux, uy, uz = (mck[ti] - mok[ri] for mck, mok in zip(mc, mo, strict=True))
                return ~(ux * ux + uy * uy + uz * uz > reach2_dd[ti])  # NaN: kept
        _, m, g, d, dd = rays
        rx, ry, rz = (ck[ti] - ok[ri] for ck, ok in zip(self.centre, o, strict=True))
        dx, dy, dz = (dk[ri] for dk in d)
        ax, ay, az = (ak[ti] for ak in self.area)
        ux, uy, uz = ry * dz - rz * dy, rz * dx - rx * dz, rx * dy - ry * dx  # (c - o) x d
        with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
            reach = self.radius[ti] + m + g / np.abs(ax * dx + ay * dy + az * dz)
            return ~(ux * ux + uy * uy + uz * uz > reach * reach * dd[ri])  # NaN: kept


def _columns(x: Array) -> list[Array]:
    """The columns of x (n, 3) as contiguous arrays (fast 1-D gathers, the same values)."""
    return [np.ascontiguousarray(x[:, k]) for k in range(3)]


_GRIDS: dict[tuple, ShadowRayGrid] = {}


def _grid(tris: Array, kind: str, light: Array) -> ShadowRayGrid:
    """The grid of these triangles and this light, kept for the next calls (the pipeline
    asks once per mesh with the same scene triangles); the last 4 are kept."""
    key = (kind, light.tobytes(), tris.shape, hashlib.blake2b(tris.tobytes(), digest_size=16).digest())
    if key not in _GRIDS:
        if len(_GRIDS) >= 4:
            _GRIDS.pop(next(iter(_GRIDS)))
        _GRIDS[key] = ShadowRayGrid(tris, kind, light)
    return _GRIDS[key]


def _any_hit(o: Array, d: Array, tris: Array, kind: str, light: Array, t_min: float,
             t_max: Array, chunk: int = 1 << 15, pairs: int = 1 << 13) -> Bool:
    """Whether each ray (o, d) hits a triangle with t in (t_min, t_max[ray]): the
    watertight test on the pairs :class:`ShadowRayGrid` lists and
    :meth:`TriangleSpheres.may_hit` keeps, rays in chunks (memory bounded by the chunk's
    pairs), their pairs in runs of ``pairs`` (the temporaries stay in cache)."""
    if len(tris) == 0 or len(o) == 0:
        return np.zeros(len(o), dtype=bool)
    grid = _grid(tris, kind, light)
    kx, ky, kz, sx, sy, sz = _axes(d)
    cls = kz * 2 + (kx == (kz + 2) % 3)  # the ray's (kx, ky, kz): 6 classes
    # coordinates gathered one axis at a time from contiguous columns (the same values)
    vert = [[np.ascontiguousarray(tris[:, k, a]) for a in range(3)] for k in range(3)]
    oc = _columns(o)
    rays = grid.spheres.rays(o, d)
    out = np.zeros(len(o), dtype=bool)
    for s0 in range(0, len(o), chunk):
        ri_all, ti_all = grid.candidates(o[s0:s0 + chunk])
        ri_all = ri_all + s0
        for p0 in range(0, len(ri_all), pairs):
            ri, ti = ri_all[p0:p0 + pairs], ti_all[p0:p0 + pairs]
            near = np.flatnonzero(grid.spheres.may_hit(rays, oc, ri, ti))
            ri, ti = ri[near], ti[near]
            if len(ri) == 0:
                continue
            cr = cls[ri]
            present = np.flatnonzero(np.bincount(cr, minlength=6))
            for c in present:
                sel = None if len(present) == 1 else cr == c
                r, t = (ri, ti) if sel is None else (ri[sel], ti[sel])
                axes = [int(kx[r[0]]), int(ky[r[0]]), int(kz[r[0]])]
                vx, vy, vzc = ([vert[k][a] for k in range(3)] for a in axes)
                ox, oy, oz = (oc[a][r] for a in axes)
                # the sheared z = t of each vertex: Woop's t is their convex combination, so a
                # pair whose three are all <= t_min (or >= t_max) cannot hit (to 1e-12 of max |z|)
                szr, tmr = sz[r], t_max[r]
                vz = [vzc[k][t] - oz for k in range(3)]
                z = [szr * v for v in vz]
                zmax, zmin = np.maximum(np.maximum(z[0], z[1]), z[2]), np.minimum(np.minimum(z[0], z[1]), z[2])
                mag = 1e-12 * np.maximum(np.abs(zmax), np.abs(zmin))
                keep = np.flatnonzero((zmax + mag > t_min) & (zmin - mag < tmr))
                r, t, ox, oy = r[keep], t[keep], ox[keep], oy[keep]
                rel = [(vx[k][t] - ox, vy[k][t] - oy, vz[k][keep]) for k in range(3)]
                hit, _ = _woop_core(rel, sx[r], sy[r], szr[keep], t_min, tmr[keep])
                out[r[hit]] = True
    return out


def _shadow_rays(points: ArrayLike, light: ArrayLike, kind: str, offset: float
                 ) -> tuple[tuple[int, ...], Array, Array, Array, float]:
    """(shape, origins, unit directions, t_max, offset) of the shadow rays of
    :func:`ray_visible`; t_max is ``|light - p| - offset`` for a point light, inf else."""
    p = _vec3(points, "points")
    shape = p.shape[:-1]
    p2 = p.reshape(-1, 3)
    lt = _vec3(light, "light").reshape(3)
    off = float(offset)
    if not (off >= 0 and np.isfinite(off)):
        raise ValueError(f"offset: must be a finite number >= 0, got {offset!r}")
    if kind == "point":
        dv = lt[None, :] - p2
        dist = np.linalg.norm(dv, axis=-1)
        if np.any(dist <= 2 * off):
            raise ValueError("points: a point lies at the light's position (within 2*offset)")
        return shape, p2, dv / dist[:, None], dist - off, off
    if kind == "directional":
        dirs = np.ascontiguousarray(np.broadcast_to(-normalize(lt), p2.shape))
        return shape, p2, dirs, np.full(len(p2), np.inf), off
    raise ValueError(f"kind: expected 'point' or 'directional', got {kind!r}")


def ray_visible(
    points: ArrayLike,
    light: ArrayLike,
    triangles: ArrayLike,
    kind: str = "point",
    offset: float = 1e-6,
) -> Bool:
    """Exact shadow-ray visibility of points from a light: the truth for shadow maps.

    ``kind="point"``: ``light`` is the light's position; the segment from p to it, minus
    ``offset`` (absolute distance) at both ends, must hit no triangle.
    ``kind="directional"``: ``light`` is the direction the light travels (from the light
    into the scene, like the shadow camera's view direction); the ray from p towards
    ``-light``, beyond ``offset``, must hit no triangle. The offset keeps a point on a
    triangle from shadowing itself. Returns (...) bool.

    The same rays and the same watertight test as :func:`ray_visible_literal` (every ray
    against every triangle), evaluated only on the (ray, triangle) pairs a
    :class:`ShadowRayGrid` cannot rule out and :class:`TriangleSpheres` keeps (the ray's
    line near the triangle's bounding sphere, or nearly parallel to its plane): the
    same visibility, bit for bit (tested,
    ties and grazing rays included), in time about proportional to the rays and the
    triangles in their grid cells instead of rays x triangles.
    """
    shape, o, d, t_max, off = _shadow_rays(points, light, kind, offset)
    tris = _triangles(triangles)
    lt = _vec3(light, "light").reshape(3)
    return ~_any_hit(o, d, tris, kind, lt, off, t_max).reshape(shape)


def ray_visible_literal(
    points: ArrayLike,
    light: ArrayLike,
    triangles: ArrayLike,
    kind: str = "point",
    offset: float = 1e-6,
) -> Bool:
    """:func:`ray_visible` as written: every shadow ray against every triangle with
    :func:`ray_triangle_hits`, then "no hit before the light". The form the fast one is
    tested against."""
    shape, o, d, t_max, off = _shadow_rays(points, light, kind, offset)
    hit, t = ray_triangle_hits(o, d, triangles, t_min=off)
    vis = ~np.any(hit & (t < t_max[:, None]), axis=1)
    return vis.reshape(shape)
