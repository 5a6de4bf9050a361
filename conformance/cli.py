"""The ``conformance`` command line (see the README).

Exit status: 0 all pass (n/a, expected-fail and flake allowed), 1 some pair failed,
errored, crashed, timed out or passed unexpectedly (or ``compare`` / ``--baseline`` found
a regression), 2 bad usage or bad input (an unknown renderer or scene, a renderer spec
that does not resolve, a scene file that does not load, an output folder in use),
130 interrupted (Ctrl-C; the finished pairs are kept for ``--resume``).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from conformance.judging.conventions import ConventionsError, describe_json
from conformance.renderers import RendererSpecError, resolve
from conformance.scene import SceneError

EXIT_OK, EXIT_FAIL, EXIT_USAGE = 0, 1, 2
STRICT = os.environ.get("CONFORMANCE_STRICT", "") not in ("", "0")


class UsageError(Exception):
    pass


#: Accepted ranges of the numeric options (a day per render; more workers than this is a typo).
MAX_TIMEOUT_S = 86400.0
MAX_JOBS = 256


def _check_run_options(args) -> None:
    """--jobs and --timeout in range (NaN and inf are not seconds)."""
    if not 1 <= args.jobs <= MAX_JOBS:
        raise UsageError(f"--jobs must be >= 1 and <= {MAX_JOBS} (accepted: an integer in [1, {MAX_JOBS}]), "
                         f"got {args.jobs}")
    if not 0 < args.timeout <= MAX_TIMEOUT_S:
        raise UsageError(f"--timeout must be > 0 and <= {MAX_TIMEOUT_S:g} seconds (accepted: a number in "
                         f"(0, {MAX_TIMEOUT_S:g}]), got {args.timeout}")
    _check_threshold(args.threshold)


def _check_threshold(value: float) -> None:
    """--threshold: a relative change, finite and >= 0 (NaN would never compare, inf never report)."""
    import math

    if not (value >= 0 and math.isfinite(value)):
        raise UsageError(f"--threshold must be >= 0 and finite (accepted: a number in [0, inf)), got {value}")


def _writable_dir(text: str, option: str, files: tuple[str, ...] = ()) -> Path:
    """``text`` as an output folder that exists (created if need be) and takes new files;
    ``files`` inside it, where they exist, must be regular files."""
    import tempfile

    out = Path(text)
    if out.exists() and not out.is_dir():
        raise UsageError(f"{option} {text}: is a file, not a folder (accepted: a writable folder, created if absent)")
    try:
        out.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(dir=out, prefix=".write-test-")
        os.close(fd)
        os.unlink(probe)
    except OSError as e:
        raise UsageError(f"{option} {text}: cannot write there ({e.strerror or e}); accepted: a writable "
                         "folder, created if absent") from None
    for name in files:
        f = out / name
        if (f.exists() or f.is_symlink()) and not f.is_file():
            raise UsageError(f"{option} {text}: {f} is not a regular file (a directory?); move it away")
    return out


def _scenes(args) -> list:
    """The selected scenes (names, globs, paths, ``!`` negative patterns, --tag and
    --skip-tag: :func:`conformance.ci.select.choose`), loaded under a render's memory and
    time limits (:mod:`conformance.runner.limits`): a scene that exhausts them is a usage error."""
    from conformance.ci.select import choose
    from conformance.runner.limits import LimitExceeded, limited

    t = getattr(args, "timeout", None)
    t = t if isinstance(t, float) and 0 < t < float("inf") else 120.0
    try:
        with limited("loading the scenes", t):
            return choose(args.scene, getattr(args, "tag", None), getattr(args, "skip_tag", None))
    except SceneError as e:
        raise UsageError(str(e)) from None
    except LimitExceeded as e:
        raise UsageError(str(e)) from None


def _renderer_specs(text: str) -> list[str]:
    specs = [s.strip() for s in text.split(",") if s.strip()]
    if not specs:
        raise UsageError("--renderer: give at least one renderer")
    for s in specs:
        try:
            resolve(s)
        except RendererSpecError as e:
            raise UsageError(str(e)) from None
    if len(set(specs)) != len(specs):
        raise UsageError(f"--renderer: a renderer is named twice in {text!r}")
    return specs


def _probe_specs(specs: list[str]) -> None:
    """Start each candidate spec's worker once: a spec that does not resolve is exit 2."""
    from conformance.runner import loop

    try:
        for w in loop._probe(specs).values():
            w.stop()
    except RendererSpecError as e:
        raise UsageError(str(e)) from None


