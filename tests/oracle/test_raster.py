"""oracle.raster: exact coverage, the top-left rule, sample patterns, analytic coverage."""

from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from oracle import raster as R

coord = st.floats(-4.0, 36.0, allow_nan=False)
pt = st.tuples(coord, coord)


def test_top_left_test_vector_d3d11():
    # hard case 1 / D3D11 3.4.2.1: two triangles sharing the diagonal of a 5x5 square
    a = R.coverage_mask([[0, 0], [5, 0], [5, 5]], 5, 5)[..., 0]
    b = R.coverage_mask([[0, 5], [0, 0], [5, 5]], 5, 5)[..., 0]
    assert a.sum() == 15 and b.sum() == 10
    assert not np.any(a & b) and np.all(a | b)


def test_point_sample_is_pixel_center():
    # seed: pixel (x, y) is centered at (x + 0.5, y + 0.5): the triangle x + y < 1.01 holds
    # pixel (0, 0)'s center (0.5 + 0.5 = 1), the triangle x + y < 0.99 holds none
    m = R.coverage_mask([[0, 0], [1.01, 0], [0, 1.01]], 4, 4)[..., 0]
    assert m[3, 0] and m.sum() == 1  # row 3 = y 0 (image order)
    m = R.coverage_mask([[0, 0], [0.99, 0], [0, 0.99]], 4, 4)[..., 0]
    assert m.sum() == 0


@settings(max_examples=60, deadline=None)
@given(pt, pt, pt, pt)
def test_shared_edge_covered_exactly_once(a, b, c, d):
    # a quad split along its diagonal a-c: no sample covered twice, none of the union lost
    t1 = R.coverage_mask([a, b, c], 32, 32)[..., 0]
    t2 = R.coverage_mask([a, c, d], 32, 32)[..., 0]
    assert not np.any(t1 & t2) or _overlapping(a, b, c, d)


def _overlapping(a, b, c, d) -> bool:
    # triangles abc and acd overlap (not just touch) when b and d are on the same side of ac
    def side(p):
        return np.sign((c[0] - a[0]) * (p[1] - a[1]) - (c[1] - a[1]) * (p[0] - a[0]))
    return side(b) == side(d) and side(b) != 0


@settings(max_examples=40, deadline=None)
@given(st.integers(3, 12), st.floats(0, 6.28), st.floats(3.0, 15.0), st.tuples(coord, coord))
def test_fan_shared_vertex_and_edges_cover_once(n, phase, radius, center):
    # a triangle fan around a shared center vertex covering a convex polygon
    ang = phase + np.linspace(0, 2 * np.pi, n, endpoint=False)
    ring = np.stack([center[0] + radius * np.cos(ang), center[1] + radius * np.sin(ang)], 1)
    total = np.zeros((32, 32), int)
    for i in range(n):
        total += R.coverage_mask([center, ring[i], ring[(i + 1) % n]], 32, 32)[..., 0]
    assert total.max() <= 1
    # every sample strictly inside the polygon is covered exactly once; "strictly" means
    # farther from the edge than snapping can move it (each vertex by <= sqrt(2)/512 px,
    # so an edge by < 2^-8 px; a margin of 1e-3 radius was below that and failed on
    # n=6, phase=4.4453125, radius=4, center=(0, 1.103515625))
    ys, xs = np.mgrid[0:32, 0:32]
    px, py = xs + 0.5, 31 - ys + 0.5
    inside = np.ones((32, 32), bool)
    for i in range(n):
        p0, p1 = ring[i], ring[(i + 1) % n]
        e = (p1[0] - p0[0]) * (py - p0[1]) - (p1[1] - p0[1]) * (px - p0[0])
        inside &= e > np.hypot(*(p1 - p0)) * 2.0 ** -8
    assert np.all(total[inside] == 1)


