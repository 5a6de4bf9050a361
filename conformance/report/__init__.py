"""Static HTML reports: ``index.html`` (the scene x renderer matrix) and one page per scene.

``build(out)`` reads ``out/results.jsonl``, ``out/run.json`` and the frames the runner
saved under ``out/frames/<scene>/<renderer>.npz`` (and a pair's own reference,
``<renderer>.reference.npz``, where it was judged against one) and writes ``out/index.html``,
``out/scenes/<scene>.html`` and ``out/images/<scene>/*.png|svg``. The folder is
self-contained and publishable as is: relative links only, no external resources (a
Content-Security-Policy forbids them and any script but the report's own, by hash).
Every string that comes from a scene file or a renderer goes through Jinja2's
autoescaping; templates never mark data ``|safe``.

Robust to partial input: missing or unreadable frames, unavailable renderers, error
verdicts, NaN or infinite metrics, scenes without a reference frame, a truncated last line
of ``results.jsonl`` (a run still writing, or killed) and a missing ``run.json`` all give
a report that says what is missing.
"""

from __future__ import annotations

import base64
import hashlib
import json
import math
import os
import shutil
import time
from pathlib import Path
from typing import Any

from jinja2 import Environment, FileSystemLoader

from conformance.judging.conventions import describe_json
from conformance.runner import record as _record

TEMPLATES = Path(__file__).parent / "templates"
#: Display order of verdicts (counts, legends): the runner's one vocabulary.
VERDICTS = _record.VERDICTS
#: What "show only failures" keeps: the verdicts that make a run exit 1.
FAILING = tuple(sorted(_record.EXIT_FAILING))
#: Scenes whose name starts with one of these (or whose topic mentions aliasing) get the
#: aliasing residual and spectra.
ALIASING_PREFIXES = ("jaggies_", "siemens_star", "zone_plate", "slivers_", "texture_minification")
#: A pass cell shows the check that used the largest share of its tolerance; for min
#: bounds on these metrics the share is measured from the ideal value.
IDEAL = {"ssim": 1.0}
#: Default on-screen size (CSS px) of the longest image side: zoom = round(this / side), >= 1.
TARGET_PX = 256
ZOOMS = (1, 2, 3, 4, 6, 8)
#: Draw the scenes' images in worker processes when there are at least this many pairs to
#: draw: a spawned worker costs about 0.5 s of imports before its first image, and a pair
#: about 25 ms (73 oracle pairs: 1.40 s serial, 1.61 s in two workers; 191 pairs of three
#: renderers: 4.1-4.8 s serial, 3.8 s in two workers; docs/BENCHMARKS.md).
PARALLEL_MIN_PAIRS = 100


# --------------------------------------------------------------------------- names and numbers
def slug(name: str) -> str:
    """A file and URL safe name: ASCII letters, digits, ``-_.``; never starting with a dot."""
    s = "".join(ch if (ch.isascii() and ch.isalnum()) or ch in "-_." else "_" for ch in str(name))
    if not s or s[0] == ".":
        s = "_" + s
    if len(s) > 80:
        s = s[:64] + "_" + hashlib.sha256(str(name).encode()).hexdigest()[:12]
    return s


def frame_names(name: str) -> list[str]:
    """Names the runner may have saved a scene's or renderer's frames under
    (``conformance.runner.save_frame``: its ``safe_name``, and the older plain forms)."""
    names = []
    try:
        from conformance.runner import safe_name

        names.append(safe_name(name))
    except ImportError:  # an older runner
        pass
    names += ["".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in name), name]
    return list(dict.fromkeys(n for n in names if n))


def _unique(names: list[str], reserved: tuple[str, ...] = ()) -> dict[str, str]:
    """name -> slug, distinct for distinct names (and different from ``reserved``)."""
    taken, out = set(reserved), {}
    for n in names:
        base = slug(n)
        s, i = base, 1
        while s in taken:
            i += 1
            s = f"{base}_{i}"
        taken.add(s)
        out[n] = s
    return out


