"""The harness's own cost in ``conformance run``: wall time minus the renders' time.

    python tests/benchmarks/harness_overhead.py OUT RENDERERS [--jobs N] [--first-run] [--again] [RENDERERS ...]

runs ``conformance run --renderer RENDERERS --out OUT/<n> --jobs N`` once per renderer
list given (goldens present, the report included), in turn, into an empty folder
(``--first-run``: first as on a new machine, with HOME and XDG_CACHE_HOME in a new empty
folder, so that no generated texture, mesh, remembered judgement or Mitsuba kernel is
cached; ``--again``: then once more into the same folder, as a re-run into
``reports/latest`` is, where the report redraws only what changed), and prints a docs/BENCHMARKS.md
table: per run the wall time, the sum of the renders' ``time_s`` (results.jsonl: the
time of ``render(scene)`` in the renderer's worker process), per renderer its pairs and
render time, the overhead ``wall - sum`` and its ratio to the sum (the target: at most
1), the run loop's own time (run.json's ``total_time_s``; the rest of the wall is
starting the command and building the report) and the load average before and after.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _conformance() -> list[str]:
    exe = Path(sys.executable).with_name("conformance")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "conformance.cli"]


def measure(out: Path, renderers: str, jobs: int, fresh: bool = True, home: Path | None = None) -> dict:
    """One ``conformance run``: wall time, render times per renderer, run loop time, load
    (``home``: HOME and XDG_CACHE_HOME for the run, as on a machine that never ran it)."""
    if fresh:
        shutil.rmtree(out, ignore_errors=True)
    env = dict(os.environ)
    if home is not None:
        env.update(HOME=str(home), XDG_CACHE_HOME=str(home / ".cache"))
    load0 = os.getloadavg()[0]
    t0 = time.perf_counter()
    p = subprocess.run([*_conformance(), "run", "--renderer", renderers, "--out", str(out), "--jobs", str(jobs)],
                       capture_output=True, text=True, env=env)
    wall = time.perf_counter() - t0
    if p.returncode not in (0, 1):
        sys.exit(f"conformance run --renderer {renderers} failed ({p.returncode}):\n{p.stderr[-2000:]}")
    per: dict[str, list[float]] = {}
    verdicts: dict[str, int] = {}
    for line in (out / "results.jsonl").read_text().splitlines():
        r = json.loads(line)
        verdicts[r["verdict"]] = verdicts.get(r["verdict"], 0) + 1
        if r.get("time_s") is not None:
            per.setdefault(r["renderer"], []).append(float(r["time_s"]))
    loop = json.loads((out / "run.json").read_text()).get("total_time_s")
    label = " (first run on the machine)" if home is not None else "" if fresh else " (again)"
    return {"renderers": renderers + label, "jobs": jobs, "wall": wall, "per": per, "loop": loop,
            "verdicts": verdicts, "load": (load0, os.getloadavg()[0])}


def table(runs: list[dict]) -> str:
    rows = ["| run | jobs | wall s | render s (sum) | overhead s | overhead / render | run loop s | "
            "per renderer: pairs rendered, render s | verdicts | load before / after |",
            "|---|---|---|---|---|---|---|---|---|---|"]
    for m in runs:
        render = sum(sum(v) for v in m["per"].values())
        over = m["wall"] - render
        per = ", ".join(f"{r} {len(v)}, {sum(v):.2f}" for r, v in m["per"].items())
        verdicts = ", ".join(f"{k} {v}" for k, v in sorted(m["verdicts"].items()))
        rows.append(f"| `{m['renderers']}` | {m['jobs']} | {m['wall']:.1f} | {render:.2f} | {over:.1f} | "
                    f"{over / render:.2f} | {m['loop']:.1f} | {per} | {verdicts} | "
                    f"{m['load'][0]:.1f} / {m['load'][1]:.1f} |")
    return "\n".join(rows) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("renderers", nargs="+", help="comma-separated renderer lists, one run each")
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--again", action="store_true", help="also re-run each into the same folder")
    ap.add_argument("--first-run", action="store_true", help="first run each with empty caches (a new HOME)")
    a = ap.parse_args(argv)
    runs = []
    for i, r in enumerate(a.renderers):
        if a.first_run:
            with tempfile.TemporaryDirectory(prefix="gfx-oracle-first-run-") as home:
                runs.append(measure(a.out / str(i), r, a.jobs, home=Path(home)))
        runs.append(measure(a.out / str(i), r, a.jobs))
        if a.again:
            runs.append(measure(a.out / str(i), r, a.jobs, fresh=False))
    print(table(runs), end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