def test_edge_function_signs_are_exact():
    # hard case 1: a = (12, 12), b = (24, 24), p on a grid of float32 ulps around (0.5, 0.5);
    # after snapping, the integer edge function's sign equals the exact rational sign
    a, b = np.array([12.0, 12.0]), np.array([24.0, 24.0])
    base = np.float32(0.5)
    offs = np.arange(-64, 64)
    xs = np.array([np.nextafter(base, np.float32(2 if k > 0 else -2)) if k else base for k in offs])
    p = np.stack(np.meshgrid(xs, xs), -1).reshape(-1, 2).astype(np.float64)
    sa, sb, sp = R.snap(a), R.snap(b), R.snap(p)
    e = R.edge_function(sa, sb, sp)
    exact = [(Fraction(int(sb[0] - sa[0])) * Fraction(int(q[1] - sa[1]))
              - Fraction(int(sb[1] - sa[1])) * Fraction(int(q[0] - sa[0]))) for q in sp]
    assert np.array_equal(np.sign(e), np.sign(np.array([float(x) for x in exact])))
    # and naive float32 evaluation on the raw inputs really does get signs wrong
    a32, b32, p32 = a.astype(np.float32), b.astype(np.float32), p.astype(np.float32)
    naive = (b32[0] - a32[0]) * (p32[:, 1] - a32[1]) - (b32[1] - a32[1]) * (p32[:, 0] - a32[0])
    truth = np.sign((p[:, 1] - 12.0) - (p[:, 0] - 12.0))
    assert np.count_nonzero(np.sign(naive) != truth) > 0


@pytest.mark.parametrize("tri", [[[1, 1], [5, 5], [9, 9]], [[3, 3], [3, 3], [3, 3]], [[0, 2], [8, 2], [4, 2]]])
def test_zero_area_triangles_cover_nothing(tri):
    # hard case 2
    assert R.coverage_mask(tri, 10, 10).sum() == 0
    assert R.analytic_coverage(tri, 10, 10).sum() == 0


def test_sliver_covers_few_pixels_without_nan():
    m = R.coverage_mask([[0, 5.0], [30, 5.01], [0, 5.02]], 32, 16, samples="msaa16")
    assert m.sum() >= 0  # no exception
    a = R.analytic_coverage([[0, 5.0], [30, 5.01], [0, 5.02]], 32, 16)
    assert np.all(np.isfinite(a)) and a.sum() == pytest.approx(0.5 * 30 * 0.02, rel=1e-9)


def test_inside_matches_coverage_mask():
    tri = [[1.3, 0.2], [14.6, 7.9], [4.1, 13.3]]
    m = R.coverage_mask(tri, 16, 16)[..., 0]
    ys, xs = np.mgrid[0:16, 0:16]
    ins = R.inside(tri, xs + 0.5, (15 - ys) + 0.5)
    assert np.array_equal(ins.astype(bool), m)


def test_custom_sample_positions():
    """msaaN(x y, ...) places N samples where given (Vulkan's convention, as the table:
    y down from the upper-left corner); the standard numbers give the standard pattern."""
    assert R.standard_locations(4) == [(0.375, 0.125), (0.875, 0.375), (0.125, 0.625), (0.625, 0.875)]
    name = R.custom_samples(R.standard_locations(4))
    assert R.parse_samples(name) == ("msaa", 4)
    np.testing.assert_array_equal(R.sample_offsets(name), R.sample_offsets("msaa4"))
    own = R.sample_offsets("msaa2(0.25 0.125, 0.75 0.5)")
    np.testing.assert_array_equal(own, [[0.25, 0.875], [0.75, 0.5]])
    for bad, words in [("msaa2(0.5 0.5)", "lists 1 positions, expected 2"), ("msaa1(0.5 1.0)", "outside"),
                       ("msaa1(0.5)", "'x y' pairs"), ("msaa3(0 0, 0 0, 0 0)", "1, 2, 4, 8 or 16")]:
        with pytest.raises(ValueError, match=words):
            R.parse_samples(bad)
    with pytest.raises(ValueError, match="1, 2, 4, 8, 16"):
        R.standard_locations(3)


