"""The pipeline's variants (oracle.pipeline.variants): each one changes the scene built to
show it, and matches an independent closed form where one exists; the textbook is the default."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from conformance.scene import load_scene
from oracle import scene as S
from oracle.pipeline import Variants, catalog, registry, render
from oracle.pipeline.variants import TEXTBOOK

# ------------------------------------------------------------------ registry


def test_every_slot_has_a_textbook_and_every_variant_says_what_it_models():
    reg = registry()
    assert len(reg) >= 25
    for slot, table in reg.items():
        assert TEXTBOOK in table, slot
        for v in table.values():
            assert len(v.doc) >= 20, (slot, v.name, v.doc)
    names = {(v.slot, v.name) for v in catalog()}
    for needed in [("shading.specular", "phong"), ("interpolation.perspective", "affine"),
                   ("texturing.lod", "bias"), ("raster.sample_positions", "positions"),
                   ("resolve.average", "gamma"), ("output.encoding", "srgb"), ("output.quantize", "unorm8")]:
        assert needed in names


def test_the_pipeline_doc_lists_every_variant():
    from pathlib import Path

    doc = (Path(__file__).resolve().parents[2] / "docs" / "PIPELINE.md").read_text()
    missing = [(v.slot, v.name) for v in catalog() if f"| `{v.slot}` | `{v.name}`" not in doc]
    assert not missing


@pytest.mark.parametrize("choice, match", [
    ({"shading.nope": "phong"}, "unknown; accepted: .*shading.specular"),
    ({"shading.specular": "phongg"}, "unknown name 'phongg'; accepted: textbook, phong"),
    ({"shading.specular": "phong:2"}, "takes no value"),
    ({"shading.specular": 3}, "expected 'name'"),
])
def test_bad_variant_choices_are_value_errors_naming_what_is_accepted(choice, match):
    with pytest.raises(ValueError, match=match):
        Variants(choice)


def test_variants_compare_by_value_and_textbook_choices_are_no_change():
    a = Variants({"texturing.lod": "bias:1", "shading.specular": "phong"})
    b = Variants({"shading.specular": "phong", "texturing.lod": ("bias", 1.0)})
    assert a == b and hash(a) == hash(b) and a.spec() == {"texturing.lod": "bias:1", "shading.specular": "phong"}
    assert not Variants({"shading.specular": "textbook"}) and Variants() == Variants({})
    assert Variants({"texturing.lod": "bias"}).param("texturing.lod") == 1.0  # the declared default
    with pytest.raises(ValueError, match="not both"):
        render(load_scene("triangle_coverage").scene, variants=a, variant={})


def test_the_default_render_is_the_textbook_bit_for_bit():
    for name in ("sphere_blinn_phong", "texture_minification_trilinear", "jaggies_msaa4"):
        sc = load_scene(name).scene
        ref = render(sc)
        for other in (render(sc, variants=Variants()), render(sc, variant={"shading.specular": "textbook"})):
            assert np.array_equal(ref.color, other.color) and np.array_equal(ref.depth, other.depth), name
            assert ref.passes == other.passes


# ------------------------------------------------------------------ every variant shows on a scene


def _texture(sf, **changes):
    meshes = tuple(dataclasses.replace(m, material=dataclasses.replace(
        m.material, texture=dataclasses.replace(m.material.texture, **changes)))
        if m.material.texture is not None else m for m in sf.scene.meshes)
    return dataclasses.replace(sf.scene, meshes=meshes)


def _turned_camera(sf):
    """The scene seen from the side: a view rotation that is not the identity."""
    cam = sf.scene.camera
    eye = np.asarray(cam.target) + np.array([1.0, 0.0, 0.0]) * np.linalg.norm(np.asarray(cam.eye) - cam.target)
    return dataclasses.replace(sf.scene, camera=dataclasses.replace(cam, eye=eye))


#: For each variant (slot, name): the canonical scene that shows it, or a function of it.
SHOWN_BY = {
    ("clipping.triangle", "drop"): "near_plane_crossing",
    ("clipping.triangle", "first_piece"): "near_plane_crossing",
    ("clipping.triangle", "reversed_position"): "near_plane_crossing",
    ("interpolation.clipped", "reversed"): "near_plane_crossing",
    ("raster.sample_positions", "mirrored"): "jaggies_msaa4",
    ("raster.sample_positions", "center"): "jaggies_msaa4",
    ("raster.sample_positions", "corner"): "triangle_coverage",
    ("raster.sample_positions", "offset"): "triangle_coverage",
    ("raster.sample_positions", "positions"): "jaggies_msaa4",
    ("raster.fill_rule", "inclusive"): "transform_composition_2d",
    ("raster.fill_rule", "top_right"): "shared_vertical_edge",
    ("raster.fill_rule", "bottom_left"): "shared_horizontal_edge",
    ("depth.test", "greater"): "zbuffer_interpenetrating",
    ("depth.msaa_position", "pixel_center"): "slanted_intersection_msaa4",
    ("depth.format", "float32"): "quads_999_and_999.1",
    ("depth.format", "unorm24"): "quads_999_and_999.1",
    ("depth.format", "unorm16"): "z_fighting_near_far",
    ("interpolation.perspective", "affine"): "perspective_correct_colors",
    ("interpolation.perspective", "divide_by_w"): "perspective_correct_colors",
    ("interpolation.perspective", "permuted"): "perspective_correct_colors",
    ("texturing.lod", "sum"): "texture_minification_trilinear",
    ("texturing.lod", "bias"): "texture_minification_trilinear",
    ("texturing.mip_filter", "none"): "texture_minification_trilinear",
    ("texturing.mip_filter", "nearest_mip"): "texture_minification_trilinear",
    ("texturing.mip_filter", "trilinear"): "texture_minification_nearest_mip",
    ("texturing.mag_filter", "nearest"): "texture_magnification_bilinear",
    ("texturing.mag_filter", "linear"): "texture_magnification_nearest",
    ("texturing.mag_filter", "bicubic"): "texture_magnification_bilinear",
    ("texturing.min_filter", "linear_mipmap_linear"): "texture_minification_nearest_mip",
    ("texturing.wrap", "repeat"): lambda: _texture(load_scene("texture_tiling"), wrap="clamp_to_edge"),
    ("texturing.bicubic", "a"): "texture_magnification_bicubic",
    ("texturing.coords", "v_flip"): "texture_magnification_nearest",
    ("texturing.coords", "half_texel"): "texture_magnification_nearest",
    ("texturing.pyramid", "decimation"): "texture_minification_trilinear",
    ("environment.cube", "mirrored_face"): "envmap_cube_reflection",
    ("environment.latlong", "azimuth_shift"): "envmap_latlong",
    ("environment.sphere", "world_space"): lambda: _turned_camera(load_scene("envmap_sphere_map")),
    ("shadows.bias", "none"): "shadow_directional_map",
    ("shadows.ray_offset", "none"): "shadow_directional_exact",
    ("shadows.light_matrix", "fov_halved"): "shadow_spot_map",
    ("shadows.pcf", "none"): "shadow_pcf",
    ("shadows.visibility", "lit"): "shadow_directional_map",
    ("shadows.visibility", "dark"): "shadow_directional_map",
    ("shading.specular", "phong"): "sphere_blinn_phong",
    ("shading.specular", "unnormalized_half"): "sphere_blinn_phong",
    ("shading.diffuse", "unclamped"): "sphere_blinn_phong",
    ("shading.exponent", "clamped"): "blinn_phong_specular_exponents",
    ("shading.exponent", "offset"): "blinn_phong_specular_exponents",
    ("shading.gate", "on"): "blinn_phong_specular_gate_off",
    ("shading.gate", "off"): "blinn_phong_specular_gate",
    ("shading.terms", "no_ambient"): "sphere_blinn_phong",
    ("shading.terms", "no_diffuse"): "sphere_blinn_phong",
    ("shading.terms", "no_specular"): "sphere_blinn_phong",
    ("lights.incident", "reversed_directional"): "shadow_directional_map",
    ("lights.incident", "falloff"): "light_falloff",
    ("lights.count", "first"): "multiple_lights",
    ("lights.count", "missing"): "multiple_lights",
    ("shading.frequency", "flat"): "shading_phong",
    ("shading.frequency", "gouraud"): "shading_phong",
    ("shading.frequency", "phong"): "shading_flat",
    ("shading.normals", "face"): "shading_phong",
    ("shading.normals", "unnormalized"): "shading_phong",
    ("resolve.average", "gamma"): "jaggies_msaa4",
    ("resolve.depth", "average"): "sphere_msaa4",
    ("output.encoding", "srgb"): "sphere_blinn_phong",
    ("output.encoding", "gamma"): "sphere_blinn_phong",
    ("output.quantize", "unorm8"): "sphere_blinn_phong",
}
for _f in ("nearest", "linear", "nearest_mipmap_nearest", "linear_mipmap_nearest", "nearest_mipmap_linear",
           "anisotropic", "ewa"):
    SHOWN_BY[("texturing.min_filter", _f)] = "texture_minification_trilinear"
for _w in ("clamp_to_edge", "mirrored_repeat", "clamp_to_border"):
    SHOWN_BY[("texturing.wrap", _w)] = "texture_tiling"


def _scene(key) -> S.Scene:
    what = SHOWN_BY[key]
    if callable(what):
        return what()
    if what in _BUILT:
        return _BUILT[what]()
    return load_scene(what).scene


def test_every_variant_has_a_scene_that_shows_it():
    missing = [(v.slot, v.name) for v in catalog() if v.name != TEXTBOOK and (v.slot, v.name) not in SHOWN_BY]
    assert not missing


@pytest.mark.parametrize("key", sorted(SHOWN_BY), ids=lambda k: f"{k[0]}={k[1]}")
def test_each_variant_changes_the_scene_built_to_show_it(key):
    sc = _scene(key)
    ref, var = render(sc), render(sc, variant={key[0]: key[1]})
    changed = np.abs(var.color.astype(np.float64) - ref.color).max(axis=-1) > 1e-6
    changed |= var.aovs["mask"] != ref.aovs["mask"]
    both = np.isfinite(var.depth) & np.isfinite(ref.depth)
    changed |= np.isfinite(var.depth) != np.isfinite(ref.depth)
    changed[both] |= np.abs(var.depth[both].astype(np.float64) - ref.depth[both]) > 1e-6 * ref.depth[both]
    assert changed.sum() >= 1, key


# ------------------------------------------------------------------ scenes built for one variant
W = H = 32
ORTHO = S.Camera(eye=[0, 0, 2], target=[0, 0, 0], up=[0, 1, 0], kind="orthographic", ortho_height=2.0,
                 near=0.5, far=10)


def _unlit(name, p, color):
    return S.Mesh(name, np.asarray(p, float), np.array([[0, 1, 2]]), S.Material(kind="unlit", color=color))


def _shared_vertical_edge() -> S.Scene:
    """Two triangles sharing the vertical edge x = 0 (NDC), which runs through pixel centers
    (x = 16 px is not a center, 15.5 is: the edge is at x = -1/32 in NDC: window 15.5)."""
    x = -1.0 / 32.0
    left = _unlit("left", [[-1, -1, 0], [x, -1, 0], [x, 1, 0]], [1.0, 0.0, 0.0])
    right = _unlit("right", [[x, -1, 0], [1, -1, 0], [x, 1, 0]], [0.0, 0.0, 1.0])
    return S.Scene("v", W, H, ORTHO, (left, right))


def _shared_horizontal_edge() -> S.Scene:
    y = -1.0 / 32.0
    below = _unlit("below", [[-1, y, 0], [0, -1, 0], [1, y, 0]], [1.0, 0.0, 0.0])
    above = _unlit("above", [[-1, y, 0], [1, y, 0], [0, 1, 0]], [0.0, 0.0, 1.0])
    return S.Scene("h", W, H, ORTHO, (below, above))


def _slanted_intersection() -> S.Scene:
    """Two quads crossing along a slanted line, under msaa4: per-sample depth antialiases it."""
    from oracle.primitives import quad

    p, f, _ = quad(2.0, 2.0)
    a = S.Mesh("a", p * [1, 1, 0] + np.c_[np.zeros(4), np.zeros(4), 0.3 * p[:, 0] + 0.1 * p[:, 1]], f,
               S.Material(kind="unlit", color=[1.0, 0.0, 0.0]))
    b = S.Mesh("b", p * [1, 1, 0], f, S.Material(kind="unlit", color=[0.0, 1.0, 0.0]))
    return S.Scene("x", W, H, ORTHO, (a, b), samples="msaa4")


def _quads_999() -> S.Scene:
    """z_fighting_near_far with the quads at 999 and 999.1 (far 1000): window depths 1e-8
    apart, below a float32 ulp near 1 (6e-8) and below 1 / (2^24 - 1)."""
    sc = load_scene("z_fighting_near_far").scene
    back, front = sc.meshes
    back = dataclasses.replace(back, positions=back.positions * [1, 1, 0] + [0, 0, -999.1])
    front = dataclasses.replace(front, positions=front.positions * [1, 1, 0] + [0, 0, -999.0])
    return dataclasses.replace(sc, meshes=(back, front))


def _gate_off() -> S.Scene:
    sc = load_scene("blinn_phong_specular_gate").scene
    meshes = tuple(dataclasses.replace(m, material=dataclasses.replace(m.material, specular_gate=False))
                   for m in sc.meshes)
    return dataclasses.replace(sc, meshes=meshes)


_BUILT = {"shared_vertical_edge": _shared_vertical_edge, "shared_horizontal_edge": _shared_horizontal_edge,
          "slanted_intersection_msaa4": _slanted_intersection, "blinn_phong_specular_gate_off": _gate_off,
          "quads_999_and_999.1": _quads_999}


def test_top_right_rule_gives_a_shared_vertical_edge_to_the_left_triangle():
    """Window x = 15.5 is the shared edge and the center of column 15: the top-left rule gives
    column 15 to the triangle whose left edge it is (the right one, blue); top-right to the left (red)."""
    sc = _shared_vertical_edge()
    ref, var = render(sc), render(sc, variant={"raster.fill_rule": "top_right"})
    assert np.all(ref.color[:, 15] == [0, 0, 1]) and np.all(var.color[:, 15] == [1, 0, 0])
    assert np.array_equal(np.delete(ref.color, 15, axis=1), np.delete(var.color, 15, axis=1))
    assert np.all(var.aovs["mask"][:, 15] == 1.0)  # the edge's samples still drawn once


def test_bottom_left_rule_gives_a_shared_horizontal_edge_to_the_triangle_below():
    """Window y = 15.5 (row 16 from the top) is the shared edge: the top-left rule gives it to
    the triangle below it (its top edge); the bottom-left rule to the one above."""
    sc = _shared_horizontal_edge()
    ref, var = render(sc), render(sc, variant={"raster.fill_rule": "bottom_left"})
    row = H - 1 - 15
    assert np.all(ref.color[row] == [1, 0, 0]) and np.all(var.color[row] == [0, 0, 1])
    assert np.array_equal(np.delete(ref.color, row, axis=0), np.delete(var.color, row, axis=0))


def test_given_sample_positions_are_where_coverage_is_tested():
    """A vertical edge at window x = 10.3 with samples at x offsets 1/8, 3/16, 5/8, 7/8: pixel
    10 has 2 of 4 samples left of the edge (mask 0.5); the standard pattern gives 1 of 4 there."""
    x = 10.3 / 16.0 - 1.0
    sc = S.Scene("e", W, H, ORTHO, (_unlit("l", [[-1, -1, 0], [x, -1, 0], [x, 1, 0]], [1.0, 1.0, 1.0]),
                                    _unlit("l2", [[-1, -1, 0], [x, 1, 0], [-1, 1, 0]], [1.0, 1.0, 1.0])),
                 samples="msaa4")
    pos = [(0.125, 0.3125), (0.1875, 0.6875), (0.625, 0.125), (0.875, 0.875)]
    fr = render(sc, variant={"raster.sample_positions": ("positions", pos)})
    assert np.all(fr.aovs["mask"][:, 10] == 0.5) and np.all(fr.aovs["mask"][:, :10] == 1.0)
    np.testing.assert_allclose(fr.color[:, 10], 0.5, rtol=0, atol=1e-7)
    std = render(sc)  # the standard x offsets 0.375, 0.875, 0.125, 0.625: one left of 0.3
    assert np.all(std.aovs["mask"][:, 10] == 0.25)


def test_gamma_space_resolve_of_one_white_sample_in_four():
    """The same edge pixel under the standard pattern (1 of 4 samples white on black):
    the linear resolve gives 0.25, the gamma-space one 0.25^(1/2.2) = 0.5325."""
    x = 10.3 / 16.0 - 1.0
    sc = S.Scene("e", W, H, ORTHO, (_unlit("l", [[-1, -1, 0], [x, -1, 0], [x, 1, 0]], [1.0, 1.0, 1.0]),
                                    _unlit("l2", [[-1, -1, 0], [x, 1, 0], [-1, 1, 0]], [1.0, 1.0, 1.0])),
                 samples="msaa4", background=[0.0, 0.0, 0.0])
    lin, gam = render(sc), render(sc, variant={"resolve.average": "gamma"})
    np.testing.assert_allclose(lin.color[:, 10], 0.25, rtol=0, atol=1e-7)
    np.testing.assert_allclose(gam.color[:, 10], 0.25 ** (1 / 2.2), rtol=1e-6)
    assert np.array_equal(lin.color[:, :10], gam.color[:, :10])


def test_pixel_center_depth_under_msaa_resolves_an_intersection_per_pixel():
    sc = _slanted_intersection()
    ref, var = render(sc), render(sc, variant={"depth.msaa_position": "pixel_center"})
    mixed = lambda f: np.count_nonzero((f.color[..., 0] > 0) & (f.color[..., 1] > 0))  # noqa: E731
    assert mixed(ref) >= 16 and mixed(var) == 0  # per sample: edge pixels mix red and green


def test_depth_formats_tie_within_their_step_and_the_earlier_triangle_wins():
    """Quads 0.1 apart at 999 (far 1000): window depths 1e-8 apart, below a float32 ulp near 1
    (2^-24 = 6e-8) and below 1 / (2^24 - 1), so D32F and D24 store both as one value and the
    LESS test keeps the back quad, drawn first; float64 separates them. At 990 and 991 (the
    canonical scene, 1e-7 apart) D24 still separates them and D16 (1 / 65535) does not."""
    sc = _quads_999()
    back, front = (np.asarray(m.material.color, np.float32) for m in sc.meshes)
    inner = (slice(20, 76), slice(20, 76))  # covered by both quads
    assert np.all(render(sc).color[inner] == front)
    for fmt in ("float32", "unorm24"):
        assert np.all(render(sc, variant={"depth.format": fmt}).color[inner] == back), fmt
    zf = load_scene("z_fighting_near_far").scene
    assert np.all(render(zf, variant={"depth.format": "unorm24"}).color[inner] == front)
    assert np.all(render(zf, variant={"depth.format": "unorm16"}).color[inner] == back)


def test_averaged_depth_resolve_counts_uncovered_samples_at_the_far_plane():
    """A flat triangle at eye depth 2 (orthographic), msaa4: an averaged depth attachment reads
    ``c 2 + (1 - c) far`` where a fraction c of the samples is covered; the textbook, 2."""
    tri = _unlit("t", [[-0.8, -0.7, 0], [0.9, -0.2, 0], [-0.1, 0.85, 0]], [1.0, 1.0, 1.0])
    sc = S.Scene("d", W, H, ORTHO, (tri,), samples="msaa4")
    ref, var = render(sc), render(sc, variant={"resolve.depth": "average"})
    c = ref.aovs["mask"].astype(np.float64)
    hit = c > 0
    assert 0 < np.count_nonzero((c > 0) & (c < 1)) and np.allclose(ref.depth[hit], 2.0)
    np.testing.assert_allclose(var.depth[hit], c[hit] * 2.0 + (1 - c[hit]) * ORTHO.far, rtol=1e-6)
    assert np.all(np.isinf(var.depth[~hit]))


def test_ignored_pcf_kernel_is_the_single_comparison():
    """shadows.pcf = none draws shadow_pcf as the same scene with pcf = 1 would."""
    sc = load_scene("shadow_pcf").scene
    light = sc.lights[0]
    one = dataclasses.replace(sc, lights=(dataclasses.replace(light, shadow=dataclasses.replace(light.shadow, pcf=1)),))
    np.testing.assert_array_equal(render(sc, variant={"shadows.pcf": "none"}).color, render(one).color)


# ------------------------------------------------------------------ interpolation closed forms


def _receding_triangle(w_far: float = 4.0):
    """A triangle with vertex colors red, green, blue, its blue vertex w_far times as far."""
    cam = S.Camera(eye=[0, 0, 0], target=[0, 0, -1], up=[0, 1, 0], fov_y=math.radians(90), near=0.1, far=100)
    p = np.array([[-1.0, -1.0, -1.0], [1.0, -1.0, -1.0], [0.0, w_far, -w_far]])
    mesh = S.Mesh("t", p, np.array([[0, 1, 2]]), S.Material(kind="vertex_color"), colors=np.eye(3))
    return S.Scene("r", W, H, cam, (mesh,), subpixel_bits=16), p


def _screen(p):
    """Window positions of eye-space points for the 90-degree camera: x_ndc = x / -z."""
    ndc = p[:, :2] / -p[:, 2:]
    return (ndc + 1.0) * 0.5 * np.array([W, H]), -p[:, 2]


@pytest.mark.parametrize("name", ["textbook", "affine", "divide_by_w", "permuted"])
def test_interpolation_variants_match_their_closed_forms(name):
    """At pixel centers: screen barycentrics lam of the exact window triangle, then weights
    lam_i / w_i (perspective-correct), lam_i (affine), lam_i w_i (w instead of 1/w), each
    normalized; permuted: vertex i gets the perspective-correct weight of vertex i + 1."""
    sc, p = _receding_triangle()
    fr = render(sc, variant={"interpolation.perspective": name})
    xy, w = _screen(p)
    rows, cols = np.nonzero(fr.aovs["mask"] >= 1)
    q = np.stack([cols + 0.5, (H - 1 - rows) + 0.5], axis=-1)
    a, b, c = xy
    den = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
    l1 = ((q[:, 0] - a[0]) * (c[1] - a[1]) - (q[:, 1] - a[1]) * (c[0] - a[0])) / den
    l2 = ((b[0] - a[0]) * (q[:, 1] - a[1]) - (b[1] - a[1]) * (q[:, 0] - a[0])) / den
    lam = np.stack([1 - l1 - l2, l1, l2], axis=-1)
    wt = {"textbook": lam / w, "affine": lam, "divide_by_w": lam * w, "permuted": (lam / w)[:, [1, 2, 0]]}[name]
    expected = wt / wt.sum(axis=1, keepdims=True)
    np.testing.assert_allclose(fr.color[rows, cols], expected, rtol=0, atol=2e-6)
    ref = render(sc)  # depth is the z-buffer's whatever the attribute weights
    assert np.array_equal(fr.depth, ref.depth)


# ------------------------------------------------------------------ shading closed forms


def _lit_point(material: S.Material, light, ambient=(0.0, 0.0, 0.0)) -> S.Frame:
    """An orthographic view of a unit quad z = 0 facing +z; the eye at +z (v = +z)."""
    from oracle.primitives import quad

    p, f, _ = quad(2.0, 2.0)
    mesh = S.Mesh("q", p, f, material, normals=np.tile([0.0, 0.0, 1.0], (len(p), 1)))
    cam = S.Camera(eye=[0, 0, 1e6], target=[0, 0, 0], up=[0, 1, 0], kind="orthographic", ortho_height=2.0,
                   near=1.0, far=2e6)  # so far that v = +z to 1e-6 everywhere
    return S.Scene("p", 4, 4, cam, (mesh,), lights=(light,), ambient=list(ambient))


def _one(sc, **variant):
    return render(sc, variant={k.replace("__", "."): v for k, v in variant.items()}).color.astype(np.float64)


def test_specular_variants_match_their_closed_forms():
    """A directional light at 60 degrees from the normal, the viewer along the normal (v = n):
    n.h = cos 30 deg; Phong r.v = cos 60 deg; unnormalized n.(v + l) = 1 + cos 60 deg."""
    mat = S.Material(kind="blinn_phong", ka=[0.0] * 3, kd=[0.0] * 3, ks=[1.0] * 3, shininess=3.0)
    t = math.radians(60)
    sc = _lit_point(mat, S.DirectionalLight(direction=[-math.sin(t), 0.0, -math.cos(t)], intensity=[1.0] * 3))
    np.testing.assert_allclose(_one(sc), math.cos(t / 2) ** 3, rtol=1e-5)  # v off +z by 1e-6 rad
    np.testing.assert_allclose(_one(sc, shading__specular="phong"), math.cos(t) ** 3, rtol=1e-5)
    np.testing.assert_allclose(_one(sc, shading__specular="unnormalized_half"), (1 + math.cos(t)) ** 3, rtol=1e-5)


def test_exponent_clamp_diffuse_clamp_and_reversed_light_match_their_closed_forms():
    t = math.radians(60)
    light = S.DirectionalLight(direction=[-math.sin(t), 0.0, -math.cos(t)], intensity=[1.0] * 3)
    spec = S.Material(kind="blinn_phong", ka=[0.0] * 3, kd=[0.0] * 3, ks=[1.0] * 3, shininess=200.0)
    sc = _lit_point(spec, light)
    np.testing.assert_allclose(_one(sc), math.cos(t / 2) ** 200, rtol=1e-3)  # v off +z by 1e-6 rad
    np.testing.assert_allclose(_one(sc, shading__exponent="clamped"), math.cos(t / 2) ** 128, rtol=1e-3)
    np.testing.assert_allclose(_one(sc, shading__exponent="offset"), math.cos(t / 2) ** 201, rtol=1e-3)
    diff = S.Material(kind="blinn_phong", ka=[0.1] * 3, kd=[0.5] * 3, ks=[0.0] * 3, shininess=1.0)
    away = S.DirectionalLight(direction=[-math.sin(t), 0.0, math.cos(t)], intensity=[1.0] * 3)  # from behind
    sc = _lit_point(diff, away, ambient=(1.0, 1.0, 1.0))
    np.testing.assert_allclose(_one(sc), 0.1, rtol=1e-6)
    np.testing.assert_allclose(_one(sc, shading__diffuse="unclamped"), 0.1 - 0.5 * math.cos(t), rtol=1e-6)
    np.testing.assert_allclose(_one(sc, lights__incident="reversed_directional"), 0.1 + 0.5 * math.cos(t),
                               rtol=1e-6)


# ------------------------------------------------------------------ output and texturing closed forms


def test_output_encodings_match_the_srgb_and_unorm8_formulas():
    """Unlit 0.2 and 0.1: sRGB 1.055 c^(1/2.4) - 0.055; unorm8 floor(255 c + 1/2) / 255."""
    sc = S.Scene("o", W, H, ORTHO, (_unlit("a", [[-1, -1, 0], [1, -1, 0], [-1, 1, 0]], [0.2, 0.1, 0.002]),),
                 background=[0.0, 0.0, 0.0])
    fr = render(sc, variant={"output.encoding": "srgb"})
    c = np.array([0.2, 0.1, 0.002])
    srgb = np.where(c <= 0.0031308, 12.92 * c, 1.055 * c ** (1 / 2.4) - 0.055)
    np.testing.assert_allclose(fr.color[H - 1, 0], srgb, rtol=1e-6)
    q = render(sc, variant={"output.quantize": "unorm8"}).color[H - 1, 0]
    np.testing.assert_allclose(q, [51 / 255, 26 / 255, 1 / 255], rtol=1e-6)


def test_lod_rules_on_an_isotropic_footprint_of_two_texels():
    """du/dx = dv/dy = 2 texels: rho = 2 (lambda 1); the sum of lengths 4 (lambda 2); bias +1: 2."""
    from oracle.pipeline import texturing as T

    d = [np.array([v]) for v in (2.0, 0.0, 0.0, 2.0)]
    assert T.lod_textbook(*d, 0.0)[0] == 1.0 and T.lod_sum(*d, 0.0)[0] == 2.0 and T.lod_bias(*d, 0.0)[0] == 2.0


def test_a_pyramid_by_decimation_keeps_one_texel_of_each_block():
    """A one-texel checker: box-filtered level 1 is uniform 0.5 gray, decimated it is the
    top-left texel of each 2 x 2 block (uniformly that color)."""
    from oracle.pipeline import texturing as T

    img = np.indices((8, 8)).sum(axis=0) % 2
    img = np.repeat(img[..., None], 3, axis=2).astype(float)
    box, dec = T.pyramid_box(img), T.pyramid_decimation(img)
    assert [lv.shape for lv in box] == [lv.shape for lv in dec]
    assert np.all(box[1] == 0.5) and np.all(dec[1] == img[0, 0])


def test_half_texel_offset_moves_nearest_lookups_by_half_a_texel():
    """texture_magnification_nearest (unlit white times an 8 x 8 texture, nearest, clamp to
    edge): the textbook reads texel floor(u w); with texel centers at integers it reads
    floor(u w + 1/2), clamped to the edge."""
    sc = load_scene("texture_magnification_nearest").scene
    ref, var = render(sc), render(sc, variant={"texturing.coords": "half_texel"})
    tex = sc.meshes[0].material.texture
    h, w = tex.image.shape[:2]
    uv = ref.aovs["uv"]
    ok = np.all(np.isfinite(uv), axis=-1)

    def texel(shift):
        i = np.clip(np.floor(uv[ok][:, 0] * w + shift).astype(int), 0, w - 1)
        j = np.clip(np.floor(uv[ok][:, 1] * h + shift).astype(int), 0, h - 1)
        return tex.image[h - 1 - j, i]  # row 0 of the image is the top: v = 1

    np.testing.assert_allclose(ref.color[ok], texel(0.0), rtol=1e-6)
    np.testing.assert_allclose(var.color[ok], texel(0.5), rtol=1e-6)
