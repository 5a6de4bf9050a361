"""A cache for generated texture images and marching-cubes meshes: each content computed once.

An image is keyed by a SHA-256 of what determines it: the generator's name, its
parameters, the NumPy and scikit-image versions and the source of the modules that
compute it (conformance/scene/textures.py, conformance/scene/implicit_expr.py and the
oracle modules they call), so editing a generator never serves a stale image. A mesh
(:func:`cached_mesh`) is stored as one float64 array (:func:`pack_mesh`). Images are
kept in memory for the process and, for the generators named in ``DISK_KINDS`` (those
that cost more than a file read), on disk as ``<key>.npz`` under
``$XDG_CACHE_HOME/gfx-oracle/textures`` (``~/.cache/gfx-oracle/textures`` when
XDG_CACHE_HOME is unset or not absolute, as the XDG Base Directory specification says).
``GFX_ORACLE_DISK_CACHE=0`` (or ``off``, ``no``, ``false``) switches the disk off. A file
that cannot be read, or whose stored digest of the image does not match, is ignored and
the image recomputed and written again; a cache folder that cannot be written is
skipped silently (the cache only saves time).
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from collections import OrderedDict
from collections.abc import Callable
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

#: Generators whose images are also cached on disk (seconds to compute, not milliseconds).
DISK_KINDS = frozenset({"ao_bumps", "sphere_map", "marching_cubes"})
#: The environment variable that switches the disk cache off.
OFF_SWITCH = "GFX_ORACLE_DISK_CACHE"
_MEMORY_ITEMS = 32
_memory: OrderedDict[str, NDArray[np.float64]] = OrderedDict()
_code_digest: str | None = None


def _code() -> str:
    """Digest of the generators' source: textures.py and the oracle modules it uses."""
    global _code_digest
    if _code_digest is None:
        from importlib.metadata import PackageNotFoundError, version

        import oracle

        here = Path(__file__).resolve().parent
        root = Path(oracle.__file__).resolve().parent
        try:
            skimage_version = version("scikit-image")  # marching cubes' implementation
        except PackageNotFoundError:
            skimage_version = "none"
        h = hashlib.sha256(f"{np.__version__} {skimage_version}".encode())
        for p in (here / "textures.py", here / "implicit_expr.py", root / "surface.py", root / "envmap.py",
                  root / "texture.py", root / "implicit.py"):
            h.update(p.read_bytes())
        _code_digest = h.hexdigest()
    return _code_digest


def key(kind: str, *params: object) -> str:
    """The cache key of generator ``kind`` with ``params`` (numbers and sequences of them)."""
    flat = [np.asarray(p, dtype=np.float64).tolist() if not isinstance(p, str) else p for p in params]
    return hashlib.sha256(repr((_code(), kind, flat)).encode()).hexdigest()


def folder() -> Path | None:
    """The disk cache's folder, or None when switched off by ``GFX_ORACLE_DISK_CACHE``."""
    if os.environ.get(OFF_SWITCH, "").strip().lower() in ("0", "off", "no", "false"):
        return None
    xdg = os.environ.get("XDG_CACHE_HOME", "")
    base = Path(xdg) if xdg and Path(xdg).is_absolute() else Path.home() / ".cache"
    return base / "gfx-oracle" / "textures"


def _digest(img: NDArray[np.float64]) -> str:
    return hashlib.sha256(repr((img.shape, img.dtype.str)).encode() + img.tobytes()).hexdigest()


def _read(path: Path) -> NDArray[np.float64] | None:
    try:
        with np.load(path, allow_pickle=False) as z:
            img, stored = np.array(z["image"]), str(z["digest"])
    except Exception:  # noqa: BLE001 - any unreadable or truncated file is a miss
        return None
    if img.dtype != np.float64 or _digest(img) != stored:
        return None
    return img


def _write(path: Path, img: NDArray[np.float64]) -> None:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
        try:
            with os.fdopen(fd, "wb") as f:
                np.savez(f, image=img, digest=np.array(_digest(img)))
            os.replace(tmp, path)  # atomic: readers see the old file or the whole new one
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)
    except OSError:
        pass


def cached(kind: str, params: tuple, compute: Callable[[], NDArray[np.float64]]) -> NDArray[np.float64]:
    """``compute()``'s image for generator ``kind`` with ``params``, from the cache when
    present (a fresh copy each call: callers may modify it)."""
    k = key(kind, *params)
    img = _memory.get(k)
    if img is None:
        where = folder() if kind in DISK_KINDS else None
        path = where / f"{k}.npz" if where is not None else None
        img = _read(path) if path is not None and path.exists() else None
        if img is None:
            img = np.asarray(compute(), dtype=np.float64)
            if path is not None:
                _write(path, img)
        _memory[k] = img
        while len(_memory) > _MEMORY_ITEMS:
            _memory.popitem(last=False)
    _memory.move_to_end(k)
    return img.copy()


Mesh = tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.float64]]


def pack_mesh(pos: NDArray, idx: NDArray, normals: NDArray) -> NDArray[np.float64]:
    """``[V, F, pos (V x 3), idx (F x 3), normals (V x 3)]`` flattened into one float64
    array (indices below 2^53 are exact in float64)."""
    idx = np.asarray(idx, dtype=np.int64)
    if idx.size and (idx.min() < 0 or idx.max() >= 2**53):
        raise ValueError("pack_mesh: face indices must lie in [0, 2^53)")
    pos, normals = np.asarray(pos, np.float64), np.asarray(normals, np.float64)
    return np.concatenate([[pos.shape[0], idx.shape[0]], pos.ravel(), idx.ravel().astype(np.float64),
                           normals.ravel()])


def unpack_mesh(flat: NDArray[np.float64]) -> Mesh:
    """The inverse of :func:`pack_mesh`: ``(pos (V, 3), idx (F, 3) int64, normals (V, 3))``."""
    nv, nf = int(flat[0]), int(flat[1])
    a, b = 2 + 3 * nv, 2 + 3 * nv + 3 * nf
    if flat.shape != (b + 3 * nv,):
        raise ValueError("unpack_mesh: the array's length does not match its header")
    return flat[2:a].reshape(nv, 3), flat[a:b].astype(np.int64).reshape(nf, 3), flat[b:].reshape(nv, 3)


def cached_mesh(params: tuple, compute: Callable[[], Mesh]) -> Mesh:
    """``compute()``'s marching-cubes mesh ``(pos, idx, normals)`` for ``params`` (the
    expression text, bounds and resolution), from the cache when present, on disk too."""
    return unpack_mesh(cached("marching_cubes", params, lambda: pack_mesh(*compute())))


def clear_memory() -> None:
    """Forget the in-memory images (tests; the disk cache stays)."""
    _memory.clear()