def test_vulkan_standard_locations():
    # Vulkan 1.3 "standard sample locations" (origin upper-left, y down)
    off = R.sample_offsets("msaa4")
    np.testing.assert_allclose(off[:, 0], [0.375, 0.875, 0.125, 0.625])
    np.testing.assert_allclose(1 - off[:, 1], [0.125, 0.375, 0.625, 0.875])
    for n in (1, 2, 4, 8, 16):
        o = R.sample_offsets(f"msaa{n}")
        assert o.shape == (n, 2) and np.all((o >= 0) & (o <= 1))
        assert len({tuple(x) for x in o}) == n
        np.testing.assert_allclose(o.mean(axis=0), [0.5, 0.5], atol=1 / 16)
    g = R.sample_offsets("ssaa4")
    assert g.shape == (16, 2) and sorted(set(g[:, 0])) == [0.125, 0.375, 0.625, 0.875]
    with pytest.raises(ValueError, match="samples"):
        R.parse_samples("msaa3")


def test_offscreen_vertices():
    m = R.coverage_mask([[-1000, -1000], [1000, -1000], [0, 1000]], 8, 8)
    assert m.all()


def test_analytic_coverage_sum_is_area_and_full_pixels_are_one():
    tri = np.array([[1.25, 0.5], [12.75, 3.5], [5.5, 11.0]])
    a = R.analytic_coverage(tri, 16, 16)
    u, v = tri[1] - tri[0], tri[2] - tri[0]
    area = 0.5 * abs(u[0] * v[1] - u[1] * v[0])
    assert a.sum() == pytest.approx(area, rel=1e-12)
    assert a.max() == pytest.approx(1.0) and a.min() == 0.0


@settings(max_examples=25, deadline=None)
@given(pt, pt, pt)
def test_analytic_coverage_is_the_limit_of_supersampling(a, b, c):
    tri = np.array([a, b, c]) * 0.5
    exact = R.analytic_coverage(tri, 16, 16)
    ss = R.coverage_mask(tri, 16, 16, samples="ssaa16").mean(axis=2)
    # a 16x16 grid misjudges at most a band of width 1/16 along each edge crossing a pixel
    assert np.max(np.abs(exact - ss)) <= 2 * 16 / 256 + 1e-9
    perim = sum(np.linalg.norm(tri[i] - tri[(i + 1) % 3]) for i in range(3))
    assert abs(exact.sum() - ss.sum()) <= perim / 16 + 1e-9


def test_depth_test_less():
    z = np.array([0.2, 0.5, 0.5])
    zb = np.array([0.3, 0.5, np.inf])
    assert R.depth_test_less(z, zb).tolist() == [True, False, True]


@settings(max_examples=30, deadline=None)
@given(st.lists(st.tuples(pt, pt, pt), min_size=1, max_size=12), st.sampled_from(["point", "msaa4", "ssaa2"]))
def test_batched_rasterizer_equals_the_triangle_loop(tris, samples):
    offs = R.offsets_to_fixed(R.sample_offsets(samples))
    v = R.snap(np.array(tris, dtype=float).reshape(-1, 3, 2))
    batch = R.rasterize_batch(v, 32, 32, offs, chunk_rows=40)  # small chunks: exercise chunking
    got = sorted(zip(batch.tri.tolist(), batch.x.tolist(), batch.y.tolist(), batch.s.tolist(),
                     map(tuple, batch.e.tolist()), strict=True))
    want = []
    for t in range(len(v)):
        f = R.rasterize_fixed(v[t], 32, 32, offs)
        if f is not None:
            want += zip([t] * len(f.x), f.x.tolist(), f.y.tolist(), f.s.tolist(), map(tuple, f.e.tolist()),
                        strict=True)
            assert batch.swapped[t] == (f.order != (0, 1, 2)) and batch.area2[t] == f.area2
    assert got == sorted(want)


