"""The pyrender SSIM bounds of the shadow-map scenes and of envmap_cube_reflection, recomputed.

Each of those bounds is "the SSIM against the golden of the oracle's image with every pixel
at risk flipped": the worst case of what GL's float32 arithmetic (and its own shadow pass)
may legitimately decide differently from the oracle's float64. These tests compute that
analysis from the oracle's passes and AOVs, the golden and GL facts, and hold each scene's
check to it: the bound is at most the worst case's SSIM and within 0.01 of it (not trivially
loose), and the figures its ``source`` cites are the ones computed here.

Tolerances, ``EPS = 2^-23`` (float32 machine epsilon, ``np.finfo(np.float32).eps``):

* Light depth: a pixel is at risk when ``|d - (map + bias)| <= (8 + 4 k) EPS`` (k the slope
  factor). Depths lie in [0, 1]; the fragment's depth and the map's each carry a few float32
  roundings of values of magnitude <= 1 (4 EPS each side: the light matrix's dot product, the
  divide, the window transform, the interpolation; re-evaluating the fragment's chain in
  NumPy float32 deviates by <= 0.8 EPS, asserted below), and GL's slope m comes from
  ``dFdx``/``dFdy`` of float32 depths (differences of values <= 1: <= 4 EPS) times k.
* Lookup texel: ``x_w = (x_ndc + 1) N / 2`` has magnitude <= N, so its float32 error is a few
  ``EPS N`` (the NumPy float32 chain: <= 0.9 EPS N, asserted below; llvmpipe also interpolates
  the world position in float32). A pixel within ``4 EPS N`` texel of a texel edge (or
  corner) is at risk when the texel across that edge decides otherwise (outside the map: lit);
  where both texels agree, no rounding can change its shadow.
* The shadow pass: llvmpipe snaps the light-space vertices to 8 subpixel bits, the oracle's
  ``depth_map`` does not, so an occluder's edge may move by up to ``2^-9`` texel per axis. The
  map is re-rendered translated by ``2^-8`` texel in +-x and +-y; a texel whose depth then
  changes by more than its own plane moves (``2 * 2^-8 * m + tol``) has another occupant, and a
  pixel reading it is at risk when that occupant's depth decides otherwise.

A flipped pixel takes the oracle's color with that light unshadowed (shadowed -> lit) or with
the light removed (lit -> shadowed; each scene has one light). envmap_cube_reflection: a pixel
is a tie when the two largest ``|r|`` components of the oracle's reflection vector differ by at
most ``16 EPS |r|_max`` (the NumPy float32 ``r`` deviates by <= 3.3 EPS relative, asserted;
the gap separates ties, <= 6.3e-16, from the rest, >= 7.6e-4), and flipping it takes its color
from the other face's lookup (``oracle.envmap.cube_lookup``).
"""

from __future__ import annotations

import dataclasses
import re

import numpy as np
import pytest
from numpy.typing import NDArray

from conformance.golden import load_golden
from conformance.judging import metrics
from conformance.scene import Check, SceneFile, load_scene
from oracle import envmap
from oracle import shadow as sh
from oracle.lighting import light_matrix
from oracle.pipeline import render
from oracle.scene import Frame, Scene
from oracle.vector import normalize

EPS = float(np.finfo(np.float32).eps)
SHADOW_SCENES = ("shadow_acne", "shadow_directional_map", "shadow_map_resolution", "shadow_peter_panning",
                 "shadow_spot_map")
#: The shadow pass's vertex snapping step, in texels (llvmpipe: 8 subpixel bits).
SNAP_TEXEL = 2.0**-8
#: How far below the worst case a bound may sit before it is too loose to mean anything.
SLACK = 0.01


def _pyrender_ssim(sf: SceneFile) -> Check:
    """The scene's one SSIM check that names pyrender."""
    (check,) = [c for c in sf.checks if c.metric == "ssim" and "pyrender" in c.renderers]
    return check


def _cited(source: str, pattern: str) -> str:
    m = re.search(pattern, source)
    assert m, f"the source no longer cites {pattern!r}: {source}"
    return m.group(1)


def _ssim_against(golden: Frame, color: NDArray) -> float:
    """The check's metric: ``metrics.compare``'s SSIM (sRGB-encoded) of an image against the golden."""
    frame = Frame(color=np.asarray(color, np.float32), depth=golden.depth, aovs={"mask": golden.aovs["mask"]})
    return metrics.compare(frame, golden)[0]["ssim"]


