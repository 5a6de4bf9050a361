"""Judgements remembered by content: a frame judged once is not judged again.

:func:`conformance.judging.judge.judge` is a pure function of the scene file (its validated
content, checks included, and its assets' bytes), the renderer's name and declared
conventions, the frame, the reference and the judging code. :func:`judged` keys a
judgement by a SHA-256 of all of these (the code as the source of the ``conformance`` and
``oracle`` packages' judging and rendering modules plus the NumPy, SciPy and scikit-image
versions, so an edit never serves a stale verdict), keeps it for the process and on disk
as JSON under ``$XDG_CACHE_HOME/gfx-oracle/judgements`` (the folder of
:mod:`conformance.scene.cache`). A re-run of a deterministic renderer then costs its
renders, not its judging.

Only the built-in renderers' frames are remembered (``remember``): a candidate runs
sandboxed and is judged live every time, so no file in a cache folder can stand in for
its verdict. ``GFX_ORACLE_JUDGE_MEMO=0`` (or ``off``, ``no``, ``false``) switches the
memo off, ``GFX_ORACLE_DISK_CACHE=0`` its disk part. An unreadable or malformed file
is a miss; a folder that cannot be written is skipped (the memo only saves time).
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from collections import OrderedDict
from pathlib import Path
from typing import Any

import numpy as np

from conformance.judging import conventions
from conformance.scene import SceneFile
from conformance.scene import cache as scene_cache
from oracle.scene import Frame

OFF_SWITCH = "GFX_ORACLE_JUDGE_MEMO"
#: Files kept on disk; past this many the oldest half is removed (entries are ~2 KB).
MAX_FILES = 4000
_MEMORY_ITEMS = 512
_memory: OrderedDict[str, tuple[str, dict, dict, str]] = OrderedDict()
_code_digest: str | None = None
_pruned = False

Judgement = tuple[str, dict, dict, str]


def _off(var: str) -> bool:
    return os.environ.get(var, "").strip().lower() in ("0", "off", "no", "false")


def _code() -> str:
    """Digest of what judging runs: the judging, scene and runner-side oracle sources and
    the numeric libraries' versions."""
    global _code_digest
    if _code_digest is None:
        from importlib.metadata import PackageNotFoundError, version

        import conformance
        import oracle

        h = hashlib.sha256()
        for dist in ("numpy", "scipy", "scikit-image"):
            try:
                h.update(f"{dist} {version(dist)};".encode())
            except PackageNotFoundError:
                h.update(f"{dist} none;".encode())
        pkg = Path(conformance.__file__).resolve().parent
        for root in (pkg / "judging", pkg / "scene", Path(oracle.__file__).resolve().parent):
            for p in sorted(root.rglob("*.py")):
                h.update(str(p.relative_to(root)).encode() + b"\0" + p.read_bytes())
        _code_digest = h.hexdigest()
    return _code_digest


def _frame_digest(h: Any, frame: Frame) -> None:
    arrays = [("color", frame.color), ("depth", frame.depth)]
    arrays += [(f"aov:{k}", v) for k, v in sorted((frame.aovs or {}).items())]
    for name, a in arrays:
        if a is None:
            h.update(f"{name}=none;".encode())
            continue
        a = np.ascontiguousarray(a)
        h.update(f"{name}={a.dtype.str}{a.shape};".encode())
        h.update(memoryview(a).cast("B"))


def key(sf: SceneFile, renderer: str, frame: Frame, ref: Frame, conv: conventions.Conventions | None) -> str:
    """The memo key of one judgement (see the module docstring for what it covers)."""
    h = hashlib.sha256(_code().encode())
    h.update(json.dumps(sf.raw, sort_keys=True, default=str).encode())
    h.update(f";{sf.sha256};{renderer};".encode())
    h.update(json.dumps((conv or conventions.DEFAULT).to_json(), sort_keys=True).encode())
    _frame_digest(h, frame)
    h.update(b"|reference|")
    _frame_digest(h, ref)
    return h.hexdigest()


def folder() -> Path | None:
    """Where judgements are kept on disk, or None when the disk cache is off."""
    base = scene_cache.folder()
    return None if base is None else base.parent / "judgements"


def _read(path: Path, k: str) -> Judgement | None:
    try:
        doc = json.loads(path.read_text())
        if doc.get("key") != k:
            return None
        verdict, m, th, msg = doc["judgement"]
        if not (isinstance(verdict, str) and isinstance(m, dict) and isinstance(th, dict) and isinstance(msg, str)):
            return None
        return verdict, m, th, msg
    except (OSError, ValueError, KeyError, TypeError):
        return None


def _prune(where: Path) -> None:
    global _pruned
    if _pruned:
        return
    _pruned = True
    try:
        files = sorted(where.glob("*.json"), key=lambda p: p.stat().st_mtime)
        for p in files[:len(files) - MAX_FILES // 2] if len(files) > MAX_FILES else []:
            p.unlink(missing_ok=True)
    except OSError:
        pass


def _write(path: Path, k: str, j: Judgement) -> None:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        _prune(path.parent)
        fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
        try:
            with os.fdopen(fd, "w") as f:
                json.dump({"key": k, "judgement": list(j)}, f)
            os.replace(tmp, path)  # atomic: readers see no file or the whole one
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)
    except (OSError, ValueError, TypeError):
        pass


def judged(sf: SceneFile, renderer: str, frame: Frame, ref: Frame,
           conv: conventions.Conventions | None = None, remember: bool = False) -> Judgement:
    """``judge(sf, renderer, frame, ref, conv)``, from the memo when this content was
    judged before (``remember``: the renderer is a trusted built-in)."""
    from conformance.judging.judge import judge

    if not remember or _off(OFF_SWITCH):
        return judge(sf, renderer, frame, ref, conv)
    k = key(sf, renderer, frame, ref, conv)
    hit = _memory.get(k)
    where = folder()
    path = where / f"{k}.json" if where is not None else None
    if hit is None and path is not None and path.exists():
        hit = _read(path, k)
    if hit is None:
        hit = judge(sf, renderer, frame, ref, conv)
        if path is not None:
            _write(path, k, hit)
    _memory[k] = hit
    _memory.move_to_end(k)
    while len(_memory) > _MEMORY_ITEMS:
        _memory.popitem(last=False)
    verdict, m, th, msg = hit
    return verdict, dict(m), {n: dict(t) for n, t in th.items()}, msg


def clear_memory() -> None:
    """Forget the process's judgements (the disk keeps its own)."""
    _memory.clear()
