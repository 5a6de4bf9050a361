"""The dEQP-style admissible-interval texture check (conformance.judging.texture_band).

Part 1 needs no GL: the band's pieces against brute force, and the band against the
oracle itself (it must contain the oracle's exact result and reject the oracle one mip
level off). Part 2 renders with pyrender for real: llvmpipe's trilinear, nearest-mip,
non-mipmapped and magnified lookups are inside the band everywhere, a LOD bias applied
on the renderer side only is caught, anisotropic filtering stays inside the (sound,
wide) footprint hull and leaves the isotropic band where anisotropy is on.
Numbers measured on this machine (Mesa 22.3.6 llvmpipe) are quoted in the docstrings.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from strict import require  # tests/strict.py (tests/ has no __init__.py)

import oracle.texture as otx
from conformance.judging import texture_band as tb
from conformance.scene import load_scene, scene_names
from oracle.pipeline import render as oracle_render
from oracle.scene import Camera, Material, Mesh, Scene, Texture

TEXTURE_SCENES = sorted(n for n in scene_names() if n.startswith("texture_"))
ISOTROPIC = ["texture_minification_trilinear", "texture_minification_nearest_mip",
             "texture_minification_none", "texture_grazing", "texture_perspective_correct",
             "texture_tiling", "texture_magnification_bilinear", "texture_magnification_nearest"]
ISOTROPIC = [n for n in ISOTROPIC if n in TEXTURE_SCENES]


def with_texture(scene: Scene, **kw) -> Scene:
    """The scene with every texture's fields replaced by ``kw``."""
    meshes = []
    for m in scene.meshes:
        if m.material.texture is not None:
            tex = dataclasses.replace(m.material.texture, **kw)
            m = dataclasses.replace(m, material=dataclasses.replace(m.material, texture=tex))
        meshes.append(m)
    return dataclasses.replace(scene, meshes=tuple(meshes))


@pytest.fixture(scope="module")
def affines() -> dict[str, tuple]:
    """shading_affine per canonical texture scene (two constant-texture oracle renders)."""
    return {}


def scene_and_affine(name: str, cache: dict) -> tuple[Scene, tuple]:
    sc = load_scene(name).scene
    if name not in cache:
        cache[name] = tb.shading_affine(sc)
    return sc, cache[name]


# =========================================================================== 1. no GL
def test_lod_interval_with_the_analytic_derivative_is_gls_bounds():
    """With only the analytic candidate, lod_interval is oracle.texture.lod_bounds
    (spec="gl"), and the exact lambda of mip_level lies inside."""
    rng = np.random.default_rng(1)
    d = rng.normal(size=(500, 4)) * np.exp(rng.normal(size=(500, 1)) * 2)
    x = d[:, None, 0:2] / (64, 32)
    y = d[:, None, 2:4] / (64, 32)
    lo, hi = tb.lod_interval(x, y, (64, 32), bias=0.25)
    lo0, hi0 = otx.lod_bounds(d[:, 0], d[:, 1], d[:, 2], d[:, 3], spec="gl", bias=0.25)
    assert np.allclose(lo, lo0, rtol=0, atol=1e-12) and np.allclose(hi, hi0, rtol=0, atol=1e-12)
    lam = otx.mip_level(d[:, 0], d[:, 1], d[:, 2], d[:, 3], bias=0.25)
    assert np.all((lo <= lam + 1e-12) & (lam <= hi + 1e-12))


def test_derivative_candidates_of_an_affine_map_are_all_the_derivative():
    """uv affine in the pixel: every quad difference (including the extrapolated helper
    pixels beside the image edge and a hole) equals the analytic derivative."""
    h, w = 9, 11
    yy, xx = np.mgrid[0:h, 0:w]
    wy = h - 1 - yy  # window y up
    jx, jy = np.array([0.03, -0.01]), np.array([0.005, 0.02])
    uv = 0.3 + xx[..., None] * jx + wy[..., None] * jy
    duv = np.broadcast_to(np.concatenate([jx, jy]), (h, w, 4)).copy()
    uv[4, 5] = np.nan
    duv[4, 5] = np.nan
    x, y = tb.derivative_candidates(uv, duv)
    ok = np.isfinite(uv[..., 0])
    assert x.shape == (h, w, 7, 2) and y.shape == (h, w, 7, 2)
    assert np.allclose(x[ok], jx, atol=1e-12) and np.allclose(y[ok], jy, atol=1e-12)
    assert np.all(np.isnan(x[~ok]))


