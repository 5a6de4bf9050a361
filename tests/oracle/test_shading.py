"""oracle.shading: the Blinn-Phong terms of the seed and vertex normals."""

import numpy as np
import pytest

from oracle import shading as S
from oracle.primitives import icosphere


def test_terms_separately_closed_form():
    n = np.array([0.0, 0.0, 1.0])
    light = np.array([0.0, 3.0, 4.0])  # r = 5, n.l = 4/5
    eye = np.array([0.0, -3.0, 4.0])  # v mirrors l: h = n
    L = S.blinn_phong(n, [0, 0, 0], eye, light, [25.0] * 3, ka=0.2, kd=0.5, ks=0.3, p=10, ia=0.5)
    expect = 0.2 * 0.5 + 0.5 * (25 / 25) * 0.8 + 0.3 * (25 / 25) * 1.0**10
    np.testing.assert_allclose(L, [expect] * 3)


def test_diffuse_clamps_and_ignores_view():
    # seed: max(0, n.l); diffuse is independent of the view direction
    n = np.array([0.0, 0.0, 1.0])
    below = S.blinn_phong(n, [0, 0, 0], [0, 1, 1], [0, 0, -2], [4] * 3, 0, 1, 0, 1, 0)
    assert np.all(below == 0)
    a = S.blinn_phong(n, [0, 0, 0], [0, 0, 1], [1, 0, 1], [2] * 3, 0, 1, 0, 1, 0)
    b = S.blinn_phong(n, [0, 0, 0], [5, 5, 1], [1, 0, 1], [2] * 3, 0, 1, 0, 1, 0)
    np.testing.assert_allclose(a, b)


def test_specular_narrows_with_p_and_falls_off_with_r2():
    n = np.array([0.0, 0.0, 1.0])
    kw = dict(ka=0, kd=0, ks=1, ia=0)
    off = [S.blinn_phong(n, [0, 0, 0], [0.3, 0, 1], [0, 0, 1], [1] * 3, p=p, **kw)[0] for p in (1, 8, 64)]
    assert off[0] > off[1] > off[2] > 0
    near = S.blinn_phong(n, [0, 0, 0], [0, 0, 1], [0, 0, 1], [1] * 3, p=8, **kw)[0]
    far = S.blinn_phong(n, [0, 0, 0], [0, 0, 1], [0, 0, 2], [1] * 3, p=8, **kw)[0]
    assert near / far == pytest.approx(4.0)  # I / r^2


def test_specular_gate_only_when_asked():
    # the seed has no gate: with the light below the surface, n.h can still be > 0
    n = np.array([0.0, 0.0, 1.0])
    args = (n, [0, 0, 0], [0, 0.2, 1.0], [0, 1.0, -0.05], [1] * 3)
    ungated = S.blinn_phong(*args, ka=0, kd=0, ks=1, p=2, ia=0)
    gated = S.blinn_phong(*args, ka=0, kd=0, ks=1, p=2, ia=0, specular_gate=True)
    assert ungated[0] > 0 and gated[0] == 0


def test_half_vector_bisects():
    h = S.half_vector([1.0, 0, 0], [0, 1.0, 0])
    np.testing.assert_allclose(h, [np.sqrt(0.5), np.sqrt(0.5), 0])


@pytest.mark.parametrize("weighting", ["uniform", "area", "angle"])
def test_vertex_normals_of_a_sphere_point_outward(weighting):
    p, f, exact = icosphere(3)
    n = S.vertex_normals(p, f, weighting)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0)
    assert np.min(np.sum(n * exact, axis=1)) > 0.999


def test_vertex_normal_is_normalized_sum_seed_formula():
    # seed: N_v = sum N_i / |sum N_i|; a vertex shared by faces with normals +z and +x
    p = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, -1], [0, 1, 0.0]])
    f = np.array([[0, 1, 2], [0, 3, 4]])  # normals +z and +x
    n = S.vertex_normals(p, f)
    np.testing.assert_allclose(n[0], [np.sqrt(0.5), 0, np.sqrt(0.5)], atol=1e-15)


def test_opposite_view_and_light_has_no_half_vector():
    # v = -l: h does not exist; the specular term is 0 there instead of an exception
    n = np.array([0.0, 0.0, 1.0])
    L = S.blinn_phong(n, [0, 0, 0], [0, 0, 1], [0, 0, -2], [4] * 3, ka=0, kd=1, ks=1, p=8, ia=0)
    assert np.all(L == 0)
    with pytest.raises(ValueError):
        S.half_vector([0, 0, 1.0], [0, 0, -1.0])


def test_transform_normals_is_scale_free_and_follows_the_inverse_transpose():
    """A uniform scale leaves normal directions unchanged at any magnitude (1e-101 makes
    the inverse overflow, 1e13 makes its entries tiny); a non-uniform scale diag(a, b, c)
    carries n by diag(1/a, 1/b, 1/c) (OpenGL 2.1 section 2.12.1), closed form below."""
    from oracle.shading import normal_matrix_robust, transform_normals

    n = np.array([[1.0, 2.0, 2.0]]) / 3.0
    for s in (1e-101, 1e-5, 1.0, 1e13):
        m = np.diag([s, s, s, 1.0])
        np.testing.assert_allclose(transform_normals(n, m), n, atol=1e-15)
        assert np.isfinite(normal_matrix_robust(m)).all()
    m = np.diag([2.0, 1.0, 4.0, 1.0])
    want = np.array([1.0 / 2.0, 2.0, 2.0 / 4.0])
    np.testing.assert_allclose(transform_normals(n, m)[0], want / np.linalg.norm(want), atol=1e-15)
    with pytest.raises(ValueError):
        normal_matrix_robust(np.diag([0.0, 1.0, 1.0, 1.0]))  # a collapsed axis
