"""Where a coverage claim is supported: the pixels the declared vertex precision decides.

A fill rule or a shared edge's owner decides only samples exactly on an edge; a renderer
whose vertex transform rounds differently (float32, the default declaration) moves
edges by up to the forward error bound of :func:`conformance.judging.precision.ambiguity`
and so changes the coverage of samples within that bound of an edge, by rounding alone.
Attribution therefore claims a coverage, geometry or depth cause only on pixels that
bound decides; the others stay ``unattributed`` with the bound in the message. When the
declared precision cannot place some triangles' vertices to better than
:data:`conformance.judging.precision.BEYOND_PX` (geometry far from the origin in
float32), every pixel those triangles can reach is undecided.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from conformance.judging import conventions as convs
from conformance.judging import precision
from oracle.raster import parse_samples
from oracle.scene import Scene


@dataclass
class Support:
    """``undecided`` (H, W): pixels whose coverage (and so color and depth) the declared
    precision leaves open; ``note``: one sentence saying why, empty when none is."""

    undecided: NDArray[np.bool_]
    note: str = ""


def support(scene: Scene, conv: convs.Conventions | None) -> Support:
    """The pixels of ``scene`` a renderer declaring ``conv`` (None: the defaults) may cover
    differently by rounding alone."""
    conv = conv or convs.DEFAULT
    h, w = scene.height, scene.width
    none = Support(np.zeros((h, w), dtype=bool))
    if parse_samples(scene.samples)[0] == "analytic":
        return none
    ref_scene, mirrored, _ = convs.reference_scene(scene, conv)
    amb = precision.ambiguity(ref_scene, conv)
    und = amb.pixels[::-1] if mirrored else amb.pixels.copy()
    note = ""
    if amb.samples:
        note = (f"{int(und.sum())} px hold samples within the {conv.vertex_precision} rounding bound of an edge "
                f"(up to {amb.max_bound_px:.2g} px)")
    if amb.beyond:
        wt = precision.window_triangles(ref_scene, conv.vertex_precision)
        bad = np.any(~(wt.bound <= precision.BEYOND_PX), axis=(1, 2))
        reach = float(np.max(wt.bound[bad]))
        if not math.isfinite(reach) or reach >= max(h, w):
            und[:] = True
        else:
            und |= near_edges(wt.screen[bad], reach + 0.75, h, w)
        note = (f"{amb.beyond} triangles have vertices the declared {conv.vertex_precision} vertex precision places "
                f"only to within {reach:.3g} px (more than {precision.BEYOND_PX:g} px): coverage, depth and color "
                f"there may differ by rounding alone, so no cause is claimed on the {int(und.sum())} px they reach")
    return Support(und, note)


def near_edges(tris: NDArray, dist: float, h: int, w: int) -> NDArray[np.bool_]:
    """Pixels (H, W) whose center is within ``dist`` px of an edge of one of ``tris``
    (T, 3, 2) window positions, y up."""
    out = np.zeros((h, w), dtype=bool)
    for t in tris:
        x0, y0 = np.maximum(np.floor(t.min(axis=0) - dist), 0).astype(int)
        x1, y1 = np.minimum(np.ceil(t.max(axis=0) + dist), [w - 1, h - 1]).astype(int)
        if x1 < x0 or y1 < y0:
            continue
        xs, ys = np.meshgrid(np.arange(x0, x1 + 1) + 0.5, np.arange(y0, y1 + 1) + 0.5)
        p = np.stack([xs, ys], axis=-1)
        near = np.zeros(xs.shape, dtype=bool)
        for i in range(3):
            a, b = t[i], t[(i + 1) % 3]
            ab = b - a
            den = float(ab @ ab)
            s = np.clip(((p - a) @ ab) / den, 0.0, 1.0) if den > 0 else np.zeros(xs.shape)
            near |= np.linalg.norm(p - (a + s[..., None] * ab), axis=-1) <= dist
        rows = h - 1 - np.arange(y0, y1 + 1)
        out[rows[:, None], np.arange(x0, x1 + 1)[None, :]] |= near
    return out