@pytest.mark.parametrize("filt", ["nearest", "linear"])
@pytest.mark.parametrize("wrap", ["repeat", "clamp_to_edge", "mirrored_repeat", "clamp_to_border"])
def test_box_extremes_are_the_exact_min_and_max(filt, wrap):
    """Per channel, box_extremes bounds a dense sampling of the box and is reached by it
    (to the dense grid's resolution times the texture's slope)."""
    rng = np.random.default_rng(2)
    img = rng.random((5, 7, 3))
    n = 120
    s, t = rng.uniform(-1.2, 2.2, n), rng.uniform(-1.2, 2.2, n)
    hu, hv = rng.uniform(0, 1.6, n), rng.uniform(0, 1.6, n)
    lo, hi = tb.box_extremes(img, s, t, hu, hv, filt, wrap)
    k = np.linspace(-1.0, 1.0, 81)
    ss = s[:, None, None] + k[None, :, None] * hu[:, None, None] / 7
    tt = t[:, None, None] + k[None, None, :] * hv[:, None, None] / 5
    ss, tt = np.broadcast_arrays(ss, tt)
    dense = (otx.sample_bilinear if filt == "linear" else otx.sample_nearest)(img, ss, tt, wrap)
    dmin, dmax = dense.min(axis=(1, 2)), dense.max(axis=(1, 2))
    assert np.all(lo <= dmin + 1e-12) and np.all(dmax <= hi + 1e-12)
    slack = 0.0 if filt == "nearest" else 2.0 / 80 * 1.6 * 2  # grid step x box width x max slope
    assert np.all(dmin - lo <= slack + 1e-12) and np.all(hi - dmax <= slack + 1e-12)


@pytest.mark.parametrize("name", TEXTURE_SCENES)
def test_band_contains_the_oracle(name, affines):
    """Sanity: the oracle's own frame (exact lambda, exact derivatives) is inside the
    band on every canonical texture scene the band covers (bicubic: not applicable,
    Catmull-Rom has negative lobes)."""
    sc = load_scene(name).scene
    if sc.meshes[0].material.texture.mag_filter == "bicubic":
        metrics, why = tb.band_metrics(sc, oracle_render(sc))
        assert metrics == {} and "bicubic" in why
        return
    sc, aff = scene_and_affine(name, affines)
    res = tb.band(sc, oracle_render(sc).color, affine=aff)
    print(f"\n{name}: {res.checked_px} px checked ({res.kind}), mean width "
          f"{res.metrics()['texture_band_mean_width']:.4f}")
    assert res.checked_px > 5000
    assert res.outside_px == 0


@pytest.mark.parametrize("name", ["texture_minification_trilinear", "texture_minification_nearest_mip",
                                  "texture_grazing"])
def test_band_catches_the_oracle_one_level_off(name, affines):
    """The oracle rendered with lod_bias -1 or +1 (one mip level off) is outside the
    band of the unbiased scene on many pixels (measured: trilinear 64% / 59%,
    nearest-mip 44% / 22%, grazing 46% / 61%). A bias of +1/4 is inside on the floor
    scenes, whose footprints are near-isotropic (GL allows lambda up to log2(m_u + m_v),
    up to 1 above the exact value), but not on the grazing one, whose footprints are so
    anisotropic that m_u + m_v is about max(m_u, m_v) (measured 877 px, 11%)."""
    assert name in TEXTURE_SCENES, f"no scene {name}"
    sc, aff = scene_and_affine(name, affines)
    for bias in (-1.0, 1.0):
        res = tb.band(sc, oracle_render(with_texture(sc, lod_bias=bias)).color, affine=aff)
        print(f"\n{name} bias {bias:+g}: {res.outside_px} of {res.checked_px} outside")
        assert res.outside_fraction > 0.15
    quarter = tb.band(sc, oracle_render(with_texture(sc, lod_bias=0.25)).color, affine=aff).outside_px
    assert (quarter > 0) if name == "texture_grazing" else (quarter == 0)


