"""``conformance sweep``: choose the families, measure every ladder, write sweep.json, the
tables and the plots."""

from __future__ import annotations

import fnmatch
import json
import math
import os
import platform
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from conformance.scene import SceneError, SceneFile, load_scene, scene_names
from conformance.sweep.analysis import mark_pareto, tables, tables_markdown
from conformance.sweep.common import MIN_REPEATS, ReferenceOptions, SweepError
from conformance.sweep.measure import measure_renderer
from conformance.sweep.plot import plot
from conformance.sweep.registry import REGISTRY, Scorer, families


def select_families(patterns: Sequence[str] | None, ladders: Sequence[str] | None = None) -> dict[str, SceneFile]:
    """family -> the scene its ladders start from, for the scenes ``patterns`` match
    (names or globs of canonical scenes, or .toml paths whose name starts like a family)."""
    ladders = tuple(ladders or REGISTRY)
    bad = [x for x in ladders if x not in REGISTRY]
    if bad:
        raise SweepError(f"unknown ladder {bad[0]!r}; use {', '.join(REGISTRY)}")
    fams = {f.name: f for f in families().values() if f.ladder in ladders}
    chosen: dict[str, SceneFile] = {}
    if not patterns:
        return {name: load_scene(f.base) for name, f in fams.items()}
    names = scene_names()
    for pat in patterns:
        if pat.endswith(".toml"):
            sf = load_scene(pat)
            hit = [f for f in fams.values() if f.covers(sf.name)]
            if not [f for f in families().values() if f.covers(sf.name)]:
                raise SweepError(f"--scene {pat}: {sf.name!r} is not a sweepable scene; families: "
                                 f"{', '.join(families())}")
            for f in hit:
                chosen.setdefault(f.name, sf)
            continue
        hits = [n for n in names if fnmatch.fnmatchcase(n, pat)]
        if not hits:
            raise SweepError(f"--scene {pat!r} matches no scene")
        for n in hits:
            for f in fams.values():
                if f.covers(n) and f.name not in chosen:
                    chosen[f.name] = load_scene(f.base if f.base in hits else n)
    if not chosen:
        raise SweepError(f"--scene {' '.join(patterns)}: no sweepable scene (families: "
                         f"{', '.join(f + '*' for f in families())})")
    return chosen


def _machine() -> dict[str, Any]:
    cpu = platform.processor() or ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"platform": platform.platform(), "python": platform.python_version(), "numpy": np.__version__,
            "cpu": cpu or "unknown CPU", "cpus": os.cpu_count()}


def _load() -> str:
    try:
        return " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        return "n/a"


def run_sweep(out: Path, patterns: Sequence[str] | None = None, renderers: Sequence[str] = ("oracle", "pyrender"),
              repeats: int = MIN_REPEATS, quick: bool = False, ladders: Sequence[str] | None = None,
              settings: dict[str, Sequence[str]] | None = None, coverage_factor: int = 8, texture_factor: int = 4,
              texture_samples: str = "ssaa2", log: Callable[[str], None] | None = None) -> dict:
    """Run the ladders, write ``out/sweep.json``, the plots and ``out/tables.md``; return
    the sweep.json content. ``settings`` limits a ladder (``{"coverage": ["point", ...]}``)."""
    from conformance.runner import git_commit

    if repeats < MIN_REPEATS:
        raise SweepError(f"--repeats must be >= {MIN_REPEATS} (a median of at least 5 runs), got {repeats}")
    try:
        chosen = select_families(patterns, ladders)
    except SceneError as e:
        raise SweepError(str(e)) from None
    out.mkdir(parents=True, exist_ok=True)
    settings = settings or {}
    opts = ReferenceOptions(coverage_factor, texture_factor, texture_samples)
    fam_of = families()
    meta: dict[str, Any] = {"date": time.strftime("%Y-%m-%d %H:%M:%S %Z"), "git_commit": git_commit(),
                            "machine": {**_machine(), "load_before": _load()}, "repeats": repeats,
                            "timing": ("median and interquartile range of `repeats` renders after one warm-up, "
                                       "timed inside the renderer's worker process around render(scene) only"),
                            "renderers": {}, "references": {}}
    points: list[dict] = []
    scorers: dict[str, Scorer] = {}
    prepared: dict[str, Any] = {}
    for name, sf in chosen.items():
        fam = fam_of[name]
        lad = REGISTRY[fam.ladder]
        if lad.in_process:
            if log:
                log(f"{lad.name} {name} ({sf.name}) ...")
            pts, info = fam.points(name, sf, repeats, quick, settings.get(lad.name))
            points += pts
            meta["references"][name] = info
            continue
        if log:
            log(f"reference for {name} ({sf.name}) ...")
        prepared[name] = lad.prepare(fam, sf, repeats, quick, settings.get(lad.name))
        sc = lad.scorer(fam, sf, opts)
        scorers[name] = sc
        meta["references"][name] = {**sc.info, "floor": sc.floor, "metric": sc.metric}
    for spec in renderers:
        jobs = [j for name, sf in chosen.items() if name in scorers
                for j in REGISTRY[fam_of[name].ladder].jobs(fam_of[name], sf, spec, quick,
                                                            settings.get(fam_of[name].ladder), prepared[name])]
        if not jobs:
            continue
        rmeta, measured = measure_renderer(spec, jobs, repeats, log=log)
        meta["renderers"][spec] = rmeta
        for job, rec, frame in measured:
            p = {"ladder": job.ladder, "family": job.family, "scene": job.scene_name, "renderer": spec,
                 "series": job.series, "setting": job.setting, **rec}
            sc = scorers[job.family]
            p["metric"], p["floor"] = sc.metric, sc.floor
            if rec.get("status") == "ok":
                try:
                    p["error"], p["extra"] = sc.score_frame(frame)
                except Exception as e:  # noqa: BLE001 - a frame the metric cannot score is that point's error
                    p.update(status="error", message=f"cannot score: {type(e).__name__}: {e}", error=None)
            else:
                p["error"] = None
            points += REGISTRY[job.ladder].finish(p, sc, prepared[job.family])
    mark_pareto(points)
    meta["machine"]["load_after"] = _load()
    tab = tables(points)
    doc = {**meta, "points": points, "tables": tab, "plots": plot(points, out, meta)}
    (out / "sweep.json").write_text(json.dumps(_finite(doc), indent=1, sort_keys=True, default=_json_default,
                                               allow_nan=False) + "\n")
    (out / "tables.md").write_text(tables_markdown(tab, meta))
    return doc


def _finite(v: Any) -> Any:
    """Strict JSON: non-finite floats become null (NaN) or the strings "inf" / "-inf"."""
    if isinstance(v, float) and not math.isfinite(v):
        return None if math.isnan(v) else ("inf" if v > 0 else "-inf")
    if isinstance(v, dict):
        return {k: _finite(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_finite(x) for x in v]
    return v


def _json_default(o: Any) -> Any:
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON serializable: {type(o).__name__}")