def cmd_list(args) -> int:
    from conformance.renderers import known_names
    from conformance.runner import Worker

    scenes = _scenes(args)
    rows = []
    for name in known_names():
        # each renderer is probed in its own process, as in a run (one GL context per process)
        w = Worker(name)
        w.start()
        rows.append({"name": name, "capabilities": w.capabilities, "available": w.available,
                     "reason": w.reason, "info": w.info, "conventions": w.conventions.to_json(),
                     "conventions_error": w.conventions_error})
        w.stop()
    sc = [{"name": s.name, "topic": s.topic, "requires": list(s.requires), "tags": list(s.tags)} for s in scenes]
    if args.json:
        print(json.dumps({"scenes": sc, "renderers": rows}, indent=2))
        return EXIT_OK
    print("scenes:")
    for s in sc:
        print(f"  {s['name']:<24} {s['topic']}\n  {'':<24} requires: {', '.join(s['requires'])}"
              f"\n  {'':<24} tags: {', '.join(s['tags'])}")
    print("renderers:")
    for r in rows:
        state = "available" if r["available"] else f"unavailable: {r['reason']}"
        print(f"  {r['name']:<10} {state}\n  {'':<10} capabilities: {', '.join(r['capabilities'])}")
        conv = r["conventions_error"] or describe_json(r["conventions"])
        print(f"  {'':<10} conventions: {conv}")
    return EXIT_OK


def _summary(results, out: Path) -> str:
    from collections import Counter

    from conformance.runner import VERDICTS, exit_failing

    c = Counter(str(r.verdict) for r in results)
    shown = ("pass", "fail", "error", "n/a", "unavailable")
    lines = ["", "summary: " + ", ".join(f"{k} {c.get(k, 0)}" for k in VERDICTS if k in shown or c.get(k))]
    bad = [r for r in results if exit_failing(r.verdict, True)]
    for r in bad[:20]:
        lines.append(f"  {r.verdict:<15} {r.scene} x {r.renderer}: {r.message.splitlines()[0] if r.message else ''}")
    if len(bad) > 20:
        lines.append(f"  ... and {len(bad) - 20} more (see the report)")
    expected = [r for r in results if r.verdict == "expected-fail"]
    if expected:
        lines.append(f"{len(expected)} failure(s) were expected:")
        lines += [f"  expected-fail   {r.scene} x {r.renderer} ({r.judged}): {r.expectation}" for r in expected]
    flakes = [r for r in results if r.verdict == "flake"]
    if flakes:
        lines.append(f"{len(flakes)} flake(s) (failed, then passed on a retry):")
        lines += [f"  flake           {r.scene} x {r.renderer}: {r.message.splitlines()[0]}" for r in flakes]
    lines.append(f"report: {out / 'index.html'}")
    lines.append(f"results: {out / 'results.jsonl'}")
    return "\n".join(lines)


def _check_run_args(args) -> None:
    """--retries and --baseline (the CI options) in range."""
    if not 0 <= args.retries <= 100:
        raise UsageError(f"--retries must be in 0..100, got {args.retries}")
    if args.baseline and not (Path(args.baseline) / "results.jsonl").is_file():
        raise UsageError(f"--baseline {args.baseline}: no results.jsonl there (give a run's output folder)")


def _expectations(args, specs: list[str]):
    from conformance.ci.expectations import Expectations, ExpectationsError

    try:
        return Expectations.load(args.expectations, specs, builtin=not args.no_builtin_expectations)
    except ExpectationsError as e:
        raise UsageError(str(e)) from None