def _world_triangles(scene: Scene) -> NDArray:
    """World-space triangles of every mesh in scene order: the face_id AOV's numbering."""
    tris = []
    for mesh in scene.meshes:
        world = (np.c_[mesh.positions, np.ones(len(mesh.positions))] @ mesh.model.T)[:, :3]
        tris.append(world[mesh.indices])
    return np.concatenate(tris)


def _covered_positions(frame: Frame, tris: NDArray) -> tuple[NDArray, NDArray]:
    """Coverage and the shaded world position of each covered pixel, from face_id and bary."""
    cov = frame.aovs["face_id"] >= 0
    pos = np.einsum("ni,nik->nk", frame.aovs["bary"][cov], tris[frame.aovs["face_id"][cov]])
    return cov, pos


def _decide(coords: NDArray, i: NDArray, j: NDArray, depth: NDArray, slope: NDArray, shadow) -> NDArray:
    """Lit iff ``d <= map + bias`` at texel (i, j) (``oracle.shadow.shadow_test``); outside the map: lit."""
    n = depth.shape[0]
    inside = (i >= 0) & (i < n) & (j >= 0) & (j < n)
    ic, jc = np.clip(i, 0, n - 1), np.clip(j, 0, n - 1)
    lit = sh.shadow_test(coords[:, 2], depth[n - 1 - jc, ic], shadow.constant_bias, shadow.slope_bias,
                         slope[n - 1 - jc, ic])
    return np.where(inside, lit, True)


@dataclasses.dataclass
class ShadowRisk:
    depth_px: int  # light depth within tol_d of map + bias
    edge_px: int  # within tol_t of a texel edge (whether or not the texel across decides otherwise)
    edge_flip_px: int  # ... and the texel across decides otherwise
    map_px: int  # their texel may hold another occupant under the shadow pass's snapping
    at_risk: int  # pixels in any of the three flipping sets
    ssim: float  # the golden against itself with every pixel at risk flipped
    nearest_depth_gap: float
    tol_d: float
    tol_t: float


def shadow_worst_case(name: str) -> ShadowRisk:
    """The worst case of a shadow-map scene (module docstring): flip every pixel at risk."""
    sf = load_scene(name)
    sc = sf.scene
    golden, why = load_golden(sf)
    assert golden is not None, why
    (light,) = sc.lights
    s = light.shadow
    assert s.method == "map" and s.pcf == 1  # the analysis below is for nearest-texel lookups
    n = s.size
    tol_d = (8.0 + 4.0 * s.slope_bias) * EPS
    tol_t = 4.0 * EPS * n

    tris = _world_triangles(sc)
    vp = light_matrix(light)
    depth, slope = sh.depth_map(tris, vp, n)
    cov, pos = _covered_positions(render(sc), tris)
    coords, ok = sh.project_to_light(pos, vp, n)
    i, j = np.floor(coords[:, 0]).astype(np.int64), np.floor(coords[:, 1]).astype(np.int64)
    lit = np.where(ok, _decide(coords, i, j, depth, slope, s), True)

    # the golden is the oracle's decision: unshadowed color where lit, no light where shadowed
    unshadowed = render(dataclasses.replace(sc, lights=(dataclasses.replace(light, shadow=None),))).color
    unlit = render(dataclasses.replace(sc, lights=())).color
    g = golden.color[cov]
    assert np.abs(g[lit] - unshadowed[cov][lit]).max() <= 1e-6
    assert (~lit).sum() > 200 and np.abs(g[~lit] - unlit[cov][~lit]).max() <= 1e-6

    # the tolerances cover float32 re-evaluation of the fragment's chain (with room for GL's own order)
    f = np.float32
    clip = np.c_[pos.astype(f), np.ones(len(pos), f)] @ vp.astype(f).T
    ndc = clip[:, :3] / clip[:, 3:]
    xy32 = (ndc[:, :2] + f(1)) * f(0.5) * f(n)
    d32 = (f(1) - ndc[:, 2]) * f(0.5)
    assert np.abs(xy32 - coords[:, :2])[ok].max() <= tol_t / 4
    assert np.abs(d32 - coords[:, 2])[ok].max() <= tol_d / 8

    ic, jc = np.clip(i, 0, n - 1), np.clip(j, 0, n - 1)
    gap = np.abs(coords[:, 2] - (depth[n - 1 - jc, ic] + sh.depth_bias(
        s.constant_bias, s.slope_bias, slope[n - 1 - jc, ic])))
    depth_risk = ok & (gap <= tol_d)

    fx, fy = coords[:, 0] - i, coords[:, 1] - j
    sx = np.where(fx <= tol_t, -1, np.where(fx >= 1 - tol_t, 1, 0))
    sy = np.where(fy <= tol_t, -1, np.where(fy >= 1 - tol_t, 1, 0))
    near_edge = (sx != 0) | (sy != 0)
    edge_risk = np.zeros_like(near_edge)
    for di, dj in ((1, 0), (0, 1), (1, 1)):  # across x, across y, across the corner
        moved = ((sx != 0) | (di == 0)) & ((sy != 0) | (dj == 0))
        other = np.where(ok, _decide(coords, i + di * sx, j + dj * sy, depth, slope, s), True)
        edge_risk |= moved & (other != lit)

    map_risk = np.zeros_like(near_edge)
    for dx, dy in ((1, 0), (-1, 0), (0, 1), (0, -1)):
        shift = np.eye(4)
        shift[0, 3], shift[1, 3] = 2.0 * dx * SNAP_TEXEL / n, 2.0 * dy * SNAP_TEXEL / n  # ndc per texel: 2 / n
        d2, s2 = sh.depth_map(tris, shift @ vp, n)
        changed = np.abs(d2 - depth) > 2.0 * SNAP_TEXEL * np.maximum(slope, s2) + tol_d
        alt = np.where(ok, _decide(coords, i, j, np.where(changed, d2, depth), np.where(changed, s2, slope), s), True)
        map_risk |= alt != lit

    risk = depth_risk | edge_risk | map_risk
    flipped = golden.color.copy()
    rows, cols = np.nonzero(cov)
    flipped[rows[risk & lit], cols[risk & lit]] = unlit[rows[risk & lit], cols[risk & lit]]
    flipped[rows[risk & ~lit], cols[risk & ~lit]] = unshadowed[rows[risk & ~lit], cols[risk & ~lit]]
    return ShadowRisk(int(depth_risk.sum()), int(near_edge.sum()), int(edge_risk.sum()), int(map_risk.sum()),
                      int(risk.sum()), _ssim_against(golden, flipped), float(gap[ok].min()), tol_d, tol_t)


