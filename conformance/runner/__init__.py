"""The runner: every (scene, renderer) pair -> a verdict, streamed to results.jsonl.

Each renderer runs in its own worker process (``multiprocessing`` spawn), so a renderer
that crashes the interpreter, hangs past its timeout or leaks cannot take the run with
it: the pair gets ``error`` with the reason, the worker is restarted, and the other pairs
go on. It also keeps one GL context per process, which pyrender needs.
"""

from __future__ import annotations

import contextlib
import json
import multiprocessing as mp
import os
import platform
import subprocess
import sys
import tempfile
import threading
import time
import traceback
from concurrent.futures import Executor, ThreadPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from conformance import golden
from conformance.judging import metrics
from conformance.scene import SceneFile
from oracle import __version__
from oracle.pipeline import render as oracle_render
from oracle.scene import Frame, Scene

DEFAULT_TIMEOUT_S = 120.0
STARTUP_TIMEOUT_S = 180.0
VERDICTS = ("pass", "fail", "n/a", "error", "unavailable")


@dataclass
class Result:
    scene: str
    renderer: str
    verdict: str
    metrics: dict[str, float] = field(default_factory=dict)
    thresholds: dict[str, dict[str, Any]] = field(default_factory=dict)
    time_s: float | None = None
    message: str = ""
    reference: str = ""
    passes: list[str] = field(default_factory=list)
    work: dict[str, int] = field(default_factory=dict)
    #: For a fail: the pipeline stages the difference is attributed to, most pixels first
    #: (conformance.judging.attribution; "unattributed" when nothing explains it).
    stages: list[str] = field(default_factory=list)
    #: ... and the findings behind them: stage, hypothesis, pixels, message, values.
    findings: list[dict[str, Any]] = field(default_factory=list)

    def to_json(self) -> str:
        def clean(v: Any) -> Any:
            if isinstance(v, float) and not np.isfinite(v):
                return None if np.isnan(v) else ("inf" if v > 0 else "-inf")
            if isinstance(v, dict):
                return {k: clean(x) for k, x in v.items()}
            return v

        return json.dumps(clean(asdict(self)), sort_keys=True)


# --------------------------------------------------------------------------- worker
#: Address-space cap of a worker process (bytes): a renderer that leaks until it is stopped
#: gets MemoryError or is killed, and its pair an ``error``, instead of taking the machine.
MEMORY_LIMIT = int(float(os.environ.get("GFX_ORACLE_WORKER_MEMORY_GB", "8")) * 2**30)


def _limit_memory() -> None:
    try:
        import resource

        resource.setrlimit(resource.RLIMIT_AS, (MEMORY_LIMIT, MEMORY_LIMIT))
    except (ImportError, ValueError, OSError):  # not on this platform: run without a cap
        pass


def _worker_main(spec: str, conn) -> None:  # runs in the child process
    _limit_memory()
    from conformance.renderers import load_renderer

    try:
        r = load_renderer(spec)
        ok, reason = r.availability()
        info = r.info() if ok else {}
        conn.send(("ready", ok, reason, info, sorted(r.capabilities), getattr(r, "name", spec)))
    except BaseException as e:  # noqa: BLE001 - any failure to start is "unavailable"
        conn.send(("ready", False, f"{type(e).__name__}: {e}", {}, [], spec))
        return
    while True:
        try:
            scene = conn.recv()
        except EOFError:
            break
        if scene is None:
            break
        t0 = time.perf_counter()
        try:
            frame = r.render(scene)
            msg = ("frame", frame, time.perf_counter() - t0)
        except BaseException as e:  # noqa: BLE001 - a candidate's exception is its verdict
            tb = traceback.format_exc(limit=4)
            msg = ("error", f"render raised {type(e).__name__}: {e}\n{tb}", time.perf_counter() - t0)
        try:
            conn.send(msg)
        except Exception as e:  # noqa: BLE001 - e.g. an unpicklable return value
            conn.send(("error", f"render returned something that cannot be sent: {e}", msg[2]))
    try:
        r.close()
    except Exception:  # noqa: BLE001
        pass


