"""The run loop: every (scene, renderer) pair -> a verdict, streamed to results.jsonl.

One writer: only this process (the judge) writes ``results.jsonl`` and ``run.json``
(:class:`~conformance.runner.record.ResultsFile`, every line signed); renderers run in
worker processes that never see the output folder's files through the loop. The output
folder is locked for the run (``OUT/.lock``, an exclusive ``flock``): a second run on it
stops at once with :class:`OutputLocked`.

``--resume`` keeps a finished pair when its scene file's content (checks included), its
renderer spec and the renderer's reported configuration are what they were; it refuses a
folder whose run configuration (:func:`run_config`) differs. Ctrl-C stops the run: the
pairs in flight are dropped (never recorded), every finished pair stays, and
:class:`KeyboardInterrupt` reaches the caller (the CLI exits 130).

One render ahead: locally, each renderer's thread sends the next pair's scene to its
worker (:meth:`Worker.start_render`) as soon as the current pair's answer is in and
before that frame is judged, so the worker renders while the judge judges; a reader
thread takes each answer when it arrives (a candidate's time is send -> arrival, never
the judging before it) and kills the worker at the deadline. Only a pair that renders
(not kept by ``--resume``, not n/a) is sent ahead, only to a live worker (after a crash or
timeout the next pair restarts it, as before), at most one at a time. A retry waits for
the render sent ahead and keeps its answer for its own pair, then re-renders on the same
worker: the overlap stays for ``--retries`` runs, at the price of the retry coming after
the next scene's render instead of right after the failed one. A stopped run drops the
render in flight (:meth:`Worker.stop`). A renderer beyond the first ``jobs`` has its worker
started at the run's start, while it waits for a thread (a stopped run kills it).
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import os
import platform
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from concurrent.futures import Executor, ThreadPoolExecutor
from pathlib import Path

import numpy as np

from conformance import golden
from conformance.judging import memo
from conformance.judging.conventions import ConventionsError
from conformance.judging.judge import attribute, check_frame, reference, reference_for
from conformance.runner import record, sandbox
from conformance.runner.progress import Progress
from conformance.runner.record import FAILURES, Result, ResultsFile
from conformance.runner.worker import DEFAULT_TIMEOUT_S, Render, Worker
from conformance.scene import SceneFile
from oracle import __version__
from oracle.scene import Frame


class OutputLocked(RuntimeError):
    """Another run holds the output folder's lock (a usage error: exit status 2)."""


class ResumeError(ValueError):
    """``--resume`` into a folder it cannot continue (a usage error: exit status 2)."""


def git_commit() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                              cwd=Path(__file__).parent.parent, timeout=5).stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def safe_name(name: str) -> str:
    """A file-name-safe form of a scene or renderer name (no separators, no ``..``).

    A name that is already safe is kept as is; any other gets a short hash of the full
    name appended, so two names never share a folder (``x y`` and ``x_y`` differ). A name
    ending in :data:`REFERENCE_SUFFIX` is hashed too, so that no renderer's frame file is
    another renderer's reference file (:func:`reference_file`).
    """
    s = "".join(ch if (ch.isascii() and ch.isalnum()) or ch in "-_." else "_" for ch in name)
    if (s == name and s and len(s) <= 80 and ".." not in s and not s.startswith(".")
            and not s.endswith(REFERENCE_SUFFIX)):
        return s
    s = s.replace("..", "__").lstrip(".")[:60] or "_"
    return f"{s}-{hashlib.sha256(name.encode()).hexdigest()[:10]}"


#: What :func:`reference_file` appends to a renderer's safe name.
REFERENCE_SUFFIX = ".reference"


def reference_file(scene: str, renderer: str) -> str:
    """Where, relative to the output folder, the runner saves the reference a pair was
    judged against when it is not the scene's golden (a live oracle render for the
    renderer's declared conventions, :func:`conformance.judging.judge.reference_for`):
    ``frames/<scene>/<renderer>.reference.npz``, both names in :func:`safe_name` form."""
    return f"frames/{safe_name(scene)}/{safe_name(renderer)}{REFERENCE_SUFFIX}.npz"


def save_reference(out: Path, scene: str, renderer: str, frame: Frame) -> str:
    """Save a pair's own reference frame (:func:`reference_file`); its relative path."""
    rel = reference_file(scene, renderer)
    p = out / rel
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_bytes(golden.frame_bytes(frame))
    return rel


