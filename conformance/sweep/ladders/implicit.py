"""Implicit-surface ladders, scored against a certified ray march of the field
(:func:`oracle.raycast.certified_first_hit`, which uses neither a tracer nor a mesh).

``sphere_tracing``
    :func:`oracle.implicit.sphere_trace` over the camera's pixel-center rays on the
    SDF / implicit scenes, max_steps 8..512 x eps 1e-2..1e-6 (one series per eps; fields
    whose Lipschitz bound exceeds 1, the algebraic sphere and torus, also with lambda = 1,
    which oversteps: hard case 16, docs/HARD_CASES.md). Measured in the sweep process (the
    trace alone). Scored by misclassified pixels and, in a ``<family>_depth`` twin plot,
    the mean absolute eye-depth error over pixels both hit whose reference hit is
    certified to :data:`REFERENCE_DEPTH_TOL`.
``marching_cubes``
    the same scenes meshed by :func:`oracle.implicit.marching_cubes` at 8..256 points per
    axis and rendered by each renderer, scored like sphere tracing; time = meshing (this
    process) + render (worker), summed run by run.

The heart is left out: its field is no distance bound near its cusps, so neither the
tracer nor the certified reference has a Lipschitz bound for it.
"""

from __future__ import annotations

import dataclasses as dc
import re
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from conformance.scene import SceneFile
from conformance.sweep.common import MIN_REPEATS, Job, ReferenceOptions, SweepError, stats, timed
from conformance.sweep.registry import Family, Ladder, register
from oracle.raycast import CERTIFY_STEPS, MARCH_DT, MARCH_SUB, certified_first_hit, pixel_rays
from oracle.scene import Scene

#: The SDF / implicit scenes of both ladders.
IMPLICIT_SCENES = ("implicit_sphere", "implicit_torus", "sdf_smooth_blend", "csg_union", "csg_intersection",
                   "csg_difference")
TRACE_STEPS = (8, 16, 32, 64, 128, 256, 512)


TRACE_EPS = (1e-2, 1e-3, 1e-4, 1e-6)


MC_RESOLUTIONS = (8, 16, 32, 64, 128, 256)
#: Short ladders for ``--quick`` and tests.
QUICK = {"trace_steps": (16, 128), "trace_eps": (1e-3,), "mc_res": (16, 64)}
#: The certified bound on the first hit ``t - lower`` below which a ray's depth is scored
#: (1e-9: 1/1000 of the smallest sphere-tracing eps on the ladder).
REFERENCE_DEPTH_TOL = 1e-9

_SDF_NAMES = ("sphere", "box", "round_box", "torus", "plane", "capsule", "union", "intersection", "difference",
              "smooth_union", "smooth_intersection", "smooth_difference")


@dc.dataclass
class ImplicitSurface:
    """The field of a scene's implicit mesh: ``f`` (inside f < 0), its expression and
    bounds, and ``lipschitz``, a bound of ``|grad f|`` on the region the camera's rays cross
    before they reach the surface (see :func:`lipschitz_bound`)."""

    f: Callable[[NDArray], NDArray]
    expr: str
    bounds: NDArray[np.float64]
    resolution: int
    lipschitz: float


def lipschitz_bound(expr: str, bounds: NDArray, eye: NDArray) -> float | None:
    """A Lipschitz bound of the field ``expr`` over the ball around its center that holds
    the bounds and the eye, or None if this module knows none.

    Exact SDFs and their CSG (min / max / negation) and Quilez's polynomial smooth
    minimum (a convex combination of the gradients) have Lipschitz constant 1 (Hart 1996,
    section 3). ``algebraic_sphere(c, r) = |p - c|^2 - r^2`` has ``|grad f| = 2 |p - c|``
    and ``algebraic_torus(c, R, r)`` has ``|grad f| = 2 dist(p, tube circle) <= 2 (|p - c| +
    R)``: bounded on a ball of radius ``rho = max(|eye - c|, |corner - c|)``, the region a
    ray from the eye crosses until it reaches the surface or its closest approach.
    """
    names = set(re.findall(r"([A-Za-z_]\w*)\s*\(", expr))
    if names and names <= set(_SDF_NAMES):
        return 1.0
    m = re.fullmatch(r"\s*(algebraic_sphere|algebraic_torus)\s*\(\s*\[([^\]]*)\]\s*,([^)]*)\)\s*", expr)
    if not m:
        return None
    c = np.array([float(x) for x in m.group(2).split(",")])
    args = [float(x) for x in m.group(3).split(",")]
    corners = np.array([[bounds[i][0], bounds[j][1], bounds[k][2]] for i in (0, 1) for j in (0, 1) for k in (0, 1)])
    rho = max(float(np.linalg.norm(eye - c)), float(np.max(np.linalg.norm(corners - c, axis=1))))
    return 2.0 * rho if m.group(1) == "algebraic_sphere" else 2.0 * (rho + args[0])


