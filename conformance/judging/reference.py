"""Band-limited references for scenes that measure aliasing or approximation error.

The golden of a scene is the oracle at the scene's own sampling (a like-for-like target).
Scenes with ``reference = "lanczos3"`` (or ``"gaussian"``) also get the image the sampling
approximates: the scene rendered at ``FACTOR`` x ``FACTOR`` point samples per pixel (64),
textures sampled bilinearly without mipmaps (the footprint integral by supersampling),
then filtered with Lanczos-3 (or a Gaussian, sigma 0.5 px) and downsampled
(:func:`oracle.signal.downsample_filtered`). docs/METRICS.md: the reference must not be
box-filtered, or it hides the box filter's own aliasing. Aliasing energy and the
speed-vs-error ladders are scored against it.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from oracle.pipeline import render
from oracle.scene import Frame, Scene
from oracle.signal import downsample_filtered

FACTOR = 8


def reference_scene(scene: Scene, factor: int = FACTOR) -> Scene:
    """The same scene at ``factor`` times the resolution, point sampled, textures unfiltered."""
    meshes = []
    for m in scene.meshes:
        tex = m.material.texture
        if tex is not None and tex.min_filter != "linear":
            mat = dataclasses.replace(m.material, texture=dataclasses.replace(tex, min_filter="linear"))
            m = dataclasses.replace(m, material=mat)
        meshes.append(m)
    return dataclasses.replace(scene, width=scene.width * factor, height=scene.height * factor, samples="point",
                               subpixel_bits=min(16, scene.subpixel_bits + int(np.log2(factor))),
                               meshes=tuple(meshes))


def bandlimited(scene: Scene, filt: str = "lanczos3", factor: int = FACTOR) -> Frame:
    """The band-limited reference frame of a scene (color filtered; depth and mask of the
    nearest fine sample at each pixel center are not meaningful, so mask is the covered
    fraction and depth is left out)."""
    fine = render(reference_scene(scene, factor))
    color = downsample_filtered(fine.color.astype(np.float64), factor, filt)
    mask = fine.aovs["mask"].reshape(scene.height, factor, scene.width, factor).mean(axis=(1, 3))
    return Frame(color=color.astype(np.float32), depth=None, aovs={"mask": mask.astype(np.float32)},
                 passes=[f"reference:{filt}x{factor * factor}", *fine.passes])
