"""The pygfx adapter against the oracle, rendering with WebGPU (wgpu-py on lavapipe) for real.

Each test builds a scene with :mod:`oracle.scene` (or loads a canonical one), renders it
with the adapter and with :func:`oracle.pipeline.render`, and asserts a margin. The
margins measured on this machine (Mesa 22.3.6 lavapipe, wgpu 0.33, pygfx 0.17) are
printed (``pytest -s``) and quoted in the docstrings; thresholds leave room above them.

One ``PygfxRenderer`` serves the whole module (pygfx's shared device lives as long as
the process).
"""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from skimage.metrics import structural_similarity
from strict import require  # tests/strict.py (tests/ has no __init__.py)

from conformance.judging import texture_band as tb
from conformance.renderers import load_renderer
from conformance.renderers import pygfx as pgr
from conformance.renderers.pygfx import PygfxRenderer
from conformance.scene import load_scene
from oracle.pipeline import render as oracle_render
from oracle.primitives import cube, icosphere
from oracle.scene import Camera, DirectionalLight, Frame, Material, Mesh, PointLight, Scene, Shadow, SpotLight, Texture
from oracle.transform import compose, rotate_x, rotate_y, scale, translate

pytestmark = pytest.mark.renderer("pygfx")

ROOT = Path(__file__).resolve().parents[2]
BACKGROUND = np.array([0.05, 0.05, 0.1])


# ---------------------------------------------------------------- fixtures and helpers
@pytest.fixture(scope="module")
def pgx():
    r = PygfxRenderer()
    yield r
    r.close()


@pytest.fixture(scope="module")
def avail(pgx) -> tuple[bool, str]:
    return pgx.availability()


def ssim(a: np.ndarray, b: np.ndarray) -> float:
    return float(structural_similarity(
        np.clip(a, 0, 1), np.clip(b, 0, 1), gaussian_weights=True, sigma=1.5,
        use_sample_covariance=False, data_range=1.0, channel_axis=-1))


def mask_diff(f: Frame, g: Frame) -> int:
    """Pixels whose coverage differs (exactly: fractions too, for MSAA)."""
    return int(np.count_nonzero(f.aovs["mask"] != g.aovs["mask"]))


def depth_rel_err(f: Frame, g: Frame) -> float:
    m = (f.aovs["mask"] > 0) & (g.aovs["mask"] > 0)
    return float(np.max(np.abs(f.depth[m] - g.depth[m]) / g.depth[m]))


def color_err(f: Frame, g: Frame) -> np.ndarray:
    """Per-pixel max abs error over channels, linear RGB."""
    return np.abs(f.color.astype(np.float64) - g.color).max(axis=-1)


def both(pgx: PygfxRenderer, scene: Scene) -> tuple[Frame, Frame]:
    f = pgx.render(scene)
    assert np.array_equal(f.color, pgx.render(scene).color), "lavapipe is deterministic"
    return f, oracle_render(scene)


def report(label: str, f: Frame, o: Frame) -> None:
    e = color_err(f, o)
    print(f"\n{label}: mask diff {mask_diff(f, o)} px, ssim {ssim(f.color, o.color):.7f}, "
          f"max abs {e.max():.3g}, depth rel {depth_rel_err(f, o):.3g}")


def rgb_cube_mesh(model: np.ndarray) -> Mesh:
    p, i, c = cube(1.2)
    return Mesh("rgb_cube", p, i, Material(kind="vertex_color"), colors=c, model=model)


CUBE_MODEL = compose(translate(0.1, -0.1, 0.0), rotate_x(0.7), rotate_y(0.6))
CUBE_CAMERA = Camera(eye=[0.5, 0.8, 2.6], target=[0, 0, 0], up=[0, 1, 0],
                     fov_y=np.radians(50), near=0.5, far=20.0)


def sphere_scene(shading: str = "phong", size: int = 128, **kw) -> Scene:
    p, i, n = icosphere(3)
    mat = Material(kind="blinn_phong", ka=[0.2, 0.1, 0.1], kd=[0.7, 0.4, 0.3],
                   ks=[0.5, 0.5, 0.5], shininess=kw.pop("shininess", 32.0), shading=shading,
                   specular_gate=kw.pop("specular_gate", False))
    cam = Camera(eye=[0, 0, 3.2], target=[0, 0, 0], up=[0, 1, 0], fov_y=np.radians(40))
    lights = kw.pop("lights", (PointLight([2.0, 2.5, 3.0], [12.0, 12.0, 12.0]),))
    return Scene("sphere", size, size, cam,
                 (Mesh("sphere", p, i, mat, normals=n, model=kw.pop("model", np.eye(4))),),
                 lights=lights, ambient=[0.3, 0.3, 0.3], background=BACKGROUND, **kw)


def grid_scene(samples: str, unit: float, amp: int, seed: int = 1, mirror: bool = False) -> Scene:
    """64x64 px, 1 world unit = 1 px: a triangulated grid whose vertices sit on pixel
    centers, then move by multiples of ``unit`` px, each triangle its own color. Edges run
    exactly through samples, so the fill rule and the sample positions decide who owns
    them. ``mirror``: the same grid reflected in y = 32 (faces reversed to stay
    counterclockwise), so that its image is the original's upside down."""
    rng = np.random.default_rng(seed)
    xs = np.arange(4, 61, 7) + 0.5
    gx, gy = np.meshgrid(xs, xs)
    pts = np.stack([gx.ravel(), gy.ravel()], 1)
    inner = np.all((pts > 5) & (pts < 59), axis=1)
    pts[inner] += rng.integers(-amp, amp + 1, size=(int(inner.sum()), 2)) * unit
    n = len(xs)
    tris = []
    for j in range(n - 1):
        for k in range(n - 1):
            a, b, c, d = j * n + k, j * n + k + 1, (j + 1) * n + k, (j + 1) * n + k + 1
            tris += [(a, b, d), (a, d, c)] if (j + k) % 2 else [(a, b, c), (b, d, c)]
    tris = np.array(tris)
    if mirror:
        pts = pts * [1, -1] + [0, 64]
        tris = tris[:, ::-1]
    pos = np.concatenate([pts[tris.ravel()], np.zeros((tris.size, 1))], axis=1)
    col = np.repeat(rng.random((len(tris), 3)), 3, axis=0)
    mesh = Mesh("grid", pos, np.arange(len(pos)).reshape(-1, 3), Material(kind="vertex_color"),
                colors=col)
    cam = Camera(eye=[32, 32, 1], target=[32, 32, 0], up=[0, 1, 0], kind="orthographic",
                 ortho_height=64, near=0.5, far=2.0)
    return Scene("grid", 64, 64, cam, (mesh,), samples=samples)


