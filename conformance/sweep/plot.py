"""The speed-against-error figures: one log-log plot per (ladder, family)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from conformance.sweep.analysis import fmt_err, groups


def plot(points: list[dict], out: Path, meta: dict) -> list[dict]:
    """One log-log figure per (ladder, family), written to ``out`` as ``sweep_<ladder>_<family>.{png,svg}``
    (one record per figure returned: ladder, family, file names): a polyline per series (ordered by time),
    Pareto-front points filled (others hollow), the global front as a thick step line,
    the metric floor as a dashed line (AE: with the +3 dB "alias-free" band)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    files = []
    for (ladder, family), pts in groups(points).items():
        fig, ax = plt.subplots(figsize=(7.5, 5.0))
        floor, metric = pts[0]["floor"], pts[0]["metric"]
        if metric == "ae_db":
            def y(v):
                return v
            ax.set_ylabel("AE (dB; 10 log10 of the aliasing energy ratio, so a log axis of AE)")
        else:
            pos = [p["error"] for p in pts if p["error"] > 0]
            clip = 0.5 if metric == "misclassified_px" else (floor if floor > 0 else min(pos, default=1.0)) / 10.0

            def y(v, clip=clip):
                return max(v, clip)
            ax.set_yscale("log")
            ax.set_ylabel(f"{metric} (log; 0 drawn at {clip:g})")
        ax.set_xscale("log")
        ax.set_xlabel("time per frame (s, median; bars: interquartile range)")
        for k, s in enumerate(sorted({p["series"] for p in pts})):
            sp = sorted((p for p in pts if p["series"] == s), key=lambda p: p["time_median_s"])
            color = f"C{k % 10}"
            xs = [p["time_median_s"] for p in sp]
            ys = [y(p["error"]) for p in sp]
            ax.plot(xs, ys, "-", color=color, lw=1, alpha=0.7, label=s)
            for p, xv, yv in zip(sp, xs, ys, strict=True):
                lo = p["time_median_s"] - np.percentile(p["times_s"], 25)
                hi = np.percentile(p["times_s"], 75) - p["time_median_s"]
                ax.errorbar([xv], [yv], xerr=[[max(lo, 0)], [max(hi, 0)]], fmt="none", ecolor=color, lw=0.8)
                ax.plot([xv], [yv], "o", ms=6, color=color, mfc=color if p["pareto_series"] else "white")
                ax.annotate(p["setting"], (xv, yv), textcoords="offset points", xytext=(4, 3), fontsize=6,
                            color=color)
        front = sorted((p for p in pts if p["pareto"]), key=lambda p: p["time_median_s"])
        if front:
            ax.step([p["time_median_s"] for p in front], [y(p["error"]) for p in front], where="post", color="k",
                    lw=2.5, alpha=0.35, label="Pareto front (all series)")
        if metric == "ae_db":
            ax.axhline(floor, color="gray", ls="--", lw=1, label=f"floor {floor:.1f} dB (null test)")
            ax.axhspan(floor, floor + 3, color="gray", alpha=0.12, label="within 3 dB of the floor: alias-free")
        else:
            ax.axhline(y(floor), color="gray", ls="--", lw=1, label=f"floor {fmt_err(metric, floor)}")
        ax.set_title(f"{ladder}: {family} ({pts[0]['scene']})\n{meta['machine']['cpu']}, "
                     f"{meta['machine']['cpus']} CPUs", fontsize=9)
        ax.grid(True, which="both", alpha=0.25)
        ax.legend(fontsize=7, loc="best")
        fig.tight_layout()
        for ext in ("png", "svg"):
            fig.savefig(out / f"sweep_{ladder}_{family}.{ext}", dpi=120)
        files.append({"ladder": ladder, "family": family, "png": f"sweep_{ladder}_{family}.png",
                      "svg": f"sweep_{ladder}_{family}.svg"})
        plt.close(fig)
    return files
