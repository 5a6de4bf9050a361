"""The pyrender adapter against the oracle, rendering with pyrender (OpenGL) for real.

Each test builds a scene with :mod:`oracle.scene`, renders it with pyrender and with
:func:`oracle.pipeline.render`, and asserts a margin. The margins measured on this
machine (Mesa 22.3.6 llvmpipe, EGL) are printed (``pytest -s``) and quoted in the
docstrings; the thresholds leave room above them, never below a real defect.

One ``PyrenderRenderer`` serves the whole module (one OpenGL context per process).
"""

from __future__ import annotations

import dataclasses
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from skimage.metrics import structural_similarity
from strict import require  # tests/strict.py (tests/ has no __init__.py)

import oracle.texture as oracle_tx
from conformance.renderers import pyrender as prr
from conformance.renderers.pyrender import PyrenderRenderer
from conformance.renderers.pyrender import context as prc
from conformance.renderers.pyrender import limits as prl
from conformance.renderers.pyrender import shadow_pass as prs
from oracle.pipeline import render as oracle_render
from oracle.primitives import cube, icosphere
from oracle.scene import Camera, Frame, Material, Mesh, PointLight, Scene, Texture
from oracle.transform import compose, rotate_x, rotate_y, scale, translate

pytestmark = pytest.mark.renderer("pyrender")

ROOT = Path(__file__).resolve().parents[2]
BACKGROUND = np.array([0.05, 0.05, 0.1])


# ---------------------------------------------------------------- fixtures and helpers
@pytest.fixture(scope="module")
def pyr():
    """The module's one adapter; its context is deleted when the module is done."""
    r = PyrenderRenderer()
    yield r
    r.close()


@pytest.fixture(scope="module")
def avail(pyr) -> tuple[bool, str]:
    return pyr.availability()


def ssim(a: np.ndarray, b: np.ndarray) -> float:
    return float(structural_similarity(
        np.clip(a, 0, 1), np.clip(b, 0, 1), gaussian_weights=True, sigma=1.5,
        use_sample_covariance=False, data_range=1.0, channel_axis=-1))


def mask_diff(f: Frame, g: Frame) -> int:
    """Pixels whose coverage differs (exactly: fractions too, for MSAA)."""
    return int(np.count_nonzero(f.aovs["mask"] != g.aovs["mask"]))


def both_covered(f: Frame, g: Frame) -> np.ndarray:
    return (f.aovs["mask"] > 0) & (g.aovs["mask"] > 0)


def depth_rel_err(f: Frame, g: Frame) -> float:
    m = both_covered(f, g)
    return float(np.max(np.abs(f.depth[m] - g.depth[m]) / g.depth[m]))


def color_err(f: Frame, g: Frame) -> np.ndarray:
    """Per-pixel max abs error over channels, linear RGB."""
    return np.abs(f.color.astype(np.float64) - g.color).max(axis=-1)


def both(pyr: PyrenderRenderer, scene: Scene) -> tuple[Frame, Frame, float]:
    """(pyrender frame, oracle frame, seconds of the second, warm, pyrender render)."""
    f = pyr.render(scene)
    t = time.perf_counter()
    f2 = pyr.render(scene)
    dt = time.perf_counter() - t
    assert np.array_equal(f.color, f2.color), "pyrender is deterministic"
    return f, oracle_render(scene), dt


def report(label: str, f: Frame, o: Frame, dt: float) -> None:
    e = color_err(f, o)
    print(f"\n{label}: mask diff {mask_diff(f, o)} px, ssim {ssim(f.color, o.color):.7f}, "
          f"max abs {e.max():.3g}, depth rel {depth_rel_err(f, o):.3g}, "
          f"{dt * 1e3:.1f} ms ({f.color.shape[1]}x{f.color.shape[0]})")


def rgb_cube_mesh(model: np.ndarray) -> Mesh:
    p, i, c = cube(1.2)
    return Mesh("rgb_cube", p, i, Material(kind="vertex_color"), colors=c, model=model)


CUBE_MODEL = compose(translate(0.1, -0.1, 0.0), rotate_x(0.7), rotate_y(0.6))
CUBE_CAMERA = Camera(eye=[0.5, 0.8, 2.6], target=[0, 0, 0], up=[0, 1, 0],
                     fov_y=np.radians(50), near=0.5, far=20.0)


def sphere_scene(shading: str = "phong", size: int = 256, **kw) -> Scene:
    p, i, n = icosphere(3)
    mat = Material(kind="blinn_phong", ka=[0.2, 0.1, 0.1], kd=[0.7, 0.4, 0.3],
                   ks=[0.5, 0.5, 0.5], shininess=kw.pop("shininess", 32.0), shading=shading,
                   specular_gate=kw.pop("specular_gate", False))
    cam = Camera(eye=[0, 0, 3.2], target=[0, 0, 0], up=[0, 1, 0], fov_y=np.radians(40))
    lights = kw.pop("lights", (PointLight([2.0, 2.5, 3.0], [12.0, 12.0, 12.0]),))
    return Scene("sphere", size, size, cam,
                 (Mesh("sphere", p, i, mat, normals=n, model=kw.pop("model", np.eye(4))),),
                 lights=lights, ambient=[0.3, 0.3, 0.3], background=BACKGROUND, **kw)


def grid_scene(samples: str, unit: float, amp: int, seed: int = 1) -> Scene:
    """64x64 px, 1 world unit = 1 px: a triangulated grid whose vertices sit on pixel
    centers, then move by multiples of ``unit`` px (at most ``amp`` units, never folding),
    each triangle its own color. Edges run exactly through samples, so the fill rule
    decides who owns them."""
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
    pos = np.concatenate([pts[tris.ravel()], np.zeros((tris.size, 1))], axis=1)
    col = np.repeat(rng.random((len(tris), 3)), 3, axis=0)
    mesh = Mesh("grid", pos, np.arange(len(pos)).reshape(-1, 3), Material(kind="vertex_color"),
                colors=col)
    cam = Camera(eye=[32, 32, 1], target=[32, 32, 0], up=[0, 1, 0], kind="orthographic",
                 ortho_height=64, near=0.5, far=2.0)
    return Scene("grid", 64, 64, cam, (mesh,), samples=samples)


# ---------------------------------------------------------------- 1. coverage
def test_unlit_triangle_coverage_point(pyr, avail):
    """One unlit triangle, 128x128, point sampling: 0 px of coverage differ (measured 0
    of 2,339 covered), the color is the material color exactly, depth rel err 0."""
    require(*avail)
    tri = Mesh("tri", [[-0.8, -0.6, 0.0], [0.7, -0.3, 0.0], [0.1, 0.75, 0.0]], [[0, 1, 2]],
               Material(kind="unlit", color=[0.2, 0.5, 0.9]))
    cam = Camera(eye=[0, 0, 3], target=[0, 0, 0], up=[0, 1, 0])
    scene = Scene("triangle", 128, 128, cam, (tri,), background=BACKGROUND)
    f, o, dt = both(pyr, scene)
    report("unlit triangle", f, o, dt)
    assert mask_diff(f, o) == 0
    assert set(np.unique(f.aovs["mask"])) <= {0.0, 1.0}  # single-sample: no MSAA
    m = f.aovs["mask"] > 0
    assert np.all(f.color[m] == np.float32([0.2, 0.5, 0.9]))
    assert np.all(f.color[~m] == BACKGROUND.astype(np.float32))
    assert np.all(np.isinf(f.depth[~m])) and np.all(np.isfinite(f.depth[m]))
    assert depth_rel_err(f, o) < 1e-5


@pytest.mark.parametrize("samples", ["point", "msaa4"])
@pytest.mark.parametrize("unit, amp", [(1 / 2, 4), (1 / 8, 16), (1 / 256, 512)])
def test_edge_exact_coverage_and_ownership(pyr, avail, samples, unit, amp):
    """Edges through samples: coverage and the owner of every sample equal the oracle's
    top-left rule (measured 0 px differing of 3,136 / 3,249 covered in all six cases)."""
    require(*avail)
    scene = grid_scene(samples, unit, amp)
    f, o, dt = both(pyr, scene)
    report(f"grid {samples} unit {unit:g}", f, o, dt)
    assert mask_diff(f, o) == 0
    assert int(np.count_nonzero(color_err(f, o) > 1e-5)) == 0  # same triangle owns each


@pytest.mark.parametrize("samples", ["point", "msaa4"])
def test_without_y_flip_edges_go_the_other_way(pyr, avail, samples, monkeypatch):
    """Why the adapter renders y-mirrored: unmirrored (pyrender's way; image rows flipped
    back here), llvmpipe applies its fill rule and sample pattern in memory order, which
    is upside down in image terms. Measured: 112 px (point, grid) and 160 px (msaa4,
    cube) differ; mirrored, 0."""
    require(*avail)
    from conformance.renderers.pyrender import gl_renderer

    monkeypatch.setattr(gl_renderer, "Y_FLIP", np.eye(4))
    scene = (grid_scene("point", 1 / 2, 4) if samples == "point" else
             Scene("cube", 128, 128, CUBE_CAMERA, (rgb_cube_mesh(CUBE_MODEL),),
                   samples="msaa4"))
    f = pyr.render(scene)
    f = Frame(f.color[::-1], f.depth[::-1], {"mask": f.aovs["mask"][::-1]})
    n = mask_diff(f, oracle_render(scene))
    print(f"\nunmirrored {samples}: {n} px of coverage differ")
    assert n > 50


