"""Clipping: homogeneous clipping before the divide, against the near plane and a guard band.

Only triangles that need it are clipped (:func:`oracle.camera.clip_triangle`); each piece
keeps, as weights on its source face's vertices, where its corners came from, so that
attributes are still interpolated from the source face.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from oracle import camera as cam
from oracle.pipeline.records import Primitives
from oracle.pipeline.variants import Variants, register
from oracle.scene import Scene


def guard_band_px(bits: int) -> float:
    """How far beyond the image's center triangles may reach, in pixels, before they are
    clipped: ``2^(28 - bits)`` (2^20 px at 8 subpixel bits, 4,096 at 16).

    Not in the course notes (D3D11 section 15.3 "Guard band"). With the image's half-size
    at most 2^12 px (``MAX_IMAGE_SIDE`` 8192), snapped coordinates then stay within 2^29
    fixed-point units, differences within 2^30, and the products of the edge functions
    within 2^61: exact in int64. A fixed 2^20 px band overflowed from 12 subpixel bits on
    (a triangle covering the whole screen drew nothing)."""
    return 2.0 ** (28 - int(bits))


def clip_planes(scene: Scene) -> list[NDArray]:
    """The planes the pipeline clips triangles against, in clip space: the near plane
    (OpenGL 4.6 section 13.7) and the four planes of the guard band (:func:`guard_band_px`)."""
    guard = max(guard_band_px(scene.subpixel_bits) / (0.5 * max(scene.width, scene.height)), 1.0)
    return [cam.NEAR_PLANE, *cam.guard_band_planes(guard)]


@register("clipping.triangle")
def clip_textbook(tri: NDArray, planes: list[NDArray]) -> list[tuple[NDArray, NDArray]]:
    """Sutherland-Hodgman clipping of one triangle, fanned back into triangles
    (:func:`oracle.camera.clip_triangle`)."""
    return cam.clip_triangle(tri, planes)


@register("clipping.triangle", "drop")
def clip_drop(tri: NDArray, planes: list[NDArray]) -> list[tuple[NDArray, NDArray]]:
    """Triangles that cross a clip plane dropped instead of clipped (no near clipping)."""
    return []


@register("clipping.triangle", "first_piece")
def clip_first_piece(tri: NDArray, planes: list[NDArray]) -> list[tuple[NDArray, NDArray]]:
    """Only the first triangle of the clipped polygon's fan kept: a triangle clipped to a
    quadrilateral loses its second half (the fan loop runs once)."""
    return cam.clip_triangle(tri, planes)[:1]


@register("clipping.triangle", "reversed_position")
def clip_reversed_position(tri: NDArray, planes: list[NDArray]) -> list[tuple[NDArray, NDArray]]:
    """Each vertex made by clipping placed with the intersection's parameter taken from the
    other endpoint of its edge (``t v_a + (1 - t) v_b`` instead of ``(1 - t) v_a + t v_b``):
    the clipped piece's new corners land off the clip plane, position and attributes alike."""
    out = []
    for _c, w in cam.clip_triangle(tri, planes):
        w = np.array(w, dtype=np.float64, copy=True)
        for row in w:
            nz = np.nonzero(row)[0]
            if len(nz) == 2:
                row[nz] = row[nz[::-1]]
        out.append((w @ tri, w))
    return out


def clip(scene: Scene, clips: list[NDArray], passes: list[str], variants: Variants | None = None) -> Primitives:
    """The scene's triangles as :class:`Primitives`: unclipped faces as they are, and the
    pieces of those crossing a plane of :func:`clip_planes`."""
    clip_one = (variants or Variants()).fn("clipping.triangle")
    planes = clip_planes(scene)
    out_c, out_w, out_m, out_f = [], [], [], []
    clipped_any = False
    for m, (mesh, cl) in enumerate(zip(scene.meshes, clips, strict=True)):
        tri = cl[mesh.indices]  # (F, 3, 4)
        d = np.stack([tri @ p for p in planes], axis=-1)  # (F, 3, planes)
        ok = np.all(d >= 0, axis=(1, 2))
        keep = np.nonzero(ok)[0]
        out_c.append(tri[keep])
        out_w.append(np.broadcast_to(np.eye(3), (len(keep), 3, 3)))
        out_m.append(np.full(len(keep), m))
        out_f.append(keep)
        for f in np.nonzero(~ok)[0]:
            clipped_any = True
            for c, w in clip_one(tri[f], planes):
                out_c.append(c[None])
                out_w.append(w[None])
                out_m.append(np.array([m]))
                out_f.append(np.array([f]))
    if clipped_any:
        passes.append("clip")
    if not out_c:
        return Primitives(np.zeros((0, 3, 4)), np.zeros((0, 3, 3)),
                          np.zeros(0, np.int64), np.zeros(0, np.int64))
    return Primitives(np.concatenate(out_c), np.concatenate(out_w),
                      np.concatenate(out_m).astype(np.int64),
                      np.concatenate(out_f).astype(np.int64))