def implicit_surface(sf: SceneFile) -> ImplicitSurface:
    """The implicit mesh of a scene (its first mesh with ``primitive = "implicit"``)."""
    from conformance.scene.implicit_expr import parse

    raw = next((m for m in sf.raw.get("meshes", []) if m.get("primitive") == "implicit"), None)
    if raw is None or len(sf.scene.meshes) != 1:
        raise SweepError(f"{sf.name}: the implicit ladders need a scene of one implicit mesh")
    if not np.allclose(sf.scene.meshes[0].model, np.eye(4)):
        raise SweepError(f"{sf.name}: the implicit ladders need an untransformed implicit mesh")
    bounds = np.array(raw["bounds"], dtype=np.float64)
    lam = lipschitz_bound(raw["implicit"], bounds, sf.scene.camera.eye)
    if lam is None:
        raise SweepError(f"{sf.name}: no Lipschitz bound known for {raw['implicit']!r}")
    return ImplicitSurface(parse(raw["implicit"]), raw["implicit"], bounds, int(raw["resolution"]), lam)


class ImplicitReference:
    """Hit mask and eye depth of a scene's implicit surface at the pixel centers, from
    :func:`oracle.raycast.certified_first_hit` (which uses neither the mesh nor the tracer), and how
    frames and traces score against it: misclassified pixels (hit where the reference
    misses or the reverse; the floor is the rays whose hit / miss state the reference
    cannot certify) and the mean absolute eye-depth error over pixels both hit whose
    reference depth is certified to :data:`REFERENCE_DEPTH_TOL` (``depth_ok``); the others
    are left out of the depth score and counted as ``depth_uncertain_px``."""

    def __init__(self, sf: SceneFile) -> None:
        t0 = time.perf_counter()
        self.surface = implicit_surface(sf)
        self.eye, self.dirs, self.cos = pixel_rays(sf.scene)
        res = certified_first_hit(self.surface.f, self.eye, self.dirs, self.surface.bounds, self.surface.lipschitz)
        t = res.t
        self.uncertain = res.uncertain
        self.hit = np.isfinite(t)
        self.depth = np.where(self.hit, t * self.cos, np.inf)
        width = res.width
        self.depth_ok = self.hit & (width <= REFERENCE_DEPTH_TOL)
        self.shape = (sf.scene.height, sf.scene.width)
        # eye depth t cos with cos <= 1: the certified bound on t (t - lower) and the rounding
        # of the bisected t (2 ulps of the largest t) bound its error, cos only shrinks it
        rounding = float(np.spacing(np.max(np.where(self.hit, t, 0.0)))) * 2
        w_ok = width[self.depth_ok] * self.cos[self.depth_ok]
        self.depth_floor = (float(w_ok.mean()) if w_ok.size else 0.0) + rounding
        self.info = {"reference": (f"certified ray march of the field inside its bounds: samples every "
                                   f"{MARCH_DT:g}, candidate intervals (Lipschitz bound "
                                   f"{self.surface.lipschitz:.3g}) resampled {MARCH_SUB}x finer, "
                                   "hits bisected to float64 rounding, up to "
                                   f"{CERTIFY_STEPS} Lipschitz steps certify the first hit; no mesh, "
                                   "no sphere tracing"),
                     "lipschitz": self.surface.lipschitz, "implicit": self.surface.expr,
                     "uncertain_px": self.uncertain, "hit_px": int(self.hit.sum()),
                     "depth_uncertain_px": int(np.count_nonzero(self.hit & ~self.depth_ok)),
                     "depth_bound_mean": float(w_ok.mean()) if w_ok.size else 0.0,
                     "depth_bound_max": float(w_ok.max()) if w_ok.size else 0.0,
                     "floor_source": "misclassified: rays whose hit / miss the reference cannot certify; depth: "
                                     "the mean certified bound on the first hit (t - lower) times cos over "
                                     f"the scored pixels (bound <= {REFERENCE_DEPTH_TOL:g}), plus float64 "
                                     "rounding of the bisected hit",
                     "reference_time_s": time.perf_counter() - t0}

    def score_depth(self, depth: NDArray) -> tuple[float, dict[str, float]]:
        """(misclassified px, extra) of an eye-depth image or vector (inf = miss). The depth
        error is over pixels both hit whose reference depth is certified (``depth_ok``)."""
        z = np.asarray(depth, dtype=np.float64).ravel()
        hit = np.isfinite(z)
        both = hit & self.hit
        scored = both & self.depth_ok
        err = np.abs(z[scored] - self.depth[scored])
        extra = {"both_hit_px": int(np.count_nonzero(both)), "depth_scored_px": int(np.count_nonzero(scored)),
                 "false_hit_px": int(np.count_nonzero(hit & ~self.hit)),
                 "missed_px": int(np.count_nonzero(~hit & self.hit)),
                 "depth_mean_abs": float(err.mean()) if err.size else 0.0,
                 "depth_max_abs": float(err.max()) if err.size else 0.0,
                 "depth_p99_abs": float(np.percentile(err, 99)) if err.size else 0.0}
        return float(np.count_nonzero(hit != self.hit)), extra


