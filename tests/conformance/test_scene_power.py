"""The canonical scenes' own power: no scene judges a renderer by coverage alone.

The checks that apply to a renderer no check names (an outside candidate, held to
pyrender's checks, else the oracle's) include a color bar (``max_abs``, ``color_p99_abs``
or the texture band: SSIM alone is no bar, it passes a specular exponent off by one), and
a depth bar where the scene requires depth (docs/SCENE_FORMAT.md).
"""

from __future__ import annotations

import functools

import pytest

from conformance.scene import load_scene, scene_names

#: A renderer name that no scene's check names.
OUTSIDER = "outside-candidate"

#: Bars an outside renderer's color can be held to: SSIM and PSNR alone are not among them.
COLOR_BARS = ("max_abs", "color_p99_abs", "texture_band_outside_px", "texture_band_outside_frac")
DEPTH_BARS = ("depth_rel_err", "depth_max_abs")


@functools.cache
def _scene(name: str):
    return load_scene(name)


@pytest.mark.parametrize("name", scene_names())
def test_no_outside_renderer_is_judged_by_coverage_alone(name: str):
    sf = _scene(name)
    metrics = {c.metric for c in sf.checks_for(OUTSIDER)}
    assert metrics & set(COLOR_BARS), f"{name}: {OUTSIDER} judged as {sf.judged_as(OUTSIDER)} on {sorted(metrics)}"
    if "depth" in sf.requires:
        assert metrics & set(DEPTH_BARS), f"{name} requires depth; {OUTSIDER} meets {sorted(metrics)}"