def save_frame(out: Path, scene: str, renderer: str, frame: Frame | None) -> None:
    if frame is None:  # no reference: the golden failed its pin (every pair of it is an error)
        return
    d = out / "frames" / safe_name(scene)
    d.mkdir(parents=True, exist_ok=True)
    (d / f"{safe_name(renderer)}.npz").write_bytes(golden.frame_bytes(frame))


def scene_hash(sf: SceneFile) -> str:
    """Hash of everything a verdict depends on in a scene file: the validated content,
    checks included, and the rendering hash (which covers asset files' bytes)."""
    h = hashlib.sha256(json.dumps(sf.raw, sort_keys=True, default=str).encode())
    h.update(sf.sha256.encode())
    return h.hexdigest()[:16]


def config_hash(wi: dict) -> str:
    """Hash of a renderer's reported configuration: of a :func:`worker_info` record, its
    ``info()`` (GL renderer, variant, versions...) and its declared conventions."""
    keep = {"info": wi.get("info") or {}, "conventions": wi.get("conventions")}
    return hashlib.sha256(json.dumps(keep, sort_keys=True, default=str).encode()).hexdigest()[:16]


def run_config(scenes: list[SceneFile], renderers: list[str], timeout: float, retries: int,
               shard: str = "") -> dict:
    """What identifies a run for ``--resume`` and ``conformance merge``: suite version,
    renderer specs, scene names, timeout, retries and shard."""
    return {"suite_version": __version__, "renderers": list(renderers), "scenes": [s.name for s in scenes],
            "timeout": timeout, "retries": retries, "shard": shard}


