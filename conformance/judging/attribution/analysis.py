"""The analysis behind :func:`conformance.judging.attribution.attribute`: differing pixels
claimed stage by stage (see the package docstring for the order and the hypotheses)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from conformance.judging import metrics
from conformance.judging.attribution.findings import STAGES, Finding
from conformance.judging.attribution.support import support
from conformance.judging.attribution.surface import OFFSETS, SurfaceModel, at, pct
from oracle.pipeline import Variants, registry, render, setup, world_triangles
from oracle.raster import parse_samples
from oracle.scene import Frame, Scene
from oracle.shadow import ray_triangle_hits

#: Ray-triangle pairs the depth analysis may test (beyond that it subsamples pixels).
RAY_BUDGET = 50_000_000

_DIRS = {(1, 0): "+x (right)", (-1, 0): "-x (left)", (0, 1): "+y (up)", (0, -1): "-y (down)",
         (1, 1): "+x +y (up-right)", (-1, 1): "-x +y (up-left)", (1, -1): "+x -y (down-right)",
         (-1, -1): "-x -y (down-left)"}
_K3 = np.ones((3, 3), dtype=bool)
#: A surface hypothesis must predict the test in this share of the pixels where it predicts a change.
PRECISION = 0.8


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
    """One attribution: the differing pixels of ``test`` against ``ref``, claimed by the
    analyses of :meth:`run` in order; each claim is a :class:`Finding`."""

    def __init__(self, test: Frame, ref: Frame, scene: Scene, color_tol: float, depth_tol: float,
                 conv=None) -> None:
        self.scene, self.ctol, self.dtol, self.conv = scene, color_tol, depth_tol, conv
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
        self._renders: dict[Variants, Frame] = {}
        self.output_choice: dict | None = None
        self.ref_passes = list(ref.passes or [])
        self.output_text = self.output_name = ""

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
        self._undecided()
        self._shift()
        self._output()
        self._raster_variants()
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

    def variant_frame(self, choice: dict) -> Frame:
        """The oracle's render of the scene with ``choice`` (cached for this analysis)."""
        v = Variants(choice)
        if v not in self._renders:
            self._renders[v] = render(self.scene, variants=v)
        return self._renders[v]

    def _undecided(self) -> None:
        """Differing pixels the declared vertex precision leaves undecided (:mod:`.support`):
        no stage is claimed there; they are reported as unattributed with the bound."""
        sup = support(self.scene, self.conv)
        if not (self.remaining & sup.undecided).any():
            return
        # a variant rendered whole that reproduces these pixels exactly is still named
        self._raster_variants(sup.undecided, (("depth", "farthest_wins", "the depth test keeps the farthest "
                                               "fragment (GREATER instead of LESS)", {"depth.test": "greater"}),))
        m = self.remaining & sup.undecided
        if not m.any():
            return
        self.remaining &= ~m
        d = self.cdiff[m]
        self.findings.append(Finding("unattributed", (
            f"unattributed: {int(m.sum())} differing px ({pct(int(m.sum()), self.npx)} of the image; max color "
            f"error {d.max():.3g}) are not decided by the declared vertex precision: {sup.note}"),
            m, "vertex_precision", {"pixels": float(m.sum()), "max_color_error": float(d.max())}))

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
            f"pixels ({pct(n, self.npx)} of the image) and leaves {still} differing: a viewport offset or a "
            "pixel-center error"), {"shift_x": float(xw), "shift_y": float(yw), "left_after_shift": float(still)})

    # ------------------------------------------------------------------ output encoding
    def _output(self) -> None:
        """An encoding of the whole frame (``output.encoding`` / ``output.quantize`` variants,
        applied to the reference's colors as the pipeline's last stage applies them): it must
        predict the test within half the tolerance on at least :data:`PRECISION` of the
        pixels where it changes the color."""
        self.tried.append("output encoding")
        reg = registry()
        enc, quant = reg["output.encoding"], reg["output.quantize"]
        cands = {"srgb": ("sRGB-encoded output (the linear colors passed through the sRGB transfer function)",
                          lambda r: enc["srgb"].fn(r)),
                 "gamma": ("gamma-encoded output (c^(1/2.2))", lambda r: enc["gamma"].fn(r, param=2.2)),
                 "unorm8": ("8-bit output (colors quantized to multiples of 1/255)", lambda r: quant["unorm8"].fn(r)),
                 "srgb8": ("sRGB-encoded 8-bit output", lambda r: quant["unorm8"].fn(enc["srgb"].fn(r)))}
        best = None
        for name, (text, f) in cands.items():
            p = f(self.r)
            moved = np.abs(p - self.r).max(axis=-1)
            # an encoding explains only a color difference: pixels it leaves alone are not its
            ok = self.remaining & (np.abs(self.t - p).max(axis=-1) <= 0.5 * self.ctol) & (moved > 0.5 * self.ctol)
            change = (moved > self.ctol) | ok
            n_ok = int(np.count_nonzero(ok))
            if n_ok >= max(3, 0.5 * self.ndiff) and n_ok >= PRECISION * np.count_nonzero(change):
                if best is None or n_ok > best[0]:
                    best = (n_ok, name, text, ok)
        if best is None:
            return
        _, name, text, ok = best
        self.output_choice = {"srgb": {"output.encoding": "srgb"}, "gamma": {"output.encoding": "gamma"},
                              "unorm8": {"output.quantize": "unorm8"},
                              "srgb8": {"output.encoding": "srgb", "output.quantize": "unorm8"}}[name]
        self.output_text, self.output_name = text, name
        self.claim("output", name, ok, lambda n: (
            f"{text} explains {n} of the {self.ndiff} differing pixels ({pct(n, self.npx)} of the image): the "
            "frame must hold linear float colors"))

    # ------------------------------------------------------------------ raster variants
    def _raster_variants(self, region: NDArray | None = None, extra: tuple = ()) -> None:
        """Rasterization and resolve variants rendered whole (another fill rule; under MSAA a
        mirrored or collapsed sample pattern, depth at the pixel center, a gamma-space resolve):
        one claims the differing pixels whose color (and coverage mask, when the test has one)
        it reproduces, if it reproduces at least :data:`PRECISION` of the pixels it changes.
        ``region``: claim only there (and count what is left to explain there); ``extra``:
        more candidates ``(stage, name, text, choice)``."""
        remaining = self.remaining if region is None else self.remaining & region
        cands = [*extra, ("coverage", "fill_rule_inclusive", "no fill rule (edges inclusive)",
                  {"raster.fill_rule": "inclusive"}),
                 ("coverage", "fill_rule_top_right", "the top-right fill rule instead of top-left",
                  {"raster.fill_rule": "top_right"}),
                 ("coverage", "fill_rule_bottom_left", "the bottom-left fill rule (a y axis the other way)",
                  {"raster.fill_rule": "bottom_left"})]
        cands += [("depth", f"depth_{f}", f"a {f} depth buffer (depths closer than its step tie)",
                   {"depth.format": f}) for f in ("unorm16", "unorm24")]
        if self.kind == "point":
            cands.append(("coverage", "sample_offset", "samples at the pixel's corner (x, y) instead of its center "
                          "(x + 0.5, y + 0.5), half a pixel toward -x -y (down-left),",
                          {"raster.sample_positions": "corner"}))
        if "clip" in self.ref_passes:  # triangles were clipped: the clipper's own bugs
            cands += [("geometry", "clip_drop", "triangles crossing a clip plane dropped instead of clipped",
                       {"clipping.triangle": "drop"}),
                      ("geometry", "clip_first_piece", "a clipped polygon fanned into its first triangle only",
                       {"clipping.triangle": "first_piece"}),
                      ("geometry", "clip_reversed_position", "vertices made by clipping placed from the wrong "
                       "endpoint of their edge (t and 1 - t swapped)", {"clipping.triangle": "reversed_position"})]
        if self.kind == "msaa" and self.n_samples > 1:
            cands += [("coverage", "samples_mirrored", "the sample pattern mirrored vertically (y down instead of up)",
                       {"raster.sample_positions": "mirrored"}),
                      ("depth", "depth_at_pixel_center", "depth evaluated once at the pixel center for every sample",
                       {"depth.msaa_position": "pixel_center"}),
                      ("coverage", "samples_at_center", "every sample at the pixel center (no sample pattern)",
                       {"raster.sample_positions": "center"}),
                      ("coverage", "gamma_resolve", "the samples resolved in gamma space (mean(c^2.2)^(1/2.2))",
                       {"resolve.average": "gamma"})]
        elif self.n_samples > 1:
            cands.append(("coverage", "gamma_resolve", "the samples resolved in gamma space (mean(c^2.2)^(1/2.2))",
                          {"resolve.average": "gamma"}))
        if self.n_samples > 1 and self.dt is not None:
            cands.append(("depth", "depth_resolve_average", "the samples' depths averaged (uncovered ones at the far "
                          "plane) instead of the nearest sample's", {"resolve.depth": "average"}))
        self.tried.append("fill rules, sample patterns and resolve")
        best = None
        for stage, name, text, choice in cands:
            if not remaining.any():
                return
            fr = self.variant_frame(choice)
            p = np.asarray(fr.color, dtype=np.float64)
            same = np.abs(self.t - p).max(axis=-1) <= 0.5 * self.ctol
            changed = np.abs(p - self.r).max(axis=-1) > self.ctol
            if self.mask_t is not None:
                vm = np.asarray(fr.aovs["mask"], dtype=np.float64)
                same &= np.abs(vm - self.mask_t) <= 1e-6
                changed |= np.abs(vm - self.mask_r) > 1e-6
            if self.dt is not None and self.dr is not None:
                same &= ~self._depth_differs(np.asarray(fr.depth, dtype=np.float64), self.dt)
                changed |= self._depth_differs(np.asarray(fr.depth, dtype=np.float64), self.dr)
            ok = remaining & same
            n_ok, n_change = int(np.count_nonzero(ok)), int(np.count_nonzero(changed | ok))
            if n_ok >= max(3, 0.5 * int(np.count_nonzero(remaining))) and n_ok >= PRECISION * n_change:
                if best is None or (n_ok, -n_change) > best[:2]:  # ties: the one changing least (the narrower)
                    best = (n_ok, -n_change, stage, name, text, ok)
                elif (n_ok, -n_change) == best[:2] and stage == best[2] and np.array_equal(ok, best[5]):
                    best = (*best[:4], f"{best[4]}, or {text} (the same pixels)", ok)  # indistinguishable here
        if best is not None:
            _, _, stage, name, text, ok = best
            self.claim(stage, name, ok, lambda n: (
                f"{text} reproduces {n} of the {self.ndiff} differing pixels ({pct(n, self.npx)} of the image; "
                "the oracle rendered with that rule)"))

    def _depth_differs(self, a: NDArray, b: NDArray) -> NDArray:
        """Pixels where depth a differs from b beyond the relative tolerance (or one is infinite)."""
        both = np.isfinite(a) & np.isfinite(b)
        with np.errstate(invalid="ignore"):
            rel = np.abs(a - b) / np.maximum(np.abs(b), 1e-30)
        return (np.isfinite(a) != np.isfinite(b)) | (both & (rel > self.dtol))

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
                f"({pct(nm + nu, self.npx)} of the image), {nf} of them more than 1 px from any reference edge "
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
            f"{n} px differ on the reference's edges ({pct(n, self.npx)} of the image): {nm} missing, {nu} "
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
            f"{n} antialiased edge pixels (partly covered) differ ({pct(n, self.npx)} of the image) by up to "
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
                f"{n} px where coverage agrees show a surface behind the nearest one ({pct(n, self.npx)} of "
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
        for o in OFFSETS:
            _, _, match = self._ray_depths(rs, cs, dt, tris, o)
            k = int(np.count_nonzero(match))
            if k > best[0]:
                best = (k, o)
        rel = np.abs(self.dt[m] - self.dr[m]) / self.dr[m]
        sampled = "" if stride == 1 else f" (ray-cast on every {stride}th pixel)"
        k, o = best
        if o is not None and k >= 0.8 * len(rs):
            self.claim("coverage", "sample_offset", m, lambda n: (
                f"{n} px where coverage agrees have the depth of the surface at ({at(o)}) instead of at the pixel "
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
        """The scene's triangles in world space, as the oracle's set-up stage places them."""
        sc = self.scene
        vertices, _ = setup(sc, sc.camera.view(), sc.camera.projection(sc.aspect))
        return world_triangles(sc, vertices)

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

        o = unproject(1.0)  # NDC z = +1 at the near plane (docs/CONVENTIONS.md)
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
        # a fill rule decides only samples exactly on an edge: those whose face another rule changes
        on_edge = np.zeros(f.shape, dtype=bool)
        for rule in ("top_right", "bottom_left"):
            on_edge |= np.asarray(self.variant_frame({"raster.fill_rule": rule}).aovs["face_id"]) != f
        cand &= on_edge
        if not cand.any():
            return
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
            f"{n} px on edges shared by two triangles show the neighbouring triangle ({pct(n, self.npx)} of "
            "the image): the fill rule gives shared-edge samples to the wrong triangle (top-left rule)"))

    # ------------------------------------------------------------------ surface stages
    def _surface(self) -> None:
        """Surface hypotheses, evaluated on every interior surface pixel not yet claimed (also the
        agreeing ones: a hypothesis predicting a change the test does not show is contradicted)."""
        if any(k not in self.aov for k in ("face_id", "bary")):
            return
        if self.kind == "analytic":
            return  # flat colors only: nothing for a surface hypothesis to change
        bary = np.asarray(self.aov["bary"], dtype=np.float64)
        claimed = self.differs & ~self.remaining
        dom = (self.cov_t & self.cov_r & (self.fid >= 0) & np.all(np.isfinite(bary), axis=-1) & (self.mask_r >= 1.0)
               & ~claimed & ~self.depth_nomatch)
        if not (dom & self.remaining).any():
            return
        surf = SurfaceModel(self.scene, self.aov, dom)
        hyps = surf.hypotheses(self.ctol, self.kind)
        self.tried.extend(sorted({h.label for h in hyps}))
        rows, cols = surf.rows, surf.cols
        t, r = self.t[rows, cols], self.r[rows, cols]
        diff = self.remaining[rows, cols]
        e0 = np.abs(t - r).max(axis=-1)
        cands = []
        preds = []
        for h in hyps:
            p = h.predict(t, r)
            if p is None:
                continue
            err = np.abs(t - p).max(axis=-1)
            preds.append((h, err))
            ok = diff & np.isfinite(err) & (err <= 0.5 * self.ctol)
            g = h.global_prediction(t, r) if h.global_prediction is not None else p
            change = np.isfinite(g).all(axis=1) & (np.abs(g - r).max(axis=-1) > self.ctol)
            h.applicable = int(np.count_nonzero(change | ok))
            if ok.any():
                cands.append((h, ok, err, change))
        left = np.ones(len(rows), dtype=bool)
        minimum = max(3, 0.01 * self.ndiff)
        scored = [(h, err) for h, err in preds]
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
            self.claim(h.stage, h.name, mask, h.message(sel, e0, err), {**h.values(sel),
                                                                               "precision": h.precision})
        self._pairs(surf, scored, t, r, diff & left, e0, minimum)

    def _pairs(self, surf: SurfaceModel, scored: list, t: NDArray, r: NDArray, todo: NDArray, e0: NDArray,
               minimum: float) -> None:
        """Two differences at once, a second pass on the residual: the single variant that
        reduces the error of the still unexplained pixels most is rendered together with each
        other variant (of another slot); the pair explaining most claims the pixels it explains,
        if it is precise (:data:`PRECISION`) there."""
        if int(np.count_nonzero(todo)) < minimum:
            return
        singles = []  # (stage, name, text, variant, its error per pixel)
        for h, err in scored:
            if h.choice is not None:
                singles.append((h.stage, h.name, h.text, h.choice, err))
            for v, choice in h.grid or []:
                p = surf.delta(choice)(t, r)
                singles.append((h.stage, f"{h.name}={v:g}", f"{h.label} {v:g}", choice, np.abs(t - p).max(axis=-1)))

        def gain(err: NDArray) -> float:
            return float(np.mean(np.maximum(e0[todo] - np.where(np.isfinite(err[todo]), err[todo], np.inf), 0.0)))

        residual = self.output_choice is not None  # the encoding explained the other pixels already
        if not singles:
            return
        self.tried.append("pairs of variants")
        if residual:
            a = ("output", self.output_name, self.output_text, self.output_choice, None)
        else:
            a = max(singles, key=lambda x: gain(x[4]))
            if gain(a[4]) <= 0:
                return
        free = todo | ~self.differs[surf.rows, surf.cols]  # a pair may not contradict the agreeing pixels
        best = None
        for b in singles:
            if set(a[3]) & set(b[3]):
                continue  # one slot holds one variant
            p = surf.delta({**a[3], **b[3]})(t, r)
            err = np.abs(t - p).max(axis=-1)
            ok = todo & (err <= 0.5 * self.ctol)
            change = (np.abs(p - r).max(axis=-1) > self.ctol) | ok
            n_ok = int(np.count_nonzero(ok))
            if n_ok >= minimum and n_ok >= PRECISION * int(np.count_nonzero(change & free)):
                if best is None or n_ok > best[0]:
                    best = (n_ok, b, ok, err)
        if best is None:
            return
        _, b, ok, err = best
        mask = np.zeros((self.h, self.w), dtype=bool)
        mask[surf.rows[ok], surf.cols[ok]] = True
        e_ok, r_ok = float(e0[ok].mean()), float(err[ok].mean())
        self.claim(b[0] if residual else a[0], f"{a[1]}+{b[1]}", mask, lambda n: (
            f"two differences at once: {a[2]} and {b[2]} together explain {n} px "
            f"(mean color error {e_ok:.3g} -> {r_ok:.2g})"), {"second_stage": float(STAGES.index(b[0]))})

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
        after = " (downstream of the geometry difference?)" if self.geometry else ""
        tried = ", ".join(self.tried) or "none"
        self.claim("unattributed", "", m, lambda n: (
            f"{n} px ({pct(n, self.npx)} of the image, {pct(n, self.ndiff)} of the differing pixels) differ "
            f"with no hypothesis explaining them{after}: {'; '.join(parts)}; tried: {tried}"),
            {"max_color_error": float(d.max()), "mean_color_error": float(d.mean())})
