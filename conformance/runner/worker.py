"""A renderer in its own worker process, sandboxed unless it is a trusted built-in.

A renderer that crashes the interpreter, hangs past its timeout or leaks cannot take the
run with it: the pair gets ``error`` with the reason and the worker is restarted. It also
keeps one GL context per process, which pyrender needs.

The worker is a fresh ``python`` started by the judge, under bubblewrap for every
candidate (:mod:`conformance.runner.sandbox`); it speaks to the judge through two pipes
in the format of :mod:`conformance.runner.transport`: the judge sends its own pickles
(the scene), the worker answers with JSON and raw array bytes, which the judge checks
(dtype, shape, finiteness) before anything else sees them. Nothing a worker sends is ever
unpickled. Every read and write has a deadline, so no worker (nor a process it left
holding a pipe) can hang the judge.

A render is sent (:meth:`Worker.start_render`) and collected (:meth:`Worker.collect`)
apart, so the judge can do other work meanwhile: the scene is written at once, and a
reader thread times the answer when it arrives and kills the worker at the deadline;
:meth:`Worker.render` is the two in one call.
"""

from __future__ import annotations

import fcntl
import json
import os
import pickle
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from conformance.judging import conventions
from conformance.runner import sandbox, transport
from conformance.scene.budgets import WORKER_MEMORY_BYTES
from oracle.scene import Scene

DEFAULT_TIMEOUT_S = 120.0
STARTUP_TIMEOUT_S = 180.0
STOP_TIMEOUT_S = 10.0

#: Address-space cap of a worker process (bytes): a renderer that leaks until it is stopped
#: gets MemoryError or is killed, and its pair an ``error``, instead of taking the machine.
#: One number for the whole suite: scene budgets are derived from it (conformance/scene/budgets.py).
MEMORY_LIMIT = WORKER_MEMORY_BYTES
KEEP_ENV = "GFX_ORACLE_KEEP_TMP"

# The worker's first lines: read the judge's configuration (JSON) from the pipe, cap its
# memory, die with the judge, set sys.path, then load the transport module by file path.
_BOOT = """\
import json, os, sys
f = os.fdopen({rfd}, "rb")
c = json.loads(f.read(int.from_bytes(f.read(8), "big")))
try:
    import resource
    resource.setrlimit(resource.RLIMIT_AS, (c["memory_limit"], c["memory_limit"]))
except (ImportError, ValueError, OSError):
    pass
try:
    import ctypes
    ctypes.CDLL(None, use_errno=True).prctl(1, 9)  # PR_SET_PDEATHSIG, SIGKILL
    if os.getppid() != c["parent"] and not c["sandboxed"]:
        os._exit(0)
except (OSError, AttributeError):
    pass
sys.path[:] = c["path"] + [p for p in sys.path if p not in c["path"]]
import importlib.util
spec = importlib.util.spec_from_file_location("gfx_oracle_transport", c["transport"])
m = importlib.util.module_from_spec(spec)
spec.loader.exec_module(m)
m.worker_main(f, c)
"""


def _keep_tmp() -> bool:
    return os.environ.get(KEEP_ENV, "") not in ("", "0")


