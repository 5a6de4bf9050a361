"""oracle.shadow: light matrices, depth maps, bias (GL eq. 14.13), PCF, watertight rays."""

from __future__ import annotations

import math

import numpy as np
import pytest

from oracle import shadow as sh


def quad(y, h, cx=0.0, cz=0.0):
    """Two triangles covering [cx-h, cx+h] x [cz-h, cz+h] at height y (shared diagonal)."""
    a, b = [cx - h, y, cz - h], [cx + h, y, cz - h]
    c, d = [cx + h, y, cz + h], [cx - h, y, cz + h]
    return np.array([[a, b, c], [a, c, d]], dtype=float)


L = np.array([0.6, -1.0, 0.3]) / np.linalg.norm([0.6, -1.0, 0.3])  # light travels along L


def directional_vp(size_half=3.5):
    return sh.light_view_projection("directional", -6 * L, [0, 0, 0], near=1.0, far=12.0,
                                    half_size=size_half)


# --------------------------------------------------------------------------- matrices
def test_directional_light_projection_closed_form():
    vp = sh.light_view_projection("directional", [0, 0, 10], [0, 0, 0], [0, 1, 0],
                                  near=2.0, far=12.0, half_size=4.0)
    pts = np.array([[0, 0, 0], [0, 0, 7], [0, 0, -1], [-4, -4, 5], [2, 1, 0]], float)
    c, ok = sh.project_to_light(pts, vp, 8)
    # orthographic: 1 texel per unit, depth linear: d = (distance - near) / (far - near)
    np.testing.assert_allclose(c[0], [4, 4, 0.8])
    np.testing.assert_allclose(c[1], [4, 4, 0.1])
    np.testing.assert_allclose(c[2], [4, 4, 0.9])
    np.testing.assert_allclose(c[3], [0, 0, 0.3], atol=1e-15)
    np.testing.assert_allclose(c[4], [6, 5, 0.8])
    assert ok.tolist() == [True] * 5
    _, ok = sh.project_to_light([[0, 0, 9], [0, 0, -3], [4.5, 0, 0]], vp, 8)
    assert ok.tolist() == [False] * 3  # before near, beyond far, right of the map


def test_spot_light_depth_of_a_perpendicular_plane():
    near, far, dist = 0.5, 20.0, 4.0
    vp = sh.light_view_projection("spot", [0, 5, 0], [0, 0, 0], near=near, far=far,
                                  fov_y=math.radians(60))
    depth, slope = sh.depth_map(quad(5 - dist, 10.0), vp, 16)
    # window depth of eye distance D: far / (far - near) * (1 - near / D)
    expect = far / (far - near) * (1 - near / dist)
    np.testing.assert_allclose(depth, expect, atol=1e-12)
    np.testing.assert_allclose(slope, 0.0, atol=1e-12)
    c, ok = sh.project_to_light([[0, 0, 0], [0, 10, 0], [0, 5, 0]], vp, 16)
    np.testing.assert_allclose(c[0, :2], [8, 8])
    assert ok.tolist() == [True, False, False]  # behind the light / at its centre
    assert np.all(np.isfinite(c))


def test_light_view_projection_bad_input():
    with pytest.raises(ValueError, match="kind"):
        sh.light_view_projection("area", [0, 1, 0], [0, 0, 0], near=1, far=2)
    with pytest.raises(ValueError, match="half_size"):
        sh.light_view_projection("directional", [0, 1, 0], [0, 0, 0], near=1, far=2)
    with pytest.raises(ValueError, match="fov_y"):
        sh.light_view_projection("spot", [0, 1, 0], [0, 0, 0], near=1, far=2)
    with pytest.raises(ValueError, match="near"):
        sh.light_view_projection("spot", [0, 1, 0], [0, 0, 0], near=0, far=2, fov_y=1.0)


# --------------------------------------------------------------------------- depth map
def _bits(a):
    return np.ascontiguousarray(a).view(np.int64)


def _soup(rng, n, lo, hi, scale):
    """n random triangles, centres uniform in [lo, hi]^3, edges up to ``scale`` long."""
    c = rng.uniform(lo, hi, size=(n, 1, 3))
    return c + rng.uniform(-scale, scale, size=(n, 3, 3))


