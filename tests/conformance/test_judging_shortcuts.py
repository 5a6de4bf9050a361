"""The judge's shortcuts give what the full computation gives: the vertex-precision
ambiguity skipped for a frame equal to its reference (``precision.same_frame``) and the
texture band's per-scene work reused across frames of the same scene."""

from __future__ import annotations

import numpy as np
import pytest
from gl_candidate import GLWindowRaster

from conformance.judging import conventions as C
from conformance.judging import precision as P
from conformance.judging.judge import judge, reference, reference_for
from conformance.scene import load_scene
from oracle.pipeline import render

# an exact-coverage scene, a CSG mesh with many loose triangles, a textured scene (anisotropic hull)
SCENES = ["triangle_coverage", "csg_union", "texture_minification_anisotropic"]


def _full(monkeypatch):
    """Judge with the equal-frame shortcut disabled: the ambiguity is always computed."""
    monkeypatch.setattr(P, "same_frame", lambda frame, ref: False)


@pytest.mark.parametrize("name", SCENES)
def test_an_equal_frame_skips_the_ambiguity_with_the_same_metrics(name, monkeypatch):
    sf = load_scene(name)
    g, _ = reference(sf)
    frame = render(sf.scene)
    assert P.same_frame(frame, g)  # the oracle's frame is its golden
    ref_scene, mirrored, _ = C.reference_scene(sf.scene, C.DEFAULT)
    assert P.derive(frame, g, ref_scene, C.DEFAULT).ambiguity is None  # skipped
    quick = judge(sf, "oracle", frame, g)
    with monkeypatch.context() as mp:
        _full(mp)
        d = P.derive(frame, g, ref_scene, C.DEFAULT)
        full = judge(sf, "oracle", frame, g)
    assert d.ambiguity is not None and (d.ambiguity.samples > 0 or d.ambiguity.beyond > 0)  # a pass was skipped
    assert d.taken_px == 0
    assert quick[0] == full[0] == "pass"
    assert quick[1] == full[1]
    assert {k: (t["min"], t["max"]) for k, t in quick[2].items()} == {
        k: (t["min"], t["max"]) for k, t in full[2].items()}
    assert "not computed" in quick[2]["coverage_diff_px"]["source"]


def test_a_frame_that_differs_by_one_pixel_of_color_is_judged_in_full():
    sf = load_scene("csg_union")
    g, _ = reference(sf)
    frame = render(sf.scene)
    frame.color[0, 0, 0] += np.float32(1e-3)
    assert not P.same_frame(frame, g)
    ref_scene, _, _ = C.reference_scene(sf.scene, C.DEFAULT)
    assert P.derive(frame, g, ref_scene, C.DEFAULT).ambiguity is not None


def test_a_float32_gl_frame_whose_coverage_differs_is_judged_in_full(monkeypatch):
    sf = load_scene("triangle_coverage")
    frame = GLWindowRaster().render(sf.scene)
    conv = C.parse({"origin": "bottom-left", "sample_positions": {"4": [[0.375, 0.125], [0.875, 0.375],
                                                                         [0.125, 0.625], [0.625, 0.875]]}})
    ref = reference_for(sf, reference(sf), conv)[0]
    assert not P.same_frame(frame, ref)
    quick = judge(sf, "gl-window", frame, ref, conv)
    with monkeypatch.context() as mp:
        _full(mp)
        full = judge(sf, "gl-window", frame, ref, conv)
    assert quick[1]["coverage_either_way_px"] == 1  # the float32 tie, explained by the ambiguity
    assert quick[:2] == full[:2] and quick[2] == full[2]


@pytest.mark.parametrize("name", ["texture_minification_anisotropic", "texture_magnification_bilinear"])
def test_the_band_boxes_reused_across_frames_give_the_full_computation(name):
    from conformance.judging import texture_band as TB

    scene = load_scene(name).scene
    own = render(scene)
    off = own.color.copy()
    off[::3] *= np.float32(1.05)  # a frame off the band on some rows
    mask = np.array(own.aovs["mask"], copy=True)
    mask[:, : mask.shape[1] // 2] = 0.0  # a frame covering half of it: other checked pixels
    wide = TB.BandSettings(color_abs=1e-2)  # other color tolerance, same boxes
    frames = [(own.color, own.aovs["mask"], None), (off, own.aovs["mask"], None), (off, mask, None),
              (off, own.aovs["mask"], wide), (own.color, mask, wide)]
    affine = TB.shading_affine(scene)
    for color, m, st in frames:
        cached = TB.band(scene, color, test_mask=m, settings=st, affine=affine, cache=True)
        full = TB.band(scene, color, test_mask=m, settings=st, affine=affine, cache=False)
        assert cached.metrics() == full.metrics()
        for a, b in [(cached.lo, full.lo), (cached.hi, full.hi), (cached.excess, full.excess),
                     (cached.checked, full.checked), (cached.lod_lo, full.lod_lo)]:
            np.testing.assert_array_equal(a, b)
    hit = TB._BOX_CACHE[(id(scene), TB._geometry_key(TB.BandSettings()))]
    assert hit[0]() is scene and len(hit[2]) == 2  # two sets of checked pixels, each computed once
    assert TB.band(scene, off, test_mask=own.aovs["mask"], affine=affine, cache=True).outside_px > 0