# ---------------------------------------------------------------- 1. coverage and conventions
def test_unlit_triangle_coverage_point(pgx, avail):
    """One unlit triangle, 128x128, point sampling: 0 px of coverage differ (of 2,339
    covered), the color is the material color exactly, background depth inf, depth rel
    err 0 (measured)."""
    require(*avail)
    tri = Mesh("tri", [[-0.8, -0.6, 0.0], [0.7, -0.3, 0.0], [0.1, 0.75, 0.0]], [[0, 1, 2]],
               Material(kind="unlit", color=[0.2, 0.5, 0.9]))
    cam = Camera(eye=[0, 0, 3], target=[0, 0, 0], up=[0, 1, 0])
    scene = Scene("triangle", 128, 128, cam, (tri,), background=BACKGROUND)
    f, o = both(pgx, scene)
    report("unlit triangle", f, o)
    assert mask_diff(f, o) == 0
    assert set(np.unique(f.aovs["mask"])) == {0.0, 1.0}
    m = f.aovs["mask"] > 0
    assert np.all(f.color[m] == np.float32([0.2, 0.5, 0.9]))
    assert np.all(f.color[~m] == BACKGROUND.astype(np.float32))
    assert np.all(np.isinf(f.depth[~m])) and np.all(np.isfinite(f.depth[m]))
    assert depth_rel_err(f, o) < 1e-6


@pytest.mark.parametrize("samples", ["point", "msaa4"])
@pytest.mark.parametrize("unit, amp", [(1 / 2, 4), (1 / 8, 16), (1 / 256, 512)])
def test_edge_exact_coverage_and_ownership(pgx, avail, samples, unit, amp):
    """Edges through samples, not flipped: coverage and the owner of every sample equal the
    oracle's top-left rule and Vulkan standard 4x positions (measured 0 px differing in all
    six cases), which is what the declared conventions (origin top-left, standard
    sample positions, 8 subpixel bits) say."""
    require(*avail)
    scene = grid_scene(samples, unit, amp)
    f, o = both(pgx, scene)
    report(f"grid {samples} unit {unit:g}", f, o)
    assert mask_diff(f, o) == 0
    assert int(np.count_nonzero(color_err(f, o) > 1e-5)) == 0  # the same triangle owns each


@pytest.mark.parametrize("samples", ["point", "msaa4"])
def test_the_grid_tells_the_origin_apart(pgx, avail, samples):
    """The test above has the power to tell the origin: the oracle's image of the mirrored
    grid, flipped back, has other owners on its edge samples than the original's (what a
    bottom-left rule and a mirrored pattern would give; measured 143 px point, 443 px
    msaa4), while lavapipe's frame has the unmirrored oracle's owners everywhere. So
    lavapipe's rule and pattern are the top-left ones in image rows."""
    require(*avail)
    a = oracle_render(grid_scene(samples, 1 / 2, 4))
    b = oracle_render(grid_scene(samples, 1 / 2, 4, mirror=True))
    flipped = int(np.count_nonzero(np.abs(a.color - b.color[::-1]).max(axis=-1) > 1e-5))
    print(f"\nmirrored grid {samples}: {flipped} px owned by another triangle")
    assert flipped > 100
    f = pgx.render(grid_scene(samples, 1 / 2, 4))
    assert mask_diff(f, a) == 0
    assert int(np.count_nonzero(color_err(f, a) > 1e-5)) == 0


def test_conventions_are_declared_with_the_pinned_keys():
    """The adapter declares its conventions (it does not flip images to match the oracle)
    with exactly the keys of the declaration: origin, sample positions, color format,
    vertex precision and subpixel bits."""
    c = PygfxRenderer.conventions
    assert set(c) == {"origin", "sample_positions", "color_format", "vertex_precision", "subpixel_bits"}
    assert c == {"origin": "top-left", "sample_positions": "standard", "color_format": "float32",
                 "vertex_precision": "float32", "subpixel_bits": 8}


# ---------------------------------------------------------------- 2. Blinn-Phong
@pytest.mark.parametrize("shading, limit", [("phong", 1e-5), ("gouraud", 1e-5), ("flat", 1e-5)])
def test_icosphere_blinn_phong(pgx, avail, shading, limit):
    """Icosphere (3 subdivisions, exact normals), one point light, 128x128. Measured max abs
    err: phong 2.8e-6, gouraud 1.4e-6, flat 1.3e-6 (float32 shading), depth rel 1.4e-6;
    0 px of coverage differ. Values above 1 are kept (linear, unclamped)."""
    require(*avail)
    f, o = both(pgx, sphere_scene(shading))
    report(f"icosphere {shading}", f, o)
    assert mask_diff(f, o) == 0
    assert color_err(f, o).max() < limit
    assert f.color.max() > 1.0
    assert depth_rel_err(f, o) < 1e-5