@pytest.mark.parametrize("seed", range(6))
def test_depth_map_row_walk_equals_the_literal_loop_bit_for_bit(seed):
    """The fast depth map (small triangles row-walked together, large ones over their
    boxes) against the literal triangle-at-a-time loop: depth and slope equal to the bit,
    on soups of small, medium and huge triangles in random order, crossing the near and
    far planes, with exact duplicates (equal depths: the first one drawn keeps the
    texel), vertices on texel centres and triangles sharing edges."""
    rng = np.random.default_rng(seed)
    vp = directional_vp()
    small = _soup(rng, 300, -3.0, 3.0, 0.15)
    medium = _soup(rng, 20, -3.0, 3.0, 1.0)
    huge = np.concatenate([quad(0.0, 3.0), quad(0.5, 8.0), _soup(rng, 3, -2.0, 2.0, 12.0)])
    tris = np.concatenate([small, medium, huge, small[:40], medium[:5]])  # duplicates drawn later
    tris = tris[rng.permutation(len(tris))]
    # vertices snapped to texel centres of a 64^2 map, triangles sharing those edges
    snap = quad(-0.25, 2.0)
    for size in (16, 64, (96, 40), 256):
        fast = sh.depth_map(np.concatenate([tris, snap]), vp, size)
        slow = sh.depth_map_literal(np.concatenate([tris, snap]), vp, size)
        for a, b in zip(fast, slow, strict=True):
            np.testing.assert_array_equal(_bits(a), _bits(b))
    edge_vp = np.diag([1 / 32, 1 / 32, -1 / 16, 1.0])  # window x = (X / 32 + 1) 32: centres at half-integers
    centres = np.array([[[-31.5, -31.5, 1], [0.5, -31.5, 2], [0.5, 0.5, 3]],
                        [[-31.5, -31.5, 1], [0.5, 0.5, 3], [-31.5, 0.5, 2]],
                        [[0.5, 0.5, 3], [0.5, -31.5, 2], [-31.5, -31.5, 1]]])  # the first again, reversed
    for a, b in zip(sh.depth_map(centres, edge_vp, 64), sh.depth_map_literal(centres, edge_vp, 64), strict=True):
        np.testing.assert_array_equal(_bits(a), _bits(b))
    assert np.count_nonzero(sh.depth_map(centres, edge_vp, 64)[0] < 1.0) > 0


