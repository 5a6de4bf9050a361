"""Output encoding: what the frame's color holds. The textbook frame is linear RGB in
float32, unclamped; the variants model a renderer that encodes or quantizes its output."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from oracle.pipeline.variants import register


@register("output.encoding")
def linear(color: NDArray) -> NDArray:
    """Linear RGB, as shaded."""
    return color


@register("output.encoding", "srgb")
def srgb(color: NDArray) -> NDArray:
    """sRGB-encoded output (IEC 61966-2-1: ``12.92 c`` below 0.0031308, else
    ``1.055 c^(1/2.4) - 0.055``), values clamped to [0, 1] first."""
    c = np.clip(color, 0.0, 1.0)
    return np.where(c <= 0.0031308, 12.92 * c, 1.055 * c ** (1.0 / 2.4) - 0.055)


@register("output.encoding", "gamma", param=True, default=2.2)
def gamma(color: NDArray, param: float = 2.2) -> NDArray:
    """A pure power-law encoding ``c^(1/param)`` (clamped to [0, 1] first)."""
    return np.clip(color, 0.0, 1.0) ** (1.0 / float(param))


@register("output.quantize")
def float_output(color: NDArray) -> NDArray:
    """Float output, not quantized."""
    return color


@register("output.quantize", "unorm8")
def unorm8(color: NDArray) -> NDArray:
    """An 8-bit unsigned normalized framebuffer: ``floor(255 clamp(c, 0, 1) + 1/2) / 255``
    (round to nearest, halves up)."""
    return np.floor(255.0 * np.clip(color, 0.0, 1.0) + 0.5) / 255.0