# ------------------------------------------------------------------ appended: fast analytic, float raster
_HARD_TRIANGLES = [
    [[0.5, 1.0], [9.5, 1.0], [5.0, 7.0]],  # a horizontal edge
    [[2.0, 0.0], [2.0, 6.0], [9.0, 3.3]],  # a vertical edge on a pixel boundary
    [[1.0, 1.0], [9.0, 5.0], [3.0, 7.0]],  # vertices on pixel corners, edges through corners
    [[0.0, 0.0], [8.0, 8.0], [0.0, 8.0]],  # the diagonal through every corner it passes
    [[-3.0, 2.2], [15.0, 2.21], [-3.0, 2.205]],  # a sliver 0.01 px thick, off screen at both ends
    [[0.3, 0.3], [11.7, 0.3001], [0.3, 0.31]],  # a sliver along a row
    [[5.0, 5.0], [5.5, 5.0], [5.0, 5.5]],  # inside one pixel
    [[4.0, 3.0], [4.0, 3.0], [9.0, 6.0]],  # zero area
    [[9.5, 1.0], [0.5, 1.0], [5.0, 7.0]],  # clockwise
    [[-40.0, -30.0], [60.0, -20.0], [6.0, 50.0]],  # covers the whole screen
]


def test_analytic_coverage_fast_equals_the_polygon_clipping_form():
    """The closed form (Green's theorem per column) against the literal per-pixel polygon
    clipping on random triangles and on the hard ones: slivers, edges along pixel
    boundaries and through pixel corners, degenerate, clockwise, larger than the screen."""
    rng = np.random.default_rng(7)
    tris = [rng.uniform(-4, 22, (3, 2)) for _ in range(40)]
    tris += [rng.integers(-2, 20, (3, 2)).astype(float) for _ in range(20)]  # corners only
    tris += [np.array(t, dtype=float) for t in _HARD_TRIANGLES]
    for tri in tris:
        fast = R.analytic_coverage_fast(tri, 17, 13)
        np.testing.assert_allclose(fast, R.analytic_coverage(tri, 17, 13), atol=1e-12, err_msg=str(tri))
    with pytest.raises(ValueError, match="finite"):
        R.analytic_coverage_fast([[0, 0], [1, np.nan], [0, 1]], 4, 4)


@settings(max_examples=30, deadline=None)
@given(st.lists(st.tuples(pt, pt, pt), min_size=1, max_size=10))
def test_float64_raster_on_snapped_vertices_is_the_fixed_point_raster(tris):
    """On vertices already on the 8-bit subpixel grid every float64 edge function is exact
    (coordinates of < 14 bits, products of < 28), so with the top-left rule the float
    rasterizer covers the same pixel centers as the integer one, with the same edge values."""
    v = R.snap(np.array(tris, dtype=float).reshape(-1, 3, 2))
    fixed = R.rasterize_batch(v, 32, 32, R.offsets_to_fixed(R.sample_offsets("point")))
    flt = R.rasterize_float(v / 256.0, 32, 32, np.float64, top_left=True, chunk_samples=300)
    want = sorted(zip(fixed.tri.tolist(), fixed.x.tolist(), fixed.y.tolist(),
                      map(tuple, (fixed.e / 65536.0).tolist()), strict=True))
    got = sorted(zip(flt.tri.tolist(), flt.x.tolist(), flt.y.tolist(), map(tuple, flt.e.tolist()), strict=True))
    assert got == want
    assert np.array_equal(flt.swapped, fixed.swapped)


def test_float_raster_inclusive_rule_covers_shared_edge_samples_twice():
    """A 5x5 square split along its diagonal: the 5 pixel centers (i + 1/2, i + 1/2) lie on
    the shared edge; ``e >= 0`` covers them twice, the top-left rule once (D3D11 3.4.2.1)."""
    tris = np.array([[[0, 0], [5, 0], [5, 5]], [[0, 5], [0, 0], [5, 5]]], dtype=float)
    for dtype in (np.float32, np.float64):
        for top_left, twice in ((False, 5), (True, 0)):
            f = R.rasterize_float(tris, 5, 5, dtype, top_left=top_left)
            count = np.zeros((5, 5), int)
            np.add.at(count, (f.y, f.x), 1)
            assert (count == 2).sum() == twice and (count >= 1).all()
            assert f.e.dtype == np.dtype(dtype)
            np.testing.assert_allclose(f.barycentric.sum(axis=1), 1.0, rtol=1e-6)


