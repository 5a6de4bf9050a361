"""oracle.envmap against GL 4.6 Table 8.19, the GL 2.1 sphere-map formula, and properties."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from oracle import envmap as em

comp = st.floats(-5.0, 5.0, allow_nan=False)
direction = st.tuples(comp, comp, comp).map(np.array).filter(lambda v: np.max(np.abs(v)) > 1e-3)

# GL 4.6 Table 8.19, hand-evaluated: direction -> (face, s, t).
TABLE_CASES = [
    ((2.0, 0.5, -1.0), "+x", 0.75, 0.375),   # sc = -rz = 1,   tc = -ry = -0.5, ma = 2
    ((-2.0, 0.5, -1.0), "-x", 0.25, 0.375),  # sc = rz = -1,   tc = -ry = -0.5
    ((0.5, 2.0, -1.0), "+y", 0.625, 0.25),   # sc = rx = 0.5,  tc = rz = -1
    ((0.5, -2.0, -1.0), "-y", 0.625, 0.75),  # sc = rx = 0.5,  tc = -rz = 1
    ((0.5, -1.0, 2.0), "+z", 0.625, 0.75),   # sc = rx = 0.5,  tc = -ry = 1
    ((0.5, -1.0, -2.0), "-z", 0.375, 0.75),  # sc = -rx = -0.5, tc = -ry = 1
]


@pytest.mark.parametrize("d,face,s,t", TABLE_CASES)
def test_cube_face_table_8_19(d, face, s, t):
    assert em.cube_face(d) == (face, s, t)


def test_cube_face_ties_z_then_y_then_x():
    # Hard case 14 (D3D11 precedence).
    cases = {
        (1, 1, 0): "+y", (-1, -1, 0): "-y", (1, -1, 0): "-y", (1, 0, 1): "+z",
        (0, 1, 1): "+z", (1, 1, 1): "+z", (-1, 1, -1): "-z", (0, -1, -1): "-z",
        (-1, 0, 1): "+z", (-1, 1, 0): "+y",
    }
    for d, face in cases.items():
        assert em.cube_face(d)[0] == face, d
    # the tie direction sits on the face's edge: (1, 1, 0) on +y has sc = rx = 1, tc = rz = 0
    assert em.cube_face([1, 1, 0]) == ("+y", 1.0, 0.5)


def test_cube_face_near_ties_follow_the_rule_whatever_the_rounding():
    """With ``tie_rtol`` a tie perturbed by a few ulp (as another machine's rounding of the
    same direction would be) selects the rule's face every time; exactly it flips with the
    perturbation. Gaps above the tolerance are decided exactly as without it."""
    rng = np.random.default_rng(14)
    eps = np.finfo(np.float64).eps
    base = np.array([[1.0, 1.0, 0.3], [0.2, -1.0, 1.0], [-1.0, 0.5, -1.0], [1.0, -1.0, 1.0]])
    rule = ["+y", "+z", "-z", "+z"]
    ulps = rng.integers(-8, 9, size=(500, 4, 3))
    d = base * (1.0 + ulps * eps)
    f_tol = em.cube_face_index(d, tie_rtol=64 * eps)[0]
    assert all(np.all(f_tol[:, i] == em.FACES.index(face)) for i, face in enumerate(rule))
    f_exact = em.cube_face_index(d)[0]
    assert all(len(np.unique(f_exact[:, i])) > 1 for i in range(4))  # exact: rounding decides
    far = rng.normal(size=(2000, 3))
    a = np.sort(np.abs(far), axis=-1)
    far = far[(a[:, 2] - a[:, 1]) > 64 * eps * a[:, 2]]
    for got, want in zip(em.cube_face_index(far, 64 * eps), em.cube_face_index(far), strict=True):
        assert np.array_equal(got, want)


def test_cube_face_index_vectorized_matches_scalar():
    rng = np.random.default_rng(3)
    d = rng.normal(size=(4, 5, 3))
    f, s, t = em.cube_face_index(d)
    assert f.shape == s.shape == t.shape == (4, 5)
    for idx in np.ndindex(4, 5):
        assert em.cube_face(d[idx]) == (em.FACES[f[idx]], s[idx], t[idx])
    with pytest.raises(ValueError, match="direction"):
        em.cube_face_index([0.0, 0.0, 0.0])


# Inverse of Table 8.19 written out here: (face, sc, tc) -> a direction with |ma| = 1.
def inverse_table(face, sc, tc):
    return {
        "+x": (1, -tc, -sc), "-x": (-1, -tc, sc), "+y": (sc, 1, tc),
        "-y": (sc, -1, -tc), "+z": (sc, -tc, 1), "-z": (-sc, -tc, -1),
    }[face]


@settings(max_examples=300, deadline=None)
@given(direction)
def test_cube_face_st_in_range_and_direction_reconstructs(d):
    face, s, t = em.cube_face(d)
    assert 0.0 <= s <= 1.0 and 0.0 <= t <= 1.0
    r = np.array(inverse_table(face, 2 * s - 1, 2 * t - 1), dtype=float)
    assert np.linalg.norm(np.cross(r, d)) <= 1e-9 * np.linalg.norm(r) * np.linalg.norm(d)
    assert r @ d > 0
    np.testing.assert_allclose(em.cube_direction(face, s, t), r, atol=1e-15)


def test_cube_lookup_faces_and_texels():
    n = 4
    faces = np.zeros((6, n, n))
    for k in range(6):
        faces[k] = 100 * k + np.arange(n * n).reshape(n, n)  # value = 100 face + row*n + col
    for k, name in enumerate(em.FACES):
        for j in range(n):
            for i in range(n):
                d = em.cube_direction(name, (i + 0.5) / n, (j + 0.5) / n)
                expect = 100 * k + j * n + i  # row j = floor(t n), counted from the top
                assert em.cube_lookup(faces, d, "nearest") == expect
                assert em.cube_lookup(faces, d, "linear") == pytest.approx(expect)
    # halfway between the centres of texels (0, 0) and (1, 0): the average
    d = em.cube_direction("+z", 1.0 / n, 0.5 / n)
    assert em.cube_lookup(faces, d, "linear") == pytest.approx(400 + 0.5)
    # dict input with RGB faces
    rgb = {name: np.full((2, 2, 3), float(k)) for k, name in enumerate(em.FACES)}
    out = em.cube_lookup(rgb, [[0, -3, 0.1], [0, 0, -1]], "linear")
    np.testing.assert_allclose(out, [[3, 3, 3], [5, 5, 5]])
    with pytest.raises(ValueError, match="faces"):
        em.cube_lookup({"+x": np.zeros((2, 2))}, [1, 0, 0])
    with pytest.raises(ValueError, match="filter"):
        em.cube_lookup(faces, [1, 0, 0], "cubic")


# --------------------------------------------------------------------------- reflect
@settings(max_examples=200, deadline=None)
@given(direction, direction)
def test_reflect_preserves_length_and_angle(i, n):
    r = em.reflect(i, n)
    nh = n / np.linalg.norm(n)
    assert np.linalg.norm(r) == pytest.approx(np.linalg.norm(i), rel=1e-12, abs=1e-12)
    assert r @ nh == pytest.approx(-(i @ nh), abs=1e-9)  # angle with n mirrored
    assert np.linalg.norm(np.cross(r - i, nh)) < 1e-9 * (1 + np.linalg.norm(i))  # r - i || n
    np.testing.assert_allclose(em.reflect(r, n), i, atol=1e-9)


def test_reflect_known():
    np.testing.assert_allclose(em.reflect([1, -1, 0], [0, 1, 0]), [1, 1, 0])
    np.testing.assert_allclose(em.reflect([0, 0, -1], [0, 0, 2]), [0, 0, 1])
    with pytest.raises(ValueError):
        em.reflect([1, 0, 0], [0, 0, 0])


# --------------------------------------------------------------------------- lat-long
def test_latlong_known_directions():
    cases = {
        (0, 0, -1): (0.5, 0.5), (1, 0, 0): (0.75, 0.5), (-1, 0, 0): (0.25, 0.5),
        (0, 0, 1): (1.0, 0.5), (0, 1, 0): (0.5, 1.0), (0, -1, 0): (0.5, 0.0),
    }
    for d, (u, v) in cases.items():
        uu, vv = em.latlong_uv(d)
        assert (float(uu), float(vv)) == pytest.approx((u, v), abs=1e-15), d


@settings(max_examples=200, deadline=None)
@given(direction)
def test_latlong_round_trip(d):
    u, v = em.latlong_uv(d)
    assert 0 <= u <= 1 and 0 <= v <= 1
    np.testing.assert_allclose(em.latlong_direction(u, v), d / np.linalg.norm(d), atol=1e-12)


def test_latlong_lookup_uses_bottom_left_origin():
    h, w = 4, 8
    img = np.arange(h * w, dtype=float).reshape(h, w)
    # -z: u = v = 1/2 -> texel (4, 2) -> row H-1-2 = 1
    assert em.latlong_lookup(img, [0, 0, -1], "nearest") == img[1, 4]
    assert em.latlong_lookup(img, [0, 1, 0], "nearest") == img[0, 4]  # +y: top row
    assert em.latlong_lookup(img, [0, -1, 0], "nearest") == img[3, 4]  # -y: bottom row
    # u repeats: just left of +z (u -> 1) and just right (u -> 0) share the seam texels
    a = em.latlong_lookup(img, [-1e-9, 0, 1], "linear")
    b = em.latlong_lookup(img, [1e-9, 0, 1], "linear")
    assert a == pytest.approx(b, abs=1e-6)


# --------------------------------------------------------------------------- sphere map
def test_sphere_map_gl21_known_directions():
    # GL 2.1 2.11.4: m = 2 sqrt(rx^2 + ry^2 + (rz + 1)^2), s = rx/m + 1/2, t = ry/m + 1/2
    q = 1 / (2 * math.sqrt(2))  # m = 2 sqrt(2) for any r with rz = 0
    cases = {
        (0, 0, 1): (0.5, 0.5), (1, 0, 0): (0.5 + q, 0.5), (-1, 0, 0): (0.5 - q, 0.5),
        (0, 1, 0): (0.5, 0.5 + q), (0, -1, 0): (0.5, 0.5 - q),
        (3, 4, 0): (0.5 + 0.6 * q, 0.5 + 0.8 * q),
    }
    for r, st_ in cases.items():
        s, t = em.sphere_map_uv(r)
        assert (float(s), float(t)) == pytest.approx(st_, abs=1e-15), r
    with pytest.raises(ValueError, match="singular"):
        em.sphere_map_uv([0, 0, -1])


@settings(max_examples=200, deadline=None)
@given(direction)
def test_sphere_map_radius_and_inverse(r):
    rn = r / np.linalg.norm(r)
    assume(rn[2] > -0.999)
    s, t = em.sphere_map_uv(r)
    # radius on the disc is sqrt((1 - rz) / 8) for unit r (from r = reflect(-z, n)),
    # written as sqrt((rx^2 + ry^2) / (8 (1 + rz))) to avoid cancellation near rz = 1
    radius = math.sqrt((rn[0] ** 2 + rn[1] ** 2) / (8 * (1 + rn[2])))
    assert math.hypot(s - 0.5, t - 0.5) == pytest.approx(radius, rel=1e-9, abs=1e-15)
    np.testing.assert_allclose(em.sphere_map_direction(s, t), rn, atol=1e-9)


def test_sphere_map_lookup_centre():
    img = np.arange(25.0).reshape(5, 5)
    assert em.sphere_map_lookup(img, [0, 0, 1], "nearest") == img[2, 2]
    # +y reflection: t = 0.5 + q -> texel j = floor(5 t) = 4 -> row 0 (the top)
    assert em.sphere_map_lookup(img, [0, 1, 0], "nearest") == img[0, 2]
