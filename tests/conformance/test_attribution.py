"""conformance.judging.attribution on synthetic cases: known faults must be named, nothing else."""

from __future__ import annotations

import dataclasses

import mutants as M
import numpy as np
import pytest

from conformance import golden
from conformance.judging import attribution, conventions
from conformance.scene import load_scene, parse_scene
from oracle.pipeline import render
from oracle.scene import Frame


@pytest.fixture(scope="module")
def tri():
    sf = load_scene("triangle_coverage")
    return sf, render(sf.scene)


def _shift(frame: Frame, dx: int, dy: int, background) -> Frame:
    """The frame moved dx px right and dy px down (array axes), background filling the gap."""
    def move(a, fill):
        out = np.empty_like(a)
        out[...] = fill
        h, w = a.shape[:2]
        src = a[max(0, -dy):h - max(0, dy), max(0, -dx):w - max(0, dx)]
        out[max(0, dy):max(0, dy) + src.shape[0], max(0, dx):max(0, dx) + src.shape[1]] = src
        return out

    return Frame(color=move(frame.color, np.asarray(background, np.float32)), depth=move(frame.depth, np.inf),
                 aovs={"mask": move(frame.aovs["mask"], 0.0)})


def test_identical_frames_have_no_findings(tri):
    sf, ref = tri
    assert attribution.attribute(ref, ref, sf.scene) == []
    g, _ = golden.load_golden(sf)  # as a candidate's frame: color, depth, mask only
    assert attribution.attribute(g, ref, sf.scene) == []


@pytest.mark.parametrize("dx, dy", [(1, 0), (0, 1), (-1, -1), (2, 0)])
def test_whole_image_shift_is_coverage_with_the_shift_measured(tri, dx, dy):
    sf, ref = tri
    test = _shift(ref, dx, dy, sf.scene.background)
    fs = attribution.attribute(test, ref, sf.scene)
    assert fs and fs[0].stage == "coverage" and fs[0].hypothesis == "shift"
    assert fs[0].values["shift_x"] == dx and fs[0].values["shift_y"] == -dy  # window axes: y up
    assert fs[0].values["left_after_shift"] == 0
    assert f"{dx:+d} px in x and {-dy:+d} px in y" in fs[0].message
    assert attribution.primary_stage(fs) == "coverage"
    assert sum(f.pixels for f in fs) == int(np.count_nonzero(
        (np.abs(test.color - ref.color).max(-1) > attribution.COLOR_TOL) | ((test.aovs["mask"] >= 0.5) !=
                                                                            (ref.aovs["mask"] >= 0.5))))


def test_shift_is_found_from_color_alone_and_against_a_golden(tri):
    """A candidate may return color only; a golden reference has no AOVs: the shift still shows."""
    sf, ref = tri
    test = _shift(ref, 1, 0, sf.scene.background)
    g, _ = golden.load_golden(sf)
    assert g is not None and "face_id" not in g.aovs
    for t in (Frame(color=test.color), test):
        fs = attribution.attribute(t, g, sf.scene)
        assert fs[0].hypothesis == "shift" and fs[0].values["shift_x"] == 1


def test_half_pixel_sample_offset_is_coverage_on_edges_with_its_direction():
    sf = load_scene("triangle_coverage")
    fs = attribution.attribute(M.PixelCorner().render(sf.scene), render(sf.scene), sf.scene)
    assert [f.stage for f in fs] == ["coverage"] and fs[0].hypothesis == "sample_offset"
    assert "toward -x -y (down-left)" in fs[0].message and "the oracle rendered with that rule" in fs[0].message


@pytest.mark.parametrize("bias", [1.0, -1.0])
def test_lod_offset_is_texture_with_the_offset_estimated(bias):
    sf = load_scene("texture_minification_trilinear")
    ref = render(sf.scene)
    meshes = tuple(dataclasses.replace(m, material=dataclasses.replace(
        m.material, texture=dataclasses.replace(m.material.texture, lod_bias=m.material.texture.lod_bias + bias)))
        for m in sf.scene.meshes)
    test = render(dataclasses.replace(sf.scene, meshes=meshes))
    test = Frame(color=test.color, depth=test.depth, aovs={"mask": test.aovs["mask"]})
    fs = attribution.attribute(test, ref, sf.scene)
    assert fs[0].stage == "texture" and fs[0].hypothesis == "lod_offset"
    assert abs(fs[0].values["lod_offset"] - bias) <= 0.25
    assert ("too coarse" if bias > 0 else "too fine") in fs[0].message
    explained = sum(f.pixels for f in fs if f.stage == "texture")
    assert explained >= 0.95 * sum(f.pixels for f in fs)


