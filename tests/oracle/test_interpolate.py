"""oracle.interpolate: the seed's barycentric formulas and perspective-correct weights."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from oracle import interpolate as I

c = st.floats(-100, 100, allow_nan=False)
pt = st.tuples(c, c)


def _area(a, b, cc):
    return 0.5 * ((b[0] - a[0]) * (cc[1] - a[1]) - (b[1] - a[1]) * (cc[0] - a[0]))


def test_centroid_is_one_third_each():
    # seed: (alpha, beta, gamma) = (1/3, 1/3, 1/3) is the centroid
    a, b, cc = np.array([0.0, 0]), np.array([6.0, 0]), np.array([1.0, 9])
    got = I.barycentric((a + b + cc) / 3, a, b, cc)
    np.testing.assert_allclose(got, [1 / 3] * 3, atol=1e-15)


@settings(max_examples=200)
@given(pt, pt, pt, pt)
def test_barycentrics_sum_to_one_and_reproduce_the_point(a, b, cc, p):
    if abs(_area(a, b, cc)) < 1e-2:
        return
    al, be, ga = I.barycentric(p, a, b, cc)
    assert al + be + ga == pytest.approx(1.0)
    rebuilt = al * np.array(a) + be * np.array(b) + ga * np.array(cc)
    np.testing.assert_allclose(rebuilt, p, atol=1e-6 * (1 + np.abs(p).max()) * 1e3)
    # the seed's general formula equals proportional areas
    np.testing.assert_allclose(I.barycentric_areas(p, a, b, cc), (al, be, ga), rtol=1e-6, atol=1e-6)


def test_vertices_get_unit_weights_and_inside_test():
    a, b, cc = [0, 0], [4, 0], [0, 4]
    np.testing.assert_allclose(I.barycentric(b, a, b, cc), [0, 1, 0], atol=0)
    w = np.array(I.barycentric([3, 3], a, b, cc))
    assert w.min() < 0  # seed: inside iff all three are non-negative


def test_degenerate_triangle_raises_not_nan():
    with pytest.raises(ValueError, match="zero area"):
        I.barycentric([0.5, 0.5], [0, 0], [1, 1], [2, 2])


def test_interpolate_any_attribute():
    colors = np.array([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]])
    np.testing.assert_allclose(I.interpolate([0.2, 0.3, 0.5], colors), [0.2, 0.3, 0.5])
    depth = np.array([1.0, 2.0, 4.0])
    assert I.interpolate([0.5, 0.5, 0.0], depth) == pytest.approx(1.5)


def test_perspective_correct_hard_case_19():
    got = I.perspective_correct([1 / 3, 1 / 3, 1 / 3], [1.0, 1.0, 10.0])
    assert got[2] == pytest.approx((1 / 30) / (2 / 3 + 1 / 30))
    assert got[2] == pytest.approx(0.0476, abs=5e-5)


def test_perspective_correct_recovers_eye_space_interpolation():
    # An independent fact: a point on a 3-D segment, projected, has screen weight s but
    # eye-space weight t; interpolating with perspective_correct must give t.
    p0, p1 = np.array([0.0, 0.0, -1.0]), np.array([1.0, 0.0, -5.0])
    t = 0.5
    p = (1 - t) * p0 + t * p1
    proj = lambda q: q[0] / -q[2]  # noqa: E731 - x on the z = -1 image plane
    s = (proj(p) - proj(p0)) / (proj(p1) - proj(p0))
    w = np.array([1.0, 5.0, 1.0])  # w = -z_eye of the two ends (third vertex unused)
    got = I.perspective_correct([1 - s, s, 0.0], w)
    assert got[1] == pytest.approx(t)


def test_perspective_correct_rejects_nonpositive_w():
    with pytest.raises(ValueError, match="w must be > 0"):
        I.perspective_correct([0.3, 0.3, 0.4], [1.0, 0.0, 2.0])


def test_screen_barycentric_gradients_are_constant_slopes():
    tri = np.array([[1.0, 2.0], [9.0, 3.0], [4.0, 11.0]])
    gx, gy = I.screen_barycentric_gradients(tri)
    p = np.array([4.0, 5.0])
    b0 = np.array(I.barycentric(p, *tri))
    np.testing.assert_allclose(np.array(I.barycentric(p + [1, 0], *tri)) - b0, gx, atol=1e-12)
    np.testing.assert_allclose(np.array(I.barycentric(p + [0, 1], *tri)) - b0, gy, atol=1e-12)
    np.testing.assert_allclose(gx.sum(), 0, atol=1e-15)


@settings(max_examples=50)
@given(st.floats(0.5, 20), st.floats(0.5, 20), st.floats(0.5, 20), st.floats(0.05, 0.9), st.floats(0.05, 0.9))
def test_perspective_correct_derivatives_match_central_differences(w0, w1, w2, s, t):
    if s + t > 0.95:
        return
    tri = np.array([[0.0, 0.0], [40.0, 3.0], [7.0, 30.0]])
    w = np.array([w0, w1, w2])
    uv = np.array([[0.0, 0.0], [1.0, 0.2], [0.3, 1.0]])
    p = tri[0] + s * (tri[1] - tri[0]) + t * (tri[2] - tri[0])

    def f(q):
        b = np.array(I.barycentric(q, *tri))
        return I.interpolate(I.perspective_correct(b, w), uv)

    b = np.array(I.barycentric(p, *tri))
    val, dx, dy = I.perspective_correct_derivatives(b, tri, w, uv)
    h = 1e-5
    np.testing.assert_allclose(val, f(p), atol=1e-12)
    np.testing.assert_allclose(dx, (f(p + [h, 0]) - f(p - [h, 0])) / (2 * h), rtol=1e-5, atol=1e-9)
    np.testing.assert_allclose(dy, (f(p + [0, h]) - f(p - [0, h])) / (2 * h), rtol=1e-5, atol=1e-9)


def test_affine_derivatives_are_constant_when_w_is_equal():
    tri = np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0]])
    uv = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    _, dx, dy = I.perspective_correct_derivatives([0.2, 0.3, 0.5], tri, [2.0, 2.0, 2.0], uv)
    np.testing.assert_allclose(dx, [0.1, 0.0], atol=1e-15)
    np.testing.assert_allclose(dy, [0.0, 0.1], atol=1e-15)


def test_float32_interpolation_is_float32_and_within_its_rounding():
    """``dtype=float32`` computes in float32 (the result's type) and stays within a few
    float32 ulps of the exact rational value of hard case 19 and of an attribute
    interpolation; the default stays float64 (exact to ~1e-16 here)."""
    from fractions import Fraction

    bary, w = [1 / 3, 1 / 3, 1 / 3], [1.0, 1.0, 10.0]
    q = [Fraction(b) / Fraction(x) for b, x in zip(bary, w, strict=True)]
    exact = [float(x / sum(q)) for x in q]
    f32 = I.perspective_correct(bary, w, dtype=np.float32)
    assert f32.dtype == np.float32 and I.perspective_correct(bary, w).dtype == np.float64
    np.testing.assert_allclose(f32, exact, rtol=4 * np.finfo(np.float32).eps)
    np.testing.assert_allclose(I.perspective_correct(bary, w), exact, rtol=4 * np.finfo(np.float64).eps)
    vals = np.array([[990.0], [990.5], [991.0]])
    b = np.array([0.2, 0.3, 0.5])
    want = float(sum(Fraction(float(x)) * Fraction(float(v)) for x, v in zip(b, vals[:, 0], strict=True)))
    got32 = I.interpolate(b, vals, dtype=np.float32)
    assert got32.dtype == np.float32
    # float32 spacing at 990 is 6.1e-5: a depth difference of 1e-4 there is two ulps
    assert abs(float(got32[0]) - want) <= 3 * np.spacing(np.float32(990.0))
    assert abs(float(I.interpolate(b, vals)[0]) - want) <= 1e-12


def test_shared_triangle_derivatives_are_bit_identical_to_the_literal_form():
    """perspective_correct_derivatives_shared (terms per triangle, gathered) against the
    per-point literal form: random triangles, many points each, near-degenerate w ratios."""
    rng = np.random.default_rng(7)
    t, n = 9, 4000
    tri = rng.uniform(-50, 250, size=(t, 3, 2))
    w = rng.uniform(0.01, 40.0, size=(t, 3))
    vals = rng.normal(size=(t, 3, 2)) * rng.uniform(1, 1e4, size=(t, 1, 1))
    which = rng.integers(0, t, size=n)
    lam = rng.dirichlet([1.0, 1.0, 1.0], size=n)
    got = I.perspective_correct_derivatives_shared(lam, which, tri, w, vals)
    want = I.perspective_correct_derivatives(lam, tri[which], w[which], vals[which])
    for g, e in zip(got, want, strict=True):
        assert g.dtype == e.dtype and np.array_equal(g, e)
