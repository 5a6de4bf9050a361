"""Print docs/BENCHMARKS.md's tables from pytest-benchmark JSON files.

    pytest tests/benchmarks/test_bench_renderers.py --benchmark-only --benchmark-json=bench.json
    python tests/benchmarks/bench_table.py bench.json [bench2.json ...]
    pytest tests/benchmarks/test_bench_scaling.py --benchmark-only --benchmark-json=scaling.json
    python tests/benchmarks/bench_table.py scaling.json

For the scaling file: per series (renderer x benchmark group) the median times and the
fitted exponent b of ``time ~ n^b`` (least squares of log time on log n) over all sizes
and over the last two.

Median ms per frame for each renderer and scene (given several runs' files: the median
of their medians, which a noisy neighbour's burst in one run moves less), the ratios oracle / pyrender and
oracle / mitsuba from that one run, and their geometric means over the scenes both
renderers of a ratio draw (a pair the benchmark skipped, a renderer lacking a capability
the scene needs, is ``n/a``). ``harness ms``: what ``conformance run`` spends on one
pair of the scene besides rendering it, per renderer (``test_harness``: load, reference,
save, check, judge; ``-`` where the renderer does not draw the scene), and the
"fastest" column is the oracle's ratio to the faster of pyrender and Mitsuba where
either draws the scene (the 5x target).
"""

from __future__ import annotations

import json
import math
import statistics
import sys

RENDERERS = ("oracle", "pyrender", "mitsuba")


def _k(n: int) -> str:
    return f"{n / 1000:.1f}k" if n >= 1000 else str(n)


def table(*docs: dict) -> str:
    runs: dict[tuple[str, str], list[float]] = {}
    info: dict[str, dict] = {}
    for doc in docs:
        for b in doc["benchmarks"]:
            e = b["extra_info"]
            runs.setdefault((e["scene"], e["renderer"]), []).append(b["stats"]["median"])
            info[e["scene"]] = e
    med = {k: statistics.median(v) for k, v in runs.items()}
    scenes = sorted(info, key=lambda s: (s.endswith("@512"), s))
    rows = ["| scene | pixels | triangles | oracle ms | pyrender ms | mitsuba ms | oracle / pyrender | "
            "oracle / mitsuba | oracle / fastest | harness ms: oracle / pyrender / mitsuba |",
            "|---|---|---|---|---|---|---|---|---|---|"]
    logs: dict[str, list[float]] = {"pyrender": [], "mitsuba": []}
    worst: list[tuple[float, str]] = []
    for s in scenes:
        cells = [s, _k(info[s]["pixels"]), str(info[s]["triangles"])]
        cells += [f"{med[(s, r)] * 1e3:.1f}" if (s, r) in med else "n/a" for r in RENDERERS]
        for r in ("pyrender", "mitsuba"):
            if (s, "oracle") in med and (s, r) in med:
                q = med[(s, "oracle")] / med[(s, r)]
                cells.append(f"{q:.1f}x")
                if not s.endswith("@512"):
                    logs[r].append(math.log(q))
            else:
                cells.append("-")
        real = [med[(s, r)] for r in ("pyrender", "mitsuba") if (s, r) in med]
        if real and (s, "oracle") in med:
            q = med[(s, "oracle")] / min(real)
            cells.append(f"{q:.1f}x")
            worst.append((q, s))
        else:
            cells.append("-")
        hs = [med.get((s, f"harness {r}")) for r in RENDERERS]
        cells.append(" / ".join("-" if h is None else f"{h * 1e3:.0f}" for h in hs) if any(hs) else "-")
        rows.append("| " + " | ".join(cells) + " |")
    out = "\n".join(rows) + "\n\n"
    for r, v in logs.items():
        if v:
            out += (f"oracle / {r}: geometric mean {math.exp(sum(v) / len(v)):.2f}x over {len(v)} scenes "
                    f"(min {math.exp(min(v)):.2f}x, max {math.exp(max(v)):.1f}x)\n")
    over = sorted((w for w in worst if w[0] > 5.0 and not w[1].endswith("@512")), reverse=True)
    out += (f"oracle / fastest real renderer above 5x: {len(over)} scenes"
            + (": " + ", ".join(f"{s} {q:.1f}x" for q, s in over) if over else "") + "\n")
    for what, key in (("one frame of every scene it draws", ""), ("the harness around each of those pairs", "harness ")):
        for r in RENDERERS:
            ts = [t for (s, rr), t in med.items() if rr == key + r and not s.endswith("@512")]
            if ts:
                out += f"{what}: {r} {sum(ts):.2f} s\n"
    return out


def _fit(ns: list[float], ts: list[float]) -> float:
    x = [math.log(n) for n in ns]
    y = [math.log(t) for t in ts]
    mx, my = sum(x) / len(x), sum(y) / len(y)
    return sum((a - mx) * (b - my) for a, b in zip(x, y, strict=True)) / sum((a - mx) ** 2 for a in x)


def scaling(doc: dict) -> str:
    series: dict[tuple[str, str], list[tuple[int, float]]] = {}
    for b in doc["benchmarks"]:
        n = b["extra_info"].get("triangles", b["extra_info"].get("pixels"))
        who = b["name"].split("_")[1]  # test_<renderer>_...
        series.setdefault((b["group"], who), []).append((n, b["stats"]["median"]))
    rows = ["| series | sizes | median ms | exponent all | exponent last |", "|---|---|---|---|---|"]
    for (group, who), pts in sorted(series.items()):
        pts.sort()
        ns, ts = [p[0] for p in pts], [p[1] for p in pts]
        rows.append(f"| {who}, {group.removeprefix('scaling: ')} | {' / '.join(_k(n) for n in ns)} | "
                    f"{' / '.join(f'{t * 1e3:.1f}' for t in ts)} | {_fit(ns, ts):.2f} | {_fit(ns[-2:], ts[-2:]):.2f} |")
    return "\n".join(rows) + "\n"


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit("usage: python tests/benchmarks/bench_table.py bench.json [bench2.json ...]")
    docs = []
    for path in sys.argv[1:]:
        with open(path) as f:
            docs.append(json.load(f))
    scaled = all(b["group"].startswith("scaling:") for d in docs for b in d["benchmarks"])
    if scaled and len(docs) > 1:
        sys.exit("bench_table.py: one scaling file at a time")
    print(scaling(docs[0]) if scaled else table(*docs), end="")
