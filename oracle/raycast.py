"""Eye rays and ray-implicit first hits: the geometry the implicit-surface references use.

Course notes, "Implicit surfaces" and "Distance functions": a surface ``f(p) = 0`` (inside
``f < 0``) is found along a ray ``p(t) = o + t d`` as the first root of ``f(p(t))``; sphere
tracing (:func:`oracle.implicit.sphere_trace`) steps ``f / L`` towards it. This module is
the independent truth those tracers and marching-cubes meshes are measured against: the
camera's pixel-center rays (course notes "Screen"; docs/CONVENTIONS.md) and a ray march that
certifies, with the field's Lipschitz bound ``L`` (Hart 1996, "Sphere tracing", section 3),
an interval ``[lower, t]`` holding the first root.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from oracle.scene import Scene

#: Sample spacing (scene units) of :func:`certified_first_hit`'s march and its refinement factor.
MARCH_DT = 0.01
MARCH_SUB = 32
#: Lipschitz steps :func:`certified_first_hit` takes to certify a hit (or a miss) the samples
#: alone cannot (each shrinks the distance to the root by 1 - |f'| / L along the ray: slow
#: on algebraic fields, whose bound L is 3-9x their gradient at the surface; on the
#: canonical torus 512 steps leave 1,135 hits uncertified to 1e-9, 4096 leave 18).
CERTIFY_STEPS = 4096


def pixel_rays(scene: Scene) -> tuple[NDArray, NDArray, NDArray]:
    """Eye rays through the pixel centers: ``(eye (3,), unit directions (H W, 3), cos)`` in
    image-row order (row 0 at the top), ``cos`` = direction . gaze, so that eye depth (the
    Frame's depth, distance along -z) is ``t cos`` for a hit at distance ``t``. Unprojects
    the NDC pixel centers ``((x + 1/2) / W 2 - 1, (y + 1/2) / H 2 - 1)`` (course notes "Screen",
    y up; docs/CONVENTIONS.md) on the far plane with ``(P V)^-1`` (:mod:`oracle.camera`)."""
    c = scene.camera
    inv = np.linalg.inv(c.projection(scene.aspect) @ c.view())
    xs = (np.arange(scene.width) + 0.5) / scene.width * 2 - 1
    ys = (np.arange(scene.height) + 0.5) / scene.height * 2 - 1
    gx, gy = np.meshgrid(xs, ys[::-1])
    ndc = np.stack([gx.ravel(), gy.ravel(), -np.ones(gx.size), np.ones(gx.size)], axis=1)  # NDC z -1: far
    p = ndc @ inv.T
    d = p[:, :3] / p[:, 3:] - c.eye
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    gaze = (c.target - c.eye) / np.linalg.norm(c.target - c.eye)
    return np.asarray(c.eye, dtype=np.float64), d, d @ gaze


class ImplicitHits(NamedTuple):
    """What :func:`certified_first_hit` certifies per ray.

    ``t``: the reported first hit (inf: none found). ``lower``: the ray is certified free
    of roots on ``[t0, lower)`` (t0 = the box entry): for a hit, ``lower <= first root <=
    t``; for a miss, inf when the miss is certified, else the first point the reference
    could not certify (the ray may or may not hit beyond it)."""

    t: NDArray[np.float64]
    lower: NDArray[np.float64]

    @property
    def uncertain_miss(self) -> NDArray[np.bool_]:
        """Rays reported as misses that may hit: their hit / miss state is not certified."""
        return ~np.isfinite(self.t) & np.isfinite(self.lower)

    @property
    def uncertain(self) -> int:
        """How many rays' hit / miss state is not certified (the misclassification floor)."""
        return int(np.count_nonzero(self.uncertain_miss))

    @property
    def width(self) -> NDArray[np.float64]:
        """``t - lower`` for hits, the certified bound on the first-hit error (0 for misses)."""
        hit = np.isfinite(self.t)
        return np.where(hit, self.t - np.where(hit, self.lower, 0.0), 0.0)


def certified_first_hit(f: Callable[[NDArray], NDArray], origin: ArrayLike, dirs: ArrayLike, bounds: ArrayLike,
                        lipschitz: float, dt: float = MARCH_DT, sub: int = MARCH_SUB,
                        iters: int = 60, steps: int = CERTIFY_STEPS, chunk: int = 2048) -> ImplicitHits:
    """First hit ``t`` of each ray (inf for a miss) with ``f = 0`` inside ``bounds``, by a
    march independent of sphere tracing, and how far each answer is certified
    (:class:`ImplicitHits`).

    The ray's segment inside the box (slab test) is sampled every ``dt``. With
    ``|grad f| <= L`` the field on an interval ``[a, a + dt]`` is at least ``(f(a) +
    f(a + dt) - L dt) / 2``, so only intervals with ``f(a) + f(a + dt) <= L dt`` (or a sign
    change) can hold a root; the others are certified root-free. Each candidate, first to
    last, is resampled ``sub`` times finer, and the same bound certifies fine
    sub-intervals; the first sample with ``f <= 0`` brackets a hit ``t``, refined by
    ``iters`` bisections (to float64 rounding). A root can still hide in the uncertified
    sub-intervals before the bracket (a dip below the surface of less than ``L dt / (2
    sub)`` in f, as a ray grazing one surface before it crosses another) or inside the
    bracket itself. So from the first point not certified root-free (the first uncertified
    sub-interval before the bracket, else the bracket's start) the reference takes up to
    ``steps`` Lipschitz steps ``s <- s + f(s) / L`` (Hart 1996, section 3: within ``f(s) /
    L`` of ``s`` the field cannot reach 0), which never pass the first root: ``lower <=
    first root <= t``. A step landing on ``f <= 0`` has found the first root itself (``t
    <- s``). A ray without a hit whose steps stop before the box exit has an uncertain
    hit / miss state: :attr:`ImplicitHits.uncertain` is the misclassification floor, and
    callers score depth only where ``t - lower`` is small.
    These steps bound the answer; the answer itself is the bracketed, bisected sample.
    """
    o = np.asarray(origin, dtype=np.float64).reshape(1, 3)
    d = np.asarray(dirs, dtype=np.float64)
    bounds = np.asarray(bounds, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / d
        ta, tb = (bounds[0] - o) * inv, (bounds[1] - o) * inv
    t0 = np.maximum(np.nanmax(np.minimum(ta, tb), axis=1), 0.0)
    t1 = np.nanmin(np.maximum(ta, tb), axis=1)
    t_hit = np.full(len(d), np.inf)
    lower = np.full(len(d), np.inf)
    live = np.nonzero(t1 > t0)[0]
    fine_dt = dt / sub
    for s in range(0, len(live), chunk):
        rows = live[s:s + chunk]
        n_s = int(np.ceil((t1[rows] - t0[rows]).max() / dt)) + 2
        ts = t0[rows, None] + dt * np.arange(n_s)[None, :]
        vals = np.asarray(f(o[:, None, :] + ts[..., None] * d[rows, None, :]), dtype=np.float64)
        ok = ts[:, :-1] <= t1[rows, None]
        pend = ok & ((vals[:, 1:] <= 0) | (vals[:, :-1] <= 0) | (vals[:, :-1] + vals[:, 1:] <= lipschitz * dt))
        doubt = np.full(len(rows), np.inf)  # where certification first fails, per ray of the chunk
        bracket = np.full(len(rows), np.inf)  # the bracket's start, for hits
        act = np.nonzero(pend.any(axis=1))[0]
        while act.size:
            k = np.argmax(pend[act], axis=1)
            a = ts[act, k]
            ft = a[:, None] + fine_dt * np.arange(sub + 1)[None, :]
            fv = np.asarray(f(o[:, None, :] + ft[..., None] * d[rows[act], None, :]), dtype=np.float64)
            neg = fv <= 0
            found = neg.any(axis=1)
            j = np.argmax(neg, axis=1)
            # uncertified fine sub-intervals: before the bracket [j - 1, j] (all, without a hit)
            lim = np.where(found, j - 1, sub)
            unres = (fv[:, :-1] + fv[:, 1:] <= lipschitz * fine_dt) & (np.arange(sub)[None, :] < lim[:, None])
            has = unres.any(axis=1)
            first = ft[np.arange(len(act)), np.argmax(unres, axis=1)]
            doubt[act[has]] = np.minimum(doubt[act[has]], first[has])
            fr = np.nonzero(found)[0]
            at0 = fr[j[fr] == 0]
            t_hit[rows[act[at0]]] = ft[at0, 0]
            bracket[act[at0]] = ft[at0, 0]
            br = fr[j[fr] > 0]
            lo, hi = ft[br, j[br] - 1], ft[br, j[br]]
            bracket[act[br]] = lo
            dd = d[rows[act[br]]]
            for _ in range(iters):  # bisection on every bracket at once
                mid = 0.5 * (lo + hi)
                inside = np.asarray(f(o + mid[:, None] * dd), dtype=np.float64) <= 0
                hi, lo = np.where(inside, mid, hi), np.where(inside, lo, mid)
            t_hit[rows[act[br]]] = hi
            pend[act, k] = False
            act = act[~found]
            act = act[pend[act].any(axis=1)]
        th = t_hit[rows]
        hit = np.isfinite(th)
        lb = np.minimum(doubt, bracket)  # inf: a miss certified by the samples alone
        cap = np.where(hit, th, t1[rows])
        lb = np.minimum(lb, cap)
        todo = np.nonzero(np.isfinite(lb) & (lb < cap))[0]
        # (1 - 2^-40): the step's own rounding must not carry it past the root
        shrink = 1.0 - 2.0 ** -40
        for _ in range(steps):
            if not todo.size:
                break
            fl = np.asarray(f(o + lb[todo, None] * d[rows[todo]]), dtype=np.float64)
            root = fl <= 0  # s is on or past a root, and no root lies before s: the first root
            th[todo[root]] = lb[todo[root]]
            cap[todo[root]] = lb[todo[root]]
            nxt = np.minimum(lb[todo] + np.maximum(fl, 0.0) / lipschitz * shrink, cap[todo])
            moved = nxt > lb[todo]
            lb[todo] = nxt
            todo = todo[~root & moved & (lb[todo] < cap[todo])]
        hit = np.isfinite(th)
        t_hit[rows] = th
        # a miss whose steps reached the box exit (to 2 ulps) is certified
        done = ~hit & (lb >= cap - 2 * np.spacing(np.abs(cap)))
        lower[rows] = np.where(done | ~np.isfinite(lb), np.inf, lb)
    return ImplicitHits(t_hit, lower)