def test_band_catches_a_wrong_filter_wrap_or_texture(affines):
    """Magnification scenes: nearest instead of bilinear, clamp instead of repeat, a
    texture off by one texel: each is outside on most pixels; error_image marks them red."""
    sc, aff = scene_and_affine("texture_magnification_bilinear", affines)
    for wrong in (with_texture(sc, mag_filter="nearest"),
                  with_texture(sc, image=np.roll(sc.meshes[0].material.texture.image, 1, axis=1))):
        res = tb.band(sc, oracle_render(wrong).color, affine=aff)
        assert res.outside_fraction > 0.5
        img = res.error_image()
        assert np.all(img[res.outside] == (1.0, 0.0, 0.0)) and not np.any(img[~res.outside, 1:] > 0.35)
    sc, aff = scene_and_affine("texture_tiling", affines)
    res = tb.band(sc, oracle_render(with_texture(sc, wrap="clamp_to_edge")).color, affine=aff)
    assert res.outside_fraction > 0.5


def test_band_scope_is_stated():
    """Not applicable, with the reason: untextured scenes, bicubic magnification, MSAA."""
    sc = load_scene("texture_minification_trilinear").scene
    plain = dataclasses.replace(sc, meshes=(dataclasses.replace(
        sc.meshes[0], material=dataclasses.replace(sc.meshes[0].material, texture=None)),))
    assert tb.band_metrics(plain, oracle_render(plain)) == ({}, "scene has no texture")
    ms = dataclasses.replace(sc, samples="msaa4")
    m, why = tb.band_metrics(ms, oracle_render(sc))
    assert m == {} and "msaa4" in why
    with pytest.raises(tb.BandNotApplicable, match="samples"):
        tb.band(ms, oracle_render(sc).color)


def test_band_metrics_names():
    sc = load_scene("texture_magnification_nearest").scene
    m, why = tb.band_metrics(sc, oracle_render(sc))
    assert why == "" and set(m) == set(tb.METRICS)
    assert m["texture_band_outside_px"] == 0 and m["texture_band_checked_px"] == 128 * 128


def test_oracle_nearest_mipmap_with_nearest_mag_is_in_the_band():
    rng = np.random.default_rng(5)
    tex = Texture("t", rng.random((64, 64, 3)), min_filter="nearest_mipmap_nearest", mag_filter="nearest")
    w = 52  # 64 texels on 52 px: lambda = 0.30
    p = np.array([[0, 0, 0], [w, 0, 0], [w, w, 0], [0, w, 0]], float)
    mesh = Mesh("q", p, [[0, 1, 2], [0, 2, 3]], Material(kind="unlit", texture=tex),
                uvs=[[0, 0], [1, 0], [1, 1], [0, 1]])
    cam = Camera(eye=[w / 2, w / 2, 1], target=[w / 2, w / 2, 0], up=[0, 1, 0], kind="orthographic",
                 ortho_height=w, near=0.5, far=2)
    sc = Scene("s", w, w, cam, (mesh,))
    assert tb.band(sc, oracle_render(sc).color).outside_px == 0


# =========================================================================== 2. pyrender
@pytest.fixture(scope="module")
def pyr():
    from conformance.renderers.pyrender import PyrenderRenderer

    r = PyrenderRenderer()
    yield r
    r.close()


@pytest.fixture(scope="module")
def avail(pyr) -> tuple[bool, str]:
    return pyr.availability()


