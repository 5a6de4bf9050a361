"""Running pairs on a ``concurrent.futures``-style executor (dask.distributed)."""

from __future__ import annotations

import contextlib
import os
import tempfile
import threading
from concurrent.futures import Executor, as_completed
from pathlib import Path

from conformance.judging.conventions import ConventionsError
from conformance.runner.loop import reference_file, render_and_judge, safe_name, worker_info
from conformance.runner.record import Result
from conformance.runner.worker import Worker
from conformance.scene import SceneFile
from oracle.scene import Frame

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


def remote_pair(spec: str, sf: SceneFile, ref: tuple[Frame, str],
                timeout: float) -> tuple[Result, bytes | None, dict, bytes | None]:
    """One pair where an executor runs it: ``(result, frame npz bytes or None, worker info,
    npz bytes of the pair's own reference or None)`` (the last when the result names a
    ``reference_frame``: a live reference for the renderer's declared conventions).

    Judged exactly as :func:`run` judges locally (:func:`_pair`), on a Worker from this
    process's pool (started on first use, restarted after a crash or timeout).
    """
    os.environ.setdefault("GFX_ORACLE_CMD_TIMEOUT", f"{timeout + 5:g}")
    w = _checkout(spec)
    if w.conventions_error:
        with _POOL_LOCK:
            _POOL.setdefault(spec, []).append(w)
        raise ConventionsError(w.conventions_error)
    try:
        with tempfile.TemporaryDirectory(prefix="gfx-oracle-pair-") as d:
            res = render_and_judge(w, spec, sf, ref, Path(d), timeout)
            f = Path(d) / "frames" / safe_name(sf.name) / f"{safe_name(spec)}.npz"
            data = f.read_bytes() if f.exists() else None
            g = Path(d) / res.reference_frame if res.reference_frame else None
            ref_data = g.read_bytes() if g is not None and g.is_file() else None
        info = worker_info(w)
    finally:
        with _POOL_LOCK:
            _POOL.setdefault(spec, []).append(w)
    return res, data, info, ref_data


def run_on_executor(executor: Executor, todo: list, refs: dict, out: Path, timeout: float, emit, infos: dict) -> None:
    futures = {executor.submit(remote_pair, spec, sf, refs[sf.name], timeout): (sf, spec) for sf, spec in todo}
    for fut in as_completed(futures):
        sf, spec = futures[fut]
        try:
            res, data, info, ref_data = fut.result()
        except ConventionsError:  # a renderer's declaration is invalid: a usage error, stop
            for f in futures:
                f.cancel()
            raise
        except Exception as e:  # noqa: BLE001 - the task itself failed (a lost executor worker, say)
            res, data, info = Result(scene=sf.name, renderer=spec, verdict="error", reference=refs[sf.name][1],
                                     message=f"executor task failed: {type(e).__name__}: {e}"), None, None
            ref_data = None
        if data is not None:
            d = out / "frames" / safe_name(sf.name)
            d.mkdir(parents=True, exist_ok=True)
            (d / f"{safe_name(spec)}.npz").write_bytes(data)
        if ref_data is not None:
            g = out / reference_file(sf.name, spec)
            g.parent.mkdir(parents=True, exist_ok=True)
            g.write_bytes(ref_data)
        if info is not None:
            infos.setdefault(spec, info)
        emit(res)
    for spec in {spec for _, spec in todo} - set(infos):
        infos[spec] = {"name": spec, "available": False, "reason": "no pair of it ran", "info": {},
                       "capabilities": []}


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
        yield client.get_executor()
    finally:
        with contextlib.suppress(Exception):
            client.run(release_workers)
        client.close()