# ---------------------------------------------------------------- 2. Blinn-Phong
def test_icosphere_blinn_phong_phong_shading(pyr, avail):
    """Icosphere (3 subdivisions, exact normals), one point light, ambient + diffuse +
    specular, Phong shading, 256x256. Measured: SSIM 1.0000000, max abs err 7.4e-4 (at
    steep silhouette triangles: llvmpipe interpolates from unsnapped vertices), mean
    2.5e-6, 0 px of coverage differ, depth rel err 4.2e-4; 7 ms warm. Values above 1
    are kept (linear, unclamped)."""
    require(*avail)
    scene = sphere_scene("phong", 256)
    f, o, dt = both(pyr, scene)
    report("icosphere phong", f, o, dt)
    assert ssim(f.color, o.color) >= 0.999
    e = color_err(f, o)
    assert e.max() < 2e-3
    assert e.mean() < 1e-5
    assert mask_diff(f, o) == 0
    assert f.color.max() > 1.0  # no clamp, no gamma
    assert np.all(f.color[f.aovs["mask"] == 0] == BACKGROUND.astype(np.float32))


def test_icosphere_gouraud(pyr, avail):
    """Lighting per vertex, colors interpolated. Measured: SSIM 1.0000000, max 7.9e-4."""
    require(*avail)
    f, o, dt = both(pyr, sphere_scene("gouraud", 256))
    report("icosphere gouraud", f, o, dt)
    assert ssim(f.color, o.color) >= 0.999
    assert color_err(f, o).max() < 2e-3
    assert mask_diff(f, o) == 0


def test_icosphere_flat(pyr, avail):
    """One normal and one shading point (the centroid) per face. Measured: SSIM
    0.9999976; all but 2 px within 1e-6; those 2 are silhouette pixels where the front
    and back faces nearly tie in depth and llvmpipe keeps the back one (error 0.065)."""
    require(*avail)
    f, o, dt = both(pyr, sphere_scene("flat", 256))
    report("icosphere flat", f, o, dt)
    assert ssim(f.color, o.color) >= 0.999
    e = color_err(f, o)
    assert int(np.count_nonzero(e > 1e-4)) <= 8
    assert mask_diff(f, o) == 0


@pytest.mark.parametrize("shading", ["phong", "gouraud", "flat"])
@pytest.mark.parametrize("gate", [False, True])
def test_five_colored_lights_nonuniform_scale(pyr, avail, shading, gate):
    """Five colored point lights (pyrender alone would keep 4), a non-uniformly scaled
    model (normals by the inverse transpose), the specular gate on and off, 128x128.
    Measured: SSIM >= 0.9999999, max abs err <= 4.1e-4, 0 px of coverage differ."""
    require(*avail)
    lights = (PointLight([2, 2.5, 3], [12, 6, 3]), PointLight([-3, 0.5, 1], [2, 5, 9]),
              PointLight([0, -3, -2], [4, 4, 4]), PointLight([0.5, 3, -1], [1, 2, 1]),
              PointLight([-1, -1, 3], [3, 1, 2]))
    scene = sphere_scene(shading, 128, lights=lights, specular_gate=gate,
                         model=compose(rotate_y(0.4), scale(1.2, 0.8, 1.0)))
    f, o, dt = both(pyr, scene)
    report(f"5 lights {shading} gate={gate}", f, o, dt)
    assert ssim(f.color, o.color) >= 0.999
    assert color_err(f, o).max() < 1e-3
    assert mask_diff(f, o) == 0


def test_specular_gate_is_honored(pyr, avail):
    """The seed's ungated specular lights pixels whose n.l <= 0; with the gate they get
    only ambient (+ other lights). Both pyrender images track the oracle's, and the two
    differ from each other where the gate bites (measured: 4,272 px)."""
    require(*avail)
    light = (PointLight([3.0, 0.0, -1.0], [6.0, 6.0, 6.0]),)  # grazing, from behind
    frames = {}
    for gate in (False, True):
        scene = sphere_scene("phong", 128, lights=light, specular_gate=gate, shininess=4.0)
        f, o, _ = both(pyr, scene)
        assert color_err(f, o).max() < 1e-3
        frames[gate] = f
    gated = np.abs(frames[False].color - frames[True].color).max(axis=-1) > 1e-3
    print(f"\nspecular gate changes {int(gated.sum())} px")
    assert gated.sum() > 0


# ---------------------------------------------------------------- 3. depth, interpolation
def test_rgb_cube_vertex_color_depth(pyr, avail):
    """A rotated RGB cube, vertex colors, perspective, 128x128. Measured: depth rel err
    2.1e-5 over pixels covered in both, color max abs err 6.5e-5, 0 px of coverage differ.
    Interpolated affinely (screen-space linear) the oracle's image would be off by up to
    0.106, so the match shows perspective-correct interpolation."""
    require(*avail)
    scene = Scene("rgb_cube", 128, 128, CUBE_CAMERA, (rgb_cube_mesh(CUBE_MODEL),),
                  background=BACKGROUND)
    f, o, dt = both(pyr, scene)
    report("rgb cube", f, o, dt)
    assert mask_diff(f, o) == 0
    assert depth_rel_err(f, o) < 1e-3
    e = color_err(f, o)
    assert e.max() < 1e-3
    # the oracle with affine interpolation: what a renderer without 1/w would give
    affine = oracle_render(scene, variant={"interpolation.perspective": "affine"})
    e_affine = color_err(f, affine)[both_covered(f, affine)]
    print(f"\naffine interpolation would differ by up to {e_affine.max():.3g}")
    assert e_affine.max() > 20 * e.max()


def test_orthographic_non_square(pyr, avail):
    """The cube through an orthographic camera, 160x128 (xmag = ymag * aspect). Measured:
    0 px of coverage differ, color max 9.1e-5, depth rel err 4.0e-5 (with another cube
    pose, steep faces reached 7.7e-4 and 6.1e-4)."""
    require(*avail)
    cam = Camera(eye=[0.5, 0.8, 2.6], target=[0, 0, 0], up=[0, 1, 0], kind="orthographic",
                 ortho_height=2.5, near=0.5, far=20.0)
    scene = Scene("ortho_cube", 160, 128, cam, (rgb_cube_mesh(CUBE_MODEL),))
    f, o, dt = both(pyr, scene)
    report("ortho cube", f, o, dt)
    assert mask_diff(f, o) == 0
    assert color_err(f, o).max() < 2e-3
    assert depth_rel_err(f, o) < 1e-3


def test_msaa4_cube(pyr, avail):
    """msaa4: coverage fractions, resolved colors and the nearest-sample depth equal the
    oracle's. Measured: 0 px of coverage differ (of 16,384), color max 6.2e-5, depth rel
    2.2e-5, no background/inf mismatch (a blit's depth resolve had 101)."""
    require(*avail)
    scene = Scene("rgb_cube_msaa4", 128, 128, CUBE_CAMERA, (rgb_cube_mesh(CUBE_MODEL),),
                  background=BACKGROUND, samples="msaa4")
    f, o, dt = both(pyr, scene)
    report("rgb cube msaa4", f, o, dt)
    assert mask_diff(f, o) == 0
    partial = (o.aovs["mask"] > 0) & (o.aovs["mask"] < 1)
    assert partial.sum() > 100  # edges really are antialiased
    assert color_err(f, o).max() < 1e-3
    assert np.array_equal(np.isinf(f.depth), np.isinf(o.depth))
    assert depth_rel_err(f, o) < 1e-3
    assert f.passes[-2:] == ["resolve", "readback"]


def test_near_clip(pyr, avail):
    """A floor running from behind the eye to far away, and a triangle straddling the
    near plane (vertex colors). Measured: 0 px of coverage differ, color max 4.3e-4 /
    2.5e-5, depth rel err 3.8e-4 / 2.5e-5; the oracle ran its clip pass."""
    require(*avail)
    colors = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 0]], float)
    floor = Mesh("floor", [[-4, 0, 6], [4, 0, 6], [4, 0, -30], [-4, 0, -30]],
                 [[0, 1, 2], [0, 2, 3]], Material(kind="vertex_color"), colors=colors)
    scenes = [
        Scene("floor", 160, 120, Camera(eye=[0, 1, 0], target=[0, 0.3, -5], up=[0, 1, 0],
                                        fov_y=np.radians(60), near=0.1, far=50.0), (floor,)),
        Scene("straddle", 128, 128,
              Camera(eye=[0, 0, 0.2], target=[0, 0, -1], up=[0, 1, 0], near=0.3, far=10.0),
              (Mesh("tri", [[-1, -0.5, 0.5], [1, -0.4, -3], [0.2, 0.8, -2]], [[0, 1, 2]],
                    Material(kind="vertex_color"), colors=colors[:3]),)),
    ]
    for scene in scenes:
        f, o, dt = both(pyr, scene)
        report(f"near clip {scene.name}", f, o, dt)
        assert "clip" in o.passes
        assert mask_diff(f, o) == 0
        assert color_err(f, o).max() < 2e-3
        assert depth_rel_err(f, o) < 1e-3


# ---------------------------------------------------------------- 4. textures
RNG_TEX = np.random.default_rng(7).random((8, 8, 3))