class Worker:
    """One renderer in a child process; restarted after a crash or a timeout."""

    def __init__(self, spec: str) -> None:
        self.spec = spec
        self.ctx = mp.get_context("spawn")
        self.proc = None
        self.conn = None
        self.available = False
        self.reason = ""
        self.info: dict[str, str] = {}
        self.capabilities: list[str] = []
        self.name = spec

    def start(self) -> None:
        parent, child = self.ctx.Pipe()
        self.proc = self.ctx.Process(target=_worker_main, args=(self.spec, child), daemon=True)
        self.proc.start()
        child.close()
        self.conn = parent
        if not parent.poll(STARTUP_TIMEOUT_S):
            self.kill()
            self.available, self.reason = False, f"did not start within {STARTUP_TIMEOUT_S:.0f} s"
            return
        try:
            _, ok, reason, info, caps, name = parent.recv()
        except EOFError:
            code = self.proc.exitcode
            self.kill()
            self.available, self.reason = False, f"renderer process died while starting (exit code {code})"
            return
        self.available, self.reason, self.info, self.capabilities, self.name = ok, reason, info, caps, name

    def kill(self) -> None:
        if self.proc is not None and self.proc.is_alive():
            self.proc.kill()
            self.proc.join(5)
        self.proc = None

    def stop(self) -> None:
        if self.proc is not None and self.proc.is_alive():
            try:
                self.conn.send(None)
                self.proc.join(10)
            except (BrokenPipeError, OSError):
                pass
        self.kill()

    def render(self, scene: Scene, timeout: float) -> tuple[str, Any, float]:
        if self.proc is None or not self.proc.is_alive():
            self.start()
            if not self.available:
                return "error", f"renderer could not be restarted: {self.reason}", 0.0
        t0 = time.perf_counter()
        try:
            self.conn.send(scene)
            if not self.conn.poll(timeout):
                self.kill()
                return "error", f"timed out after {timeout:g} s (killed)", time.perf_counter() - t0
            return self.conn.recv()
        except (EOFError, BrokenPipeError, ConnectionResetError):
            self.proc.join(5)
            code = self.proc.exitcode
            self.kill()
            return "error", f"renderer process crashed (exit code {code})", time.perf_counter() - t0


# --------------------------------------------------------------------------- judging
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


# --------------------------------------------------------------------------- progress
class Progress:
    """A progress bar with ETA on a terminal; plain log lines otherwise."""

    def __init__(self, total: int, stream=None) -> None:
        self.total, self.done, self.t0 = total, 0, time.monotonic()
        self.stream = stream or sys.stderr
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self.lock = threading.Lock()

    def step(self, r: Result) -> None:
        with self.lock:
            self.done += 1
            el = time.monotonic() - self.t0
            eta = el / self.done * (self.total - self.done)
            if self.tty:
                w = 30
                k = int(w * self.done / max(self.total, 1))
                self.stream.write(f"\r[{'#' * k}{'.' * (w - k)}] {self.done}/{self.total} "
                                  f"ETA {eta:4.0f}s  {r.scene} x {r.renderer}: {r.verdict}\x1b[K")
                if self.done == self.total:
                    self.stream.write("\n")
            else:
                t = f"{r.time_s:.2f} s" if r.time_s is not None else "-"
                self.stream.write(f"[{self.done}/{self.total}] {r.scene} x {r.renderer}: "
                                  f"{r.verdict} ({t}) ETA {eta:.0f}s\n")
            self.stream.flush()


# --------------------------------------------------------------------------- run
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


def save_frame(out: Path, scene: str, renderer: str, frame: Frame) -> None:
    d = out / "frames" / safe_name(scene)
    d.mkdir(parents=True, exist_ok=True)
    (d / f"{safe_name(renderer)}.npz").write_bytes(golden.frame_bytes(frame))


def load_results(path: Path) -> list[dict]:
    """Results already in a results.jsonl; a torn last line (a run killed mid-write) is dropped."""
    out = []
    if not path.exists():
        return out
    for line in path.read_text().splitlines():
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return out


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
        refs[sf.name] = reference(sf)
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

    def one_renderer(spec: str) -> None:
        w = Worker(spec)
        w.start()
        infos[spec] = {"name": w.name, "available": w.available, "reason": w.reason,
                       "info": w.info, "capabilities": w.capabilities}
        try:
            for sf, r in todo:
                if r == spec:
                    emit(_pair(w, spec, sf, refs[sf.name], out, timeout))
        finally:
            w.stop()

    if executor is None:
        with ThreadPoolExecutor(max_workers=max(1, jobs)) as ex:
            for f in [ex.submit(one_renderer, s) for s in renderers]:
                f.result()
    else:
        _run_on_executor(executor, todo, refs, out, timeout, emit, infos)
    order = {(s.name, r): i for i, (s, r) in enumerate((s, r) for s in scenes for r in renderers)}
    results.sort(key=lambda r: order.get((r.scene, r.renderer), 0))
    meta = run_metadata(scenes, {k: v[1] for k, v in refs.items()}, infos, time.monotonic() - t_start)
    (out / "run.json").write_text(json.dumps(meta, indent=2, sort_keys=True) + "\n")
    return results, meta


