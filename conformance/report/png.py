"""A minimal, deterministic PNG writer (8- or 16-bit gray/RGB), so reports and goldens
do not depend on an imaging library's version or metadata."""

from __future__ import annotations

import struct
import zlib
from pathlib import Path

import numpy as np
from numpy.typing import NDArray


def _chunk(tag: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF)


def encode_png(img: NDArray) -> bytes:
    """Encode a uint8 or uint16 array (H, W) or (H, W, 3) as PNG bytes."""
    a = np.asarray(img)
    if a.dtype not in (np.uint8, np.uint16):
        raise ValueError(f"encode_png: dtype must be uint8 or uint16, got {a.dtype}")
    if a.ndim == 2:
        color_type, ch = 0, 1
    elif a.ndim == 3 and a.shape[2] == 3:
        color_type, ch = 2, 3
    else:
        raise ValueError(f"encode_png: shape must be (H, W) or (H, W, 3), got {a.shape}")
    h, w = a.shape[:2]
    depth = 8 if a.dtype == np.uint8 else 16
    raw = a.astype(">u2").tobytes() if depth == 16 else a.tobytes()
    stride = w * ch * depth // 8
    rows = b"".join(b"\x00" + raw[i * stride:(i + 1) * stride] for i in range(h))
    ihdr = struct.pack(">IIBBBBB", w, h, depth, color_type, 0, 0, 0)
    return (b"\x89PNG\r\n\x1a\n" + _chunk(b"IHDR", ihdr) + _chunk(b"IDAT", zlib.compress(rows, 6))
            + _chunk(b"IEND", b""))


def write_png(path: Path, img: NDArray) -> None:
    Path(path).write_bytes(encode_png(img))


def to_srgb8(linear: NDArray) -> NDArray[np.uint8]:
    """Linear float RGB -> sRGB-encoded 8-bit, for people to look at."""
    from conformance.judging.metrics import srgb_encode

    return np.round(srgb_encode(linear) * 255.0).astype(np.uint8)
