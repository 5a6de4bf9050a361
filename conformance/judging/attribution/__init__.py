"""Failure attribution: which pipeline stage a wrong frame is wrong in, and by how much.

``attribute(test, ref, scene)`` looks at the pixels where a candidate's frame differs
from the oracle's beyond a tolerance and tests, stage by stage, hypotheses that could
explain them. The reference frame must be a live oracle render carrying its AOVs
(``face_id``, ``bary``, ``mask``: :func:`oracle.pipeline.render`), because golden files
keep only color, depth and mask; without AOVs only the coverage, shift and depth analyses
run. The surface stages' hypotheses are variants of the oracle's own pipeline stages
(docs/PIPELINE.md): the oracle renders the scene with one formula changed and the
prediction is what that changes; attribution keeps no copy of the pipeline.

Stages and their hypotheses. A pixel is claimed once, in this order: the whole-image
shift, the output encoding, a fill rule, sample pattern or resolve rendered whole, edge
coverage or geometry, antialiased edges, depth, the surface stages
(interpolation, texture, environment, shading, shadow: tried together), shared-edge
ownership.

``coverage``
    a whole-image shift by up to 2 px (test vs. the reference shifted, VK-GL-CTS style);
    coverage differences confined to the reference's edges (missing / unexpected pixels,
    cracks on shared edges, a common sub-pixel displacement direction = a sample offset);
    antialiased edge pixels that differ (sample pattern, resolve); pixels on an edge
    shared by two triangles showing the other triangle (fill rule); samples off the pixel
    center (``raster.sample_positions = offset``, point sampling). Before those, the
    oracle rendered whole with another fill rule (edges inclusive, top-right,
    bottom-left), under point sampling samples at the pixel corner, under MSAA a mirrored
    or collapsed sample pattern, and a gamma-space resolve: a rule is named only when it
    reproduces the pixels (color and mask; variants reproducing the same pixels are all
    named).
``geometry``
    where the scene is clipped, the clipper's variants rendered whole (triangles dropped,
    a polygon fanned into its first triangle only, clip-made vertices placed from the
    wrong endpoint); coverage differences reaching beyond the reference's edge pixels (vertex transform,
    projection, clipping or the mesh), and depths on agreeing pixels that match no
    surface of the scene when silhouettes differ too.
``depth``
    where coverage agrees and depth differs, the test depth compared with every surface
    on the pixel's camera ray (exact ray casts of the scene): the farthest surface
    winning means an inverted depth test; depths matching no surface, a wrong depth value;
    under MSAA, depth evaluated once at the pixel center (rendered whole, as above).
``interpolation``
    affine (screen-space) weights, perspective correction by w instead of 1/w, or the
    weights permuted (``interpolation.perspective``); where the scene is clipped, the
    attributes of clip-made vertices interpolated the wrong way along their edge
    (``interpolation.clipped``).
``texture``
    the level of detail off by k (``texturing.lod = bias:k``, k in [-2, 2] by quarters,
    fitted per pixel, the median reported) or by the sum rule; no mipmaps, a decimated
    pyramid; other magnification / minification filters; other wrap modes; a flipped v
    axis, a half-texel offset.
``environment``
    a mirrored cube face, a shifted lat-long azimuth, a sphere map indexed in world space.
``shading``
    Phong's reflection vector, an unnormalized half vector, an unclamped Lambert term, the
    exponent clamped to 128 or off by one; a light left out or only the first k lights;
    the falloff exponent q of I / r^q (fitted per pixel on 0, 0.5, ..., 4) instead of 2;
    a reversed directional light; the specular gate toggled;
    face or unnormalized normals, or another shading frequency (flat, Gouraud, Phong); a
    missing ambient, diffuse or specular term; a global intensity scale.
``shadow``
    the shadow stage's variants (a shadow map's field of view halved, no depth bias, PCF
    ignored; shadow rays without the self-intersection offset), then, per shadow-casting
    light, the visibility the test implies (fitted in [0, 1] from the renders with that
    light fully visible and fully hidden) against the reference's:
    self-shadowing (acne) or light leaking (peter-panning).
``output``
    the whole frame sRGB- or gamma-encoded, quantized to 8 bits, or both (the output
    stage's variants applied to the reference's colors).
``unattributed``
    whatever no hypothesis explains, with its numbers.

Before any of these, the pixels the renderer's declared vertex precision leaves undecided
(:mod:`.support`: samples within the float32 rounding bound of an edge, or every pixel
near triangles that precision cannot place to 0.5 px) are set aside as ``unattributed``
with that bound: a coverage claim (fill rule, shared edge) is made only where the
precision decides the sample, and a shared edge's owner only where another fill rule
changes the face id (a sample exactly on the edge). After the surface stages, a second
pass explains the residual of the best hypothesis (or of the output encoding found) by a
second variant rendered together with it: two differences at once.

A hypothesis explains a differing pixel when it predicts the test's color within half
the color tolerance; hypotheses of the surface stages are tried together and claim
pixels greedily, the one explaining most first; what they leave gets a second pass, the
best single variant rendered together with each other one (two differences at once).
Findings come back largest first, the
unattributed remainder last. When nothing differs beyond the default tolerance
(:data:`COLOR_TOL`) but the colors do differ (a check with a tighter bar failed), the
analysis is repeated at half the largest color difference (at least :data:`COLOR_FLOOR`),
so that attribution's own tolerance does not hide what a check caught; the runner passes
the bar of the failing color check instead (:func:`check_tolerance`).
"""