def pixel_quad_scene(tex: Texture, size: int, uv_lo=(0.013, 0.021), uv_hi=(1.137, 1.171),
                     **mat) -> Scene:
    """An unlit (or ``mat``) quad covering ``size`` x ``size`` px, its vertices on pixel
    corners (1 world unit = 1 px, orthographic), uv from ``uv_lo`` to ``uv_hi``."""
    s = float(size)
    p = np.array([[0, 0, 0], [s, 0, 0], [s, s, 0], [0, s, 0]], dtype=float)
    (u0, v0), (u1, v1) = uv_lo, uv_hi
    uv = np.array([[u0, v0], [u1, v0], [u1, v1], [u0, v1]])
    material = Material(kind=mat.pop("kind", "unlit"), texture=tex, **mat)
    mesh = Mesh("q", p, [[0, 1, 2], [0, 2, 3]], material, uvs=uv, normals=np.tile([0.0, 0.0, 1.0], (4, 1)))
    cam = Camera(eye=[s / 2, s / 2, 1], target=[s / 2, s / 2, 0], up=[0, 1, 0], kind="orthographic",
                 ortho_height=s, near=0.5, far=2.0)
    return Scene("quad", size, size, cam, (mesh,), **({"lights": (PointLight([s / 3, s / 2, s], [s * s] * 3),)}
                                                   if material.kind == "blinn_phong" else {}))


def test_texture_magnification_nearest_and_bilinear(pyr, avail):
    """A random 8x8 RGB32F texture magnified 12.5x (uv 0.013..1.137, off texel centers),
    repeat wrap. NEAREST: identical (measured 0 of 10,000 px). LINEAR: float32 rounding
    (measured max 1.1e-6): llvmpipe filters float textures with float weights. A model
    with 8-bit weights (common GPU hardware) is off by 3.2e-3, so the GL's weights are
    not 8-bit."""
    require(*avail)
    for mag, tol in (("nearest", 0.0), ("linear", 4e-6)):
        tex = Texture("t", RNG_TEX, min_filter="linear", mag_filter=mag, wrap="repeat")
        f, o, dt = both(pyr, pixel_quad_scene(tex, 100))
        report(f"magnification {mag}", f, o, dt)
        assert mask_diff(f, o) == 0
        assert color_err(f, o).max() <= tol
    uv = o.aovs["uv"]
    u, v = uv[..., 0] * 8 - 0.5, uv[..., 1] * 8 - 0.5
    q = 256.0  # bilinear with weights rounded to 8 bits
    uq = (np.floor(u) + np.round((u - np.floor(u)) * q) / q + 0.5) / 8
    vq = (np.floor(v) + np.round((v - np.floor(v)) * q) / q + 0.5) / 8
    e8 = np.abs(f.color - oracle_tx.sample_bilinear(RNG_TEX, uq, vq, "repeat")).max()
    print(f"  vs an 8-bit weight model: {e8:.3g}")
    assert e8 > 1e-3


@pytest.mark.parametrize("wrap", ["repeat", "clamp_to_edge", "mirrored_repeat", "clamp_to_border"])
def test_texture_wrap_modes_and_orientation(pyr, avail, wrap):
    """uv from -1.3 to 2.2 over a 96 px quad: every wrap mode of GL Table 8.20 as the
    oracle has it (clamp_to_border's border color 0). NEAREST identical, LINEAR to
    float32 (measured <= 1.2e-6). Orientation: the pixel at uv ~ (0.01, 0.01) is the
    texture's bottom-left texel (the oracle's image row 0 is the top)."""
    require(*avail)
    for mag, tol in (("nearest", 0.0), ("linear", 4e-6)):
        tex = Texture("t", RNG_TEX, min_filter="linear", mag_filter=mag, wrap=wrap)
        f, o, _ = both(pyr, pixel_quad_scene(tex, 96, uv_lo=(-1.3, -1.3), uv_hi=(2.2, 2.2)))
        assert mask_diff(f, o) == 0
        assert color_err(f, o).max() <= tol, f"{wrap} {mag}"
    tex = Texture("t", RNG_TEX, min_filter="nearest", mag_filter="nearest", wrap=wrap)
    f = pyr.render(pixel_quad_scene(tex, 80, uv_lo=(0.0, 0.0), uv_hi=(1.0, 1.0)))
    assert np.array_equal(f.color[-1, 0], RNG_TEX[-1, 0].astype(np.float32))  # bottom-left
    assert np.array_equal(f.color[0, -1], RNG_TEX[0, -1].astype(np.float32))  # top-right


@pytest.mark.parametrize("shading", ["phong", "flat"])
def test_texture_multiplies_kd(pyr, avail, shading):
    """Blinn-Phong with a texture as k_d (seed; oracle.pipeline.shading.shade_mesh), point-lit,
    NEAREST filtering (LOD-independent): Phong per pixel, flat at the face centroid with
    k_d per fragment. Measured max 1.8e-7 (phong), 1.2e-7 (flat)."""
    require(*avail)
    tex = Texture("t", RNG_TEX, min_filter="nearest", mag_filter="nearest", wrap="repeat")
    scene = pixel_quad_scene(tex, 96, kind="blinn_phong", shading=shading, ka=[0.2, 0.2, 0.2],
                             kd=[0.8, 0.7, 0.6], ks=[0.3, 0.3, 0.3], shininess=16.0)
    scene = Scene(scene.name, scene.width, scene.height, scene.camera, scene.meshes, lights=scene.lights,
                  ambient=[0.3, 0.3, 0.3])
    f, o, dt = both(pyr, scene)
    report(f"textured blinn-phong {shading}", f, o, dt)
    assert mask_diff(f, o) == 0
    assert color_err(f, o).max() < 5e-6
    untextured = pyr.render(Scene(scene.name, 96, 96, scene.camera, (Mesh(
        "q", scene.meshes[0].positions, scene.meshes[0].indices,
        Material(kind="blinn_phong", shading=shading, ka=[0.2] * 3, kd=[0.8, 0.7, 0.6], ks=[0.3] * 3,
                 shininess=16.0), normals=scene.meshes[0].normals),), lights=scene.lights, ambient=[0.3] * 3))
    assert color_err(f, untextured).max() > 0.1  # the texture really is in k_d


def _read_levels(name: int, sizes: list[tuple[int, int]]) -> list[np.ndarray]:
    from OpenGL import GL

    GL.glBindTexture(GL.GL_TEXTURE_2D, name)
    GL.glPixelStorei(GL.GL_PACK_ALIGNMENT, 1)
    out = []
    for lvl, (w, h) in enumerate(sizes):
        a = np.empty((h, w, 3), np.float32)
        GL.glGetTexImage(GL.GL_TEXTURE_2D, lvl, GL.GL_RGB, GL.GL_FLOAT, a)
        out.append(a[::-1].astype(np.float64))  # GL rows bottom first -> image order
    GL.glBindTexture(GL.GL_TEXTURE_2D, 0)
    return out


def test_uploaded_levels_are_the_oracles_pyramid(pyr, avail):
    """The adapter uploads oracle.texture.mip_pyramid level by level: read back, each
    level is the oracle's in float32, bit for bit (256^2 and an odd 13x7). For comparison,
    Mesa's glGenerateMipmap: a 2x2 box for power-of-two sizes (measured <= 8.4e-8 from
    the oracle's, float32 rounding) but not for odd sizes, where it takes one bilinear
    sample at each child texel's center (3x3 -> 1x1 is the center texel; measured up to
    0.44 from the oracle's area-weighted box on random data)."""
    require(*avail)
    from OpenGL import GL

    rng = np.random.default_rng(11)
    with prc.LOCK:
        osr = prc.shared_offscreen(8, 8)
        osr._platform.make_current()
        r = osr._renderer
        for h, w in ((256, 256), (7, 13)):
            img = rng.random((h, w, 3))
            tex = Texture("t", img, min_filter="linear_mipmap_linear")
            pyramid = oracle_tx.mip_pyramid(img)
            sizes = [(lv.shape[1], lv.shape[0]) for lv in pyramid]
            try:
                name = r._oracle_texture(tex)
                got = _read_levels(name, sizes)
            finally:
                GL.glDeleteTextures(list(r._oracle_gl_textures.values()))
                r._oracle_gl_textures = {}
            for g, want in zip(got, pyramid, strict=True):
                assert np.array_equal(g, want.astype(np.float32))
            name = int(GL.glGenTextures(1))
            GL.glBindTexture(GL.GL_TEXTURE_2D, name)
            GL.glPixelStorei(GL.GL_UNPACK_ALIGNMENT, 1)
            GL.glTexImage2D(GL.GL_TEXTURE_2D, 0, GL.GL_RGB32F, w, h, 0, GL.GL_RGB, GL.GL_FLOAT,
                            np.ascontiguousarray(img[::-1], dtype=np.float32))
            GL.glGenerateMipmap(GL.GL_TEXTURE_2D)
            gen = _read_levels(name, sizes)
            GL.glDeleteTextures([name])
            diff = max(float(np.abs(g - want).max()) for g, want in zip(gen, pyramid, strict=True))
            print(f"\n{w}x{h}: glGenerateMipmap vs the oracle's pyramid: max {diff:.3g}")
            assert diff < 2e-7 if (w, h) == (256, 256) else diff > 0.05