@pytest.mark.parametrize("shading", ["phong", "gouraud", "flat"])
@pytest.mark.parametrize("gate", [False, True])
def test_five_colored_lights_nonuniform_scale(pgx, avail, shading, gate):
    """Five colored point lights, a non-uniformly scaled model (normals by the inverse
    transpose), the specular gate on and off. Measured max abs err <= 5.3e-6, 0 px."""
    require(*avail)
    lights = (PointLight([2, 2.5, 3], [12, 6, 3]), PointLight([-3, 0.5, 1], [2, 5, 9]),
              PointLight([0, -3, -2], [4, 4, 4]), PointLight([0.5, 3, -1], [1, 2, 1]),
              PointLight([-1, -1, 3], [3, 1, 2]))
    scene = sphere_scene(shading, lights=lights, specular_gate=gate,
                         model=compose(rotate_y(0.4), scale(1.2, 0.8, 1.0)))
    f, o = both(pgx, scene)
    report(f"5 lights {shading} gate={gate}", f, o)
    assert mask_diff(f, o) == 0
    assert color_err(f, o).max() < 2e-5


def test_specular_gate_is_honored(pgx, avail):
    """A grazing light from behind: the ungated specular lights pixels whose n.l <= 0, the
    gate removes it there; both images track the oracle's (measured max abs 3.3e-6), and
    they differ from each other where the gate bites (measured 4,272 px)."""
    require(*avail)
    lights = (PointLight([3.0, 0.0, -1.0], [6.0, 6.0, 6.0]),)
    off = both(pgx, sphere_scene("phong", shininess=4.0, lights=lights))
    on = both(pgx, sphere_scene("phong", shininess=4.0, lights=lights, specular_gate=True))
    for f, o in (off, on):
        print(f"\ngate: max abs {color_err(f, o).max():.3g}")
        assert color_err(f, o).max() < 1e-5
    gated = np.abs(off[0].color - on[0].color).max(axis=-1) > 1e-3
    print(f"specular gate changes {int(gated.sum())} px")
    assert gated.sum() > 100


@pytest.mark.parametrize("shading", ["phong", "gouraud", "flat"])
def test_spot_and_directional_lights(pgx, avail, shading):
    """A spot light (hard cone, oracle.lighting.incident) and a directional light. Measured
    max abs err <= 8.1e-6, 0 px above 1e-5; pixels on the cone's edge may flip (the cosine
    is compared in float32): at most 0.5% of the image are allowed to."""
    require(*avail)
    lights = (SpotLight([0.5, 2.0, 3.0], [0.0, 0.0, 0.0], [14.0, 10.0, 8.0], cutoff=0.25),
              DirectionalLight([1.0, -0.5, -0.7], [0.4, 0.5, 0.7]))
    f, o = both(pgx, sphere_scene(shading, lights=lights))
    report(f"spot + directional {shading}", f, o)
    assert mask_diff(f, o) == 0
    e = color_err(f, o)
    assert np.count_nonzero(e > 1e-5) <= 0.005 * e.size


# ---------------------------------------------------------------- 3. depth, clipping, msaa
def test_rgb_cube_vertex_color_depth(pgx, avail):
    """Perspective-correct vertex colors and eye depth on a rotated cube. Measured: 0 px,
    max abs 6.0e-7, depth rel 2.9e-7."""
    require(*avail)
    f, o = both(pgx, Scene("cube", 128, 96, CUBE_CAMERA, (rgb_cube_mesh(CUBE_MODEL),)))
    report("rgb cube", f, o)
    assert mask_diff(f, o) == 0
    assert color_err(f, o).max() < 1e-5
    assert depth_rel_err(f, o) < 1e-5


def test_orthographic_non_square(pgx, avail):
    """An orthographic camera, 120x64 (aspect != 1). Measured 0 px, max abs 5.4e-7, depth rel 4.2e-7."""
    require(*avail)
    cam = Camera(eye=[0.5, 0.8, 2.6], target=[0, 0, 0], up=[0, 1, 0], kind="orthographic",
                 ortho_height=2.5, near=0.5, far=6.0)
    f, o = both(pgx, Scene("ortho", 120, 64, cam, (rgb_cube_mesh(CUBE_MODEL),)))
    report("ortho cube", f, o)
    assert mask_diff(f, o) == 0
    assert color_err(f, o).max() < 1e-5
    assert depth_rel_err(f, o) < 1e-5


def test_msaa4_cube(pgx, avail):
    """msaa4: coverage fractions per pixel, the color the mean of the samples, one shading
    run per pixel (at its center), depth the nearest sample's. Measured: 0 px of coverage
    differ, fractional on the edges, max abs 5.7e-7, depth rel 5.0e-7."""
    require(*avail)
    scene = Scene("cube", 128, 96, CUBE_CAMERA, (rgb_cube_mesh(CUBE_MODEL),), samples="msaa4")
    f, o = both(pgx, scene)
    report("msaa4 cube", f, o)
    assert mask_diff(f, o) == 0
    assert {0.25, 0.5, 0.75} <= set(np.unique(f.aovs["mask"]).tolist())
    assert color_err(f, o).max() < 1e-5
    assert depth_rel_err(f, o) < 1e-5


def test_near_clip(pgx, avail):
    """A triangle crossing the near plane is clipped in homogeneous space, before the
    divide (WebGPU clips 0 <= z <= w; CLIP_DEPTH maps the oracle's near plane there).
    Measured: 0 px, max abs 2.3e-6."""
    require(*avail)
    f, o = both(pgx, load_scene("near_plane_crossing").scene)
    report("near_plane_crossing", f, o)
    assert mask_diff(f, o) == 0
    assert color_err(f, o).max() < 1e-5


def test_clip_depth_is_the_oracles_window_depth():
    """CLIP_DEPTH times the oracle's projection gives WebGPU's z / w = (1 - z_ndc) / 2, the
    oracle's window depth (oracle.camera.window_depth): 0 at near, 1 at far."""
    from oracle import camera as ocam

    P = ocam.perspective(np.radians(50), 1.5, 0.5, 20.0)
    for z_eye in (-0.5, -1.0, -7.3, -20.0):
        c = P @ [0.1, -0.2, z_eye, 1.0]
        g = pgr.CLIP_DEPTH @ c
        assert g[3] == pytest.approx(c[3])
        assert g[2] / g[3] == pytest.approx(float(ocam.window_depth(c[2] / c[3])), abs=1e-12)
    assert (pgr.CLIP_DEPTH @ P @ [0, 0, -0.5, 1])[2] == pytest.approx(0.0, abs=1e-12)


