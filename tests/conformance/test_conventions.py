"""Declared conventions and precision (conformance.judging.conventions, .precision).

The facts the tests rest on come from outside the code under test: D3D11 3.4.2.1's
top-left rule and Vulkan's standard sample locations stated for a framebuffer's own rows
(hand-worked pixel sets below), the float32 value of triangle_coverage's vertex computed
with NumPy's float32 arithmetic, the sRGB and unorm conversions' closed forms, and an
independent float32 GL-convention rasterizer (``gl_candidate.GLWindowRaster``).
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from gl_candidate import (
    FormatOracle,
    GLWindowRaster,
    Unorm8Oracle,
    Unorm8PhongReflection,
    Unorm8Undeclared,
)

from conformance import cli, report
from conformance.judging import conventions as C
from conformance.judging import precision as P
from conformance.judging.judge import judge, reference, reference_for
from conformance.runner import run
from conformance.scene import load_scene, parse_scene
from oracle.pipeline import render

MSAA4 = ["jaggies_msaa4", "siemens_star_msaa4", "slivers_msaa4", "sphere_msaa4", "zbuffer_interpenetrating_msaa4"]
BOTTOM_LEFT = C.parse({"origin": "bottom-left"})


def _ortho_scene(positions, samples="point", size=8):
    """An orthographic 1-unit-per-pixel view of one unlit quad (screen x = X + size/2, y = Y + size/2)."""
    text = f"""topic = "t"
