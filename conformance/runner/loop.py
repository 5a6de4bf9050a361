"""The run loop: every (scene, renderer) pair -> a verdict, streamed to results.jsonl."""

from __future__ import annotations

import json
import os
import platform
import subprocess
import threading
import time
from concurrent.futures import Executor, ThreadPoolExecutor
from pathlib import Path

from conformance import golden
from conformance.judging.conventions import ConventionsError
from conformance.judging.judge import attribute, check_frame, judge, reference, reference_for
from conformance.runner.progress import Progress
from conformance.runner.record import Result, load_results
from conformance.runner.worker import DEFAULT_TIMEOUT_S, Worker
from conformance.scene import SceneFile
from oracle import __version__
from oracle.scene import Frame


def git_commit() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                              cwd=Path(__file__).parent.parent, timeout=5).stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def safe_name(name: str) -> str:
    """A file-name-safe form of a scene or renderer name (no separators, no ``..``)."""
    s = "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in name)
    if len(s) > 80 or ".." in s or not s:  # long or odd names: shorten, and keep them distinct
        import hashlib

        s = f"{s.replace('..', '__')[:60]}-{hashlib.sha256(name.encode()).hexdigest()[:12]}"
    return s


def save_frame(out: Path, scene: str, renderer: str, frame: Frame | None) -> None:
    if frame is None:  # no reference: the golden failed its pin (every pair of it is an error)
        return
    d = out / "frames" / safe_name(scene)
    d.mkdir(parents=True, exist_ok=True)
    (d / f"{safe_name(renderer)}.npz").write_bytes(golden.frame_bytes(frame))


def run(scenes: list[SceneFile], renderers: list[str], out: Path, jobs: int = 1,
        timeout: float = DEFAULT_TIMEOUT_S, progress_stream=None, resume: bool = False,
        executor: Executor | None = None) -> tuple[list[Result], dict]:
    """Run every pair, write ``out/results.jsonl`` (streamed) and ``out/run.json``.

    With ``resume``, pairs already in ``out/results.jsonl`` are kept and not redone (a
    torn last line is dropped and redone); the file is rewritten without torn lines first.

    ``executor``: None (the default) runs each renderer in its own local worker process,
    ``jobs`` renderers at a time. A ``concurrent.futures``-style executor (``submit`` ->
    future; e.g. ``distributed.Client(...).get_executor()``, see :func:`open_executor`)
    instead gets one task per (scene, renderer) pair, :func:`remote_pair`, which renders
    in a worker process of the executor's machine (kept per renderer between pairs) with
    the same timeout and crash isolation, judges there, and sends back the result and
    the frame.
    """
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.monotonic()
    # command-protocol candidates enforce their own limit too (their worker may be killed first)
    os.environ.setdefault("GFX_ORACLE_CMD_TIMEOUT", f"{timeout + 5:g}")
    results_path = out / "results.jsonl"
    done: dict[tuple[str, str], Result] = {}
    if resume:
        fields = set(Result.__dataclass_fields__)
        for d in load_results(results_path):
            if {"scene", "renderer", "verdict"} <= set(d):
                done[(d["scene"], d["renderer"])] = Result(**{k: v for k, v in d.items() if k in fields})
    todo = [(sf, r) for r in renderers for sf in scenes if (sf.name, r) not in done]
    refs: dict[str, tuple[Frame, str]] = {}
    for sf in scenes:
        refs[sf.name] = reference(sf, timeout)
        save_frame(out, sf.name, "golden", refs[sf.name][0])
    tmp = results_path.with_suffix(".jsonl.tmp")
    tmp.write_text("".join(r.to_json() + "\n" for r in done.values()))
    os.replace(tmp, results_path)
    lock = threading.Lock()
    progress = Progress(len(todo), progress_stream)
    infos: dict[str, dict] = {}
    results: list[Result] = list(done.values())

    def emit(r: Result) -> None:
        with lock:
            results.append(r)
            with results_path.open("a") as f:
                f.write(r.to_json() + "\n")
                f.flush()
                os.fsync(f.fileno())
        progress.step(r)

    stop = threading.Event()  # a renderer's declaration is invalid: the run stops (exit 2)

    def one_renderer(spec: str) -> None:
        if stop.is_set():
            return
        w = Worker(spec, hide=(out,))
        w.start()
        infos[spec] = worker_info(w)
        try:
            if w.conventions_error:
                stop.set()
                raise ConventionsError(w.conventions_error)
            for sf, r in todo:
                if r == spec and not stop.is_set():
                    emit(render_and_judge(w, spec, sf, refs[sf.name], out, timeout))
        finally:
            w.stop()

    if executor is None:
        with ThreadPoolExecutor(max_workers=max(1, jobs)) as ex:
            for f in [ex.submit(one_renderer, s) for s in renderers]:
                f.result()
    else:
        from conformance.runner.executors import run_on_executor

        run_on_executor(executor, todo, refs, out, timeout, emit, infos)
    order = {(s.name, r): i for i, (s, r) in enumerate((s, r) for s in scenes for r in renderers)}
    results.sort(key=lambda r: order.get((r.scene, r.renderer), 0))
    meta = run_metadata(scenes, {k: v[1] for k, v in refs.items()}, infos, time.monotonic() - t_start)
    (out / "run.json").write_text(json.dumps(meta, indent=2, sort_keys=True) + "\n")
    return results, meta