def test_llvmpipe_lambda_is_per_quad_with_piecewise_log2(pyr, avail, monkeypatch):
    """What llvmpipe's level of detail is, measured with a pyramid whose level k is the
    constant k (trilinear then returns lambda) on the canonical receding floor:
    lambda = 0.5 log2approx(rho^2), log2approx(x) = exponent + mantissa - 1, rho^2 =
    max(|ddx|^2, |ddy|^2) from the coarse differences of each 2x2 quad (ddx on its first
    memory row, ddy on its first column). Measured over 9,568 px: that model to 2.5e-4;
    the same with an exact log2 is up to 0.0431 higher, never lower (so lod_slack 0.05);
    the oracle's exact per-pixel lambda differs by -0.28..+0.24 (per-quad derivatives on
    a perspective floor): 1,260 px are outside GL's bounds at the analytic derivative
    even with the slack, and all are inside conformance.judging.texture_band.lod_interval, whose
    candidates are the quad differences."""
    require(*avail)
    from conformance.judging import texture_band as tb
    from conformance.scene import load_scene

    sc = load_scene("texture_minification_trilinear").scene
    tex = sc.meshes[0].material.texture
    o = oracle_render(sc)
    real = oracle_tx.mip_pyramid
    monkeypatch.setattr(oracle_tx, "mip_pyramid",
                        lambda image: [np.full_like(lv, float(k)) for k, lv in enumerate(real(image))])
    f = pyr.render(sc)
    monkeypatch.undo()
    lam_gl = f.color[..., 0].astype(np.float64)
    h, w = tex.image.shape[:2]
    q = len(real(tex.image)) - 1
    uv, duv = o.aovs["uv"], o.aovs["duv"]
    on = np.all(np.isfinite(duv), axis=-1)
    d = np.where(on[..., None], duv, 1.0) * (w, h, w, h)  # texels per pixel (1 off the floor)
    U, V = uv[..., 0] * w, uv[..., 1] * h
    H, W = U.shape
    exact = np.where(on, oracle_tx.mip_level(d[..., 0], d[..., 1], d[..., 2], d[..., 3]), np.nan)
    y0, x0 = np.meshgrid(np.arange(H) // 2 * 2, np.arange(W) // 2 * 2, indexing="ij")
    du_x, dv_x = U[y0, x0 + 1] - U[y0, x0], V[y0, x0 + 1] - V[y0, x0]
    du_y, dv_y = U[y0 + 1, x0] - U[y0, x0], V[y0 + 1, x0] - V[y0, x0]
    r2 = np.maximum(du_x**2 + dv_x**2, du_y**2 + dv_y**2)
    m, e = np.frexp(r2)
    model = 0.5 * ((e - 1) + (2 * m - 1))
    model_exact = 0.5 * np.log2(r2)
    sel = np.isfinite(exact) & np.isfinite(model) & (exact > 0.1) & (exact < q - 0.1) \
        & (model > 0.05) & (model < q - 0.05)
    err, err_exact = lam_gl - model, lam_gl - model_exact
    print(f"\n{sel.sum()} px: GL - model {err[sel].min():.2e}..{err[sel].max():.2e}; GL - exact-log2 model "
          f"{err_exact[sel].min():.4f}..{err_exact[sel].max():.4f}; GL - oracle "
          f"{(lam_gl - exact)[sel].min():.3f}..{(lam_gl - exact)[sel].max():.3f}")
    assert sel.sum() > 5000
    assert np.abs(err[sel]).max() < 2e-3
    assert -0.0435 < err_exact[sel].min() and err_exact[sel].max() < 2e-3
    assert np.abs(lam_gl - exact)[sel].max() > 0.1  # per-pixel exact lambda is not what GL uses
    xc, yc = tb.derivative_candidates(uv, duv)
    lo, hi = tb.lod_interval(xc, yc, (w, h), 0.0, tb.BandSettings().lod_slack)
    assert np.all((lo[sel] <= lam_gl[sel]) & (lam_gl[sel] <= hi[sel]))
    lo0, hi0 = oracle_tx.lod_bounds(d[..., 0], d[..., 1], d[..., 2], d[..., 3])
    print(f"  outside GL's bounds at the analytic derivative alone: "
          f"{int(np.count_nonzero(sel & ((lam_gl < lo0 - 0.05) | (lam_gl > hi0 + 0.05))))} px")


def test_anisotropic_filtering_is_applied(pyr, avail):
    """texture.anisotropic: LINEAR_MIPMAP_LINEAR plus TEXTURE_MAX_ANISOTROPY. At max
    anisotropy 1 the result is trilinear's bit for bit; at 16 it differs (measured max
    0.30). llvmpipe's anisotropic filter is EWA-like: on the canonical floor it is
    closer to the oracle's EWA (mean abs 0.015) than to the oracle's
    EXT_texture_filter_anisotropic probe average (0.074), both implementation choices
    the extension allows."""
    require(*avail)
    require("texture.anisotropic" in pyr.capabilities, "this GL has no anisotropic filtering extension")
    from conformance.scene import load_scene

    sc = load_scene("texture_minification_anisotropic").scene

    def with_tex(**kw) -> Scene:
        m = sc.meshes[0]
        tex = dataclasses.replace(m.material.texture, **kw)
        return dataclasses.replace(sc, meshes=(dataclasses.replace(m, material=dataclasses.replace(
            m.material, texture=tex)),))

    aniso = pyr.render(sc).color
    one = pyr.render(with_tex(max_anisotropy=1.0)).color
    tri = pyr.render(with_tex(min_filter="linear_mipmap_linear")).color
    assert np.array_equal(one, tri)
    assert np.abs(aniso - tri).max() > 0.1
    cov = oracle_render(sc).aovs["mask"] > 0
    e_ewa = np.abs(aniso - oracle_render(with_tex(min_filter="ewa")).color).max(-1)[cov].mean()
    e_ext = np.abs(aniso - oracle_render(sc).color).max(-1)[cov].mean()
    print(f"\nmean abs vs oracle EWA {e_ewa:.4f}, vs oracle EXT probes {e_ext:.4f}")
    assert e_ewa < e_ext


def test_unsupported_texture_filters_are_refused_and_na(pyr, avail):
    """bicubic (mag) and EWA (min) are not GL filters: render() refuses them with the
    reason, and the canonical scenes needing them are n/a (the adapter lacks the
    capability); a LOD bias GL would clamp is refused too."""
    require(*avail)
    from conformance.scene import load_scene

    for kw, word in ((dict(mag_filter="bicubic"), "bicubic"), (dict(min_filter="ewa"), "ewa"),
                     (dict(lod_bias=17.0), "MAX_TEXTURE_LOD_BIAS")):
        tex = Texture("t", RNG_TEX, **kw)
        with pytest.raises(ValueError, match=word):
            pyr.render(pixel_quad_scene(tex, 16))
    assert pyr.missing(load_scene("texture_magnification_bicubic").requires) == ["texture.bicubic"]
    assert pyr.missing(load_scene("texture_minification_ewa").requires) == ["texture.ewa"]
    assert pyr.missing(load_scene("texture_minification_trilinear").requires) == []


# ---------------------------------------------------------------- 5. availability, info
def test_availability_and_info(pyr, avail):
    """availability() creates the EGL context; info() names versions, GL strings and the
    sampling setup (here: llvmpipe (LLVM 15.0.6, 256 bits), 4.5 (Core Profile) Mesa
    22.3.6, GL_SAMPLE_POSITION (0.375,0.125) (0.875,0.375) (0.125,0.625) (0.625,0.875))."""
    ok, reason = avail
    require(ok, reason)
    assert (ok, reason) == (True, "")
    info = pyr.info()
    print("\n" + "\n".join(f"  {k}: {v}" for k, v in info.items()))
    assert info["pyrender"] == "0.1.45"
    assert info["PyOpenGL"]
    assert info["platform"] == "egl"
    assert info["GL_RENDERER"] and info["GL_VERSION"][0].isdigit()
    assert "GL_MULTISAMPLE disabled" in info["msaa"] and "msaa4" in info["msaa"]
    assert "RGBA32F" in info["framebuffer"]
    xy = re.findall(r"\(([0-9.]+),([0-9.]+)\)", info["msaa4_sample_positions"])
    assert len(xy) == 4 and all(0 <= float(v) <= 1 for p in xy for v in p)
    assert all(isinstance(v, str) for v in info.values())
    assert pyr.name == "pyrender"
    assert pyr.missing(["coverage", "msaa", "near_clip", "texture.mipmap_linear", "texture.bicubic"]) == [
        "texture.bicubic"]
    assert "RGB32F" in info["textures"] and "GL_MAX_TEXTURE_MAX_ANISOTROPY" in info["anisotropy"]


def test_unavailable_reason_names_what_to_install():
    """A platform that cannot give a context is reported, not raised, with the fix."""
    code = ("from conformance.renderers.pyrender import PyrenderRenderer as R;"
            "ok, why = R().availability(); print(ok); print(why)")
    env = dict(os.environ, PYOPENGL_PLATFORM="no-such-platform")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, text=True,
                         capture_output=True, timeout=120)
    assert out.returncode == 0, out.stderr
    ok, why = out.stdout.split("\n", 1)
    assert ok == "False"
    for word in ("libegl1", "libegl-mesa0", "libgl1-mesa-dri", "gfx-oracle[pyrender]"):
        assert word in why