def test_depth_inversion_is_depth_with_the_farthest_surface_winning():
    sf = load_scene("zbuffer_interpenetrating")
    ref = render(sf.scene)
    test = M.DepthGreater().render(sf.scene)
    fs = attribution.attribute(Frame(color=test.color, depth=test.depth, aovs={"mask": test.aovs["mask"]}),
                               ref, sf.scene)
    assert [f.stage for f in fs] == ["depth"]
    assert fs[0].hypothesis == "farthest_wins" and fs[0].values["farthest_fraction"] >= 0.99
    assert "GREATER instead of LESS" in fs[0].message


def test_specular_gate_ignored_is_shading():
    sf = parse_scene(M.PROPOSED_SCENES["blinn_phong_specular_gate"], "blinn_phong_specular_gate.toml")
    fs = attribution.attribute(M.NoSpecularGate().render(sf.scene), render(sf.scene), sf.scene)
    assert fs[0].stage == "shading" and fs[0].hypothesis == "gate_false"
    assert fs[0].values["fraction_of_differing"] == 1.0


def test_unexplained_noise_is_unattributed_with_its_numbers(tri):
    sf, ref = tri
    color = ref.color.copy()
    rows, cols = np.nonzero(ref.aovs["mask"] >= 1)
    pick = np.random.default_rng(1).choice(len(rows), 7, replace=False)
    color[rows[pick], cols[pick]] += np.float32(0.3)
    fs = attribution.attribute(Frame(color=color, depth=ref.depth, aovs={"mask": ref.aovs["mask"]}), ref, sf.scene)
    assert [f.stage for f in fs] == ["unattributed"]
    assert fs[0].pixels == 7 and fs[0].message.startswith("unattributed: 7 px")
    assert "max color error 0.3" in fs[0].message
    assert attribution.primary_stage(fs) == "unattributed"


def test_findings_serialize_and_summarize(tri):
    sf, ref = tri
    fs = attribution.attribute(_shift(ref, 1, 0, sf.scene.background), ref, sf.scene)
    j = fs[0].to_json()
    assert set(j) == {"stage", "hypothesis", "pixels", "message", "values"} and j["pixels"] == fs[0].pixels
    assert attribution.summary(fs).startswith("coverage: the whole image is shifted")
    assert attribution.stages(fs) == ["coverage"]
    assert all(f.stage in attribution.STAGES for f in fs)


def test_bad_input_raises(tri):
    sf, ref = tri
    with pytest.raises(ValueError, match="shapes differ"):
        attribution.attribute(Frame(color=ref.color[:-1]), ref, sf.scene)
    with pytest.raises(ValueError, match="must be > 0"):
        attribution.attribute(ref, ref, sf.scene, color_tol=0.0)


def test_without_reference_aovs_surface_errors_stay_unattributed_and_say_why():
    """Against a golden (no AOVs) a shading bug cannot be explained: honest, with the reason."""
    sf = load_scene("shading_phong")
    g, _ = golden.load_golden(sf)
    fs = attribution.attribute(M.FlatNormals().render(sf.scene), g, sf.scene)
    assert attribution.primary_stage(fs) == "unattributed"
    assert "the reference has no AOVs" in fs[-1].message
    live = attribution.attribute(M.FlatNormals().render(sf.scene), render(sf.scene), sf.scene)
    assert attribution.primary_stage(live) == "shading"


#: The oracle's declaration (its vertex transform is float64): the candidates below are the oracle with a variant.
ORACLE_CONV = conventions.parse({"vertex_precision": "float64"}, "oracle")


def _as_candidate(frame: Frame) -> Frame:
    """What a candidate returns: color, depth and the coverage mask, no AOVs."""
    return Frame(color=frame.color, depth=frame.depth, aovs={"mask": frame.aovs["mask"]})


