"""Pareto fronts and the equal-time / equal-quality tables of a sweep's points."""

from __future__ import annotations

from collections.abc import Callable


def pareto(points: list[dict]) -> list[int]:
    """Indices of the points no other point beats in both time and error (ties kept)."""
    idx = []
    for i, p in enumerate(points):
        dominated = any(q["time_median_s"] <= p["time_median_s"] and q["error"] <= p["error"]
                        and (q["time_median_s"] < p["time_median_s"] or q["error"] < p["error"])
                        for j, q in enumerate(points) if j != i)
        if not dominated:
            idx.append(i)
    return idx


def groups(points: list[dict]) -> dict[tuple[str, str], list[dict]]:
    g: dict[tuple[str, str], list[dict]] = {}
    for p in points:
        if p.get("status") == "ok" and p.get("error") is not None:
            g.setdefault((p["ladder"], p["family"]), []).append(p)
    return g


def mark_pareto(points: list[dict]) -> None:
    """Set ``pareto`` (on the front of its plot) and ``pareto_series`` (of its series)."""
    for p in points:
        p["pareto"] = p["pareto_series"] = False
    for pts in groups(points).values():
        for i in pareto(pts):
            pts[i]["pareto"] = True
        series: dict[str, list[dict]] = {}
        for p in pts:
            series.setdefault(p["series"], []).append(p)
        for sp in series.values():
            for i in pareto(sp):
                sp[i]["pareto_series"] = True


_BUDGETS = (0.001, 0.003, 0.01, 0.03, 0.1, 0.3, 1.0, 3.0, 10.0)


def _px_targets(floor: float, errs: list[float]) -> list[tuple[str, float]]:
    return [(f"<= {t:g} px", float(t)) for t in (1000, 100, 10, 0) if t <= max(errs) and t >= floor]


def _depth_targets(floor: float, errs: list[float]) -> list[tuple[str, float]]:
    return [(f"<= {t:.0e}", t) for t in (1e-2, 1e-3, 1e-4, 1e-6) if t >= floor]


def _abs_targets(floor: float, errs: list[float]) -> list[tuple[str, float]]:
    return [(f"<= {t:.0e}", t) for t in (1e-4, 1e-6, 1e-8) if t >= floor] + [("<= floor", floor)]


def _ae_targets(floor: float, errs: list[float]) -> list[tuple[str, float]]:
    lo, hi = min(errs), max(errs)
    out = [(f"<= {t:g} dB", float(t)) for t in (-10, -15, -20, -25, -30, -35) if lo <= t <= hi + 3]
    return out + [(f"<= floor + 3 dB ({floor + 3:.1f})", floor + 3.0)]


#: The equal-quality targets of each error metric a ladder scores by.
TARGETS: dict[str, Callable[[float, list[float]], list[tuple[str, float]]]] = {
    "misclassified_px": _px_targets, "depth_mean_abs": _depth_targets, "max_abs_vs_float64": _abs_targets,
    "ae_db": _ae_targets}


def tables(points: list[dict]) -> dict[str, dict]:
    """Equal-time (lowest error within a budget) and equal-quality (least time to reach a
    target) tables per plot: ``{"ladder/family": {"equal_time": ..., "equal_quality": ...}}``."""
    out = {}
    for (ladder, family), pts in groups(points).items():
        series = sorted({p["series"] for p in pts})
        times = [p["time_median_s"] for p in pts]
        budgets = [b for b in _BUDGETS if min(times) <= b <= max(times) * 3]
        eq_t = {}
        for b in budgets:
            row = {}
            for s in series:
                ok = [p for p in pts if p["series"] == s and p["time_median_s"] <= b]
                best = min(ok, key=lambda p: p["error"]) if ok else None
                row[s] = None if best is None else {"error": best["error"], "setting": best["setting"]}
            eq_t[f"{b:g} s"] = row
        eq_q = {}
        for label, target in TARGETS[pts[0]["metric"]](pts[0]["floor"], [p["error"] for p in pts]):
            row = {}
            for s in series:
                ok = [p for p in pts if p["series"] == s and p["error"] <= target]
                best = min(ok, key=lambda p: p["time_median_s"]) if ok else None
                row[s] = None if best is None else {"time_s": best["time_median_s"], "setting": best["setting"]}
            eq_q[label] = row
        out[f"{ladder}/{family}"] = {"metric": pts[0]["metric"], "floor": pts[0]["floor"], "series": series,
                                     "equal_time": eq_t, "equal_quality": eq_q}
    return out


def fmt_err(metric: str, v: float) -> str:
    if metric == "misclassified_px":
        return f"{v:.0f} px"
    if metric == "ae_db":
        return f"{v:.1f} dB"
    return f"{v:.2e}"


def _fmt_t(t: float) -> str:
    return f"{t * 1e3:.3g} ms" if t < 1 else f"{t:.3g} s"


def tables_markdown(tab: dict[str, dict], meta: dict) -> str:
    lines = ["# Speed against error: equal-time and equal-quality tables", "",
             f"Machine: {meta['machine']['platform']}, {meta['machine']['cpu']}, {meta['machine']['cpus']} CPUs; "
             f"load average {meta['machine']['load_before']} before, {meta['machine']['load_after']} after. "
             f"{meta['date']}, commit {meta['git_commit']}.",
             f"Times: median of {meta['repeats']} runs after one warm-up: renders inside the renderer's worker "
             "process (marching cubes: plus the meshing, timed in the sweep process); sphere tracing and precision: "
             "the traced or computed stage alone, in the sweep process.",
             ""]
    for key, t in tab.items():
        m = t["metric"]
        lines += [f"## {key} ({m}, floor {fmt_err(m, t['floor'])})", "", "Equal time: lowest error within the budget.",
                  "", "| budget | " + " | ".join(t["series"]) + " |", "|---|" + "---|" * len(t["series"])]
        for b, row in t["equal_time"].items():
            cells = ["-" if row[s] is None else f"{fmt_err(m, row[s]['error'])} ({row[s]['setting']})"
                     for s in t["series"]]
            lines.append(f"| {b} | " + " | ".join(cells) + " |")
        lines += ["", "Equal quality: least time to reach the target.", "",
                  "| target | " + " | ".join(t["series"]) + " |", "|---|" + "---|" * len(t["series"])]
        for label, row in t["equal_quality"].items():
            cells = ["not reached" if row[s] is None else f"{_fmt_t(row[s]['time_s'])} ({row[s]['setting']})"
                     for s in t["series"]]
            lines.append(f"| {label} | " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)
