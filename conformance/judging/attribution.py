"""Failure attribution: which pipeline stage a wrong frame is wrong in, and by how much.

``attribute(test, ref, scene)`` looks at the pixels where a candidate's frame differs
from the oracle's beyond a tolerance and tests, stage by stage, hypotheses that could
explain them. Only the two frames and the scene are used: the reference frame must be a
live oracle render carrying its AOVs (``face_id``, ``bary``, ``normal``, ``uv``, ``duv``,
``lod``, ``mask``: :func:`oracle.pipeline.render`), because golden files keep only color,
depth and mask. Without AOVs only the coverage, shift and depth analyses run. The oracle
is never re-rendered with a modified scene; hypotheses are the oracle's own formulas
(texture filters, Blinn-Phong, shadow tests, ray casts) evaluated at the reference's
per-pixel surface points with one thing changed.

Stages and their hypotheses. A pixel is claimed once, in this order: the whole-image
shift, edge coverage or geometry, antialiased edges, depth, the surface stages
(interpolation, texture, shading, shadow: tried together), shared-edge ownership.

``coverage``
    a whole-image shift by up to 2 px (test vs. the reference shifted, VK-GL-CTS style);
    coverage differences confined to the reference's edges (missing / unexpected pixels,
    cracks on shared edges, a common sub-pixel displacement direction = a sample offset);
    antialiased edge pixels that differ (sample pattern, resolve); pixels on an edge
    shared by two triangles showing the other triangle (fill rule).
``geometry``
    coverage differences reaching beyond the reference's edge pixels (vertex transform,
    projection, clipping or the mesh), and depths on agreeing pixels that match no
    surface of the scene when silhouettes differ too.
``depth``
    where coverage agrees and depth differs, the test depth compared with every surface
    on the pixel's camera ray (exact ray casts of the scene): the farthest surface
    winning means an inverted depth test; depths matching no surface, a wrong depth value.
``interpolation``
    affine (screen-space) instead of perspective-correct barycentrics: the attributes
    (vertex colors, uv, normals and positions) re-evaluated with the screen-space weights
    that the reference's perspective-correct ones came from.
``texture``
    the oracle's own filter at lambda + k per pixel (k in [-2, 2] by quarters; by halves for
    anisotropic and EWA filters), the median k reported; no mipmaps (base level); other
    magnification / minification filters; other wrap modes; a flipped v axis.
``shading``
    Phong's reflection vector instead of the half vector; the falloff exponent q of
    I / r^q (fitted per pixel on 0, 0.5, ..., 4) instead of 2; the specular gate toggled;
    face normals, unnormalized normals, or another shading frequency (flat, Gouraud,
    Phong); a missing ambient, diffuse or specular term; a global intensity scale.
``shadow``
    per shadow-casting light, the visibility the test implies (fitted in [0, 1]) against
    the reference's: self-shadowing (acne) or light leaking (peter-panning).
``unattributed``
    whatever no hypothesis explains, with its numbers.

A hypothesis explains a differing pixel when it predicts the test's color within half
the color tolerance; hypotheses of the surface stages are tried together and claim
pixels greedily, the one explaining most first. Findings come back largest first, the
unattributed remainder last.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from conformance.judging import metrics
from oracle import camera as cam
from oracle import texture as tx
from oracle.interpolate import perspective_correct, perspective_correct_derivatives
from oracle.lighting import incident
from oracle.pipeline import Shadows, TextureSampler, clip_planes, detail_normal, reflection, screen_barycentric
from oracle.raster import parse_samples
from oracle.scene import DirectionalLight, Frame, Scene, Texture
from oracle.shading import ambient, diffuse, n_dot_half, specular
from oracle.shadow import ray_triangle_hits
from oracle.surface import ambient_with_occlusion, marble, wood
from oracle.transform import normal_matrix

STAGES = ("coverage", "geometry", "depth", "interpolation", "texture", "shading", "shadow", "unattributed")

#: A pixel differs when a color channel differs by more than this (linear RGB).
COLOR_TOL = 0.01
#: ... or when its depth differs by more than this, relative (the depth_rel_err checks' 1e-3).
DEPTH_TOL = 1e-3
#: Ray-triangle pairs the depth analysis may test (beyond that it subsamples pixels).
RAY_BUDGET = 50_000_000


@dataclass
class Finding:
    """One explained (or unexplained) part of a difference.

    ``stage``: one of :data:`STAGES`; ``message``: a sentence with the numbers (how many
    pixels, what fraction, by how much); ``mask``: (H, W) the pixels this finding claims;
    ``hypothesis``: a short name of what explained them (``shift``, ``lod_offset``, ...);
    ``values``: the numbers behind the message.
    """

    stage: str
    message: str
    mask: NDArray[np.bool_]
    hypothesis: str = ""
    values: dict[str, float] = field(default_factory=dict)

    @property
    def pixels(self) -> int:
        return int(np.count_nonzero(self.mask))

    def to_json(self) -> dict[str, Any]:
        """The finding without its mask, for results.jsonl."""
        return {"stage": self.stage, "hypothesis": self.hypothesis, "pixels": self.pixels,
                "message": self.message,
                "values": {k: float(v) if np.isfinite(v) else None for k, v in self.values.items()}}


def stages(findings: list[Finding]) -> list[str]:
    """The stages named, most pixels (summed over a stage's findings) first."""
    total: dict[str, int] = {}
    for f in findings:
        total[f.stage] = total.get(f.stage, 0) + f.pixels
    return sorted(total, key=lambda k: -total[k])


def primary_stage(findings: list[Finding]) -> str | None:
    """The stage claiming the most pixels (``unattributed`` when most of the difference is unexplained);
    None when nothing differs."""
    s = stages(findings)
    return s[0] if s else None


def summary(findings: list[Finding], limit: int = 3) -> str:
    """The first ``limit`` messages joined, for a one-line verdict message."""
    if not findings:
        return ""
    parts = [f.message for f in findings[:limit]]
    if len(findings) > limit:
        parts.append(f"(+{len(findings) - limit} more)")
    return "; ".join(parts)


def attribute(test: Frame, ref: Frame, scene: Scene, color_tol: float = COLOR_TOL,
              depth_tol: float = DEPTH_TOL) -> list[Finding]:
    """Which pipeline stage is wrong where ``test`` differs from ``ref`` (see the module doc).

    ``ref``: the oracle's frame of ``scene`` with its AOVs (a live
    :func:`oracle.pipeline.render`; a golden has no AOVs and gets the coverage, shift and
    depth analyses only). ``test``: the candidate's frame (color; depth and a ``mask`` AOV
    are used when present). Returns findings, largest first, ``unattributed`` last; an
    empty list when nothing differs beyond the tolerances.
    """
    if test.color.shape != ref.color.shape:
        raise ValueError(f"attribute: color shapes differ: {test.color.shape} vs {ref.color.shape}")
    if not (color_tol > 0 and depth_tol > 0):
        raise ValueError("attribute: color_tol and depth_tol must be > 0")
    return _Analysis(test, ref, scene, float(color_tol), float(depth_tol)).run()


# ============================================================================ analysis
_DIRS = {(1, 0): "+x (right)", (-1, 0): "-x (left)", (0, 1): "+y (up)", (0, -1): "-y (down)",
         (1, 1): "+x +y (up-right)", (-1, 1): "-x +y (up-left)", (1, -1): "+x -y (down-right)",
         (-1, -1): "-x -y (down-left)"}
_K3 = np.ones((3, 3), dtype=bool)
#: Sample offsets from the pixel center tried as hypotheses (window px, y up): corners and edge midpoints.
_OFFSETS = tuple((dx, dy) for dy in (-0.5, 0.0, 0.5) for dx in (-0.5, 0.0, 0.5) if dx or dy)
#: A surface hypothesis must predict the test in this share of the pixels where it predicts a change.
PRECISION = 0.8


def _unit(v: NDArray) -> NDArray:
    """Rows scaled to unit length; zero rows become +z instead of raising."""
    ln = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.where(ln > 1e-300, v / np.where(ln > 1e-300, ln, 1.0), [0.0, 0.0, 1.0])


def _face_normals(world: NDArray, vidx: NDArray) -> NDArray:
    """Unit face normals of the faces ``vidx`` (n, 3); a degenerate face gets +z, not an error."""
    p = world[vidx]
    n = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    ln = np.linalg.norm(n, axis=1, keepdims=True)
    return np.where(ln > 1e-300, n / np.where(ln > 1e-300, ln, 1.0), [0.0, 0.0, 1.0])


def _at(o: tuple[float, float]) -> str:
    return f"x + {0.5 + o[0]:g}, y + {0.5 + o[1]:g}"


def _pct(n: float, d: float) -> str:
    return f"{100.0 * n / d:.3g}%" if d else "0%"


def _direction(v: NDArray) -> str:
    a = np.arctan2(v[1], v[0])
    k = int(np.round(a / (np.pi / 4))) % 8
    steps = [(1, 0), (1, 1), (0, 1), (-1, 1), (-1, 0), (-1, -1), (0, -1), (1, -1)]
    return _DIRS[steps[k]]


def _shifted(a: NDArray, dx: int, dy: int, fill) -> tuple[NDArray, NDArray]:
    """``out[row, col] = a[row - dy, col - dx]`` and where that source exists."""
    h, w = a.shape[:2]
    out = np.full_like(a, fill)
    valid = np.zeros((h, w), dtype=bool)
    rs, rd = (slice(0, h - dy), slice(dy, h)) if dy >= 0 else (slice(-dy, h), slice(0, h + dy))
    cs, cd = (slice(0, w - dx), slice(dx, w)) if dx >= 0 else (slice(-dx, w), slice(0, w + dx))
    out[rd, cd] = a[rs, cs]
    valid[rd, cd] = True
    return out, valid


class _Analysis:
    def __init__(self, test: Frame, ref: Frame, scene: Scene, color_tol: float, depth_tol: float) -> None:
        self.scene, self.ctol, self.dtol = scene, color_tol, depth_tol
        self.t = np.asarray(test.color, dtype=np.float64)
        self.r = np.asarray(ref.color, dtype=np.float64)
        self.h, self.w = self.t.shape[:2]
        self.npx = self.h * self.w
        self.aov = ref.aovs or {}
        self.cov_r = metrics.coverage(ref)
        self.test_has_coverage = "mask" in test.aovs or test.depth is not None
        self.cov_t = metrics.coverage(test) if self.test_has_coverage else self.cov_r.copy()
        self.mask_r = np.asarray(self.aov.get("mask", self.cov_r), dtype=np.float64)
        self.mask_t = np.asarray(test.aovs["mask"], dtype=np.float64) if "mask" in test.aovs else None
        self.cdiff = np.abs(self.t - self.r).max(axis=-1)
        self.dt = None if test.depth is None else np.asarray(test.depth, dtype=np.float64)
        self.dr = None if ref.depth is None else np.asarray(ref.depth, dtype=np.float64)
        self.ddiff = np.zeros((self.h, self.w), dtype=bool)
        if self.dt is not None and self.dr is not None:
            fin = np.isfinite(self.dt) & np.isfinite(self.dr)
            with np.errstate(invalid="ignore"):
                rel = np.abs(self.dt - self.dr) / np.maximum(np.abs(self.dr), 1e-30)
            self.ddiff = fin & (rel > depth_tol)
        self.differs = (self.cov_t != self.cov_r) | (self.cdiff > color_tol) | self.ddiff
        self.ndiff = int(np.count_nonzero(self.differs))
        self.remaining = self.differs.copy()
        self.findings: list[Finding] = []
        self.kind, self.n_samples = parse_samples(scene.samples)
        fid = self.aov.get("face_id")
        self.fid = None if fid is None else np.asarray(fid, dtype=np.int64)
        self.tried: list[str] = []
        self.geometry = False
        self.depth_nomatch = np.zeros((self.h, self.w), dtype=bool)

    # ------------------------------------------------------------------ bookkeeping
    def claim(self, stage: str, hypothesis: str, mask: NDArray, message: Callable[[int], str],
              values: dict[str, float] | None = None) -> Finding | None:
        m = mask & self.remaining
        n = int(np.count_nonzero(m))
        if n == 0:
            return None
        self.remaining &= ~m
        vals = {"pixels": float(n), "fraction_of_image": n / self.npx, "fraction_of_differing": n / self.ndiff}
        vals.update(values or {})
        f = Finding(stage, f"{stage}: {message(n)}", m, hypothesis, vals)
        self.findings.append(f)
        return f

    def run(self) -> list[Finding]:
        if self.ndiff == 0:
            return []
        self._shift()
        self._coverage()
        self._partial()
        self._depth()
        self._surface()
        self._ownership()
        self._depth_rest()
        self._unattributed()
        rest = [f for f in self.findings if f.stage != "unattributed"]
        rest.sort(key=lambda f: -f.pixels)
        return rest + [f for f in self.findings if f.stage == "unattributed"]

    # ------------------------------------------------------------------ coverage: shift
    def _shift(self) -> None:
        self.tried.append("whole-image shift")
        nd = self.ndiff
        if nd < 4:
            return
        best = None
        for dy in range(-2, 3):
            for dx in range(-2, 3):
                if dx == 0 and dy == 0:
                    continue
                rs, valid = _shifted(self.r, dx, dy, 0.0)
                cs, _ = _shifted(self.cov_r, dx, dy, False)
                same_cov = (self.cov_t == cs) if self.test_has_coverage else True
                agree = valid & same_cov & (np.abs(self.t - rs).max(axis=-1) <= self.ctol)
                if self.dt is not None and self.dr is not None:
                    ds, _ = _shifted(self.dr, dx, dy, np.inf)
                    both = np.isfinite(self.dt) & np.isfinite(ds)
                    with np.errstate(invalid="ignore"):
                        off = both & (np.abs(self.dt - ds) > self.dtol * np.abs(ds))
                    agree &= ~off
                still = int(np.count_nonzero(valid & ~agree))
                explained = int(np.count_nonzero(self.differs & agree))
                dv = int(np.count_nonzero(self.differs & valid))
                if dv and explained >= 0.9 * dv and still <= max(2, 0.1 * nd):
                    if best is None or still < best[0]:
                        best = (still, dx, dy, agree | ~valid)
        if best is None:
            return
        still, dx, dy, mask = best
        xw, yw = dx, -dy  # window axes: x right, y up
        self.claim("coverage", "shift", self.differs & mask, lambda n: (
            f"the whole image is shifted by {xw:+d} px in x and {yw:+d} px in y (x right, y up): test pixel "
            f"(x, y) shows the reference's (x{-xw:+d}, y{-yw:+d}); the shift explains {n} of the {nd} differing "
            f"pixels ({_pct(n, self.npx)} of the image) and leaves {still} differing: a viewport offset or a "
            "pixel-center error"), {"shift_x": float(xw), "shift_y": float(yw), "left_after_shift": float(still)})

    # ------------------------------------------------------------------ coverage / geometry
    def _ring(self) -> NDArray:
        c = self.cov_r
        inner = c & ~ndimage.binary_erosion(c, _K3, border_value=0)  # the image border is an edge too
        outer = ndimage.binary_dilation(c, _K3) & ~c
        return inner | outer

    def _coverage(self) -> None:
        self.tried.append("coverage on edges / geometry")
        mism = self.remaining & (self.cov_t != self.cov_r)
        n_m = int(np.count_nonzero(mism))
        if n_m == 0:
            return
        ring = self._ring()
        dist = ndimage.distance_transform_edt(~ring) if ring.any() else np.full(ring.shape, np.inf)
        far = mism & (dist > 1.5)
        missing, unexpected = mism & self.cov_r, mism & ~self.cov_r
        nm, nu, nf = (int(np.count_nonzero(x)) for x in (missing, unexpected, far))
        maxd = float(dist[mism].max())
        vals = {"missing": float(nm), "unexpected": float(nu), "beyond_edges": float(nf)}
        if nf >= max(3, 0.1 * n_m):
            self.geometry = True
            reach = "the reference is empty" if not np.isfinite(maxd) else f"up to {maxd:.0f} px from them"
            self.claim("geometry", "silhouette", mism, lambda n: (
                f"silhouettes differ beyond the edge pixels: {nm} px missing and {nu} unexpected "
                f"({_pct(nm + nu, self.npx)} of the image), {nf} of them more than 1 px from any reference edge "
                f"({reach}): the surface is drawn in the wrong place or with the wrong shape (vertex "
                "transform, projection, clipping or the mesh)"), {**vals, "max_distance_px": maxd})
            return
        detail = []
        if self.fid is not None:
            interior = ndimage.binary_erosion(self.cov_r, _K3, border_value=1)  # not on the silhouette
            cracks = missing & interior & self._internal_edges()
            if cracks.any():
                nc = int(np.count_nonzero(cracks))
                detail.append(f"{nc} of the missing on edges shared by two triangles (cracks)")
        hyp, how = self._edge_direction(mism, unexpected)
        detail.append(how)
        self.claim("coverage", hyp, mism, lambda n: (
            f"{n} px differ on the reference's edges ({_pct(n, self.npx)} of the image): {nm} missing, {nu} "
            f"unexpected, all within 1 px of an edge; " + "; ".join(detail)), vals)

    def _edge_direction(self, mism: NDArray, unexpected: NDArray) -> tuple[str, str]:
        """A sample offset o moves silhouettes by -o: gained pixels on one side, lost on the other."""
        rows, cols = np.nonzero(mism)
        cov = np.pad(self.cov_r, 1)
        g = np.zeros((len(rows), 2))
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                if dr or dc:
                    g += cov[rows + 1 + dr, cols + 1 + dc][:, None] * np.array([dc, -dr], dtype=np.float64)
        ln = np.linalg.norm(g, axis=1)
        ok = ln > 0
        s = np.where(unexpected[rows, cols], 1.0, -1.0)
        v = (s[:, None] * g)[ok] / ln[ok, None]
        nu = int(np.count_nonzero(unexpected[rows, cols]))
        n = len(rows)
        if len(v):
            mean = v.mean(axis=0)
            agree = float(np.mean(v @ (mean / max(np.linalg.norm(mean), 1e-12)) > 0))
            both = min(nu, n - nu) >= 0.2 * n
            if np.linalg.norm(mean) >= 0.35 and agree >= 0.8 and both:
                return "sample_offset", (
                    f"{agree:.0%} of them fit one displacement of the sample positions toward "
                    f"{_direction(mean)} (silhouettes moved the opposite way): samples off the pixel center, "
                    "e.g. at a pixel corner")
        if nu >= 0.8 * n:
            return "edges_inclusive", ("nearly all are extra pixels on edges: the test covers samples the "
                                       "reference's fill rule excludes (edges inclusive, no top-left rule?)")
        if nu <= 0.2 * n:
            return "edges_exclusive", ("nearly all are missing pixels on edges: the test drops samples on or near "
                                       "edges (an exclusive or wrong edge test, or cracks)")
        return "edge_rule", "in no common direction: the edge function or fill rule differs"

    def _internal_edges(self, diagonal: bool = False) -> NDArray:
        """Covered pixels next to a pixel of another face (4-neighbours, or 8 with ``diagonal``)."""
        f = self.fid
        p = np.pad(f, 1, constant_values=-1)
        out = np.zeros(f.shape, dtype=bool)
        steps = [(-1, 0), (1, 0), (0, -1), (0, 1)] + ([(-1, -1), (-1, 1), (1, -1), (1, 1)] if diagonal else [])
        for dr, dc in steps:
            q = p[1 + dr:1 + dr + self.h, 1 + dc:1 + dc + self.w]
            out |= (q >= 0) & (q != f)
        return out & (f >= 0)

    def _partial(self) -> None:
        if self.n_samples <= 1:
            return
        self.tried.append("antialiased edge pixels")
        part = (self.mask_r > 0) & (self.mask_r < 1)
        if self.mask_t is not None:
            part |= (self.mask_t > 0) & (self.mask_t < 1)
        m = self.remaining & part
        if not m.any():
            return
        d = self.cdiff[m]
        extra = ""
        vals = {"max_color_error": float(d.max()), "mean_color_error": float(d.mean())}
        if self.mask_t is not None:
            dm = np.abs(self.mask_t - self.mask_r)[m]
            extra = f", coverage fraction off by up to {dm.max():.3g}"
            vals["max_mask_error"] = float(dm.max())
        self.claim("coverage", "antialiasing", m, lambda n: (
            f"{n} antialiased edge pixels (partly covered) differ ({_pct(n, self.npx)} of the image) by up to "
            f"{d.max():.3g} in color (mean {d.mean():.3g}){extra}: the sample pattern, per-sample coverage "
            "or the resolve differs"), vals)

    # ------------------------------------------------------------------ depth
    def _depth(self) -> None:
        if self.dt is None or self.dr is None:
            return
        self.tried.append("depth vs. every surface on the pixel's ray")
        m = self.remaining & self.ddiff & self.cov_t & self.cov_r
        rows, cols = np.nonzero(m)
        if not len(rows):
            return
        tris = self._world_triangles()
        if not len(tris):
            return
        stride = max(1, int(np.ceil(len(rows) * len(tris) / RAY_BUDGET)))
        rs, cs = rows[::stride], cols[::stride]
        dt = self.dt[rs, cs]
        nearest, farthest, match = self._ray_depths(rs, cs, dt, tris)
        tol = self.dtol * np.maximum(np.abs(dt), 1e-30)
        is_far = match & (np.abs(dt - farthest) <= tol) & (farthest > nearest * (1 + self.dtol))
        behind = match & (dt > nearest * (1 + self.dtol))
        none = ~match
        k_far, k_behind, k_none = (int(np.count_nonzero(x)) for x in (is_far, behind, none))
        rel = (self.dt[m] - self.dr[m]) / self.dr[m]

        def full(sel: NDArray) -> NDArray:
            out = np.zeros((self.h, self.w), dtype=bool)
            if stride == 1:
                out[rs[sel], cs[sel]] = True
            elif sel.mean() >= 0.9:  # subsampled: the majority class claims all
                out[m] = True
            return out

        sampled = "" if stride == 1 else f" (ray-cast on every {stride}th pixel)"
        # moved geometry can put a pixel's depth on another surface by chance: ask for support then
        support = max(3, 0.01 * self.ndiff) if self.geometry else 1
        if k_behind >= support:
            frac_far = k_far / k_behind
            cause = ("the depth test keeps the farthest fragment (GREATER instead of LESS, or the buffer "
                     "cleared to 0)") if frac_far >= 0.9 else "the depth test or depth precision is wrong"
            sel = behind
            self.claim("depth", "farthest_wins" if frac_far >= 0.9 else "behind_nearest", full(sel), lambda n: (
                f"{n} px where coverage agrees show a surface behind the nearest one ({_pct(n, self.npx)} of "
                f"the image; test depth greater by {np.median(rel[rel > 0]) if (rel > 0).any() else 0:.3g} "
                f"relative, median); in {frac_far:.0%} of them it is the farthest of the surfaces on the pixel's "
                f"ray{sampled}: {cause}"), {"farthest_fraction": frac_far})
        if k_none:  # decided after the surface stages (a sample offset explains these too)
            self.depth_nomatch = full(none)

    def _depth_rest(self) -> None:
        m = self.depth_nomatch & self.remaining
        if not m.any():
            return
        rows, cols = np.nonzero(m)
        tris = self._world_triangles()
        stride = max(1, int(np.ceil(8 * len(rows) * len(tris) / RAY_BUDGET)))
        rs, cs = rows[::stride], cols[::stride]
        dt = self.dt[rs, cs]
        best = (0, None)
        for o in _OFFSETS:
            _, _, match = self._ray_depths(rs, cs, dt, tris, o)
            k = int(np.count_nonzero(match))
            if k > best[0]:
                best = (k, o)
        rel = np.abs(self.dt[m] - self.dr[m]) / self.dr[m]
        sampled = "" if stride == 1 else f" (ray-cast on every {stride}th pixel)"
        k, o = best
        if o is not None and k >= 0.8 * len(rs):
            self.claim("coverage", "sample_offset", m, lambda n: (
                f"{n} px where coverage agrees have the depth of the surface at ({_at(o)}) instead of at the pixel "
                f"center (x + 0.5, y + 0.5) ({k / len(rs):.0%} of them match there{sampled}): samples are taken off "
                "the pixel center"), {"offset_x": o[0], "offset_y": o[1]})
            return
        if self.geometry:
            self.claim("geometry", "moved_surface", m, lambda n: (
                f"{n} px inside agreeing silhouettes have depths no surface of the scene has there (off by up to "
                f"{rel.max():.3g} relative): the surfaces themselves are moved or reshaped"))
        else:
            self.claim("depth", "depth_value", m, lambda n: (
                f"{n} px where coverage agrees have depth off by up to {rel.max():.3g} relative (median "
                f"{np.median(rel):.3g}), matching no surface on the pixel's ray{sampled} (nor at a half-pixel "
                "offset): the depth value is computed wrongly (interpolation, linearization or the projection's z)"))

    def _world_triangles(self) -> NDArray:
        out = []
        for mesh in self.scene.meshes:
            hom = np.concatenate([mesh.positions, np.ones((len(mesh.positions), 1))], axis=1) @ mesh.model.T
            out.append((hom[:, :3] / hom[:, 3:])[mesh.indices])
        return np.concatenate(out) if out else np.zeros((0, 3, 3))

    def _ray_depths(self, rows: NDArray, cols: NDArray, dt: NDArray, tris: NDArray,
                    offset: tuple[float, float] = (0.0, 0.0)):
        """Per pixel: the nearest and farthest eye depth of the scene's surfaces on the camera ray
        through its center (plus ``offset`` px, within near..far), and whether the test depth matches
        any of them.

        Exact watertight ray casts (:func:`oracle.shadow.ray_triangle_hits`), 8 x 8 pixel tiles
        against the triangles whose screen bounding box overlaps the tile."""
        cam = self.scene.camera
        view = cam.view()
        vp = cam.projection(self.scene.aspect) @ view
        inv = np.linalg.inv(vp)
        xw, yw = cols + 0.5 + offset[0], (self.h - 1 - rows) + 0.5 + offset[1]
        xn, yn = 2.0 * xw / self.w - 1.0, 2.0 * yw / self.h - 1.0

        def unproject(z: float) -> NDArray:
            p = np.stack([xn, yn, np.full_like(xn, z), np.ones_like(xn)], axis=-1) @ inv.T
            return p[:, :3] / p[:, 3:]

        o = unproject(1.0)  # NDC z = +1 at the near plane (DESIGN.md)
        d = unproject(-1.0) - o
        zo = o @ view[2, :3] + view[2, 3]
        zd = d @ view[2, :3]
        clip = np.concatenate([tris, np.ones(tris.shape[:2] + (1,))], axis=-1) @ vp.T  # (T, 3, 4)
        front = np.all(clip[..., 3] > 0, axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            sx = (clip[..., 0] / clip[..., 3] + 1.0) * self.w / 2.0
            sy = (clip[..., 1] / clip[..., 3] + 1.0) * self.h / 2.0
        box = np.stack([sx.min(1), sx.max(1), sy.min(1), sy.max(1)], axis=1)
        box[~front] = (-np.inf, np.inf, -np.inf, np.inf)
        n = len(rows)
        nearest, farthest = np.full(n, np.inf), np.full(n, -np.inf)
        match = np.zeros(n, dtype=bool)
        tile = (rows // 8) * (self.w // 8 + 1) + cols // 8
        for tid in np.unique(tile):
            idx = np.nonzero(tile == tid)[0]
            x0, x1, y0, y1 = xw[idx].min() - 1, xw[idx].max() + 1, yw[idx].min() - 1, yw[idx].max() + 1
            cand = np.nonzero((box[:, 1] >= x0) & (box[:, 0] <= x1) & (box[:, 3] >= y0) & (box[:, 2] <= y1))[0]
            if not len(cand):
                continue
            chunk = max(1, 2_000_000 // len(cand))
            for s in range(0, len(idx), chunk):
                sl = idx[s:s + chunk]
                hit, tt = ray_triangle_hits(o[sl], d[sl], tris[cand])
                with np.errstate(invalid="ignore"):
                    depth = -(zo[sl, None] + tt * zd[sl, None])
                ok = hit & (depth >= cam.near * (1 - 1e-9)) & (depth <= cam.far * (1 + 1e-9))
                nearest[sl] = np.where(ok, depth, np.inf).min(axis=1)
                farthest[sl] = np.where(ok, depth, -np.inf).max(axis=1)
                close = np.abs(depth - dt[sl, None]) <= self.dtol * np.maximum(np.abs(dt[sl, None]), 1e-30)
                match[sl] = np.any(ok & close, axis=1)
        return nearest, farthest, match

    # ------------------------------------------------------------------ coverage: ownership
    def _ownership(self) -> None:
        if self.fid is None:
            return
        self.tried.append("shared-edge ownership")
        cand = self.remaining & self.cov_t & self.cov_r & self._internal_edges()
        if not cand.any():
            return
        f = self.fid
        pr = np.pad(self.r, ((1, 1), (1, 1), (0, 0)))
        pf = np.pad(f, 1, constant_values=-1)
        hit = np.zeros(f.shape, dtype=bool)
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                if not (dr or dc):
                    continue
                q = pf[1 + dr:1 + dr + self.h, 1 + dc:1 + dc + self.w]
                qc = pr[1 + dr:1 + dr + self.h, 1 + dc:1 + dc + self.w]
                distinct = np.abs(qc - self.r).max(axis=-1) >= 4 * self.ctol  # the faces look different
                hit |= (q >= 0) & (q != f) & distinct & (np.abs(self.t - qc).max(axis=-1) <= 0.5 * self.ctol)
        self.claim("coverage", "shared_edge_owner", cand & hit, lambda n: (
            f"{n} px on edges shared by two triangles show the neighbouring triangle ({_pct(n, self.npx)} of "
            "the image): the fill rule gives shared-edge samples to the wrong triangle (top-left rule)"))

    # ------------------------------------------------------------------ surface stages
    def _surface(self) -> None:
        """Surface hypotheses, evaluated on every interior surface pixel not yet claimed (also the
        agreeing ones: a hypothesis predicting a change the test does not show is contradicted)."""
        if any(k not in self.aov for k in ("face_id", "bary")):
            return
        if self.kind not in ("point", "msaa"):
            return  # ssaa colors average several shading points; the AOVs hold one
        bary = np.asarray(self.aov["bary"], dtype=np.float64)
        claimed = self.differs & ~self.remaining
        dom = (self.cov_t & self.cov_r & (self.fid >= 0) & np.all(np.isfinite(bary), axis=-1) & (self.mask_r >= 1.0)
               & ~claimed & ~self.depth_nomatch)
        if self.n_samples > 1:  # a covered pixel astride an edge between triangles averages both: not modelled
            dom &= ~self._internal_edges(diagonal=True)
        if not (dom & self.remaining).any():
            return
        surf = _Surface(self.scene, self.aov, dom)
        hyps = surf.hypotheses(self.ctol)
        self.tried.extend(sorted({h.label for h in hyps}))
        rows, cols = surf.rows, surf.cols
        t, r = self.t[rows, cols], self.r[rows, cols]
        diff = self.remaining[rows, cols]
        e0 = np.abs(t - r).max(axis=-1)
        cands = []
        for h in hyps:
            p = h.predict(t, r)
            if p is None:
                continue
            err = np.abs(t - p).max(axis=-1)
            ok = diff & np.isfinite(err) & (err <= 0.5 * self.ctol)
            g = h.global_prediction(t, r) if h.global_prediction is not None else p
            change = np.isfinite(g).all(axis=1) & (np.abs(g - r).max(axis=-1) > self.ctol)
            h.applicable = int(np.count_nonzero(change | ok))
            if ok.any():
                cands.append((h, ok, err, change))
        left = np.ones(len(rows), dtype=bool)
        minimum = max(3, 0.01 * self.ndiff)
        while cands:
            scores = []
            for _h, ok, _, change in cands:
                n_ok = int(np.count_nonzero(ok & left))
                n_change = int(np.count_nonzero((change | ok) & left))
                precise = n_ok >= PRECISION * n_change
                scores.append(n_ok if (precise and n_ok >= minimum) else -1)
            i = int(np.argmax(scores))
            if scores[i] < 0:
                break
            h, ok, err, change = cands.pop(i)
            sel = ok & left
            h.precision = float(np.count_nonzero(sel)) / max(1, int(np.count_nonzero((change | ok) & left)))
            left &= ~sel
            mask = np.zeros((self.h, self.w), dtype=bool)
            mask[rows[sel], cols[sel]] = True
            self.claim(h.stage, h.name, mask, h.message(sel, e0, err, surf), {**h.values(sel),
                                                                               "precision": h.precision})

    def _unattributed(self) -> None:
        m = self.remaining
        if not m.any():
            return
        d = self.cdiff[m]
        parts = [f"max color error {d.max():.3g}, mean {d.mean():.3g}"]
        if self.ddiff[m].any():
            rel = np.abs(self.dt[m & self.ddiff] - self.dr[m & self.ddiff]) / self.dr[m & self.ddiff]
            parts.append(f"depth off by up to {rel.max():.3g} relative in {int(np.count_nonzero(m & self.ddiff))} px")
        bg = int(np.count_nonzero(m & ~self.cov_r & ~self.cov_t))
        if bg:
            parts.append(f"{bg} of them background pixels")
        if "face_id" not in self.aov:
            parts.append("the reference has no AOVs (a golden?), so only coverage, shift and depth were analysed")
        elif self.kind == "ssaa":
            parts.append("surface hypotheses are not tried on supersampled scenes")
        after = " (downstream of the geometry difference?)" if self.geometry else ""
        tried = ", ".join(self.tried) or "none"
        self.claim("unattributed", "", m, lambda n: (
            f"{n} px ({_pct(n, self.npx)} of the image, {_pct(n, self.ndiff)} of the differing pixels) differ "
            f"with no hypothesis explaining them{after}: {'; '.join(parts)}; tried: {tried}"),
            {"max_color_error": float(d.max()), "mean_color_error": float(d.mean())})


# ============================================================================ surface model
@dataclass(frozen=True)
class _Knobs:
    """One change to the reference's surface evaluation (the default changes nothing)."""

    affine: bool = False
    offset: tuple[float, float] = (0.0, 0.0)  # sample position off the pixel center, window px
    lod_offset: float = 0.0
    texture: str = ""  # a texture variant: "no_mipmaps", "mag:<f>", "min:<f>", "wrap:<w>", "v_flip"
    spec: str = "half"  # "reflect": Phong's r . v
    falloff: float = 2.0
    gate: bool | None = None
    normals: str = "interpolated"  # "face", "unnormalized"
    frequency: str = ""  # "flat", "gouraud", "phong": override the material's
    terms: str = "ads"


@dataclass
class _Hypothesis:
    stage: str
    name: str
    label: str
    text: str
    predict_fn: Callable[[NDArray, NDArray], NDArray | None]
    extra: Callable[[NDArray], dict[str, float]] | None = None
    message_fn: Callable[..., str] | None = None
    #: For families fitted per pixel: the prediction of the single best global value (for precision).
    global_prediction: Callable[[NDArray, NDArray], NDArray] | None = None
    applicable: int = 0
    precision: float = 1.0

    def predict(self, t: NDArray, r: NDArray) -> NDArray | None:
        return self.predict_fn(t, r)

    def values(self, sel: NDArray) -> dict[str, float]:
        return self.extra(sel) if self.extra else {}

    def message(self, sel: NDArray, e0: NDArray, err: NDArray, surf: _Surface) -> Callable[[int], str]:
        if self.message_fn is not None:
            return lambda n: self.message_fn(n, sel, e0, err, surf)
        def msg(n: int) -> str:
            return (f"{self.text} explains {n} px ({self.precision:.0%} of the pixels where it predicts a visible "
                    f"change; mean color error {e0[sel].mean():.3g} -> {err[sel].mean():.2g})")
        return msg


class _Surface:
    """The reference's surface points at the analysed pixels, and the oracle's formulas on them."""

    def __init__(self, scene: Scene, aov: dict, dom: NDArray) -> None:
        self.scene = scene
        self.rows, self.cols = np.nonzero(dom)
        n = len(self.rows)
        fid = np.asarray(aov["face_id"])[self.rows, self.cols].astype(np.int64)
        offsets = np.cumsum([0] + [len(m.indices) for m in scene.meshes])
        self.mesh = np.searchsorted(offsets, fid, side="right") - 1
        self.face = fid - offsets[self.mesh]
        self.bary = np.asarray(aov["bary"], dtype=np.float64)[self.rows, self.cols]
        self.uv = aov["uv"][self.rows, self.cols] if "uv" in aov else np.full((n, 2), np.nan)
        self.duv = aov["duv"][self.rows, self.cols] if "duv" in aov else np.full((n, 4), np.nan)
        h, w = scene.height, scene.width
        self.xy = np.stack([self.cols + 0.5, (h - 1 - self.rows) + 0.5], axis=-1)
        view = scene.camera.view()
        proj = scene.camera.projection(scene.aspect)
        self.md = []
        planes = clip_planes(scene)  # the planes oracle.pipeline clips against
        for mesh in scene.meshes:
            hom = np.concatenate([mesh.positions, np.ones((len(mesh.positions), 1))], axis=1)
            world4 = hom @ mesh.model.T
            clip = world4 @ view.T @ proj.T
            if mesh.normals is not None:
                nrm = mesh.normals
            else:  # the seed's normalized sum of face normals (as oracle.shading.vertex_normals), zero-safe
                fn = np.cross(*(mesh.positions[mesh.indices[:, k]] - mesh.positions[mesh.indices[:, 0]]
                                for k in (1, 2)))
                ln = np.linalg.norm(fn, axis=1, keepdims=True)
                fn = np.where(ln > 0, fn / np.where(ln > 0, ln, 1.0), 0.0)
                nrm = np.zeros_like(mesh.positions)
                for k in range(3):
                    np.add.at(nrm, mesh.indices[:, k], fn)
            with np.errstate(divide="ignore", invalid="ignore"):
                ndc = clip[:, :2] / clip[:, 3:]
            screen = np.stack([(ndc[:, 0] + 1) * w / 2, (ndc[:, 1] + 1) * h / 2], axis=-1)
            d = np.stack([clip[mesh.indices] @ pl for pl in planes], axis=-1)  # (F, 3, planes)
            self.md.append({"world": world4[:, :3] / world4[:, 3:], "w": clip[:, 3], "screen": screen,
                            "clip": clip, "planes": planes, "clipped": ~np.all(d >= 0, axis=(1, 2)),
                            "normals": _unit(nrm @ normal_matrix(mesh.model).T)})
        self.sampler = TextureSampler([])
        self._variants: dict[tuple[int, str], Texture] = {}
        self._shadows: Shadows | None | bool = False
        self._cache: dict[_Knobs, dict[str, Any]] = {}
        self._vis: dict[Any, NDArray] = {}
        self._rasters: dict[Any, dict[str, NDArray]] = {}

    # ----------------------------------------------------------------- helpers
    def shadows(self) -> Shadows | None:
        if self._shadows is False:
            if any(light.shadow is not None for light in self.scene.lights):
                tris = [md["world"][m.indices] for md, m in zip(self.md, self.scene.meshes, strict=True)]
                self._shadows = Shadows(self.scene, np.concatenate(tris), [])
            else:
                self._shadows = None
        return self._shadows

    def variant(self, tex: Texture, name: str) -> Texture:
        key = (id(tex), name)
        if key not in self._variants:
            if name == "no_mipmaps":
                base = "nearest" if tex.min_filter.startswith("nearest") else "linear"
                self._variants[key] = dataclasses.replace(tex, min_filter=base)
            else:
                field_name, value = name.split(":")
                self._variants[key] = dataclasses.replace(tex, **{f"{field_name}_filter" if field_name in (
                    "mag", "min") else field_name: value})
        return self._variants[key]

    def materials(self) -> list:
        return [m.material for m in self.scene.meshes]

    # ----------------------------------------------------------------- evaluation
    def evaluate(self, k: _Knobs) -> dict[str, Any]:
        """Colors (n, 3) under knobs k (NaN where they do not apply), and per-light parts."""
        if k in self._cache:
            return self._cache[k]
        n = len(self.rows)
        color = np.full((n, 3), np.nan)
        nl = len(self.scene.lights)
        terms = [np.full((n, 3), np.nan) for _ in range(nl)]
        vis = [np.ones(n) for _ in range(nl)]
        for m, mesh in enumerate(self.scene.meshes):
            sel = np.nonzero(self.mesh == m)[0]
            if len(sel):
                self._eval_mesh(m, mesh, sel, k, color, terms, vis)
        out = {"color": color, "terms": terms, "vis": vis}
        self._cache[k] = out
        return out

    def _raster(self, m: int, sel: NDArray, offset: tuple[float, float]) -> dict[str, NDArray]:
        """The raster triangle each pixel's sample falls in, as oracle.pipeline builds it: the source
        face, or for a face crossing the near plane or the guard band the piece of its clipped fan
        (:func:`oracle.camera.clip_triangle`) holding the sample. ``tri`` (n, 3, 2) window positions,
        ``w`` (n, 3) clip w, ``W`` (n, 3, 3) raster vertices as weights of the source vertices,
        ``lam`` (n, 3) screen barycentrics of the sample (pixel center + offset); NaN where none."""
        key = (m, offset)
        if key in self._rasters:
            return self._rasters[key]
        mesh, md = self.scene.meshes[m], self.md[m]
        vidx = mesh.indices[self.face[sel]]
        n = len(sel)
        tri, w = md["screen"][vidx].copy(), md["w"][vidx].copy()
        wts = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
        p = self.xy[sel] + np.asarray(offset)
        clipped = md["clipped"][self.face[sel]]
        size = np.array([self.scene.width, self.scene.height], dtype=np.float64)
        for f in np.unique(self.face[sel][clipped]):
            idx = np.nonzero(clipped & (self.face[sel] == f))[0]
            fan = cam.clip_triangle(md["clip"][mesh.indices[f]], md["planes"])
            tri[idx], w[idx] = np.nan, np.nan
            best = np.full(len(idx), -np.inf)
            for c, wt in fan:
                sxy = (c[:, :2] / c[:, 3:] + 1.0) * size / 2.0
                lo = screen_barycentric(p[idx], np.broadcast_to(sxy, (len(idx), 3, 2))).min(axis=1)
                take = lo > best
                best[take] = lo[take]
                tri[idx[take]], w[idx[take]], wts[idx[take]] = sxy, c[:, 3], wt
        lam = np.full((n, 3), np.nan)
        good = np.all(np.isfinite(tri), axis=(1, 2)) & np.all(w > 0, axis=1)
        if good.any():
            lam[good] = screen_barycentric(p[good], tri[good])
        out = {"tri": tri, "w": w, "W": wts, "lam": lam}
        self._rasters[key] = out
        return out

    def _weights(self, m: int, sel: NDArray, k: _Knobs) -> tuple[NDArray, dict | None]:
        """Weights on the source face's vertices under the knobs, and the raster data (with the w
        to interpolate uv by) when the reference's own uv AOVs do not apply."""
        b = self.bary[sel]
        if not k.affine and k.offset == (0.0, 0.0):
            return b, None
        ras = dict(self._raster(m, sel, k.offset))
        lam = ras["lam"]
        ok = np.all(np.isfinite(lam), axis=1)
        if k.affine:  # the divide by w skipped: screen-space weights on the raster triangle
            ras["w_interp"] = np.ones_like(ras["w"])
            return np.einsum("nk,nki->ni", lam, ras["W"]), ras
        beta = np.full_like(lam, np.nan)
        if ok.any():
            beta[ok] = perspective_correct(lam[ok], ras["w"][ok])
        ras["w_interp"] = ras["w"]
        return np.einsum("nk,nki->ni", beta, ras["W"]), ras

    def _uv(self, mesh, sel: NDArray, ras: dict | None) -> tuple[NDArray, NDArray]:
        uv, duv = self.uv[sel], self.duv[sel]
        if ras is None or mesh.uvs is None:
            return uv, duv
        vidx = mesh.indices[self.face[sel]]
        lam = ras["lam"]
        ok = np.all(np.isfinite(lam), axis=1)
        uv, duv = np.full_like(uv, np.nan), np.full_like(duv, np.nan)
        if ok.any():
            uv_r = np.einsum("nki,nij->nkj", ras["W"][ok], mesh.uvs[vidx[ok]])
            f, ddx, ddy = perspective_correct_derivatives(lam[ok], ras["tri"][ok], ras["w_interp"][ok], uv_r)
            uv[ok], duv[ok] = f, np.concatenate([ddx, ddy], axis=1)
        return uv, duv

    def _texcolor(self, tex: Texture, uv: NDArray, duv: NDArray, k: _Knobs) -> NDArray:
        out = np.full((len(uv), 3), np.nan)
        ok = np.all(np.isfinite(uv), axis=1) & np.all(np.isfinite(duv), axis=1)
        if not ok.any():
            return out
        uv, duv = uv[ok], duv[ok]
        if k.texture == "v_flip":
            uv = uv * np.array([1.0, -1.0]) + np.array([0.0, 1.0])
            duv = duv * np.array([1.0, -1.0, 1.0, -1.0])
        elif k.texture:
            tex = self.variant(tex, k.texture)
        s = 2.0 ** k.lod_offset
        out[ok] = self.sampler.sample(tex, uv, duv[:, :2] * s, duv[:, 2:] * s)
        return out

    def _detail(self, mesh, md: dict, vidx: NDArray, uv: NDArray, n: NDArray) -> NDArray:
        """Bump or normal mapping, exactly as the oracle does it (:func:`oracle.pipeline.detail_normal`)."""
        return detail_normal(mesh, md["world"], vidx, uv, n)

    def _reflection(self, mat, pos: NDArray, n: NDArray) -> NDArray:
        """The environment term, exactly as the oracle does it (:func:`oracle.pipeline.reflection`)."""
        return reflection(self.scene, mat, pos, n)

    def _eval_mesh(self, m: int, mesh, sel: NDArray, k: _Knobs, color, terms, vis) -> None:
        mat = mesh.material
        md = self.md[m]
        vidx = mesh.indices[self.face[sel]]
        b, ras = self._weights(m, sel, k)
        bad = ~np.all(np.isfinite(b), axis=1)
        b = np.where(bad[:, None], 1.0 / 3.0, b)
        uv, duv = self._uv(mesh, sel, ras) if mat.needs_uvs else (None, None)
        texcolor = self._texcolor(mat.texture, uv, duv, k) if mat.texture is not None else None
        pos = np.einsum("ni,nik->nk", b, md["world"][vidx])
        raw = np.einsum("ni,nik->nk", b, md["normals"][vidx])
        n_i = _unit(raw)
        if mat.kind == "unlit":
            c = np.broadcast_to(mat.color, (len(sel), 3))
            c = c * texcolor if texcolor is not None else c.copy()
            if mat.environment is not None:
                c = c + self._reflection(mat, pos, n_i)
        elif mat.kind == "vertex_color":
            c = np.einsum("ni,nik->nk", b, mesh.colors[vidx])
        else:
            kd = mat.kd if texcolor is None else mat.kd * texcolor
            freq = k.frequency or mat.shading
            res = None
            if freq == "flat":
                res = self._shade(mat, md["world"][vidx].mean(axis=1), _face_normals(md["world"], vidx), kd, k, None,
                                  (m, "flat"))
            elif freq == "gouraud":
                allv = self._shade(mat, md["world"], md["normals"], mat.kd, k, None, (m, "vertices"))
                c = np.einsum("ni,nik->nk", b, allv["color"][vidx])
            else:
                nrm = _face_normals(md["world"], vidx) if k.normals == "face" else (
                    raw if k.normals == "unnormalized" else n_i)
                if (mat.bump is not None or mat.normal_map is not None) and uv is not None:
                    nrm = self._detail(mesh, md, vidx, np.where(np.isfinite(uv), uv, 0.0), nrm)
                if mat.solid is not None:
                    f = marble if mat.solid == "marble" else wood
                    tt = f(pos * mat.solid_scale)[..., None]
                    kd = kd * (mat.solid_colors[0] + tt * (mat.solid_colors[1] - mat.solid_colors[0]))
                occ = None
                if mat.ao is not None and uv is not None:
                    occ = tx.sample_bilinear(mat.ao.image[..., 0], np.nan_to_num(uv[:, 0]), np.nan_to_num(uv[:, 1]),
                                             mat.ao.wrap)
                res = self._shade(mat, pos, nrm, kd, k, occ, (m, "pixels", k.affine))
                if mat.environment is not None:
                    res["color"] = res["color"] + self._reflection(mat, pos, nrm)
            if res is not None:
                c = res["color"]
                for j in range(len(terms)):
                    terms[j][sel] = res["terms"][j]
                    if res["vis"][j] is not None:
                        vis[j][sel] = res["vis"][j]
        c = np.array(c, dtype=np.float64)
        c[bad] = np.nan
        if uv is not None and mat.texture is not None:
            c[~np.all(np.isfinite(uv), axis=1)] = np.nan
        color[sel] = c

    def _shade(self, mat, pos: NDArray, n: NDArray, kd, k: _Knobs, occ: NDArray | None, vis_key) -> dict[str, Any]:
        """The seed's Blinn-Phong (as oracle.pipeline), with the knobs' one change; light visibility
        is the oracle's own shadow test at the shading points, computed once per ``vis_key`` (the
        sample-offset knobs, which move points by half a pixel, keep the reference's visibility:
        exact ray-traced shadows cost a ray cast per point and triangle)."""
        npt = len(pos)
        out = np.zeros((npt, 3))
        if "a" in k.terms:
            out += ambient(mat.ka, self.scene.ambient) if occ is None else ambient_with_occlusion(
                mat.ka, self.scene.ambient, occ)
        v = self.scene.camera.eye - pos
        v = v / np.maximum(np.linalg.norm(v, axis=1, keepdims=True), 1e-300)
        gate = mat.specular_gate if k.gate is None else k.gate
        terms, vis = [], []
        shadows = self.shadows()
        for j, light in enumerate(self.scene.lights):
            l, e = incident(light, pos)
            if k.falloff != 2.0 and not isinstance(light, DirectionalLight):
                r2 = np.sum((light.position - pos) ** 2, axis=-1)
                e = e * (r2 ** (1.0 - k.falloff / 2.0))[:, None]
            ndl = np.sum(n * l, axis=-1)
            if k.spec == "half":
                s = n_dot_half(n, v, l)
            else:
                s = np.sum((2.0 * ndl[:, None] * n - l) * v, axis=-1)
            term = np.zeros((npt, 3))
            if "d" in k.terms:
                term += diffuse(kd, e, 1.0, ndl)
            if "s" in k.terms:
                term += specular(mat.ks, e, 1.0, s, mat.shininess, ndl if gate else None)
            vj = None
            if shadows is not None and light.shadow is not None:
                vk = (j, vis_key)
                if vk not in self._vis:
                    self._vis[vk] = shadows.visibility(j, light, pos)
                vj = self._vis[vk]
            terms.append(term)
            vis.append(vj)
            out = out + (term if vj is None else term * vj[:, None])
        return {"color": out, "terms": terms, "vis": vis}

    # ----------------------------------------------------------------- hypotheses
    def hypotheses(self, ctol: float) -> list[_Hypothesis]:
        scene = self.scene
        mats = self.materials()
        present = {int(m) for m in np.unique(self.mesh)}
        used = [mats[m] for m in present]
        lit = [m for m in used if m.kind == "blinn_phong"]
        textured = [m.texture for m in used if m.texture is not None]
        hyps: list[_Hypothesis] = []
        base = _Knobs()

        def delta(k: _Knobs) -> Callable[[NDArray, NDArray], NDArray | None]:
            def pred(t: NDArray, r: NDArray) -> NDArray | None:
                e0, e1 = self.evaluate(base)["color"], self.evaluate(k)["color"]
                p = r + (e1 - e0)
                return p if np.isfinite(p).any() else None
            return pred

        def add(stage: str, name: str, label: str, text: str, k: _Knobs) -> None:
            hyps.append(_Hypothesis(stage, name, label, text, delta(k)))

        for o in _OFFSETS:
            add("coverage", "sample_offset", "sample position", f"samples at ({_at(o)}) instead of the pixel "
                "center (x + 0.5, y + 0.5): the reference's surfaces evaluated there", _Knobs(offset=o))
        if scene.camera.kind == "perspective":
            add("interpolation", "affine", "affine interpolation",
                "affine (screen-space) interpolation of the vertex attributes instead of perspective-correct",
                _Knobs(affine=True))
        if textured:
            if any(t.mipmapped for t in textured):  # before lod_offset: the more specific name wins a tie
                add("texture", "no_mipmaps", "texture filters", "the base level without mipmaps (min filter "
                    "linear / nearest)", _Knobs(texture="no_mipmaps"))
            hyps.append(self._lod_hypothesis(ctol))
            add("texture", "v_flip", "texture filters", "the texture's v axis flipped (origin at the top-left)",
                _Knobs(texture="v_flip"))
            mags = {t.mag_filter for t in textured}
            for f in ("nearest", "linear", "bicubic"):
                if mags != {f}:
                    add("texture", f"mag_{f}", "texture filters", f"magnification filter {f}",
                        _Knobs(texture=f"mag:{f}"))
            mins = {t.min_filter for t in textured}
            for f in ("nearest", "linear", "nearest_mipmap_nearest", "linear_mipmap_nearest",
                      "nearest_mipmap_linear", "linear_mipmap_linear"):
                if mins != {f}:
                    add("texture", f"min_{f}", "texture filters", f"minification filter {f}",
                        _Knobs(texture=f"min:{f}"))
            wraps = {t.wrap for t in textured}
            for wmode in ("repeat", "clamp_to_edge", "mirrored_repeat", "clamp_to_border"):
                if wraps != {wmode}:
                    add("texture", f"wrap_{wmode}", "texture wrap modes", f"wrap mode {wmode}",
                        _Knobs(texture=f"wrap:{wmode}"))
        if lit and scene.lights:
            add("shading", "phong_reflection", "specular lobe",
                "Phong's reflection vector (r . v)^p instead of Blinn-Phong's half vector (n . h)^p",
                _Knobs(spec="reflect"))
            if any(not isinstance(light, DirectionalLight) for light in scene.lights):
                hyps.append(self._falloff_hypothesis(ctol))
            gates = {m.specular_gate for m in lit}
            for g in (True, False):
                if gates != {g}:
                    add("shading", f"gate_{g}".lower(), "specular gate",
                        "the specular term " + ("gated by n . l > 0" if g else "not gated by n . l > 0 although the "
                                                "material asks for the gate"), _Knobs(gate=g))
            freqs = {m.shading for m in lit}
            if "phong" in freqs:
                add("shading", "face_normals", "normals", "per-pixel lighting with the face's normal instead of the "
                    "interpolated vertex normals (flat normals)", _Knobs(normals="face"))
                add("shading", "unnormalized_normals", "normals", "interpolated normals not renormalized",
                    _Knobs(normals="unnormalized"))
            for f in ("flat", "gouraud", "phong"):
                if freqs != {f} and not (f == "gouraud" and any(m.texture is not None for m in lit)):
                    add("shading", f"frequency_{f}", "shading frequency", f"{f} shading instead of the material's "
                        f"{'/'.join(sorted(freqs))}", _Knobs(frequency=f))
            for term, what in (("a", "ambient"), ("d", "diffuse"), ("s", "specular")):
                add("shading", f"missing_{what}", "missing terms", f"the {what} term missing",
                    _Knobs(terms="ads".replace(term, "")))
            hyps.append(self._scale_hypothesis())
            for j, light in enumerate(scene.lights):
                if light.shadow is not None:
                    hyps.append(self._shadow_hypothesis(j, light, ctol))
        return hyps

    def _family(self, stage: str, name: str, label: str, grid: list[float], knob: Callable[[float], _Knobs],
                ctol: float, value_name: str, describe: Callable[..., str]) -> _Hypothesis:
        """A one-parameter family fitted per pixel on ``grid``; its precision is judged with the
        single value most of the explained pixels chose (a global bug has one value)."""
        state: dict[str, Any] = {}

        def pred(t: NDArray, r: NDArray) -> NDArray | None:
            e0 = self.evaluate(_Knobs())["color"]
            preds = {v: r + (self.evaluate(knob(v))["color"] - e0) for v in grid}
            best = np.full_like(r, np.nan)
            best_err = np.full(len(r), np.inf)
            best_v = np.full(len(r), np.nan)
            for v, p in preds.items():
                err = np.abs(t - p).max(axis=-1)
                better = np.isfinite(err) & (err < best_err - 1e-12)
                best[better], best_err[better], best_v[better] = p[better], err[better], v
            fit = (best_err <= 0.5 * ctol) & (np.abs(t - r).max(axis=-1) > ctol)
            if not fit.any():
                return None
            g = float(np.median(best_v[fit]))
            g = min(grid, key=lambda v: abs(v - g))
            state.update(v=best_v, global_prediction=preds[g])
            return best

        def message(n: int, sel: NDArray, e0: NDArray, err: NDArray, surf: _Surface) -> str:
            return describe(n, state["v"][sel], e0[sel].mean(), err[sel].mean(), h.precision)

        h = _Hypothesis(stage, name, label, "", pred, lambda sel: {value_name: float(np.median(state["v"][sel]))},
                        message, global_prediction=lambda t, r: state["global_prediction"])
        return h

    def _lod_hypothesis(self, ctol: float) -> _Hypothesis:
        textured = int(np.count_nonzero([self.scene.meshes[m].material.texture is not None for m in self.mesh]))

        def describe(n: int, k: NDArray, e0: float, e1: float, precision: float) -> str:
            med = float(np.median(k))
            way = "too coarse (a blurrier level)" if med > 0 else "too fine (a sharper level)"
            spread = float(np.mean(np.abs(k - med) <= 0.25))
            return (f"level of detail about {med:+.3g} {way} in {n} px ({_pct(n, textured)} of the {textured} textured "
                    f"pixels; {spread:.0%} of them within 1/4 of that): the test matches the oracle's own filter at "
                    f"lambda {med:+.3g} (mean color error {e0:.3g} -> {e1:.2g}; {precision:.0%} of the pixels where "
                    "that offset changes the color)")

        costly = any(self.scene.meshes[m].material.texture.min_filter in ("anisotropic", "ewa")
                     for m in np.unique(self.mesh) if self.scene.meshes[m].material.texture is not None)
        step = 2 if costly else 1  # anisotropic and EWA lookups are slow: half-level steps for them
        grid = [x / 4.0 for x in range(-8, 9, step) if x != 0]
        return self._family("texture", "lod_offset", "level-of-detail offset", grid,
                            lambda k: _Knobs(lod_offset=k), ctol, "lod_offset", describe)

    def _falloff_hypothesis(self, ctol: float) -> _Hypothesis:
        """The falloff exponent q of I / r^q, fitted per pixel on a grid (the reference's is 2)."""
        def describe(n: int, q: NDArray, e0: float, e1: float, precision: float) -> str:
            med = float(np.median(q))
            what = ("no distance falloff (I instead of I / r^2)" if med == 0
                    else f"falloff I / r^{med:g} instead of I / r^2")
            same = float(np.mean(q == med))
            return (f"{what}: the exponent fitted per pixel is {med:g} in {same:.0%} of the {n} px it explains "
                    f"({precision:.0%} of the pixels where that exponent changes the color; mean color error "
                    f"{e0:.3g} -> {e1:.2g})")

        grid = [x / 2.0 for x in range(0, 9) if x != 4]
        return self._family("shading", "falloff", "light falloff exponent", grid, lambda q: _Knobs(falloff=q), ctol,
                            "falloff_exponent", describe)

    def _scale_hypothesis(self) -> _Hypothesis:
        state: dict[str, float] = {}

        def pred(t: NDArray, r: NDArray) -> NDArray | None:
            den = float(np.sum(r * r))
            if den <= 0:
                return None
            s = float(np.sum(t * r)) / den
            state["s"] = s
            return None if abs(s - 1.0) < 0.02 else s * r

        def message(n: int, sel: NDArray, e0: NDArray, err: NDArray, surf: _Surface) -> str:
            return (f"the test is {state['s']:.3g} x the reference in {n} px ({h.precision:.0%} of the pixels where "
                    f"that changes the color): a light intensity, exposure or color-scale error "
                    f"(mean color error {e0[sel].mean():.3g} -> {err[sel].mean():.2g})")

        h = _Hypothesis("shading", "scale", "global scale", "", pred, lambda sel: {"scale": state["s"]}, message)
        return h

    def _shadow_hypothesis(self, j: int, light, ctol: float) -> _Hypothesis:
        state: dict[str, NDArray] = {}

        def pred(t: NDArray, r: NDArray) -> NDArray | None:
            ev = self.evaluate(_Knobs())
            term, vis = ev["terms"][j], ev["vis"][j]
            tt = np.sum(term * term, axis=-1)
            ok = np.all(np.isfinite(term), axis=1) & (np.abs(term).max(axis=-1) > ctol)
            alpha = np.full(len(r), np.nan)
            alpha[ok] = np.clip(vis[ok] + np.sum((t - r)[ok] * term[ok], axis=-1) / tt[ok], 0.0, 1.0)
            q = light.shadow.pcf ** 2 if light.shadow.method == "map" else 1  # PCF: multiples of 1 / pcf^2
            hard = np.abs(alpha * q - np.round(alpha * q)) <= 0.05
            changed = ok & hard & (np.abs(alpha - vis) > 0.05)
            state["alpha"], state["vis"] = alpha, vis
            p = np.full_like(r, np.nan)
            p[changed] = r[changed] + (alpha - vis)[changed, None] * term[changed]
            return p if changed.any() else None

        def message(n: int, sel: NDArray, e0: NDArray, err: NDArray, surf: _Surface) -> str:
            a, v = state["alpha"][sel], state["vis"][sel]
            darker, lighter = int(np.count_nonzero(a < v)), int(np.count_nonzero(a > v))
            if darker >= 0.8 * n:
                why = "the surface shadows itself (shadow acne: a missing or too small depth bias?)"
            elif lighter >= 0.8 * n:
                why = "light leaks into the shadow (too large a bias, peter-panning, or a missing shadow test)"
            else:
                why = "the shadow test decides differently"
            dom = int(np.count_nonzero(np.isfinite(state["alpha"])))
            return (f"light {j} ({type(light).__name__}, shadow {light.shadow.method}): {darker} px are shadowed in "
                    f"the test but lit in the reference and {lighter} px lit but shadowed ({_pct(n, dom)} of the "
                    f"{dom} surface pixels it lights): {why}")

        return _Hypothesis("shadow", f"shadow_{j}", "shadow visibility", "", pred,
                           lambda sel: {"light": float(j)}, message)
