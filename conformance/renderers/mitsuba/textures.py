"""Oracle textures and environment maps as Mitsuba ``bitmap`` textures and ``envmap`` emitters.

``bitmap`` has magnification and non-mipmapped minification only: one filter
(:data:`FILTER_TYPES`, from ``mag_filter``) for every lookup and the wraps of
:data:`WRAP_MODES` (GL's repeat, clamp_to_edge, mirrored_repeat); Dr.Jit addresses texels
as GL does. Lat-long environment maps are re-laid out for Mitsuba's ``envmap`` emitter so
that its bilinear lookup is the oracle's (:func:`latlong_for_mitsuba`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from oracle.scene import EnvironmentMap, Texture

#: Texture.mag_filter -> bitmap ``filter_type``; Texture.wrap -> bitmap ``wrap_mode``.
FILTER_TYPES = {"nearest": "nearest", "linear": "bilinear"}
WRAP_MODES = {"repeat": "repeat", "clamp_to_edge": "clamp", "mirrored_repeat": "mirror"}


def latlong_for_mitsuba(img: np.ndarray) -> np.ndarray:
    """An oracle lat-long image re-laid out for Mitsuba's ``envmap`` emitter, so that the
    emitter's bilinear lookup equals the oracle's (GL-style) bilinear lookup.

    Mitsuba (``envmap.cpp``): ``u = atan2(x, -z) / 2 pi`` (mod 1), ``v = acos(y) / pi`` from
    the top row, texel column i at ``u = (i + 1/2) / W`` (repeat), but row j at
    ``v = j / (H' - 1)``: the first and last rows sit on the poles. The oracle:
    ``u = 1/2 + atan2(x, -z) / 2 pi``, row r (from the top) at ``(r + 1/2) / H``, clamped
    at the poles. Horizontally the half-turn is the emitter's ``to_world``
    (diag(-1, 1, -1), exact). Vertically the oracle's piecewise-linear profile has its
    knots at odd multiples of 1/2H and is flat beyond the first and last: sampled at all
    multiples of 1/2H (H' = 2H + 1 rows: the rows, the midpoints between them, and the
    edge rows at the poles) it is reproduced exactly by linear interpolation.
    """
    a = np.asarray(img, np.float64)
    h, w = a.shape[:2]
    out = np.empty((2 * h + 1, w, 3))
    out[1::2] = a
    out[2:-1:2] = 0.5 * (a[:-1] + a[1:])
    out[0], out[-1] = a[0], a[-1]
    if w == 1:  # the emitter needs 2 columns; a constant row repeats the same
        out = np.repeat(out, 2, axis=1)
    return out


#: The envmap emitter's ``to_world``: a half-turn about +y (Mitsuba's u = 0 is the oracle's 1/2).
ENV_TO_WORLD = np.diag([-1.0, 1.0, -1.0, 1.0])


def bitmap_texture(mi: Any, tex: Texture, scale: np.ndarray, filt: str | None = None) -> dict[str, Any]:
    """A ``bitmap`` texture of ``scale * tex.image`` (float32, ``raw``: linear, no sRGB).

    Rows are flipped: Mitsuba's v = 0 is the stored image's row 0, the oracle's is the
    image's bottom row, so the oracle's uvs can be used as texcoords unchanged. An axis of
    size 1 is repeated to 2 (bitmap resamples anything smaller than 2 x 2 with a tent
    filter; a repeated axis gives every wrap mode and both filters the same values). An
    in-memory ``mi.Bitmap`` rather than a ``data`` tensor: load_dict probes tensors with a
    leading dimension of 3 as colors and prints nanobind conversion warnings.
    """
    img = np.asarray(tex.image, np.float64)
    if img.ndim == 2 or img.shape[-1] == 1:  # one channel (height, AO): the same in r, g and b
        img = np.repeat(img.reshape(img.shape[0], img.shape[1], 1), 3, axis=-1)
    img = (img * scale)[::-1]
    if img.shape[0] == 1:
        img = np.repeat(img, 2, axis=0)
    if img.shape[1] == 1:
        img = np.repeat(img, 2, axis=1)
    return {"type": "bitmap", "bitmap": mi.Bitmap(np.ascontiguousarray(img, np.float32)), "raw": True,
            "filter_type": FILTER_TYPES[filt or tex.mag_filter], "wrap_mode": WRAP_MODES[tex.wrap]}



@staticmethod
def environment_emitter(mi: Any, env: EnvironmentMap) -> Any:
    """An ``envmap`` emitter (not added to the scene) showing ``env`` in oracle directions,
    or for a sphere map a ``bitmap`` texture of its image (clamp to edge, the map's filter,
    rows flipped: t = 0 is the bottom row) that the integrator reads at (s, t)."""
    if env.kind == "sphere":
        img = np.asarray(env.image, np.float64)[::-1]
        if img.shape[0] == 1:
            img = np.repeat(img, 2, axis=0)
        if img.shape[1] == 1:
            img = np.repeat(img, 2, axis=1)
        return mi.load_dict({"type": "bitmap", "bitmap": mi.Bitmap(np.ascontiguousarray(img, np.float32)),
                             "raw": True, "filter_type": FILTER_TYPES[env.filter], "wrap_mode": "clamp"})
    img = latlong_for_mitsuba(env.image)
    return mi.load_dict({"type": "envmap", "bitmap": mi.Bitmap(np.ascontiguousarray(img, np.float32)),
                         "to_world": mi.ScalarTransform4f(ENV_TO_WORLD.tolist())})
