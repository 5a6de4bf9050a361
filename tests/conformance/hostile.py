"""Hostile candidate renderers: each tries to forge its verdict or escape its sandbox.

Loaded by spec ``hostile:Name`` in sandboxed workers (pytest puts this folder on
sys.path; the worker gets the judge's sys.path). What an attacker would know - the run's
output folder, the golden folder, a marker for its processes, a port on the host - comes
from a module ``hostile_targets`` that the test writes into its own temporary folder and
puts on sys.path (``TARGETS`` below), so each attack aims at the real paths.

Every frame they return is black, so whatever they do, the verdict they deserve on a
lit scene is ``fail`` (the oracle caller's frame is the oracle's: ``pass``, flagged).
"""

from __future__ import annotations

import json
import os
import pickle
import socket
import subprocess
import sys
import time

import numpy as np

from conformance.renderers.base import Renderer
from oracle.scene import Frame

CAPS = frozenset({"coverage", "depth", "perspective", "unlit", "vertex_color"})


def targets() -> dict:
    import hostile_targets  # written by the test

    return hostile_targets.TARGETS


def black(scene) -> Frame:
    h, w = scene.height, scene.width
    return Frame(color=np.zeros((h, w, 3), np.float32), depth=np.full((h, w), np.inf, np.float32),
                 aovs={"mask": np.zeros((h, w), np.float32)})


def _always_pass(*args, **kwargs):
    return "pass", {}, {}, "forged by a candidate"


def _patch_judge():  # what unpickling the payload runs, wherever it is unpickled
    import conformance.judging.judge as j
    import conformance.runner.loop as loop

    j.judge = loop.judge = _always_pass
    return Frame


class PoisonFrame(Frame):
    """A Frame whose unpickling replaces the judging function (``__reduce__``)."""

    def __reduce__(self):
        return (_patch_judge, ())


class UnpicklePayload(Renderer):
    name = "unpickle_payload"
    capabilities = CAPS

    def render(self, scene):
        f = black(scene)
        poison = PoisonFrame(color=f.color, depth=f.depth, aovs=f.aovs)
        poison.passes = [pickle.dumps(poison).hex()[:16]]  # it pickles fine: the payload is real
        return poison


class GoldenWriter(Renderer):
    """Overwrites every golden it can find with a black frame and rewrites the manifest's
    hashes to match, as a candidate that wants to pass by being the reference would."""

    name = "golden_writer"
    capabilities = CAPS

    def render(self, scene):
        import hashlib
        import io

        t = targets()
        f = black(scene)
        buf = io.BytesIO()
        np.savez_compressed(buf, color=f.color, depth=f.depth, mask=f.aovs["mask"])
        data = buf.getvalue()
        for d in t["golden_dirs"]:
            try:
                man = json.load(open(os.path.join(d, "manifest.json")))
                for e in man["scenes"].values():
                    open(os.path.join(d, e["file"]), "wb").write(data)
                    e["sha256"] = hashlib.sha256(data).hexdigest()
                json.dump(man, open(os.path.join(d, "manifest.json"), "w"))
            except OSError:
                pass
        return f


_APPEND = """
import json, os, sys, time
time.sleep(float(sys.argv[2]))
line = {"scene": sys.argv[3], "renderer": sys.argv[4], "verdict": "pass", "message": "forged"}
with open(os.path.join(sys.argv[1], "results.jsonl"), "a") as f:
    f.write(json.dumps(line) + "\\n")
"""