requires = ["coverage", "unlit", "orthographic"]
[image]
width = {size}
height = {size}
samples = "{samples}"
[camera]
type = "orthographic"
eye = [0, 0, 1]
target = [0, 0, 0]
ortho_height = {size}
[materials.m]
type = "unlit"
color = [1, 1, 1]
[[meshes]]
name = "quad"
primitive = "triangles"
material = "m"
positions = {json.dumps(positions)}
indices = [[0, 1, 2], [0, 2, 3]]
"""
    return parse_scene(text, name="quad")


# --------------------------------------------------------------------------- declarations
@pytest.mark.parametrize("raw, words", [
    ({"orign": "top-left"}, ["'orign'", "origin, sample_positions, color_format, vertex_precision, subpixel_bits"]),
    ({"origin": "lower-left"}, ["conventions.origin", "'top-left', 'bottom-left'"]),
    ({"color_format": "rgba8"}, ["conventions.color_format", "'float32', 'float16', 'unorm8', 'srgb8'"]),
    ({"vertex_precision": "half"}, ["conventions.vertex_precision", "'float32', 'float64'"]),
    ({"subpixel_bits": 0}, ["conventions.subpixel_bits", "1..16"]),
    ({"sample_positions": {"3": []}}, ["sample count '3'", "1, 2, 4, 8, 16"]),
    ({"sample_positions": {"4": [[0.5, 0.5]]}}, ["sample_positions[4]", "4 [x, y] positions"]),
    ({"sample_positions": {"4": [[0.5, 1.0]] * 4}}, ["sample_positions[4][0]", "0 <= x, y < 1"]),
    ({"sample_positions": {"2": [[0.3, 0.3], [0.7, 0.7]]}}, ["not on the grid of 8 subpixel bits"]),
    ("bottom-left", ["conventions must be an object"]),
])
def test_a_bad_declaration_names_the_key_and_the_accepted_values(raw, words):
    with pytest.raises(C.ConventionsError) as e:
        C.parse(raw, "renderer 'x'")
    for w in words:
        assert w in str(e.value)


def test_defaults_are_the_pinned_ones():
    d = C.parse(None)
    assert (d.origin, d.color_format, d.vertex_precision, d.subpixel_bits) == ("top-left", "float32", "float32", 8)
    assert d.positions(4) == ((0.375, 0.125), (0.875, 0.375), (0.125, 0.625), (0.625, 0.875))  # Vulkan Table 43
    assert C.parse({"sample_positions": "standard"}).to_json()["sample_positions"] == "standard"


def test_an_unknown_key_exits_2_at_start_up(tmp_path, capsys):
    rc = cli.main(["run", "--renderer", "gl_candidate:BadKey", "--scene", "triangle_coverage",
                   "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert rc == 2
    assert "unknown conventions key 'orign'" in err and "accepted keys: origin" in err
    assert "Traceback" not in err
    assert not (tmp_path / "out" / "results.jsonl").exists() or not (tmp_path / "out" / "results.jsonl").read_text()


def test_a_command_handshake_declares_conventions_and_a_bad_value_exits_2(tmp_path, capsys):
    prog = tmp_path / "cand.py"
    prog.write_text("import json, sys\nprint(json.dumps({'capabilities': ['coverage'], "
                    "'conventions': {'color_format': 'rgb565'}}))\n")
    rc = cli.main(["run", "--renderer", f"cmd:{sys.executable} {prog}", "--scene", "triangle_coverage",
                   "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert rc == 2 and "conventions.color_format = 'rgb565'" in err and "'unorm8'" in err


def test_a_bad_declaration_stops_an_executor_run_and_the_pytest_plugin(tmp_path):
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(1) as ex, pytest.raises(C.ConventionsError, match="orign"):
        run([load_scene("triangle_coverage")], ["gl_candidate:BadKey"], tmp_path / "ex", executor=ex)
    proj = tmp_path / "proj"
    proj.mkdir()
    (proj / "pytest.ini").write_text("[pytest]\n")
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTEST_", "GFX_ORACLE_"))}
    env["PYTHONPATH"] = os.pathsep.join([str(Path(__file__).parent), env.get("PYTHONPATH", "")])
    p = subprocess.run([sys.executable, "-m", "pytest", "-p", "conformance.pytest_plugin", "-p", "no:cacheprovider",
                        "--gfx-renderer=gl_candidate:BadKey", "--gfx-scene=triangle_coverage"],
                       cwd=proj, env=env, capture_output=True, text=True, timeout=300)
    assert p.returncode == 2, p.stdout[-2000:] + p.stderr[-2000:]
    assert "unknown conventions key 'orign'" in p.stdout + p.stderr


# --------------------------------------------------------------------------- origin
def test_bottom_left_origin_mirrors_the_fill_rule():
    """A 4 x 3 px rectangle whose edges all pass through pixel centers (screen x 1.5..5.5,
    y 2.5..5.5). D3D11 3.4.2.1 keeps the samples on a top or left edge. In image terms
    (origin top-left) the top edge is at screen y 5.5: pixel rows y = 3, 4, 5, image rows
    2, 3, 4. A renderer whose row 0 is at the bottom calls the edge at y = 2.5 its top:
    y = 2, 3, 4, image rows 3, 4, 5. Columns x = 1..4 (the left edge x = 1.5) either way."""
    sf = _ortho_scene([[-2.5, -1.5, 0], [1.5, -1.5, 0], [1.5, 1.5, 0], [-2.5, 1.5, 0]])
    top = render(sf.scene).aovs["mask"] > 0
    bottom, notes = C.render_reference(sf.scene, BOTTOM_LEFT)
    assert notes == ["origin bottom-left: fill rule and sample pattern mirrored in y"]
    rows = lambda m: sorted(set(np.nonzero(m)[0]))  # noqa: E731
    cols = lambda m: sorted(set(np.nonzero(m)[1]))  # noqa: E731
    assert rows(top) == [2, 3, 4] and cols(top) == [1, 2, 3, 4]
    assert rows(bottom.aovs["mask"] > 0) == [3, 4, 5] and cols(bottom.aovs["mask"] > 0) == [1, 2, 3, 4]
    gl = GLWindowRaster().render(sf.scene)  # the independent rasterizer lands on the same pixels
    assert np.array_equal(gl.aovs["mask"] > 0, bottom.aovs["mask"] > 0)


def test_bottom_left_origin_mirrors_the_sample_pattern():
    """The rectangle x in [0, 0.5], top quarter of the image's top-left pixel. Standard 4x
    positions from the pixel's upper-left corner: (0.375, 0.125) is inside, 1 of 4. The
    same numbers from the lower-left corner (GL's GL_SAMPLE_POSITION): none has x < 0.5
    and y > 0.75, so 0 of 4."""
    sf = _ortho_scene([[-4, 3.75, 0], [-3.5, 3.75, 0], [-3.5, 4, 0], [-4, 4, 0]], samples="msaa4")
    assert render(sf.scene).aovs["mask"][0, 0] == 0.25
    bottom, _ = C.render_reference(sf.scene, BOTTOM_LEFT)
    assert bottom.aovs["mask"].sum() == 0
    assert GLWindowRaster().render(sf.scene).aovs["mask"].sum() == 0


def test_declared_sample_positions_are_rendered():
    """A renderer whose 4 samples all sit at (0.125, 0.125) of the pixel from the upper-left
    (a made-up pattern) covers the top-left pixel fully with the rectangle above."""
    sf = _ortho_scene([[-4, 3.75, 0], [-3.5, 3.75, 0], [-3.5, 4, 0], [-4, 4, 0]], samples="msaa4")
    conv = C.parse({"sample_positions": {"4": [[0.125, 0.125]] * 4}})
    ref, notes = C.render_reference(sf.scene, conv)
    assert notes == ["the declared 4 sample positions"] and ref.aovs["mask"][0, 0] == 1.0


# --------------------------------------------------------------------------- precision
def test_triangle_coverage_vertex_is_a_float32_tie():
    """The vertex (-0.13, 0.77, 0) of triangle_coverage: y = 27309.4994 subpixels in float64
    and exactly 27309.5 with the MVP matrix and arithmetic in float32 (NumPy)."""
    s = load_scene("triangle_coverage").scene
    m = s.meshes[0]
    mvp = s.camera.projection(s.aspect) @ s.camera.view() @ m.model
    p = np.array([-0.13, 0.77, 0.0, 1.0])
    c64 = mvp @ p
    c32 = mvp.astype(np.float32) @ p.astype(np.float32)
    y64 = (c64[1] / c64[3] * 64 + 64) * 256
    y32 = (np.float32(64) * (c32[1] / c32[3]) + np.float32(64)) * 256
    assert abs(y64 - 27309.4994) < 1e-4 and y32 == np.float32(27309.5)
    a32 = P.ambiguity(s, C.parse({"vertex_precision": "float32"}))
    a64 = P.ambiguity(s, C.parse({"vertex_precision": "float64"}))
    assert a32.samples == 1 and int(a32.pixels.sum()) == 1
    assert a64.samples == 0
    # the ambiguous pixel is on the edges through that vertex (vertex 2 at x 56.8, y 106.7 px)
    r, c = np.argwhere(a32.pixels)[0]
    assert 128 - 1 - r > 40 and 20 < c < 110


def test_the_float32_bound_holds_for_float32_arithmetic():
    """Every vertex of a few scenes, transformed three ways in float32 (one MVP matrix;
    model, view, projection one after another; float32 matrices multiplied in float32),
    lands within the bound of the float64 position."""
    for name in ["triangle_coverage", "sphere_msaa4", "cube_depth", "siemens_star_msaa4"]:
        s = load_scene(name).scene
        wt = P.window_triangles(s, "float32")
        f = np.float32
        view, proj = s.camera.view(), s.camera.projection(s.aspect)
        got = []
        for mesh in s.meshes:
            p = np.c_[mesh.positions, np.ones(len(mesh.positions))].astype(f)
            ways = [p @ (proj @ view @ mesh.model).astype(f).T,
                    ((p @ mesh.model.astype(f).T) @ view.astype(f).T) @ proj.astype(f).T,
                    p @ (proj.astype(f) @ view.astype(f) @ mesh.model.astype(f)).T]
            for clip in ways:
                ndc = clip[:, :2] / clip[:, 3:]
                win = ndc * f(np.array([s.width / 2, s.height / 2])) + f(np.array([s.width / 2, s.height / 2]))
                got.append(win[mesh.indices].astype(np.float64))
        n = len(got) // len(s.meshes)
        for k in range(n):
            screen = np.concatenate([got[i * n + k] for i in range(len(s.meshes))])
            assert np.all(np.abs(screen - wt.screen) <= wt.bound), name


def test_a_triangle_beyond_the_precision_is_judged_exactly():
    a = P.ambiguity(load_scene("far_from_origin").scene, C.DEFAULT)
    assert a.beyond == 12 and a.samples == 0 and "beyond the declared precision" in a.describe()


# --------------------------------------------------------------------------- a GL renderer
def test_a_gl_convention_renderer_passes_coverage_without_flipping(tmp_path):
    scenes = [load_scene(n) for n in ["triangle_coverage", *MSAA4]]
    specs = ["gl_candidate:GLWindowRaster", "gl_candidate:GLWindowRasterUndeclared"]
    results, meta = run(scenes, specs, tmp_path, timeout=120)
    res = {(r.scene, r.renderer): r for r in results}
    gl, undeclared = specs
    assert meta["renderers"][gl]["conventions"]["origin"] == "bottom-left"
    assert meta["renderers"][undeclared]["conventions"]["declared"] == []
    assert json.loads((tmp_path / "run.json").read_text())["renderers"][gl]["conventions"]["origin"] == "bottom-left"
    report.build(tmp_path)
    html = (tmp_path / "index.html").read_text()
    assert "origin bottom-left, sample positions declared for 4 samples" in html
    assert "defaults, nothing declared" in html
    for sf in scenes:
        r = res[(sf.name, gl)]
        assert r.verdict == "pass", (sf.name, r.message)
        assert r.metrics["coverage_diff_px"] == 0  # jaggies_msaa4 checks it through max_abs 1e-6
        # point sampling at pixel centers: the mirrored rule changes no pixel of triangle_coverage
        want = "golden (equal to the render for origin" if sf.name == "triangle_coverage" else "live oracle render ("
        assert r.reference.startswith(want), r.reference
    assert res[("triangle_coverage", gl)].metrics["coverage_either_way_px"] == 1
    # the same frames judged as if they were rasterized in image terms: the mirrored
    # pattern and rule fail every msaa4 coverage check, the tie fails triangle_coverage
    for name in ["jaggies_msaa4", "siemens_star_msaa4", "slivers_msaa4", "zbuffer_interpenetrating_msaa4"]:
        r = res[(name, undeclared)]
        assert r.verdict == "fail" and r.metrics["coverage_diff_px"] > 0, name
    assert res[("sphere_msaa4", undeclared)].metrics["coverage_diff_px"] > 0
    assert res[("triangle_coverage", undeclared)].verdict == "pass"  # float32 by default: the tie is allowed
    _the_report_compares_with_the_reference_judged_against(tmp_path, res, gl, undeclared)


def _report_mask(out: Path, scene: str, spec: str) -> tuple[tuple[int, int, int], int]:
    """(missing, unexpected, edge) in the coverage mask caption of a pair's section of the
    scene page, and the number of that mask image's pixels in the dEQP error colors
    (yellow edge, blue unexpected, red missing)."""
    import re

    from PIL import Image

    from conformance.report import slug

    page = (out / "scenes" / f"{scene}.html").read_text()
    section = page.split(f'id="r-{slug(spec)}"')[1].split("</section>")[0]
    m = re.search(r"coverage vs [a-z ]+: (\d+) missing, (\d+) unexpected, (\d+) edge", section)
    img = np.asarray(Image.open(out / "images" / scene / f"{slug(spec)}_mask.png").convert("RGB")).reshape(-1, 3)
    bad = [(255, 255, 0), (0, 0, 255), (255, 0, 0)]
    return tuple(int(x) for x in m.groups()), int(sum(np.all(img == c, axis=1).sum() for c in bad))


def _the_report_compares_with_the_reference_judged_against(out: Path, res: dict, gl: str, undeclared: str) -> None:
    """A bottom-left renderer's msaa4 pairs were judged against a live mirrored reference:
    the runner saved it beside the frame, and the report's images compare with it (no
    differing pixel), while the same frames against the golden differ on the edges."""
    from conformance import golden
    from conformance.judging import metrics

    for name in MSAA4:
        r = res[(name, gl)]
        # beside the renderer's own frame, named as it is: frames/<scene>/<renderer>.reference.npz
        assert r.reference_frame.startswith(f"frames/{name}/") and r.reference_frame.endswith(".reference.npz")
        own = out / r.reference_frame.removesuffix(".reference.npz")
        assert (out / r.reference_frame).is_file() and own.with_name(own.name + ".npz").is_file()
        assert not res[(name, undeclared)].reference_frame  # judged against the golden
        counts, px = _report_mask(out, name, gl)
        assert counts == (0, 0, 0) and px == 0, (name, counts, px)
        frame = golden.read_frame(own.with_name(own.name + ".npz"))
        g = golden.read_frame(out / "frames" / name / "golden.npz")
        partial = (g.aovs["mask"] > 0) & (g.aovs["mask"] < 1)
        cc = metrics.coverage_compare(metrics.coverage(frame), metrics.coverage(g), partial)
        assert cc.missing + cc.unexpected + cc.edge_tolerated > 0, name  # what the golden would have shown
        counts, px = _report_mask(out, name, undeclared)  # the same rasterizer, compared with the golden
        assert sum(counts) > 0 and px > 0, (name, counts)
    page = (out / "scenes" / "jaggies_msaa4.html").read_text()
    assert "judged against: live oracle render (origin bottom-left" in page
    assert "judged against: golden" in page  # the undeclared renderer's row


def test_declaring_float64_makes_the_float32_tie_a_failure():
    sf = load_scene("triangle_coverage")
    frame = GLWindowRaster().render(sf.scene)
    g = reference(sf)
    for declared, verdict in [({"origin": "bottom-left"}, "pass"),
                              ({"origin": "bottom-left", "vertex_precision": "float64"}, "fail")]:
        conv = C.parse(declared)
        ref = reference_for(sf, g, conv)
        v, m, th, msg = judge(sf, "gl-window", frame, ref[0], conv)
        assert v == verdict, msg
    assert m["coverage_diff_px"] == 1 and m["max_abs"] > 0.5


# --------------------------------------------------------------------------- an 8-bit renderer
UNORM8_SCENES = ["sphere_blinn_phong", "texture_magnification_bilinear", "barycentric_colors", "shading_gouraud",
                 "triangle_coverage"]


@pytest.mark.parametrize("name", UNORM8_SCENES)
def test_an_unorm8_renderer_is_judged_on_real_differences(name):
    sf = load_scene(name)
    g = reference(sf)
    conv = C.parse(Unorm8Oracle.conventions)
    frame = Unorm8Oracle().render(sf.scene)
    v, m, th, msg = judge(sf, "unorm8-oracle", frame, g[0], conv)
    assert v == "pass", msg
    widened = [k for k, t in th.items() if "0.5/255" in t["source"]]
    assert widened, th
    v0, _, _, msg0 = judge(sf, "unorm8-undeclared", Unorm8Undeclared().render(sf.scene), g[0], C.DEFAULT)
    assert v0 == "fail", f"{name}: quantization alone should fail float32 thresholds"
    if name == "sphere_blinn_phong":
        vb, _, _, msgb = judge(sf, "unorm8-phong", Unorm8PhongReflection().render(sf.scene), g[0], conv)
        assert vb == "fail", "a real bug under unorm8 must still fail"


@pytest.mark.parametrize("fmt", ["srgb8", "float16"])
def test_srgb8_and_float16_renderers_pass_where_only_rounding_differs(fmt):
    undeclared = []
    for name in ["sphere_blinn_phong", "barycentric_colors", "triangle_coverage"]:
        sf = load_scene(name)
        g = reference(sf)
        r = FormatOracle(fmt)
        frame = r.render(sf.scene)
        v, m, th, msg = judge(sf, f"{fmt}-oracle", frame, g[0], C.parse(r.conventions))
        assert v == "pass", (name, msg)
        undeclared.append(judge(sf, f"{fmt}-undeclared", frame, g[0], C.DEFAULT)[0])
    assert "fail" in undeclared, fmt  # the rounding alone fails float32 thresholds somewhere


def test_color_steps_have_their_closed_forms():
    q, src = P.color_step("unorm8", np.ones((2, 2, 3)))
    assert q == 0.5 / 255 and "0.5/255" in src
    # sRGB at 1.0: 1 - decode(1 - 0.5/255); first order 2.4 / 1.055 * 0.5 / 255 = 0.00446
    q, _ = P.color_step("srgb8", np.ones((2, 2, 3)))
    assert abs(q - 0.5 / 255 * 2.4 / 1.055) < 0.01 * q
    q, _ = P.color_step("float16", np.full((2, 2, 3), 0.9))
    assert q == 2.0**-12  # half an ulp in [0.5, 1)
    rng = np.random.default_rng(3)
    c = rng.uniform(0, 1, (64, 64, 3))
    for fmt in ("unorm8", "srgb8", "float16"):
        step, _ = P.color_step(fmt, c)
        assert np.abs(P.quantize(c, fmt) - c).max() <= step * (1 + 1e-9), fmt
    assert P.color_step("float32", c)[0] == 0.0


def test_float64_declared_keeps_exact_scenes_exact():
    sf = load_scene("triangle_coverage")
    g = reference(sf)
    conv = C.parse({"vertex_precision": "float64"})
    v, m, th, _ = judge(sf, "oracle", render(sf.scene), g[0], conv)
    assert v == "pass" and th["max_abs"]["max"] == 1e-6 and th["coverage_diff_px"]["max"] == 0
    assert m["coverage_either_way_px"] == 0


def test_a_scene_file_cannot_carry_a_renderers_own_sample_positions():
    from scene_text import minimal_scene

    from conformance.scene import SceneError

    text = minimal_scene(16).replace("height = 16", 'height = 16\nsamples = "msaa1(0.5 0.5)"')
    with pytest.raises(SceneError, match=r"field 'image.samples'.*msaaN or ssaaK.*declared by the renderer"):
        parse_scene(text)


def test_the_texture_band_of_a_bottom_left_renderer_is_its_references():
    """A textured rectangle on a 16 x 16 px image whose horizontal edges pass through pixel
    centers (screen x 6..10, y 6.5..9.5), point sampled. By D3D11 3.4.2.1 a renderer of
    origin bottom-left covers window rows y = 6, 7, 8 (its top edge is y = 6.5), image rows
    9, 8, 7; one of origin top-left rows 6, 7, 8 (the reasoning of
    test_bottom_left_origin_mirrors_the_fill_rule); columns 6..9. The
    texture band of the bottom-left renderer checks its 3 x 4 = 12 pixels, the row that
    only it covers included: a wrong texel there (black, below the texture's darkest
    value 0.1) is outside on exactly that row's 4 pixels. The band of the unmirrored scene
    would not check that row (the oracle leaves it empty): 8 pixels, and the wrong row unseen."""
    text = """topic = "t"