_REFERENCES: dict[tuple[str, str], ImplicitReference] = {}


def implicit_reference_of(sf: SceneFile) -> ImplicitReference:
    """:class:`ImplicitReference` of a scene, built once per scene and sweep process (the
    sphere-tracing and marching-cubes ladders share it)."""
    key = (sf.name, sf.sha256)
    if key not in _REFERENCES:
        _REFERENCES[key] = ImplicitReference(sf)
    return _REFERENCES[key]


def _depth_twin(p: dict, floor: float) -> dict:
    """The depth-error point of a misclassification point: same run, own plot."""
    q = {**p, "family": p["family"] + "_depth", "metric": "depth_mean_abs", "floor": floor}
    if p.get("status") == "ok" and p.get("extra"):
        if p["extra"]["depth_scored_px"] == 0:  # no pixel to measure depth on: no depth error, not 0
            q.update(status="no_hits", message="no pixel hit by both the reference (depth certified) and this "
                                               "point", error=None)
        else:
            q["error"] = p["extra"]["depth_mean_abs"]
    return q


def sphere_tracing_points(fam: str, sf: SceneFile, repeats: int = MIN_REPEATS, quick: bool = False,
                          settings: Sequence[str] | None = None,
                          eps_values: Sequence[float] | None = None) -> tuple[list[dict], dict]:
    """The (max_steps, eps) ladder of :func:`oracle.implicit.sphere_trace` over the camera's
    pixel-center rays, timed in this process (the trace only: rays built before) and scored
    against :class:`ImplicitReference`. Fields with a Lipschitz bound above 1 (the algebraic
    sphere and torus) are traced twice: with lambda = 1, which oversteps (hard case 16, docs/HARD_CASES.md), and
    with their bound. ``settings`` limits the step budgets (``stepsN``), ``eps_values`` the
    epsilons."""
    from oracle.implicit import sphere_trace

    ref = implicit_reference_of(sf)
    lam = ref.surface.lipschitz
    lams = (1.0,) if lam == 1.0 else (1.0, lam)
    steps = QUICK["trace_steps"] if quick else TRACE_STEPS
    epss = tuple(eps_values) if eps_values is not None else (QUICK["trace_eps"] if quick else TRACE_EPS)
    t_max = float(sf.scene.camera.far)
    pts = []
    for lm in lams:
        for eps in epss:
            series = f"eps {eps:g}" if len(lams) == 1 else (f"lambda {lm:.3g} ({'bound' if lm == lam else 'oversteps'})"
                                                            f", eps {eps:g}")
            for n in steps:
                setting = f"steps{n}"
                if settings is not None and setting not in settings:
                    continue
                (t, hit, nst), times = timed(lambda lm=lm, eps=eps, n=n: sphere_trace(
                    ref.surface.f, ref.eye, ref.dirs, lipschitz=lm, max_steps=n, eps=eps, t_max=t_max), repeats)
                err, extra = ref.score_depth(np.where(hit, t * ref.cos, np.inf))
                extra.update(mean_steps=float(nst.mean()), rays=int(len(nst)))
                pts.append({"ladder": "sphere_tracing", "family": fam, "scene": sf.name, "renderer": "oracle",
                            "series": series, "setting": setting, "status": "ok", **stats(times), "error": err,
                            "metric": "misclassified_px", "floor": float(ref.uncertain), "extra": extra,
                            "params": {"max_steps": n, "eps": eps, "lipschitz": lm}})
    pts += [_depth_twin(p, ref.depth_floor) for p in list(pts)]
    info = {**ref.info, "timing": "sphere_trace(f, eye, pixel-center directions) only, in the sweep process",
            "image": f"{sf.scene.width}x{sf.scene.height}", "t_max": t_max}
    return pts, info


