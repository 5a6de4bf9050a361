"""Tests for oracle.texture against spec clauses, closed forms and properties.

Expected values come from GL 4.6 / Vulkan / EXT_texture_filter_anisotropic clauses worked
by hand (texel indices at s = 0 and s = 1, Table 8.20, NEAREST_MIPMAP level selection),
from closed forms (bilinear and box filters of linear functions are exact, Catmull-Rom
reproduces quadratics, box pyramids preserve the mean, 4/3 storage), from independent
implementations written here (numpy.pad wrap modes, the GL formula with PyGLM, direct
means), and from the notes' hard cases 12, 13, 15 and 18.
"""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pyglm import glm

from oracle import texture as T

ROW = np.array([[10.0, 20.0, 30.0, 40.0]])  # a 4 x 1 texture
BORDER = 99.0


def linear_texture(w: int, h: int, a: float, b: float, c: float) -> np.ndarray:
    """f(u, v) = a + b u + c v sampled at texel centers, stored row 0 = top (v = h - 1/2)."""
    i = np.arange(w) + 0.5
    j = (h - 1 - np.arange(h)) + 0.5
    return a + b * i[None, :] + c * j[:, None]


# ----------------------------------------------------------------------- wrap modes


def test_wrap_index_table_8_20():
    i = np.arange(-8, 12)
    # repeat: i mod 4
    assert T.wrap_index(i, 4, "repeat").tolist() == [k % 4 for k in range(-8, 12)]
    # clamp_to_edge: clamp(i, 0, 3); clamp_to_border: clamp(i, -1, 4)
    assert T.wrap_index(i, 4, "clamp_to_edge").tolist() == [min(max(k, 0), 3) for k in i]
    assert T.wrap_index(i, 4, "clamp_to_border").tolist() == [min(max(k, -1), 4) for k in i]
    # mirrored_repeat: period 8, 0 1 2 3 3 2 1 0
    pattern = [0, 1, 2, 3, 3, 2, 1, 0]
    assert T.wrap_index(i, 4, "mirrored_repeat").tolist() == [pattern[k % 8] for k in i]
    # mirror_clamp_to_edge: mirror once about the left edge, then clamp
    assert T.wrap_index([-5, -2, -1, 0, 2, 9], 4, "mirror_clamp_to_edge").tolist() == [
        3, 1, 0, 0, 2, 3
    ]
    # size 1: everything lands on texel 0 except the border
    assert T.wrap_index([-3, -1, 0, 1, 5], 1, "mirrored_repeat").tolist() == [0, 0, 0, 0, 0]
    assert T.wrap_index([-3, 0, 5], 1, "clamp_to_border").tolist() == [-1, 0, 1]
    assert T.wrap_index([-(2**45), 2**45 + 1], 4, "repeat").tolist() == [0, 1]


# hard case 13: GL 4.6 8.14.2 at s = 0 and s = 1 on the texture 10 20 30 40, border 99.
#   NEAREST s=1: i = floor(4) = 4.  LINEAR s=0: i0 = floor(-1/2) = -1, i1 = 0, alpha = 1/2.
#   LINEAR s=1: u - 1/2 = 3.5, i0 = 3, i1 = 4, alpha = 1/2.
EDGE_CASES = {
    #                 NEAREST s=0, s=1   LINEAR s=0          LINEAR s=1
    "repeat": (10.0, 10.0, (40 + 10) / 2, (40 + 10) / 2),
    "clamp_to_edge": (10.0, 40.0, 10.0, 40.0),
    "mirrored_repeat": (10.0, 40.0, 10.0, 40.0),
    "clamp_to_border": (10.0, BORDER, (BORDER + 10) / 2, (40 + BORDER) / 2),
    "mirror_clamp_to_edge": (10.0, 40.0, 10.0, 40.0),
}


@pytest.mark.parametrize("mode", list(EDGE_CASES))
def test_texel_edges_at_s_0_and_1(mode):
    n0, n1, l0, l1 = EDGE_CASES[mode]
    kw = {"wrap": (mode, "clamp_to_edge"), "border": BORDER}
    assert T.sample_nearest(ROW, [0.0, 1.0], 0.5, **kw).tolist() == [n0, n1]
    assert T.sample_bilinear(ROW, [0.0, 1.0], 0.5, **kw).tolist() == [l0, l1]
    # the same along t on the transposed texture: t = 0 is the bottom row
    col = ROW.T[::-1]  # rows top..bottom = 40 30 20 10, so j = 0 (bottom) is 10
    kw = {"wrap": ("clamp_to_edge", mode), "border": BORDER}
    assert T.sample_nearest(col, 0.5, [0.0, 1.0], **kw).tolist() == [n0, n1]
    assert T.sample_bilinear(col, 0.5, [0.0, 1.0], **kw).tolist() == [l0, l1]


def test_texel_index_formulas():
    assert T.texel_index_nearest([0.0, 0.124, 0.125, 0.999, 1.0], 8).tolist() == [0, 0, 1, 7, 8]
    i0, i1, a = T.texel_index_linear([0.0, 1 / 16, 0.5, 1.0], 8)
    assert i0.tolist() == [-1, 0, 3, 7] and i1.tolist() == [0, 1, 4, 8]
    assert a.tolist() == [0.5, 0.0, 0.5, 0.5]


_PAD = {"repeat": "wrap", "clamp_to_edge": "edge", "mirrored_repeat": "symmetric",
        "clamp_to_border": "constant"}


def _gl_reference(tex, s, t, mode, border, linear):
    """GL 4.6 8.14.2 written independently, with numpy.pad supplying the wrap modes."""
    h, w = tex.shape
    up = tex[::-1]  # up[j, i], j from the bottom
    p = 3 * max(w, h)
    kw = {"constant_values": border} if mode == "clamp_to_border" else {}
    pad = np.pad(up, p, mode=_PAD[mode], **kw)
    u, v = s * w, t * h
    if not linear:
        return pad[int(math.floor(v)) + p, int(math.floor(u)) + p]
    i0, j0 = math.floor(u - 0.5), math.floor(v - 0.5)
    a, b = (u - 0.5) - i0, (v - 0.5) - j0
    tau = lambda i, j: pad[j + p, i + p]  # noqa: E731
    return ((1 - a) * (1 - b) * tau(i0, j0) + a * (1 - b) * tau(i0 + 1, j0)
            + (1 - a) * b * tau(i0, j0 + 1) + a * b * tau(i0 + 1, j0 + 1))


@settings(max_examples=60)
@given(st.sampled_from(list(_PAD)), st.floats(-1.5, 2.5), st.floats(-1.5, 2.5),
       st.integers(0, 2**31 - 1))