# ---------------------------------------------------------------- 4. textures
def checker_texture(**kw) -> Texture:
    rng = np.random.default_rng(3)
    return Texture("t", rng.random((6, 10, 3)), **kw)


def textured_quad(tex: Texture, uv_scale: float = 1.0, kind: str = "unlit", shading: str = "phong") -> Scene:
    p = [[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]]
    uv = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], dtype=float) * uv_scale - (uv_scale - 1) / 2
    mat = (Material(kind="unlit", color=[0.9, 0.8, 1.0], texture=tex) if kind == "unlit" else
           Material(kind="blinn_phong", shading=shading, texture=tex, kd=[0.9, 0.8, 0.7]))
    mesh = Mesh("quad", p, [[0, 1, 2], [0, 2, 3]], mat, uvs=uv, normals=[[0, 0, 1]] * 4)
    cam = Camera(eye=[0, 0, 2], target=[0, 0, 0], up=[0, 1, 0], kind="orthographic",
                 ortho_height=2.0, near=0.5, far=4.0)
    return Scene("quad", 80, 80, cam, (mesh,), lights=(PointLight([0.5, 1, 2], [5, 5, 5]),),
                 ambient=[0.2, 0.2, 0.2])


@pytest.mark.parametrize("mag", ["nearest", "linear"])
def test_texture_magnification(pgx, avail, mag):
    """A 10x6 texture on 80x80 px: measured max abs 6.0e-8 (nearest: the float32
    product color x texel) and 8.6e-7 (bilinear); the image's row 0 is at the top of the quad (uv (0, 0) at the bottom-left)."""
    require(*avail)
    f, o = both(pgx, textured_quad(checker_texture(mag_filter=mag, min_filter="linear")))
    report(f"magnification {mag}", f, o)
    assert mask_diff(f, o) == 0
    assert color_err(f, o).max() < (1e-6 if mag == "nearest" else 5e-6)


@pytest.mark.parametrize("wrap", ["repeat", "mirrored_repeat", "clamp_to_edge"])
def test_texture_wrap_modes(pgx, avail, wrap):
    """uv in [-1, 2] (the texture three times across): WebGPU's repeat, mirror-repeat and
    clamp-to-edge are the oracle's wrap modes (measured max abs 1.8e-6, 2.2e-6, 9.8e-7: float32
    uv interpolation over three periods)."""
    require(*avail)
    f, o = both(pgx, textured_quad(checker_texture(mag_filter="linear", min_filter="linear", wrap=wrap), 3.0))
    report(f"wrap {wrap}", f, o)
    assert mask_diff(f, o) == 0
    assert color_err(f, o).max() < 1e-5


@pytest.mark.parametrize("shading", ["phong", "flat"])
def test_texture_multiplies_kd(pgx, avail, shading):
    """The texture is k_d (flat: the face lit once at its centroid, k_d per fragment).
    Measured max abs 1.9e-6 (phong) and 1.8e-7 (flat)."""
    require(*avail)
    tex = checker_texture(mag_filter="nearest", min_filter="nearest")
    f, o = both(pgx, textured_quad(tex, kind="blinn_phong", shading=shading))
    report(f"texture kd {shading}", f, o)
    assert color_err(f, o).max() < 1e-5


@pytest.mark.parametrize("name", ["texture_minification_trilinear", "texture_minification_nearest_mip",
                                  "texture_grazing", "zone_plate_trilinear", "texture_minification_none"])
def test_mipmapped_scenes_are_inside_the_lod_band(pgx, avail, name):
    """Minification with the oracle's levels: every checked pixel inside the admissible
    band of conformance/judging/texture_band.py (lavapipe's lambda per 2x2 quad, not the
    oracle's exact per-pixel value). Measured 0 px outside on all five scenes."""
    require(*avail)
    sc = load_scene(name).scene
    f = pgx.render(sc)
    metrics, why = tb.band_metrics(sc, f)
    print(f"\n{name}: {metrics}")
    assert why == ""
    assert metrics["texture_band_checked_px"] > 1000
    assert metrics["texture_band_outside_px"] == 0


def test_anisotropic_filtering_is_applied(pgx, avail):
    """texture_minification_anisotropic: maxAnisotropy 16 over trilinear is sharper than any
    isotropic LOD allows on 4,725 of 10,216 px (measured; 0 with max_anisotropy 1, so the
    sampler setting is what does it), and every pixel is inside the footprint-hull band
    (lavapipe's filter is not the oracle's EXT probes, which the extension allows)."""
    require(*avail)
    sc = load_scene("texture_minification_anisotropic").scene
    m, why = tb.band_metrics(sc, pgx.render(sc))
    mesh = sc.meshes[0]
    iso_tex = dataclasses.replace(mesh.material.texture, max_anisotropy=1.0)
    iso = dataclasses.replace(sc, meshes=(dataclasses.replace(
        mesh, material=dataclasses.replace(mesh.material, texture=iso_tex)),))
    m1, _ = tb.band_metrics(iso, pgx.render(iso))
    print(f"\nanisotropic: {m}\nmax_anisotropy 1: {m1}")
    assert why == ""
    assert m["texture_band_outside_px"] == 0 and m["texture_aniso_outside_iso_px"] > 1000
    assert m1["texture_band_outside_px"] == 0 and m1["texture_aniso_outside_iso_px"] == 0