@pytest.mark.parametrize("name", SHADOW_SCENES)
def test_shadow_map_ssim_bound_is_the_worst_case(name: str) -> None:
    """The scene's pyrender SSIM bound is at most, and within SLACK of, the SSIM of the oracle's
    image with every pixel whose shadow can flip flipped; its source cites the count and SSIM."""
    r = shadow_worst_case(name)
    check = _pyrender_ssim(load_scene(name))
    print(f"\n{name}: {r}")
    assert check.min <= r.ssim <= check.min + SLACK + 1e-12
    assert int(_cited(check.source, r"the px at risk here are (\d+) px")) == r.at_risk
    assert abs(float(_cited(check.source, r"scores SSIM (\d\.\d+)")) - r.ssim) < 1e-4


def test_shadow_acne_depth_ties_match_the_geometry() -> None:
    """Without bias a lit surface compares its own depth with its texel centre's: the difference is
    ``g . delta`` with g the plane's depth gradient per texel and delta the point's offset from the
    centre, uniform over the texel, so its density at 0 is ``1 / max(|g_x|, |g_y|)`` (the plateau
    of the sum of two uniforms) and a px is a depth tie with probability ``2 tol_d / max(...)``,
    between ``2 tol_d / |g|`` and ``2 sqrt(2) tol_d / |g|`` (``|g| = m``, the slope map). Summed over
    the self-compared px, that brackets the count shadow_worst_case finds (3 sigma, Poisson)."""
    sc = load_scene("shadow_acne").scene
    (light,) = sc.lights
    n = light.shadow.size
    tris = _world_triangles(sc)
    vp = light_matrix(light)
    depth, slope = sh.depth_map(tris, vp, n)
    _, pos = _covered_positions(render(sc), tris)
    coords, ok = sh.project_to_light(pos, vp, n)
    i = np.clip(np.floor(coords[:, 0]).astype(np.int64), 0, n - 1)
    j = np.clip(np.floor(coords[:, 1]).astype(np.int64), 0, n - 1)
    m = slope[n - 1 - j, i]
    own = ok & (m > 0) & (np.abs(coords[:, 2] - depth[n - 1 - j, i]) <= m * np.sqrt(0.5))  # its own plane
    r = shadow_worst_case("shadow_acne")
    lo, hi = np.sum(2.0 * r.tol_d / m[own]), np.sum(2.0 * np.sqrt(2.0) * r.tol_d / m[own])
    print(f"\nacne: {own.sum()} self-compared px, expected {lo:.1f} .. {hi:.1f} depth ties, found {r.depth_px}")
    assert own.sum() > 10_000
    assert lo - 3.0 * np.sqrt(lo) <= r.depth_px <= hi + 3.0 * np.sqrt(hi)
    assert shadow_worst_case("shadow_directional_map").nearest_depth_gap > 100 * r.tol_d  # biased: no ties


