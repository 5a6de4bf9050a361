"""Texture ladder: nearest, bilinear, nearest-mip, trilinear, anisotropic 2-16x and EWA
on the minification and zone-plate scenes, scored by AE against an oracle render at 4x
the resolution with ssaa2 (8 x 8 samples per pixel), each sample filtered by 16x
anisotropic filtering of its 1/4-px footprint (the texture integrated over the footprint,
not point sampled), then Lanczos-3 downsampled. EWA at that size costs minutes a scene,
for a filter that differs from the anisotropic one only inside 1/4 px.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from conformance.scene import SceneFile
from conformance.sweep.common import Job, ReferenceOptions, with_texture_filter
from conformance.sweep.ladders.coverage import AliasingScorer
from conformance.sweep.registry import Family, Ladder, register

#: (label, min_filter, max_anisotropy)
TEXTURE_SETTINGS = (
    ("nearest", "nearest", None), ("linear", "linear", None),
    ("nearest_mipmap_nearest", "nearest_mipmap_nearest", None),
    ("linear_mipmap_linear", "linear_mipmap_linear", None),
    ("anisotropic2", "anisotropic", 2.0), ("anisotropic4", "anisotropic", 4.0),
    ("anisotropic8", "anisotropic", 8.0), ("anisotropic16", "anisotropic", 16.0),
    ("ewa", "ewa", None),
)


#: The capability each min filter needs: GL's mipmapped filters by level selection, one
#: level (``*_mipmap_nearest``) or two blended (``*_mipmap_linear``, trilinear).
_TEXTURE_NEEDS = {"nearest": "texture.nearest", "linear": "texture.bilinear",
                  "nearest_mipmap_nearest": "texture.mipmap_nearest", "linear_mipmap_nearest": "texture.mipmap_nearest",
                  "nearest_mipmap_linear": "texture.mipmap_linear", "linear_mipmap_linear": "texture.mipmap_linear",
                  "anisotropic": "texture.anisotropic", "ewa": "texture.ewa"}


@register
class TextureLadder(Ladder):
    name = "texture"
    quick = {"texture": ("nearest", "linear_mipmap_linear", "anisotropic16")}

    def families(self) -> list[Family]:
        return [Family("texture_minification", self.name, ("texture_minification_",), "texture_minification_trilinear"),
                Family("zone_plate", self.name, ("zone_plate_",), "zone_plate_trilinear")]

    def jobs(self, family: Family, sf: SceneFile, renderer: str, quick: bool, settings: Sequence[str] | None,
             prepared: Any) -> list[Job]:
        jobs = []
        for label, filt, aniso in TEXTURE_SETTINGS:
            if (quick and label not in self.quick["texture"]) or (settings is not None and label not in settings):
                continue
            need = _TEXTURE_NEEDS[filt]
            jobs.append(Job(self.name, family.name, sf.name, renderer, label,
                            with_texture_filter(sf.scene, filt, aniso), need))
        return jobs

    def scorer(self, family: Family, sf: SceneFile, opts: ReferenceOptions) -> AliasingScorer:
        return AliasingScorer(sf, opts, exact=False)