def num(v: Any) -> float | None:
    """A metric value as float: numbers as is, None (NaN in results.jsonl) -> nan,
    "inf"/"-inf"/"nan" strings -> floats; anything else -> None (not a number)."""
    if isinstance(v, bool):
        return float(v)
    if isinstance(v, (int, float)):
        return float(v)
    if v is None:
        return math.nan
    if isinstance(v, str) and v.strip().lower() in ("inf", "+inf", "-inf", "nan", "infinity", "-infinity"):
        return float(v.strip().lower().replace("infinity", "inf"))
    return None


def fmt(v: Any) -> str:
    """A number for people (6 significant digits, NaN, +-inf); other values as text."""
    x = num(v)
    if x is None:
        return str(v)
    if math.isnan(x):
        return "NaN"
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    if x == int(x) and abs(x) < 1e15:
        return str(int(x))
    return f"{x:.6g}"


def _bounds(th: Any) -> list[tuple[str, float]]:
    if not isinstance(th, dict):
        return []
    out = []
    for b in ("min", "max"):
        x = num(th.get(b))
        if th.get(b) is not None and x is not None and not math.isnan(x):
            out.append((b, x))
    return out


def _used(metric: str, v: float | None, bound: str, b: float) -> float:
    """Share of the tolerance a value uses: 0 ideal, 1 at the threshold, > 1 violated."""
    if v is None or math.isnan(v):
        return math.inf
    if bound == "max":
        if v > b:
            return math.inf if b <= 0 else max(v / b, 1.0 + 1e-12)
        return 0.0 if v <= 0 else (v / b if b > 0 else 0.0)
    if v < b:
        ideal = IDEAL.get(metric)
        if ideal is not None and ideal > b:
            return (ideal - v) / (ideal - b)
        return math.inf if v <= 0 else max(b / v if b > 0 else math.inf, 1.0 + 1e-12)
    ideal = IDEAL.get(metric)
    if ideal is not None and ideal > b:
        return max(0.0, (ideal - v) / (ideal - b))
    if math.isinf(v) or b <= 0:
        return 0.0
    return b / v if v > 0 else 0.0


def check_rows(r: dict) -> list[dict]:
    """The metrics table of a pair: every metric, with its threshold, source and status."""
    metrics = r.get("metrics") if isinstance(r.get("metrics"), dict) else {}
    ths = r.get("thresholds") if isinstance(r.get("thresholds"), dict) else {}
    rows = []
    for k in list(metrics) + [k for k in ths if k not in metrics]:
        th = ths.get(k)
        v = num(metrics.get(k)) if k in metrics else None
        bounds = _bounds(th)
        status = ""
        if bounds:
            bad = [b for b, x in bounds if _used(k, v, b, x) > 1.0]
            status = "violated" if bad else "ok"
        text = fmt(metrics[k]) if k in metrics else "not measured"
        rows.append({"metric": str(k), "value": text, "status": status,
                     "bound": " and ".join(("\u2265 " if b == "min" else "\u2264 ") + fmt(x) for b, x in bounds),
                     "source": str(th.get("source") or "") if isinstance(th, dict) else ""})
    return rows


def worst_metric(r: dict) -> str:
    """The cell text: for pass and fail, the check that used the largest share of its
    tolerance (the most violated one for fail); otherwise the message's first line."""
    verdict = r.get("verdict")
    ths = r.get("thresholds") if isinstance(r.get("thresholds"), dict) else {}
    metrics = r.get("metrics") if isinstance(r.get("metrics"), dict) else {}
    if verdict in ("pass", "fail") and ths:
        best, text = -1.0, ""
        for k in sorted(ths, key=lambda k: k == "min_color"):  # the implicit check loses ties
            v = num(metrics.get(k)) if k in metrics else None
            for b, x in _bounds(ths[k]):
                used = _used(k, v, b, x)
                if used > best:
                    shown = fmt(metrics[k]) if k in metrics else "not measured"
                    best, text = used, f"{k} = {shown} ({b} {fmt(x)})"
        if text:
            return text
    return _first_line(r.get("message"))