def meshed_variants(sf: SceneFile, repeats: int = MIN_REPEATS, quick: bool = False,
                    settings: Sequence[str] | None = None) -> list[tuple[str, Scene, list[float], int]]:
    """``(setting, scene, meshing times, triangles)`` for each marching-cubes resolution:
    the scene's implicit mesh rebuilt by :func:`oracle.implicit.marching_cubes` at that
    resolution (the scene loader's own call), meshing timed here (one warm-up, ``repeats``
    runs; field sampling on the grid included)."""
    from oracle.implicit import marching_cubes

    surf = implicit_surface(sf)
    out = []
    for res in (QUICK["mc_res"] if quick else MC_RESOLUTIONS):
        setting = f"res{res}"
        if settings is not None and setting not in settings:
            continue
        (pos, idx, nrm), times = timed(lambda res=res: marching_cubes(surf.f, surf.bounds, res), repeats)
        mesh = dc.replace(sf.scene.meshes[0], positions=pos, indices=idx, normals=nrm)
        out.append((setting, dc.replace(sf.scene, meshes=(mesh,)), times, int(len(idx))))
    return out


def _add_meshing(p: dict, meshed: list[tuple]) -> None:
    """Time = meshing + render: the i-th meshing run plus the i-th timed render, per run."""
    setting, _, mesh_times, ntri = next(m for m in meshed if m[0] == p["setting"])
    p.setdefault("extra", {})
    p["extra"].update(triangles=ntri, mesh_median_s=float(np.median(mesh_times)))
    if p.get("status") == "ok":
        p["extra"]["render_median_s"] = p["time_median_s"]
        p.update(stats([a + b for a, b in zip(mesh_times, p["times_s"], strict=True)]))


class ImplicitScorer:
    """A frame's depth (inf = background) against :class:`ImplicitReference`."""

    metric = "misclassified_px"

    def __init__(self, sf: SceneFile) -> None:
        self.implicit = implicit_reference_of(sf)
        self.floor = float(self.implicit.uncertain)
        self.depth_floor = self.implicit.depth_floor
        self.info = dict(self.implicit.info)

    def score_frame(self, frame: Any) -> tuple[float, dict[str, float]]:
        if frame.depth is None:
            raise ValueError("the renderer returned no depth")
        return self.implicit.score_depth(frame.depth)


@register
class SphereTracingLadder(Ladder):
    name = "sphere_tracing"
    in_process = True
    quick = {"steps": QUICK["trace_steps"], "eps": QUICK["trace_eps"]}

    def families(self) -> list[Family]:
        return [Family(f"trace_{n}", self.name, (n,), n, points=sphere_tracing_points) for n in IMPLICIT_SCENES]


@register
class MarchingCubesLadder(Ladder):
    name = "marching_cubes"
    quick = {"res": QUICK["mc_res"]}

    def families(self) -> list[Family]:
        return [Family(f"mc_{n}", self.name, (n,), n) for n in IMPLICIT_SCENES]

    def prepare(self, family: Family, sf: SceneFile, repeats: int, quick: bool,
                settings: Sequence[str] | None) -> list[tuple[str, Scene, list[float], int]]:
        return meshed_variants(sf, repeats, quick, settings)

    def jobs(self, family: Family, sf: SceneFile, renderer: str, quick: bool, settings: Sequence[str] | None,
             prepared: Any) -> list[Job]:
        meshed = prepared if prepared is not None else meshed_variants(sf, MIN_REPEATS, quick)
        return [Job(self.name, family.name, sf.name, renderer, setting, scene)
                for setting, scene, _, _ in meshed if settings is None or setting in settings]

    def scorer(self, family: Family, sf: SceneFile, opts: ReferenceOptions) -> ImplicitScorer:
        return ImplicitScorer(sf)

    def finish(self, point: dict, scorer: Any, prepared: Any) -> list[dict]:
        _add_meshing(point, prepared)
        return [point, _depth_twin(point, scorer.depth_floor)]