@contextlib.contextmanager
def locked(out: Path):
    """Hold ``out/.lock`` (exclusive, non-blocking) for the block; :class:`OutputLocked` if taken."""
    import fcntl

    out.mkdir(parents=True, exist_ok=True)
    fd = os.open(out / ".lock", os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            other = os.pread(fd, 64, 0).decode(errors="replace").strip() or "?"
            raise OutputLocked(f"--out {out}: another run (pid {other}) is using this folder; wait for it to "
                               "finish or choose another --out") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        yield
    finally:
        os.close(fd)


@contextlib.contextmanager
def _sigint_blocked():
    """SIGINT blocked in this thread for the block: processes started here inherit the
    mask, so Ctrl-C reaches the judge only, which stops the workers itself."""
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def start_worker(spec: str, out: Path | None = None) -> Worker:
    """A started Worker for ``spec`` (its sandbox hiding the output folder ``out``) whose
    process ignores Ctrl-C (the judge handles it)."""
    w = Worker(spec, hide=(out,) if out is not None else ())
    with _sigint_blocked():
        w.start()
    return w


def spec_error(spec: str, w: Worker) -> str:
    """The load error of a spec that does not resolve (import error, no such class), else ''."""
    from conformance.renderers import BUILTIN

    if spec in BUILTIN or w.available:
        return ""
    return w.reason if w.reason.startswith("RendererSpecError") else ""


def worker_info(w: Worker) -> dict:
    """What run.json and the report record of a started renderer, its declaration included."""
    return {"name": w.name, "available": w.available, "reason": w.reason, "info": w.info,
            "capabilities": w.capabilities, "conventions": w.conventions.to_json()}


@dataclasses.dataclass
class _State:
    """What a run's threads share: the writer, the results so far, the stop flag."""

    file: ResultsFile
    progress: Progress
    #: Finished pairs kept from the resumed run, and pairs judged in this run (writing order).
    kept: list[Result] = dataclasses.field(default_factory=list)
    emitted: list[Result] = dataclasses.field(default_factory=list)
    stop: threading.Event = dataclasses.field(default_factory=threading.Event)
    lock: threading.Lock = dataclasses.field(default_factory=threading.Lock)
    workers: list[Worker] = dataclasses.field(default_factory=list)
    #: Called with each recorded result (the report draws a finished scene's images meanwhile).
    on_result: Callable[[Result], None] | None = None

    def emit(self, r: Result) -> None:
        with self.lock:
            if self.stop.is_set():  # interrupted: a pair in flight is never recorded
                return
            self.emitted.append(r)
            self.file.append(r)
        self.progress.step(r)
        if self.on_result is not None:
            with contextlib.suppress(Exception):  # an observer's failure never costs a result
                self.on_result(r)


def _load_done(out: Path, cfg: dict, scenes: list[SceneFile]) -> tuple[str, bytes, list[dict]]:
    """For ``--resume``: (run id, key, kept records) of the run in ``out``."""
    try:
        meta = json.loads((out / "run.json").read_text())
    except FileNotFoundError:
        raise ResumeError(f"--resume: {out} has no run.json (no run to resume there); run without --resume") from None
    except (OSError, ValueError, RecursionError) as e:
        raise ResumeError(f"--resume: {out}/run.json is unreadable ({e}); run without --resume") from None
    if not isinstance(meta, dict) or not isinstance(meta.get("run_id"), str):
        raise ResumeError(f"--resume: {out}/run.json has no run_id (made by an older version?); "
                          "run without --resume or choose another --out")
    old = meta.get("config")
    if old != cfg:
        diff = [k for k in cfg if not isinstance(old, dict) or old.get(k) != cfg[k]]
        raise ResumeError(f"--resume: {out} holds a run with another configuration ({', '.join(diff) or 'unknown'} "
                          "differ); run the same command as before, or choose another --out")
    key = record.read_key(meta["run_id"])
    if key is None:
        raise ResumeError(f"--resume: the key of the run in {out} is not on this machine "
                          f"({record.key_path(meta['run_id'])}); its results cannot be verified: "
                          "run without --resume")
    warnings: list[str] = []
    recs = record.read_results(out / "results.jsonl", key, warnings)
    for w in warnings:
        print(f"conformance: warning: {w}", file=__import__("sys").stderr)
    hashes = {s.name: scene_hash(s) for s in scenes}
    kept = [d for d in recs if hashes.get(d["scene"]) == d.get("scene_hash") and d["renderer"] in cfg["renderers"]]
    return meta["run_id"], key, kept


def _note(stream, text: str) -> None:
    """One line of what the run is doing before its first pair (start-up takes seconds)."""
    try:
        stream.write(text + "\n")
        stream.flush()
    except (OSError, ValueError):
        pass  # a closed or broken stream costs the run nothing


def run(scenes: list[SceneFile], renderers: list[str], out: Path, jobs: int = 1,
        timeout: float = DEFAULT_TIMEOUT_S, progress_stream=None, resume: bool = False,
        executor: Executor | None = None, retries: int = 0, expectations=None,
        shard: str = "", on_result: Callable[[Result], None] | None = None) -> tuple[list[Result], dict]:
    """Run every pair, write ``out/results.jsonl`` (streamed, signed) and ``out/run.json``.

    ``retries``: a pair that fails, errors, crashes or times out without an expectation
    saying so is rendered up to this many more times; if one passes, its verdict is
    ``flake``. ``expectations``: a :class:`conformance.ci.expectations.Expectations`
    applied to every judged pair. ``resume``: see the module docstring. ``on_result``:
    called (in the thread that judged it) with every result recorded in this run.

    ``executor``: None (the default) runs each renderer in its own local worker process,
    ``jobs`` renderers at a time. A ``concurrent.futures``-style executor (``submit`` ->
    future; e.g. ``distributed.Client(...).get_executor()``, see :func:`open_executor`)
    instead gets one task per (scene, renderer) pair, :func:`remote_pair`, which renders
    in a worker process of the executor's machine with the same timeout and crash
    isolation, judges there, and sends back the result and the frame (there, ``--resume``
    keys pairs by scene content and spec, and pairs are not retried: a dask task is one render).
    """
    with locked(out):
        return _run_locked(scenes, renderers, out, jobs, timeout, progress_stream, resume, executor, retries,
                           expectations, shard, on_result)


def _run_locked(scenes, renderers, out, jobs, timeout, progress_stream, resume, executor, retries, expectations,
                shard, on_result=None) -> tuple[list[Result], dict]:
    from conformance.ci.expectations import Expectations

    expectations = expectations or Expectations()
    t_start = time.monotonic()
    # command-protocol candidates enforce their own limit too (their worker may be killed first)
    os.environ.setdefault("GFX_ORACLE_CMD_TIMEOUT", f"{timeout + 5:g}")
    cfg = run_config(scenes, renderers, timeout, retries, shard)
    if resume:
        run_id, key, done_recs = _load_done(out, cfg, scenes)
    else:
        run_id, done_recs = record.new_run_id(), []
        key = record.make_key(run_id)
    stream = progress_stream or sys.stderr
    _note(stream, f"starting {len(renderers)} renderer(s): {', '.join(renderers)}")
    started = _probe(renderers, out)
    _note(stream, f"reading the references of {len(scenes)} scene(s)")
    refs: dict[str, tuple[Frame, str]] = {}
    for sf in scenes:
        refs[sf.name] = reference(sf, timeout)
        save_frame(out, sf.name, "golden", refs[sf.name][0])
    meta_base = {"run_id": run_id, "config": cfg}
    _write_meta(out, {**meta_base, "complete": False})
    results_file = ResultsFile(out / "results.jsonl", key)
    results_file.rewrite(done_recs)
    done = {(d["scene"], d["renderer"]): d for d in done_recs}
    todo = [(sf, r) for r in renderers for sf in scenes
            if (sf.name, r) not in done or executor is None]  # locally, kept pairs are checked per renderer
    st = _State(results_file, Progress(sum(1 for sf, r in todo if (sf.name, r) not in done), progress_stream),
                on_result=on_result)
    infos: dict[str, dict] = {}
    pair_args = (refs, out, timeout, retries, expectations, st.stop)
    try:
        if executor is None:
            _run_local(st, started, renderers, todo, done, infos, jobs, pair_args)
        else:
            from conformance.runner.executors import run_on_executor

            todo = [(sf, r) for sf, r in todo if (sf.name, r) not in done]
            st.kept += [expectations.apply(Result.from_dict(d), {}) for d in done.values()]
            hashes = {s.name: scene_hash(s) for s in scenes}

            def emit_remote(r: Result) -> None:
                wi = infos.get(r.renderer) or {}
                st.emit(expectations.apply(dataclasses.replace(r, scene_hash=hashes[r.scene],
                                                               config_hash=config_hash(wi)), wi.get("info") or {}))

            run_on_executor(executor, todo, refs, out, timeout, emit_remote, infos)
    except BaseException:
        st.stop.set()
        _kill_all(list(st.workers) + list(started.values()))
        raise
    # the judge's final record: exactly its own results, in writing order, re-signed
    results_file.rewrite([r.to_dict() for r in st.kept + st.emitted])
    order = {(s.name, r): i for i, (s, r) in enumerate((s, r) for s in scenes for r in renderers)}
    results = sorted(st.kept + st.emitted, key=lambda r: order.get((r.scene, r.renderer), 0))
    meta = run_metadata(scenes, {k: v[1] for k, v in refs.items()}, infos, time.monotonic() - t_start)
    _write_meta(out, {**meta, **meta_base, "complete": True})
    return results, {**meta, **meta_base}


def _kill_all(workers: list[Worker]) -> None:
    """Kill the workers' processes (from another thread than their owners: only signal
    them; each owner's thread then finds its worker dead and cleans up)."""
    for w in workers:
        proc = w.proc
        if proc is None:
            continue
        with contextlib.suppress(Exception):
            os.killpg(proc.pid, signal.SIGKILL)  # its process group (or PID namespace's root)
        with contextlib.suppress(Exception):
            proc.kill()


def _write_meta(out: Path, meta: dict) -> None:
    tmp = out / "run.json.tmp"
    tmp.write_text(json.dumps(meta, indent=2, sort_keys=True, default=str) + "\n")
    os.replace(tmp, out / "run.json")


def _probe(renderers: list[str], out: Path | None = None) -> dict[str, Worker]:
    """Start the workers of candidate specs up front, so that one that does not resolve
    stops the run before any pair (RendererSpecError, exit status 2)."""
    from conformance.renderers import BUILTIN, RendererSpecError

    started: dict[str, Worker] = {}
    for spec in renderers:
        if spec in BUILTIN:
            continue
        w = start_worker(spec, out)
        started[spec] = w
        why = spec_error(spec, w)
        if why:
            for x in started.values():
                x.stop()
            raise RendererSpecError(why.removeprefix("RendererSpecError: "))
    return started


def _run_local(st: _State, started: dict, renderers, todo, done, infos, jobs, pair_args) -> None:
    n = max(1, jobs)
    # a renderer that waits for a free thread gets its worker started meanwhile (Mitsuba's
    # start-up takes seconds), in a thread of its own; its renderer's thread takes it over
    waiting = [s for s in renderers[n:] if s not in started]
    pre_ex = ThreadPoolExecutor(max_workers=max(1, len(waiting)), thread_name_prefix="start worker")
    ahead = {s: pre_ex.submit(start_worker, s, pair_args[1]) for s in waiting}
    try:
        with ThreadPoolExecutor(max_workers=n) as ex:
            futs = [ex.submit(_one_renderer, st, started, s, todo, done, infos, pair_args, ahead) for s in renderers]
            try:
                for f in futs:
                    f.result()
            except BaseException:
                st.stop.set()
                _kill_all(list(st.workers) + list(started.values()))
                raise
    finally:
        pre_ex.shutdown(wait=True)
        for f in list(ahead.values()):  # started ahead, never taken over (a stopped run)
            with contextlib.suppress(Exception):
                f.result().kill()


def _one_renderer(st: _State, started: dict, spec: str, todo, done, infos, pair_args,
                  ahead: dict | None = None) -> None:
    """Every pair of one renderer, in order, on one worker, each next render sent before
    the current frame is judged (see the module docstring); ``ahead``: futures of workers
    started while this renderer waited for a thread."""
    signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})  # workers started here ignore Ctrl-C
    refs, out, timeout, expectations = pair_args[0], pair_args[1], pair_args[2], pair_args[4]
    fut = (ahead or {}).pop(spec, None)
    w = started.pop(spec, None) or (fut.result() if fut is not None else None) or start_worker(spec, out)
    st.workers.append(w)
    infos[spec] = worker_info(w)
    cfg = config_hash(infos[spec])
    ahead: dict[str, Render] = {}  # scene name -> its render, sent ahead

    def kept(sf: SceneFile) -> dict | None:
        old = done.get((sf.name, spec))
        return old if old is not None and old.get("config_hash") == cfg else None

    try:
        if w.conventions_error:  # a renderer's declaration is invalid: the run stops (exit 2)
            st.stop.set()
            raise ConventionsError(w.conventions_error)
        mine = [sf for sf, r in todo if r == spec]
        for i, sf in enumerate(mine):
            if st.stop.is_set():
                break
            old = kept(sf)
            if old is not None:
                with st.lock:
                    st.kept.append(expectations.apply(Result.from_dict(old), w.info))
                continue

            def send_next(later: list[SceneFile] = mine[i + 1:]) -> None:
                # the next pair that renders (not kept, not n/a), on a live worker only: a
                # restart stays where it was, after this pair is recorded with its worker's info;
                # one render ahead at most (a pair that did not render leaves the one sent before)
                if ahead or st.stop.is_set() or not w.alive():
                    return
                nxt = next((x for x in later if kept(x) is None and not _no_render(w, x, refs[x.name])), None)
                if nxt is not None:
                    ahead[nxt.name] = w.start_render(nxt.scene, timeout)

            st.emit(pair(w, spec, sf, *pair_args, pending=ahead.pop(sf.name, None), then=send_next))
    finally:
        w.stop()  # a render still in flight (stopped run) is dropped