def _first_line(msg: Any, n: int = 140) -> str:
    line = str(msg or "").strip().split("\n")[0]
    return line if len(line) <= n else line[: n - 1] + "\u2026"


def _vclass(verdict: Any) -> str:
    """The CSS class of a verdict (``v-<class>``)."""
    return {"n/a": "na"}.get(verdict, verdict) if verdict in VERDICTS else "unknown"


def is_aliasing_scene(name: str, topic: str) -> bool:
    return "alias" in (topic or "").lower() or str(name).startswith(ALIASING_PREFIXES)


# --------------------------------------------------------------------------- input
def load_results(out: Path, warnings: list[str] | None = None) -> list[dict]:
    """The judge's records of ``out/results.jsonl`` (:func:`conformance.runner.record.read_results`:
    verified with the run's key where this machine has it; unreadable, unsigned or
    ill-typed lines are skipped and noted, one record per pair)."""
    p = Path(out) / "results.jsonl"
    warnings = warnings if warnings is not None else []
    if not p.exists():
        warnings.append("results.jsonl is missing: no pairs to show")
        return []
    return _record.read_results(p, _record.run_key(Path(out)), warnings, strict=False)


def _load_meta(out: Path, warnings: list[str]) -> dict:
    p = out / "run.json"
    if not p.exists():
        warnings.append("run.json is missing: run metadata unknown")
        return {}
    try:
        m = json.loads(p.read_text(errors="replace"))
    except json.JSONDecodeError as e:
        warnings.append(f"run.json is not valid JSON ({e.msg}): run metadata unknown")
        return {}
    return m if isinstance(m, dict) else {}


# --------------------------------------------------------------------------- templates
def _env() -> Environment:
    # autoescape every {{ }} (also in templates without an .html suffix); report.css and the
    # .js templates hold no data and are inlined verbatim ({% include %}), hashed for the CSP
    return Environment(loader=FileSystemLoader(TEMPLATES), autoescape=True, trim_blocks=True, lstrip_blocks=True)


def _csp(env: Environment, script: str) -> dict:
    """The Content-Security-Policy allowing exactly the inlined report.css and ``script``."""

    def h(text: str) -> str:
        return "'sha256-" + base64.b64encode(hashlib.sha256(text.encode()).digest()).decode() + "'"

    css = env.get_template("report.css").render()
    js = env.get_template(script).render()
    policy = (f"default-src 'none'; img-src 'self'; style-src {h(css)}; script-src {h(js)}; "
              "base-uri 'none'; form-action 'none'")
    return {"csp": policy, "script_name": script}


# --------------------------------------------------------------------------- build
def _scene_list(results: list[dict], meta: dict) -> tuple[list[str], dict[str, dict]]:
    smeta = {}
    for s in meta.get("scenes") or []:
        if isinstance(s, dict) and isinstance(s.get("name"), str):
            smeta[s["name"]] = s
    names = list(smeta) + [n for n in dict.fromkeys(r["scene"] for r in results) if n not in smeta]
    return names, smeta


def _renderer_list(results: list[dict], meta: dict) -> list[str]:
    """The run's renderers in the order the command named them, then any other in the results."""
    known = meta.get("renderers") if isinstance(meta.get("renderers"), dict) else {}
    cfg = meta.get("config") if isinstance(meta.get("config"), dict) else {}
    named = [k for k in cfg.get("renderers") or [] if isinstance(k, str)]
    return list(dict.fromkeys(named + [r["renderer"] for r in results] + [k for k in known if isinstance(k, str)]))


