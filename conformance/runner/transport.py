"""What crosses between the judge and a renderer's worker process, and the worker's main.

Judge -> worker: length-prefixed pickles, written by the judge only (its own data: the
scene, "stop"). Worker -> judge: length-prefixed JSON documents and, after a frame's
document, the raw bytes of each array it declares. The judge never unpickles anything a
worker sends: :func:`read_message` parses bounded JSON, :func:`frame_from` checks every
declared array's dtype against a fixed list and its shape against the scene *before*
reading its bytes, reads exactly those bytes into a NumPy array and checks finiteness.
Anything else is a protocol error (the worker is killed and the pair gets ``error``).

Frame document: ``{"kind": "frame", "time_s": t, "passes": [str], "work": {str: int},
"flags": [str], "arrays": [{"name": "color" | "depth" | "aov:<name>", "dtype": "<f4",
"shape": [H, W, 3]}, ...]}``; ready document: ``{"kind": "ready", "ok": bool, "reason":
str, "info": {str: str}, "capabilities": [str], "name": str, "conventions": object | null}``
(the renderer's declaration, :mod:`conformance.judging.conventions`); error document:
``{"kind": "error", "message": str, "time_s": t}``.

This module imports nothing of the oracle's renderer: the worker loads it by file path
(not through ``conformance.runner``), so ``oracle.pipeline`` is in a candidate worker's
``sys.modules`` only if the candidate imported it, which is then flagged.
"""

from __future__ import annotations

import json
import math
import os
import pickle
import select
import struct
import sys
import time
import traceback
from collections.abc import Callable
from typing import Any

import numpy as np

LENGTH = struct.Struct(">Q")
MAX_DOCUMENT = 1 << 20
MAX_ARRAYS = 32
MAX_AOV_CHANNELS = 16
#: Bytes per pixel a frame may declare in all (color, depth and AOVs together): the judge
#: allocates what is declared before reading it, so the declaration is bounded first.
MAX_BYTES_PER_PIXEL = 512
#: dtypes an array may have on the wire (little-endian numbers and bools only: no objects,
#: no structured or byte-swapped types).
DTYPES = frozenset({"<f2", "<f4", "<f8", "|i1", "<i2", "<i4", "<i8", "|u1", "<u2", "<u4", "<u8", "|b1"})
ORACLE_MODULE = "oracle.pipeline"
FLAG_ORACLE = f"imported {ORACLE_MODULE}"


class ProtocolError(RuntimeError):
    """The worker sent something that is not a well-formed message (the pair's ``error``)."""


class BadFrame(ProtocolError):
    """A well-formed frame whose values the judge refuses (NaN color, ...): the stream is intact."""


class Deadline(RuntimeError):
    """The worker did not answer in time."""


# --------------------------------------------------------------------------- framing
def _wait(fd: int, write: bool, deadline: float) -> None:
    left = deadline - time.monotonic()
    if left <= 0:
        raise Deadline()
    r, w, _ = select.select([] if write else [fd], [fd] if write else [], [], left)
    if not (r or w):
        raise Deadline()


def read_exact(fd: int, n: int, deadline: float) -> bytes:
    """``n`` bytes from a pipe, or Deadline / ProtocolError (EOF) - never blocks past ``deadline``."""
    buf = bytearray(n)
    view, got = memoryview(buf), 0
    while got < n:
        _wait(fd, False, deadline)
        k = os.readv(fd, [view[got:got + (1 << 22)]])
        if k == 0:
            raise EOFError("the worker closed its pipe")
        got += k
    return bytes(buf)


def write_all(fd: int, data: bytes, deadline: float) -> None:
    """Write to a non-blocking pipe, never blocking past ``deadline``."""
    view, sent = memoryview(data), 0
    while sent < len(data):
        _wait(fd, True, deadline)
        try:
            sent += os.write(fd, view[sent:sent + (1 << 20)])
        except BlockingIOError:
            continue


def read_message(fd: int, deadline: float) -> dict[str, Any]:
    """One JSON document (a dict) from a worker."""
    (n,) = LENGTH.unpack(read_exact(fd, LENGTH.size, deadline))
    if n > MAX_DOCUMENT:
        raise ProtocolError(f"message of {n} bytes (at most {MAX_DOCUMENT})")
    try:
        doc = json.loads(read_exact(fd, n, deadline))
    except (UnicodeDecodeError, ValueError, RecursionError) as e:
        raise ProtocolError(f"message is not JSON: {type(e).__name__}: {e}") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("kind"), str):
        raise ProtocolError("message is not a JSON object with a 'kind'")
    return doc