@pytest.mark.renderer("pyrender")
@pytest.mark.parametrize("name", ISOTROPIC)
def test_pyrender_is_inside_the_band(pyr, avail, affines, name):
    """llvmpipe (per-quad coarse derivatives, piecewise-linear log2, float weights) is
    inside GL's admissible interval on every pixel of every isotropic texture scene
    (measured 0 px outside everywhere), although it differs from the oracle's exact
    lookup by up to 0.425 (nearest-mip: a mip level switch), 0.042 (trilinear)."""
    require(*avail)
    sc, aff = scene_and_affine(name, affines)
    f = pyr.render(sc)
    res = tb.band(sc, f.color, test_mask=f.aovs["mask"], affine=aff)
    err = np.abs(f.color - oracle_render(sc).color).max(-1)[res.checked]
    print(f"\n{name}: {res.outside_px} of {res.checked_px} outside; max |pyrender - oracle| {err.max():.3g}")
    assert res.checked_px > 5000
    assert res.outside_px == 0


@pytest.mark.renderer("pyrender")
@pytest.mark.parametrize("name", ["texture_minification_trilinear", "texture_minification_nearest_mip",
                                  "texture_grazing"])
def test_renderer_side_lod_bias_is_caught(pyr, avail, affines, name):
    """pyrender with TEXTURE_LOD_BIAS +1 (one level blurrier), judged against the
    unbiased scene: outside on many pixels (measured: trilinear 59%, nearest-mip 22%,
    grazing 60%); judged against the biased scene: inside everywhere (the adapter
    applies the bias as GL defines it)."""
    require(*avail)
    sc, aff = scene_and_affine(name, affines)
    biased = with_texture(sc, lod_bias=1.0)
    f = pyr.render(biased)
    res = tb.band(sc, f.color, test_mask=f.aovs["mask"], affine=aff)
    print(f"\n{name}, renderer-side bias +1: {res.outside_px} of {res.checked_px} outside")
    assert res.outside_fraction > 0.15
    assert tb.band(biased, f.color, test_mask=f.aovs["mask"]).outside_px == 0


@pytest.mark.renderer("pyrender")
@pytest.mark.parametrize("shading", ["phong", "flat"])
def test_pyrender_textured_blinn_phong_is_inside_the_band(pyr, avail, shading):
    """A trilinear-filtered checker as k_d on a lit, receding floor (color = A + B tex:
    ambient and specular plus the diffuse term): 0 px outside (measured), while the plain
    difference reaches 0.02 (LOD)."""
    require(*avail)
    from conformance.scene import textures

    img = textures.checker(64, 64, 8, [0.9, 0.8, 0.2], [0.1, 0.2, 0.6])
    tex = Texture("chk", img, min_filter="linear_mipmap_linear", mag_filter="linear", wrap="repeat")
    mat = Material(kind="blinn_phong", ka=[0.2] * 3, kd=[0.8, 0.7, 0.6], ks=[0.4] * 3, shininess=24.0,
                   shading=shading, texture=tex)
    pos = np.array([[-2, 0, 1.5], [2, 0, 1.5], [2, 0, -6], [-2, 0, -6.0]])
    mesh = Mesh("floor", pos, [[0, 1, 2], [0, 2, 3]], mat, uvs=[[0, 0], [3, 0], [3, 6], [0, 6]],
                normals=np.tile([0, 1.0, 0], (4, 1)))
    cam = Camera(eye=[0, 1.2, 2.5], target=[0, 0, -2], up=[0, 1, 0], fov_y=np.radians(50), near=0.1, far=50)
    from oracle.scene import PointLight

    sc = Scene("bp", 128, 96, cam, (mesh,), lights=(PointLight([0.5, 2.0, 0.0], [6, 6, 6]),), ambient=[0.3] * 3)
    f = pyr.render(sc)
    res = tb.band(sc, f.color, test_mask=f.aovs["mask"])
    assert res.checked_px > 5000 and res.outside_px == 0
    assert np.abs(f.color - oracle_render(sc).color).max() > 5e-3  # the LOD does differ