def test_unsupported_features_are_refused_and_na(pgx, avail):
    """What WebGPU's sampler has no mode for (clamp_to_border, bicubic, EWA, anisotropic
    with a nearest mag filter or a fractional maximum), sample counts lavapipe lacks, ssaa3
    (its grid is not exact in 8 subpixel bits), analytic coverage and ray-traced shadows:
    render() raises ValueError naming the field; the scenes that need them are n/a by
    capability."""
    require(*avail)
    base = textured_quad(checker_texture())
    for kw, word in ((dict(wrap="clamp_to_border"), "wrap"), (dict(min_filter="anisotropic", mag_filter="nearest"), "anisotropic"),
                     (dict(min_filter="anisotropic", max_anisotropy=2.5), "anisotropic"),
                     (dict(min_filter="ewa"), "min_filter"), (dict(mag_filter="bicubic"), "mag_filter")):
        m = base.meshes[0]
        mesh = dataclasses.replace(m, material=dataclasses.replace(m.material, texture=checker_texture(**kw)))
        with pytest.raises(ValueError, match=word):
            pgx.render(dataclasses.replace(base, meshes=(mesh,)))
    for samples in ("ssaa3", "msaa8", "msaa2", "analytic"):
        with pytest.raises(ValueError, match="samples"):
            pgx.render(dataclasses.replace(base, samples=samples))
    shadowed = (DirectionalLight([0, -1, -1], [1, 1, 1], shadow=Shadow(method="ray")),)
    with pytest.raises(ValueError, match="shadow"):
        pgx.render(dataclasses.replace(base, lights=shadowed))
    for name, missing in (("texture_minification_ewa", ["texture.ewa"]), ("siemens_star_analytic", ["analytic"]),
                          ("jaggies_analytic", ["analytic"]), ("shadow_directional_exact", ["shadow.ray"]),
                          ("shadow_spot_exact", ["shadow.ray"])):
        assert pgx.missing(load_scene(name).scene.requires) == missing


# ---------------------------------------------------------------- 5. material and environment maps
@pytest.mark.parametrize("name,limit", [
    ("ao_map", 5e-5), ("normal_mapping", 1e-4), ("bump_mapping", 5e-5), ("envmap_latlong", 2e-4),
    ("envmap_sphere_map", 1e-4)])
def test_map_scenes(pgx, avail, name, limit):
    """ao_map (red channel, bilinear, the map's wrap, scales ka Ia), normal_mapping and
    bump_mapping (per-face T, B on unshared vertices, TBN by Gram-Schmidt, bilinear samples
    one texel forward), envmap_latlong and envmap_sphere_map (reflect(-v, n); the sphere
    map in eye space; level 0 with the map's filter). Measured max abs: ao 9.1e-6, normal
    1.2e-5, bump 6.0e-6, latlong 3.8e-5, sphere 2.0e-5; 0 px of coverage."""
    require(*avail)
    f, o = both(pgx, load_scene(name).scene)
    report(name, f, o)
    assert mask_diff(f, o) == 0
    assert color_err(f, o).max() < limit


@pytest.mark.parametrize("solid", ["marble", "wood"])
def test_solid_textures(pgx, avail, solid):
    """solid_texture_marble, and the same sphere in wood: mesh.wgsl's float32 port of
    oracle.surface's Perlin noise (Perlin's permutation, fade, gradients), turbulence and
    the two solid colors, multiplying k_d. Measured max abs: marble 4.7e-6, wood 7.4e-6; a
    constant k_d instead would be off by the veins' contrast (> 0.1)."""
    require(*avail)
    sc = load_scene("solid_texture_marble").scene
    m = sc.meshes[0]
    sc = dataclasses.replace(sc, meshes=(dataclasses.replace(m, material=dataclasses.replace(m.material, solid=solid)),))
    f, o = both(pgx, sc)
    report(f"solid {solid}", f, o)
    assert mask_diff(f, o) == 0
    assert color_err(f, o).max() < 5e-5
    plain = dataclasses.replace(sc, meshes=(dataclasses.replace(m, material=dataclasses.replace(m.material, solid=None)),))
    assert color_err(pgx.render(plain), o).max() > 0.1


def test_cube_envmap_differs_only_on_ties(pgx, avail):
    """envmap.cube (faces stacked in one 2-D texture, bilinear by textureLoad clamped inside
    each face, GL Table 8.19 with near-ties to z, then y, then x). Every pixel off by more
    than 1e-3 is a tie of the oracle's own r (its two largest |components| within 1e-12
    relative in float64, recomputed from the oracle's AOVs, not from either image), where
    GL leaves the face to the implementation. Measured: 68 tie px, lavapipe decides all of
    them by the oracle's tie rule (as the pyrender adapter does), p99.9 elsewhere 1.7e-5."""
    require(*avail)
    from oracle import envmap
    from oracle.vector import normalize

    sc = load_scene("envmap_cube_reflection").scene
    f, o = pgx.render(sc), oracle_render(sc)
    mesh = sc.meshes[0]
    world = (np.c_[mesh.positions, np.ones(len(mesh.positions))] @ mesh.model.T)[:, :3]
    cov = o.aovs["face_id"] >= 0
    fid, bary = o.aovs["face_id"][cov], o.aovs["bary"][cov]
    pos = np.einsum("ni,nik->nk", bary, world[mesh.indices[fid]])
    r = envmap.reflect(-normalize(sc.camera.eye - pos), o.aovs["normal"][cov])
    a = np.sort(np.abs(r), axis=-1)
    tie = np.zeros(cov.shape, dtype=bool)
    tie[cov] = (a[:, 2] - a[:, 1]) <= 1e-12 * a[:, 2]
    e = color_err(f, o)
    print(f"\ncube: {tie.sum()} tie px, {np.count_nonzero(e > 1e-3)} px > 1e-3 "
          f"({np.count_nonzero((e > 1e-3) & tie)} of them ties), p99.9 off ties {np.quantile(e[~tie], 0.999):.3g}")
    assert mask_diff(f, o) == 0
    assert 0 < tie.sum() <= 100
    assert not np.any((e > 1e-3) & ~tie)
    assert np.quantile(e[~tie], 0.999) < 2e-4


# ---------------------------------------------------------------- 6. shadow maps
def _unshadowed(scene: Scene) -> Scene:
    return dataclasses.replace(scene, lights=tuple(dataclasses.replace(li, shadow=None) for li in scene.lights))