FORK_CHILD = """
import os, numpy as np
from conformance.renderers.base import RendererUnavailable
from conformance.renderers.pyrender import PyrenderRenderer
from oracle.scene import Camera, Material, Mesh, Scene
tri = Mesh("t", [[-0.8, -0.6, 0], [0.7, -0.3, 0], [0.1, 0.75, 0]], [[0, 1, 2]],
           Material(kind="unlit"))
scene = Scene("t", 32, 32, Camera(eye=[0, 0, 3], target=[0, 0, 0], up=[0, 1, 0]), (tri,))
r = PyrenderRenderer()
a = r.render(scene)
pid = os.fork()
if pid == 0:
    try:
        r.render(scene)
        print("child rendered", flush=True)
    except RendererUnavailable as e:
        print("child unavailable:", r.availability()[0], str(e)[:40], flush=True)
    os._exit(0)
os.waitpid(pid, 0)
print("parent still renders:", np.array_equal(a.color, r.render(scene).color))
"""


def test_forked_child_is_unavailable_not_hung(avail):
    """After fork a child cannot render (llvmpipe hangs in glReadPixels, measured); the
    adapter says so at once, and the parent keeps rendering."""
    require(*avail)
    out = subprocess.run([sys.executable, "-c", FORK_CHILD], cwd=ROOT, text=True,
                         capture_output=True, timeout=120)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    assert lines[0].startswith("child unavailable: False pyrender: this process was fork")
    assert lines[1] == "parent still renders: True"


def test_import_is_lazy():
    """Importing the adapter does not import pyrender (or OpenGL)."""
    code = ("import sys, conformance.renderers.pyrender as m;"
            "print(m.PyrenderRenderer.name, 'pyrender' in sys.modules, 'OpenGL' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, text=True,
                         capture_output=True, timeout=60)
    assert out.stdout.split() == ["pyrender", "False", "False"], out.stderr


def test_capabilities_are_the_tested_ones(pyr, avail):
    """The class claims what the tests above and below check; an available instance adds
    texture.anisotropic exactly when the GL has an anisotropy extension (llvmpipe 22.3:
    GL_ARB_ and GL_EXT_texture_filter_anisotropic, max 16). Never bicubic or EWA."""
    assert PyrenderRenderer.capabilities == frozenset({
        "coverage", "depth", "perspective", "orthographic", "vertex_color", "unlit",
        "blinn_phong", "phong_shading", "gouraud_shading", "flat_shading", "msaa",
        "near_clip", "multiple_lights", "top_left_rule",
        "texture.nearest", "texture.bilinear", "texture.mipmap_nearest", "texture.mipmap_linear",
        "light.spot", "light.directional", "ao_map", "normal_map", "bump",
        "envmap.latlong", "envmap.sphere", "envmap.cube", "shadow_map", "ssaa"})
    require(*avail)
    aniso = prl.gl_texture_limits()["anisotropic"]
    assert pyr.capabilities == PyrenderRenderer.capabilities | ({"texture.anisotropic"} if aniso else set())
    assert not {"texture.bicubic", "texture.ewa"} & pyr.capabilities


# ---------------------------------------------------------------- contract and lifecycle
def test_one_context_shared_resized_and_recreated(pyr, avail):
    """Two adapters share the process's one OffscreenRenderer; sizes alternate; after
    close() the next render makes a new context and gives bit-identical results."""
    require(*avail)
    tri = Mesh("tri", [[-0.8, -0.6, 0.0], [0.7, -0.3, 0.0], [0.1, 0.75, 0.0]], [[0, 1, 2]],
               Material(kind="unlit", color=[1.0, 0.5, 0.25]))
    cam = Camera(eye=[0, 0, 3], target=[0, 0, 0], up=[0, 1, 0])
    small, big = (Scene("t", 64, 48, cam, (tri,)), Scene("t", 100, 80, cam, (tri,)))
    other = PyrenderRenderer()
    a = pyr.render(small)
    b = other.render(big)
    osr = prc.SHARED["osr"]
    c = pyr.render(small)
    assert prc.SHARED["osr"] is osr  # one renderer, resized
    assert a.color.shape == (48, 64, 3) and b.color.shape == (80, 100, 3)
    assert np.array_equal(a.color, c.color)
    other.close()
    assert "osr" not in prc.SHARED
    d = pyr.render(small)
    assert prc.SHARED["osr"] is not osr
    assert np.array_equal(a.color, d.color) and np.array_equal(a.depth, d.depth)
    assert mask_diff(a, oracle_render(small)) == 0


def test_frame_contract(pyr, avail):
    """Types and shapes of a Frame; background depth is inf; unsupported sampling raises."""
    require(*avail)
    scene = Scene("rgb_cube", 96, 64, CUBE_CAMERA, (rgb_cube_mesh(CUBE_MODEL),))
    f = pyr.render(scene)
    assert f.color.dtype == np.float32 and f.color.shape == (64, 96, 3)
    assert f.depth.dtype == np.float32 and f.depth.shape == (64, 96)
    assert f.aovs["mask"].dtype == np.float32 and f.aovs["mask"].shape == (64, 96)
    assert np.array_equal(np.isinf(f.depth), f.aovs["mask"] == 0)
    assert not np.isnan(f.color).any()
    assert f.passes == ["upload", "forward", "readback"]
    # msaa8/msaa2: llvmpipe's only count is 4; ssaa3: (i + 1/2) / 3 needs more than 8
    # subpixel bits (the oracle refuses it too: oracle.raster.offsets_to_fixed)
    for samples in ("msaa8", "msaa2", "ssaa3"):
        with pytest.raises(ValueError, match="samples"):
            pyr.render(Scene("x", 8, 8, CUBE_CAMERA, (rgb_cube_mesh(CUBE_MODEL),),
                             samples=samples))


def test_shaders_share_one_blinn_phong():
    """mesh.vert (Gouraud, flat) and mesh.frag (Phong) carry the same Blinn-Phong text."""
    def block(name: str) -> str:
        text = (prr.SHADER_DIR / name).read_text()
        start = text.index("// BEGIN SHARED BLINN-PHONG")
        return text[start:text.index("// END SHARED BLINN-PHONG")]

    assert block("mesh.vert") == block("mesh.frag")


# ---------------------------------------------------------------- 6. lights and maps
def _mixed_lights():
    from oracle.scene import DirectionalLight, SpotLight

    return (SpotLight([1.5, 2.0, 3.0], [0.0, 0.2, 0.0], [14.0, 12.0, 10.0], cutoff=0.3),
            DirectionalLight([-0.4, -0.6, -1.0], [0.6, 0.7, 0.9]),
            PointLight([-2.0, 1.0, 2.0], [3.0, 3.0, 3.0]))


@pytest.mark.parametrize("shading,limit", [("phong", 5e-4), ("gouraud", 5e-4), ("flat", 2e-5)])
def test_spot_and_directional_lights(pyr, avail, shading, limit):
    """light.spot (hard cone, I / r^2) and light.directional (l = -direction, no falloff)
    with a point light, in the scene's order. Measured on the icosphere: 0 px mask diff,
    max abs phong 1.5e-4, gouraud 1.1e-4 (one pixel each, on the spot's cone edge where
    float32 and float64 disagree on dot(-l, axis) >= cos(cutoff); all others < 4e-5),
    flat 3.1e-6."""
    require(*avail)
    sc = sphere_scene(shading, lights=_mixed_lights())
    f, o, dt = both(pyr, sc)
    report(f"lights {shading}", f, o, dt)
    e = color_err(f, o)
    assert mask_diff(f, o) == 0
    assert e.max() < limit
    assert np.count_nonzero(e > 1e-4) <= 2
    # the cone edge and the directional light are really there
    only_spot = pyr.render(dataclasses.replace(sc, lights=sc.lights[:1])).color
    assert (only_spot.max(-1) > 0.2).sum() > 100 and (only_spot.max(-1) < 0.07).sum() > 100


def test_ray_traced_shadows_and_solid_textures_are_refused(pyr, avail):
    """Ray-traced shadows and solid textures are not rendered: render() says so, and
    those scenes are n/a (no shadow.ray capability); mapped shadows are claimed."""
    require(*avail)
    from conformance.scene import load_scene
    from oracle.scene import DirectionalLight, Shadow

    sc = sphere_scene(lights=(DirectionalLight([0, -1, 0], [1, 1, 1], shadow=Shadow(method="ray")),))
    with pytest.raises(ValueError, match="ray-traced shadows"):
        pyr.render(sc)
    assert pyr.missing(load_scene("shadow_spot_map").requires) == []
    assert pyr.missing(load_scene("shadow_directional_exact").requires) == ["shadow.ray"]
    m = sc.meshes[0]
    solid = dataclasses.replace(m, material=dataclasses.replace(m.material, solid="marble"))
    with pytest.raises(ValueError, match="solid"):
        pyr.render(dataclasses.replace(sc, lights=(), meshes=(solid,)))


@pytest.mark.parametrize("name,limit", [
    ("ao_map", 5e-5), ("envmap_latlong", 2e-4), ("envmap_sphere_map", 1e-4),
    ("normal_mapping", 3e-4), ("bump_mapping", 1e-4)])
def test_map_scenes(pyr, avail, name, limit):
    """ao_map (red channel, bilinear, wrap, scales ka Ia), envmap_latlong and
    envmap_sphere_map (reflect(-v, n), sphere map in eye space, level 0 with the map's
    filter), normal_mapping and bump_mapping (per-face T, B on unshared vertices, TBN
    Gram-Schmidt, bilinear samples one texel forward). Measured max abs: ao 9.0e-6,
    latlong 3.3e-5, sphere 1.1e-5, normal 6.3e-5, bump 1.8e-5; 0 px mask diff."""
    require(*avail)
    from conformance.scene import load_scene

    sc = load_scene(name).scene
    f, o, dt = both(pyr, sc)
    report(name, f, o, dt)
    assert mask_diff(f, o) == 0
    assert color_err(f, o).max() < limit
    assert ssim(f.color, o.color) > 0.9999


