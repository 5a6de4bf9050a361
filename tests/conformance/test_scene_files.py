"""conformance.scene: canonical scenes load; malformed files give exact, named errors."""

import textwrap

import pytest
from scene_text import minimal_scene

from conformance.scene import SceneError, load_scene, parse_scene, scene_names, select_scenes

MINIMAL = minimal_scene(16)


def test_canonical_scenes_load():
    names = scene_names()
    assert {"triangle_coverage", "cube_depth", "sphere_blinn_phong"} <= set(names)
    for n in names:
        sf = load_scene(n)
        assert sf.name == n and sf.topic and sf.checks
        for c in sf.checks:
            assert c.source.strip(), f"{n}: threshold {c.metric} has no source"


def test_minimal_scene_defaults():
    sf = parse_scene(MINIMAL, "mini.toml")
    assert sf.name == "mini" and sf.scene.samples == "point" and sf.scene.subpixel_bits == 8
    assert sf.scene.camera.fov_y == pytest.approx(0.7853981633974483)


def _err(text: str) -> str:
    with pytest.raises(SceneError) as e:
        parse_scene(textwrap.dedent(text), "bad.toml")
    return str(e.value)


@pytest.mark.parametrize("edit, expect", [
    (("[camera]", "[camera]\nfov_y_deg = 0"), "bad.toml: field 'camera.fov_y_deg': must be in (0, 180), got 0"),
    (("[camera]", "[camera]\nfov_y_deg = 180"), "field 'camera.fov_y_deg': must be in (0, 180), got 180"),
    (("[camera]", "[camera]\nnear = 0"), "field 'camera.near': must be in (0, inf), got 0"),
    (("[camera]", "[camera]\nnear = 5\nfar = 1"), "field 'camera.far': must be greater than camera.near = 5"),
    (("target = [0, 0, 0]", "target = [0, 0, 0]\nup = [0, 0, 1]"), "up must not be parallel"),
    (("width = 16", "width = 0"), "field 'image.width': must be in [1, 8192], got 0"),
    (("width = 16", "width = 100000"), "field 'image.width': must be in [1, 8192], got 100000"),
    (("width = 16", "width = 16.5"), "field 'image.width': expected an integer, got float 16.5"),
    (("[camera]", "[camera]\nfovy_deg = 30"), "field 'camera.fovy_deg': unknown field (did you mean 'fov_y_deg'?)"),
    (("topic = \"t\"", ""), "field 'topic': missing required field"),
    (("indices = [[0, 1, 2]]", "indices = [[0, 1, 3]]"), "field 'meshes[0].indices': must be in [0, 2], got [0, 3]"),
    (("[0, 1, 0]]", "[0, nan, 0]]"), "field 'meshes[0].positions[2][1]': must be finite, got nan"),
    (("[0, 1, 0]]", "[0, inf, 0]]"), "must be finite, got inf"),
    (("[0, 1, 0]]", "[0, 1e300, 0]]"), "coordinates must be within +-1e12"),
    (("material = \"m\"", "material = \"n\""), "no material named 'n'"),
    (("type = \"unlit\"", "type = \"unlitt\""), "must be one of unlit, vertex_color, blinn_phong, got 'unlitt'"),
    (("eye = [0, 0, 2]", "eye = [0, 0]"), "field 'camera.eye': expected a list of 3 numbers"),
    (("eye = [0, 0, 2]", "eye = \"here\""), "field 'camera.eye': expected a list of 3 numbers"),
    (("[image]", "[image]\nsamples = \"msaa3\""), "msaa count must be 1, 2, 4, 8 or 16"),
])
def test_bad_fields(edit, expect):
    old, new = edit
    assert old in MINIMAL
    assert expect in _err(MINIMAL.replace(old, new, 1))


def test_malformed_and_empty_files(tmp_path):
    assert "not valid TOML" in _err("topic = [")
    assert "the file is empty" in _err("")
    binary = tmp_path / "garbage.toml"
    binary.write_bytes(b"\xff\xfe\x00\x81binary")
    with pytest.raises(SceneError, match="garbage.toml: not a UTF-8 text file"):
        load_scene(binary)
    with pytest.raises(SceneError, match="cannot read"):
        load_scene(tmp_path / "missing.toml")


