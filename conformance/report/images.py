"""The report's images: small filtered PNGs, false-color maps and size caps.

PNGs are written with the Sub row filter so that smooth renders and heat maps compress
well; the pixels are exact (no resampling) unless an image exceeds :data:`MAX_SIDE`, in which case
it is reduced by an integer factor (color by box average, error maps by max-pooling so
that no wrong pixel disappears) and the page says so.
"""

from __future__ import annotations

import struct
import zlib
from functools import cache
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

#: Longest side, in pixels, of any image the report writes (larger ones are reduced).
MAX_SIDE = 1024


def _chunk(tag: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF)


def encode_png(img: NDArray[np.uint8]) -> bytes:
    """8-bit gray (H, W) or RGB (H, W, 3) -> PNG bytes, every row with the Sub filter.

    (PNG spec 9.2: each byte minus the same channel's byte one pixel to the left.) On a
    full run's renders and maps this is smaller than unfiltered rows, as small as choosing
    a filter per row by the spec's heuristic, and 4x faster than that.
    """
    a = np.asarray(img)
    if a.dtype != np.uint8:
        raise ValueError(f"encode_png: dtype must be uint8, got {a.dtype}")
    if a.ndim == 2:
        a, color_type = a[..., None], 0
    elif a.ndim == 3 and a.shape[2] == 3:
        color_type = 2
    else:
        raise ValueError(f"encode_png: shape must be (H, W) or (H, W, 3), got {a.shape}")
    h, w, bpp = a.shape
    x = np.ascontiguousarray(a).reshape(h, w * bpp)
    rows = np.empty((h, w * bpp + 1), np.uint8)
    rows[:, 0] = 1  # filter type 1: Sub
    rows[:, 1:1 + bpp] = x[:, :bpp]
    np.subtract(x[:, bpp:], x[:, :-bpp], out=rows[:, 1 + bpp:])  # uint8 arithmetic is modulo 256
    ihdr = struct.pack(">IIBBBBB", w, h, 8, color_type, 0, 0, 0)
    return (b"\x89PNG\r\n\x1a\n" + _chunk(b"IHDR", ihdr) + _chunk(b"IDAT", zlib.compress(rows.tobytes(), 6))
            + _chunk(b"IEND", b""))


def write_png(path: Path, img: NDArray[np.uint8]) -> int:
    """Write a PNG; returns its size in bytes."""
    data = encode_png(img)
    Path(path).write_bytes(data)
    return len(data)


def reduction(shape: tuple[int, ...]) -> int:
    """The integer factor an image of this shape is reduced by (1: shown as is)."""
    return max(1, -(-max(shape[0], shape[1]) // MAX_SIDE))


def reduce(img: NDArray, k: int, how: str = "mean") -> NDArray:
    """Reduce (H, W[, C]) by an integer factor k: ``mean`` (box) or ``max`` (max-pool)."""
    if k <= 1:
        return img
    h, w = img.shape[0] // k * k, img.shape[1] // k * k
    blocks = img[:h, :w].reshape(h // k, k, w // k, k, *img.shape[2:])
    return blocks.max(axis=(1, 3)) if how == "max" else blocks.mean(axis=(1, 3))


def finite(a: NDArray, fill: float = 0.0) -> NDArray[np.float64]:
    """float64 copy with non-finite values replaced by ``fill``."""
    a = np.asarray(a, dtype=np.float64)
    return np.where(np.isfinite(a), a, fill)


def srgb8(linear: NDArray) -> NDArray[np.uint8]:
    """Linear RGB -> 8-bit sRGB for people (clipped to [0, 1]; NaN shown black)."""
    from conformance.judging.metrics import srgb_encode

    return np.round(srgb_encode(finite(linear)) * 255.0).astype(np.uint8)


@cache
def lut(name: str) -> NDArray[np.uint8]:
    """A matplotlib colormap as a (256, 3) uint8 table."""
    from matplotlib import colormaps

    return (colormaps[name](np.linspace(0.0, 1.0, 256))[:, :3] * 255).round().astype(np.uint8)


def false_color(x: NDArray, vmax: float, cmap: str) -> NDArray[np.uint8]:
    """Map ``x / vmax`` in [0, 1] through a colormap; NaN and +inf get the top color."""
    x = np.asarray(x, dtype=np.float64)
    t = np.where(np.isfinite(x), x, np.inf) / (vmax if vmax > 0 else 1.0)
    idx = np.clip(np.nan_to_num(t * 255.0, nan=255.0, posinf=255.0, neginf=0.0), 0, 255)
    return lut(cmap)[np.round(idx).astype(np.int64)]


def colorbar(cmap: str, width: int = 256, height: int = 1) -> NDArray[np.uint8]:
    """A horizontal gradient of the colormap, low on the left (shown stretched by CSS)."""
    return np.repeat(lut(cmap)[np.linspace(0, 255, width).round().astype(int)][None], height, axis=0)


#: Colors of :func:`conformance.judging.metrics.coverage_compare`'s error image, for the legend
#: (the scene page explains each class once, in "How to read this page").
COVERAGE_LEGEND = [
    ("#ff0000", "missing"),
    ("#0000ff", "unexpected"),
    ("#ffff00", "edge (tolerated)"),
    ("#595959", "both cover"),
    ("#000000", "both empty"),
]