def _shadow_test_scene(kind: str, shading: str, pcf: int, size: int = 96) -> Scene:
    """A floor (a 16 x 16 grid at y = 0) and a floating quad at y = 1, light straight down
    (directional: extent 4 over a 64^2 map; spot at y = 3, cutoff 45 degrees). The quad's
    corners are multiples of 1/16, so its edges lie on texel boundaries and every texel
    centre is half a texel from them: any correct map agrees with the oracle's."""
    from oracle.primitives import grid

    gp, gi, _ = grid(6.0, 6.0, 16)
    quad = np.array([[-0.5, 1.0, -0.25], [0.75, 1.0, -0.25], [0.75, 1.0, 1.0], [-0.5, 1.0, 1.0]])
    mat = Material(kind="blinn_phong", ka=[0.1, 0.1, 0.1], kd=[0.7, 0.6, 0.5], ks=[0.3, 0.3, 0.3],
                   shininess=20.0, shading=shading)
    meshes = (Mesh("floor", gp, gi, mat, normals=np.tile([0.0, 0.0, 1.0], (len(gp), 1)), model=rotate_x(-np.pi / 2)),
              Mesh("quad", quad, np.array([[0, 1, 2], [0, 2, 3]]), mat, normals=np.tile([0.0, 1.0, 0.0], (4, 1))))
    shadow = Shadow(size=64, constant_bias=0.002, slope_bias=1.5, pcf=pcf, near=0.5, far=8.0,
                    extent=4.0, center=np.zeros(3), distance=4.0)
    if kind == "directional":
        light = DirectionalLight([0.0, -1.0, 0.0], [1.0, 1.0, 1.0], shadow=shadow)
    else:
        light = SpotLight([0.0, 3.0, 0.0], [0.0, 0.0, 0.0], [9.0, 9.0, 9.0], cutoff=np.pi / 4, shadow=shadow)
    cam = Camera(eye=[0.4, 3.5, 4.0], target=[0.0, 0.0, 0.3], up=[0, 1, 0], fov_y=np.radians(50))
    return Scene("shadow_test", size, size, cam, meshes, lights=(light,), ambient=[1.0, 1.0, 1.0],
                 background=BACKGROUND)


@pytest.mark.parametrize("pcf", [1, 3])
@pytest.mark.parametrize("shading", ["phong", "gouraud", "flat"])
@pytest.mark.parametrize("kind", ["directional", "spot"])
def test_shadow_map_matches_the_oracle(pgx, avail, kind, shading, pcf):
    """Seed "Shadow mapping": the adapter's shadow pass (shaders/shadow.wgsl) and mesh.wgsl's
    lookup at the fragment, the vertex or the centroid. The shadow's effect (unshadowed
    minus shadowed image) equals the oracle's up to float32 shading (measured max 1.1e-6; one
    misclassified pixel would be off by the light's whole term), and so do the images
    (max 1.0e-6 but for one flat-shaded floor pixel, 3.3e-4, the same without shadows: a
    specular highlight at a centroid in float32); the shadow is really there (>= 300 px darker, 100 with Gouraud) and PCF 3 differs from 1 (not with flat
    shading: the centroids are far from the shadow's edges)."""
    require(*avail)
    sc = _shadow_test_scene(kind, shading, pcf)
    f, o = both(pgx, sc)
    report(f"shadow {kind} {shading} pcf {pcf}", f, o)
    assert f.passes == ["upload", "shadow_map:0:64", "forward", "resolve", "readback"]
    assert mask_diff(f, o) == 0
    lit, lit_o = pgx.render(_unshadowed(sc)), oracle_render(_unshadowed(sc))
    effect = np.abs((lit.color - f.color).astype(np.float64) - (lit_o.color - o.color)).max(axis=-1)
    e = color_err(f, o)
    print(f"effect max {effect.max():.3g}, {np.count_nonzero(e > 2e-5)} px > 2e-5")
    assert effect.max() < 2e-5
    assert e.max() < 1e-3 and np.count_nonzero(e > 2e-5) <= 2
    darker = (lit.color - f.color).max(axis=-1) > 0.02
    assert darker.sum() >= (300 if shading != "gouraud" else 100)
    if pcf == 3 and shading != "flat":
        hard = pgx.render(dataclasses.replace(sc, lights=(dataclasses.replace(
            sc.lights[0], shadow=dataclasses.replace(sc.lights[0].shadow, pcf=1)),)))
        assert np.count_nonzero(np.abs(hard.color - f.color).max(axis=-1) > 0.02) >= 20


def test_outside_the_map_is_lit(pgx, avail):
    """oracle.shadow.shadow_map_visibility: points outside the light's frustum are lit. With
    extent 0.625 most of the floor and part of the quad are outside the map; the images
    still agree with the oracle, and fewer pixels are shadowed than with extent 4."""
    require(*avail)
    full = _shadow_test_scene("directional", "phong", 1)
    light = full.lights[0]
    sc = dataclasses.replace(full, lights=(dataclasses.replace(
        light, shadow=dataclasses.replace(light.shadow, extent=0.625)),))
    f, o = both(pgx, sc)
    assert mask_diff(f, o) == 0
    assert color_err(f, o).max() < 2e-5
    lit = pgx.render(_unshadowed(sc))
    darker = (lit.color - f.color).max(axis=-1) > 0.02
    assert 50 <= darker.sum() < ((lit.color - pgx.render(full).color).max(axis=-1) > 0.02).sum()


def test_two_shadowed_lights_use_two_layers(pgx, avail):
    """Two shadowed lights (a directional one with a 64^2 map, a spot with 32^2): each its
    own layer of the map texture, each map at the top left of its layer; the image agrees
    with the oracle's (measured max abs 9.5e-7), in either light order."""
    require(*avail)
    sc = _shadow_test_scene("directional", "phong", 1)
    spot = _shadow_test_scene("spot", "phong", 1).lights[0]
    spot = dataclasses.replace(spot, shadow=dataclasses.replace(spot.shadow, size=32))
    sc = dataclasses.replace(sc, lights=(sc.lights[0], spot))
    f, o = both(pgx, sc)
    report("two shadowed lights", f, o)
    assert f.passes[:3] == ["upload", "shadow_map:0:64", "shadow_map:1:32"]
    assert mask_diff(f, o) == 0
    assert color_err(f, o).max() < 1e-4
    swapped = dataclasses.replace(sc, lights=sc.lights[::-1])
    assert color_err(pgx.render(swapped), oracle_render(swapped)).max() < 1e-4