def test_unknown_scene_and_pattern():
    with pytest.raises(SceneError, match="unknown scene 'cube_dept' \\(did you mean 'cube_depth'\\?\\)"):
        load_scene("cube_dept")
    with pytest.raises(SceneError, match="--scene 'zzz\\*' matches no scene"):
        select_scenes(["zzz*"])
    assert [s.name for s in select_scenes(["cube_d*"])] == ["cube_depth"]


def test_implicit_expressions_are_data_not_code():
    from conformance.scene.implicit_expr import ExprError, parse

    f = parse("difference(box([0, 0, 0], [1, 1, 1]), sphere([1, 1, 1], 1))")
    import numpy as np

    assert f(np.array([[0.0, 0.0, 0.0]]))[0] < 0 and f(np.array([[0.9, 0.9, 0.9]]))[0] > 0
    for bad, msg in [("__import__('os')", "unknown function '__import__'"),
                     ("sphre([0, 0, 0], 1)", "did you mean 'sphere'"),
                     ("sphere([0, 0, 0])", "sphere takes 2 arguments, got 1"),
                     ("union(sphere([0, 0, 0], 1), 2, 3)", "union takes 2 arguments"),
                     ("sphere([0, 0, 0], 1) junk", "unexpected text"),
                     ("sphere([0, 0, 0], -1)", "r"),
                     ("", "non-empty")]:
        with pytest.raises(ExprError, match=msg.replace("(", r"\(").replace(")", r"\)").replace("[", r"\[")):
            parse(bad)


def test_implicit_mesh_errors_name_the_field():
    text = MINIMAL.replace('primitive = "triangles"', 'primitive = "implicit"\nimplicit = "sphere([0, 0, 0], 0.5)"\n'
                           'bounds = [[1, 1, 1], [0, 0, 0]]')
    assert "field 'meshes[0].bounds': expected [[xmin" in _err(text)
    far = text.replace("bounds = [[1, 1, 1], [0, 0, 0]]", "bounds = [[5, 5, 5], [6, 6, 6]]")
    assert "field 'meshes[0].implicit': no surface inside bounds" in _err(far)


def test_scene_format_reference_is_generated_from_the_schema():
    from pathlib import Path

    from conformance.scene import schema_markdown

    doc = (Path(__file__).resolve().parents[2] / "docs" / "SCENE_FORMAT.md").read_text()
    assert schema_markdown() in doc, "regenerate: python -m conformance.scene (docs/SCENE_FORMAT.md)"


def test_minimal_scene_of_the_reference_loads():
    from pathlib import Path

    doc = (Path(__file__).resolve().parents[2] / "docs" / "SCENE_FORMAT.md").read_text()
    text = doc.split("```toml\n", 1)[1].split("```", 1)[0]
    sf = parse_scene(text, "minimal.toml")
    assert sf.checks[0].metric == "coverage_diff_px"


def test_capability_vocabulary_covers_every_builtin_renderer_and_canonical_scene():
    # the vocabulary `requires` is checked against must hold what the renderers declare
    import importlib

    from conformance.renderers import BUILTIN
    from conformance.renderers.base import CAPABILITIES

    for name, spec in BUILTIN.items():
        mod, cls = spec.split(":")
        caps = set(getattr(importlib.import_module(mod), cls).capabilities)
        assert caps <= CAPABILITIES, f"{name} declares capabilities outside the vocabulary: {caps - CAPABILITIES}"
    for n in scene_names():
        assert set(load_scene(n).requires) <= CAPABILITIES, n


def test_check_metric_vocabulary_is_what_the_judge_measures():
    # every metric the judge can produce is in CHECK_METRICS, and compare() produces all of its own
    import numpy as np

    from conformance.judging.metrics import CHECK_METRICS, COMPARE_METRICS, compare
    from conformance.runner import judge
    from oracle.pipeline import render

    sf = load_scene("texture_minification_trilinear")  # textured, with a band-limited reference
    fr = render(sf.scene)
    m, _ = compare(fr, fr)
    assert set(m) == set(COMPARE_METRICS)
    _, measured, _, _ = judge(sf, "oracle", fr, fr)
    assert set(measured) <= set(CHECK_METRICS), set(measured) - set(CHECK_METRICS)
    assert {"texture_band_outside_px", "min_color"} <= set(measured)
    small = type(fr)(color=np.zeros((5, 9, 3), np.float32), depth=np.full((5, 9), np.inf, np.float32))
    assert "ssim" not in compare(small, small)[0]  # below SSIM's 7 px window: judged without it