@pytest.mark.renderer("pyrender")
def test_pyrender_anisotropic_is_inside_the_hull(pyr, avail):
    """Anisotropic filtering: inside the footprint hull everywhere (sound but wide: on
    the 8-texel checkerboard the hull is nearly the whole 0.1..1 range, mean width 0.86),
    and outside the isotropic band on 46% of the pixels (4,723 of 10,216: sharper than
    any isotropic LOD GL allows); at max anisotropy 1, 0 px outside the isotropic band.
    A grossly wrong filter (NEAREST without mipmaps) leaves the hull (measured 456 px);
    an inverted or shifted checkerboard does not (the hull cannot see it)."""
    require(*avail)
    require("texture.anisotropic" in pyr.capabilities, "this GL has no anisotropic filtering extension")
    sc = load_scene("texture_minification_anisotropic").scene
    aff = tb.shading_affine(sc)
    f = pyr.render(sc)
    res = tb.band(sc, f.color, test_mask=f.aovs["mask"], affine=aff)
    m = res.metrics()
    print(f"\nanisotropic: {res.outside_px} of {res.checked_px} outside the hull; "
          f"{m['texture_aniso_outside_iso_px']:.0f} outside the isotropic band; width {m['texture_band_mean_width']:.3f}")
    assert res.kind == "footprint hull" and res.outside_px == 0
    assert m["texture_aniso_outside_iso_px"] > 0.2 * res.checked_px
    one = pyr.render(with_texture(sc, max_anisotropy=1.0))
    assert tb.band(sc, one.color, affine=aff).metrics()["texture_aniso_outside_iso_px"] == 0
    wrong = pyr.render(with_texture(sc, min_filter="nearest"))
    assert tb.band(sc, wrong.color, affine=aff).outside_px > 100


@pytest.mark.renderer("pyrender")
def test_band_flags_llvmpipe_switch_over(pyr, avail):
    """GL's magnification switch-over c = 1/2 for LINEAR mag with NEAREST_MIPMAP_* min
    (the rule oracle.texture.sample_mipmap follows; GL 1.1 section 3.8.2 states it):
    llvmpipe uses c = 0, so at lambda = 0.3 it returns the minified lookup where the rule
    asks for bilinear magnification: outside the band on ~all pixels (measured 2,687 and
    2,701 of 2,704). With c = 0 pairs (LINEAR_MIPMAP_NEAREST, NEAREST mag) it is inside."""
    require(*avail)
    rng = np.random.default_rng(5)
    img = rng.random((64, 64, 3))
    w = 52
    p = np.array([[0, 0, 0], [w, 0, 0], [w, w, 0], [0, w, 0]], float)
    cam = Camera(eye=[w / 2, w / 2, 1], target=[w / 2, w / 2, 0], up=[0, 1, 0], kind="orthographic",
                 ortho_height=w, near=0.5, far=2)
    out = {}
    for minf, mag in (("nearest_mipmap_linear", "linear"), ("nearest_mipmap_nearest", "linear"),
                      ("linear_mipmap_nearest", "nearest")):
        tex = Texture("t", img, min_filter=minf, mag_filter=mag)
        mesh = Mesh("q", p, [[0, 1, 2], [0, 2, 3]], Material(kind="unlit", texture=tex),
                    uvs=[[0, 0], [1, 0], [1, 1], [0, 1]])
        sc = Scene("s", w, w, cam, (mesh,))
        f = pyr.render(sc)
        res = tb.band(sc, f.color, test_mask=f.aovs["mask"])
        out[minf] = res.outside_fraction
        assert tb.band(sc, oracle_render(sc).color).outside_px == 0
    print("\n", out)
    assert out["nearest_mipmap_linear"] > 0.9 and out["nearest_mipmap_nearest"] > 0.9
    assert out["linear_mipmap_nearest"] == 0.0
