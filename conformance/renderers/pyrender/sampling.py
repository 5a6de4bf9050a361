"""The scene's sample pattern as GL renders it: MSAA sample count or supersampling grid.

``point`` is a single-sample framebuffer (``GL_MULTISAMPLE`` disabled); ``msaa4`` a
4-sample one, resolved in :mod:`.gl_renderer`; ``ssaaK`` renders ``K`` times larger with
one sample per pixel and is box-averaged by :func:`conformance.renderers.supersample.box_downsample`, as
``oracle.pipeline.render`` resolves its ordered grid.
"""

from __future__ import annotations

import numpy as np

from conformance.renderers.pyrender.limits import MSAA_COUNTS
from oracle.raster import parse_samples
from oracle.scene import Scene


def gl_sampling(scene: Scene) -> tuple[int, int]:
    """``(samples, grid)``: the framebuffer's sample count and the ssaa grid ``K`` (1 unless
    ``ssaaK``: K x K pixels of a K-times larger point-sampled image per output pixel).

    Raises ValueError for patterns the adapter does not render (point, msaa4, ssaaK only)
    and for an ssaa grid whose centres ``(i + 1/2) / K`` are not exact in the scene's
    ``subpixel_bits`` (the oracle's rule, ``oracle.raster.offsets_to_fixed``).
    """
    kind, n_samples = parse_samples(scene.samples)
    grid = 1
    if kind == "point" or (kind == "msaa" and n_samples == 1):
        samples = 1
    elif kind == "msaa" and n_samples in MSAA_COUNTS:
        samples = n_samples
    elif kind == "ssaa":
        samples, grid = 1, int(round(np.sqrt(n_samples)))
        if (1 << scene.subpixel_bits) % (2 * grid):
            raise ValueError(
                f"scene {scene.name!r}: samples {scene.samples!r}: sample locations need "
                f"more than {scene.subpixel_bits} subpixel bits")
    else:
        raise ValueError(
            f"scene {scene.name!r}: samples {scene.samples!r} is not supported by the "
            f"pyrender adapter (point, msaa4 or ssaaK)")
    return samples, grid