from __future__ import annotations

import numpy as np

from conformance.judging.attribution.analysis import PRECISION, RAY_BUDGET, _Analysis
from conformance.judging.attribution.findings import STAGES, Finding, primary_stage, stages, summary
from conformance.judging.conventions import Conventions
from oracle.scene import Frame, Scene

#: A pixel differs when a color channel differs by more than this (linear RGB).
COLOR_TOL = 0.01
#: The smallest color tolerance the automatic retry goes down to (float32 rounding of values
#: up to 1 is 6e-8; a candidate's float32 pipeline differs by about 1e-5 on lit scenes).
COLOR_FLOOR = 1e-6
#: ... or when its depth differs by more than this, relative (the depth_rel_err checks' 1e-3).
DEPTH_TOL = 1e-3

__all__ = ["COLOR_FLOOR", "COLOR_TOL", "DEPTH_TOL", "PRECISION", "RAY_BUDGET", "STAGES", "Finding", "attribute",
           "check_tolerance", "primary_stage", "stages", "summary"]

#: The color checks whose bar bounds a single pixel's difference.
COLOR_BAR_METRICS = ("max_abs", "color_p99_abs")


def check_tolerance(metrics: dict[str, float], thresholds: dict[str, dict]) -> float | None:
    """Attribution's color tolerance for a failed pair: the smallest bar of a failing color
    check (``max_abs`` or ``color_p99_abs``, at least :data:`COLOR_FLOOR`) when it is below
    :data:`COLOR_TOL`, so that attribution sees every pixel the check counted; None (the
    default tolerance, lowered automatically) when no color check failed."""
    bars = [float(thresholds[k]["max"]) for k in COLOR_BAR_METRICS
            if k in thresholds and thresholds[k].get("max") is not None and metrics.get(k) is not None
            and not metrics[k] <= thresholds[k]["max"]]
    if not bars or min(bars) >= COLOR_TOL:
        return None
    return max(COLOR_FLOOR, min(bars))


def attribute(test: Frame, ref: Frame, scene: Scene, color_tol: float | None = None,
              depth_tol: float = DEPTH_TOL, conv: Conventions | None = None) -> list[Finding]:
    """Which pipeline stage is wrong where ``test`` differs from ``ref`` (see the module doc).

    ``ref``: the oracle's frame of ``scene`` with its AOVs (a live
    :func:`oracle.pipeline.render`; a golden has no AOVs and gets the coverage, shift and
    depth analyses only). ``test``: the candidate's frame (color; depth and a ``mask`` AOV
    are used when present). ``color_tol``: a pixel differs beyond it; None is
    :data:`COLOR_TOL`, lowered automatically when nothing differs beyond it but the colors
    do differ; :func:`check_tolerance` derives it from the failing checks. ``conv``: the
    renderer's declared conventions (None: the defaults); pixels its vertex precision leaves
    undecided get no cause (:mod:`.support`). Returns findings, largest first, ``unattributed`` last; an empty list when
    nothing differs beyond the tolerances.
    """
    if test.color.shape != ref.color.shape:
        raise ValueError(f"attribute: color shapes differ: {test.color.shape} vs {ref.color.shape}")
    auto = color_tol is None
    ctol = COLOR_TOL if auto else color_tol
    if not (ctol > 0 and depth_tol > 0):
        raise ValueError("attribute: color_tol and depth_tol must be > 0")
    found = _Analysis(test, ref, scene, float(ctol), float(depth_tol), conv).run()
    if found or not auto:
        return found
    d = float(np.max(np.abs(np.asarray(test.color, np.float64) - np.asarray(ref.color, np.float64)), initial=0.0))
    if not d > 2.0 * COLOR_FLOOR:
        return []
    low = max(COLOR_FLOOR, 0.5 * d)
    found = _Analysis(test, ref, scene, low, float(depth_tol), conv).run()
    for f in found:
        f.message = (f"{f.message} (every color difference is below attribution's default tolerance "
                     f"{COLOR_TOL:g}; analysed at {low:.2g})")
        f.values["color_tol"] = low
    return found