def test_float32_edge_functions_misclassify_samples_near_an_edge():
    """A pixel center 1e-8..1e-6 px from an edge whose vertices float32 cannot hold: the
    exact answer (rational arithmetic on the float64 inputs) is what float64 gives, and
    float32 gets a good part of them wrong (measured 31%; its spacing near 10 px is ~1e-6 px)."""
    rng = np.random.default_rng(3)
    p = np.array([10.5, 10.5])
    tris, exact = [], []
    for _ in range(200):
        th = rng.uniform(0, 2 * np.pi)
        u, n = np.array([np.cos(th), np.sin(th)]), np.array([-np.sin(th), np.cos(th)])
        d = rng.choice([-1, 1]) * 10 ** rng.uniform(-8, -6)
        a, b, c = p - 7.3 * u + d * n, p + 9.1 * u + d * n, p - 5.0 * n
        tri = np.array([a, b, c])
        tris.append(tri)
        fa, fb, fc, fp = ([Fraction(float(x)) for x in q] for q in (a, b, c, p))

        def edge(s, t, q):
            return (t[0] - s[0]) * (q[1] - s[1]) - (t[1] - s[1]) * (q[0] - s[0])
        area = edge(fa, fb, fc)
        es = [edge(fb, fc, fp), edge(fc, fa, fp), edge(fa, fb, fp)]
        exact.append(all(e * area > 0 for e in es))
    exact = np.array(exact)
    assert 0 < exact.sum() < len(exact)

    def covered(dtype):
        f = R.rasterize_float(np.array(tris), 24, 24, dtype)
        hit = np.zeros(len(tris), bool)
        hit[f.tri[(f.x == 10) & (f.y == 10)]] = True
        return hit
    assert np.array_equal(covered(np.float64), exact)
    assert (covered(np.float32) != exact).mean() > 0.2


def _fragment_set(fr, t=None):
    tri = fr.tri.tolist() if t is None else [t] * len(fr.x)
    return set(zip(tri, fr.x.tolist(), fr.y.tolist(), fr.s.tolist(), map(tuple, fr.e.tolist()), strict=True))


@pytest.mark.parametrize("bits", [1, 4, 8, 12, 16])
@pytest.mark.parametrize("top_left", [True, False])
def test_row_walk_equals_the_triangle_loop_at_every_precision(bits, top_left):
    """The row walk's integer divisions with negative numerators, edges parallel to rows,
    the fill rule and chunking, on adversarial triangles: sample-aligned vertices (edges
    through sample points), slivers, off-screen ones and coordinates near the exact range."""
    rng = np.random.default_rng(bits * 2 + top_left)
    w, h = 40, 24
    one = 1 << bits
    tris = [rng.integers(-8 * one, 48 * one, (3, 2)) for _ in range(24)]  # anywhere, any fixed point
    tris += [rng.integers(-4, 44, (3, 2)) * one + one // 2 for _ in range(12)]  # vertices on pixel centers
    tris += [np.array([[0, 3 * one], [40 * one, 3 * one + k], [0, 3 * one + 2 * k]]) for k in (0, 1, 2, 7)]  # slivers
    tris += [np.array([[-R.MAX_FIXED, -R.MAX_FIXED], [R.MAX_FIXED, 0], [0, R.MAX_FIXED]])]  # the exact range's edge
    v = np.array(tris, dtype=np.int64)
    for samples in ("point", "msaa4", "msaa16", "ssaa2", "ssaa4"):
        try:
            offs = R.offsets_to_fixed(R.sample_offsets(samples), bits)
        except ValueError:  # the pattern needs more subpixel bits than this precision has
            continue
        batch = R.rasterize_batch(v, w, h, offs, bits, top_left, chunk_rows=64)
        want = set()
        for t in range(len(v)):
            f = R.rasterize_fixed(v[t], w, h, offs, bits, top_left)
            if f is not None:
                want |= _fragment_set(f, t)
        assert _fragment_set(batch) == want, samples
        assert len(batch.x) == len(want)  # and no sample twice
