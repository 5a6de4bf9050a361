"""Tolerances derived from what a renderer declares (dEQP style: from the render target's
format and the declared precision, not from measurements of one renderer).

Coverage (:func:`ambiguity`). A renderer computes window coordinates in its declared
``vertex_precision`` and snaps them to ``subpixel_bits``. Forward error analysis (Higham,
"Accuracy and Stability of Numerical Algorithms", 2nd ed., section 3.5: a product
``A x`` of n-vectors computed in floating point is within ``gamma_n |A| |x|``, ``gamma_n
= n u / (1 - n u)``, ``u`` the unit roundoff, 2^-24 for float32 and 2^-53 for float64)
bounds each clip coordinate by ``gamma_K (|P| |V| |M| |p|)``, with ``K = 16``: three
4-term products (model, view, projection; the same count when the matrices are
multiplied first) and one rounding of each input (positions, M, V, P) to the working
precision. The divide by w and the viewport mapping ``x_w = (W / 2) x_ndc + W / 2``
(OpenGL 4.6 section 13.8.1) add first-order terms: ``dx_ndc <= (dx_c + |x_ndc| dw) / (w -
dw) + 5 u |x_ndc|`` (a division within 2.5 ulp, Vulkan 1.3 "Precision and Operation of
SPIR-V Instructions") and ``dx_w <= (W / 2) dx_ndc + 2 u (|x_w| + W / 2)``. (Fused
multiply-adds round less often; the bound holds for them too.) Clipped vertices carry
their endpoints' bounds through the clip weights.

Each snapped coordinate may then be any point of the subpixel grid nearest to some value
within that bound (ties both ways: the rounding of ties is not specified). The edge
function ``(b - a) x (p - a)`` is multilinear in the four coordinates of its two
vertices, so over the box of candidates its extremes are at the box's corners: a sample
is *decided* when every corner agrees (all edges surely passed, or one surely failed) and
*ambiguous* otherwise, computed per sample from the exact integer edge values. An
ambiguous sample counts as covered or not, if the triangle would be visible there (its
depth not behind the reference's z-buffer at that sample).

Color (:func:`color_step`). A ``unorm8`` target stores ``round(255 c) / 255`` of ``c``
clamped to [0, 1] (Vulkan 1.3 section 3.9.2, "Conversion from Floating-Point to
Normalized Fixed-Point"), so a correct color may be off by half a step, 0.5 / 255. An
``srgb8`` target stores the sRGB encoding (IEC 61966-2-1) in 8 bits: the linear error is
at most ``decode(encode(c) + 0.5 / 255) - c``, largest where the transfer function is
steepest, so it is evaluated at the reference's brightest value. ``float16`` rounds to
nearest: half an ulp, ``2^(e - 11)`` for values in ``[2^e, 2^(e + 1))``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from conformance.judging.conventions import Conventions
from oracle import camera as cam
from oracle.raster import offsets_to_fixed, parse_samples, sample_offsets, snap
from oracle.scene import Frame, Scene

#: A triangle whose vertices the declared precision cannot place to better than this (px)
#: is beyond that precision: it is judged exactly, not with ambiguous samples.
BEYOND_PX = 0.5
UNIT_ROUNDOFF = {"float32": 2.0**-24, "float64": 2.0**-53}
#: Roundings in the vertex transform: three 4-term matrix-vector products and one
#: rounding of each input (positions and the three matrices), see the module docstring.
TRANSFORM_OPS = 16
#: Error of the perspective divide in ulps (Vulkan 1.3 allows 2.5 ulp for a division).
DIVIDE_ULPS = 2.5


def gamma(n: int, u: float) -> float:
    """Higham's ``gamma_n = n u / (1 - n u)``."""
    return n * u / (1.0 - n * u)


# --------------------------------------------------------------------------- vertices
@dataclass
class WindowTriangles:
    """The reference scene's triangles in window coordinates (as the oracle computes them)
    and the declared precision's bound on each coordinate.

    ``screen`` (T, 3, 2) pixels, y up; ``bound`` (T, 3, 2) pixels; ``depth`` (T, 3) window
    depth; ``mesh`` (T,) source mesh.
    """

    screen: NDArray[np.float64]
    bound: NDArray[np.float64]
    depth: NDArray[np.float64]
    mesh: NDArray[np.int64]