# --------------------------------------------------------------------------- judge side
def _shape_ok(name: str, shape: tuple[int, ...], h: int, w: int) -> str:
    if name == "color":
        want: tuple[int, ...] = (h, w, 3)
        return "" if shape == want else f"color has shape {shape}, expected {want}"
    if name == "depth":
        return "" if shape == (h, w) else f"depth has shape {shape}, expected {(h, w)}"
    if shape[:2] != (h, w) or len(shape) > 3 or (len(shape) == 3 and not 1 <= shape[2] <= MAX_AOV_CHANNELS):
        return f"{name} has shape {shape}, expected ({h}, {w}) or ({h}, {w}, C) with C <= {MAX_AOV_CHANNELS}"
    return ""


def _specs(doc: dict, h: int, w: int) -> list[tuple[str, np.dtype, tuple[int, ...]]]:
    arrays = doc.get("arrays")
    if not isinstance(arrays, list) or not 1 <= len(arrays) <= MAX_ARRAYS:
        raise ProtocolError(f"a frame declares 1 to {MAX_ARRAYS} arrays")
    out, names = [], set()
    for a in arrays:
        if not isinstance(a, dict):
            raise ProtocolError("an array entry is not an object")
        name, dt, shape = a.get("name"), a.get("dtype"), a.get("shape")
        if not isinstance(name, str) or not (name in ("color", "depth") or name.startswith("aov:")) or name in names:
            raise ProtocolError(f"array name {name!r} (color, depth or aov:<name>, each once)")
        if not isinstance(shape, list) or not all(isinstance(x, int) and not isinstance(x, bool) and x >= 0
                                                  for x in shape):
            raise ProtocolError(f"{name}: shape {shape!r} is not a list of sizes")
        why = _shape_ok(name, tuple(shape), h, w)
        if why:
            raise ProtocolError(why)
        if dt not in DTYPES:
            raise ProtocolError(f"{name}: dtype {dt!r} is not one of {', '.join(sorted(DTYPES))}")
        names.add(name)
        out.append((name, np.dtype(dt), tuple(shape)))
    if out[0][0] != "color":
        raise ProtocolError("the first array of a frame is its color")
    total = sum(int(np.prod(shape, dtype=np.int64)) * dt.itemsize for _, dt, shape in out)
    if total > MAX_BYTES_PER_PIXEL * h * w:
        raise ProtocolError(f"a frame declares {total} bytes, more than {MAX_BYTES_PER_PIXEL} per pixel")
    return out


def frame_from(doc: dict, fd: int, deadline: float, h: int, w: int,
               received: Callable[[], None] | None = None):
    """The :class:`oracle.scene.Frame` a frame document declares, its bytes read from ``fd``
    after the declarations are checked; ProtocolError when any check fails. ``received``
    is called once the last byte is read, before the arrays are checked."""
    from oracle.scene import Frame

    specs = _specs(doc, h, w)
    arrays = {}
    for name, dt, shape in specs:
        n = int(np.prod(shape, dtype=np.int64)) * dt.itemsize
        arrays[name] = np.frombuffer(read_exact(fd, n, deadline), dtype=dt).reshape(shape).copy()
    if received is not None:
        received()
    color = arrays.pop("color")
    if color.dtype != np.float32:
        raise BadFrame(f"color has dtype {color.dtype}, expected float32 (linear RGB)")
    if not np.all(np.isfinite(color)):
        raise BadFrame(f"color has {np.count_nonzero(~np.isfinite(color))} non-finite values (NaN/Inf)")
    depth = arrays.pop("depth", None)
    if depth is not None and (depth.dtype.kind != "f" or np.any(np.isnan(depth))):
        raise BadFrame("depth is not float or has NaN values (use inf for background)")
    aovs = {k[len("aov:"):]: v for k, v in arrays.items()}
    mask = aovs.get("mask")  # coverage is scored from it; other AOVs may hold NaN (no data)
    if mask is not None and (mask.dtype.kind not in "fiub" or not np.all(np.isfinite(mask))):
        raise BadFrame("mask has non-finite values")
    passes, work = doc.get("passes", []), doc.get("work", {})
    if not (isinstance(passes, list) and all(isinstance(p, str) for p in passes)):
        raise BadFrame("passes is not a list of strings")
    if not (isinstance(work, dict) and all(isinstance(v, int) and not isinstance(v, bool) for v in work.values())):
        raise BadFrame("work is not an object of integers")
    return Frame(color=color, depth=depth, aovs=aovs, passes=list(passes), work={str(k): v for k, v in work.items()})


def flags_of(doc: dict) -> list[str]:
    f = doc.get("flags", [])
    return [str(x)[:200] for x in f[:8]] if isinstance(f, list) else []


def number(v: Any, default: float = 0.0) -> float:
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) else default