def scene_jobs(out: Path, img_root: Path, scenes: list[str], renderers: list[str], cells: dict,
               topics: dict[str, str]) -> list[dict]:
    """One drawing job per scene (:func:`conformance.report.assets.scene_assets`): its pairs'
    results ``cells[(scene, renderer)]`` and where its images go (``img_root/<slug>``)."""
    scene_slug = _unique(scenes)
    rslug = _unique(renderers, reserved=("golden", "spectra"))
    return [{"out": str(out), "img_dir": str(img_root / scene_slug[s]), "scene": s, "slug": scene_slug[s],
             "aliasing": is_aliasing_scene(s, str(topics.get(s) or "")),
             "pairs": [(rn, rslug[rn], frame_names(rn), cells[(s, rn)]) for rn in renderers if (s, rn) in cells]}
            for s in scenes]


def _renderer_rows(renderers: list[str], meta: dict, results: list[dict]) -> list[dict]:
    known = meta.get("renderers") if isinstance(meta.get("renderers"), dict) else {}
    rows = []
    for spec in renderers:
        info = known.get(spec) if isinstance(known.get(spec), dict) else {}
        cfg = info.get("info") if isinstance(info.get("info"), dict) else {}
        counts = {v: sum(1 for r in results if r["renderer"] == spec and r.get("verdict") == v) for v in VERDICTS}
        declared = info.get("conventions")
        conv = [("conventions", describe_json(declared))] if isinstance(declared, dict) else []
        rows.append({"spec": spec, "name": str(info.get("name") or spec), "known": bool(info),
                     "available": bool(info.get("available")), "reason": str(info.get("reason") or ""),
                     "capabilities": [str(c) for c in (info.get("capabilities") or [])],
                     "info": [(str(k), str(v)) for k, v in cfg.items()] + conv, "counts": counts})
    return rows


def security_notes(meta: dict, results: list[dict]) -> list[str]:
    """What the report must say loudly (docs/SECURITY.md): candidates that ran without a
    sandbox (run.json's ``info.sandbox`` is ``none: <why>``) and flagged pairs."""
    known = meta.get("renderers") if isinstance(meta.get("renderers"), dict) else {}
    notes = []
    for spec, info in known.items():
        cfg = info.get("info") if isinstance(info, dict) and isinstance(info.get("info"), dict) else {}
        sb = str(cfg.get("sandbox", ""))
        if sb.startswith("none:"):
            notes.append(f"renderer {spec} ran WITHOUT A SANDBOX ({sb[len('none:'):].strip()}): "
                         "its verdicts are only as trustworthy as its code")
    flagged: dict[str, dict[str, int]] = {}
    for r in results:
        for f in r.get("flags") or []:
            by = flagged.setdefault(str(r.get("renderer")), {})
            by[str(f)] = by.get(str(f), 0) + 1
    for spec, fs in flagged.items():
        for f, n in fs.items():
            notes.append(f"renderer {spec} is flagged: {f} ({n} pair{'s' if n != 1 else ''})")
    return notes


def _run_rows(meta: dict) -> list[tuple[str, str]]:
    mach = meta.get("machine") if isinstance(meta.get("machine"), dict) else {}
    t = num(meta.get("total_time_s"))
    rows = [("suite version", meta.get("suite_version")), ("oracle version", meta.get("oracle_version")),
            ("git commit", meta.get("git_commit")), ("date", meta.get("date")),
            ("total time", f"{t:.1f} s" if t is not None and math.isfinite(t) else None),
            ("machine", mach.get("platform")), ("CPUs", mach.get("cpus")), ("Python", mach.get("python"))]
    rows += [(f"machine: {k}", v) for k, v in mach.items() if k not in ("platform", "cpus", "python")]
    return [(k, "unknown" if v is None or v == "" else str(v)) for k, v in rows]