def cmd_run(args) -> int:
    from conformance import report, runner
    from conformance.ci import shards
    from conformance.report.prefetch import Prefetch

    _check_run_options(args)
    specs = _renderer_specs(args.renderer)
    scenes = _scenes(args)
    _check_run_args(args)
    shard = ""
    if args.shard:
        try:
            i, n = shards.parse_shard(args.shard)
        except shards.ShardError as e:
            raise UsageError(str(e)) from None
        scenes, shard = shards.shard(scenes, i, n), f"{i}/{n}"
        if not scenes:
            print(f"shard {shard}: no scene falls in this shard", file=sys.stderr)
    exp = _expectations(args, specs)
    out = _writable_dir(args.out, "--out", ("results.jsonl", "run.json", "index.html"))
    staged = Prefetch(out, scenes, specs)  # the report's images, drawn while the run goes on
    try:
        with runner.open_executor(args.executor) as executor:
            results, meta = runner.run(scenes, specs, out, jobs=args.jobs, timeout=args.timeout,
                                       resume=args.resume, executor=executor, retries=args.retries,
                                       expectations=exp, shard=shard, on_result=staged.result)
    except (runner.ExecutorError, runner.OutputLocked, runner.ResumeError, RendererSpecError,
            ConventionsError) as e:
        staged.close(cancel=True)
        staged.discard()
        raise UsageError(str(e)) from None
    except BaseException:
        staged.close(cancel=True)
        staged.discard()
        raise
    staged.close()
    report.build(out, staged=staged.folder)
    staged.discard()
    print(_summary(results, out))
    # unsandboxed candidates and flagged pairs (docs/SECURITY.md), after the summary, loudly
    for note in report.security_notes(meta, [{"renderer": r.renderer, "flags": r.flags} for r in results]):
        print(f"WARNING: {note}")
    return _after_run(args, results, out)


def _after_run(args, results, out: Path) -> int:
    from conformance.runner import exit_failing

    status = EXIT_FAIL if any(exit_failing(r.verdict, STRICT) for r in results) else EXIT_OK
    if args.write_expectations:
        from conformance.ci import expectations

        n = expectations.write(Path(args.write_expectations), results)
        print(f"expectations: {n} failure(s) written to {args.write_expectations}")
    if args.junit:
        from conformance.ci import junit

        print(f"junit: {junit.write(Path(args.junit), [r.to_dict() for r in results], out)}")
    if args.baseline:
        from conformance.ci import compare

        cmp = compare.compare(Path(args.baseline), out, args.threshold)
        page = compare.write_html(cmp, out / "compare.html")
        print(compare.summary_line(cmp) + f" (page: {page})")
        for c in cmp.of("regression"):
            print(f"  regression {c.scene} x {c.renderer}: {c.old} -> {c.new}")
        if cmp.regressed:
            status = EXIT_FAIL
    return status


def cmd_compare(args) -> int:
    from conformance.ci import compare

    _check_threshold(args.threshold)
    try:
        cmp = compare.compare(Path(args.old), Path(args.new), args.threshold)
    except compare.CompareError as e:
        raise UsageError(str(e)) from None
    for w in cmp.warnings:
        print(f"warning: {w}", file=sys.stderr)
    print(cmp.text())
    page = compare.write_html(cmp, Path(args.html) if args.html else Path(args.new) / "compare.html")
    print(f"page: {page}")
    return EXIT_FAIL if cmp.regressed else EXIT_OK


def cmd_merge(args) -> int:
    from conformance import report
    from conformance.ci import shards

    try:
        records, warnings = shards.merge([Path(f) for f in args.folders], Path(args.out))
    except (shards.ShardError, OSError) as e:
        raise UsageError(str(e)) from None
    except Exception as e:
        from conformance.runner import OutputLocked

        if isinstance(e, OutputLocked):
            raise UsageError(str(e)) from None
        raise
    for w in warnings:
        print(f"warning: {w}", file=sys.stderr)
    print(f"merged {len(records)} pairs from {len(args.folders)} folders into {args.out}")
    print(f"report: {report.build(Path(args.out))}")
    if args.junit:
        from conformance.ci import junit

        print(f"junit: {junit.write(Path(args.junit), records, Path(args.out))}")
    from conformance.runner import exit_failing

    return EXIT_FAIL if any(exit_failing(d["verdict"], STRICT) for d in records) else EXIT_OK