def test_nearest_and_bilinear_match_the_gl_formula(mode, s, t, seed):
    rng = np.random.default_rng(seed)
    tex = rng.random((5, 7))
    border = 0.25
    got_n = float(T.sample_nearest(tex, s, t, mode, border))
    got_l = float(T.sample_bilinear(tex, s, t, mode, border))
    assert got_n == _gl_reference(tex, s, t, mode, border, linear=False)
    assert got_l == pytest.approx(_gl_reference(tex, s, t, mode, border, linear=True), abs=1e-12)


@given(st.floats(-3, 3), st.floats(-3, 3), st.floats(-3, 3),
       st.floats(0, 1), st.floats(0, 1))
def test_bilinear_of_a_linear_function_is_exact(a, b, c, fs, ft):
    w, h = 8, 6
    tex = linear_texture(w, h, a, b, c)
    # inside the texel-center hull, bilinear interpolation reproduces f(u, v) exactly
    s = (0.5 + fs * (w - 1)) / w
    t = (0.5 + ft * (h - 1)) / h
    want = a + b * s * w + c * t * h
    assert float(T.sample_bilinear(tex, s, t)) == pytest.approx(want, abs=1e-12)
    rgb = np.stack([tex, 2 * tex, -tex], axis=-1)
    np.testing.assert_allclose(T.sample_bilinear(rgb, s, t), [want, 2 * want, -want], atol=1e-11)


def test_bilinear_is_the_seeds_three_lerps():
    # u00 = 1 (bottom-left), u10 = 2, u01 = 3 (top-left), u11 = 5; at alpha = 1/4, beta = 1/2:
    # u0 = lerp(1/4, 1, 2) = 1.25, u1 = lerp(1/4, 3, 5) = 3.5, f = lerp(1/2, u0, u1) = 2.375
    tex = np.array([[3.0, 5.0], [1.0, 2.0]])
    s = (0.5 + 0.25) / 2
    assert float(T.sample_bilinear(tex, s, 0.5)) == 2.375
    assert float(T.lerp(0.25, 1, 2)) == 1.25


def test_vectorized_shapes_and_channels():
    rgb = np.random.default_rng(0).random((4, 4, 3))
    s = np.linspace(0, 1, 6).reshape(2, 3)
    for f in (T.sample_nearest, T.sample_bilinear, T.sample_bicubic):
        assert f(rgb, s, 0.5).shape == (2, 3, 3)
        assert f(rgb[..., 0], s, 0.5).shape == (2, 3)
    assert T.sample_bilinear(rgb, 0.5, 0.5, "clamp_to_border", [1, 2, 3]).shape == (3,)


# -------------------------------------------------------------------------- bicubic


def test_bicubic_weights_are_catmull_rom():
    # VK_EXT_filter_cubic's Catmull-Rom weights: 1/2 [1 a a^2 a^3] M
    m = 0.5 * np.array([[0, 2, 0, 0], [-1, 0, 1, 0], [2, -5, 4, -1], [-1, 3, -3, 1]])
    for a in np.linspace(0, 1, 11):
        want = np.array([1, a, a * a, a**3]) @ m
        got = T.cubic_kernel([1 + a, a, 1 - a, 2 - a])
        np.testing.assert_allclose(got, want, atol=1e-15)


def test_bicubic_interpolates_and_reproduces_quadratics():
    rng = np.random.default_rng(4)
    w, h = 9, 8
    tex = rng.random((h, w))
    i, j = 3, 5
    assert float(T.sample_bicubic(tex, (i + 0.5) / w, (j + 0.5) / h)) == pytest.approx(
        tex[h - 1 - j, i], abs=1e-14
    )
    c = rng.normal(size=6)
    f = lambda u, v: c[0] + c[1] * u + c[2] * u * u + c[3] * v + c[4] * v * v + c[5] * u * v  # noqa: E731
    uu = np.arange(w) + 0.5
    vv = (h - 1 - np.arange(h)) + 0.5
    qt = f(uu[None, :], vv[:, None])
    s = rng.uniform(2.0, w - 2.0, 50) / w
    t = rng.uniform(2.0, h - 2.0, 50) / h
    np.testing.assert_allclose(T.sample_bicubic(qt, s, t), f(s * w, t * h), atol=1e-10)


# ---------------------------------------------------------------------- mip pyramid


def test_mip_level_sizes_gl():
    assert T.mip_level_sizes(640, 480) == [
        (640, 480), (320, 240), (160, 120), (80, 60), (40, 30), (20, 15), (10, 7), (5, 3),
        (2, 1), (1, 1),
    ]
    assert T.mip_level_sizes(1, 1) == [(1, 1)]
    sizes = T.mip_level_sizes(1024, 1)
    assert len(sizes) == 11 and sizes[-1] == (1, 1) and all(h == 1 for _, h in sizes)


def test_storage_overhead_is_four_thirds():
    for k in range(0, 12):
        n = 2**k
        want = Fraction(4 ** (k + 1) - 1, 3 * 4**k)  # sum_{i<=k} 4^-i
        assert T.mip_storage_overhead(n, n) == pytest.approx(float(want), rel=1e-15)
        assert T.mip_storage_overhead(n, n) < 4 / 3
    assert T.mip_storage_overhead(4096, 4096) == pytest.approx(4 / 3, abs=1e-7)


def test_pyramid_box_filter_even_and_odd():
    img = np.arange(16.0).reshape(4, 4)
    pyr = T.mip_pyramid(img)
    assert [p.shape for p in pyr] == [(4, 4), (2, 2), (1, 1)]
    want = [[np.mean(img[:2, :2]), np.mean(img[:2, 2:])], [np.mean(img[2:, :2]), np.mean(img[2:, 2:])]]
    np.testing.assert_allclose(pyr[1], want, rtol=1e-15)
    assert pyr[2][0, 0] == pytest.approx(img.mean())
    # odd width 5 -> 2: each child covers 2.5 parent texels: weights 2/5 2/5 1/5
    a, b, c, d, e = 1.0, 2.0, 4.0, 8.0, 16.0
    lvl = T.downsample(np.array([[a, b, c, d, e]]))
    np.testing.assert_allclose(lvl, [[0.4 * a + 0.4 * b + 0.2 * c, 0.2 * c + 0.4 * d + 0.4 * e]])
    three = np.arange(9.0).reshape(3, 3)
    assert T.mip_pyramid(three)[1][0, 0] == pytest.approx(4.0)