def test_cube_reflection_ssim_bound_is_the_worst_case() -> None:
    """envmap_cube_reflection: every tie px of the oracle's r (module docstring) takes the other
    face's color; the scene's pyrender SSIM bound is at most, and within SLACK of, that image's SSIM."""
    sf = load_scene("envmap_cube_reflection")
    sc = sf.scene
    golden, why = load_golden(sf)
    assert golden is not None, why
    (mesh,) = sc.meshes
    mat = mesh.material
    env = mat.environment
    cov, pos = _covered_positions(o := render(sc), _world_triangles(sc))
    nrm = o.aovs["normal"][cov]
    r = envmap.reflect(-normalize(sc.camera.eye - pos), nrm)

    f = np.float32
    v32 = sc.camera.eye.astype(f) - pos.astype(f)
    v32 /= np.sqrt(np.sum(v32 * v32, axis=-1, keepdims=True))
    n32 = nrm.astype(f) / np.sqrt(np.sum(nrm.astype(f) ** 2, axis=-1, keepdims=True))
    r32 = -v32 + f(2) * np.sum(n32 * v32, axis=-1, keepdims=True) * n32
    rmax = np.abs(r).max(axis=-1)
    assert (np.abs(r32 - r).max(axis=-1) / rmax).max() <= 4 * EPS

    a = np.sort(np.abs(r), axis=-1)
    rel_gap = (a[:, 2] - a[:, 1]) / a[:, 2]
    tie = rel_gap <= 16 * EPS
    assert np.sort(rel_gap[~tie])[0] > 100 * 16 * EPS  # the count does not hinge on the tolerance

    # the golden is Blinn-Phong plus reflectivity times the lookup (oracle.pipeline.shading.shade_mesh)
    plain = dataclasses.replace(mesh, material=dataclasses.replace(mat, environment=None))
    base = render(dataclasses.replace(sc, meshes=(plain,))).color[cov].astype(np.float64)
    g = golden.color[cov].astype(np.float64)
    full = base + mat.reflectivity * envmap.cube_lookup(env.image, r, env.filter)
    assert np.abs(full - g)[~tie].max() <= 1e-6

    # each tie px on either tied face: shrink the other tied component by 1e-9 so the face is forced
    top = np.argsort(-np.abs(r[tie]), axis=-1)[:, :2]
    rows = np.arange(int(tie.sum()))
    colors = []
    for keep, drop in ((top[:, 0], top[:, 1]), (top[:, 1], top[:, 0])):
        rf = r[tie].copy()
        rf[rows, drop] *= 1.0 - 1e-9
        face = envmap.cube_face_index(rf)[0] // 2
        assert np.array_equal(face, keep)
        colors.append(base[tie] + mat.reflectivity * envmap.cube_lookup(env.image, rf, env.filter))
    err = [np.abs(c - g[tie]).max(axis=-1) for c in colors]
    golden_first = err[0] <= err[1]
    assert np.minimum(err[0], err[1]).max() <= 1e-6  # the golden took one of the two faces
    # and the one the tie rule names (z, then y, then x), not the one rounding happened to favour
    assert np.array_equal(np.where(golden_first, top[:, 0], top[:, 1]), top.max(axis=-1))
    other = np.where(golden_first[:, None], colors[1], colors[0])
    assert np.abs(other - g[tie]).max(axis=-1).min() > 0.1  # and the other face really differs

    flipped = golden.color.astype(np.float64)
    pix = np.argwhere(cov)[tie]
    flipped[pix[:, 0], pix[:, 1]] = other
    worst = _ssim_against(golden, flipped)
    check = _pyrender_ssim(sf)
    print(f"\ncube: {int(tie.sum())} tie px, next gap {np.sort(rel_gap[~tie])[0]:.3g}, worst SSIM {worst:.5f}")
    assert check.min <= worst <= check.min + SLACK
    assert int(_cited(check.source, r"all (\d+) tie px")) == int(tie.sum())
    assert abs(float(_cited(check.source, r"scores (\d\.\d+)")) - worst) < 1e-5