def _texels_asked_in_pieces(tris, vp, size, order):
    """A :class:`sh.DepthMapTexels` asked for the flat texels ``order`` in pieces small
    enough that it never draws the whole map, each piece with repeats and texels asked
    before."""
    lazy = sh.DepthMapTexels(tris, vp, size)
    n = lazy.depth.size
    step = max(1, n // (2 * sh._WHOLE_MAP_SHARE))
    for s0 in range(0, len(order), step):
        piece = order[s0:s0 + step]
        lazy.require(np.concatenate([piece, piece[: len(piece) // 3], order[: min(s0, 5)]]))
    assert not lazy.complete
    return lazy


@pytest.mark.parametrize("seed", range(4))
def test_depth_map_texels_equal_the_literal_loop_bit_for_bit(seed):
    """The depth map rendered texel by texel as step 2 asks for them (DepthMapTexels, what
    the pipeline uses) against the literal triangle-at-a-time loop, on the hard inputs of
    the row-walk test: ties between duplicates drawn later (the first keeps the texel),
    triangles crossing the near and far planes, huge ones clamped to the map, vertices on
    texel centres and shared edges (edge samples count), texels on the map's border rows
    and columns; every texel asked for in random pieces, and only part of the map."""
    rng = np.random.default_rng(100 + seed)
    vp = directional_vp()
    small = _soup(rng, 300, -3.0, 3.0, 0.15)
    medium = _soup(rng, 20, -3.0, 3.0, 1.0)
    huge = np.concatenate([quad(0.0, 3.0), quad(0.5, 8.0), _soup(rng, 3, -2.0, 2.0, 12.0)])
    tris = np.concatenate([small, medium, huge, small[:40], medium[:5], quad(-0.25, 2.0)])
    tris = tris[rng.permutation(len(tris))]
    edge_vp = np.diag([1 / 32, 1 / 32, -1 / 16, 1.0])
    centres = np.array([[[-31.5, -31.5, 1], [0.5, -31.5, 2], [0.5, 0.5, 3]],
                        [[-31.5, -31.5, 1], [0.5, 0.5, 3], [-31.5, 0.5, 2]],
                        [[0.5, 0.5, 3], [0.5, -31.5, 2], [-31.5, -31.5, 1]]])
    # exact ties of different slopes along the column x_w = 32.5 (the first drawn keeps the
    # texel and gives the slope), and a depth of exactly 1.0 at a vertex on a texel centre
    # (not below the clear value: not written, slope 0)
    flat = [[-32, -32, 0], [32, -32, 0], [-32, 32, 0]]
    ramp = [[-32, -32, -32.5 / 4], [32, -32, 31.5 / 4], [-32, 32, -32.5 / 4]]
    to_far = [[0.5, 0.5, 16], [-31.5, 0.5, 0], [0.5, -31.5, 0]]
    ties = np.array([flat, ramp, ramp, flat, to_far, flat], dtype=float)
    for t, m, size in [(tris, vp, 16), (tris, vp, 64), (tris, vp, (96, 40)), (tris, vp, 256),
                       (centres, edge_vp, 64), (ties[:2], edge_vp, 64), (ties[2:4], edge_vp, 64),
                       (ties[4:5], edge_vp, 64), (ties, edge_vp, 64)]:
        depth, slope = sh.depth_map_literal(t, m, size)
        h, w = depth.shape
        lazy = _texels_asked_in_pieces(t, m, size, rng.permutation(h * w))
        np.testing.assert_array_equal(_bits(lazy.depth), _bits(depth))
        np.testing.assert_array_equal(_bits(lazy.slope), _bits(slope))
        border = np.unique(np.concatenate([np.arange(w), (h - 1) * w + np.arange(w),
                                           np.arange(h) * w, np.arange(h) * w + w - 1]))
        part = np.concatenate([border, rng.choice(h * w, h * w // 5, replace=False)])
        lazy = _texels_asked_in_pieces(t, m, size, part)
        known = lazy.known.reshape(h, w)
        assert np.count_nonzero(known) == np.unique(part).size
        np.testing.assert_array_equal(_bits(lazy.depth[known]), _bits(depth[known]))
        np.testing.assert_array_equal(_bits(lazy.slope[known]), _bits(slope[known]))
        whole = sh.DepthMapTexels(t, m, size)
        whole.require(np.arange(h * w))  # most of the map at once: drawn whole
        assert whole.complete
        np.testing.assert_array_equal(_bits(whole.depth), _bits(depth))
        np.testing.assert_array_equal(_bits(whole.slope), _bits(slope))
    d_ab, s_ab = sh.depth_map_literal(ties[:2], edge_vp, 64)
    d_ba, s_ba = sh.depth_map_literal(ties[2:4], edge_vp, 64)
    assert d_ab[58, 32] == d_ba[58, 32] == 0.5 and s_ab[58, 32] == 0.0 < s_ba[58, 32]
    d_far, s_far = sh.depth_map_literal(ties[4:5], edge_vp, 64)
    assert d_far[31, 32] == 1.0 and s_far[31, 32] == 0.0 < s_far[31, 31]
    assert np.count_nonzero(sh.DepthMapTexels(centres, edge_vp, 64).depth < 1.0) == 0  # nothing yet


@pytest.mark.parametrize("kernel", [1, 2, 3, 5])
def test_pcf_texels_are_the_texels_pcf_reads(kernel):
    """pcf reads exactly the texels pcf_texels names: with every other texel set to
    +inf (always lit) or -inf (always shadowed) it gives the same fractions, for points
    inside, on texel edges, on and beyond the map's border."""
    rng = np.random.default_rng(kernel)
    h, w = 24, 40
    depth = rng.uniform(0.2, 0.8, (h, w))
    slope = rng.uniform(0.0, 2.0, (h, w))
    n = 3000
    xy = np.concatenate([rng.uniform(-3, w + 3, (n, 2)) * [1, h / w],
                         rng.integers(-2, w + 2, (200, 2)) * [1, 0] + rng.integers(-2, h + 2, (200, 2)) * [0, 1],
                         [[0, 0], [w, h], [w - 1e-12, h - 1e-12], [0.5, h - 0.5], [-1e9, 1e9]]])
    coords = np.concatenate([xy, rng.uniform(0.0, 1.0, (len(xy), 1))], axis=1)
    taps = sh.pcf_texels(coords, (w, h), kernel)
    assert taps.shape == (len(coords), kernel * kernel)
    read = np.zeros(h * w, dtype=bool)
    read[taps.reshape(-1)] = True
    expect = sh.pcf(coords, depth, kernel, slope, 1e-3, 0.5)
    for other in (np.inf, -np.inf):
        d2 = np.where(read.reshape(h, w), depth, other)
        np.testing.assert_array_equal(sh.pcf(coords, d2, kernel, slope, 1e-3, 0.5), expect)
    with pytest.raises(ValueError, match="kernel"):
        sh.pcf_texels(coords, (w, h), 0)


@pytest.mark.parametrize("kernel", [1, 3])
def test_visibility_from_the_texels_its_points_ask_for(kernel):
    """What the pipeline does: ask DepthMapTexels for the texels of the points (in two
    calls, some outside the light's frustum), then test them on its maps: the same
    visibility as on the whole literal map; with many points the map is drawn whole."""
    vp, size = directional_vp(), 256
    tris = np.concatenate([quad(0.0, 3.0), quad(1.0, 0.5), quad(1.0, 0.5)])
    depth, slope = sh.depth_map_literal(tris, vp, size)
    p = np.concatenate([receivers(400, seed=3), [[50.0, 0.0, 0.0], [0.0, 40.0, 0.0]]])
    lazy = sh.DepthMapTexels(tris, vp, size)
    for part in (p[:150], p[150:]):
        lazy.require_points(part, kernel)
        got = sh.shadow_map_visibility(part, vp, lazy.depth, lazy.slope, 1e-7, 1.0, kernel)
        np.testing.assert_array_equal(got, sh.shadow_map_visibility(part, vp, depth, slope, 1e-7, 1.0, kernel))
    assert not lazy.complete
    many = sh.DepthMapTexels(tris, vp, size)
    many.require_points(receivers(size * size // 8, seed=4), kernel)
    assert many.complete
    np.testing.assert_array_equal(_bits(many.depth), _bits(depth))


def test_depth_map_coverage_of_a_known_triangle():
    vp = sh.light_view_projection("directional", [0, 0, 10], [0, 0, 0], [0, 1, 0],
                                  near=2.0, far=12.0, half_size=4.0)
    tri = np.array([[[-4, -4, 0], [4, -4, 0], [-4, 4, 0]]], float)  # window (0,0),(8,0),(0,8)
    depth, _ = sh.depth_map(tri, vp, 8)
    x, y = np.meshgrid(np.arange(8), np.arange(8))  # x, y of texel (x, y)
    covered = x + y <= 7  # centres with (x + 0.5) + (y + 0.5) <= 8, edge included
    img = depth[7 - y, x]  # image-style storage
    assert covered.sum() == 36
    np.testing.assert_allclose(img[covered], 0.8)  # distance 10: (10 - 2) / (12 - 2)
    np.testing.assert_array_equal(img[~covered], 1.0)
    # with the other half of the square: no gaps on the shared edge
    both = np.concatenate([tri, [[[4, -4, 0], [4, 4, 0], [-4, 4, 0]]]])
    depth, _ = sh.depth_map(both, vp, 8)
    np.testing.assert_allclose(depth, 0.8)
    # nearer triangle wins (LESS)
    depth, _ = sh.depth_map(np.concatenate([both, tri + [0, 0, 2]]), vp, 8)
    np.testing.assert_allclose(depth[7 - y, x][covered], 0.6)


def test_edge_on_triangles_give_no_nan_hard_case_11():
    vp = sh.light_view_projection("directional", [0, 0, 10], [0, 0, 0], [0, 1, 0],
                                  near=2.0, far=12.0, half_size=4.0)
    edge_on = np.array([[[-2, 0, -1], [2, 0, -1], [0, 0, 3]]], float)  # contains the light dir
    depth, slope = sh.depth_map(edge_on, vp, 8)
    np.testing.assert_array_equal(depth, 1.0)
    np.testing.assert_array_equal(slope, 0.0)
    # m = inf: the slope term is skipped when its factor is 0 (no 0 * inf = NaN) ...
    b = sh.depth_bias(1e-3, 0.0, np.inf)
    assert b == 1e-3
    vis = sh.shadow_test([0.5, 0.6], [0.5, 0.5], 1e-3, 0.0, [np.inf, np.nan])
    assert vis.tolist() == [True, False]
    # ... and with a nonzero factor the bias is infinite (everything lit), still no NaN
    assert sh.depth_bias(1e-3, 2.0, np.inf) == np.inf
    assert sh.shadow_test(0.9, 0.1, 0.0, 2.0, np.inf)
    assert sh.depth_bias(1e-3, 2.0, np.inf, clamp=0.01) == 0.01  # glPolygonOffsetClamp
    with pytest.raises(ValueError, match="slope"):
        sh.depth_bias(0.0, 1.0, np.nan)


# --------------------------------------------------------------------------- acne, PCF
def receivers(n=4000, seed=0):
    rng = np.random.default_rng(seed)
    return np.stack([rng.uniform(-2, 2, n), np.zeros(n), rng.uniform(-2, 2, n)], -1)


def test_shadow_acne_without_bias_disappears_with_slope_bias():
    vp = directional_vp()
    depth, slope = sh.depth_map(quad(0.0, 3.0), vp, 128)
    p = receivers()
    no_bias = sh.shadow_map_visibility(p, vp, depth)
    assert 0.3 < 1 - no_bias.mean() < 0.7  # about half the lit plane shadows itself
    biased = sh.shadow_map_visibility(p, vp, depth, slope, constant_bias=1e-9, slope_bias=1.0)
    np.testing.assert_array_equal(biased, 1.0)


def analytic_shadow(p, y_occ, h):
    """Ground point p is shadowed by the square |x|, |z| < h at height y_occ (light L)."""
    q = p - (y_occ / -L[1]) * L
    return (np.abs(q[:, 0]) < h) & (np.abs(q[:, 2]) < h)


def test_ray_visible_matches_analytic_shadow():
    p = receivers(3000, seed=1)
    tris = np.concatenate([quad(0.0, 3.0), quad(1.0, 0.5)])
    vis = sh.ray_visible(p, L, tris, kind="directional")
    q = p - (1.0 / -L[1]) * L
    clear = np.minimum(np.abs(np.abs(q[:, 0]) - 0.5), np.abs(np.abs(q[:, 2]) - 0.5)) > 1e-9
    np.testing.assert_array_equal(vis[clear], ~analytic_shadow(p, 1.0, 0.5)[clear])


def test_shadow_map_agrees_with_ray_tracing_except_near_the_edge():
    vp, size = directional_vp(), 128
    occ = quad(1.0, 0.5)
    tris = np.concatenate([quad(0.0, 3.0), occ])
    depth, slope = sh.depth_map(tris, vp, size)
    p = receivers(6000, seed=2)
    smap = sh.shadow_map_visibility(p, vp, depth, slope, constant_bias=1e-7, slope_bias=1.0)
    truth = sh.ray_visible(p, L, tris, kind="directional")
    bad = (smap > 0.5) != truth
    assert 0 < truth.size - truth.sum()  # there is a shadow
    # distance (texels) from each disagreeing point to the occluder's outline in the map
    corners, _ = sh.project_to_light(occ[[0, 0, 0, 1], [0, 1, 2, 2]], vp, size)
    c2 = corners[:, :2]
    pw, _ = sh.project_to_light(p[bad], vp, size)

    def seg_dist(x, a, b):
        t = np.clip(((x - a) @ (b - a)) / ((b - a) @ (b - a)), 0, 1)
        return np.linalg.norm(x - (a + t[:, None] * (b - a)), axis=1)

    dist = np.min([seg_dist(pw[:, :2], c2[i], c2[(i + 1) % 4]) for i in range(4)], axis=0)
    assert np.all(dist <= 2.0)
    assert bad.mean() < 0.01


def test_pcf_known_fractions():
    depth = np.ones((8, 8))
    depth[:, :4] = 0.0  # columns x < 4 hold an occluder at depth 0
    c = lambda x: np.array([x, 4.5, 0.5])  # noqa: E731
    assert sh.pcf(c(4.0), depth, 2) == 0.5   # taps x = 3, 4
    assert sh.pcf(c(4.0), depth, 4) == 0.5   # taps 2..5
    assert sh.pcf(c(4.5), depth, 3) == pytest.approx(2 / 3)  # taps 3, 4, 5
    assert sh.pcf(c(6.5), depth, 3) == 1.0 and sh.pcf(c(1.5), depth, 3) == 0.0
    assert sh.pcf(c(0.2), depth, 5) == 0.0  # clamped to the edge
    for x in (0.3, 3.9, 4.1, 7.7):
        assert sh.pcf(c(x), depth, 1) == float(sh.shadow_lookup(c(x), depth))
    with pytest.raises(ValueError, match="kernel"):
        sh.pcf(c(1.0), depth, 0)


def test_shadow_map_visibility_outside_frustum_is_lit():
    vp = directional_vp(1.0)
    depth = np.zeros((4, 4))  # everything inside is occluded
    v = sh.shadow_map_visibility([[0, 0, 0], [50, 0, 0]], vp, depth)
    assert v.tolist() == [0.0, 1.0]


def test_ray_visible_point_light_segment():
    occ = quad(1.0, 0.5)
    p = np.array([[0, 0, 0], [10, 0, 0], [0, 0.5, 0]], float)
    vis = sh.ray_visible(p, [0, 5, 0], occ, kind="point")
    assert vis.tolist() == [False, True, False]
    # an occluder beyond the light casts nothing on the points below it
    assert sh.ray_visible(p, [0, 0.8, 0], occ).tolist() == [True, True, True]


# --------------------------------------------------------------------------- hard case 10
def grid_mesh(n, heights, jitter=None, seed=0):
    rng = np.random.default_rng(seed)
    x, y = np.meshgrid(np.arange(n + 1.0), np.arange(n + 1.0), indexing="ij")
    if jitter:
        x = x + rng.uniform(-jitter, jitter, x.shape)
        y = y + rng.uniform(-jitter, jitter, y.shape)
    v = np.stack([x, y, heights(rng, x.shape)], -1)
    tris = []
    for i in range(n):
        for j in range(n):
            a, b, c, d = v[i, j], v[i + 1, j], v[i + 1, j + 1], v[i, j + 1]
            tris += [[a, b, c], [a, c, d]] if rng.random() < 0.5 else [[a, b, d], [b, c, d]]
    tris = np.array(tris)
    flip = rng.random(len(tris)) < 0.5  # mixed winding must not matter
    tris[flip] = tris[flip][:, ::-1]
    return v, tris


def test_rays_through_shared_edges_and_vertices_hit_exactly_once():
    n = 8
    _, tris = grid_mesh(n, lambda rng, s: rng.uniform(-1, 1, s))
    # vertical rays through every interior vertex (x, y integers) and edge midpoint
    xy = np.stack(np.meshgrid(np.arange(1, n, 0.5), np.arange(1, n, 0.5)), -1).reshape(-1, 2)
    o = np.concatenate([xy, np.full((len(xy), 1), 5.0)], 1)
    hit, t = sh.ray_triangle_hits(o, [0, 0, -1], tris)
    assert hit.sum(axis=1).tolist() == [1] * len(o)
    assert np.all(np.isfinite(t[hit]))


def test_steep_rays_aimed_at_vertices_and_edges_of_a_jittered_mesh():
    n = 10
    v, tris = grid_mesh(n, lambda rng, s: rng.uniform(-0.05, 0.05, s), jitter=0.3, seed=4)
    targets = v[1:-1, 1:-1].reshape(-1, 3)
    mids = np.concatenate([(tris[:, 0] + tris[:, 1]) / 2, (tris[:, 1] + tris[:, 2]) / 2])
    keep = np.all((mids[:, :2] > 1) & (mids[:, :2] < n - 1), axis=1)
    targets = np.concatenate([targets, mids[keep]])
    rng = np.random.default_rng(7)
    for _ in range(20):
        d = rng.normal(size=3)
        d[2] = -(abs(d[2]) + 2 * math.hypot(d[0], d[1]))  # steep: crosses the sheet once
        hit, _ = sh.ray_triangle_hits(targets - rng.uniform(1, 10) * d, d, tris)
        assert np.all(hit.sum(axis=1) == 1)


def test_closed_cube_rays_through_vertices_and_diagonals():
    c = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float)
    idx = lambda x, y, z: 4 * x + 2 * y + z  # noqa: E731
    quads = [  # the six faces, counterclockwise from outside
        (idx(0, 0, 0), idx(0, 1, 0), idx(1, 1, 0), idx(1, 0, 0)),
        (idx(0, 0, 1), idx(1, 0, 1), idx(1, 1, 1), idx(0, 1, 1)),
        (idx(0, 0, 0), idx(1, 0, 0), idx(1, 0, 1), idx(0, 0, 1)),
        (idx(0, 1, 0), idx(0, 1, 1), idx(1, 1, 1), idx(1, 1, 0)),
        (idx(0, 0, 0), idx(0, 0, 1), idx(0, 1, 1), idx(0, 1, 0)),
        (idx(1, 0, 0), idx(1, 1, 0), idx(1, 1, 1), idx(1, 0, 1)),
    ]
    tris = np.array([c[[a, b, q]] for a, b, q, _ in quads] + [c[[a, q, d]] for a, _, q, d in quads])
    origins = np.array([[2, 2, 2], [0.5, 0.5, 3], [0.25, 0.6, 3], [-1, -1, -1]], float)
    dirs = np.array([[-1, -1, -1], [0, 0, -1], [0, 0, -1], [1, 1, 1]], float)
    hit, t = sh.ray_triangle_hits(origins, dirs, tris)
    assert hit.sum(axis=1).tolist() == [2, 2, 2, 2]  # in once, out once
    np.testing.assert_allclose(np.sort(t[0][hit[0]]), [1, 2])


# --------------------------------------------------------------------------- fast = literal
def both(p, light, tris, kind, offset=1e-6):
    """ray_visible (grid of candidate pairs) and ray_visible_literal (all pairs), asserted
    equal element for element; returns the visibility."""
    fast = sh.ray_visible(p, light, tris, kind=kind, offset=offset)
    lit = sh.ray_visible_literal(p, light, tris, kind=kind, offset=offset)
    np.testing.assert_array_equal(fast, lit)
    return fast


@pytest.mark.parametrize("seed", range(4))
def test_fast_visibility_equals_literal_on_random_soups(seed):
    rng = np.random.default_rng(seed)
    tris = rng.uniform(-2, 2, (60, 3, 3))
    tris[:10] *= 0.05  # small ones, besides large ones crossing many cells
    p = rng.uniform(-3, 3, (2000, 3))
    vis = both(p, rng.normal(size=3), tris, "directional")
    assert 0 < vis.sum() < len(p)  # the case is not trivial either way
    light = rng.uniform(-1, 1, 3)  # a point light among the triangles
    vis = both(p, light, tris, "point")
    assert 0 < vis.sum() < len(p)


def test_fast_visibility_rays_through_shared_edges_and_vertices():
    n = 8
    _, tris = grid_mesh(n, lambda rng, s: rng.uniform(-1, 1, s))
    xy = np.stack(np.meshgrid(np.arange(1, n, 0.5), np.arange(1, n, 0.5)), -1).reshape(-1, 2)
    below = np.concatenate([xy, np.full((len(xy), 1), -5.0)], 1)
    # straight up through every interior vertex and edge midpoint: the sheet has no gap
    assert not both(below, [0.0, 0.0, -1.0], tris, "directional").any()
    # a point light straight above each: the same rays as segments
    for q in below[::7]:
        assert not both(q[None], q + [0.0, 0.0, 15.0], tris, "point").any()
    # slanted segments in the planes y = j, crossing the sheet on its edges along x
    p = np.array([[x, j, -5.0] for x in (1.0, 2.5, 4.0) for j in range(1, n)])
    for j in range(1, n):
        pj = p[p[:, 1] == j]
        assert not both(pj, [5.5, float(j), 10.0], tris, "point").any()


def test_fast_visibility_grazing_rays_and_the_offset():
    floor = quad(0.0, 3.0)
    box_top = quad(1.0, 0.5)
    tris = np.concatenate([floor, box_top])
    rng = np.random.default_rng(3)
    on_floor = receivers(500, seed=5)
    # light along the floor: every ray lies in the floor's plane (det = 0): no hit
    assert both(on_floor, [1.0, 0.0, 0.0], floor, "directional").all()
    assert both(on_floor, [-1.0, 0.0, 0.2], tris, "directional").all()  # box top is above
    # nearly grazing from above (lit) and from 1e-3 below the floor: the ray towards
    # (-1, 1e-3, 0) meets y = 0 at x - 1, inside the floor, so every point is shadowed
    assert both(on_floor, [1.0, -1e-12, 0.0], floor, "directional").all()
    assert not both(on_floor + [0, -1e-3, 0], [1.0, -1e-3, 0.0], floor, "directional").any()
    # rays along the quad's shared diagonal and its outer edges, in its plane
    diag = np.array([[-3.0 + s, 0.0, -3.0 + s] for s in rng.uniform(0, 6, 50)])
    assert both(diag, [-1.0, 0.0, -1.0], floor, "directional").all()
    assert both(diag, [3.0, 0.0, 3.0], floor, "point").all()
    # the offset: an occluder 0.5e-6 above a point is its own surface, 2e-6 above shadows
    p = np.array([[0.1, 1.0 - 0.5e-6, 0.2], [0.1, 1.0 - 2e-6, 0.2], [0.1, 1.0, 0.2]])
    assert both(p, [0.0, -1.0, 0.0], tris, "directional").tolist() == [True, False, True]
    assert both(p, [0.1, 5.0, 0.2], tris, "point").tolist() == [True, False, True]
    # a light 0.5e-6 beyond the occluder: the segment's far end is cut off
    assert both(p[1:2], [0.1, 1.0 + 0.5e-6, 0.2], tris, "point", offset=1e-6).tolist() == [True]


def test_fast_visibility_near_and_far_from_the_light():
    tris = np.concatenate([quad(0.0, 3.0), quad(1.0, 0.5)])
    light = np.array([0.0, 1.0 + 1e-4, 0.0])  # just above the box top
    p = np.concatenate([receivers(300, seed=2), light + [[1e-5, 0, 0], [0, 1e-5, 0], [0, -5e-5, 1e-6]]])
    vis = both(p, light, tris, "point")
    assert vis[-1] and vis[-2]  # the box top is beyond them
    far = np.array([[1e7, 2e6, 3e6], [-0.2, -1e7, 0.1], [0.0, 0.5, 0.0]])
    vis = both(far, [0.0, -1.0, 0.0], tris, "directional")
    assert vis.tolist() == [True, False, False]
    both(far, [0.0, 30.0, 0.0], tris, "point")


@pytest.mark.parametrize("kind", ["directional", "point"])
def test_grid_candidates_contain_every_hit_pair(kind):
    rng = np.random.default_rng(11)
    tris = rng.uniform(-2, 2, (200, 3, 3)) * rng.uniform(0.02, 1, (200, 1, 1)) + rng.uniform(-2, 2, (200, 1, 3))
    p = rng.uniform(-3, 3, (3000, 3))
    light = rng.normal(size=3) if kind == "directional" else np.array([0.3, 3.5, -0.2])
    _, o, d, t_max, off = sh._shadow_rays(p, light, kind, 1e-6)
    hit, t = sh.ray_triangle_hits(o, d, tris, t_min=off)
    hit &= t < t_max[:, None]
    ri, ti = sh.ShadowRayGrid(tris, kind, light).candidates(o)
    cand = np.zeros_like(hit)
    cand[ri, ti] = True
    assert hit.sum() > 100
    assert not np.any(hit & ~cand)  # every hit pair is a candidate
    assert cand.sum() < 0.2 * cand.size  # and the grid rules out most pairs


def _tilted_sheet_slivers_and_specks(rng, n=6):
    """A flat jittered-free sheet in a random plane (u, v its in-plane axes), slivers
    (an edge of 1e-12 or a width of 1e-9) and 1e-6 specks far out: the inputs where
    rounding decides the watertight test."""
    u, v = np.linalg.qr(rng.normal(size=(3, 3)))[0][:, :2].T
    base = rng.uniform(-1, 1, 3)
    _, flat = grid_mesh(n, lambda rng, s: np.zeros(s), seed=int(rng.integers(1 << 30)))
    sheet = base + 0.4 * (flat[..., :1] * u + flat[..., 1:2] * v)
    rot = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    slivers = rng.uniform(-2, 2, (20, 1, 3)) + np.array([[0, 0, 0], [1, 0, 0], [2, 1e-12, 0]]) @ rot
    slivers[10:, 2] += 1e-9 * rng.normal(size=(10, 3))
    specks = rng.uniform(-20, 20, (20, 1, 3)) + 1e-6 * rng.normal(size=(20, 3, 3))
    return np.concatenate([sheet, slivers, specks]), base, u, v


@pytest.mark.parametrize("seed", range(6))
def test_sphere_test_keeps_every_hit_pair_on_hard_inputs(seed):
    """TriangleSpheres.may_hit rules out no (ray, triangle) pair the watertight test hits:
    rays in the sheet's plane through its vertices and edges (edge-on pairs, misses by
    rule; its G term keeps them anyway), 1e-13 off the plane, along a sliver, random ones;
    both kinds of light."""
    rng = np.random.default_rng(seed)
    tris, base, u, v = _tilted_sheet_slivers_and_specks(rng)
    n_up = np.cross(u, v)
    on = base + 0.4 * rng.integers(0, 7, (300, 1)) * u + rng.uniform(-0.5, 3, (300, 1)) * v
    p = np.concatenate([on - 3 * u, on + 1e-13 * rng.normal(size=(300, 3)), rng.uniform(-3, 3, (300, 3))])
    lights = {
        "directional": [-u, -(u + 1e-14 * n_up), rng.normal(size=3), tris[0, 0] - tris[85, 1]],
        "point": [base + 5 * u, base + 5 * u + 1e-13 * n_up, tris[82, 0] + 3 * (tris[82, 1] - tris[82, 0]),
                  rng.uniform(-3, 3, 3)],
    }
    ri, ti = np.nonzero(np.ones((len(p), len(tris)), dtype=bool))
    culled = hits = 0
    for kind, ls in lights.items():
        for light in ls:
            _, o, d, t_max, off = sh._shadow_rays(p, light, kind, 1e-6)
            hit, t = sh.ray_triangle_hits(o, d, tris, t_min=off)
            hit &= t < t_max[:, None]
            spheres = sh.TriangleSpheres(tris, np.asarray(light, float) if kind == "point" else np.zeros(3))
            keep = spheres.may_hit(spheres.rays(o, d), sh._columns(o), ri, ti).reshape(hit.shape)
            assert not np.any(hit & ~keep)  # every hit pair is kept
            hits, culled = hits + hit.sum(), culled + np.sum(~keep)
    assert hits > 20
    assert culled > 0.25 * 8 * ri.size  # and many are ruled out (not the grazing ones)


@pytest.mark.parametrize("seed", range(4))
def test_a_ray_in_a_triangles_plane_misses_it(seed):
    """The edge-on rule: rays lying in the plane of a tilted triangle (random plane; in-plane
    origins outside the triangle, in-plane directions) never hit it, in the all-pairs and
    the candidate-pair forms alike, where an exact ``det != 0`` test let the rounding of
    the shear decide; a ray crossing the plane at 1e-9 rad through the triangle's inside
    still hits it, at its crossing."""
    rng = np.random.default_rng(seed)
    u, v = np.linalg.qr(rng.normal(size=(3, 3)))[0][:, :2].T
    n = np.cross(u, v)
    base = rng.uniform(-1, 1, 3)
    tri = base + np.array([[0.0, 0.0], [1.0, 0.1], [0.3, 0.9]]) @ np.stack([u, v])
    ang = rng.uniform(0, 2 * np.pi, 2000)
    o = base + (rng.uniform(1.5, 3.0, 2000)[:, None] * np.stack([np.cos(ang), np.sin(ang)], 1)) @ np.stack([u, v])
    towards = rng.uniform(-1, 1, (2000, 2)) @ np.stack([u, v])
    hit, _ = sh.ray_triangle_hits(o, towards, tri[None])
    assert not hit.any()
    light = o[0] + 5 * towards[0]
    assert np.array_equal(sh.ray_visible(o[:1], light, tri[None], kind="point"),
                          sh.ray_visible_literal(o[:1], light, tri[None], kind="point"))
    inside = base + np.array([0.45, 0.35]) @ np.stack([u, v])
    d = (u + 0.3 * v) / np.linalg.norm(u + 0.3 * v) + 1e-9 * n
    hit, t = sh.ray_triangle_hits(inside - d, d, tri[None])
    assert hit.all() and abs(t[0, 0] - 1.0) < 1e-6