@pytest.mark.parametrize("name", ["shadow_acne", "shadow_directional_map", "shadow_map_resolution",
                                  "shadow_peter_panning", "shadow_spot_map"])
def test_library_shadow_scenes(pgx, avail, name):
    """The five shadow-map scenes: measured 0 px of coverage, 0 px whose shadow differs from
    the oracle's (shadowed: acne 6,860 px, directional 381, resolution 286, peter-panning
    276, spot 857), max abs 6.0e-6 (float32 shading)."""
    require(*avail)
    sc = load_scene(name).scene
    f, o = both(pgx, sc)
    report(name, f, o)
    assert mask_diff(f, o) == 0
    dark_f = (pgx.render(_unshadowed(sc)).color - f.color).max(axis=-1) > 0.02
    dark_o = (oracle_render(_unshadowed(sc)).color - o.color).max(axis=-1) > 0.02
    print(f"shadowed px: oracle {int(dark_o.sum())}, pygfx {int(dark_f.sum())}, differing {int((dark_f != dark_o).sum())}")
    assert dark_o.sum() > 200
    assert np.count_nonzero(dark_f != dark_o) <= 1e-3 * dark_o.size
    assert color_err(f, o).max() < 1e-4


# ---------------------------------------------------------------- 7. supersampling
@pytest.mark.parametrize("samples", ["ssaa2", "ssaa4", "ssaa8"])
def test_ssaa_is_the_oracles_ordered_grid(pgx, avail, samples, monkeypatch):
    """ssaaK: K-times larger point sampling (large pixel centres at the ordered grid's
    (i + 1/2) / K), vertices rounded to the oracle's 1/256 output pixel in mesh.wgsl, box
    average, depth and eye depth of the nearest sample. On the RGB cube: 0 px of coverage
    (measured; without the rounding, the monkeypatched run below, 1, 3 and 13 px differ by
    a sample for K = 2, 4, 8), max abs color 1.6e-4 and depth rel 5.1e-5, 5.1e-5, 2.8e-4
    (attributes interpolate on the rounded triangle, the oracle's on the exact one); the
    mask takes fractional values. The same numbers as the pyrender adapter's."""
    require(*avail)
    from conformance.renderers.pygfx import adapter

    scene = Scene("rgb_cube", 96, 64, CUBE_CAMERA, (rgb_cube_mesh(CUBE_MODEL),), samples=samples)
    f, o = both(pgx, scene)
    report(f"cube {samples}", f, o)
    k = int(samples[4:])
    assert f.passes == ["upload", "forward", "resolve", "readback", f"downsample:{k}x{k}"]
    assert mask_diff(f, o) == 0
    frac = (f.aovs["mask"] > 0) & (f.aovs["mask"] < 1)
    assert frac.sum() > 80
    assert set(np.unique(f.aovs["mask"] * k * k)) <= set(range(k * k + 1))
    assert color_err(f, o).max() < 1e-3
    assert np.array_equal(np.isinf(f.depth), np.isinf(o.depth))
    assert depth_rel_err(f, o) < 1e-3
    original = adapter.globals_uniform

    def unsnapped(sc, grid=1):
        data = original(sc, grid)
        data[41] = 0.0
        return data

    monkeypatch.setattr(adapter, "globals_uniform", unsnapped)
    n = mask_diff(pgx.render(scene), o)
    print(f"without the rounding: {n} px")
    assert n > 0


def test_jaggies_ssaa4_scene(pgx, avail):
    """The library's jaggies_ssaa4 (unlit, max_abs 1e-6 for every renderer): measured 0."""
    require(*avail)
    f, o = both(pgx, load_scene("jaggies_ssaa4").scene)
    assert mask_diff(f, o) == 0
    assert color_err(f, o).max() <= 1e-6
    assert len(np.unique(f.color[..., 0])) > 10  # intermediate values along the edge


# ---------------------------------------------------------------- 8. the canonical scenes
def test_library_scenes_drawn(pgx, avail):
    """The adapter draws (is not n/a on) at least half of the canonical scenes: 65 of 71."""
    from conformance.scene import scene_names

    drawn = [n for n in scene_names() if not pgx.missing(load_scene(n).scene.requires)]
    print(f"\n{len(drawn)} of {len(scene_names())} scenes drawn")
    assert len(drawn) >= len(scene_names()) / 2


def test_runs_in_the_runner_with_its_declaration(avail, tmp_path):
    """Through conformance.runner (a spawned worker process, as `conformance run`): a
    point-sampled and an msaa4 scene pass, and run.json records the conventions as
    declared."""
    require(*avail)
    import json

    from conformance import runner
    from conformance.scene import select_scenes

    names = ["triangle_coverage", "sphere_msaa4"]
    res, meta = runner.run(select_scenes(names), ["pygfx"], tmp_path)
    assert {r.scene: r.verdict for r in res} == dict.fromkeys(names, "pass"), [r.message for r in res]
    declared = json.loads((tmp_path / "run.json").read_text())["renderers"]["pygfx"]["conventions"]
    assert {k: declared[k] for k in PygfxRenderer.conventions} == PygfxRenderer.conventions
    assert meta["renderers"]["pygfx"]["available"]