def pair(w: Worker, spec: str, sf: SceneFile, refs: dict, out: Path, timeout: float, retries: int,
         expectations, stop: threading.Event | None = None, pending: Render | None = None,
         then: Callable[[], None] | None = None) -> Result:
    """One pair with retries and expectations: the Result the judge records (no retry
    once ``stop`` is set).

    ``pending``: this pair's first render, already sent (:meth:`Worker.start_render`).
    ``then``: called once, as soon as the first render's answer is in and before it is
    judged (the run loop sends the next pair's scene there). A retry re-renders on the same
    worker after any render in flight there has finished; that render's answer is kept.
    """
    ref = refs[sf.name]
    once = [then] if then is not None else []

    def after() -> None:
        if once:
            once.pop()()

    res = render_and_judge(w, spec, sf, ref, out, timeout, pending=pending, then=after)
    after()  # a pair that did not render (n/a, unavailable, no golden)
    tries, first = 1, res
    if not expectations.expects_failure(sf.name, spec, w.info):
        while res.verdict in FAILURES and tries <= retries and not (stop and stop.is_set()):
            tries += 1
            res = render_and_judge(w, spec, sf, ref, out, timeout)
        if res.verdict == "pass" and tries > 1:
            why = first.message.splitlines()[0] if first.message else ""
            res = dataclasses.replace(res, verdict="flake", judged="pass",
                                      message=f"{first.verdict} on attempt 1 ({why}); passed on attempt {tries}")
    res = dataclasses.replace(res, attempts=tries, scene_hash=scene_hash(sf), config_hash=config_hash(worker_info(w)))
    return expectations.apply(res, w.info)