def window_triangles(scene: Scene, precision: str) -> WindowTriangles:
    """Transform, clip (near plane and guard band, :func:`oracle.pipeline.clip_planes`),
    divide and map to the viewport, with the error bound of ``precision`` arithmetic."""
    from oracle.pipeline import clip_planes

    u = UNIT_ROUNDOFF[precision]
    g = gamma(TRANSFORM_OPS, u)
    view, proj = scene.camera.view(), scene.camera.projection(scene.aspect)
    planes = clip_planes(scene)
    cs, es, ms = [], [], []
    for m, mesh in enumerate(scene.meshes):
        hom = np.concatenate([mesh.positions, np.ones((len(mesh.positions), 1))], axis=1)
        clip = hom @ mesh.model.T @ view.T @ proj.T
        mag = np.abs(hom) @ np.abs(mesh.model).T @ np.abs(view).T @ np.abs(proj).T
        tri, err = clip[mesh.indices], g * mag[mesh.indices]  # (F, 3, 4)
        ok = np.all(np.stack([tri @ p for p in planes], -1) >= 0, axis=(1, 2))
        cs.append(tri[ok])
        es.append(err[ok])
        ms.append(np.full(int(ok.sum()), m))
        for f in np.nonzero(~ok)[0]:
            for c, w in cam.clip_triangle(tri[f], planes):
                aw = np.abs(w)
                cs.append(c[None])
                es.append((aw @ err[f] + gamma(4, u) * (aw @ np.abs(tri[f])))[None])
                ms.append(np.array([m]))
    if not cs:
        z = np.zeros((0, 3, 2))
        return WindowTriangles(z, z, np.zeros((0, 3)), np.zeros(0, np.int64))
    clip, err = np.concatenate(cs), np.concatenate(es)
    w, dw = clip[..., 3], err[..., 3]
    ndc = clip[..., :3] / w[..., None]
    with np.errstate(divide="ignore", invalid="ignore"):  # w - dw <= 0: unbounded
        dndc = np.where((w > dw)[..., None], (err[..., :2] + np.abs(ndc[..., :2]) * dw[..., None])
                        / (w - dw)[..., None], np.inf)
    dndc += DIVIDE_ULPS * 2.0 * u * np.abs(ndc[..., :2])
    vp = cam.viewport(scene.width, scene.height)
    screen = np.einsum("ij,tkj->tki", vp[:2, :3], ndc) + vp[:2, 3]
    half = np.array([scene.width / 2.0, scene.height / 2.0])
    bound = half * dndc + 2.0 * u * (np.abs(screen) + half)
    return WindowTriangles(screen, bound, cam.window_depth(ndc[..., 2]), np.concatenate(ms).astype(np.int64))


# --------------------------------------------------------------------------- coverage
@dataclass
class Ambiguity:
    """Per pixel, how many samples the declared precision leaves undecided.

    ``covered`` (H, W): samples the reference covers; ``lo`` / ``hi`` (H, W): the fewest and
    most covered samples a renderer of that precision may produce; ``n_samples`` per
    pixel; ``samples``: ambiguous samples in all; ``triangles``: triangles with a vertex
    whose snapped position is not decided; ``beyond``: triangles whose bound exceeds
    :data:`BEYOND_PX` (the scene asks more than the precision gives: judged exactly, so
    such a scene fails as it measures); ``max_bound_px``: the largest coordinate bound.
    """

    covered: NDArray[np.int64]
    lo: NDArray[np.int64]
    hi: NDArray[np.int64]
    n_samples: int
    samples: int = 0
    triangles: int = 0
    beyond: int = 0
    max_bound_px: float = 0.0
    precision: str = "float32"
    bits: int = 8

    @property
    def pixels(self) -> NDArray[np.bool_]:
        """Pixels with at least one ambiguous sample."""
        return self.lo != self.hi

    def describe(self) -> str:
        s = (f"{self.precision} vertex transform and viewport ({TRANSFORM_OPS}-rounding forward error bound up "
             f"to {self.max_bound_px:.2g} px), {self.bits} subpixel bits: {self.samples} samples in "
             f"{int(self.pixels.sum())} px within the bound of an edge count as covered or not")
        if self.beyond:
            s += (f"; {self.beyond} triangles have vertices undetermined by more than {BEYOND_PX:g} px in "
                  f"{self.precision} (beyond the declared precision: judged exactly)")
        return s