#: (scene, variant of the oracle's pipeline, the stage and hypothesis attribution must name)
VARIANT_CASES = [
    ("perspective_correct_colors", {"interpolation.perspective": "divide_by_w"}, "interpolation", "divide_by_w"),
    ("barycentric_colors", {"interpolation.perspective": "permuted"}, "interpolation", "permuted"),
    ("sphere_blinn_phong", {"shading.specular": "unnormalized_half"}, "shading", "unnormalized_half"),
    ("sphere_blinn_phong", {"shading.diffuse": "unclamped"}, "shading", "unclamped_lambert"),
    ("blinn_phong_specular_exponents", {"shading.exponent": "clamped"}, "shading", "exponent_clamped"),
    ("shadow_directional_map", {"lights.incident": "reversed_directional"}, "shading", "reversed_light"),
    ("envmap_cube_reflection", {"environment.cube": "mirrored_face"}, "environment", "cube_face_mirrored"),
    ("envmap_latlong", {"environment.latlong": "azimuth_shift"}, "environment", "latlong_azimuth"),
    ("texture_minification_trilinear", {"texturing.pyramid": "decimation"}, "texture", "mip_decimation"),
    ("texture_magnification_nearest", {"texturing.coords": "half_texel"}, "texture", "half_texel"),
    ("shadow_directional_exact", {"shadows.ray_offset": "none"}, "shadow", "shadow_ray_no_offset"),
    ("shadow_spot_map", {"shadows.light_matrix": "fov_halved"}, "shadow", "shadow_fov_halved"),
    ("sphere_blinn_phong", {"output.encoding": "srgb"}, "output", "srgb"),
    ("sphere_blinn_phong", {"output.encoding": "gamma"}, "output", "gamma"),
    ("near_plane_crossing", {"interpolation.clipped": "reversed"}, "interpolation", "clip_reversed"),
    ("multiple_lights", {"lights.count": "missing:1"}, "shading", "light_missing"),
    ("shading_gouraud", {"shading.frequency": "phong"}, "shading", "frequency_phong"),
    ("shading_flat", {"shading.frequency": "phong"}, "shading", "frequency_phong"),
    ("sphere_blinn_phong", {"shading.exponent": "offset:1"}, "shading", "exponent_offset"),
]


@pytest.mark.parametrize("name, variant, stage, hypothesis", VARIANT_CASES,
                         ids=[f"{c[0]}-{next(iter(c[1].values()))}" for c in VARIANT_CASES])
def test_a_renderer_differing_by_one_variant_is_attributed_to_that_variant(name, variant, stage, hypothesis):
    """The oracle with one stage's formula changed, judged as a candidate (no AOVs): the cause
    is named exactly, and it explains nearly all of the difference."""
    sf = load_scene(name)
    fs = attribution.attribute(_as_candidate(render(sf.scene, variant=variant)), render(sf.scene), sf.scene,
                               conv=ORACLE_CONV)
    assert fs and fs[0].stage == stage and fs[0].hypothesis == hypothesis, attribution.summary(fs)
    assert attribution.primary_stage(fs) == stage
    assert fs[0].pixels >= 0.9 * sum(f.pixels for f in fs)


def test_a_difference_below_the_default_tolerance_is_still_explained():
    """8-bit output differs by at most 1/510 (under the 0.01 default): attribution lowers its
    tolerance instead of reporting nothing, and names the quantization."""
    sf = load_scene("sphere_blinn_phong")
    ref = render(sf.scene)
    test = _as_candidate(render(sf.scene, variant={"output.quantize": "unorm8"}))
    assert np.abs(test.color - ref.color).max() < attribution.COLOR_TOL
    assert attribution.attribute(test, ref, sf.scene, color_tol=attribution.COLOR_TOL) == []  # as fixed before
    fs = attribution.attribute(test, ref, sf.scene, conv=ORACLE_CONV)
    assert [f.hypothesis for f in fs] == ["unorm8"] and fs[0].stage == "output"
    assert "below attribution's default tolerance" in fs[0].message and fs[0].values["color_tol"] < 1e-3


def _slanted_intersection_msaa4():
    """Two quads filling the image and crossing along a slanted line, under msaa4."""
    from oracle import scene as S
    from oracle.primitives import quad

    p, f, _ = quad(2.0, 2.0)
    cam = S.Camera(eye=[0, 0, 2], target=[0, 0, 0], up=[0, 1, 0], kind="orthographic", ortho_height=2.0,
                   near=0.5, far=10)
    tilted = p * [1, 1, 0] + np.c_[np.zeros(4), np.zeros(4), 0.3 * p[:, 0] + 0.1 * p[:, 1]]
    a = S.Mesh("a", tilted, f, S.Material(kind="unlit", color=[1.0, 0.0, 0.0]))
    b = S.Mesh("b", p * [1, 1, 0], f, S.Material(kind="unlit", color=[0.0, 1.0, 0.0]))
    return S.Scene("x", 32, 32, cam, (a, b), samples="msaa4")