def build(out: Path, staged: Path | None = None) -> Path:
    """(Re)build the HTML report in ``out``; returns the path of ``index.html``.

    Writes into a fresh folder first and swaps ``images/``, ``scenes/`` and ``index.html``
    in at the end, so a failed build leaves the previous report in place. ``staged``: a
    folder of scene images drawn while the run went on (:mod:`conformance.report.prefetch`),
    reused like the previous build's where their key matches.
    """
    from conformance.report import assets

    t0 = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    warnings: list[str] = []
    results = load_results(out, warnings)
    meta = _load_meta(out, warnings)
    scenes, smeta = _scene_list(results, meta)
    renderers = _renderer_list(results, meta)
    cells = {}
    for r in results:
        if (r["scene"], r["renderer"]) in cells:
            warnings.append(f"results.jsonl has {r['scene']} x {r['renderer']} more than once: the last one is shown")
        cells[(r["scene"], r["renderer"])] = r
    scene_slug = _unique(scenes)
    rslug = _unique(renderers, reserved=("golden", "spectra"))

    tmp = out / f".report-build-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    (tmp / "images").mkdir(parents=True)
    (tmp / "scenes").mkdir()
    try:
        assets.write_colorbars(tmp / "images")
        jobs = scene_jobs(out, tmp / "images", scenes, renderers, cells,
                          {s: str(smeta.get(s, {}).get("topic") or "") for s in scenes})
        scene_assets = _scene_assets(out, tmp, jobs, staged)
        env = _env()
        _write_scene_pages(tmp / "scenes", scenes, renderers, cells, smeta, meta, scene_assets, scene_slug, rslug, env)
        counts = {v: sum(1 for r in results if r.get("verdict") == v) for v in VERDICTS}
        other = len(results) - sum(counts.values())
        rows = _index_rows(scenes, renderers, cells, smeta, scene_assets, scene_slug, rslug)
        build_s = time.perf_counter() - t0
        html = env.get_template("index.html").render(
            rows=rows, renderers=_renderer_rows(renderers, meta, results), run=_run_rows(meta), counts=counts,
            other=other, warnings=warnings + [w for a in scene_assets for w in a.get("warnings", [])],
            security=security_notes(meta, results),
            n_failing=sum(1 for r in rows if r["failing"]), build_s=build_s,
            speed=(out / "sweep" / "sweep.json").exists(), power=power_published(), **_csp(env, "index.js"))
        (tmp / "index.html").write_text(html, encoding="utf-8")
        _speed_page(out, tmp, env)
        _power_page(tmp, env)
        for page in ("speed.html", "power.html"):
            if (tmp / page).exists():
                os.replace(tmp / page, out / page)
        for d in ("images", "scenes"):
            shutil.rmtree(out / d, ignore_errors=True)
            os.replace(tmp / d, out / d)
        os.replace(tmp / "index.html", out / "index.html")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return out / "index.html"


def _write_scene_pages(pages: Path, scenes: list[str], renderers: list[str], cells: dict, smeta: dict, meta: dict,
                       scene_assets: list[dict], scene_slug: dict[str, str], rslug: dict[str, str], env) -> None:
    """One page per scene into ``pages``: every renderer's verdict, checks and figures."""
    page_env = _csp(env, "scene.js")
    tpl = env.get_template("scene.html")
    for i, (s, a) in enumerate(zip(scenes, scene_assets, strict=True)):
        m = smeta.get(s, {})
        entries = []
        for rn in renderers:
            r = cells.get((s, rn))
            if r is None:
                continue
            e = a["entries"].get(rn, {"figures": [], "notes": [], "extra": []})
            entries.append({
                "spec": rn, "anchor": "r-" + rslug[rn], "verdict": str(r.get("verdict") or "unknown"),
                "vclass": _vclass(r.get("verdict")), "message": str(r.get("message") or ""),
                "time": _time(r.get("time_s")), "passes": [str(p) for p in (r.get("passes") or [])],
                "reference": str(r.get("reference") or ""), "rows": check_rows(r),
                "reference_frame": str(r.get("reference_frame") or ""),
                "flags": [str(f) for f in (r.get("flags") or [])], "expectation": str(r.get("expectation") or ""),
                "judged": str(r.get("judged") or ""),
                "attempts": r["attempts"] if isinstance(r.get("attempts"), int) else 1, **e})
        prev_s = scenes[i - 1] if i > 0 else None
        next_s = scenes[i + 1] if i + 1 < len(scenes) else None
        html = tpl.render(
            scene=s, meta={"topic": str(m.get("topic") or ""), "description": str(m.get("description") or ""),
                           "requires": [str(x) for x in (m.get("requires") or [])],
                           "reference": str(m.get("reference") or "")},
            entries=entries, a=a, run=_run_rows(meta), zooms=ZOOMS, **page_env,
            prev={"name": prev_s, "page": scene_slug[prev_s] + ".html"} if prev_s else None,
            next={"name": next_s, "page": scene_slug[next_s] + ".html"} if next_s else None)
        (pages / f"{scene_slug[s]}.html").write_text(html, encoding="utf-8")