def _edge_extremes(lo: NDArray, hi: NDArray, a: int, b: int, px: NDArray, py: NDArray) -> tuple[NDArray, NDArray]:
    """Min and max of the edge function of vertices a -> b at samples (px, py) over the
    candidate boxes ``lo <= v <= hi`` ((n, 3, 2), one per sample), from the box's 16
    corners: the function is multilinear in the four coordinates."""
    emin = emax = None
    for ax in (lo[:, a, 0], hi[:, a, 0]):
        for ay in (lo[:, a, 1], hi[:, a, 1]):
            for bx in (lo[:, b, 0], hi[:, b, 0]):
                for by in (lo[:, b, 1], hi[:, b, 1]):
                    e = (bx - ax) * (py - ay) - (by - ay) * (px - ax)
                    emin = e if emin is None else np.minimum(emin, e)
                    emax = e if emax is None else np.maximum(emax, e)
    return emin, emax


def _winding_undecided(lo: NDArray, hi: NDArray) -> NDArray[np.bool_]:
    """Triangles (T, 3, 2) whose signed area can be 0 or change sign over the candidate box
    (its 64 corners: twice the area is multilinear in the six coordinates)."""
    amin = amax = None
    for k in range(64):
        v = np.where(((k >> np.arange(6)) & 1).astype(bool).reshape(3, 2), hi, lo)
        area = (v[:, 1, 0] - v[:, 0, 0]) * (v[:, 2, 1] - v[:, 0, 1]) - (v[:, 1, 1] - v[:, 0, 1]) * (
            v[:, 2, 0] - v[:, 0, 0])
        amin = area if amin is None else np.minimum(amin, area)
        amax = area if amax is None else np.maximum(amax, area)
    return (amin <= 0) & (amax >= 0)


def _undecided(lo: NDArray, hi: NDArray, fixed: NDArray, px: NDArray, py: NDArray,
               flat: NDArray) -> NDArray[np.bool_]:
    """Which samples (px, py) in fixed point their triangle may or may not cover, over the
    candidate box ``lo <= vertices <= hi`` ((n, 3, 2) per sample; the oracle's snapped
    triangle ``fixed`` is in it); ``flat``: the triangle's winding is undecided."""
    area = (fixed[:, 1, 0] - fixed[:, 0, 0]) * (fixed[:, 2, 1] - fixed[:, 0, 1]) - (
        fixed[:, 1, 1] - fixed[:, 0, 1]) * (fixed[:, 2, 0] - fixed[:, 0, 0])
    swap = area < 0  # counterclockwise, as the oracle rasterizes
    lo, hi, fixed = (np.where(swap[:, None, None], x[:, [0, 2, 1]], x) for x in (lo, hi, fixed))
    sure = np.ones(px.shape, bool)
    could = np.ones(px.shape, bool)
    could_rev = np.ones(px.shape, bool)
    for a, b in ((1, 2), (2, 0), (0, 1)):
        emin, emax = _edge_extremes(lo, hi, a, b, px, py)
        dx, dy = fixed[:, b, 0] - fixed[:, a, 0], fixed[:, b, 1] - fixed[:, a, 1]
        bias = np.where(((dy == 0) & (dx < 0)) | (dy < 0), 0, 1)  # the oracle's top-left rule
        fixed_edge = np.all(lo[:, [a, b]] == hi[:, [a, b]], axis=(1, 2))
        sure &= (emin > 0) | (fixed_edge & (emin - bias >= 0))
        could &= (emax > 0) | ((emax == 0) & (~fixed_edge | (bias == 0)))
        could_rev &= emin <= 0
    # a triangle whose winding is undecided (a sliver): nothing about it is sure
    return np.where(flat, could | could_rev, could & ~sure)