RASTER_CASES = [
    ("transform_composition_2d", {"raster.fill_rule": "top_right"}, "coverage", "fill_rule_top_right"),
    ("jaggies_msaa4", {"raster.sample_positions": "mirrored"}, "coverage", "samples_mirrored"),
    ("jaggies_msaa4", {"resolve.average": "gamma"}, "coverage", "gamma_resolve"),
    ("jaggies_ssaa4", {"resolve.average": "gamma"}, "coverage", "gamma_resolve"),
    ("slanted", {"depth.msaa_position": "pixel_center"}, "depth", "depth_at_pixel_center"),
]


@pytest.mark.parametrize("name, variant, stage, hypothesis", RASTER_CASES,
                         ids=[f"{c[0]}-{next(iter(c[1].values()))}" for c in RASTER_CASES])
def test_a_fill_rule_sample_pattern_or_resolve_variant_is_named(name, variant, stage, hypothesis):
    """Not "edges inclusive" nor "antialiasing differs": the rule the frame was drawn with."""
    sc = _slanted_intersection_msaa4() if name == "slanted" else load_scene(name).scene
    fs = attribution.attribute(_as_candidate(render(sc, variant=variant)), render(sc), sc, conv=ORACLE_CONV)
    assert [(f.stage, f.hypothesis) for f in fs] == [(stage, hypothesis)], attribution.summary(fs)


def test_two_differences_at_once_are_named_together():
    """Phong's lobe and no distance falloff at once: neither alone explains a pixel (the
    falloff changes every lit one); the second pass renders the best single variant with
    each other one and names the pair."""
    sf = load_scene("sphere_blinn_phong")
    variant = {"shading.specular": "phong", "lights.incident": "falloff:0"}
    fs = attribution.attribute(_as_candidate(render(sf.scene, variant=variant)), render(sf.scene), sf.scene,
                               conv=ORACLE_CONV)
    assert [(f.stage, f.hypothesis) for f in fs] == [("shading", "falloff=0+phong_reflection")], \
        attribution.summary(fs)
    assert "two differences at once" in fs[0].message


def test_a_bicubic_kernel_off_by_less_than_the_default_tolerance_is_named():
    """Keys' a = -0.75 instead of -0.5 changes texture_magnification_bicubic by at most 0.0073,
    under the 0.01 default: a check with a 0.001 bar fails it, and attribution names the kernel."""
    sf = load_scene("texture_magnification_bicubic")
    ref = render(sf.scene)
    test = _as_candidate(render(sf.scene, variant={"texturing.bicubic": "a:-0.75"}))
    assert 0.001 < np.abs(test.color - ref.color).max() < attribution.COLOR_TOL
    fs = attribution.attribute(test, ref, sf.scene)
    assert [(f.stage, f.hypothesis) for f in fs] == [("texture", "bicubic_a")], attribution.summary(fs)
    assert "a = -0.75" in fs[0].message


def _float32_positions(sc):
    """The scene with its world-space vertex positions rounded to float32 (a renderer that
    stores vertices in float32 after the model transform)."""
    meshes = []
    for m in sc.meshes:
        p = np.c_[m.positions, np.ones(len(m.positions))] @ m.model.T
        meshes.append(dataclasses.replace(m, positions=p[:, :3].astype(np.float32).astype(np.float64),
                                          model=np.eye(4)))
    return dataclasses.replace(sc, meshes=tuple(meshes))


def test_float32_far_from_the_origin_gets_no_cause():
    """At 1e6 float32 cannot place the cube's vertices to within 0.5 px (precision.ambiguity
    says so): coverage, depth and colors move by rounding alone, so no fill rule, shared
    edge, depth test or other stage is claimed; every pixel is unattributed, with the bound."""
    sc = load_scene("far_from_origin").scene
    ref = render(sc)
    fs = attribution.attribute(_as_candidate(render(_float32_positions(sc))), ref, sc)
    assert fs and all(f.stage == "unattributed" for f in fs), attribution.summary(fs)
    assert fs[0].hypothesis == "vertex_precision" and "float32 vertex precision" in fs[0].message
    text = " ".join(f.message for f in fs)
    assert "top-left" not in text and "fill rule" not in text.replace("fill rules", "")
    # declared float64, the same frame is a real geometry difference
    fs64 = attribution.attribute(_as_candidate(render(_float32_positions(sc))), ref, sc, conv=ORACLE_CONV)
    assert attribution.primary_stage(fs64) != "unattributed"