class Worker:
    """One renderer in a worker process; restarted after a crash or a timeout.

    ``hide``: folders the sandbox must hide besides the goldens and the home (the run's
    output folder). ``flags``: what the last render was flagged for (e.g. importing the
    oracle's renderer). ``sandbox`` (also in ``info``): ``"bwrap"``, or ``"none: why"``.
    """

    def __init__(self, spec: str, hide: tuple[Path, ...] | list[Path] = ()) -> None:
        self.spec = spec
        self.hide = [Path(h) for h in hide]
        self.proc: subprocess.Popen | None = None
        self.rfd = self.wfd = -1
        self.tmp: Path | None = None
        self.available = False
        self.reason = ""
        self.info: dict[str, str] = {}
        self.capabilities: list[str] = []
        self.name = spec
        self.flags: list[str] = []
        self.sandbox = ""
        self.sandboxed = False
        self._child_wfd = -1
        #: Flags of the worker itself, added to every render's (a candidate claiming a built-in's name).
        self.start_flags: list[str] = []
        #: What the renderer declares (conformance.judging.conventions); defaults until it starts.
        self.conventions = conventions.DEFAULT
        #: Why its declaration is invalid ("" when it is fine): a usage error, the run stops.
        self.conventions_error = ""
        #: The render sent and not yet collected (:meth:`start_render`), if any.
        self._inflight: Render | None = None

    # ------------------------------------------------------------------ starting
    def _plan(self, tmp: Path, afd_args: list[str]) -> tuple[list[str], dict[str, str], str]:
        """(argv prefix, environment, sandbox label) for this renderer."""
        if sandbox.trusted(self.spec):
            return [], dict(os.environ), sandbox.TRUSTED
        hidden = sandbox.hidden_paths(self.hide)
        env = sandbox.clean_env(dict(os.environ), hidden, tmp)
        exe, why = sandbox.probe()
        if exe is None:
            return [], env, f"none: {why}"
        argv0 = None
        if self.spec.startswith("cmd:"):
            from conformance.renderers.command import parse_command

            argv0 = parse_command(self.spec[4:])[0]
        afd_args[:] = sandbox.bwrap_args(hidden, sandbox.keep_paths(argv0), tmp)
        return [exe], env, sandbox.SANDBOXED

    def start(self) -> None:
        """Start the worker and read its handshake (``available``, ``capabilities``, ...)."""
        self.flags = []
        self.tmp = Path(tempfile.mkdtemp(prefix="gfx-oracle-sandbox-"))
        bw_args: list[str] = []
        prefix, env, label = self._plan(self.tmp, bw_args)
        self.sandbox, self.sandboxed = label, label == sandbox.SANDBOXED
        self.info = {"sandbox": label}
        if label.startswith("none:") and sandbox.strict():
            self._cleanup_tmp()
            self.available, self.reason = False, (f"{sandbox.STRICT_ENV}=1 and the candidate cannot be sandboxed: "
                                                  f"{label[len('none: '):]}")
            self.info = {"sandbox": label}
            return
        to_r, to_w = os.pipe()
        from_r, from_w = os.pipe()
        fds = [to_r, from_w]
        argv = [sys.executable, "-c", _BOOT.format(rfd=to_r)]
        if prefix:
            a_r, a_w = os.pipe()
            os.write(a_w, b"".join(a.encode() + b"\0" for a in bw_args))
            os.close(a_w)
            fds.append(a_r)
            argv = [*prefix, "--args", str(a_r), "--", *argv]
        try:
            # the worker's stdout goes to the judge's stderr: the judge's own stdout (the
            # summary, `list --json`) carries nothing a renderer printed
            self.proc = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=2, env=env, pass_fds=fds,
                                         start_new_session=True)
        except OSError as e:
            for fd in (to_r, to_w, from_r, from_w, *fds[2:]):
                os.close(fd)
            self._cleanup_tmp()
            self.available, self.reason = False, f"cannot start the worker process: {e}"
            return
        for fd in fds:
            os.close(fd)
        self.rfd, self.wfd, self._child_wfd = from_r, to_w, from_w
        fcntl.fcntl(to_w, fcntl.F_SETFL, fcntl.fcntl(to_w, fcntl.F_GETFL) | os.O_NONBLOCK)
        self._handshake(env)

    def _config(self, env: dict[str, str]) -> dict[str, Any]:
        from conformance.renderers import command

        cmd_t = os.environ.get(command.TIMEOUT_ENV)
        return {"spec": self.spec, "write_fd": -1, "path": [p for p in sys.path if p], "parent": os.getpid(),
                "memory_limit": MEMORY_LIMIT, "sandboxed": self.sandboxed,
                "transport": transport.__file__, "watch_oracle": not sandbox.trusted(self.spec),
                "command": {"timeout": float(cmd_t) if cmd_t else None, "keep": _keep_tmp(),
                            "sweep": self.sandboxed, "reaper": not self.sandboxed}}

    def _handshake(self, env: dict[str, str]) -> None:
        cfg = self._config(env)
        cfg["write_fd"] = self._child_wfd  # the number the worker inherited it under
        deadline = time.monotonic() + STARTUP_TIMEOUT_S
        try:
            data = json.dumps(cfg).encode()
            transport.write_all(self.wfd, len(data).to_bytes(8, "big") + data, deadline)
            doc = transport.read_message(self.rfd, deadline)
            if doc.get("kind") != "ready":
                raise transport.ProtocolError(f"expected a ready message, got {doc.get('kind')!r}")
        except transport.Deadline:
            self.kill()
            self.available, self.reason = False, f"did not start within {STARTUP_TIMEOUT_S:.0f} s"
            return
        except (EOFError, OSError):
            code = self._exit_code()
            self.kill()
            self.available, self.reason = False, f"renderer process died while starting (exit code {code})"
            return
        except transport.ProtocolError as e:
            self.kill()
            self.available, self.reason = False, f"renderer process sent a bad handshake: {e}"
            return
        info = doc.get("info") if isinstance(doc.get("info"), dict) else {}
        caps = doc.get("capabilities") if isinstance(doc.get("capabilities"), list) else []
        self.available = doc.get("ok") is True
        self.reason = str(doc.get("reason", ""))[:2000]
        self.info = {**{str(k)[:200]: str(v)[:2000] for k, v in list(info.items())[:64]}, "sandbox": self.sandbox}
        self.capabilities = sorted({str(c)[:100] for c in caps[:256]})
        self.name = str(doc.get("name") or self.spec)[:200]
        self.start_flags = []
        if not sandbox.trusted(self.spec) and self.name in sandbox.BUILTIN:
            # a built-in's name would hold it to that renderer's checks (per-renderer tolerances)
            self.start_flags = [f"claimed the built-in renderer name {self.name!r} (judged as {self.spec!r})"]
            self.name = self.spec
        try:
            self.conventions = conventions.parse(doc.get("conventions"), f"renderer {self.spec!r}")
            self.conventions_error = ""
        except conventions.ConventionsError as e:
            self.conventions, self.conventions_error = conventions.DEFAULT, str(e)

    # ------------------------------------------------------------------ stopping
    def _exit_code(self) -> int | None:
        if self.proc is None:
            return None
        try:
            code = self.proc.wait(5)
        except subprocess.TimeoutExpired:
            return None
        # bwrap reports a worker killed by signal N as 128 + N
        return -(code - 128) if self.sandboxed and code > 128 else code

    def _close_fds(self) -> None:
        for fd in (self.rfd, self.wfd):
            if fd >= 0:
                try:
                    os.close(fd)
                except OSError:
                    pass
        self.rfd = self.wfd = -1

    def _cleanup_tmp(self) -> None:
        if self.tmp is not None and not _keep_tmp():
            shutil.rmtree(self.tmp, ignore_errors=True)
        self.tmp = None

    def kill(self) -> None:
        """Kill the worker and everything it started (its PID namespace, or its process group);
        a render in flight is dropped (its reader thread waited for)."""
        self._abandon()
        self._kill()

    def _kill(self) -> None:
        if self.proc is not None:
            try:
                os.killpg(self.proc.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
            try:
                self.proc.kill()
                self.proc.wait(5)
            except (OSError, subprocess.TimeoutExpired):
                pass
        self.proc = None
        self._close_fds()
        self._cleanup_tmp()

    def stop(self) -> None:
        """Ask the worker to close its renderer and exit; kill it after STOP_TIMEOUT_S (at
        once if a render is in flight: that render is dropped)."""
        self._abandon()
        if self.proc is not None and self.proc.poll() is None and self.wfd >= 0:
            try:
                data = pickle.dumps(("stop",))
                transport.write_all(self.wfd, len(data).to_bytes(8, "big") + data, time.monotonic() + 2)
                self.proc.wait(STOP_TIMEOUT_S)
            except (OSError, transport.Deadline, subprocess.TimeoutExpired):
                pass
        self.kill()

    # ------------------------------------------------------------------ rendering
    def alive(self) -> bool:
        """Whether the worker process is running (a render sent now needs no restart)."""
        return self.proc is not None and self.proc.poll() is None

    def render(self, scene: Scene, timeout: float) -> tuple[str, Any, float]:
        """``("frame", Frame, seconds)`` or ``("error", message, seconds)``; the frame is
        already checked (dtype, shape, finiteness). ``flags`` says what it was flagged for.
        :meth:`start_render` then :meth:`collect`."""
        return self.collect(self.start_render(scene, timeout))

    def start_render(self, scene: Scene, timeout: float) -> Render:
        """Send ``scene`` to the worker and return; a reader thread takes the answer as it
        arrives (the render's time ends at its last byte) and kills the worker at the deadline (send
        time + ``timeout``) or on a protocol error. One render at a time: a render still in
        flight is waited for first (its answer stays in its :class:`Render`). A dead worker
        is restarted here, as :meth:`render` always did."""
        self._settle()
        if not self.alive():
            self.kill()
            self.start()
            if not self.available:
                r = Render(scene, timeout)
                r.result = ("error", f"renderer could not be restarted: {self.reason}", 0.0)
                return r
        r = Render(scene, timeout)
        # sent from this thread (the worker is idle, reading): the reader thread only waits
        r.result = self._guarded(r, self._send)
        if r.result is None:
            r.thread = threading.Thread(target=self._receive_into, args=(r,), name=f"render {self.spec}",
                                        daemon=True)
            self._inflight = r
            r.thread.start()
        return r

    def collect(self, r: Render) -> tuple[str, Any, float]:
        """The answer of a :meth:`start_render` (waiting for it if it has not arrived);
        sets ``flags`` to that render's."""
        r.wait()
        if self._inflight is r:
            self._inflight = None
        self.flags = list(r.flags)
        if r.raised is not None:  # not a renderer's fault (e.g. a scene that does not pickle): the caller's
            raise r.raised
        assert r.result is not None
        return r.result

    def _settle(self) -> None:
        """Wait for the render in flight, if any (called by the worker's owner only)."""
        r, self._inflight = self._inflight, None
        if r is not None:
            r.wait()

    def _abandon(self) -> None:
        """Drop the render in flight: kill the process (only signal it, its reader thread
        cleans up) and wait for that thread; a no-op from the reader thread itself."""
        r = self._inflight
        if r is None or r.thread is None or r.thread is threading.current_thread():
            return
        proc = self.proc
        if proc is not None and not r.done() and proc.poll() is None:  # never signal a reaped pid
            try:
                os.killpg(proc.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
            try:
                proc.kill()
            except OSError:
                pass
        self._settle()

    def _receive_into(self, r: Render) -> None:
        """The reader thread of one render: read the answer with the render's deadline and
        store it in ``r`` (a worker at fault is killed here, at once)."""
        try:
            r.result = self._guarded(r, self._receive)
        except BaseException as e:  # noqa: BLE001 - re-raised in the owner's thread by collect
            r.raised = e

    def _send(self, r: Render) -> None:
        data = pickle.dumps(("render", r.scene), protocol=pickle.HIGHEST_PROTOCOL)
        transport.write_all(self.wfd, len(data).to_bytes(8, "big") + data, r.deadline)

    def _receive(self, r: Render) -> tuple[str, Any, float]:
        doc = transport.read_message(self.rfd, r.deadline)
        r.arrived = time.perf_counter()
        r.flags = [*self.start_flags, *transport.flags_of(doc)]
        if doc["kind"] == "error":
            return "error", str(doc.get("message", ""))[:20000], self._time(r, doc)
        if doc["kind"] != "frame":
            raise transport.ProtocolError(f"unexpected message kind {doc['kind']!r}")
        frame = transport.frame_from(doc, self.rfd, r.deadline, r.scene.height, r.scene.width,
                                     received=r.arrive)
        return "frame", frame, self._time(r, doc)

    def _time(self, r: Render, doc: dict) -> float:
        """The judge's own clock for a candidate (a reported time is its word): from sending
        the scene to the last byte of the answer, taken in the reader thread whatever the
        judge is busy with; a trusted built-in's own measurement leaves the transfer out."""
        dt = r.arrived - r.sent
        return transport.number(doc.get("time_s"), dt) if sandbox.trusted(self.spec) else dt

    def _guarded(self, r: Render, step: Callable[[Render], Any]) -> Any:
        """``step(r)``, or the error answer of a worker that timed out, sent a bad frame,
        broke the protocol or died (killed, but for a bad frame: the stream is intact)."""
        try:
            return step(r)
        except transport.Deadline:
            self._kill()
            return "error", f"timed out after {r.timeout:g} s (killed)", time.perf_counter() - r.sent
        except transport.BadFrame as e:
            return "error", str(e), time.perf_counter() - r.sent
        except transport.ProtocolError as e:
            self._kill()
            return "error", f"renderer process broke the protocol: {e} (killed)", time.perf_counter() - r.sent
        except (EOFError, OSError):
            code = self._exit_code()
            self._kill()
            return "error", f"renderer process crashed (exit code {code})", time.perf_counter() - r.sent


class Render:
    """One render sent to a :class:`Worker`: the scene, when it was sent (``sent``,
    ``time.perf_counter``), its deadline (``deadline`` = send time + timeout, on
    ``time.monotonic``), and once its reader thread is done, the answer (``result``, as
    :meth:`Worker.render` returns it), its flags and when it arrived (``arrived``)."""

    def __init__(self, scene: Scene, timeout: float) -> None:
        self.scene, self.timeout = scene, timeout
        self.sent = time.perf_counter()
        self.deadline = time.monotonic() + timeout
        self.arrived: float | None = None
        self.result: tuple[str, Any, float] | None = None
        self.flags: list[str] = []
        self.raised: BaseException | None = None
        self.thread: threading.Thread | None = None

    def arrive(self) -> None:
        """The last byte of the answer is in (the render's time ends here)."""
        self.arrived = time.perf_counter()

    def done(self) -> bool:
        """Whether the answer (or the reason there is none) is in."""
        return self.thread is None or not self.thread.is_alive()

    def wait(self) -> None:
        """Wait for the reader thread (it ends by the deadline: it kills the worker then)."""
        if self.thread is not None:
            self.thread.join()