def test_far_from_origin_is_float32_precision(pgx, avail):
    """far_from_origin fails by design on a float32 pipeline (measured 1,007 px of coverage,
    depth rel 0.074). The same scene moved back to the origin (camera and model translated
    by -(1e6, 0, 1e6), which the float64 oracle renders the same) is exact on lavapipe
    (measured 0 px): the difference is the float32 vertex transform of coordinates near
    1e6 (ulp 0.0625 world units, about 3.5 px here), not a raster convention."""
    require(*avail)
    sc = load_scene("far_from_origin").scene
    f, o = pgx.render(sc), oracle_render(sc)
    shift = np.array([-1e6, 0.0, -1e6])
    cam = dataclasses.replace(sc.camera, eye=sc.camera.eye + shift, target=sc.camera.target + shift)
    m = sc.meshes[0]
    near = dataclasses.replace(sc, camera=cam, meshes=(dataclasses.replace(m, model=translate(*shift) @ m.model),))
    g, q = pgx.render(near), oracle_render(near)
    print(f"\nfar_from_origin: {mask_diff(f, o)} px, depth rel {depth_rel_err(f, o):.3g}; at the origin: "
          f"{mask_diff(g, q)} px, depth rel {depth_rel_err(g, q):.3g}; oracle moved vs not: {mask_diff(o, q)} px")
    assert mask_diff(o, q) == 0
    assert mask_diff(f, o) > 100 and depth_rel_err(f, o) > 0.01
    assert mask_diff(g, q) == 0 and depth_rel_err(g, q) < 1e-5


# ---------------------------------------------------------------- 9. availability, contract
def test_availability_info_and_builtin(pgx, avail):
    """availability() creates pygfx's shared device on the Vulkan adapter (here llvmpipe
    (LLVM 15.0.6, 256 bits), Mesa 22.3.6); info() names versions and targets; the
    built-in name "pygfx" loads this adapter."""
    ok, reason = avail
    require(ok, reason)
    assert (ok, reason) == (True, "")
    info = pgx.info()
    print("\n" + "\n".join(f"  {k}: {v}" for k, v in info.items()))
    assert info["pygfx"] and info["wgpu"]
    assert "Vulkan" in info["adapter"]
    assert "rgba32float" in info["framebuffer"]
    assert all(isinstance(v, str) for v in info.values())
    assert isinstance(load_renderer("pygfx"), PygfxRenderer)


def test_unavailable_reason_names_what_to_install():
    """Without a Vulkan driver (VK_ICD_FILENAMES pointing nowhere) the adapter reports
    unavailable, not raises, and names the Debian packages and the pip extra."""
    code = ("from conformance.renderers.pygfx import PygfxRenderer as R;"
            "ok, why = R().availability(); print(ok); print(why)")
    env = {"PATH": "/usr/bin:/bin", "PYTHONPATH": str(ROOT), "VK_ICD_FILENAMES": "/nonexistent.json",
           "VK_DRIVER_FILES": "/nonexistent.json"}
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, text=True,
                         capture_output=True, timeout=120)
    assert out.returncode == 0, out.stderr
    ok, why = out.stdout.split("\n", 1)
    assert ok == "False"
    for word in ("mesa-vulkan-drivers", "libvulkan1", "gfx-oracle[pygfx]"):
        assert word in why


FORK_CHILD = """
import os, numpy as np
from conformance.renderers.base import RendererUnavailable
from conformance.renderers.pygfx import PygfxRenderer
from oracle.scene import Camera, Material, Mesh, Scene
tri = Mesh("t", [[-0.8, -0.6, 0], [0.7, -0.3, 0], [0.1, 0.75, 0]], [[0, 1, 2]],
           Material(kind="unlit"))
scene = Scene("t", 32, 32, Camera(eye=[0, 0, 3], target=[0, 0, 0], up=[0, 1, 0]), (tri,))
r = PygfxRenderer()
a = r.render(scene)
pid = os.fork()
if pid == 0:
    try:
        r.render(scene)
        print("child rendered", flush=True)
    except RendererUnavailable as e:
        print("child unavailable:", r.availability()[0], str(e)[:30], flush=True)
    os._exit(0)
os.waitpid(pid, 0)
print("parent still renders:", np.array_equal(a.color, r.render(scene).color))
"""


def test_forked_child_is_unavailable_not_hung(avail):
    """A child forked after the device was made is told so at once; the parent renders on."""
    require(*avail)
    out = subprocess.run([sys.executable, "-c", FORK_CHILD], cwd=ROOT, text=True,
                         capture_output=True, timeout=120)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    assert lines[0].startswith("child unavailable: False pygfx: this process was fork")
    assert lines[1] == "parent still renders: True"


def test_import_is_lazy():
    """Importing the adapter imports neither pygfx nor wgpu."""
    code = ("import sys, conformance.renderers.pygfx as m;"
            "print(m.PygfxRenderer.name, 'pygfx' in sys.modules, 'wgpu' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, text=True,
                         capture_output=True, timeout=60)
    assert out.stdout.split() == ["pygfx", "False", "False"], out.stderr


def test_capabilities_are_the_tested_ones():
    """The class claims what the tests above check, and nothing it refuses."""
    assert PygfxRenderer.capabilities == frozenset({
        "coverage", "depth", "perspective", "orthographic", "vertex_color", "unlit",
        "blinn_phong", "phong_shading", "gouraud_shading", "flat_shading", "msaa",
        "near_clip", "multiple_lights", "top_left_rule", "light.spot", "light.directional",
        "texture.nearest", "texture.bilinear", "texture.mipmap_nearest", "texture.mipmap_linear", "texture.anisotropic",
        "ao_map", "normal_map", "bump", "envmap.latlong", "envmap.sphere", "envmap.cube", "shadow_map", "ssaa", "solid_texture"})


def test_frame_contract(pgx, avail):
    """Types and shapes of a Frame; background depth is inf exactly where nothing is drawn."""
    require(*avail)
    f = pgx.render(Scene("rgb_cube", 96, 64, CUBE_CAMERA, (rgb_cube_mesh(CUBE_MODEL),)))
    assert f.color.dtype == np.float32 and f.color.shape == (64, 96, 3)
    assert f.depth.dtype == np.float32 and f.depth.shape == (64, 96)
    assert f.aovs["mask"].dtype == np.float32 and f.aovs["mask"].shape == (64, 96)
    assert np.array_equal(np.isinf(f.depth), f.aovs["mask"] == 0)
    assert not np.isnan(f.color).any()
    assert f.passes == ["upload", "forward", "resolve", "readback"]