def render_and_judge(w: Worker, spec: str, sf: SceneFile, ref: tuple[Frame, str], out: Path,
          timeout: float) -> Result:
    base = {"scene": sf.name, "renderer": spec, "reference": ref[1]}
    if ref[0] is None:  # the golden failed its sha256 or pin: ref[1] names the file
        return Result(**base, verdict="error", message=ref[1])
    if not w.available:
        return Result(**base, verdict="unavailable", message=w.reason)
    missing = [c for c in sf.requires if c not in w.capabilities]
    if missing:
        return Result(**base, verdict="n/a", message=f"renderer lacks: {', '.join(missing)}")
    kind, payload, dt = w.render(sf.scene, timeout)
    base["flags"] = list(getattr(w, "flags", []))
    if kind == "error":
        return Result(**base, verdict="error", message=str(payload).strip(), time_s=dt)
    why = check_frame(payload, sf.scene)
    if why:
        return Result(**base, verdict="error", message=why, time_s=dt)
    save_frame(out, sf.name, spec, payload)
    try:
        ref = reference_for(sf, ref, w.conventions)
        base["reference"] = ref[1]
        verdict, m, th, msg = judge(sf, w.name, payload, ref[0], w.conventions)
    except Exception as e:  # noqa: BLE001 - a frame the metrics cannot judge is the renderer's error
        return Result(**base, verdict="error", message=f"cannot judge the frame: {type(e).__name__}: {e}", time_s=dt)
    stages, findings = [], []
    if verdict == "fail":
        stages, findings, msg = attribute(sf, payload, ref[0], msg)
    return Result(**base, verdict=verdict, metrics=m, thresholds=th, time_s=dt, message=msg,
                  passes=list(getattr(payload, "passes", []) or []),
                  work={k: int(v) for k, v in (getattr(payload, "work", None) or {}).items()},
                  stages=stages, findings=findings)


def worker_info(w: Worker) -> dict:
    """What run.json and the report record of a started renderer, its declaration included."""
    return {"name": w.name, "available": w.available, "reason": w.reason, "info": w.info,
            "capabilities": w.capabilities, "conventions": w.conventions.to_json()}


# --------------------------------------------------------------------------- one pair at a time
# Used by the pytest plugin (conformance.pytest_plugin), which runs one pair per test item.

def run_pair(w: Worker, spec: str, sf: SceneFile, out: Path, timeout: float = DEFAULT_TIMEOUT_S,
             ref: tuple[Frame, str] | None = None) -> Result:
    """One (scene, renderer) pair on a started Worker, exactly as :func:`run` judges it.

    Saves the reference and the renderer's frame under ``out/frames`` (for the report);
    ``ref`` defaults to :func:`reference`.
    """
    ref = ref if ref is not None else reference(sf)
    save_frame(out, sf.name, "golden", ref[0])
    return render_and_judge(w, spec, sf, ref, out, timeout)


def run_metadata(scenes: list[SceneFile], references: dict[str, str], renderers: dict[str, dict],
                 total_time_s: float) -> dict:
    """The ``run.json`` record :func:`run` writes, for callers that run pairs themselves.

    ``references``: scene name -> reference description; ``renderers``: spec -> the
    worker's ``{name, available, reason, info, capabilities}``.
    """
    return {
        "suite_version": __version__, "oracle_version": __version__, "git_commit": git_commit(),
        "date": time.strftime("%Y-%m-%d %H:%M:%S %Z"), "total_time_s": total_time_s,
        "machine": {"platform": platform.platform(), "python": platform.python_version(),
                    "cpus": os.cpu_count()},
        "renderers": renderers, "scenes": [{"name": s.name, "topic": s.topic, "description": s.description,
                                            "requires": list(s.requires), "reference": references.get(s.name, "")}
                                           for s in scenes],
    }