def _index_rows(scenes: list[str], renderers: list[str], cells: dict, smeta: dict, scene_assets: list[dict],
                scene_slug: dict[str, str], rslug: dict[str, str]) -> list[dict]:
    """The index matrix: a row per scene, a cell per renderer (verdict, link, thumbnail)."""
    rows = []
    for s, a in zip(scenes, scene_assets, strict=True):
        thumbs = thumbnails(a)
        row_cells = []
        for rn in renderers:
            r = cells.get((s, rn))
            if r is None:
                row_cells.append(None)
                continue
            row_cells.append({"verdict": str(r.get("verdict") or "unknown"), "vclass": _vclass(r.get("verdict")),
                              "href": f"scenes/{scene_slug[s]}.html#r-{rslug[rn]}", "worst": worst_metric(r),
                              "title": str(r.get("message") or ""), "time": _time(r.get("time_s")),
                              "flags": [str(f) for f in (r.get("flags") or [])], "thumb": thumbs.get(rn),
                              "expectation": str(r.get("expectation") or "")})
        failing = any(c and c["verdict"] in FAILING for c in row_cells)
        rows.append({"scene": s, "page": f"scenes/{scene_slug[s]}.html", "failing": failing,
                     "topic": str(smeta.get(s, {}).get("topic") or ""), "cells": row_cells,
                     "thumb": thumbs.get("golden")})
    return rows


def thumbnails(a: dict) -> dict[str, str]:
    """Frame label (``golden`` or a renderer spec) -> the index page's relative link to the
    PNG of that frame the scene page shows (its side-by-side strip)."""
    out = {}
    for f in a.get("strip") or []:
        src = str(f.get("src") or "")
        if src.startswith("../images/"):
            out[str(f.get("label"))] = src[len("../"):]
    return out


def _speed_page(out: Path, tmp: Path, env: Environment) -> None:
    """``speed.html`` from a sweep written to ``out/sweep`` (conformance sweep --out OUT/sweep)."""
    sweep_dir = out / "sweep"
    if not (sweep_dir / "sweep.json").exists():
        return
    try:
        doc = json.loads((sweep_dir / "sweep.json").read_text())
    except (OSError, ValueError):
        return
    machine = doc.get("machine") or doc.get("meta", {}).get("machine") or {}
    from conformance.sweep import LADDERS

    refs = doc.get("references") or {}
    sections: dict[str, list[dict]] = {}
    for rec in sorted(doc.get("plots") or [], key=lambda r: r.get("png", "")):
        png = rec.get("png") if isinstance(rec, dict) else None
        if not png or "/" in png or not (sweep_dir / png).is_file():
            continue
        ladder, family = str(rec.get("ladder", "other")), str(rec.get("family", ""))
        ref = refs.get(family.removesuffix("_depth"), {})
        sections.setdefault(ladder, []).append({"src": f"sweep/{png}", "name": png.removesuffix(".png"),
                                                "reference": ref.get("reference", "")})
    groups = [{"ladder": k, "plots": v} for k, v in sorted(sections.items(), key=lambda kv: (
        LADDERS.index(kv[0]) if kv[0] in LADDERS else len(LADDERS)))]
    tables = (sweep_dir / "tables.md").read_text() if (sweep_dir / "tables.md").exists() else ""
    html = env.get_template("speed.html").render(groups=groups, tables=tables, machine=json.dumps(machine),
                                                  **_csp(env, "speed.js"))
    (tmp / "speed.html").write_text(html, encoding="utf-8")