def test_a_shared_edge_claim_needs_a_sample_on_the_edge():
    """Ownership of a shared edge is claimed only where another fill rule changes the face id
    (a sample exactly on the edge): a frame showing the neighbouring triangle one pixel off
    the edge, by a shift of half the triangle pair, gets no top-left claim."""
    sf = load_scene("transform_composition_2d")
    ref = render(sf.scene)
    rule = render(sf.scene, variant={"raster.fill_rule": "top_right"})
    on_edge = rule.aovs["face_id"] != ref.aovs["face_id"]
    assert on_edge.any()
    color = np.array(ref.color, copy=True)
    fid = ref.aovs["face_id"]
    # pixels next to a shared edge but not on it, painted with the neighbour's color
    nb = np.zeros_like(on_edge)
    nb[1:, :] |= (fid[1:, :] != fid[:-1, :]) & (fid[:-1, :] >= 0) & (fid[1:, :] >= 0)
    nb &= ~on_edge
    rows, cols = np.nonzero(nb)
    color[rows, cols] = ref.color[rows - 1, cols]
    fs = attribution.attribute(Frame(color=color, depth=ref.depth, aovs={"mask": ref.aovs["mask"]}), ref, sf.scene,
                               conv=ORACLE_CONV)
    assert not any(f.hypothesis == "shared_edge_owner" for f in fs), attribution.summary(fs)


def test_two_differences_at_once_are_both_named():
    """sRGB-encoded output and Phong's lobe together: the encoding explains most pixels, and
    the second pass names Phong's lobe on the highlight (the residual of the encoding)."""
    sf = load_scene("sphere_blinn_phong")
    both = {"shading.specular": "phong", "output.encoding": "srgb"}
    fs = attribution.attribute(_as_candidate(render(sf.scene, variant=both)), render(sf.scene), sf.scene,
                               conv=ORACLE_CONV)
    assert [f.stage for f in fs] == ["output", "shading"], attribution.summary(fs)
    assert fs[1].hypothesis == "srgb+phong_reflection" and "two differences at once" in fs[1].message


def test_the_tolerance_comes_from_the_failing_check():
    """A check with a 0.001 bar caught a difference of at most 0.0024 (an exponent off by one):
    attribution works at that bar, not at its 0.01 default, and names the cause."""
    assert attribution.check_tolerance({"max_abs": 0.008}, {"max_abs": {"max": 0.001}}) == 0.001
    assert attribution.check_tolerance({"max_abs": 0.0005}, {"max_abs": {"max": 0.001}}) is None  # passed
    assert attribution.check_tolerance({"ssim": 0.9}, {"ssim": {"min": 0.99, "max": None}}) is None
    assert attribution.check_tolerance({"max_abs": 1.0}, {"max_abs": {"max": 0.05}}) is None  # the default is tighter
    sf = load_scene("sphere_blinn_phong")
    ref = render(sf.scene)
    test = _as_candidate(render(sf.scene, variant={"shading.exponent": "offset:1"}))
    d = float(np.abs(test.color - ref.color).max())
    assert 0.001 < d < attribution.COLOR_TOL
    tol = attribution.check_tolerance({"max_abs": d}, {"max_abs": {"max": 0.001}})
    fs = attribution.attribute(test, ref, sf.scene, color_tol=tol, conv=ORACLE_CONV)
    assert fs[0].hypothesis == "exponent_offset" and attribution.primary_stage(fs) == "shading"
    assert fs[0].pixels == int(np.count_nonzero(np.abs(test.color - ref.color).max(axis=-1) > 0.001))


def test_the_real_renderers_known_failure_gets_no_false_claim(tmp_path):
    """far_from_origin fails pyrender, Mitsuba and pygfx by design (float32 vertices at 1e6,
    docs/RENDERERS.md): run through the runner, each one's attribution claims no stage
    (a fill rule, a shared edge, a depth test were claimed before); every differing pixel
    is unattributed, the float32 bound given."""
    import io

    from conformance import runner
    from conformance.scene import select_scenes

    res, _ = runner.run(select_scenes(["far_from_origin"]), ["pyrender", "mitsuba", "pygfx"], tmp_path, jobs=1,
                        progress_stream=io.StringIO())
    assert len(res) == 3
    for r in res:
        assert r.verdict == "fail", (r.renderer, r.verdict, r.message)
        assert r.stages == ["unattributed"], (r.renderer, r.message)
        assert "float32 vertex precision" in r.message and "top-left" not in r.message
