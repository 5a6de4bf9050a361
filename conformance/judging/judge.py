"""Judging one frame: is it usable, what it measures against its reference, the verdict,
and which pipeline stage a failure is attributed to.

A renderer is judged by what it declares (:mod:`conformance.judging.conventions`):
:func:`reference_for` gives the reference its origin, sample positions and subpixel bits
call for, and :func:`judge` applies the tolerances its color format and vertex precision
imply (:mod:`conformance.judging.precision`), each threshold's derivation in its source."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from conformance import golden
from conformance.judging import conventions, metrics, precision
from conformance.scene import SceneFile
from oracle.pipeline import render as oracle_render
from oracle.scene import Frame, Scene


def check_frame(frame: Any, scene: Scene) -> str:
    """Why a returned frame is unusable ("" when it is fine)."""
    if not isinstance(frame, Frame) and not hasattr(frame, "color"):
        return f"render returned {type(frame).__name__}, not a Frame"
    c = frame.color
    want = (scene.height, scene.width, 3)
    if not isinstance(c, np.ndarray) or c.shape != want:
        return f"color has shape {getattr(c, 'shape', None)}, expected {want}"
    if c.dtype != np.float32:
        return f"color has dtype {c.dtype}, expected float32 (linear RGB)"
    if not np.all(np.isfinite(c)):
        return f"color has {np.count_nonzero(~np.isfinite(c))} non-finite values (NaN/Inf)"
    d = frame.depth
    if d is not None:
        if not isinstance(d, np.ndarray) or d.shape != want[:2]:
            return f"depth has shape {getattr(d, 'shape', None)}, expected {want[:2]}"
        if np.any(np.isnan(d)):
            return "depth has NaN values (use inf for background)"
    return ""


_FLOORS: dict[str, float] = {}


def _aliasing(sf: SceneFile, frame: Frame) -> dict[str, float]:
    """AE (dB) against the scene's band-limited reference, with the null-test floor beside it
    (docs/METRICS.md: values within 3 dB of the floor count as alias-free)."""
    ref = golden.load_reference(sf)
    if ref is None or min(frame.color.shape[:2]) < 8:
        return {}
    r = metrics.luminance(ref.color)
    if sf.name not in _FLOORS:
        _FLOORS[sf.name] = float(metrics.aliasing_floor(r).ae_db)
    return {"ae_db": float(metrics.aliasing_energy(metrics.luminance(frame.color), r).ae_db),
            "ae_floor_db": _FLOORS[sf.name]}


_REF_SCENES: dict[str, tuple[Scene, Scene, bool]] = {}


def _reference_scene(sf: SceneFile, conv: conventions.Conventions) -> tuple[Scene, bool]:
    """:func:`conformance.judging.conventions.reference_scene` (scene, mirrored), the same
    Scene object for the same scene and declaration (caches keyed by the Scene object,
    the texture band's shading renders, then hit for every pair of the scene)."""
    k = conventions.key(conv) + sf.name
    hit = _REF_SCENES.get(k)
    if hit is not None and hit[0] is sf.scene:
        return hit[1], hit[2]
    ref_scene, mirrored, _ = conventions.reference_scene(sf.scene, conv)
    if len(_REF_SCENES) >= _REFS_MAX:
        _REF_SCENES.pop(next(iter(_REF_SCENES)))
    _REF_SCENES[k] = (sf.scene, ref_scene, mirrored)
    return ref_scene, mirrored


def _flipped(frame: Frame) -> Frame:
    """A frame's color and mask upside down: in the rows of a mirrored reference render
    (:class:`conformance.judging.conventions.MirroredCamera`)."""
    mask = frame.aovs.get("mask")
    return Frame(color=np.asarray(frame.color)[::-1], depth=None,
                 aovs={} if mask is None else {"mask": np.asarray(mask)[::-1]})


def judge(sf: SceneFile, renderer: str, frame: Frame, ref: Frame,
          conv: conventions.Conventions | None = None) -> tuple[str, dict, dict, str]:
    """Metrics against the reference and the scene's checks -> (verdict, metrics, thresholds, message).

    ``ref`` is the reference for the renderer's conventions ``conv`` (:func:`reference_for`;
    None: the defaults). Its pixels that the declared vertex precision leaves ambiguous,
    and which the frame's coverage explains, are taken from the frame
    (``coverage_either_way_px`` counts those whose coverage differs from the reference's);
    color thresholds widen by the declared format's rounding (:func:`conformance.judging.precision.thresholds`);
    the texture band is that of the reference scene (the mirrored one of origin
    ``bottom-left``, the frame compared upside down)."""
    conv = conv or conventions.DEFAULT
    ref_scene, mirrored = _reference_scene(sf, conv)
    what = (mirrored, conv.vertex_precision, ref_scene.samples, ref_scene.subpixel_bits)  # all the ambiguity sees
    d = precision.derive(frame, ref, ref_scene, conv, mirrored, key=(sf.scene, what))
    m, _ = metrics.compare(frame, d.ref)
    m["coverage_either_way_px"] = float(d.taken_px)
    if any(mesh.material.texture is not None for mesh in sf.scene.meshes):
        from conformance.judging import texture_band  # scipy.ndimage; only textured scenes import it

        settings = texture_band.BandSettings()
        settings = dataclasses.replace(settings, color_abs=settings.color_abs + d.step) if d.step else None
        # the band of the scene the renderer's conventions call for, in that render's rows
        band, _why = texture_band.band_metrics(ref_scene, _flipped(frame) if mirrored else frame, settings)
        m.update(band)
    m.update(_aliasing(sf, frame))
    m["min_color"] = float(frame.color.min())
    # Radiance is non-negative; negative output is usable but wrong, so it fails, not errors.
    thresholds: dict[str, dict[str, Any]] = {
        "min_color": {"min": 0.0, "max": None, "source": "linear RGB radiance is non-negative"}}
    failures = [] if m["min_color"] >= 0 else [
        f"color has {int(np.count_nonzero(frame.color < 0))} negative values (min {m['min_color']:.3g})"]
    who = sf.judged_as(renderer)
    for c in sf.checks_for(renderer):
        source = c.source if who == renderer else f"{c.source} [{who}'s check: {renderer} is named by no check]"
        thresholds[c.metric] = {"min": c.min, "max": c.max, "source": source}
    thresholds = precision.thresholds(thresholds, d)
    for metric, t in thresholds.items():
        if metric == "min_color":
            continue
        v, lo, hi = m.get(metric), t["min"], t["max"]
        if v is None:
            failures.append(f"{metric}: not measurable (the renderer returned no such data)")
            continue
        if lo is not None and not v >= lo:
            failures.append(f"{metric} = {v:.6g} < min {lo:g} (by {lo - v:.3g})")
        if hi is not None and not v <= hi:
            failures.append(f"{metric} = {v:.6g} > max {hi:g} (by {v - hi:.3g})")
    return ("fail" if failures else "pass"), m, thresholds, "; ".join(failures)


def attribute(sf: SceneFile, frame: Frame, ref: Frame, msg: str, metrics_: dict | None = None,
              thresholds_: dict | None = None,
              conv: conventions.Conventions | None = None) -> tuple[list[str], list[dict], str]:
    """Which pipeline stage a failing frame is wrong in (conformance.judging.attribution), from a live
    oracle render: goldens keep no AOVs (face_id, bary, uv, ...), attribution needs them.
    ``metrics_`` and ``thresholds_`` (the judge's): attribution's color tolerance is the bar of
    the failing color check (:func:`conformance.judging.attribution.check_tolerance`);
    ``conv``: the renderer's declared conventions. Advice only: if attribution itself fails,
    the verdict stands and the message says so."""
    from conformance.judging import attribution

    try:
        live = ref if "face_id" in ref.aovs else oracle_render(sf.scene)
        tol = attribution.check_tolerance(metrics_ or {}, thresholds_ or {})
        fs = attribution.attribute(frame, live, sf.scene, color_tol=tol, conv=conv)
    except Exception as e:  # noqa: BLE001 - never turn a verdict into an error
        return [], [], f"{msg} | attribution failed: {type(e).__name__}: {e}"
    if not fs:
        return [], [], msg
    return (attribution.stages(fs), [f.to_json() for f in fs],
            f"{msg} | attribution: {attribution.summary(fs, limit=2)}")


_REFS: dict[tuple, tuple[Scene, Frame, str]] = {}
_REFS_MAX = 16


def reference_for(sf: SceneFile, ref: tuple[Frame, str], conv: conventions.Conventions) -> tuple[Frame, str]:
    """The reference of a renderer with conventions ``conv``: ``ref`` (the scene's golden or
    its live render) when they change nothing, else a live oracle render of
    :func:`conformance.judging.conventions.reference_scene` (the mirrored rule and pattern
    of ``origin = "bottom-left"``, declared sample positions, declared subpixel bits), and
    what it is. When that render equals ``ref`` exactly, ``ref`` is kept."""
    k = (sf.name, conventions.key(conv))
    hit = _REFS.get(k)
    if hit is not None and hit[0] is sf.scene:
        return hit[1], hit[2]
    live, notes = conventions.render_reference(sf.scene, conv)
    if live is None:
        return ref
    g = ref[0]
    same = (np.array_equal(live.color, g.color) and (g.depth is None or np.array_equal(live.depth, g.depth))
            and np.array_equal(live.aovs.get("mask"), g.aovs.get("mask")))
    out = (g, f"{ref[1]} (equal to the render for {'; '.join(notes)})") if same else (
        live, f"live oracle render ({'; '.join(notes)})")
    if len(_REFS) >= _REFS_MAX:
        _REFS.pop(next(iter(_REFS)))
    _REFS[k] = (sf.scene, *out)
    return out


def reference(sf: SceneFile, timeout: float | None = None) -> tuple[Frame | None, str]:
    """What a scene is judged against: its golden, else a live oracle render (and why).

    ``(None, message)`` when the golden fails its sha256 or its pin
    (:class:`conformance.golden.GoldenError`), or when the live render goes past a
    render's memory or time limit (``timeout``: the run's, default the worker's;
    :mod:`conformance.runner.limits`): every pair of the scene is then ``error`` with that
    message, never judged against a stand-in."""
    from conformance.runner.limits import LimitExceeded, limited
    from conformance.runner.worker import DEFAULT_TIMEOUT_S

    try:
        g, why = golden.load_golden(sf)
    except golden.GoldenError as e:
        return None, str(e)
    if g is None:
        try:
            with limited(f"the reference render of {sf.name}", DEFAULT_TIMEOUT_S if timeout is None else timeout):
                live = oracle_render(sf.scene)
        except LimitExceeded as e:
            return None, f"no reference: {e}"
        return live, f"live oracle render ({why})"
    return g, "golden (unpinned: a custom GFX_ORACLE_GOLDEN_DIR)" if why == "unpinned" else "golden"
