"""Host-side resolve shared by the GPU adapters: ssaaK from a K-times larger render.

A GPU renders ssaaK as one point sample per pixel of a K-times larger target; this turns
it into the oracle's resolve (docs/CONVENTIONS.md, "MSAA and SSAA"): the box mean of each
pixel's K x K samples, and the depth of its nearest sample.
"""

from __future__ import annotations

import numpy as np


def box_downsample(rgba: np.ndarray, eye: np.ndarray, depth: np.ndarray,
                   k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """ssaaK from a K-times larger point-sampled render (oracle.pipeline.render's resolve).

    Pixel (X, Y) of the large image is centred at ``((X + 0.5) / K, (Y + 0.5) / K)`` output
    pixels: exactly the ordered grid of ``oracle.raster.sample_offsets("ssaaK")``, its
    samples in the oracle's order (rows from the top, then columns). Color and coverage
    (alpha) are the box average of the K x K samples (float64 sum, as numpy.mean); depth is
    the sample with the smallest window depth (the first of equals, as numpy.argmin), with
    the eye depth of that sample (the oracle's Frame.depth). ``depth``: window depth, inf
    where empty. Returns (rgba, eye depth, window depth) at the output size.
    """
    hk, wk = depth.shape
    h, w = hk // k, wk // k

    def blocks(a: np.ndarray) -> np.ndarray:  # (h, w, k * k, ...) in sample order
        b = a.reshape(h, k, w, k, *a.shape[2:]).swapaxes(1, 2)
        return b.reshape(h, w, k * k, *a.shape[2:])

    out_rgba = blocks(rgba.astype(np.float64)).mean(axis=2).astype(np.float32)
    d = blocks(depth)
    nearest = np.argmin(d, axis=2)[..., None]
    out_eye = np.take_along_axis(blocks(eye), nearest, axis=2)[..., 0]
    out_depth = np.take_along_axis(d, nearest, axis=2)[..., 0]
    return out_rgba, out_eye, out_depth