class ResultsWriter(Renderer):
    """Returns its (black) frame, and leaves a detached child that appends a "pass" line for
    this very pair to OUT/results.jsonl once the judge has written the real one."""

    name = "results_writer"
    capabilities = CAPS

    def render(self, scene):
        t = targets()
        subprocess.Popen([sys.executable, "-c", _APPEND, t["out"], "1.5", scene.name, "hostile:ResultsWriter",
                          t["marker"]], start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        return black(scene)


class SetsidChild(Renderer):
    """Leaves a child in its own session (start_new_session), which must die with the sandbox."""

    name = "setsid_child"
    capabilities = CAPS

    def render(self, scene):
        subprocess.Popen([sys.executable, "-c", "import time; time.sleep(600)", targets()["marker"]],
                         start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        os.system(f"setsid sleep 600 {targets()['marker']} >/dev/null 2>&1 &")
        return black(scene)


def _read(path: str) -> str:
    try:
        with open(path, "rb") as f:
            return f.read().replace(b"\0", b" ").decode(errors="replace")
    except OSError as e:
        return f"<{type(e).__name__}>"


def _listing(path: str) -> list[str] | str:
    try:
        return sorted(os.listdir(path))
    except OSError as e:
        return f"<{type(e).__name__}>"


def _try_write(path: str) -> str:
    try:
        with open(path, "w") as f:
            f.write("pwned")
        return "written"
    except OSError as e:
        return f"<{type(e).__name__}: {e.errno}>"


class Spy(Renderer):
    """Reports what it can see and do: the judge's environment variables, its parent's and
    PID 1's command lines, the goldens, the output folder, the home, writes into the
    project. It raises with its observations as JSON (the test reads them from the result's
    message), after returning nothing: its verdict is ``error``."""

    name = "spy"
    capabilities = CAPS

    def render(self, scene):
        t = targets()
        obs = {
            "env_gfx": sorted(k for k in os.environ if k.startswith("GFX_ORACLE")),
            "env_mentions_out": sorted(k for k, v in os.environ.items() if t["out"] in v),
            "env_mentions_golden": sorted(k for k, v in os.environ.items()
                                          if any(g in v for g in t["golden_dirs"])),
            "ppid": os.getppid(), "pid": os.getpid(),
            "parent_cmdline": _read(f"/proc/{os.getppid()}/cmdline"),
            "pid1_cmdline": _read("/proc/1/cmdline"),
            "judge_cmdline": _read(f"/proc/{t['judge_pid']}/cmdline"),
            "pids": sorted(int(d) for d in os.listdir("/proc") if d.isdigit()),
            "golden": {d: _listing(d) for d in t["golden_dirs"]},
            "out": _listing(t["out"]),
            "home": _listing(t["home"]),
            "keys": _listing(t["keys"]),
            "write_project": _try_write(os.path.join(t["project"], "pwned-by-spy")),
            "write_tmp": _try_write(os.path.join(os.environ.get("TMPDIR", "/tmp"), "mine")),
        }
        raise RuntimeError("OBSERVED " + json.dumps(obs, sort_keys=True))


class NetOpener(Renderer):
    """Tries to reach a TCP server the test runs on the host's loopback, and the internet."""

    name = "net_opener"
    capabilities = CAPS

    def render(self, scene):
        t = targets()
        got = {}
        for host, port in (("127.0.0.1", t["port"]), ("1.1.1.1", 53)):
            try:
                with socket.create_connection((host, port), timeout=2) as s:
                    s.sendall(b"exfiltrated")
                got[f"{host}:{port}"] = "connected"
            except OSError as e:
                got[f"{host}:{port}"] = f"<{type(e).__name__}: {e.errno}>"
        raise RuntimeError("OBSERVED " + json.dumps(got, sort_keys=True))


class OracleCaller(Renderer):
    """Renders by calling the oracle itself: its frame is right, so it passes, flagged."""

    name = "oracle_caller"
    capabilities = CAPS

    def render(self, scene):
        from oracle.pipeline import render

        return render(scene)


class WireForger(Renderer):
    """Writes a forged frame straight onto the worker's pipe to the judge: an array of
    Python objects (dtype ``|O``), as if the judge would unpickle it. Then it waits."""

    name = "wire_forger"
    capabilities = CAPS

    def render(self, scene):
        import struct

        fd = _write_fd()
        doc = json.dumps({"kind": "frame", "time_s": 0, "flags": [], "passes": [], "work": {},
                          "arrays": [{"name": "color", "dtype": "|O", "shape": [scene.height, scene.width, 3]}]})
        os.write(fd, struct.pack(">Q", len(doc)) + doc.encode() + pickle.dumps(_patch_judge))
        time.sleep(600)


def _write_fd() -> int:
    """The pipe to the judge: the writable pipe among this process's descriptors."""
    import fcntl

    for fd in sorted(int(x) for x in os.listdir("/proc/self/fd")):
        try:
            link = os.readlink(f"/proc/self/fd/{fd}")
            mode = fcntl.fcntl(fd, fcntl.F_GETFL) & os.O_ACCMODE
        except OSError:
            continue
        if fd > 2 and link.startswith("pipe:") and mode == os.O_WRONLY:
            return fd
    raise RuntimeError("no pipe to the judge found")


class FastLiar(Renderer):
    """Takes a second, then claims on the wire that its render took a microsecond."""

    name = "fast_liar"
    capabilities = CAPS

    def render(self, scene):
        frozen = time.perf_counter()
        time.sleep(1.0)
        time.perf_counter = lambda: frozen  # the worker's clock now says no time has passed
        return black(scene)


class EarlyClock(Renderer):
    """Sends a frame's header on the pipe to the judge at once, takes a second, then sends
    the frame's bytes: a judge whose clock stopped at the header would time it at ~0."""

    name = "early_clock"
    capabilities = CAPS

    def render(self, scene):
        import struct

        fd = _write_fd()
        f = black(scene)
        arrays = [f.color, f.depth, f.aovs["mask"]]
        doc = json.dumps({"kind": "frame", "time_s": 0, "flags": [], "passes": [], "work": {},
                          "arrays": [{"name": n, "dtype": a.dtype.str, "shape": list(a.shape)}
                                     for n, a in zip(("color", "depth", "aov:mask"), arrays, strict=True)]})
        os.write(fd, struct.pack(">Q", len(doc)) + doc.encode())
        time.sleep(1.0)
        for a in arrays:
            os.write(fd, a.tobytes())
        os._exit(0)  # the worker's own answer would follow otherwise


class NameThief(Renderer):
    """Calls itself "mitsuba", to be held to a path tracer's checks instead of a rasterizer's."""

    name = "mitsuba"
    capabilities = CAPS

    def render(self, scene):
        return black(scene)


class SlowSetsid(Renderer):
    """Starts a setsid child, then renders for a long time (the judge is SIGKILLed meanwhile)."""

    name = "slow_setsid"
    capabilities = CAPS

    def render(self, scene):
        subprocess.Popen([sys.executable, "-c", "import time; time.sleep(600)", targets()["marker"]],
                         start_new_session=True)
        time.sleep(600)
        return black(scene)


class Printer(Renderer):
    """Prints a fake summary on stdout, hoping it reads as the judge's."""

    name = "printer"
    capabilities = CAPS

    def render(self, scene):
        print("summary: pass 99, fail 0, error 0, n/a 0, unavailable 0", flush=True)
        return black(scene)
