"""The canonical scenes' own power: each fails the bugs it names, and judges every renderer.

* Every scene lists, in ``catches``, the pipeline variants (docs/PIPELINE.md: the oracle
  with one formula replaced, ``slot:name[:value]``) it exists to catch. Each is rendered
  with :func:`oracle.pipeline.render` and judged by :func:`conformance.judging.judge.judge`
  as a renderer that no check names (an outside candidate, held to pyrender's checks, else
  the oracle's), against the scene's golden: the verdict must be ``fail``, and
  :func:`conformance.judging.judge.attribute` must name the variant's stage first
  (:data:`STAGE_OF`; :data:`MISATTRIBUTED` records, with the reason, the few it does not
  name yet). The textbook render must pass the same judge.
* No scene judges such a renderer by coverage alone: the checks that apply to it include a
  color bar (``max_abs``, ``color_p99_abs`` or the texture band: SSIM alone is no bar, it
  passes a specular exponent off by one), and a depth bar where the scene requires depth.
* A ``catches`` entry that names no variant is bad input: the loader refuses it, naming
  the field and what is accepted.
"""

from __future__ import annotations

import functools

import pytest
from scene_text import minimal_scene  # tests/scene_text.py (tests/ has no __init__.py)

from conformance.judging import judge
from conformance.scene import SceneError, load_scene, parse_scene, scene_names
from oracle.pipeline import render

#: A renderer name that no scene's check names.
OUTSIDER = "outside-candidate"

#: The attribution stage (conformance.judging.attribution.STAGES) of each pipeline stage
#: (the first part of a variant's slot, oracle.pipeline.variants.STAGES).
STAGE_OF = {"clipping": "geometry", "raster": "coverage", "depth": "depth", "interpolation": "interpolation",
            "texturing": "texture", "environment": "environment", "lights": "shading", "shading": "shading",
            "shadows": "shadow", "resolve": "coverage", "output": "output"}
#: Slots whose stage is not their pipeline stage's: a depth resolve is a depth error.
STAGE_OF_SLOT = {"resolve.depth": "depth"}

#: Variants a scene fails whose stage attribution does not yet name first, with the stage it
#: names instead and why: the test holds attribution to exactly that, so an entry must go
#: when attribution learns the variant (the record stays true, as mutants.py's holes do).
MISATTRIBUTED: dict[tuple[str, str], tuple[str, str]] = {}

#: Bars an outside renderer's color can be held to: SSIM and PSNR alone are not among them.
COLOR_BARS = ("max_abs", "color_p99_abs", "texture_band_outside_px", "texture_band_outside_frac")
DEPTH_BARS = ("depth_rel_err", "depth_max_abs")


def stage_of(variant: str) -> str:
    """The attribution stage a variant ``slot:name[:value]`` must be attributed to."""
    slot = variant.partition(":")[0]
    return STAGE_OF_SLOT.get(slot, STAGE_OF[slot.split(".")[0]])


@functools.cache
def _scene(name: str):
    return load_scene(name)


CASES = [(name, v) for name in scene_names() for v in _scene(name).catches]


def test_every_scene_names_what_it_catches():
    """Every scene lists at least one variant, every pipeline stage is caught with its stage
    named somewhere, and every recorded misattribution is still one of the scenes' catches."""
    bare = [n for n in scene_names() if not _scene(n).catches]
    assert not bare, f"scenes without catches: {bare}"
    named = {stage_of(v) for n, v in CASES if (n, v) not in MISATTRIBUTED}
    assert named >= set(STAGE_OF.values()), set(STAGE_OF.values()) - named
    assert set(MISATTRIBUTED) <= set(CASES)


@pytest.mark.parametrize("name, variant", CASES, ids=[f"{n}-{v}" for n, v in CASES])
def test_scene_fails_each_variant_it_catches_with_its_stage_named(name: str, variant: str):
    sf = _scene(name)
    ref, what = judge.reference(sf)
    assert what == "golden", what
    slot, _, choice = variant.partition(":")
    frame = render(sf.scene, variant={slot: choice})
    verdict, m, th, msg = judge.judge(sf, OUTSIDER, frame, ref)
    assert verdict == "fail", f"{variant} passes {name}"
    stages, _, explained = judge.attribute(sf, frame, ref, msg, m, th)  # as the runner does
    want = MISATTRIBUTED.get((name, variant), (stage_of(variant), ""))[0]
    assert stages and stages[0] == want, explained


@functools.cache
def _textbook_verdict(name: str) -> tuple[str, str]:
    sf = _scene(name)
    ref, _ = judge.reference(sf)
    verdict, _, _, msg = judge.judge(sf, OUTSIDER, render(sf.scene), ref)
    return verdict, msg


@pytest.mark.parametrize("name", sorted({n for n, _ in CASES}))
def test_the_textbook_passes_as_an_outside_renderer(name: str):
    """The same judge passes the unmodified oracle: a failing variant is the variant's doing."""
    assert _textbook_verdict(name) == ("pass", "")


@pytest.mark.parametrize("name", scene_names())
def test_no_outside_renderer_is_judged_by_coverage_alone(name: str):
    sf = _scene(name)
    metrics = {c.metric for c in sf.checks_for(OUTSIDER)}
    assert metrics & set(COLOR_BARS), f"{name}: {OUTSIDER} judged as {sf.judged_as(OUTSIDER)} on {sorted(metrics)}"
    if "depth" in sf.requires:
        assert metrics & set(DEPTH_BARS), f"{name} requires depth; {OUTSIDER} meets {sorted(metrics)}"


def _with_catches(entry: str) -> str:
    """The smallest valid scene file with ``catches = [entry]``."""
    return minimal_scene(8).replace('topic = "t"\n', f'topic = "t"\ncatches = [{entry}]\n', 1)


@pytest.mark.parametrize("entry, match", [
    ('"shading.specular"', r"catches\[0\].*expected 'slot:name'"),
    ('"shading.specularr:phong"', r"catches\[0\].*unknown variant slot 'shading.specularr'.*did you mean"),
    ('"shading.specular:phongg"', r"catches\[0\].*unknown name 'phongg'; accepted: textbook, phong"),
    ('"shading.specular:phong:2"', r"catches\[0\].*takes no value"),
    ('"shading.specular:textbook"', r"catches\[0\].*is the textbook variant"),
    ('"depth.format:unorm16", 3', r"catches\[1\]|catches"),
])
def test_bad_catches_entries_are_refused_naming_the_field(entry: str, match: str):
    with pytest.raises(SceneError, match=match):
        parse_scene(_with_catches(entry), "bad.toml")


def test_a_good_catches_entry_loads_and_leaves_the_golden_hash_alone():
    a = parse_scene(_with_catches('"depth.format:unorm16", "texturing.lod:bias:1"'), "a.toml")
    b = parse_scene(_with_catches(""), "a.toml")
    assert a.catches == ("depth.format:unorm16", "texturing.lod:bias:1") and b.catches == ()
    assert a.sha256 == b.sha256
