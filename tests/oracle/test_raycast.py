"""The certified first hit of a ray and an implicit surface (oracle.raycast) against
closed-form ray-sphere intersections, including grazing rays."""

import numpy as np

from oracle.raycast import CERTIFY_STEPS, MARCH_DT, MARCH_SUB, certified_first_hit

#: The certified bound ``t - lower`` below which a hit counts as certified in these tests
#: (the sweep scores eye depth only below it).
DEPTH_TOL = 1e-9


def _ray_sphere(o, d, r=1.0):
    """First hit of rays o + t d (unit d) with the sphere |p| = r: closed form."""
    b = d @ o
    disc = b * b - (o @ o - r * r)
    t = -b - np.sqrt(np.where(disc >= 0, disc, 0.0))
    return np.where((disc >= 0) & (t > 0), t, np.inf)


def _two_spheres(c1, r1, c2, r2):
    """SDF of two spheres (Lipschitz 1) and, for rays from o along unit d, the exact first
    crossing of their union: the smaller entry distance of the two closed-form ray-sphere hits."""
    def f(p):
        return np.minimum(np.linalg.norm(p - c1, axis=-1) - r1, np.linalg.norm(p - c2, axis=-1) - r2)

    def first(o, d):
        return np.minimum(_ray_sphere(o - c1, d, r1), _ray_sphere(o - c2, d, r2))

    return f, first


def test_implicit_reference_never_certifies_the_second_crossing_of_a_grazed_ray():
    """A ray along +z grazes sphere 1 (radius 0.3, axis distance sqrt(r^2 - h^2): a chord of
    2h = 1e-4 along the ray, centered between two of the march's fine samples, which are
    3.1e-4 apart) before it crosses sphere 2 (radius 0.5, centered on the axis). The
    samples show only sphere 2's crossing, at 2.5; the true first hit is sphere 1's, at
    1.5033 - h (closed form). The reference must report that first crossing or leave the
    ray's depth uncertified (t - lower above the scoring tolerance); never 2.5 as certain.
    A march that counted only rays ending without a hit as uncertain returned 2.5 with
    nothing flagged. With the chord
    over a fine sample the samples find sphere 1's crossing (exact; its certified bound
    stays wide, the Lipschitz steps crawl near a tangency), and a ray passing sphere 1 at
    distance 1e-3 gets sphere 2's crossing, certified and exact."""
    dt, sub = MARCH_DT, MARCH_SUB
    fine = dt / sub
    r1, h = 0.3, 5e-5
    o = np.zeros(3)
    d = np.array([[0.0, 0.0, 1.0]])
    bounds = np.array([[-1.0, -1.0, 1.0], [1.0, 1.0, 4.0]])  # box entry at t0 = 1: samples at 1 + k dt / sub
    cases = {"between samples": 1.0 + 50 * dt + 10.5 * fine, "on a sample": 1.0 + 50 * dt + 10 * fine}
    for label, tc in cases.items():
        c1 = np.array([0.0, np.sqrt(r1 * r1 - h * h), tc])
        f, first = _two_spheres(c1, r1, np.array([0.0, 0.0, 3.0]), 0.5)
        # the chord's entry, tc - h by construction (the quadratic formula loses ~2e-12 to
        # cancellation here); the root itself is defined to ~6e-13 (f's rounding over its
        # slope h / r along the ray), hence tol
        exact, tol = tc - h, 1e-11
        assert abs(first(o, d)[0] - exact) < 1e-9  # sphere 1 is the first crossing
        for steps in (64, CERTIFY_STEPS):
            res = certified_first_hit(f, o, d, bounds, 1.0, steps=steps)
            t, lower = res.t[0], res.lower[0]
            assert np.isfinite(t) and lower <= exact + tol and exact <= t + tol, (label, steps, t, lower)
            certified = res.width[0] <= DEPTH_TOL
            assert not (certified and abs(t - 2.5) < 1e-6), (label, steps)
            if certified:
                assert abs(t - exact) <= DEPTH_TOL + tol
        if label == "on a sample":  # the samples find sphere 1; its near-tangency leaves t uncertified
            assert abs(res.t[0] - exact) < tol
    # sphere 1 passed at 1e-3: no crossing, the reference certifies sphere 2's
    f, first = _two_spheres(np.array([0.0, r1 + 1e-3, 1.6]), r1, np.array([0.0, 0.0, 3.0]), 0.5)
    res = certified_first_hit(f, o, d, bounds, 1.0)
    assert abs(res.t[0] - 2.5) < 1e-12 and res.width[0] <= DEPTH_TOL and res.uncertain == 0


def test_implicit_reference_certified_hits_are_exact_first_crossings_of_two_spheres():
    """A fan of rays across two overlapping-in-view spheres, many of them grazing the front
    one: wherever the reference certifies a hit (t - lower <= tolerance) it is the
    closed-form first crossing to that tolerance, every exact first hit lies in [lower, t],
    and hit masks differ only on rays the reference reports uncertain."""
    c1, c2 = np.array([0.12, 0.0, 2.0]), np.array([0.0, 0.0, 3.0])
    f, first = _two_spheres(c1, 0.3, c2, 0.5)
    o = np.zeros(3)
    ang = np.linspace(-0.25, 0.25, 801)  # through both silhouettes, in the plane y = 0
    d = np.stack([np.sin(ang), np.zeros_like(ang), np.cos(ang)], axis=1)
    exact = first(o, d)
    res = certified_first_hit(f, o, d, np.array([[-1.5, -1.5, 1.0], [1.5, 1.5, 4.0]]), 1.0)
    hit, ex = np.isfinite(res.t), np.isfinite(exact)
    assert ex.sum() > 500 and np.count_nonzero(hit != ex) <= res.uncertain
    both = hit & ex
    assert np.all(res.lower[both] <= exact[both] + 1e-12) and np.all(exact[both] <= res.t[both] + 1e-12)
    ok = both & (res.width <= DEPTH_TOL)
    assert ok.sum() > 0.95 * both.sum()
    assert np.max(np.abs(res.t[ok] - exact[ok])) <= DEPTH_TOL + 1e-12