def _error_verdict(message: str) -> str:
    """``timeout`` or ``crash`` for the worker's messages about a killed or dead process."""
    m = message.lstrip()
    if m.startswith("timed out after"):
        return "timeout"
    if m.startswith(("renderer process crashed", "renderer process died", "renderer could not be restarted")):
        return "crash"
    return "error"


def _same_frame(a: Frame, b: Frame) -> bool:
    """Whether two frames hold the same color, depth and mask (the same object, or equal)."""
    if a is b:
        return True
    depth = (a.depth is None) == (b.depth is None) and (a.depth is None or np.array_equal(a.depth, b.depth))
    return bool(depth and np.array_equal(a.color, b.color)
                and np.array_equal(a.aovs.get("mask"), b.aovs.get("mask")))


def _no_render(w: Worker, sf: SceneFile, ref: tuple[Frame, str]) -> tuple[str, str] | None:
    """(verdict, message) of a pair that is decided without a render, else None."""
    if ref[0] is None:  # the golden failed its sha256 or pin: ref[1] names the file
        return "error", ref[1]
    if not w.available:
        return "unavailable", w.reason
    missing = [c for c in sf.requires if c not in w.capabilities]
    if missing:
        return "n/a", f"renderer lacks: {', '.join(missing)}"
    return None