def test_cube_envmap_differs_only_on_ties(pyr, avail):
    """envmap.cube (faces stacked in one 2-D texture, texelFetch bilinear clamped inside
    each face, GL Table 8.19 with near-ties within CUBE_TIE to z, then y, then x). On
    envmap_cube_reflection every pixel off by more than 1e-3 is a tie of the oracle's own
    r: the float64 gap between its two largest |components| below 1e-12 (measured: 68 such
    px, gaps <= 6.3e-16, the next smallest 7.6e-4), which GL leaves to the implementation;
    pyrender decides them by the oracle's tie rule (measured: it agrees on all 68) and
    agrees to 4.1e-5 (p99.9) elsewhere. The tie pixels are recomputed here from the oracle's AOVs (position from
    face_id and bary, the interpolated normal), not from either image."""
    require(*avail)
    from conformance.scene import load_scene
    from oracle import envmap
    from oracle.vector import normalize

    sc = load_scene("envmap_cube_reflection").scene
    f, o = pyr.render(sc), oracle_render(sc)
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
    assert pyr.missing(sc.requires) == []


# ---------------------------------------------------------------- 7. shadow maps
def test_light_matrix_is_the_oracles():
    """The adapter's GL light matrices (gluLookAt, glOrtho, gluPerspective written out in
    conformance.renderers.pyrender.light_view_projection) are the oracle's light_matrix up to its
    mirrored z, diag(1, 1, -1, 1): same window x, y and depth (z_ndc + 1) / 2 = (1 - z') / 2.
    Cases: the library's directional and spot lights, a light straight down (up = +z)."""
    from conformance.scene import load_scene
    from oracle.lighting import light_matrix
    from oracle.scene import DirectionalLight, Shadow, SpotLight

    lights = [load_scene(n).scene.lights[0] for n in ("shadow_directional_map", "shadow_spot_map")]
    lights += [DirectionalLight([0.0, -1.0, 0.0], [1, 1, 1], shadow=Shadow(extent=2.0, distance=5.0,
                                                                           near=1.0, far=9.0)),
               SpotLight([0.3, 3.0, -0.2], [0.3, 0.0, -0.2], [1, 1, 1], cutoff=0.4,
                         shadow=Shadow(near=0.5, far=6.0))]
    for light in lights:
        mirror = np.diag([1.0, 1.0, -1.0, 1.0])
        assert np.allclose(mirror @ prs.light_view_projection(light), light_matrix(light),
                           rtol=0, atol=1e-12), light


def _shadow_test_scene(kind: str, shading: str, pcf: int, size: int = 96) -> Scene:
    """A floor (a 16 x 16 grid at y = 0) and a floating quad at y = 1, light straight down.

    Directional: extent 4 over a 64^2 map, texels 1/8 world unit; spot at y = 3 with
    cutoff 45 degrees, so the quad (2 below the light) maps x -> 16 x + 32 texels. The
    quad's corners are multiples of 1/16 (1/8 for the directional map): its edges lie on
    texel boundaries, every texel centre half a texel from them, and no point of the floor
    is within the bias of the quad: the GL map and the oracle's can only agree."""
    from oracle.primitives import grid
    from oracle.scene import DirectionalLight, Shadow, SpotLight

    gp, gi, _ = grid(6.0, 6.0, 16)
    floor_model = rotate_x(-np.pi / 2)  # the grid faces +z; turned to face +y
    quad = np.array([[-0.5, 1.0, -0.25], [0.75, 1.0, -0.25], [0.75, 1.0, 1.0], [-0.5, 1.0, 1.0]])
    mat = Material(kind="blinn_phong", ka=[0.1, 0.1, 0.1], kd=[0.7, 0.6, 0.5], ks=[0.3, 0.3, 0.3],
                   shininess=20.0, shading=shading)
    meshes = (Mesh("floor", gp, gi, mat, normals=np.tile([0.0, 0.0, 1.0], (len(gp), 1)), model=floor_model),
              Mesh("quad", quad, np.array([[0, 1, 2], [0, 2, 3]]), mat,
                   normals=np.tile([0.0, 1.0, 0.0], (4, 1))))
    shadow = Shadow(size=64, constant_bias=0.002, slope_bias=1.5, pcf=pcf, near=0.5, far=8.0,
                    extent=4.0, center=np.zeros(3), distance=4.0)
    if kind == "directional":
        light = DirectionalLight([0.0, -1.0, 0.0], [1.0, 1.0, 1.0], shadow=shadow)
    else:
        light = SpotLight([0.0, 3.0, 0.0], [0.0, 0.0, 0.0], [9.0, 9.0, 9.0], cutoff=np.pi / 4, shadow=shadow)
    cam = Camera(eye=[0.4, 3.5, 4.0], target=[0.0, 0.0, 0.3], up=[0, 1, 0], fov_y=np.radians(50))
    return Scene("shadow_test", size, size, cam, meshes, lights=(light,), ambient=[1.0, 1.0, 1.0],
                 background=BACKGROUND)


def _unshadowed(scene: Scene) -> Scene:
    return dataclasses.replace(scene, lights=tuple(dataclasses.replace(li, shadow=None) for li in scene.lights))


@pytest.mark.parametrize("pcf", [1, 3])
@pytest.mark.parametrize("shading", ["phong", "gouraud", "flat"])
@pytest.mark.parametrize("kind", ["directional", "spot"])
def test_shadow_map_matches_the_oracle_where_nothing_is_within_bias(pyr, avail, kind, shading, pcf):
    """Seed "Shadow mapping" through the adapter's shadow pass and mesh.vert/mesh.frag's
    lookup (visibility at the fragment, the vertex or the centroid, with the shading
    frequency): where no texel centre is near an occluder edge and no surface within the
    bias of an occluder, the shadow's effect (unshadowed minus shadowed image) equals the
    oracle's up to float32 shading (measured max 1.2e-6; a single misclassified pixel would
    be off by the light's whole term), and so do the images (measured max 9.5e-7 but for
    one flat-shaded floor pixel, 3.3e-4, the same without shadows: a specular highlight at
    a centroid in float32). The shadow is really there (>= 300 px darker than unshadowed,
    100 with Gouraud), and PCF 3 differs from 1 (not with flat shading: the centroids are
    far from the shadow's edges)."""
    require(*avail)
    sc = _shadow_test_scene(kind, shading, pcf)
    f, o, dt = both(pyr, sc)
    report(f"shadow {kind} {shading} pcf {pcf}", f, o, dt)
    assert f.passes == ["upload", "shadow_map:0:64", "forward", "readback"]
    assert mask_diff(f, o) == 0
    lit, lit_o = pyr.render(_unshadowed(sc)), oracle_render(_unshadowed(sc))
    effect = np.abs((lit.color - f.color).astype(np.float64) - (lit_o.color - o.color)).max(axis=-1)
    assert effect.max() < 2e-5
    e = color_err(f, o)
    assert e.max() < 1e-3 and np.count_nonzero(e > 2e-5) <= 2
    darker = (lit.color - f.color).max(axis=-1) > 0.02
    assert darker.sum() >= 300 if shading != "gouraud" else darker.sum() >= 100
    if pcf == 3 and shading != "flat":
        hard = pyr.render(dataclasses.replace(sc, lights=(dataclasses.replace(
            sc.lights[0], shadow=dataclasses.replace(sc.lights[0].shadow, pcf=1)),)))
        assert np.count_nonzero(np.abs(hard.color - f.color).max(axis=-1) > 0.02) >= 20


def test_outside_the_map_is_lit(pyr, avail):
    """oracle.shadow.shadow_map_visibility: points outside the light's frustum are lit (a
    CLAMP_TO_BORDER map of depth 1). A small map extent (0.625: the map covers x, z in
    [-0.625, 0.625] of the floor's [-3, 3]) leaves most of the floor outside; with part of the
    quad (x in [-0.5, 0.75], z in [-0.25, 1]) outside too, the images still agree with the oracle."""
    require(*avail)
    sc = _shadow_test_scene("directional", "phong", 1)
    light = sc.lights[0]
    sc = dataclasses.replace(sc, lights=(dataclasses.replace(
        light, shadow=dataclasses.replace(light.shadow, extent=0.625)),))
    f, o, _ = both(pyr, sc)
    assert mask_diff(f, o) == 0
    assert color_err(f, o).max() < 2e-5
    lit = pyr.render(_unshadowed(sc))
    darker = (lit.color - f.color).max(axis=-1) > 0.02
    assert 50 <= darker.sum() < ((lit.color - pyr.render(_shadow_test_scene(
        "directional", "phong", 1)).color).max(axis=-1) > 0.02).sum()


def _capture_shadow_maps(monkeypatch) -> list[np.ndarray]:
    """Wrap the renderer's shadow pass so that each render's map texture is read back."""
    from conformance.renderers.pyrender.gl_renderer import OracleGLRenderer as cls
    maps: list[np.ndarray] = []
    original = cls._oracle_shadow_pass

    def capture(self, plan):
        original(self, plan)
        maps.append(self.oracle_read_shadow_maps())

    monkeypatch.setattr(cls, "_oracle_shadow_pass", capture)
    return maps


