"""Shadow ladder: shadow maps of size 128..4096 at a few (constant, slope) biases,
scored by misclassified pixels: pixels whose shadow state (darker than the same scene
without the shadow, by more than :data:`SHADOW_TOL`) differs from the exact ray-traced
visibility (``method = "ray"``). The ray-traced render is timed as a point too.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from conformance.judging import metrics
from conformance.scene import SceneFile
from conformance.sweep.common import Job, ReferenceOptions, scene_bias, with_shadow
from conformance.sweep.registry import Family, Ladder, register

#: Luminance drop that counts as "in shadow" when a render is compared with the same scene
#: unshadowed (linear units; lit pixels of the shadow scenes lose 0.05-1.0 in shadow).
SHADOW_TOL = 1e-4


SHADOW_SIZES = (128, 256, 512, 1024, 2048, 4096)


#: (constant, slope) biases: none (acne), the scene's own, larger, constant only (peter-panning).
SHADOW_BIASES = ((0.0, 0.0), None, (0.002, 1.5), (0.03, 0.0))


class ShadowScorer:
    """Misclassified shadow pixels of a frame against exact ray-traced visibility."""

    metric = "misclassified_px"
    floor = 0.0

    def __init__(self, sf: SceneFile) -> None:
        from oracle.pipeline import render

        t0 = time.perf_counter()
        self.exact = render(with_shadow(sf.scene, method="ray")).color
        self.unshadowed = render(with_shadow(sf.scene, shadow=None)).color
        self.shadow_ref = self._shadowed(self.exact)
        self.info: dict[str, Any] = {
            "reference": "oracle with exact ray-traced visibility (method 'ray')",
            "shadowed_px_exact": int(self.shadow_ref.sum()),
            "floor_source": "0 px: the exact method scored against itself",
            "reference_time_s": time.perf_counter() - t0}

    def _shadowed(self, color: NDArray) -> NDArray[np.bool_]:
        return metrics.luminance(self.unshadowed) - metrics.luminance(color) > SHADOW_TOL

    def score_frame(self, frame: Any) -> tuple[float, dict[str, float]]:
        mask = self._shadowed(np.asarray(frame.color, dtype=np.float64))
        iou = metrics.shadow_iou(mask, self.shadow_ref)
        return float(np.count_nonzero(mask != self.shadow_ref)), {"shadow_iou": iou}


@register
class ShadowLadder(Ladder):
    name = "shadow"
    quick = {"sizes": (256, 1024), "biases": (None,)}

    def families(self) -> list[Family]:
        return [Family("shadow_directional", self.name, ("shadow_directional_", "shadow_map_resolution",
                                                         "shadow_acne", "shadow_peter_panning"),
                       "shadow_directional_map"),
                Family("shadow_spot", self.name, ("shadow_spot_",), "shadow_spot_map")]

    def jobs(self, family: Family, sf: SceneFile, renderer: str, quick: bool, settings: Sequence[str] | None,
             prepared: Any) -> list[Job]:
        def keep(label: str) -> bool:
            return settings is None or label in settings

        jobs = []
        for bias in (self.quick["biases"] if quick else SHADOW_BIASES):
            c, s = scene_bias(sf.scene) if bias is None else bias
            series = f"{renderer} bias {c:g}+{s:g}m"
            for size in (self.quick["sizes"] if quick else SHADOW_SIZES):
                if keep(f"size{size}"):
                    sc = with_shadow(sf.scene, method="map", size=size, constant_bias=c, slope_bias=s)
                    jobs.append(Job(self.name, family.name, sf.name, series, f"size{size}", sc, "shadow_map"))
        if keep("ray"):
            jobs.append(Job(self.name, family.name, sf.name, f"{renderer} exact", "ray",
                            with_shadow(sf.scene, method="ray"), "shadow.ray"))
        return jobs

    def scorer(self, family: Family, sf: SceneFile, opts: ReferenceOptions) -> ShadowScorer:
        return ShadowScorer(sf)
