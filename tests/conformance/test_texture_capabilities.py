"""Mipmapped texture filters are two capabilities, split by GL's level selection (OpenGL
4.6 section 8.14.3, Table 8.22): ``texture.mipmap_nearest`` for the one-level filters
NEAREST_MIPMAP_NEAREST and LINEAR_MIPMAP_NEAREST, ``texture.mipmap_linear`` for the
two-level ones NEAREST_MIPMAP_LINEAR and LINEAR_MIPMAP_LINEAR (trilinear). A renderer
with trilinear only (``gl_candidate.TrilinearOnly``, which refuses the one-level filters)
is judged on every trilinear scene and ``n/a`` on the one-level ones.
"""

from gl_candidate import TrilinearOnly

from conformance.runner import run
from conformance.scene import load_scene, scene_names


def _mip_filters(sf) -> set[str]:
    """The mipmapped min filters (``<texel>_mipmap_<level>``) of a scene's textures."""
    return {t.min_filter for m in sf.scene.meshes if (t := getattr(m.material, "texture", None)) is not None
            and "_mipmap_" in t.min_filter}


def test_every_mip_scene_requires_the_capability_its_filter_names():
    mip = {n: _mip_filters(sf) for n in scene_names() if _mip_filters(sf := load_scene(n))}
    assert mip, "no scene uses a mipmapped filter"
    for name, filters in mip.items():
        want = {"texture.mipmap_" + f.partition("_mipmap_")[2] for f in filters}  # the level selection
        have = {c for c in load_scene(name).requires if c.startswith("texture.mipmap")}
        assert have == want, (name, filters, have)
    levels = {f.partition("_mipmap_")[2] for fs in mip.values() for f in fs}
    assert levels == {"nearest", "linear"}, levels  # both capabilities have a scene


def test_a_trilinear_only_renderer_is_judged_on_trilinear_and_na_on_nearest_mip(tmp_path):
    names = [n for n in scene_names() if _mip_filters(load_scene(n))]
    results, _ = run([load_scene(n) for n in names], ["gl_candidate:TrilinearOnly"], tmp_path, timeout=300)
    verdict = {r.scene: (r.verdict, r.message) for r in results}
    for name in names:
        one_level = any(f.endswith("_mipmap_nearest") for f in _mip_filters(load_scene(name)))
        if one_level:
            assert verdict[name] == ("n/a", "renderer lacks: texture.mipmap_nearest"), (name, verdict[name])
        else:
            assert verdict[name][0] == "pass", (name, verdict[name])
    assert {"texture_minification_trilinear", "zone_plate_trilinear"} <= {n for n, v in verdict.items()
                                                                          if v[0] == "pass"}
    assert verdict["texture_minification_nearest_mip"][0] == "n/a"
    assert "texture.mipmap_linear" in TrilinearOnly.capabilities
    assert "texture.mipmap_nearest" not in TrilinearOnly.capabilities