@pytest.mark.parametrize("name", ["shadow_map_resolution", "shadow_spot_map"])
def test_shadow_map_texels_are_the_oracles_depth_map(pyr, avail, monkeypatch, name):
    """The GL map itself against oracle.shadow.depth_map (the same triangles and matrix):
    texels covered by one map and not the other are rare (the oracle counts texel centres
    on an edge for every triangle and tests float64 edges; llvmpipe snaps vertices to
    1/256 texel and applies its fill rule; measured 0 of 4,096 and 0 of 1,048,576); where
    both are covered the depth agrees to float32 but where the two depth tests picked other
    triangles at an edge (measured 1 texel of the 64^2 map, 0.036 off); the slope m agrees
    to the float32 rounding of the quad differences (measured median 9e-5, p99 1.6e-4
    relative) but on texels at the ball's shared edges, where both triangles are within
    5e-6 in depth and GL's test kept the other (4 of 777,930 texels, m off by up to 7x)."""
    require(*avail)
    from conformance.scene import load_scene
    from oracle.lighting import light_matrix
    from oracle.shadow import depth_map

    sc = load_scene(name).scene
    maps = _capture_shadow_maps(monkeypatch)
    pyr.render(sc)
    assert len(maps) == 1
    gl = maps[0][::-1]  # image order, row 0 at the top, as the oracle's maps
    tris = np.concatenate([(np.c_[m.positions, np.ones(len(m.positions))] @ m.model.T)[:, :3][m.indices]
                           for m in sc.meshes])
    depth, slope = depth_map(tris, light_matrix(sc.lights[0]), sc.lights[0].shadow.size)
    cov_gl, cov_or = gl[..., 0] < 1.0, depth < 1.0
    differ = int(np.count_nonzero(cov_gl != cov_or))
    both_cov = cov_gl & cov_or
    dz = np.abs(gl[..., 0] - depth)[both_cov]
    same = both_cov & (np.abs(gl[..., 0] - depth) < 1e-5)
    rel = np.abs(gl[..., 1] - slope)[same] / slope[same]
    print(f"\n{name}: coverage differs on {differ} of {depth.size} texels, depth max {dz.max():.3g}, "
          f"slope rel max {rel.max():.3g} (p99 {np.quantile(rel, 0.99):.3g}), "
          f"{np.count_nonzero(both_cov & ~same)} texels with another winner")
    assert cov_or.sum() > 0.1 * depth.size
    assert differ <= 1e-4 * depth.size
    assert np.quantile(dz, 0.999) < 1e-6
    assert np.count_nonzero(rel > 1e-2) <= 1e-4 * rel.size and np.quantile(rel, 0.99) < 1e-3
    assert np.all(gl[~cov_gl] == [1.0, 0.0])  # cleared as glClearDepth: depth 1, slope 0


@pytest.mark.parametrize("name", ["shadow_acne", "shadow_directional_map", "shadow_map_resolution",
                                  "shadow_peter_panning", "shadow_spot_map"])
def test_library_shadow_scenes(pyr, avail, name):
    """The five shadow-map scenes: measured 0 px coverage diff, 0 px whose shadow differs
    from the oracle's (acne 6,860 shadowed px, directional 381, resolution 286, spot 497),
    max abs 1.1e-5 (float32 shading). The bounds allow a few misclassified texels near
    shadow edges (GL's map rasterization is not the oracle's), at most 0.1% of the image."""
    require(*avail)
    from conformance.scene import load_scene

    sc = load_scene(name).scene
    f, o, dt = both(pyr, sc)
    report(name, f, o, dt)
    assert mask_diff(f, o) == 0
    dark_f = (pyr.render(_unshadowed(sc)).color - f.color).max(axis=-1) > 0.02
    dark_o = (oracle_render(_unshadowed(sc)).color - o.color).max(axis=-1) > 0.02
    assert dark_o.sum() > 200
    assert np.count_nonzero(dark_f != dark_o) <= 1e-3 * dark_o.size
    e = color_err(f, o)
    assert np.count_nonzero(e > 1e-4) <= 1e-3 * e.size
    assert np.quantile(e, 0.99) < 1e-5


# ---------------------------------------------------------------- 8. supersampling
@pytest.mark.parametrize("samples", ["ssaa2", "ssaa4", "ssaa8"])
def test_ssaa_is_the_oracles_ordered_grid(pyr, avail, samples):
    """ssaaK: K-times larger point sampling (pixel centres at the ordered grid's (i + 1/2) / K),
    vertices snapped to the oracle's 1/256 output pixel in mesh.vert, box average; depth and
    eye depth of the nearest sample. On the RGB cube: 0 px coverage diff (fractions exact:
    without the snap 1, 3 and 13 px differ by one sample), max abs color 1.6e-4 and depth
    relative 5.1e-5, 5.1e-5, 2.8e-4 for K = 2, 4, 8 (attributes interpolate on the snapped
    triangle, the oracle's on the exact one: a shift below 1/512 px; near edge-on faces,
    as in point sampling, up to ~6e-4). The mask takes fractional values (95 px with
    K = 2), so edges are really supersampled."""
    require(*avail)
    scene = Scene("rgb_cube", 96, 64, CUBE_CAMERA, (rgb_cube_mesh(CUBE_MODEL),), samples=samples)
    f, o, dt = both(pyr, scene)
    report(f"cube {samples}", f, o, dt)
    k = int(samples[4:])
    assert f.passes == ["upload", "forward", f"downsample:{k}x{k}", "readback"]
    assert mask_diff(f, o) == 0
    frac = (f.aovs["mask"] > 0) & (f.aovs["mask"] < 1)
    assert frac.sum() > 80
    assert set(np.unique(f.aovs["mask"] * k * k)) <= set(range(k * k + 1))
    assert color_err(f, o).max() < 1e-3
    assert np.array_equal(np.isinf(f.depth), np.isinf(o.depth))
    assert depth_rel_err(f, o) < 1e-3


def test_jaggies_ssaa4_scene(pyr, avail):
    """The library's jaggies_ssaa4 (unlit, max_abs 1e-6 for every renderer): measured 0."""
    require(*avail)
    from conformance.scene import load_scene

    sc = load_scene("jaggies_ssaa4").scene
    f, o, _ = both(pyr, sc)
    assert mask_diff(f, o) == 0
    assert color_err(f, o).max() <= 1e-6
    assert len(np.unique(f.color[..., 0])) > 10  # intermediate values along the edge


def test_two_shadowed_lights_share_the_map_texture(pyr, avail):
    """Two shadow-mapped lights of different map sizes (64^2 directional, 32^2 spot with
    PCF 3) and an unshadowed point light: the maps are bands of one texture (rows 0-63,
    64-95; _shadow_plan), each light's lookup reads its own band. The shadow effect equals
    the oracle's (measured max 1.2e-6), and each light's shadow is really there."""
    require(*avail)
    from oracle.scene import PointLight as Pt

    d = _shadow_test_scene("directional", "phong", 1)
    s = _shadow_test_scene("spot", "phong", 3)
    spot = dataclasses.replace(s.lights[0], shadow=dataclasses.replace(s.lights[0].shadow, size=32))
    dirl = dataclasses.replace(d.lights[0], intensity=np.array([0.5, 0.5, 0.5]))
    sc = dataclasses.replace(d, lights=(dirl, Pt([2.0, 2.0, 2.0], [2.0, 2.0, 2.0]), spot))
    f, o, dt = both(pyr, sc)
    report("two shadowed lights", f, o, dt)
    assert f.passes == ["upload", "shadow_map:0:64", "shadow_map:2:32", "forward", "readback"]
    assert o.passes.count("shadow_map:0:64") == 1 and o.passes.count("shadow_map:2:32") == 1
    lit, lit_o = pyr.render(_unshadowed(sc)), oracle_render(_unshadowed(sc))
    effect = np.abs((lit.color - f.color).astype(np.float64) - (lit_o.color - o.color)).max(axis=-1)
    assert mask_diff(f, o) == 0 and effect.max() < 2e-5
    for k in (0, 2):  # each light alone shadowed: its own shadow darkens pixels
        one = tuple(li if i == k else dataclasses.replace(li, shadow=None) for i, li in enumerate(sc.lights))
        g = pyr.render(dataclasses.replace(sc, lights=one))
        assert ((lit.color - g.color).max(axis=-1) > 0.02).sum() >= 100


# ---------------------------------------------------------------- 9. GL limits and resources
def _gl_int(name: str) -> list[int]:
    """glGetIntegerv of the shared context, straight from PyOpenGL (not the adapter's cache)."""
    from OpenGL import GL

    prc.shared_offscreen(8, 8)._platform.make_current()
    return [int(v) for v in np.asarray(GL.glGetIntegerv(getattr(GL, name))).ravel()]


def _strip_scene(width: int, height: int, samples: str) -> Scene:
    """An orthographic width x height image (1 world unit = 1 px) with an unlit triangle
    over its left half, so that coverage along the hypotenuse is fractional under ssaa."""
    tri = Mesh("tri", [[0.0, 0.0, 0.0], [width / 2, 0.0, 0.0], [0.0, float(height), 0.0]], [[0, 1, 2]],
               Material(kind="unlit", color=[0.25, 0.5, 1.0]))
    cam = Camera(eye=[width / 2, height / 2, 1.0], target=[width / 2, height / 2, 0.0], up=[0, 1, 0],
                 kind="orthographic", ortho_height=float(height), near=0.5, far=2.0)
    return Scene("strip", width, height, cam, (tri,), samples=samples)