def power_published() -> bool:
    """Whether a power measurement ships with the suite (the index links ``power.html``)."""
    from conformance.report import power

    return power.JSON.is_file()


def _power_page(tmp: Path, env: Environment) -> None:
    """``power.html``: the suite's detection and right-stage rates per stage
    (:mod:`conformance.report.power`), when a measurement is published."""
    from conformance.report import power

    doc = power.load()
    if not doc:
        return
    rows = [{**r, "total": False} for r in doc.get("stages", [])] + [{"stage": "all", **doc["total"], "total": True}]
    for r in rows:
        r["detection"], r["right_stage"] = f"{r['detection']:.0%}", f"{r['right_stage']:.0%}"
    html = env.get_template("power.html").render(rows=rows, mutants=doc.get("mutants", []), **_csp(env, "power.js"))
    (tmp / "power.html").write_text(html, encoding="utf-8")


def _time(t: Any) -> str:
    x = num(t)
    if t is None or x is None or not math.isfinite(x):
        return ""
    return f"{x * 1000:.1f} ms" if x < 1 else f"{x:.2f} s"


#: Where a scene's image folder records what it was drawn from (see :func:`_scene_assets`).
ASSETS_KEY_FILE = ".assets.json"
#: Result fields the scene images do not depend on (a re-run changes them every time:
#: the render time, the line's place in the file and its signature, keyed per run).
VOLATILE_FIELDS = ("time_s", "seq", "mac")


def _code_digest() -> str:
    """Digest of the modules that draw a scene's images: a change redraws everything."""
    here = Path(__file__).resolve().parent
    h = hashlib.sha256()
    for p in sorted([*here.glob("*.py"), here.parent / "judging" / "metrics.py"]):
        h.update(p.name.encode() + p.read_bytes())
    return h.hexdigest()


def _job_key(job: dict, code: str) -> str:
    """What one scene's images depend on: the scene, its slug, the results lines of its
    pairs (without :data:`VOLATILE_FIELDS`), the bytes of every frame file the drawing
    reads (its golden, each pair's frame and own reference) and the drawing code."""
    from conformance.report import assets

    h = hashlib.sha256(code.encode())
    pairs = [[spec, rs, fb, {k: v for k, v in r.items() if k not in VOLATILE_FIELDS}]
             for spec, rs, fb, r in job["pairs"]]
    h.update(json.dumps([job["scene"], job["slug"], job["aliasing"], pairs], sort_keys=True, default=str).encode())
    out = Path(job["out"])
    for bases in [["golden"], *(fb for _, _, fb, _ in job["pairs"])]:
        p = assets._frame_path(out, job["scene"], bases)
        h.update(b"-" if p is None else hashlib.sha256(p.read_bytes()).digest())
    for _, _, _, r in job["pairs"]:  # each pair's own reference, where it has one
        p = assets.own_reference_path(out, r.get("reference_frame")) if r.get("reference_frame") else None
        h.update(b"-" if p is None else hashlib.sha256(p.read_bytes()).digest())
    return h.hexdigest()


def _reuse(old: Path, new: Path, key: str) -> dict | None:
    """The previous build's result for this scene when its key matches, its images linked
    (or copied) into the new build; None otherwise."""
    try:
        rec = json.loads((old / ASSETS_KEY_FILE).read_text())
        if rec.get("key") != key:
            return None
        try:
            shutil.copytree(old, new, copy_function=os.link)
        except OSError:  # no hard links here (another file system)
            shutil.rmtree(new, ignore_errors=True)
            shutil.copytree(old, new)
        return rec["result"]
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        shutil.rmtree(new, ignore_errors=True)
        return None