def _pair(w: Worker, spec: str, sf: SceneFile, ref: tuple[Frame, str], out: Path,
          timeout: float) -> Result:
    base = {"scene": sf.name, "renderer": spec, "reference": ref[1]}
    if not w.available:
        return Result(**base, verdict="unavailable", message=w.reason)
    missing = [c for c in sf.requires if c not in w.capabilities]
    if missing:
        return Result(**base, verdict="n/a", message=f"renderer lacks: {', '.join(missing)}")
    kind, payload, dt = w.render(sf.scene, timeout)
    if kind == "error":
        return Result(**base, verdict="error", message=str(payload).strip(), time_s=dt)
    why = check_frame(payload, sf.scene)
    if why:
        return Result(**base, verdict="error", message=why, time_s=dt)
    save_frame(out, sf.name, spec, payload)
    try:
        verdict, m, th, msg = judge(sf, w.name, payload, ref[0])
    except Exception as e:  # noqa: BLE001 - a frame the metrics cannot judge is the renderer's error
        return Result(**base, verdict="error", message=f"cannot judge the frame: {type(e).__name__}: {e}", time_s=dt)
    stages, findings = [], []
    if verdict == "fail":
        stages, findings, msg = _attribute(sf, payload, ref[0], msg)
    return Result(**base, verdict=verdict, metrics=m, thresholds=th, time_s=dt, message=msg,
                  passes=list(getattr(payload, "passes", []) or []),
                  work={k: int(v) for k, v in (getattr(payload, "work", None) or {}).items()},
                  stages=stages, findings=findings)


def _attribute(sf: SceneFile, frame: Frame, ref: Frame, msg: str) -> tuple[list[str], list[dict], str]:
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


# --------------------------------------------------------------------------- one pair at a time
# Used by the pytest plugin (conformance.pytest_plugin), which runs one pair per test item.
def reference(sf: SceneFile) -> tuple[Frame, str]:
    """What a scene is judged against: its golden, else a live oracle render (and why)."""
    g, why = golden.load_golden(sf)
    if g is None:
        return oracle_render(sf.scene), f"live oracle render ({why})"
    return g, "golden"


def run_pair(w: Worker, spec: str, sf: SceneFile, out: Path, timeout: float = DEFAULT_TIMEOUT_S,
             ref: tuple[Frame, str] | None = None) -> Result:
    """One (scene, renderer) pair on a started Worker, exactly as :func:`run` judges it.

    Saves the reference and the renderer's frame under ``out/frames`` (for the report);
    ``ref`` defaults to :func:`reference`.
    """
    ref = ref if ref is not None else reference(sf)
    save_frame(out, sf.name, "golden", ref[0])
    return _pair(w, spec, sf, ref, out, timeout)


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


# --------------------------------------------------------------------------- executors
# With an executor (dask.distributed, or any concurrent.futures-style one) the unit of
# work is one (scene, renderer) pair: it balances across machines and streams results as
# they finish. Each executor process keeps its started Workers per renderer between
# pairs (starting pyrender or Mitsuba costs ~1 s), and every render still runs in a
# Worker's own child process, so a crash or a hang costs that pair only, as locally.
_POOL: dict[str, list[Worker]] = {}
_POOL_LOCK = threading.Lock()


def _checkout(spec: str) -> Worker:
    with _POOL_LOCK:
        idle = _POOL.setdefault(spec, [])
        if idle:
            return idle.pop()
    w = Worker(spec)
    w.start()
    return w


def release_workers() -> int:
    """Stop the Workers this process keeps for :func:`remote_pair` (how many)."""
    with _POOL_LOCK:
        ws = [w for idle in _POOL.values() for w in idle]
        _POOL.clear()
    for w in ws:
        w.stop()
    return len(ws)