def render_and_judge(w: Worker, spec: str, sf: SceneFile, ref: tuple[Frame, str], out: Path,
                     timeout: float, pending: Render | None = None, then: Callable[[], None] | None = None) -> Result:
    """Render ``sf`` on ``w`` (or collect ``pending``, its render already sent), call
    ``then()`` once the answer is in, and judge the frame."""
    base = {"scene": sf.name, "renderer": spec, "reference": ref[1]}
    decided = _no_render(w, sf, ref)
    if decided is not None:
        return Result(**base, verdict=decided[0], message=decided[1])
    kind, payload, dt = w.collect(pending) if pending is not None else w.render(sf.scene, timeout)
    base["flags"] = list(getattr(w, "flags", []))
    if then is not None:
        then()
    if kind in ("timeout", "crash"):
        return Result(**base, verdict=kind, message=str(payload).strip(), time_s=dt)
    if kind == "error":
        return Result(**base, verdict=_error_verdict(str(payload)), message=str(payload).strip(), time_s=dt)
    why = check_frame(payload, sf.scene)
    if why:
        return Result(**base, verdict="error", message=why, time_s=dt)
    save_frame(out, sf.name, spec, payload)
    try:
        own = reference_for(sf, ref, w.conventions)
        if not _same_frame(own[0], ref[0]):  # judged against its own reference: the report compares with it
            base["reference_frame"] = save_reference(out, sf.name, spec, own[0])
        ref = own
        base["reference"] = ref[1]
        verdict, m, th, msg = memo.judged(sf, w.name, payload, ref[0], w.conventions,
                                          remember=sandbox.trusted(spec))
    except Exception as e:  # noqa: BLE001 - a frame the metrics cannot judge is the renderer's error
        return Result(**base, verdict="error", message=f"cannot judge the frame: {type(e).__name__}: {e}", time_s=dt)
    stages, findings = [], []
    if verdict == "fail":
        stages, findings, msg = attribute(sf, payload, ref[0], msg, m, th, w.conventions)
    return Result(**base, verdict=verdict, metrics=m, thresholds=th, time_s=dt, message=msg,
                  passes=list(getattr(payload, "passes", []) or []),
                  work={k: int(v) for k, v in (getattr(payload, "work", None) or {}).items()},
                  stages=stages, findings=findings)


# --------------------------------------------------------------------------- one pair at a time
# Used by the pytest plugin (conformance.pytest_plugin), which runs one pair per test item.

def run_pair(w: Worker, spec: str, sf: SceneFile, out: Path, timeout: float = DEFAULT_TIMEOUT_S,
             ref: tuple[Frame, str] | None = None, retries: int = 0, expectations=None) -> Result:
    """One (scene, renderer) pair on a started Worker, exactly as :func:`run` judges it
    (retries and expectations included).

    Saves the reference and the renderer's frame under ``out/frames`` (for the report);
    ``ref`` defaults to :func:`reference`.
    """
    from conformance.ci.expectations import Expectations

    ref = ref if ref is not None else reference(sf)
    save_frame(out, sf.name, "golden", ref[0])
    return pair(w, spec, sf, {sf.name: ref}, out, timeout, retries, expectations or Expectations())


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
                                            "requires": list(s.requires), "reference": references.get(s.name, ""),
                                            "tags": list(getattr(s, "tags", ()) or ())}
                                           for s in scenes],
    }
