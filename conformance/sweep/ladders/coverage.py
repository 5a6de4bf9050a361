"""Coverage ladder: point, MSAA, SSAA and analytic sampling on the jaggies, Siemens star
and sliver scenes, scored by aliasing energy (AE, dB) against a band-limited reference.

For flat single-color scenes the reference is the exact area coverage of every triangle
on an ``f``-times finer grid (the infinite-sample box integral of each fine pixel)
downsampled with a Lanczos-3 kernel: a reference that is not box-filtered (a box
reference hides box aliasing), the limit of infinitely many samples per pixel. The fine
grid's own 1/f-px box only scales the Lanczos MTF by sinc(f_c / f) (0.994 at Nyquist for
f = 8). Other scenes fall back to the supersampled reference (:mod:`.texture`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from conformance.judging import metrics
from conformance.scene import SceneFile
from conformance.sweep.common import (
    LANCZOS_A,
    Job,
    ReferenceOptions,
    analytic_reference,
    n_samples,
    supersampled_reference,
    with_samples,
)
from conformance.sweep.registry import Family, Ladder, register

#: ssaaK for K = 2, 4, 8 only: the oracle snaps sample positions to 8 subpixel bits, and the
#: centers (i + 1/2) / K of a K x K grid are dyadic only for K a power of two (ssaa3, 5, 6,
#: 7 raise "sample locations need more than 8 subpixel bits"; no bit count holds 1/6).
#: ``analytic`` (exact area per pixel, the box-filtered limit of infinitely many samples) ends
#: the ladder: what any box-filtered sampling converges to.
COVERAGE_SETTINGS = ("point", "msaa2", "msaa4", "msaa8", "msaa16", "ssaa2", "ssaa4", "ssaa8", "analytic")


class AliasingScorer:
    """AE (dB) of a frame's color against a band-limited reference, with the null-test
    floor (:func:`conformance.judging.metrics.aliasing_floor`)."""

    metric = "ae_db"

    def __init__(self, sf: SceneFile, opts: ReferenceOptions, exact: bool) -> None:
        t0 = time.perf_counter()
        self.info: dict[str, Any] = {}
        ref = analytic_reference(sf.scene, opts.coverage_factor) if exact else None
        if ref is not None:
            self.info["reference"] = (f"exact triangle coverage on a {opts.coverage_factor}x finer grid, "
                                      f"Lanczos-{LANCZOS_A} downsampled")
        else:
            f, smp = opts.texture_factor, opts.texture_samples
            ref = supersampled_reference(sf.scene, f, smp)
            k = int(round(math.sqrt(n_samples(smp))))
            self.info["reference"] = (f"oracle at {f}x resolution, {smp} ({f * k}x{f * k} samples per pixel), "
                                      f"textures anisotropic 16x, Lanczos-{LANCZOS_A} downsampled")
        self.ref = ref
        self.mtf = metrics.lanczos_mtf(LANCZOS_A)
        self.floor = metrics.aliasing_floor(ref, ref_mtf=self.mtf).ae_db
        self.info["floor_source"] = "aliasing_floor: the reference against itself shifted by (1/4, 1/4) px"
        self.info["reference_time_s"] = time.perf_counter() - t0

    def score_frame(self, frame: Any) -> tuple[float, dict[str, float]]:
        r = metrics.aliasing_energy(np.asarray(frame.color, dtype=np.float64), self.ref, ref_mtf=self.mtf)
        return r.ae_db, {"lsi_db": r.lsi_db}


@register
class CoverageLadder(Ladder):
    name = "coverage"
    quick = {"coverage": ("point", "msaa4", "msaa16", "ssaa4")}

    def families(self) -> list[Family]:
        return [Family("jaggies", self.name, ("jaggies_",), "jaggies_point"),
                Family("siemens_star", self.name, ("siemens_star_",), "siemens_star_point"),
                Family("slivers", self.name, ("slivers_",), "slivers_point")]

    def jobs(self, family: Family, sf: SceneFile, renderer: str, quick: bool, settings: Sequence[str] | None,
             prepared: Any) -> list[Job]:
        jobs = []
        for smp in (self.quick["coverage"] if quick else COVERAGE_SETTINGS):
            if settings is None or smp in settings:
                # `msaa` is the 4 standard samples (docs/SCENE_FORMAT.md); other counts are their own knob
                need = {"point": "coverage", "analytic": "analytic", "msaa4": "msaa"}.get(
                    smp, smp if smp.startswith("msaa") else smp.rstrip("0123456789"))
                jobs.append(Job(self.name, family.name, sf.name, renderer, smp, with_samples(sf.scene, smp), need))
        return jobs

    def scorer(self, family: Family, sf: SceneFile, opts: ReferenceOptions) -> AliasingScorer:
        return AliasingScorer(sf, opts, exact=True)