def test_halving_an_axis_equals_the_literal_box():
    # the 2-tap box of an even axis (_halve_axis) and the 3-tap area-weighted form agree bit
    # for bit, on values whose sums round, underflow to -0, cancel, or sit near overflow
    rng = np.random.default_rng(3)
    vals = np.array([0.0, -0.0, 5e-324, -5e-324, 1e-310, -1e-310, 1.0, -1.0, 0.1, 1e308, -1e308, 3.0])
    for shape in ((8, 6, 3), (2, 4, 1), (16, 2, 2), (4, 4, 3)):
        img = np.where(rng.random(shape) < 0.6, rng.choice(vals, shape),
                       rng.normal(size=shape) * 10.0 ** rng.integers(-300, 300, shape))
        for axis in (0, 1):
            n = img.shape[axis]
            got = T._downsample_axis(img, axis, n // 2)
            want = T._downsample_axis_literal(img, axis, n // 2)
            assert got.flags.c_contiguous and got.tobytes() == want.tobytes()
    img = rng.random((64, 32, 3))
    literal = [img]
    for lw, lh in T.mip_level_sizes(32, 64)[1:]:
        literal.append(T._downsample_axis_literal(T._downsample_axis_literal(literal[-1], 1, lw), 0, lh))
    assert all(a.tobytes() == b.tobytes() for a, b in zip(T.mip_pyramid(img), literal, strict=True))


@settings(max_examples=40)
@given(st.integers(1, 23), st.integers(1, 23), st.integers(0, 2**31 - 1))
def test_every_pyramid_level_keeps_the_mean(w, h, seed):
    img = np.random.default_rng(seed).random((h, w, 2))
    pyr = T.mip_pyramid(img)
    assert [p.shape[:2][::-1] for p in pyr] == T.mip_level_sizes(w, h)
    for lv in pyr:
        np.testing.assert_allclose(lv.mean(axis=(0, 1)), img.mean(axis=(0, 1)), rtol=1e-12)
    np.testing.assert_allclose(pyr[-1][0, 0], img.mean(axis=(0, 1)), rtol=1e-12)


def test_pyramid_of_a_linear_function_is_linear_at_every_level():
    # a 2x2 box of a linear function sampled at texel centers is its value at the child center
    w = h = 32
    pyr = T.mip_pyramid(linear_texture(w, h, 0.3, 0.7, -0.2))
    for k, lv in enumerate(pyr):
        # in level-0 texel units the child centers are at (i + 1/2) 2^k
        lw, lh = lv.shape[1], lv.shape[0]
        want = linear_texture(lw, lh, 0.3, 0.7 * 2**k, -0.2 * 2**k)
        np.testing.assert_allclose(lv, want, atol=1e-12)


# ------------------------------------------------------------------ level of detail

# (the naive GL formula squares its inputs: keep them where squares neither under- nor
# overflow; the oracle's own range is tested in test_mip_level_seed_example_and_extremes)
deriv = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False).filter(
    lambda x: x == 0 or abs(x) > 1e-100
)


def _gl_lambda(dudx, dvdx, dudy, dvdy):
    """GL 4.6 8.14.1 written with PyGLM: log2(max(|d/dx|, |d/dy|))."""
    rho = max(glm.length(glm.dvec2(dudx, dvdx)), glm.length(glm.dvec2(dudy, dvdy)))
    return -math.inf if rho == 0 else math.log2(rho)


@given(deriv, deriv, deriv, deriv)
def test_mip_level_matches_the_gl_formula(a, b, c, d):
    got = float(T.mip_level(a, b, c, d))
    want = _gl_lambda(a, b, c, d)
    assert got == want or got == pytest.approx(want, abs=1e-12)


@given(deriv, deriv, deriv, deriv, st.floats(0, 2 * math.pi))
def test_mip_level_invariances(a, b, c, d, theta):
    lam = float(T.mip_level(a, b, c, d))
    assert float(T.mip_level(c, d, a, b)) == lam  # swapping x and y
    co, si = math.cos(theta), math.sin(theta)
    rot = float(T.mip_level(co * a - si * b, si * a + co * b, co * c - si * d, si * c + co * d))
    assert rot == lam or rot == pytest.approx(lam, abs=1e-9)  # rotating in texture space
    if lam != -math.inf:
        # scaling the footprint by 2 adds 1 (exact up to one rounding of the sum)
        assert float(T.mip_level(2 * a, 2 * b, 2 * c, 2 * d)) == pytest.approx(lam + 1, abs=4e-15 * (1 + abs(lam)))


@given(st.integers(-60, 60))
def test_mip_level_of_powers_of_two_is_exact(k):
    assert float(T.mip_level(2.0**k, 0.0, 0.0, 0.0)) == k
    assert float(T.mip_level(0.0, 2.0**k, -(2.0 ** (k - 1)), 0.0)) == k
    assert float(T.mip_level(2.0 ** (k + 1), 0.0, 0.0, 0.0)) == k + 1


def test_mip_level_seed_example_and_extremes():
    # seed: L = max(|(du/dx, dv/dx)|, |(du/dy, dv/dy)|), D = log2 L; here L = 4, D = 2
    assert float(T.mip_level(4.0, 0.0, 0.0, 3.0)) == 2.0
    assert float(T.mip_level(3.0, 4.0, 0.0, 1.0)) == math.log2(5.0)
    # hard case 12: zero derivatives are a magnified point, -inf, not NaN
    z = T.mip_level(0.0, 0.0, 0.0, 0.0)
    assert z == -math.inf and not np.isnan(z)
    assert float(T.mip_level(0.0, 0.0, 0.0, 0.0, bias=2.0, lod_min=-1000)) == -1000
    assert float(T.mip_level(1e300, 1e300, 0, 0)) == pytest.approx(math.log2(1e300) + 0.5)
    # no underflow either: sqrt(x^2) with x = 1e-200 is not 0
    assert float(T.mip_level(0, 1e-200, 0, 0)) == pytest.approx(math.log2(1e-200))
    assert float(T.mip_level(np.inf, 0, 0, 0)) == math.inf
    assert float(T.mip_level(np.inf, 0, 0, 0, lod_max=10)) == 10
    assert float(T.mip_level(2, 0, 0, 2, bias=0.5)) == 1.5
    assert float(T.mip_level(64, 0, 0, 64, lod_min=0, lod_max=3)) == 3
    assert float(T.mip_level(0.25, 0, 0, 0, lod_min=0, lod_max=3)) == 0


@given(deriv, deriv, deriv, deriv)
def test_lod_bounds_contain_the_exact_lambda(a, b, c, d):
    lam = float(T.mip_level(a, b, c, d))
    for spec in ("gl", "vulkan"):
        lo, hi = (float(x) for x in T.lod_bounds(a, b, c, d, spec=spec))
        if lam == -math.inf:
            assert lo == hi == -math.inf
        else:
            assert lo - 1e-12 <= lam <= hi + 1e-12


def test_lod_bounds_hand_values():
    # GL: max(m_u, m_v) <= rho <= m_u + m_v; Vulkan: per axis max <= f <= sqrt(2) sum
    assert [float(x) for x in T.lod_bounds(3, 4, 0, 0)] == [2.0, math.log2(7)]
    lo, hi = T.lod_bounds(3, 4, 0, 0, spec="vulkan")
    assert float(lo) == 2.0 and float(hi) == pytest.approx(math.log2(7 * math.sqrt(2)))
    lo, hi = T.lod_bounds(1, 0, 0, 1, spec="gl", bias=1, lod_max=1.5)
    assert (float(lo), float(hi)) == (1.0, 1.5)


def test_nearest_mipmap_level_formula():
    # GL 4.6 8.14.3: d = 0 for lambda <= 1/2, ceil(lambda + 1/2) - 1, clamped to q
    lam = [-np.inf, -1, 0.0, 0.5, 0.5000001, 1.0, 1.49, 1.5, 1.51, 2.2, 3.5, 3.6, 40, np.inf]
    assert T.select_level_nearest(lam, 3).tolist() == [0, 0, 0, 0, 1, 1, 1, 1, 2, 2, 3, 3, 3, 3]
    d1, d2, f = T.select_levels_linear([0.0, 0.75, 2.5, 3.0, 7.0, np.inf], 3)
    assert d1.tolist() == [0, 0, 2, 3, 3, 3] and d2.tolist() == [1, 1, 3, 3, 3, 3]
    assert f.tolist() == [0.0, 0.75, 0.5, 0.0, 0.0, 0.0]


# ---------------------------------------------------------------- mipmap sampling


@pytest.fixture(scope="module")
def pyr64():
    return T.mip_pyramid(np.random.default_rng(7).random((64, 64, 3)))


@settings(max_examples=40)
@given(st.integers(0, 6), st.floats(-0.5, 1.5), st.floats(-0.5, 1.5))
def test_trilinear_at_integer_lambda_is_that_level(k, s, t):
    pyr = T.mip_pyramid(np.random.default_rng(k).random((64, 64)))
    got = T.sample_trilinear(pyr, s, t, float(k))
    assert float(got) == float(T.sample_bilinear(pyr[k], s, t))


def test_trilinear_blend_magnification_and_minification(pyr64):
    rng = np.random.default_rng(8)
    s, t = rng.random(20), rng.random(20)
    f = 0.3
    want = (1 - f) * T.sample_bilinear(pyr64[2], s, t) + f * T.sample_bilinear(pyr64[3], s, t)
    np.testing.assert_allclose(T.sample_trilinear(pyr64, s, t, 2.3), want, atol=1e-15)
    for lam in (-np.inf, -3.0, 0.0):  # magnification: bilinear on level 0
        np.testing.assert_array_equal(T.sample_trilinear(pyr64, s, t, lam),
                                      T.sample_bilinear(pyr64[0], s, t))
    # hard case 12: huge lambda clamps to the last level, which is the texture's mean
    mean = pyr64[0].mean(axis=(0, 1))
    for lam in (6.0, 50.0, np.inf):
        np.testing.assert_allclose(T.sample_trilinear(pyr64, s, t, lam), np.broadcast_to(mean, (20, 3)),
                                   rtol=1e-12)
    # lambda from derivatives: a footprint of 16 texels selects level 4
    lam = T.mip_level(16.0, 0.0, 0.0, 16.0)
    np.testing.assert_allclose(T.sample_trilinear(pyr64, s, t, lam), T.sample_bilinear(pyr64[4], s, t))


def test_nearest_mipmap_selects_the_rounded_level(pyr64):
    s, t = np.array([0.3, 0.71]), np.array([0.2, 0.9])
    for lam, d in ((0.6, 1), (1.4, 1), (1.5, 1), (1.6, 2), (9.0, 6)):
        np.testing.assert_array_equal(T.sample_nearest_mipmap(pyr64, s, t, lam),
                                      T.sample_bilinear(pyr64[d], s, t))
        np.testing.assert_array_equal(T.sample_nearest_mipmap(pyr64, s, t, lam, filter="nearest"),
                                      T.sample_nearest(pyr64[d], s, t))
    # GL 4.6 8.14: with mag LINEAR and min NEAREST_MIPMAP_*, magnification holds up to c = 1/2
    got = T.sample_mipmap(pyr64, s, t, 0.4, min_filter="nearest", mip_filter="nearest")
    np.testing.assert_array_equal(got, T.sample_bilinear(pyr64[0], s, t))
    got = T.sample_mipmap(pyr64, s, t, 0.6, min_filter="nearest", mip_filter="nearest")
    np.testing.assert_array_equal(got, T.sample_nearest(pyr64[1], s, t))


def test_truncated_pyramid_and_image_input(pyr64):
    s, t = np.array([0.3]), np.array([0.6])
    np.testing.assert_array_equal(T.sample_trilinear(pyr64[:3], s, t, 5.0),
                                  T.sample_bilinear(pyr64[2], s, t))
    np.testing.assert_array_equal(T.sample_trilinear(pyr64[0], s, t, 2.0),
                                  T.sample_bilinear(pyr64[2], s, t))


# ----------------------------------------------------------------------- anisotropy


def test_anisotropy_ext_and_vulkan_rules():
    a = T.anisotropy(8.0, 0.0, 0.0, 2.0)  # P_x = 8, P_y = 2
    assert (int(a.n), float(a.lod), bool(a.major_x)) == (4, 1.0, True)
    a = T.anisotropy(0.0, 2.0, 7.0, 0.0)  # P_y = 7 > P_x = 2: ratio 3.5
    assert int(a.n) == 4 and not a.major_x and float(a.lod) == pytest.approx(math.log2(7 / 4))
    v = T.anisotropy(0.0, 2.0, 7.0, 0.0, spec="vulkan")
    assert int(v.n) == 4 and float(v.lod) == pytest.approx(math.log2(7 / 3.5))
    a = T.anisotropy(64.0, 0.0, 0.0, 1.0, max_anisotropy=4)
    assert int(a.n) == 4 and float(a.lod) == 4.0
    # Vulkan: rho_min = 0 < rho_max is a line: eta = maxAniso
    a = T.anisotropy(8.0, 0.0, 0.0, 0.0)
    assert int(a.n) == 16 and float(a.lod) == -1.0
    # rho_max = rho_min = 0 is a point: eta = 1, lambda = -inf (magnification)
    a = T.anisotropy(0.0, 0.0, 0.0, 0.0)
    assert int(a.n) == 1 and float(a.lod) == -math.inf
    # ties: P_y >= P_x probes along y
    assert not bool(T.anisotropy(1.0, 0.0, 0.0, 1.0).major_x)


@pytest.mark.parametrize("spec", ["ext", "vulkan"])
def test_anisotropy_never_nan(spec):
    vals = [0.0, -0.0, 1e-300, 1e-3, 1.0, 3.0, 1e300, np.inf, -np.inf]
    grid = np.array(np.meshgrid(vals, vals, vals, vals)).reshape(4, -1)
    a = T.anisotropy(*grid, spec=spec)
    assert not np.any(np.isnan(a.lod)) and not np.any(np.isnan(a.ratio))
    assert np.all((a.n >= 1) & (a.n <= 16))


def test_isotropic_footprint_equals_trilinear(pyr64):
    rng = np.random.default_rng(9)
    s, t = rng.random(30), rng.random(30)
    d = rng.uniform(0.2, 40, 30)
    theta = rng.uniform(0, 2 * np.pi, 30)
    dudx, dvdx = d * np.cos(theta), d * np.sin(theta)
    dudy, dvdy = -d * np.sin(theta), d * np.cos(theta)  # perpendicular, equal length
    got = T.sample_anisotropic(pyr64, s, t, dudx, dvdx, dudy, dvdy)
    want = T.sample_trilinear(pyr64, s, t, T.mip_level(dudx, dvdx, dudy, dvdy))
    np.testing.assert_allclose(got, want, atol=1e-14)


def test_anisotropic_probes_follow_the_ext_formula(pyr64):
    # EXT_texture_filter_anisotropic: N probes at x - 1/2 + i/(N+1), i = 1..N, at
    # lambda' = log2(P_max / N), along the major axis (here x, in texture direction (1, 1)).
    s, t = 0.4, 0.55
    dudx, dvdx, dudy, dvdy = 12.0, 12.0, -1.5, 1.5
    px, py = math.hypot(dudx, dvdx), math.hypot(dudy, dvdy)
    n = min(math.ceil(px / py), 16)
    lam = math.log2(px / n)
    w = h = 64
    want = np.mean([
        T.sample_trilinear(pyr64, s + (-0.5 + i / (n + 1)) * dudx / w,
                           t + (-0.5 + i / (n + 1)) * dvdx / h, lam)
        for i in range(1, n + 1)
    ], axis=0)
    got = T.sample_anisotropic(pyr64, s, t, dudx, dvdx, dudy, dvdy)
    np.testing.assert_allclose(got, want, atol=1e-14)


def test_anisotropy_keeps_detail_across_the_footprint():
    # Columns alternate 0 / 1. A footprint 1 texel wide in u and 16 long in v: isotropic
    # trilinear picks lambda = 4 and greys the stripes out; 16 probes at lambda' = 0 along
    # v keep the column's value, since the texture does not change along v.
    tex = np.tile(np.array([0.0, 1.0]), (64, 32))
    pyr = T.mip_pyramid(tex)
    s, t = (5 + 0.5) / 64, 0.5  # the center of column 5, value 1
    assert float(T.sample_trilinear(pyr, s, t, T.mip_level(1, 0, 0, 16))) == pytest.approx(0.5)
    assert float(T.sample_anisotropic(pyr, s, t, 1.0, 0.0, 0.0, 16.0)) == pytest.approx(1.0)


def test_degenerate_anisotropic_footprints(pyr64):
    s, t = np.array([0.1, 0.5, 0.9]), np.array([0.3, 0.5, 0.8])
    # a point: one probe, magnified: bilinear on level 0
    np.testing.assert_array_equal(T.sample_anisotropic(pyr64, s, t, 0, 0, 0, 0),
                                  T.sample_bilinear(pyr64[0], s, t))
    # a line (rho_min = 0): maxAniso probes, finite, a convex combination of texels
    out = T.sample_anisotropic(pyr64, s, t, 40.0, 0.0, 0.0, 0.0)
    assert np.all(np.isfinite(out)) and np.all((out >= 0) & (out <= 1))
    # huge and infinite footprints: the last level (the mean)
    mean = np.broadcast_to(pyr64[0].mean(axis=(0, 1)), (3, 3))
    for d in (1e300, np.inf):
        np.testing.assert_allclose(T.sample_anisotropic(pyr64, s, t, d, 0, 0, d), mean, rtol=1e-12)
        np.testing.assert_allclose(T.sample_anisotropic(pyr64, s, t, d, 0, 0, 1.0), mean, rtol=1e-12)


def _hard_anisotropic_queries(n: int, seed: int) -> tuple[np.ndarray, ...]:
    """s, t and derivatives (texels of level 0) that reach every branch: grazing footprints
    (P_max / P_min up to 1e6, clamped at maxAniso), isotropic ones, points, lines, huge and
    infinite ones, +-0, lambda below 0 and past the last level, coordinates far outside [0, 1]."""
    rng = np.random.default_rng(seed)
    s, t = rng.uniform(-3.0, 4.0, n), rng.uniform(-3.0, 4.0, n)
    s[:4], t[:4] = [0.0, 1.0, -0.0, 1e12], [1.0, 0.0, 0.5, -1e12]
    theta = rng.uniform(0.0, 2.0 * np.pi, n)
    major = rng.choice([0.0, 1e-3, 0.3, 1.0, 4.0, 40.0, 300.0, 1e300, np.inf], n)
    ratio = rng.choice([1.0, 1.0001, 2.5, 5.0, 9.5, 12.0, 15.9, 16.0, 17.0, 1e3, 1e6, np.inf], n)
    with np.errstate(invalid="ignore"):
        minor = np.where(np.isinf(ratio), 0.0, major / ratio)
        minor = np.where(np.isnan(minor), 0.0, minor)  # inf / inf
        dudx, dvdx = major * np.cos(theta), major * np.sin(theta)
        dudy, dvdy = -minor * np.sin(theta), minor * np.cos(theta)
    d = [np.where(np.isnan(x), 0.0, x) for x in (dudx, dvdx, dudy, dvdy)]
    swap = rng.random(n) < 0.5  # the major axis along y half the time
    d = [np.where(swap, d[2], d[0]), np.where(swap, d[3], d[1]), np.where(swap, d[0], d[2]),
         np.where(swap, d[1], d[3])]
    return (s, t, *d)


@pytest.mark.parametrize("wrap", [*T.WRAP_MODES, ("repeat", "clamp_to_border"),
                                  ("mirror_clamp_to_edge", "mirrored_repeat")])
def test_anisotropic_fast_equals_literal(pyr64, wrap):
    # sample_anisotropic (probes of all levels in one pass, in chunks) and its literal form
    # (every slot, level by level) agree bit for bit, on inputs that reach every branch
    s, t, *d = _hard_anisotropic_queries(600, 21)
    cases = [dict(), dict(mip_filter="nearest"), dict(spec="vulkan", max_anisotropy=5.5),
             dict(bias=1.25, lod_min=0.5, lod_max=3.0), dict(bias=-2.0, max_anisotropy=1.0),
             dict(lod_min=7.0), dict(border=[0.25, -0.5, 2.0])]
    for kw in cases:
        got = T.sample_anisotropic(pyr64, s, t, *d, wrap=wrap, **kw)
        want = T.sample_anisotropic_literal(pyr64, s, t, *d, wrap=wrap, **kw)
        assert got.shape == want.shape and got.tobytes() == want.tobytes(), kw


def test_anisotropic_fast_equals_literal_on_odd_textures_and_large_batches():
    # non-power-of-two levels (the mod path of the wrap), 1 and 2 channels (numpy sums 1
    # channel pairwise), batches of several chunks, one query past a chunk alone (a line
    # footprint with maxAniso 20000), and an empty batch
    rng = np.random.default_rng(5)
    cases = [(T.mip_pyramid(rng.normal(size=(37, 90, 3))), 3000, 16.0, "mirrored_repeat"),
             (T.mip_pyramid(rng.random((48, 20))), 2500, 16.0, "repeat"),
             (T.mip_pyramid(rng.random((16, 16, 2))), 200, 300.0, "clamp_to_edge")]
    for pyr, n, ma, wrap in cases:
        s, t, *d = _hard_anisotropic_queries(n, n)
        by_n = np.argsort(T.anisotropy(*d, max_anisotropy=ma).n, kind="stable")  # chunks of smaller N first
        args = [x[by_n].reshape(-1, 1) for x in (s, t, *d)]  # (n, 1) queries
        got = T.sample_anisotropic(pyr, *args, max_anisotropy=ma, wrap=wrap)
        want = T.sample_anisotropic_literal(pyr, *args, max_anisotropy=ma, wrap=wrap)
        assert got.shape == want.shape and got.tobytes() == want.tobytes()
    # 1000 queries of 12 probes (more than a chunk), then one of 16: the first chunk's
    # largest N is 12, the batch's 16
    pyr = T.mip_pyramid(rng.random((32, 32)))
    s, t = rng.random(1001), rng.random(1001)
    dudx = np.r_[np.full(1000, 12.0), 16.0] * rng.uniform(1.0, 3.0, 1001)
    dvdy = dudx / np.r_[np.full(1000, 11.5), 16.0]
    assert T.anisotropy(dudx, 0.0, 0.0, dvdy).n.tolist() == [12] * 1000 + [16]
    got = T.sample_anisotropic(pyr, s, t, dudx, 0.0, 0.0, dvdy)
    assert got.tobytes() == T.sample_anisotropic_literal(pyr, s, t, dudx, 0.0, 0.0, dvdy).tobytes()
    pyr = T.mip_pyramid(rng.random((8, 8, 3)))
    assert T.sample_anisotropic(pyr, [], [], [], [], [], []).shape == (0, 3)
    line = ([0.3, 0.7, 0.1], [0.6, 0.2, 0.9], [40.0, 3.0, 0.0], 0.0, [0.0, 0.0, 1.0], [0.0, 0.5, 0.0])
    assert int(T.anisotropy(*line[2:], max_anisotropy=20000.0).n[0]) == 20000  # a line: 20000 probes
    for kw in (dict(), dict(max_anisotropy=20000.0)):
        got, want = T.sample_anisotropic(pyr, *line, **kw), T.sample_anisotropic_literal(pyr, *line, **kw)
        assert got.tobytes() == want.tobytes()


# -------------------------------------------------------------------------- ripmaps


def test_ripmap_levels():
    img = np.random.default_rng(10).random((16, 32))
    rip = T.ripmap(img)
    assert len(rip) == 5 and len(rip[0]) == 6
    assert rip[2][3].shape == (4, 4) and rip[4][0].shape == (1, 32) and rip[0][5].shape == (16, 1)
    np.testing.assert_allclose(rip[0][1], (img[:, 0::2] + img[:, 1::2]) / 2, rtol=1e-15)
    np.testing.assert_allclose(rip[1][0], (img[0::2] + img[1::2]) / 2, rtol=1e-15)
    sq = T.ripmap(img[:, :16])
    for k, lv in enumerate(T.mip_pyramid(img[:, :16])):
        np.testing.assert_allclose(sq[k][k], lv, rtol=1e-13)
    texels = sum(lv.size for row in T.ripmap(np.zeros((256, 256))) for lv in row)
    assert texels / 256**2 == pytest.approx(4.0, rel=0.01)


def test_ripmap_filters_each_axis_separately():
    # f = (column parity) + g(row): a footprint 8 texels wide in u and 1 in v averages the
    # parity to 1/2 and keeps the row detail, which an isotropic mip at lambda = 3 blurs.
    w = h = 32
    g = np.sin(np.arange(h) * 1.3)
    tex = (np.arange(w) % 2)[None, :] + g[:, None]
    rip = T.ripmap(tex)
    j = 11  # a texel row (from the bottom)
    s, t = 0.37, (j + 0.5) / h
    want = 0.5 + g[h - 1 - j]
    assert float(T.sample_ripmap(rip, s, t, 8.0, 0.0, 0.0, 1.0)) == pytest.approx(want, abs=1e-12)
    iso = float(T.sample_trilinear(T.mip_pyramid(tex), s, t, 3.0))
    assert abs(iso - want) > 0.1
    # at equal integer per-axis levels the ripmap lookup is the mip level's bilinear
    assert float(T.sample_ripmap(rip, s, t, 4.0, 0.0, 0.0, 4.0)) == pytest.approx(
        float(T.sample_bilinear(rip[2][2], s, t)), abs=1e-15
    )


# --------------------------------------------------------------- summed-area tables


def test_summed_area_table_layout():
    img = np.arange(12.0).reshape(3, 4)
    sat = T.summed_area_table(img)
    assert sat.shape == (4, 5) and sat.dtype == np.float64
    assert np.all(sat[0] == 0) and np.all(sat[:, 0] == 0)
    assert sat[2, 3] == img[:2, :3].sum() and sat[-1, -1] == img.sum()
    assert T.summed_area_table(img.astype(np.float32)).dtype == np.float64


@settings(max_examples=60)
@given(st.integers(1, 12), st.integers(1, 12), st.data())
def test_sat_box_average_equals_the_direct_mean(w, h, data):
    img = np.random.default_rng(w * 13 + h).random((h, w, 2))
    sat = T.summed_area_table(img)
    x0 = data.draw(st.integers(0, w - 1))
    x1 = data.draw(st.integers(x0 + 1, w))
    y0 = data.draw(st.integers(0, h - 1))
    y1 = data.draw(st.integers(y0 + 1, h))
    got = T.sat_box_average(sat, x0, y0, x1, y1)
    want = img[y0:y1, x0:x1].mean(axis=(0, 1))
    # the box sum adds four table entries, each a running sum of at most w h values in
    # [0, 1): its rounding is at most w h eps of their sizes (hard case 18), an absolute
    # bound, so a small mean next to large sums is within it, not within a relative 1e-12
    corners = np.abs(sat[[y0, y0, y1, y1], [x0, x1, x0, x1]]).sum(axis=0)
    tol = w * h * np.finfo(np.float64).eps * corners / ((x1 - x0) * (y1 - y0))
    assert np.all(np.abs(got - want) <= tol + 4 * np.finfo(np.float64).eps * np.abs(want)), (got, want, tol)


def test_sat_fractional_box_is_the_exact_integral():
    rng = np.random.default_rng(11)
    img = rng.random((6, 7))
    sat = T.summed_area_table(img)
    for _ in range(20):
        x0, x1 = np.sort(rng.uniform(0, 7, 2))
        y0, y1 = np.sort(rng.uniform(0, 6, 2))
        # overlap of [x0, x1) with each texel column, [y0, y1) with each row
        ox = np.clip(np.minimum(x1, np.arange(1, 8)) - np.maximum(x0, np.arange(7)), 0, None)
        oy = np.clip(np.minimum(y1, np.arange(1, 7)) - np.maximum(y0, np.arange(6)), 0, None)
        want = (oy[:, None] * ox[None, :] * img).sum()
        assert float(T.sat_box_sum(sat, x0, y0, x1, y1)) == pytest.approx(want, abs=1e-12)


def test_sat_float64_survives_a_large_table():
    # Hard case 18: single-texel boxes of a 2048^2 table. In float32 the corner sums
    # (~1e6) have a spacing of ~0.1, so the four-term difference loses the texel.
    rng = np.random.default_rng(12)
    n = 2048
    img = rng.random((n, n)).astype(np.float32)
    sat = T.summed_area_table(img)
    ys, xs = rng.integers(n // 2, n, 200), rng.integers(n // 2, n, 200)
    got = T.sat_box_sum(sat, xs, ys, xs + 1, ys + 1)
    np.testing.assert_allclose(got, img[ys, xs], atol=1e-9)
    s32 = np.zeros((n + 1, n + 1), np.float32)
    s32[1:, 1:] = np.cumsum(np.cumsum(img, axis=0, dtype=np.float32), axis=1, dtype=np.float32)
    bad = s32[ys + 1, xs + 1] - s32[ys, xs + 1] - s32[ys + 1, xs] + s32[ys, xs]
    assert np.max(np.abs(bad - img[ys, xs])) > 0.01


def test_sample_summed_area():
    rng = np.random.default_rng(13)
    img = rng.random((16, 16, 2))
    sat = T.summed_area_table(img)
    # the whole texture as the footprint: the mean
    np.testing.assert_allclose(T.sample_summed_area(sat, 0.5, 0.5, 16, 0, 0, 16),
                               img.mean(axis=(0, 1)), rtol=1e-12)
    # a 4 x 2 texel box at texel-aligned position: rows from the top for t up
    s, t = 8 / 16, 1 - 5 / 16  # center u = 8, array row y = 5
    np.testing.assert_allclose(T.sample_summed_area(sat, s, t, 4, 0, 0, 2),
                               img[4:6, 6:10].mean(axis=(0, 1)), rtol=1e-12)
    const = T.summed_area_table(np.full((8, 8), 0.25))
    assert float(T.sample_summed_area(const, 0.9, 0.1, 3, 1, -2, 5)) == pytest.approx(0.25)


# ----------------------------------------------------------------------------- EWA


def test_ewa_vectorized_equals_literal(pyr64):
    rng = np.random.default_rng(14)
    n = 40
    s, t = rng.uniform(-0.2, 1.2, n), rng.uniform(-0.2, 1.2, n)
    d = rng.normal(size=(4, n)) * rng.choice([0.0, 0.3, 2.0, 9.0, 70.0], size=(4, n))
    for wrap, lut in (("repeat", False), ("clamp_to_edge", True), ("mirrored_repeat", False)):
        np.testing.assert_allclose(T.sample_ewa(pyr64, s, t, *d, wrap=wrap, lut=lut),
                                   T.sample_ewa_literal(pyr64, s, t, *d, wrap=wrap, lut=lut),
                                   atol=1e-13)
    border = T.sample_ewa(pyr64[0][..., 0], s[:8], t[:8], *d[:, :8], wrap="clamp_to_border",
                          border=0.5)
    np.testing.assert_allclose(border, T.sample_ewa_literal(pyr64[0][..., 0], s[:8], t[:8],
                               *d[:, :8], wrap="clamp_to_border", border=0.5), atol=1e-13)


def test_ewa_lut_is_pbrts_table():
    # pbrt-v4 MIPMapFilterLUT: e^{-2 r^2} - e^{-2} at r^2 = i / 127, printed as float32
    assert T._EWA_LUT[0] == pytest.approx(0.864664733, rel=1e-7)
    assert T._EWA_LUT[1] == pytest.approx(0.849040031, rel=1e-7)
    assert T._EWA_LUT[126] == pytest.approx(0.0021481365, rel=1e-6)
    assert T._EWA_LUT[127] == pytest.approx(0.0, abs=1e-15)


def test_ewa_degenerate_footprints(pyr64):
    # Hard case 15. A zero minor axis (point or line) falls back to bilinear on level 0.
    s, t = np.array([0.2, 0.6]), np.array([0.7, 0.4])
    bil = T.sample_bilinear(pyr64[0], s, t)
    np.testing.assert_array_equal(T.sample_ewa(pyr64, s, t, 0, 0, 0, 0), bil)
    np.testing.assert_array_equal(T.sample_ewa(pyr64, s, t, 25.0, 3.0, 0, 0), bil)
    np.testing.assert_array_equal(T.sample_ewa(pyr64, s, t, 0, 0, 0.0, 7.0), bil)
    # parallel derivative vectors: the ellipse is a segment, F = 0 without the +1
    out = T.sample_ewa(pyr64, s, t, 6.0, 2.0, 3.0, 1.0)
    assert np.all(np.isfinite(out)) and np.all((out >= 0) & (out <= 1))
    # eccentricity clamp: a tiny minor axis acts as major / maxAniso
    tiny = T.sample_ewa(pyr64, s, t, 40.0, 0.0, 0.0, 1e-6, max_anisotropy=8)
    clamped = T.sample_ewa(pyr64, s, t, 40.0, 0.0, 0.0, 5.0, max_anisotropy=8)
    np.testing.assert_allclose(tiny, clamped, atol=1e-15)
    # huge footprints: the last level (the mean); nothing NaN anywhere
    mean = np.broadcast_to(pyr64[0].mean(axis=(0, 1)), (2, 3))
    np.testing.assert_allclose(T.sample_ewa(pyr64, s, t, 1e300, 0, 0, 1e300), mean, rtol=1e-12)
    np.testing.assert_allclose(T.sample_ewa(pyr64, s, t, np.inf, 0, 0, 1), mean, rtol=1e-12)
    vals = [0.0, 1e-300, 0.5, 3.0, 1e6]
    grid = np.array(np.meshgrid(vals, vals, vals, vals)).reshape(4, -1)
    assert np.all(np.isfinite(T.sample_ewa(pyr64, 0.5, 0.5, *grid)))


@settings(max_examples=30)
@given(st.floats(0, 1), st.floats(0, 1), st.floats(-30, 30), st.floats(-30, 30),
       st.floats(-30, 30), st.floats(-30, 30))
def test_ewa_of_a_constant_is_the_constant(s, t, a, b, c, d):
    pyr = T.mip_pyramid(np.full((16, 16), 0.375))
    assert float(T.sample_ewa(pyr, s, t, a, b, c, d)) == pytest.approx(0.375, rel=1e-12)


def test_ewa_of_a_linear_function_at_a_texel_center():
    # The ellipse and its lattice are point-symmetric about a texel center, so the
    # Gaussian-weighted mean of a linear function is its value there (lod = 0 exactly).
    w = h = 64
    pyr = T.mip_pyramid(linear_texture(w, h, 0.1, 0.02, -0.03))
    i, j = 30, 33
    s, t = (i + 0.5) / w, (j + 0.5) / h
    for dudx, dvdx, dudy, dvdy in ((3.0, 1.0, -0.6, 0.8), (1.0, 0.0, 0.0, 1.0), (4.0, 4.0, -0.5, 0.5)):
        got = float(T.sample_ewa(pyr, s, t, dudx, dvdx, dudy, dvdy))
        assert got == pytest.approx(0.1 + 0.02 * (i + 0.5) - 0.03 * (j + 0.5), abs=1e-12)


# ---------------------------------------------------------------- quad derivatives


def _uv_image(f, w, h):
    """uv image from window-space pixel centers (y up), stored row 0 = top."""
    x = np.arange(w) + 0.5
    y = np.arange(h)[::-1] + 0.5
    gx, gy = np.meshgrid(x, y)
    return np.stack(f(gx, gy), axis=-1)


@pytest.mark.parametrize("w, h", [(8, 6), (7, 5), (1, 3)])
@pytest.mark.parametrize("mode", ["fine", "coarse"])
def test_quad_derivatives_of_linear_uv_are_exact(w, h, mode):
    uv = _uv_image(lambda x, y: (0.25 * x + 0.5 * y, -0.125 * x + 2.0 * y), w, h)
    dudx, dvdx, dudy, dvdy = T.uv_derivatives_quad(uv, mode=mode)
    assert np.all(dudx == (0.25 if w > 1 else 0.0)) and np.all(dvdx == (-0.125 if w > 1 else 0.0))
    assert np.all(dudy == 0.5) and np.all(dvdy == 2.0)  # t grows upward: dv/dy > 0


def test_quad_derivatives_fine_vs_coarse():
    # u = x y at pixel centers. Fine ddx in row y is (y + 1/2); coarse uses the quad's
    # bottom row y0 = 2 floor(y / 2) for the whole quad.
    w, h = 4, 4
    uv = _uv_image(lambda x, y: (x * y, 0 * x), w, h)
    fine = T.uv_derivatives_quad(uv, mode="fine")[0]
    coarse = T.uv_derivatives_quad(uv, mode="coarse")[0]
    for y in range(h):
        row = h - 1 - y
        assert np.all(fine[row] == y + 0.5)
        assert np.all(coarse[row] == 2 * (y // 2) + 0.5)
    # a quad's pixels share one difference: u = x^2 gives (x0 + 3/2)^2 - (x0 + 1/2)^2
    uv = _uv_image(lambda x, y: (x * x, 0 * x), 4, 2)
    assert T.uv_derivatives_quad(uv)[0][0].tolist() == [2.0, 2.0, 6.0, 6.0]


def test_quad_derivatives_feed_mip_level():
    # a 32-texel texture over 8 pixels: 4 texels per pixel, lambda = 2
    uv = _uv_image(lambda x, y: (x / 8, y / 8), 8, 8)
    d = T.uv_derivatives_quad(uv, texture_size=(32, 32))
    np.testing.assert_array_equal(T.mip_level(*d), 2.0)


# ------------------------------------------------------------------------ bad input


def test_bad_input_raises_naming_the_argument():
    tex = np.zeros((4, 4))
    with pytest.raises(ValueError, match="wrap"):
        T.sample_bilinear(tex, 0.5, 0.5, wrap="clamp")
    with pytest.raises(ValueError, match="s: "):
        T.sample_nearest(tex, np.nan, 0.5)
    with pytest.raises(ValueError, match="texture"):
        T.sample_nearest(np.full((2, 2), np.inf), 0.5, 0.5)
    with pytest.raises(ValueError, match="texture"):
        T.sample_nearest(np.zeros(4), 0.5, 0.5)
    with pytest.raises(ValueError, match="border"):
        T.sample_nearest(np.zeros((2, 2, 3)), 0.5, 0.5, border=[1, 2])
    with pytest.raises(ValueError, match="dudx"):
        T.mip_level(np.nan, 0, 0, 0)
    with pytest.raises(ValueError, match="lod_min"):
        T.mip_level(1, 0, 0, 1, lod_min=3, lod_max=1)
    with pytest.raises(ValueError, match="lod"):
        T.sample_trilinear(T.mip_pyramid(tex), 0.5, 0.5, np.nan)
    with pytest.raises(ValueError, match=r"pyramid\[1\]"):
        T.sample_trilinear([tex, np.zeros((3, 3))], 0.5, 0.5, 1.0)
    with pytest.raises(ValueError, match="max_anisotropy"):
        T.anisotropy(1, 0, 0, 1, max_anisotropy=0.5)
    with pytest.raises(ValueError, match="spec"):
        T.lod_bounds(1, 0, 0, 1, spec="d3d")
    with pytest.raises(ValueError, match="x0"):
        T.sat_box_sum(T.summed_area_table(tex), -1, 0, 2, 2)
    with pytest.raises(ValueError, match="uv"):
        T.uv_derivatives_quad(np.zeros((4, 4)))
    with pytest.raises(ValueError, match="i: "):
        T.wrap_index([0.5], 4)


def test_ewa_result_of_a_query_does_not_depend_on_its_batch(pyr64):
    # each query sums its own box in visiting order, so batching (chunks of the texel
    # budget, neighbours with larger boxes) changes no bit
    rng = np.random.default_rng(21)
    n = 300
    s, t = rng.uniform(0, 1, n), rng.uniform(0, 1, n)
    d = rng.normal(size=(4, n)) * rng.choice([0.3, 2.0, 9.0, 40.0], size=(4, n))
    batch = T.sample_ewa(pyr64, s, t, *d)
    one = np.array([T.sample_ewa(pyr64, s[k], t[k], *d[:, k]) for k in range(n)])
    np.testing.assert_array_equal(batch, one)


@pytest.mark.parametrize("size", [1, 2, 3, 4, 5, 8, 16, 17])
def test_repeat_wraps_equal_the_gl_table_per_index(size):
    # power-of-two sizes take a bit mask, the others np.mod: both must be GL's table
    i = np.arange(-70, 70)
    mirror = lambda a: a if a >= 0 else -(1 + a)  # noqa: E731
    assert T.wrap_index(i, size, "repeat").tolist() == [k % size for k in i.tolist()]
    assert T.wrap_index(i, size, "mirrored_repeat").tolist() == [
        (size - 1) - mirror((k % (2 * size)) - size) for k in i.tolist()]


def test_fetch_inside_and_outside_the_texture():
    tex = np.arange(12.0).reshape(3, 4)
    assert T.fetch(tex, [0, 3, 1], [0, 2, 1]).tolist() == [8.0, 3.0, 5.0]  # all inside
    got = T.fetch(tex, [-1, 0, 4], [0, 0, 3], wrap="clamp_to_border", border=-1.0)
    assert got.tolist() == [-1.0, 8.0, -1.0]
