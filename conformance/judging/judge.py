"""Judging one frame: is it usable, what it measures against its reference, the verdict,
and which pipeline stage a failure is attributed to."""

from __future__ import annotations

from typing import Any

import numpy as np

from conformance import golden
from conformance.judging import metrics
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
    (notes/metrics.md: values within 3 dB of the floor count as alias-free)."""
    ref = golden.load_reference(sf)
    if ref is None or min(frame.color.shape[:2]) < 8:
        return {}
    r = metrics.luminance(ref.color)
    if sf.name not in _FLOORS:
        _FLOORS[sf.name] = float(metrics.aliasing_floor(r).ae_db)
    return {"ae_db": float(metrics.aliasing_energy(metrics.luminance(frame.color), r).ae_db),
            "ae_floor_db": _FLOORS[sf.name]}


def judge(sf: SceneFile, renderer: str, frame: Frame, ref: Frame) -> tuple[str, dict, dict, str]:
    """Metrics against the reference and the scene's checks -> (verdict, metrics, thresholds, message)."""
    m, _ = metrics.compare(frame, ref)
    if any(mesh.material.texture is not None for mesh in sf.scene.meshes):
        from conformance.judging import texture_band  # scipy.ndimage; only textured scenes import it

        band, _why = texture_band.band_metrics(sf.scene, frame)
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
        v = m.get(c.metric)
        if v is None:
            failures.append(f"{c.metric}: not measurable (the renderer returned no such data)")
            continue
        if c.min is not None and not v >= c.min:
            failures.append(f"{c.metric} = {v:.6g} < min {c.min:g} (by {c.min - v:.3g})")
        if c.max is not None and not v <= c.max:
            failures.append(f"{c.metric} = {v:.6g} > max {c.max:g} (by {v - c.max:.3g})")
    return ("fail" if failures else "pass"), m, thresholds, "; ".join(failures)


def attribute(sf: SceneFile, frame: Frame, ref: Frame, msg: str) -> tuple[list[str], list[dict], str]:
    """Which pipeline stage a failing frame is wrong in (conformance.judging.attribution), from a live
    oracle render: goldens keep no AOVs (face_id, bary, uv, ...), attribution needs them.
    Advice only: if attribution itself fails, the verdict stands and the message says so."""
    from conformance.judging import attribution

    try:
        live = ref if "face_id" in ref.aovs else oracle_render(sf.scene)
        fs = attribution.attribute(frame, live, sf.scene)
    except Exception as e:  # noqa: BLE001 - never turn a verdict into an error
        return [], [], f"{msg} | attribution failed: {type(e).__name__}: {e}"
    if not fs:
        return [], [], msg
    return (attribution.stages(fs), [f.to_json() for f in fs],
            f"{msg} | attribution: {attribution.summary(fs, limit=2)}")


def reference(sf: SceneFile) -> tuple[Frame, str]:
    """What a scene is judged against: its golden, else a live oracle render (and why)."""
    g, why = golden.load_golden(sf)
    if g is None:
        return oracle_render(sf.scene), f"live oracle render ({why})"
    return g, "golden"