def cmd_sweep(args) -> int:
    from conformance import sweep

    specs = _renderer_specs(args.renderer)
    _probe_specs(specs)
    ladders = [x.strip() for x in args.ladder.split(",") if x.strip()] if args.ladder else None
    out = _writable_dir(args.out, "--out", ("sweep.json", "tables.md"))
    try:
        doc = sweep.run_sweep(out, args.scene, specs, repeats=args.repeats, quick=args.quick, ladders=ladders,
                              log=lambda line: print(line, file=sys.stderr, flush=True))
    except sweep.SweepError as e:
        raise UsageError(str(e)) from None
    ok = [p for p in doc["points"] if p.get("status") == "ok"]
    print(f"sweep: {len(ok)} points measured, {len(doc['points']) - len(ok)} skipped or failed")
    print(f"results: {out / 'sweep.json'}")
    print(f"tables: {out / 'tables.md'}")
    for rec in doc["plots"]:
        print(f"plot: {out / rec['png']}")
    return EXIT_OK


def cmd_golden(args) -> int:
    from conformance.ci import goldens

    if args.action == "regenerate":
        scenes = _scenes(args)
        return goldens.regenerate(scenes, stale_only=args.stale, preview=Path(args.preview))
    scenes = _scenes(args)
    return goldens.verify(scenes)


def cmd_report(args) -> int:
    from conformance import report

    out = Path(args.out)
    if (out / "results.jsonl").exists() and not (out / "results.jsonl").is_file():
        raise UsageError(f"{out}: {out / 'results.jsonl'} is not a regular file (a directory?)")
    if not (out / "results.jsonl").exists():
        raise UsageError(f"{out}: no results.jsonl here (run `conformance run --out {out}` first)")
    print(f"report: {report.build(out)}")
    return EXIT_OK


def _ci_options(sp: argparse.ArgumentParser) -> None:
    sp.add_argument("--tag", action="append", help="run only scenes with this tag (repeatable: any of them)")
    sp.add_argument("--skip-tag", action="append", help="skip scenes with this tag (repeatable)")
    sp.add_argument("--retries", type=int, default=0,
                    help="render a pair that fails unexpectedly up to N more times; a pass is then 'flake'")
    sp.add_argument("--expectations", action="append", metavar="FILE",
                    help="an expectations TOML file of known failures (repeatable; see the README)")
    sp.add_argument("--no-builtin-expectations", action="store_true",
                    help="do not use the shipped expectations of the built-in renderers")
    sp.add_argument("--write-expectations", metavar="FILE", help="write this run's failures as expectations")
    sp.add_argument("--junit", metavar="FILE", help="write a JUnit XML file (one test case per pair)")
    sp.add_argument("--shard", metavar="I/N", help="run the I-th of N cost-balanced parts of the scenes")
    sp.add_argument("--baseline", metavar="OUT", help="compare with that earlier run's folder (exit 1 on a "
                                                      "regression)")
    sp.add_argument("--threshold", type=float, default=0.1, help="relative metric change --baseline reports")


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="conformance", description="gfx-oracle conformance suite")
    sub = p.add_subparsers(dest="cmd", required=True)
    sp = sub.add_parser("list", help="scenes, renderers, capabilities, availability")
    sp.add_argument("--json", action="store_true")
    sp.add_argument("--scene", action="append", help="name, glob, !negative or .toml path (repeatable)")
    sp.add_argument("--tag", action="append", help="only scenes with this tag (repeatable)")
    sp.add_argument("--skip-tag", action="append", help="not the scenes with this tag (repeatable)")
    sp.set_defaults(func=cmd_list)
    sp = sub.add_parser("run", help="render scenes with renderers and write a report")
    sp.add_argument("--renderer", default="oracle",
                    help="comma-separated: oracle, pyrender, mitsuba, pygfx, an installed entry-point "
                         "name, package.module:Class or cmd:<command line> (README, \"Testing your own "
                         "renderer\")")
    sp.add_argument("--scene", action="append",
                    help="name, glob or path to a .toml (repeatable); '!GLOB' removes scenes")
    sp.add_argument("--out", default="reports/latest")
    sp.add_argument("--jobs", type=int, default=1, help="renderers run in parallel")
    sp.add_argument("--timeout", type=float, default=120.0, help="seconds per render")
    sp.add_argument("--resume", action="store_true",
                    help="keep the pairs already in OUT/results.jsonl and run only the rest")
    sp.add_argument("--executor", default="local",
                    help="local (worker processes on this machine, --jobs at a time) or dask://HOST:PORT "
                         "(one task per pair on a dask.distributed cluster)")
    _ci_options(sp)
    sp.set_defaults(func=cmd_run)
    from conformance.sweep import REGISTRY as sweep_registry

    sp = sub.add_parser("sweep", help="speed-vs-error ladders: time and error per quality setting")
    sp.add_argument("--scene", action="append",
                    help="name or glob of the scenes whose ladders to run (repeatable; default all: jaggies, "
                         "siemens_star, slivers, texture_minification, zone_plate, shadow_*, sphere_blinn_phong, "
                         "the implicit scenes and the precision hard cases)")
    sp.add_argument("--out", default="reports/sweep")
    sp.add_argument("--renderer", default="oracle,pyrender", help="comma-separated renderers, as for run")
    sp.add_argument("--ladder", help=f"comma-separated subset of {', '.join(sweep_registry)}")
    sp.add_argument("--repeats", type=int, default=5, help="timed runs per point after one warm-up (>= 5)")
    sp.add_argument("--quick", action="store_true", help="short ladders (a few settings each)")
    sp.set_defaults(func=cmd_sweep)
    sp = sub.add_parser("golden", help="regenerate or verify golden images")
    sp.add_argument("action", choices=("regenerate", "verify"))
    sp.add_argument("--scene", action="append", help="name, glob, !negative or .toml path (repeatable)")
    sp.add_argument("--stale", action="store_true",
                    help="regenerate only the goldens (of the --scene selection) whose scene changed or that "
                         "are missing")
    sp.add_argument("--preview", default="reports/golden-preview.html",
                    help="where regenerate writes the old-against-new page (default: %(default)s)")
    sp.set_defaults(func=cmd_golden)
    sp = sub.add_parser("compare", help="run against run: regressions, fixes, metric changes (exit 1 on a "
                                        "regression)")
    sp.add_argument("old", help="the baseline run's output folder")
    sp.add_argument("new", help="the new run's output folder")
    sp.add_argument("--threshold", type=float, default=0.1,
                    help="relative metric change reported (default 0.1: 10%%)")
    sp.add_argument("--html", help="where the side-by-side page goes (default NEW/compare.html)")
    sp.set_defaults(func=cmd_compare)
    sp = sub.add_parser("merge", help="combine shard output folders into one results file and report")
    sp.add_argument("folders", nargs="+", help="the shards' output folders")
    sp.add_argument("--out", required=True, help="the merged output folder")
    sp.add_argument("--junit", metavar="FILE", help="write a JUnit XML file of the merged pairs")
    sp.set_defaults(func=cmd_merge)
    sp = sub.add_parser("report", help="rebuild the HTML report from OUT/results.jsonl")
    sp.add_argument("out")
    sp.set_defaults(func=cmd_report)
    return p