def _forbid_allocation(monkeypatch) -> None:
    """Any framebuffer or shadow-pass allocation fails the test: the limits must be checked first."""
    from conformance.renderers.pyrender.gl_renderer import OracleGLRenderer as cls

    def allocated(*args, **kwargs):
        raise AssertionError("the adapter allocated GL targets for a scene beyond the GL's limits")

    monkeypatch.setattr(cls, "_make_fbo", allocated)
    monkeypatch.setattr(cls, "_oracle_shadow_pass", allocated)


def test_ssaa_framebuffer_beyond_the_gl_limit_is_a_value_error(pyr, avail, monkeypatch):
    """ssaaK renders W K x H K (section 8). GL 4.6 9.2.4 / 13.6.1: a renderbuffer beyond
    GL_MAX_RENDERBUFFER_SIZE is INVALID_VALUE, a viewport beyond GL_MAX_VIEWPORT_DIMS is
    clamped. One pixel wider than limit / 16 at ssaa16 is refused with a ValueError naming the
    image size, the ssaa factor and the limit, before any target is allocated (measured here:
    both limits 16384, so 1025 px x 16 = 16400). Exactly limit / 16 still renders, with the
    oracle's coverage (0 px differ)."""
    require(*avail)
    limit = min(_gl_int("GL_MAX_RENDERBUFFER_SIZE")[0], *_gl_int("GL_MAX_VIEWPORT_DIMS"))
    width = limit // 16 + 1
    with monkeypatch.context() as m:
        _forbid_allocation(m)
        with pytest.raises(ValueError) as err:
            pyr.render(_strip_scene(width, 1, "ssaa16"))
    msg = str(err.value)
    assert f"{width}x1" in msg and "ssaa16" in msg and f"{16 * width}x16" in msg
    assert str(limit) in msg and "GL_MAX_RENDERBUFFER_SIZE" in msg
    at = _strip_scene(limit // 16, 1, "ssaa16")
    f = pyr.render(at)
    o = oracle_render(at)
    assert mask_diff(f, o) == 0
    assert np.count_nonzero((f.aovs["mask"] > 0) & (f.aovs["mask"] < 1)) > 100


def test_shadow_maps_beyond_the_gl_texture_limit_are_a_value_error(pyr, avail, monkeypatch):
    """The shadow-mapped lights share one texture, a band of shadow.size rows each
    (_shadow_plan): enough 8192^2 maps (shadow.size's maximum) to exceed GL_MAX_TEXTURE_SIZE
    (GL 4.6 8.5: INVALID_VALUE) are refused, naming shadow.size and the limit, before the
    shadow pass allocates anything (measured: limit 16384, 3 maps = 24576 rows)."""
    require(*avail)
    from oracle.scene import Shadow, SpotLight

    limit = min(_gl_int("GL_MAX_TEXTURE_SIZE")[0], _gl_int("GL_MAX_RENDERBUFFER_SIZE")[0])
    n = limit // 8192 + 1
    require(n <= prs.MAX_SHADOW_MAPS, f"GL_MAX_TEXTURE_SIZE {limit} holds {prs.MAX_SHADOW_MAPS} 8192^2 maps")
    light = SpotLight([0.0, 3.0, 0.5], [0.0, 0.0, 0.0], [1.0] * 3, shadow=Shadow(size=8192))
    sc = dataclasses.replace(_strip_scene(8, 8, "point"), lights=(light,) * n)
    with monkeypatch.context() as m:
        _forbid_allocation(m)
        with pytest.raises(ValueError) as err:
            pyr.render(sc)
    msg = str(err.value)
    assert "shadow.size" in msg and str(limit) in msg and f"8192x{8192 * n}" in msg


def test_check_sizes_against_each_gl_limit():
    """_check_sizes against made-up limits, each clause of GL 4.6 in turn: the forward target
    is bounded by GL_MAX_RENDERBUFFER_SIZE and GL_MAX_VIEWPORT_DIMS (per axis), msaa4's
    multisample depth textures also by GL_MAX_TEXTURE_SIZE; a shadow map's viewport by
    GL_MAX_VIEWPORT_DIMS; every uploaded image by GL_MAX_TEXTURE_SIZE (a cube map as 6 N rows)."""
    from oracle.scene import EnvironmentMap, Shadow, SpotLight

    limits = {"max_renderbuffer_size": 64, "max_texture_size": 56, "max_viewport_dims": (48, 40)}

    def check(sc: Scene, grid: int = 1, samples: int = 1, **overrides) -> None:
        prl.check_sizes(sc, grid, samples, prs.shadow_plan(sc), {**limits, **overrides})

    check(_strip_scene(48, 40, "point"))
    for w, h in ((49, 40), (48, 41)):
        with pytest.raises(ValueError, match="GL_MAX_VIEWPORT_DIMS 48x40"):
            check(_strip_scene(w, h, "point"))
    check(_strip_scene(12, 10, "ssaa4"), grid=4)
    with pytest.raises(ValueError, match=r"13x10 x the ssaa4 grid 4 = 52x40"):
        check(_strip_scene(13, 10, "ssaa4"), grid=4)
    check(_strip_scene(32, 32, "msaa4"), samples=4, max_texture_size=32)
    check(_strip_scene(33, 8, "point"), max_texture_size=32)  # renderbuffers only
    with pytest.raises(ValueError, match="GL_MAX_TEXTURE_SIZE 32"):
        check(_strip_scene(33, 8, "msaa4"), samples=4, max_texture_size=32)
    check(_strip_scene(8, 8, "point"), max_renderbuffer_size=8)
    with pytest.raises(ValueError, match="GL_MAX_RENDERBUFFER_SIZE 8"):
        check(_strip_scene(8, 9, "point"), max_renderbuffer_size=8)
    spot = SpotLight([0.0, 3.0, 0.5], [0.0, 0.0, 0.0], [1.0] * 3, shadow=Shadow(size=40))
    check(dataclasses.replace(_strip_scene(8, 8, "point"), lights=(spot,)))
    big = dataclasses.replace(spot, shadow=Shadow(size=41))
    with pytest.raises(ValueError, match="shadow.size 41 is beyond this GL's GL_MAX_VIEWPORT_DIMS"):
        check(dataclasses.replace(_strip_scene(8, 8, "point"), lights=(big,)))
    with pytest.raises(ValueError, match=r"shadow.size 40 \+ 40.*40x80 texture.*limit 56"):
        check(dataclasses.replace(_strip_scene(8, 8, "point"), lights=(spot, spot)))
    base = _strip_scene(8, 8, "point")
    tri = base.meshes[0]
    tex = Texture("t", np.zeros((4, 33, 3)))
    with pytest.raises(ValueError, match="material.texture is 33x4"):
        check(dataclasses.replace(base, meshes=(dataclasses.replace(
            tri, material=dataclasses.replace(tri.material, texture=tex), uvs=np.zeros((3, 2))),)),
              max_texture_size=32)
    cube_env = EnvironmentMap("c", "cube", np.zeros((6, 6, 6, 3)))  # 36 rows as uploaded
    with pytest.raises(ValueError, match="material.environment is 6x36"):
        check(dataclasses.replace(base, meshes=(dataclasses.replace(
            tri, material=dataclasses.replace(tri.material, environment=cube_env)),)), max_texture_size=32)


def test_shadow_pass_deletes_its_objects_when_a_gl_call_fails(pyr, avail, monkeypatch):
    """A GL error in the shadow pass (here: glRenderbufferStorage raising, as PyOpenGL does on
    GL_OUT_OF_MEMORY) propagates, and every name the pass generated is deleted again:
    glIsRenderbuffer / glIsFramebuffer / glIsVertexArray / glIsBuffer are false for all of them
    (GL 4.6: a deleted name is no longer an object), and the next render works."""
    require(*avail)
    from OpenGL import GL

    sc = _shadow_test_scene("spot", "phong", 1, size=16)
    made: dict[str, list[int]] = {}
    for gen in ("glGenRenderbuffers", "glGenFramebuffers", "glGenVertexArrays", "glGenBuffers"):
        original = getattr(GL, gen)

        def record(n, *args, _original=original, _gen=gen):
            name = _original(n, *args)
            made.setdefault(_gen, []).append(int(name))
            return name

        monkeypatch.setattr(GL, gen, record)

    def fail(*args):
        raise GL.GLError(err=GL.GL_OUT_OF_MEMORY, result=None, cArguments=args, description=b"out of memory")

    monkeypatch.setattr(GL, "glRenderbufferStorage", fail)
    with pytest.raises(GL.GLError):
        pyr.render(sc)
    monkeypatch.undo()
    assert made.get("glGenRenderbuffers"), "the shadow pass generated its depth renderbuffer"
    is_object = {"glGenRenderbuffers": GL.glIsRenderbuffer, "glGenFramebuffers": GL.glIsFramebuffer,
                 "glGenVertexArrays": GL.glIsVertexArray, "glGenBuffers": GL.glIsBuffer}
    for gen, names in made.items():
        assert not any(is_object[gen](name) for name in names), (gen, names)
    f, o = pyr.render(sc), oracle_render(sc)
    assert mask_diff(f, o) == 0
