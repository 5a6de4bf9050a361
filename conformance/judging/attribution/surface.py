"""The surface stages' hypotheses: the oracle rendered with one pipeline variant.

Each hypothesis is a variant of one stage of :func:`oracle.pipeline.render` (docs/PIPELINE.md):
its prediction at the analysed pixels is the reference plus what the variant changes
there, ``r + (render(scene, variant) - render(scene))``. One-parameter families (the LOD
offset, the falloff exponent) are fitted per pixel over a grid of values; the global
scale and the shadow visibility are fitted from the colors directly (the latter with two
renders per light: the light fully visible and fully hidden).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from oracle.pipeline import Variants, render
from oracle.scene import DirectionalLight, Scene

#: Sample offsets from the pixel center tried as hypotheses (window px, y up): corners and edge midpoints.
OFFSETS = tuple((dx, dy) for dy in (-0.5, 0.0, 0.5) for dx in (-0.5, 0.0, 0.5) if dx or dy)


def at(o: tuple[float, float]) -> str:
    return f"x + {0.5 + o[0]:g}, y + {0.5 + o[1]:g}"


def pct(n: float, d: float) -> str:
    return f"{100.0 * n / d:.3g}%" if d else "0%"


@dataclass
class Hypothesis:
    """One candidate explanation: ``predict(t, r)`` gives the colors (n, 3) it predicts at the
    analysed pixels (None when it predicts nothing), ``message`` the sentence for a claim."""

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
    #: The pipeline variant it renders (None for the fitted ones), so that two can be combined.
    choice: Mapping[str, Any] | None = None
    #: For a fitted family: its members, (value, variant), for the same purpose.
    grid: list[tuple[float, Mapping[str, Any]]] | None = None

    def predict(self, t: NDArray, r: NDArray) -> NDArray | None:
        return self.predict_fn(t, r)

    def values(self, sel: NDArray) -> dict[str, float]:
        return self.extra(sel) if self.extra else {}

    def message(self, sel: NDArray, e0: NDArray, err: NDArray) -> Callable[[int], str]:
        if self.message_fn is not None:
            return lambda n: self.message_fn(n, sel, e0, err)

        def msg(n: int) -> str:
            return (f"{self.text} explains {n} px ({self.precision:.0%} of the pixels where it predicts a visible "
                    f"change; mean color error {e0[sel].mean():.3g} -> {err[sel].mean():.2g})")
        return msg


class SurfaceModel:
    """The oracle's renders of ``scene`` under variants, read at the analysed pixels ``dom``."""

    def __init__(self, scene: Scene, aov: Mapping[str, NDArray], dom: NDArray) -> None:
        self.scene = scene
        self.rows, self.cols = np.nonzero(dom)
        fid = np.asarray(aov["face_id"])[self.rows, self.cols].astype(np.int64)
        offsets = np.cumsum([0] + [len(m.indices) for m in scene.meshes])
        self.mesh = np.searchsorted(offsets, fid, side="right") - 1
        self._cache: dict[Variants, NDArray] = {}
        self.passes: list[str] = []

    def color(self, choice: Mapping[str, Any] | None = None) -> NDArray:
        """The oracle's color (n, 3) at the analysed pixels with the variant ``choice``."""
        v = Variants(choice)
        if v not in self._cache:
            fr = render(self.scene, variants=v)
            if not v:
                self.passes = list(fr.passes)
            self._cache[v] = np.asarray(fr.color, dtype=np.float64)[self.rows, self.cols]
        return self._cache[v]

    def delta(self, choice: Mapping[str, Any]) -> Callable[[NDArray, NDArray], NDArray | None]:
        """A prediction: the reference plus what ``choice`` changes."""
        def pred(t: NDArray, r: NDArray) -> NDArray | None:
            return r + (self.color(choice) - self.color())
        return pred

    # ----------------------------------------------------------------- hypotheses
    def hypotheses(self, ctol: float, kind: str) -> list[Hypothesis]:
        """Every hypothesis that applies to the materials and lights at the analysed pixels."""
        scene = self.scene
        used = [scene.meshes[int(m)].material for m in np.unique(self.mesh)]
        hyps: list[Hypothesis] = []

        def add(stage: str, name: str, label: str, text: str, choice: Mapping[str, Any]) -> None:
            hyps.append(Hypothesis(stage, name, label, text, self.delta(choice), choice=choice))

        if kind != "msaa":  # under MSAA the shading point is the pixel center whatever the samples
            for o in OFFSETS:
                add("coverage", "sample_offset", "sample position", f"samples at ({at(o)}) instead of the pixel "
                    "center (x + 0.5, y + 0.5): the reference's surfaces evaluated there",
                    {"raster.sample_positions": ("offset", o)})
        if scene.camera.kind == "perspective":
            for name, text in (("affine", "affine (screen-space) interpolation of the vertex attributes instead of "
                                "perspective-correct"),
                               ("divide_by_w", "perspective correction by w instead of 1/w"),
                               ("permuted", "barycentric weights applied to the wrong vertices (cycled)")):
                add("interpolation", name, "interpolation", text, {"interpolation.perspective": name})
        else:
            add("interpolation", "permuted", "interpolation", "barycentric weights applied to the wrong vertices "
                "(cycled)", {"interpolation.perspective": "permuted"})
        self.color()
        if "clip" in self.passes:
            add("interpolation", "clip_reversed", "interpolation", "the attributes of vertices made by clipping "
                "interpolated the wrong way along the clipped edge (t and 1 - t swapped)",
                {"interpolation.clipped": "reversed"})
        self._texture_hypotheses(used, ctol, add, hyps)
        self._environment_hypotheses(used, add)
        self._lighting_hypotheses(used, ctol, add, hyps)
        return hyps

    def _texture_hypotheses(self, used: list, ctol: float, add, hyps: list[Hypothesis]) -> None:
        textured = [m.texture for m in used if m.texture is not None]
        if not textured:
            return
        if any(t.mipmapped for t in textured):  # before lod_offset: the more specific name wins a tie
            add("texture", "no_mipmaps", "texture filters", "the base level without mipmaps (min filter "
                "linear / nearest)", {"texturing.mip_filter": "none"})
            add("texture", "mip_decimation", "texture filters", "a mip pyramid built by decimation instead of a box "
                "filter", {"texturing.pyramid": "decimation"})
            add("texture", "lod_sum", "level of detail", "the scale factor as the sum of the derivative lengths "
                "instead of their maximum", {"texturing.lod": "sum"})
        hyps.append(self._lod_hypothesis(ctol))
        add("texture", "v_flip", "texture filters", "the texture's v axis flipped (origin at the top-left)",
            {"texturing.coords": "v_flip"})
        add("texture", "half_texel", "texture filters", "texel centers at integers (a half-texel offset)",
            {"texturing.coords": "half_texel"})
        mags = {t.mag_filter for t in textured}
        if "bicubic" in mags:
            for a in (-0.75, -1.0, -0.25, 0.0):
                add("texture", "bicubic_a", "texture filters", f"the bicubic kernel with a = {a:g} instead of -0.5",
                    {"texturing.bicubic": ("a", a)})
        for f in ("nearest", "linear", "bicubic"):
            if mags != {f}:
                add("texture", f"mag_{f}", "texture filters", f"magnification filter {f}", {"texturing.mag_filter": f})
        mins = {t.min_filter for t in textured}
        for f in ("nearest", "linear", "nearest_mipmap_nearest", "linear_mipmap_nearest",
                  "nearest_mipmap_linear", "linear_mipmap_linear"):
            if mins != {f}:
                add("texture", f"min_{f}", "texture filters", f"minification filter {f}", {"texturing.min_filter": f})
        wraps = {t.wrap for t in textured}
        for w in ("repeat", "clamp_to_edge", "mirrored_repeat", "clamp_to_border"):
            if wraps != {w}:
                add("texture", f"wrap_{w}", "texture wrap modes", f"wrap mode {w}", {"texturing.wrap": w})

    def _environment_hypotheses(self, used: list, add) -> None:
        kinds = {m.environment.kind for m in used if m.environment is not None}
        if "cube" in kinds:
            for face in ("+x", "-x", "+y", "-y", "+z", "-z"):
                add("environment", "cube_face_mirrored", "environment map", f"the cube map's {face} face mirrored",
                    {"environment.cube": f"mirrored_face:{face}"})
        if "latlong" in kinds:
            for deg in (90, 180, -90):
                add("environment", "latlong_azimuth", "environment map", f"the lat-long map's azimuth origin moved "
                    f"by {deg} degrees", {"environment.latlong": f"azimuth_shift:{deg}"})
        if "sphere" in kinds:
            add("environment", "sphere_world_space", "environment map", "the sphere map indexed in world space "
                "instead of eye space", {"environment.sphere": "world_space"})

    def _lighting_hypotheses(self, used: list, ctol: float, add, hyps: list[Hypothesis]) -> None:
        scene = self.scene
        lit = [m for m in used if m.kind == "blinn_phong"]
        if not (lit and scene.lights):
            return
        add("shading", "phong_reflection", "specular lobe",
            "Phong's reflection vector (r . v)^p instead of Blinn-Phong's half vector (n . h)^p",
            {"shading.specular": "phong"})
        add("shading", "unnormalized_half", "specular lobe", "the half vector not normalized (n . (v + l))^p",
            {"shading.specular": "unnormalized_half"})
        add("shading", "unclamped_lambert", "diffuse term", "the Lambert term n . l not clamped at 0",
            {"shading.diffuse": "unclamped"})
        for k in (1, -1):
            if all(m.shininess + k > 0 for m in lit):
                add("shading", "exponent_offset", "specular lobe", f"the specular exponent off by {k:+d} (p {k:+d})",
                    {"shading.exponent": ("offset", float(k))})
        if any(m.shininess > 128 for m in lit):
            add("shading", "exponent_clamped", "specular lobe", "the specular exponent clamped to 128",
                {"shading.exponent": "clamped:128"})
        n_l = len(scene.lights)
        for k in range(n_l if n_l > 1 else 0):
            add("shading", "light_missing", "light count", f"light {k} ({type(scene.lights[k]).__name__}) left "
                f"out: {n_l - 1} of the scene's {n_l} lights evaluated", {"lights.count": f"missing:{k}"})
            if 1 <= k < n_l - 1:
                add("shading", "light_count", "light count", f"only the first {k} of the scene's {n_l} lights "
                    "evaluated (a light limit)", {"lights.count": f"first:{k}"})
        if any(not isinstance(light, DirectionalLight) for light in scene.lights):
            hyps.append(self._falloff_hypothesis(ctol))
        if any(isinstance(light, DirectionalLight) for light in scene.lights):
            add("shading", "reversed_light", "light direction", "a directional light's direction reversed",
                {"lights.incident": "reversed_directional"})
        gates = {m.specular_gate for m in lit}
        for g in (True, False):
            if gates != {g}:
                add("shading", f"gate_{g}".lower(), "specular gate",
                    "the specular term " + ("gated by n . l > 0" if g else "not gated by n . l > 0 although the "
                                            "material asks for the gate"), {"shading.gate": "on" if g else "off"})
        freqs = {m.shading for m in lit}
        if "phong" in freqs:
            add("shading", "face_normals", "normals", "per-pixel lighting with the face's normal instead of the "
                "interpolated vertex normals (flat normals)", {"shading.normals": "face"})
            add("shading", "unnormalized_normals", "normals", "interpolated normals not renormalized",
                {"shading.normals": "unnormalized"})
        for f in ("flat", "gouraud", "phong"):
            if freqs != {f} and not (f == "gouraud" and any(m.texture is not None for m in lit)):
                add("shading", f"frequency_{f}", "shading frequency", f"{f} shading instead of the material's "
                    f"{'/'.join(sorted(freqs))}", {"shading.frequency": f})
        for what in ("ambient", "diffuse", "specular"):
            add("shading", f"missing_{what}", "missing terms", f"the {what} term missing",
                {"shading.terms": f"no_{what}"})
        hyps.append(self._scale_hypothesis())
        self._shadow_variant_hypotheses(add)
        for j, light in enumerate(scene.lights):
            if light.shadow is not None:
                hyps.append(self._shadow_hypothesis(j, light, ctol))

    def _shadow_variant_hypotheses(self, add) -> None:
        """The shadow stage's named variants, before the fitted visibility (a named cause wins a tie)."""
        shadows = [light.shadow for light in self.scene.lights if light.shadow is not None]
        if any(sh.method == "map" for sh in shadows):
            add("shadow", "shadow_fov_halved", "shadow map", "the shadow map's field of view halved (points outside "
                "it lit)", {"shadows.light_matrix": "fov_halved"})
            add("shadow", "shadow_no_bias", "shadow map", "the shadow map compared without depth bias (self-shadowing, "
                "shadow acne)", {"shadows.bias": "none"})
        if any(sh.method == "map" and sh.pcf > 1 for sh in shadows):
            add("shadow", "shadow_no_pcf", "shadow map", "the PCF kernel ignored (one comparison per point)",
                {"shadows.pcf": "none"})
        if any(sh.method == "ray" for sh in shadows):
            add("shadow", "shadow_ray_no_offset", "shadow rays", "shadow rays started on the surface without the "
                "self-intersection offset (they hit their own triangle)", {"shadows.ray_offset": "none"})

    # ----------------------------------------------------------------- fitted hypotheses
    def _family(self, stage: str, name: str, label: str, grid: list[float],
                choice: Callable[[float], Mapping[str, Any]], ctol: float, value_name: str,
                describe: Callable[..., str]) -> Hypothesis:
        """A one-parameter family fitted per pixel on ``grid``; its precision is judged with the
        single value most of the explained pixels chose (a global bug has one value)."""
        state: dict[str, Any] = {}

        def pred(t: NDArray, r: NDArray) -> NDArray | None:
            preds = {v: self.delta(choice(v))(t, r) for v in grid}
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

        def message(n: int, sel: NDArray, e0: NDArray, err: NDArray) -> str:
            return describe(n, state["v"][sel], e0[sel].mean(), err[sel].mean(), h.precision)

        h = Hypothesis(stage, name, label, "", pred, lambda sel: {value_name: float(np.median(state["v"][sel]))},
                       message, global_prediction=lambda t, r: state["global_prediction"],
                       grid=[(v, choice(v)) for v in grid])
        return h

    def _lod_hypothesis(self, ctol: float) -> Hypothesis:
        """The level of detail off by k (``texturing.lod = bias:k``), k in [-2, 2] by quarters
        (by halves for anisotropic and EWA filters, whose lookups are slow)."""
        scene = self.scene
        textured = int(np.count_nonzero([scene.meshes[m].material.texture is not None for m in self.mesh]))

        def describe(n: int, k: NDArray, e0: float, e1: float, precision: float) -> str:
            med = float(np.median(k))
            way = "too coarse (a blurrier level)" if med > 0 else "too fine (a sharper level)"
            spread = float(np.mean(np.abs(k - med) <= 0.25))
            return (f"level of detail about {med:+.3g} {way} in {n} px ({pct(n, textured)} of the {textured} textured "
                    f"pixels; {spread:.0%} of them within 1/4 of that): the test matches the oracle's own filter at "
                    f"lambda {med:+.3g} (mean color error {e0:.3g} -> {e1:.2g}; {precision:.0%} of the pixels where "
                    "that offset changes the color)")

        costly = any(scene.meshes[m].material.texture.min_filter in ("anisotropic", "ewa")
                     for m in np.unique(self.mesh) if scene.meshes[m].material.texture is not None)
        step = 2 if costly else 1
        grid = [x / 4.0 for x in range(-8, 9, step) if x != 0]
        return self._family("texture", "lod_offset", "level-of-detail offset", grid,
                            lambda k: {"texturing.lod": ("bias", k)}, ctol, "lod_offset", describe)

    def _falloff_hypothesis(self, ctol: float) -> Hypothesis:
        """The falloff exponent q of I / r^q (``lights.incident = falloff:q``), fitted per pixel
        on 0, 0.5, ..., 4 (the reference's is 2)."""
        def describe(n: int, q: NDArray, e0: float, e1: float, precision: float) -> str:
            med = float(np.median(q))
            what = ("no distance falloff (I instead of I / r^2)" if med == 0
                    else f"falloff I / r^{med:g} instead of I / r^2")
            same = float(np.mean(q == med))
            return (f"{what}: the exponent fitted per pixel is {med:g} in {same:.0%} of the {n} px it explains "
                    f"({precision:.0%} of the pixels where that exponent changes the color; mean color error "
                    f"{e0:.3g} -> {e1:.2g})")

        grid = [x / 2.0 for x in range(0, 9) if x != 4]
        return self._family("shading", "falloff", "light falloff exponent", grid,
                            lambda q: {"lights.incident": ("falloff", q)}, ctol, "falloff_exponent", describe)

    def _scale_hypothesis(self) -> Hypothesis:
        """The test a constant multiple of the reference (least squares)."""
        state: dict[str, float] = {}

        def pred(t: NDArray, r: NDArray) -> NDArray | None:
            den = float(np.sum(r * r))
            if den <= 0:
                return None
            s = float(np.sum(t * r)) / den
            state["s"] = s
            return None if abs(s - 1.0) < 0.02 else s * r

        def message(n: int, sel: NDArray, e0: NDArray, err: NDArray) -> str:
            return (f"the test is {state['s']:.3g} x the reference in {n} px ({h.precision:.0%} of the pixels where "
                    f"that changes the color): a light intensity, exposure or color-scale error "
                    f"(mean color error {e0[sel].mean():.3g} -> {err[sel].mean():.2g})")

        h = Hypothesis("shading", "scale", "global scale", "", pred, lambda sel: {"scale": state["s"]}, message)
        return h

    def _shadow_hypothesis(self, j: int, light, ctol: float) -> Hypothesis:
        """Light j's visibility fitted per pixel in [0, 1] from the test's color: with ``lit`` and
        ``dark`` the renders with light j fully visible and fully hidden, its unshadowed term is
        ``lit - dark`` and the reference's visibility ``(r - dark) / term``."""
        state: dict[str, NDArray] = {}

        def pred(t: NDArray, r: NDArray) -> NDArray | None:
            lit = self.color({"shadows.visibility": ("lit", j)})
            dark = self.color({"shadows.visibility": ("dark", j)})
            term = lit - dark
            tt = np.sum(term * term, axis=-1)
            ok = np.abs(term).max(axis=-1) > ctol
            vis = np.ones(len(r))
            vis[ok] = np.clip(np.sum((r - dark)[ok] * term[ok], axis=-1) / tt[ok], 0.0, 1.0)
            alpha = np.full(len(r), np.nan)
            alpha[ok] = np.clip(vis[ok] + np.sum((t - r)[ok] * term[ok], axis=-1) / tt[ok], 0.0, 1.0)
            q = light.shadow.pcf ** 2 if light.shadow.method == "map" else 1  # PCF: multiples of 1 / pcf^2
            hard = np.abs(alpha * q - np.round(alpha * q)) <= 0.05
            changed = ok & hard & (np.abs(alpha - vis) > 0.05)
            state["alpha"], state["vis"] = alpha, vis
            p = np.full_like(r, np.nan)
            p[changed] = r[changed] + (alpha - vis)[changed, None] * term[changed]
            return p if changed.any() else None

        def message(n: int, sel: NDArray, e0: NDArray, err: NDArray) -> str:
            a, v = state["alpha"][sel], state["vis"][sel]
            darker, lighter = int(np.count_nonzero(a < v)), int(np.count_nonzero(a > v))
            if darker >= 0.8 * n:
                why = "the surface shadows itself (shadow acne: a missing or too small depth bias or ray offset?)"
            elif lighter >= 0.8 * n:
                why = ("light leaks into the shadow (too large a bias, peter-panning, a shadow map covering too "
                       "little, or a missing shadow test)")
            else:
                why = "the shadow test decides differently"
            dom = int(np.count_nonzero(np.isfinite(state["alpha"])))
            return (f"light {j} ({type(light).__name__}, shadow {light.shadow.method}): {darker} px are shadowed in "
                    f"the test but lit in the reference and {lighter} px lit but shadowed ({pct(n, dom)} of the "
                    f"{dom} surface pixels it lights): {why}")

        return Hypothesis("shadow", f"shadow_{j}", "shadow visibility", "", pred, lambda sel: {"light": float(j)},
                          message)