def _scene_assets(out: Path, tmp: Path, jobs: list[dict], staged: Path | None = None) -> list[dict]:
    """Every scene's images and page data: reused from the previous build (or ``staged``)
    where nothing they depend on changed (:func:`_job_key`), drawn (in worker processes)
    otherwise."""
    import sys

    from conformance.report import assets

    code = _code_digest()
    keys, results, todo = [], [None] * len(jobs), []
    for i, job in enumerate(jobs):
        try:
            keys.append(_job_key(job, code))
        except OSError:
            keys.append(None)
        if keys[i] is not None:
            results[i] = _reuse(out / "images" / job["slug"], Path(job["img_dir"]), keys[i])
        if results[i] is None and keys[i] is not None and staged is not None:
            results[i] = _reuse(staged / job["slug"], Path(job["img_dir"]), keys[i])
        if results[i] is None:
            todo.append(i)
    if todo:
        print(f"report: drawing the images of {len(todo)} of {len(jobs)} scenes "
              f"({len(jobs) - len(todo)} unchanged)", file=sys.stderr, flush=True)
    for i, res in zip(todo, _map(assets.scene_assets, [jobs[i] for i in todo]), strict=True):
        results[i] = res
        if keys[i] is not None:
            remember_assets(Path(jobs[i]["img_dir"]), keys[i], res)
    return results


def job_key(job: dict) -> str:
    """:func:`_job_key` with the drawing code's digest (``OSError``: a frame file is unreadable)."""
    return _job_key(job, _code_digest())


def remember_assets(img_dir: Path, key: str, res: dict) -> None:
    """Record in a scene's image folder what it was drawn from, for the next build to reuse."""
    try:
        img_dir.mkdir(parents=True, exist_ok=True)
        (img_dir / ASSETS_KEY_FILE).write_text(json.dumps({"key": key, "result": res}, default=str))
    except (OSError, ValueError, TypeError):
        pass  # not reusable next time; this build is unaffected


def _one_thread_per_worker() -> None:
    """Worker initializer: FLIP's OpenMP runtime (loaded later, by the first FLIP call)
    gets one thread unless the user set ``OMP_NUM_THREADS``. The workers already run one
    per CPU; OpenMP's own thread per CPU in each oversubscribed the machine and spun
    (a 160 x 160 FLIP map: 0.10 s of CPU with two threads, 0.04 s with one; the map
    is the same to the bit)."""
    os.environ.setdefault("OMP_NUM_THREADS", "1")


def _map(fn, jobs: list[dict]) -> list[dict]:
    """``[fn(j) for j in jobs]``, in worker processes when that is worth it."""
    n = min(os.cpu_count() or 1, 4, len(jobs))
    if n < 2 or sum(len(j["pairs"]) for j in jobs) < PARALLEL_MIN_PAIRS:
        return [fn(j) for j in jobs]
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    # spawn, never fork: a forked child inherits locks of native thread pools it does not
    # have (GNU OpenMP in FLIP's evaluator: after the parent has run FLIP once, a forked
    # worker hung in its first FLIP call; threading.active_count() does not see such threads).
    # spawn needs an importable __main__; where there is none, the serial fallback below.
    try:
        with ProcessPoolExecutor(max_workers=n, mp_context=mp.get_context("spawn"),
                                 initializer=_one_thread_per_worker) as ex:
            # big scenes first, so that the workers finish together
            order = sorted(range(len(jobs)), key=lambda i: -len(jobs[i]["pairs"]) - 4 * jobs[i]["aliasing"])
            futs = {i: ex.submit(fn, jobs[i]) for i in order}
            return [futs[i].result() for i in range(len(jobs))]
    except (OSError, RuntimeError, ImportError):  # no processes here (sandbox, frozen app): serial
        return [fn(j) for j in jobs]
