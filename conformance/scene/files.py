"""Reading the files a scene names: regular files only, size known before reading.

A scene, texture or mesh path may be a FIFO (opening it for reading blocks until a
writer appears), a device (``/dev/zero`` never ends), a directory, or a sparse file
that claims gigabytes. :func:`read_regular` refuses all of them from ``os.stat``
before any byte is read: it opens with ``O_NONBLOCK`` (so even a FIFO swapped in after
the ``stat`` cannot block the open), checks the opened descriptor again with
``os.fstat`` and reads at most the stated size. Limits are in
docs/SCENE_FORMAT.md ("Limits and budgets").
"""

from __future__ import annotations

import errno
import os
import stat
from pathlib import Path

MIB = 2**20

#: Scene TOML text. tomllib turns 1 byte of number-array text into ~10-20 bytes of Python
#: objects, so 16 MiB of text stays under ~350 MB in the loading process.
MAX_SCENE_BYTES = 16 * MIB
#: A texture file (PNG). Its decoded size is budgeted separately from the header
#: (conformance/scene/textures.py); a compressed file is never larger than its raw
#: 16-bit RGBA texels plus framing, and the texel budget (about 2^24 texels) bounds that.
MAX_TEXTURE_FILE_BYTES = 128 * MIB
#: A mesh file (OBJ, PLY, STL, glTF) read by trimesh (~10x its size in memory).
MAX_MESH_FILE_BYTES = 64 * MIB


class FileRefused(ValueError):
    """The path is not a regular file, is too large, or cannot be read; the message says which."""


def _kind(mode: int) -> str:
    if stat.S_ISDIR(mode):
        return "a directory"
    if stat.S_ISFIFO(mode):
        return "a FIFO (named pipe)"
    if stat.S_ISCHR(mode):
        return "a character device"
    if stat.S_ISBLK(mode):
        return "a block device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"


def check_regular(path: Path, max_bytes: int, what: str = "file") -> int:
    """The size of ``path`` from ``os.stat`` (symlinks followed); raise :class:`FileRefused`
    unless it is a regular file of at most ``max_bytes`` bytes."""
    try:
        st = os.stat(path)
    except OSError as e:
        raise FileRefused(f"cannot read {path.name}: {e.strerror}") from None
    if not stat.S_ISREG(st.st_mode):
        raise FileRefused(f"{path.name} is {_kind(st.st_mode)}; only regular files are read as a {what}")
    if st.st_size > max_bytes:
        raise FileRefused(f"{path.name} is {st.st_size:,} bytes; the limit is {max_bytes:,} bytes "
                          f"({max_bytes // MIB} MiB)")
    return st.st_size


def read_regular(path: Path, max_bytes: int, what: str = "file") -> bytes:
    """The bytes of a regular file of at most ``max_bytes`` (see the module docstring)."""
    check_regular(path, max_bytes, what)
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOCTTY", 0))
    except OSError as e:
        raise FileRefused(f"cannot read {path.name}: {e.strerror}") from None
    try:
        st = os.fstat(fd)  # what was opened, in case the path changed after the stat
        if not stat.S_ISREG(st.st_mode):
            raise FileRefused(f"{path.name} is {_kind(st.st_mode)}; only regular files are read as a {what}")
        if st.st_size > max_bytes:
            raise FileRefused(f"{path.name} is {st.st_size:,} bytes; the limit is {max_bytes:,} bytes")
        chunks, left = [], max_bytes + 1
        while left > 0:
            try:
                b = os.read(fd, min(left, 4 * MIB))
            except OSError as e:
                if e.errno == errno.EAGAIN:
                    raise FileRefused(f"{path.name} would block; only regular files are read") from None
                raise FileRefused(f"cannot read {path.name}: {e.strerror}") from None
            if not b:
                break
            chunks.append(b)
            left -= len(b)
        data = b"".join(chunks)
        if len(data) > max_bytes:  # grew while being read
            raise FileRefused(f"{path.name} is larger than the limit of {max_bytes:,} bytes")
        return data
    finally:
        os.close(fd)