def main(argv: list[str] | None = None) -> int:
    from conformance.scene.budgets import MEMORY_ENV_PROBLEM

    args = parser().parse_args(argv)
    if MEMORY_ENV_PROBLEM:
        print(f"conformance: error: {MEMORY_ENV_PROBLEM}", file=sys.stderr)
        return EXIT_USAGE
    try:
        return args.func(args)
    except UsageError as e:
        print(f"conformance: error: {e}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:  # the finished pairs are in OUT/results.jsonl; --resume continues
        print("conformance: interrupted", file=sys.stderr)
        return 130
    except SceneError as e:  # a scene loaded outside _scenes (sweep, golden)
        print(f"conformance: error: {e}", file=sys.stderr)
        return EXIT_USAGE
    except OSError as e:  # full disk, read-only or vanished folder, permissions: what was written stays
        where = f"{e.filename}: " if e.filename else ""
        print(f"conformance: error: {where}{e.strerror or e} (errno {e.errno}); stopped, files already "
              "written are kept", file=sys.stderr)
        return EXIT_USAGE
    except RecursionError:
        print("conformance: error: input nested too deeply (RecursionError); stopped, files already written "
              "are kept", file=sys.stderr)
        return EXIT_USAGE
    except MemoryError:
        print("conformance: error: out of memory (MemoryError); stopped, files already written are kept "
              "(see docs/SCENE_FORMAT.md, \"Limits and budgets\")", file=sys.stderr)
        return EXIT_USAGE


if __name__ == "__main__":
    sys.exit(main())