def ambiguity(scene: Scene, conv: Conventions, covered_prim: tuple[NDArray, NDArray] | None = None) -> Ambiguity:
    """The samples of ``scene`` (the reference scene: :func:`conformance.judging.conventions.
    reference_scene`) whose coverage a renderer with the declared ``vertex_precision`` may
    decide either way (module docstring). ``covered_prim``: the reference's per-sample
    (z-buffer, primitive id), computed here when not given."""
    from oracle.pipeline import zbuffer

    kind, n_s = parse_samples(scene.samples)
    h, w = scene.height, scene.width
    bits = scene.subpixel_bits
    one = 1 << bits
    wt = window_triangles(scene, conv.vertex_precision)
    fixed = snap(wt.screen, bits) if len(wt.screen) else np.zeros((0, 3, 2), np.int64)
    offs = offsets_to_fixed(sample_offsets(scene.samples), bits)
    # candidates: grid points nearest to a value within the bound, ties both ways
    beyond = np.any(~(wt.bound <= BEYOND_PX), axis=(1, 2))
    d = np.where(beyond[:, None, None], 0.0, wt.bound) * one
    x = wt.screen * one
    lo = np.minimum(np.ceil(x - d - 0.5).astype(np.int64), fixed)
    hi = np.maximum(np.floor(x + d + 0.5).astype(np.int64), fixed)
    loose = np.nonzero(np.any(lo != hi, axis=(1, 2)))[0] if kind != "analytic" else np.zeros(0, np.int64)
    max_bound = float(wt.bound.max()) if wt.bound.size else 0.0
    if not len(loose):  # every snapped vertex decided: nothing is ambiguous (no z-buffer needed)
        z = np.zeros((h, w), np.int64)
        return Ambiguity(covered=z, lo=z, hi=z, n_samples=n_s, beyond=int(beyond.sum()), max_bound_px=max_bound,
                         precision=conv.vertex_precision, bits=bits)
    zbuf, prim = covered_prim if covered_prim is not None else zbuffer(fixed, wt.screen, wt.depth, w, h, offs, bits)
    covered = (prim >= 0).sum(axis=2)
    amb = np.zeros((h, w, n_s), bool)
    x0 = np.maximum(0, lo[loose, :, 0].min(axis=1) >> bits)
    x1 = np.minimum(w - 1, hi[loose, :, 0].max(axis=1) >> bits)
    y0 = np.maximum(0, lo[loose, :, 1].min(axis=1) >> bits)
    y1 = np.minimum(h - 1, hi[loose, :, 1].max(axis=1) >> bits)
    bw, bh = np.maximum(x1 - x0 + 1, 0), np.maximum(y1 - y0 + 1, 0)
    count = bw * bh * n_s  # sample points in each loose triangle's box
    flat = _winding_undecided(lo[loose], hi[loose])
    for part in np.array_split(np.arange(len(loose)), max(1, int(count.sum()) // (1 << 20) + 1)):
        cnt = count[part]
        k = np.repeat(part, cnt)  # index into loose, per sample point
        j = np.arange(len(k)) - np.repeat(np.cumsum(cnt) - cnt, cnt)
        si, pix = j % n_s, j // n_s
        pxi, pyi = x0[k] + pix % bw[k], y0[k] + pix // bw[k]
        t = loose[k]
        px, py = pxi * one + offs[si, 0], pyi * one + offs[si, 1]
        und = _undecided(lo[t], hi[t], fixed[t], px, py, flat[k])
        t, pxi, pyi, si, px, py = t[und], pxi[und], pyi[und], si[und], px[und], py[und]
        row = h - 1 - pyi
        z = _depth_at(wt.screen[t], wt.depth[t], px / one, py / one)
        visible = (prim[row, pxi, si] == t) | (z <= zbuf[row, pxi, si])
        amb[row[visible], pxi[visible], si[visible]] = True
    covered_amb = (amb & (prim >= 0)).sum(axis=2)
    empty_amb = (amb & (prim < 0)).sum(axis=2)
    return Ambiguity(covered=covered, lo=covered - covered_amb, hi=covered + empty_amb, n_samples=n_s,
                     samples=int(amb.sum()), triangles=len(loose), beyond=int(beyond.sum()),
                     max_bound_px=max_bound,
                     precision=conv.vertex_precision, bits=bits)


def _depth_at(tri: NDArray, depth: NDArray, x: NDArray, y: NDArray) -> NDArray:
    """Window depth of triangles (n, 3, 2) at points (x, y), linear in screen space (OpenGL
    4.6 section 14.6.1), extrapolated outside them; +inf for a triangle of zero area."""
    (xa, ya), (xb, yb), (xc, yc) = (tri[:, i].T for i in range(3))
    den = (xb - xa) * (yc - ya) - (yb - ya) * (xc - xa)
    ok = den != 0
    den = np.where(ok, den, 1.0)
    lb = ((x - xa) * (yc - ya) - (y - ya) * (xc - xa)) / den
    lc = ((xb - xa) * (y - ya) - (yb - ya) * (x - xa)) / den
    z = (1.0 - lb - lc) * depth[:, 0] + lb * depth[:, 1] + lc * depth[:, 2]
    return np.where(ok, z, np.inf)


def admissible(frame: Frame, amb: Ambiguity) -> NDArray[np.bool_]:
    """Ambiguous pixels whose coverage in ``frame`` one choice of the ambiguous samples
    explains: its mask times the sample count (rounded) in ``[lo, hi]``, or, without a mask
    AOV, its drawn / empty state reachable at the coverage threshold."""
    from conformance.judging.metrics import COVERAGE_THRESHOLD

    s = amb.n_samples
    if "mask" in frame.aovs:
        k = np.rint(np.asarray(frame.aovs["mask"], np.float64) * s)
        return amb.pixels & (k >= amb.lo) & (k <= amb.hi)
    if frame.depth is None:
        return np.zeros(amb.lo.shape, bool)
    drawn = np.isfinite(frame.depth)
    need = math.ceil(COVERAGE_THRESHOLD * s)
    can_draw, can_empty = amb.hi >= need, amb.lo < need
    return amb.pixels & np.where(drawn, can_draw, can_empty)


def either_way(frame: Frame, ref: Frame, amb: Ambiguity) -> tuple[Frame, int]:
    """The reference with the pixels :func:`admissible` explains taken from ``frame``
    (color, depth, mask): samples within the bound of an edge count as covered or not.
    Returns the adjusted reference and how many of those pixels the frame covers with
    another number of samples than the reference (the differences they explain)."""
    take = admissible(frame, amb)
    if not take.any():
        return ref, 0
    if "mask" in frame.aovs:
        k = np.rint(np.asarray(frame.aovs["mask"], np.float64) * amb.n_samples)
        n = int(np.count_nonzero(take & (k != amb.covered)))
    else:
        n = int(np.count_nonzero(take & (np.isfinite(frame.depth) != (amb.covered > 0))))
    color = np.array(ref.color, copy=True)
    color[take] = frame.color[take]
    depth = ref.depth
    if depth is not None and frame.depth is not None:
        depth = np.array(depth, copy=True)
        depth[take] = frame.depth[take]
    aovs = dict(ref.aovs)
    if "mask" in aovs:
        mask = np.array(aovs["mask"], copy=True)
        mask[take] = frame.aovs["mask"][take] if "mask" in frame.aovs else np.where(
            np.isfinite(frame.depth[take]), 1.0, 0.0)
        aovs["mask"] = mask
    return Frame(color=color, depth=depth, aovs=aovs, passes=list(ref.passes), work=dict(ref.work)), n


# --------------------------------------------------------------------------- color
def srgb_decode(e: NDArray) -> NDArray[np.float64]:
    """IEC 61966-2-1 sRGB decoding (encoded [0, 1] -> linear)."""
    e = np.clip(np.asarray(e, dtype=np.float64), 0.0, 1.0)
    return np.where(e <= 0.04045, e / 12.92, ((e + 0.055) / 1.055) ** 2.4)


def quantize(color: NDArray, fmt: str) -> NDArray[np.float64]:
    """What a render target of format ``fmt`` stores for linear ``color``, read back as
    linear float: the conversions of Vulkan 1.3 section 3.9.2 (unorm) and IEC 61966-2-1."""
    from conformance.judging.metrics import srgb_encode

    c = np.asarray(color, dtype=np.float64)
    if fmt == "unorm8":
        return np.rint(np.clip(c, 0.0, 1.0) * 255.0) / 255.0
    if fmt == "srgb8":
        return srgb_decode(np.rint(srgb_encode(c) * 255.0) / 255.0)
    if fmt == "float16":
        return c.astype(np.float16).astype(np.float64)
    return c.astype(np.float32).astype(np.float64)


def color_step(fmt: str, ref_color: NDArray) -> tuple[float, str]:
    """The largest error the format's rounding puts on a correct color within the range of
    ``ref_color`` (linear), and its derivation (module docstring)."""
    from conformance.judging.metrics import srgb_encode

    c = np.asarray(ref_color, dtype=np.float64)
    top = float(np.clip(c.max(), 0.0, 1.0)) if c.size else 0.0
    if fmt == "unorm8":
        return 0.5 / 255.0, "unorm8 rounds to the nearest of 255 steps: half a step, 0.5/255 (Vulkan 1.3 3.9.2)"
    if fmt == "srgb8":
        e = float(srgb_encode(np.array(top)))
        q = float(srgb_decode(np.array(min(1.0, e + 0.5 / 255.0)))) - top
        q = max(q, top - float(srgb_decode(np.array(max(0.0, e - 0.5 / 255.0)))), 0.5 / 255.0 / 12.92)
        return q, (f"srgb8: half an 8-bit step of the sRGB encoding through the decoding's slope at the "
                   f"reference's brightest value {top:.3g}: {q:.3g} (IEC 61966-2-1)")
    if fmt == "float16":
        m = float(np.abs(c).max()) if c.size else 0.0
        e = math.floor(math.log2(m)) if m >= 2.0**-14 else -14
        q = 2.0 ** (e - 11)
        return q, f"float16 rounds to nearest: half an ulp at the reference's largest value {m:.3g}: 2^{e - 11}"
    return 0.0, ""


@dataclass
class Derived:
    """What the declared conventions change in judging one pair.

    ``ref``: the reference to compare against (clamped to the format's range, ambiguous
    pixels taken from the frame); ``step`` and ``step_source``: the format's rounding
    bound (also added to the texture band's color tolerance); ``ambiguity``;
    ``taken_px``: ambiguous pixels whose coverage differs from the reference's;
    ``ssim_loss``: 1 - SSIM of the reference rounded to the format; ``clamped``: the
    reference was clamped to the format's range; ``identical``: the frame equals the
    reference (:func:`same_frame`), the ambiguity was not computed; ``notes``: one line
    per change.
    """

    ref: Frame
    step: float = 0.0
    step_source: str = ""
    ambiguity: Ambiguity | None = None
    taken_px: int = 0
    ssim_loss: float = 0.0
    clamped: bool = False
    identical: bool = False
    notes: list[str] = field(default_factory=list)


def same_frame(frame: Frame, ref: Frame) -> bool:
    """Whether ``frame`` equals ``ref`` exactly in what :func:`either_way` reads and writes:
    color, depth (when both have one; either has none: only when neither has) and the
    ``mask`` AOV. Then :func:`either_way` would return a reference equal to ``ref`` (every
    pixel it takes is the same) and count 0 pixels, since the frame's coverage is the
    reference's: the ambiguity changes no metric and need not be computed."""
    if frame.color.shape != ref.color.shape or not np.array_equal(frame.color, ref.color):
        return False
    if (frame.depth is None) != (ref.depth is None):
        return False
    if frame.depth is not None and not np.array_equal(frame.depth, ref.depth):
        return False
    fm, rm = frame.aovs.get("mask"), ref.aovs.get("mask")
    return (fm is None) == (rm is None) and (fm is None or np.array_equal(fm, rm))


_AMBIGUITY: dict[Any, tuple[Any, Ambiguity]] = {}
_AMBIGUITY_MAX = 64


def derive(frame: Frame, ref: Frame, ref_scene: Scene, conv: Conventions, mirrored: bool = False,
           key: tuple | None = None) -> Derived:
    """The reference and the tolerances a pair is judged with, given the declaration
    (``ref_scene``: the scene the reference was rendered from; ``mirrored``: rendered
    upside down, :class:`conformance.judging.conventions.MirroredCamera`, so the rows of
    the ambiguity are flipped back). ``key``: ``(scene, hashable)`` to cache the ambiguity
    under (it depends on the scene and the declaration only; kept while the same scene
    object is judged). A frame equal to its reference (:func:`same_frame`, e.g. the
    oracle's own) has no coverage difference to explain: the ambiguity is not computed,
    ``ambiguity`` stays None and ``taken_px`` 0, which is what :func:`either_way` gives."""
    from conformance.judging.metrics import srgb_encode, ssim

    out = Derived(ref=ref)
    if conv.color_format in ("unorm8", "srgb8"):
        c = np.clip(ref.color, 0.0, 1.0).astype(np.float32)
        if not np.array_equal(c, ref.color):
            out.notes.append(f"reference clamped to [0, 1], the range of {conv.color_format}")
            out.ref, out.clamped = replace(ref, color=c), True
    out.step, out.step_source = color_step(conv.color_format, out.ref.color)
    if out.step and min(ref.color.shape[:2]) >= 7:
        q = quantize(out.ref.color, conv.color_format)
        out.ssim_loss = max(0.0, 1.0 - ssim(srgb_encode(q), srgb_encode(out.ref.color)))
    kind, _ = parse_samples(ref_scene.samples)
    if kind != "analytic" and same_frame(frame, out.ref):
        out.identical = True
        out.notes.append("the frame equals the reference in color, depth and mask: no coverage difference for "
                         "the vertex-precision ambiguity to explain (not computed)")
    elif kind != "analytic":
        ck = (id(key[0]), key[1]) if key is not None else None
        hit = _AMBIGUITY.get(ck) if ck is not None else None
        if hit is not None and hit[0] is key[0]:
            amb = hit[1]
        else:
            amb = ambiguity(ref_scene, conv)
            if mirrored:
                amb = replace(amb, covered=amb.covered[::-1], lo=amb.lo[::-1], hi=amb.hi[::-1])
            if key is not None:
                if len(_AMBIGUITY) >= _AMBIGUITY_MAX:
                    _AMBIGUITY.pop(next(iter(_AMBIGUITY)))
                _AMBIGUITY[ck] = (key[0], amb)
        out.ambiguity = amb
        out.ref, out.taken_px = either_way(frame, out.ref, amb)
        out.notes.append(amb.describe() + f"; {out.taken_px} px of coverage difference explained by them")
    return out


COLOR_MAX_METRICS = ("max_abs", "color_p99_abs")


def thresholds(th: dict[str, dict[str, Any]], d: Derived) -> dict[str, dict[str, Any]]:
    """The scene's thresholds widened by the derived bounds, each with its derivation
    appended to its source (``{metric: {min, max, source}}`` in, same out)."""
    out = {k: dict(v) for k, v in th.items()}
    for k, t in out.items():
        if d.step and k in COLOR_MAX_METRICS and t.get("max") is not None:
            t["max"] = float(t["max"]) + d.step
            t["source"] = f"{t['source']}; + {d.step:.3g}: {d.step_source}"
            if d.clamped:
                t["source"] += "; the reference clamped to [0, 1], the format's range"
        elif d.step and k == "psnr" and t.get("min") is not None:
            rms = 10.0 ** (-float(t["min"]) / 20.0) + d.step
            t["min"] = -20.0 * math.log10(rms)
            t["source"] = f"{t['source']}; RMS error + {d.step:.3g} (Minkowski): {d.step_source}"
        elif d.step and k == "ssim" and t.get("min") is not None:
            t["min"] = float(t["min"]) - d.ssim_loss
            t["source"] = (f"{t['source']}; - {d.ssim_loss:.3g}, 1 - SSIM of the reference against itself "
                           f"rounded to the declared format ({d.step_source})")
        elif d.step and k.startswith("texture_") and k.endswith("_px"):
            t["source"] = f"{t['source']}; band widened by {d.step:.3g}: {d.step_source}"
        elif k == "coverage_diff_px" and d.ambiguity is not None and (d.ambiguity.samples or d.ambiguity.beyond):
            t["source"] = f"{t['source']}; {d.ambiguity.describe()}"
        elif k == "coverage_diff_px" and d.identical:
            t["source"] = (f"{t['source']}; the frame equals the reference: the vertex-precision ambiguity "
                           "has nothing to explain (not computed)")
    return out


__all__ = ["Ambiguity", "Derived", "WindowTriangles", "admissible", "ambiguity", "color_step", "derive",
           "either_way", "gamma", "quantize", "same_frame", "srgb_decode", "thresholds", "window_triangles"]