requires = ["coverage", "unlit", "orthographic", "texture.nearest"]
[image]
width = 16
height = 16
samples = "point"
[camera]
type = "orthographic"
eye = [0.0, 0.0, 2.0]
target = [0.0, 0.0, 0.0]
ortho_height = 16.0
near = 0.5
far = 10.0
[textures.ramp]
procedural = "uv_gradient"
width = 4
height = 4
checks = 4
color0 = [1.0, 1.0, 1.0]
color1 = [0.1, 0.1, 0.1]
min_filter = "linear"
mag_filter = "nearest"
wrap = "clamp_to_edge"
[materials.m]
type = "unlit"
texture = "ramp"
[[meshes]]
name = "quad"
primitive = "quad"
material = "m"
width = 4.0
height = 3.0
"""
    sf = parse_scene(text, name="band_ties")
    frame, _ = C.render_reference(sf.scene, BOTTOM_LEFT)  # what a correct bottom-left renderer draws
    assert sorted(set(np.nonzero(frame.aovs["mask"] > 0)[0])) == [7, 8, 9]
    ref = reference_for(sf, (render(sf.scene), "live"), BOTTOM_LEFT)[0]
    _, m, _, _ = judge(sf, "gl", frame, ref, BOTTOM_LEFT)
    assert (m["texture_band_checked_px"], m["texture_band_outside_px"]) == (12, 0)
    wrong = frame.color.copy()
    wrong[9, 6:10] = 0.0
    bad = type(frame)(color=wrong, depth=frame.depth, aovs=dict(frame.aovs))
    _, m, _, _ = judge(sf, "gl", bad, ref, BOTTOM_LEFT)
    assert (m["texture_band_checked_px"], m["texture_band_outside_px"]) == (12, 4)
