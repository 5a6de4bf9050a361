"""A renderer in its own child process (``multiprocessing`` spawn).

A renderer that crashes the interpreter, hangs past its timeout or leaks cannot take the
run with it: the pair gets ``error`` with the reason and the worker is restarted. It also
keeps one GL context per process, which pyrender needs.
"""

from __future__ import annotations

import multiprocessing as mp
import time
import traceback
from typing import Any

from conformance.judging import conventions
from conformance.scene.budgets import WORKER_MEMORY_BYTES
from oracle.scene import Scene

DEFAULT_TIMEOUT_S = 120.0
STARTUP_TIMEOUT_S = 180.0


#: Address-space cap of a worker process (bytes): a renderer that leaks until it is stopped
#: gets MemoryError or is killed, and its pair an ``error``, instead of taking the machine.
#: One number for the whole suite: scene budgets are derived from it (conformance/scene/budgets.py).
MEMORY_LIMIT = WORKER_MEMORY_BYTES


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
        conn.send(("ready", ok, reason, info, sorted(r.capabilities), getattr(r, "name", spec),
                   getattr(r, "conventions", None)))
    except BaseException as e:  # noqa: BLE001 - any failure to start is "unavailable"
        conn.send(("ready", False, f"{type(e).__name__}: {e}", {}, [], spec, None))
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
        #: What the renderer declares (conformance.judging.conventions); defaults until it starts.
        self.conventions = conventions.DEFAULT
        #: Why its declaration is invalid ("" when it is fine): a usage error, the run stops.
        self.conventions_error = ""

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
            _, ok, reason, info, caps, name, declared = parent.recv()
        except EOFError:
            code = self.proc.exitcode
            self.kill()
            self.available, self.reason = False, f"renderer process died while starting (exit code {code})"
            return
        self.available, self.reason, self.info, self.capabilities, self.name = ok, reason, info, caps, name
        try:
            self.conventions, self.conventions_error = conventions.parse(declared, f"renderer {self.spec!r}"), ""
        except conventions.ConventionsError as e:
            self.conventions, self.conventions_error = conventions.DEFAULT, str(e)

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