def remote_pair(spec: str, sf: SceneFile, ref: tuple[Frame, str], timeout: float) -> tuple[Result, bytes | None, dict]:
    """One pair where an executor runs it: ``(result, frame npz bytes or None, worker info)``.

    Judged exactly as :func:`run` judges locally (:func:`_pair`), on a Worker from this
    process's pool (started on first use, restarted after a crash or timeout).
    """
    os.environ.setdefault("GFX_ORACLE_CMD_TIMEOUT", f"{timeout + 5:g}")
    if mp.current_process().daemon:
        raise RuntimeError(DAEMON_HINT)
    w = _checkout(spec)
    try:
        with tempfile.TemporaryDirectory(prefix="gfx-oracle-pair-") as d:
            res = _pair(w, spec, sf, ref, Path(d), timeout)
            f = Path(d) / "frames" / safe_name(sf.name) / f"{safe_name(spec)}.npz"
            data = f.read_bytes() if f.exists() else None
        info = {"name": w.name, "available": w.available, "reason": w.reason, "info": w.info,
                "capabilities": w.capabilities}
    finally:
        with _POOL_LOCK:
            _POOL.setdefault(spec, []).append(w)
    return res, data, info


def _run_on_executor(executor: Executor, todo: list, refs: dict, out: Path, timeout: float, emit, infos: dict) -> None:
    futures = {executor.submit(remote_pair, spec, sf, refs[sf.name], timeout): (sf, spec) for sf, spec in todo}
    for fut in as_completed(futures):
        sf, spec = futures[fut]
        try:
            res, data, info = fut.result()
        except Exception as e:  # noqa: BLE001 - the task itself failed (a lost executor worker, say)
            res, data, info = Result(scene=sf.name, renderer=spec, verdict="error", reference=refs[sf.name][1],
                                     message=f"executor task failed: {type(e).__name__}: {e}"), None, None
        if data is not None:
            d = out / "frames" / safe_name(sf.name)
            d.mkdir(parents=True, exist_ok=True)
            (d / f"{safe_name(spec)}.npz").write_bytes(data)
        if info is not None:
            infos.setdefault(spec, info)
        emit(res)
    for spec in {spec for _, spec in todo} - set(infos):
        infos[spec] = {"name": spec, "available": False, "reason": "no pair of it ran", "info": {},
                       "capabilities": []}


#: Why a daemonic executor process cannot run pairs, and the fix.
DAEMON_HINT = ("this executor process is daemonic, and a daemonic process cannot start the renderer worker "
               "processes that isolate crashes and timeouts; start the dask workers with "
               "DASK_DISTRIBUTED__WORKER__DAEMON=False (dask config distributed.worker.daemon: false)")


def _is_daemon() -> bool:
    return bool(mp.current_process().daemon)


class ExecutorError(ValueError):
    """An ``--executor`` that is malformed or cannot be reached (a usage error)."""


@contextlib.contextmanager
def open_executor(url: str | None):
    """``None`` / ``"local"``: None (:func:`run`'s own local worker processes);
    ``"dask://HOST:PORT"``: the ``concurrent.futures`` executor of a dask.distributed
    client of that scheduler (``pip install 'gfx-oracle[dask]'``; every worker needs this
    project installed). On exit the workers' kept renderer processes are stopped
    (:func:`release_workers` on every worker) and the client is closed."""
    if url in (None, "", "local"):
        yield None
        return
    if not url.startswith("dask://") or not url[len("dask://"):]:
        raise ExecutorError(f"--executor {url!r}: use 'local' or 'dask://HOST:PORT'")
    try:
        from distributed import Client
    except ImportError as e:
        raise ExecutorError(f"--executor {url}: dask.distributed is not installed ({e}); "
                            "pip install 'gfx-oracle[dask]'") from None
    address = "tcp://" + url[len("dask://"):]
    try:
        client = Client(address, timeout=30)
    except Exception as e:  # noqa: BLE001 - OSError, TimeoutError, ...: say which scheduler
        raise ExecutorError(f"--executor {url}: cannot connect to the dask scheduler at {address} "
                            f"({type(e).__name__}: {e})") from None
    try:
        daemonic = [w for w, d in client.run(_is_daemon).items() if d]
    except Exception as e:  # noqa: BLE001
        client.close()
        raise ExecutorError(f"--executor {url}: cannot query the dask workers ({type(e).__name__}: {e})") from None
    if daemonic:
        client.close()
        raise ExecutorError(f"--executor {url}: {len(daemonic)} worker(s) cannot run pairs: {DAEMON_HINT}")
    try:
        yield client.get_executor()
    finally:
        with contextlib.suppress(Exception):
            client.run(release_workers)
        client.close()