# --------------------------------------------------------------------------- worker side
def send(f, doc: dict, blobs: tuple[bytes | memoryview, ...] = ()) -> None:
    data = json.dumps(doc).encode()
    f.write(LENGTH.pack(len(data)) + data)
    for b in blobs:
        f.write(b)
    f.flush()


def _frame_arrays(frame: Any, h: int, w: int) -> tuple[list[dict], list[np.ndarray]] | str:
    """A returned frame as wire arrays, or why it cannot be sent (checked again by the judge)."""
    if not hasattr(frame, "color"):
        return f"render returned {type(frame).__name__}, not a Frame"
    items = [("color", frame.color), ("depth", getattr(frame, "depth", None))]
    aovs = getattr(frame, "aovs", None) or {}
    if isinstance(aovs, dict):
        items += [(f"aov:{k}", v) for k, v in aovs.items() if isinstance(k, str)]
    decl, data = [], []
    for name, a in items:
        if a is None and name != "color":
            continue
        if not isinstance(a, np.ndarray):
            return f"{name} is {type(a).__name__}, not a NumPy array"
        if a.dtype.kind == "f" and a.dtype.byteorder == ">":
            a = a.astype(a.dtype.newbyteorder("<"))
        if a.dtype.str not in DTYPES:
            if name.startswith("aov:"):
                continue  # an AOV the judge cannot take is left out, not an error
            return f"{name} has dtype {a.dtype}, expected float32"
        why = _shape_ok(name, tuple(a.shape), h, w)
        if why:
            if name.startswith("aov:"):
                continue
            return why
        decl.append({"name": name, "dtype": a.dtype.str, "shape": list(a.shape)})
        data.append(np.ascontiguousarray(a))
    if decl[0]["dtype"] != "<f4":
        return f"color has dtype {data[0].dtype}, expected float32 (linear RGB)"
    return decl, data


def _render_one(r: Any, scene: Any, watch: bool) -> tuple[dict, list[np.ndarray]]:
    t0 = time.perf_counter()
    try:
        frame = r.render(scene)
    except BaseException as e:  # noqa: BLE001 - a candidate's exception is its verdict
        tb = traceback.format_exc(limit=4)
        return {"kind": "error", "message": f"render raised {type(e).__name__}: {e}\n{tb}",
                "time_s": time.perf_counter() - t0}, []
    dt = time.perf_counter() - t0
    try:
        got = _frame_arrays(frame, scene.height, scene.width)
        if isinstance(got, str):
            return {"kind": "error", "message": got, "time_s": dt}, []
        passes = [str(p) for p in (getattr(frame, "passes", None) or [])]
        work = {str(k): int(v) for k, v in (getattr(frame, "work", None) or {}).items()}
    except Exception as e:  # noqa: BLE001 - whatever the candidate's frame does on access
        return {"kind": "error", "message": f"render returned an unusable frame: {type(e).__name__}: {e}",
                "time_s": dt}, []
    flags = [FLAG_ORACLE] if watch and ORACLE_MODULE in sys.modules else []
    return {"kind": "frame", "time_s": dt, "arrays": got[0], "passes": passes, "work": work, "flags": flags}, got[1]


def worker_main(rfile, config: dict) -> None:
    """The worker process: load the renderer, answer renders until "stop" or EOF."""
    from conformance.renderers import load_renderer

    wfile = os.fdopen(config["write_fd"], "wb")
    if "command" in config:
        from conformance.renderers import command

        command.SETTINGS.update(config["command"])
    try:
        r = load_renderer(config["spec"])
        ok, reason = r.availability()
        info = {str(k): str(v) for k, v in (r.info() if ok else {}).items()}
        declared = getattr(r, "conventions", None)
        try:
            json.dumps(declared)
        except (TypeError, ValueError):
            declared = repr(declared)  # refused by the judge's parser, with this text in the message
        send(wfile, {"kind": "ready", "ok": bool(ok), "reason": str(reason), "info": info,
                     "capabilities": sorted(str(c) for c in r.capabilities), "name": str(getattr(r, "name", "")),
                     "conventions": declared})
    except BaseException as e:  # noqa: BLE001 - any failure to start is "unavailable"
        send(wfile, {"kind": "ready", "ok": False, "reason": f"{type(e).__name__}: {e}", "info": {},
                     "capabilities": [], "name": ""})
        return
    while True:
        head = rfile.read(LENGTH.size)
        if len(head) < LENGTH.size:
            break
        msg = pickle.loads(rfile.read(LENGTH.unpack(head)[0]))  # the judge's own pickle
        if msg[0] != "render":
            break
        doc, data = _render_one(r, msg[1], config.get("watch_oracle", False))
        send(wfile, doc, tuple(memoryview(a).cast("B") for a in data))
    try:
        r.close()
    except Exception:  # noqa: BLE001
        pass
