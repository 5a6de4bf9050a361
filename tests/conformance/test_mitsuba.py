"""The Mitsuba 3 adapter against the oracle, rendering with Mitsuba for real.

Each test builds a scene with :mod:`oracle.scene`, renders it with Mitsuba and with
:func:`oracle.pipeline.render`, and asserts a measured margin. The measured values are
printed (``pytest -s``) and recorded in the docstrings of the tests.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import pickle
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from skimage.metrics import structural_similarity
from strict import require  # tests/strict.py (tests/ has no __init__.py)

from conformance.judging.metrics import shadow_iou
from conformance.renderers.mitsuba import MitsubaRenderer
from conformance.renderers.mitsuba import gouraud as mgo
from conformance.renderers.mitsuba import scene_build as msb
from conformance.renderers.mitsuba import textures as mtx
from conformance.renderers.mitsuba import variant as mva
from conformance.runner import reference
from conformance.scene import load_scene
from conformance.scene.textures import sky_latlong
from oracle import envmap
from oracle.pipeline import render as oracle_render
from oracle.primitives import cube, icosphere
from oracle.raster import sample_offsets
from oracle.scene import (
    Camera,
    DirectionalLight,
    EnvironmentMap,
    Frame,
    Material,
    Mesh,
    PointLight,
    Scene,
    Shadow,
    SpotLight,
    Texture,
)
from oracle.transform import compose, rotate_x, rotate_y, scale, translate

pytestmark = pytest.mark.renderer("mitsuba")

ROOT = Path(__file__).resolve().parents[2]
BACKGROUND = np.array([0.05, 0.05, 0.1])


# ---------------------------------------------------------------- helpers
def ssim(a: np.ndarray, b: np.ndarray) -> float:
    return float(structural_similarity(
        np.clip(a, 0, 1), np.clip(b, 0, 1), gaussian_weights=True, sigma=1.5,
        use_sample_covariance=False, data_range=1.0, channel_axis=-1))


def coverage_diff(f: Frame, g: Frame) -> int:
    return int(np.count_nonzero((f.aovs["mask"] > 0) != (g.aovs["mask"] > 0)))


def both_covered(f: Frame, g: Frame) -> np.ndarray:
    return (f.aovs["mask"] > 0) & (g.aovs["mask"] > 0)


def depth_rel_err(f: Frame, g: Frame) -> float:
    m = both_covered(f, g)
    return float(np.max(np.abs(f.depth[m] - g.depth[m]) / g.depth[m]))


def timed(fn, *args):
    t = time.perf_counter()
    out = fn(*args)
    return out, time.perf_counter() - t


def run_both(r: MitsubaRenderer, scene: Scene) -> tuple[Frame, Frame, float]:
    r.render(scene)  # warm-up: kernel compilation is not what the time measures
    f, t = timed(r.render, scene)
    g = oracle_render(scene)
    return f, g, t


def report(name: str, **values) -> None:
    print(f"\n[mitsuba] {name}: " + ", ".join(
        f"{k}={v:.6g}" if isinstance(v, float) else f"{k}={v}" for k, v in values.items()))


def sphere_scene(size: int = 256, kind: str = "perspective", shading: str = "phong",
                 lights: tuple[PointLight, ...] | None = None, shininess: float = 40.0,
                 specular_gate: bool = False, subdivisions: int = 3) -> Scene:
    p, idx, n = icosphere(subdivisions)
    mat = Material(kind="blinn_phong", ka=[0.2, 0.1, 0.1], kd=[0.8, 0.4, 0.3],
                   ks=[0.5, 0.5, 0.5], shininess=shininess, shading=shading,
                   specular_gate=specular_gate)
    cam = Camera(eye=[0.0, 0.5, 3.5], target=[0.0, 0.0, 0.0], up=[0.0, 1.0, 0.0],
                 kind=kind, fov_y=math.radians(40.0), ortho_height=2.6)
    if lights is None:
        lights = (PointLight([2.0, 2.5, 3.0], [12.0, 12.0, 12.0]),)
    return Scene("sphere", size, size, cam, (Mesh("sphere", p, idx, material=mat, normals=n),),
                 lights=lights, ambient=[0.5, 0.5, 0.5], background=BACKGROUND)


def triangle_scene(size: int = 128) -> Scene:
    cam = Camera(eye=[0.0, 0.0, 3.0], target=[0.0, 0.0, 0.0], up=[0.0, 1.0, 0.0],
                 fov_y=math.radians(45.0))
    tri = Mesh("tri", [[-0.9, -0.7, 0.0], [0.8, -0.5, 0.2], [0.1, 0.9, -0.3]], [[0, 1, 2]],
               material=Material(kind="unlit", color=[0.2, 0.5, 0.9]))
    return Scene("triangle", size, size, cam, (tri,), background=BACKGROUND)


def cube_scene(size: int = 128) -> Scene:
    p, idx, colors = cube(1.2)
    model = compose(translate(0.1, -0.05, 0.0), rotate_x(math.radians(30.0)),
                    rotate_y(math.radians(35.0)))
    mesh = Mesh("cube", p, idx, material=Material(kind="vertex_color"), colors=colors,
                model=model)
    cam = Camera(eye=[0.3, 0.8, 3.2], target=[0.0, 0.0, 0.0], up=[0.0, 1.0, 0.0],
                 fov_y=math.radians(45.0), near=0.5, far=20.0)
    return Scene("rgb_cube", size, size, cam, (mesh,), background=BACKGROUND)


@pytest.fixture(scope="module")
def renderer() -> Iterator[MitsubaRenderer]:
    r = MitsubaRenderer()
    yield r
    r.close()


@pytest.fixture(scope="module")
def available(renderer: MitsubaRenderer) -> MitsubaRenderer:
    require(*renderer.availability())
    return renderer


# ---------------------------------------------------------------- no mitsuba needed
def test_module_import_does_not_import_mitsuba() -> None:
    code = ("import sys, conformance.renderers.mitsuba as m; "
            "r = m.MitsubaRenderer(); print(r.name, 'mitsuba' in sys.modules, "
            "'drjit' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                         text=True, timeout=60, check=True)
    assert out.stdout.split() == ["mitsuba", "False", "False"]


def test_without_mitsuba_availability_names_what_to_install() -> None:
    code = ("import json, sys; sys.modules['mitsuba'] = None; sys.modules['drjit'] = None; "
            "import conformance.renderers.mitsuba as m; r = m.MitsubaRenderer(); "
            "print(json.dumps(r.availability()))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                         text=True, timeout=60, check=True)
    ok, reason = json.loads(out.stdout.strip().splitlines()[-1])
    assert ok is False
    assert "gfx-oracle[mitsuba]" in reason and "libllvm19" in reason


def test_capabilities_are_the_documented_names() -> None:
    r = MitsubaRenderer()
    assert r.name == "mitsuba"
    assert r.capabilities == {
        "coverage", "depth", "perspective", "orthographic", "vertex_color", "unlit",
        "blinn_phong", "phong_shading", "flat_shading", "near_clip", "multiple_lights",
        "texture.nearest", "texture.bilinear", "light.spot", "light.directional", "shadow.ray",
        "envmap.latlong", "envmap.sphere", "msaa", "msaa2", "msaa8", "msaa16", "ssaa", "gouraud_shading", "ao_map",
        "normal_map", "bump"}
    assert r.missing(["coverage", "msaa", "ssaa", "gouraud_shading", "bump", "normal_map", "ao_map"]) == []
    # what a ray tracer does not do (a rasterizer's fill rule, shadow maps), or this adapter cannot do honestly
    assert r.missing(["shadow_map", "envmap.cube", "solid_texture", "top_left_rule"]) == [
        "shadow_map", "envmap.cube", "solid_texture", "top_left_rule"]
    with pytest.raises(ValueError, match="integrator"):
        MitsubaRenderer("path")


def test_find_libllvm19_matches_the_variant_decision() -> None:
    lib = mva.find_libllvm19()
    if lib is not None:
        assert "19" in os.path.basename(lib) and os.path.isfile(lib)


# ---------------------------------------------------------------- availability, info
def test_availability_and_info(renderer: MitsubaRenderer) -> None:
    ok, reason = renderer.availability()
    require(ok, reason)
    assert reason == ""
    info = renderer.info()
    import drjit
    import mitsuba

    assert info["mitsuba"] == mitsuba.__version__
    assert info["drjit"] == drjit.__version__
    assert info["variant"] == mitsuba.variant()
    assert info["variant_reason"]
    forced = os.environ.get(mva.VARIANT_ENV)
    if forced:
        assert info["variant"] == forced and mva.VARIANT_ENV in info["variant_reason"]
    elif mva.find_libllvm19() is not None:
        # this machine: Debian libllvm19 is installed, so llvm_ad_rgb
        assert info["variant"] == "llvm_ad_rgb"
        assert info["libllvm"] in info["variant_reason"]
        assert os.environ["DRJIT_LIBLLVM_PATH"] == info["libllvm"]
        assert info["integrator"] == "unshadowed"
    else:
        assert info["variant"] == "scalar_rgb" and "libllvm19" in info["variant_reason"]
        assert info["integrator"] == "direct"
    report("info", **info)


def test_forced_unknown_variant_is_unavailable_with_a_reason() -> None:
    code = ("import json, conformance.renderers.mitsuba as m; r = m.MitsubaRenderer(); "
            "print(json.dumps([r.availability(), r.info()['variant_reason']]))")
    env = dict(os.environ, GFX_ORACLE_MITSUBA_VARIANT="no_such_variant")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True,
                         text=True, timeout=120, check=True)
    (ok, reason), why = json.loads(out.stdout.strip().splitlines()[-1])
    require("cannot be imported" not in reason, reason)
    assert ok is False
    assert "no_such_variant" in reason and "scalar_rgb" in reason
    assert "forced by GFX_ORACLE_MITSUBA_VARIANT" in why


# ---------------------------------------------------------------- scenes
def test_unlit_triangle_coverage_matches_exactly(available: MitsubaRenderer) -> None:
    """Measured: 0 of 16,384 px differ (3,323 covered); color exact; depth rel 2.9e-6."""
    scene = triangle_scene(128)
    f, g, t = run_both(available, scene)
    assert f.color.shape == (128, 128, 3) and f.color.dtype == np.float32
    assert f.depth.shape == (128, 128) and f.depth.dtype == np.float32
    assert f.aovs["mask"].dtype == np.float32
    assert set(np.unique(f.aovs["mask"])) <= {0.0, 1.0}
    assert not np.any(np.isnan(f.color)) and not np.any(np.isnan(f.depth))
    assert np.all(np.isinf(f.depth[f.aovs["mask"] == 0]))
    assert np.all(f.color[f.aovs["mask"] == 0] == BACKGROUND.astype(np.float32))
    n_diff = coverage_diff(f, g)
    assert n_diff == 0
    m = both_covered(f, g)
    assert m.sum() > 3000
    col_err = float(np.abs(f.color - g.color).max())
    assert col_err < 1e-6
    rel = depth_rel_err(f, g)
    assert rel < 1e-5
    report("unlit triangle 128x128", coverage_px_differing=n_diff, covered=int(m.sum()),
           max_abs=col_err, depth_rel=rel, time_s=t)


def test_blinn_phong_sphere_phong_shading(available: MitsubaRenderer) -> None:
    """Measured (256x256, llvm, unshadowed): SSIM 1.000000, max abs 4.2e-4 (one
    silhouette px: the oracle's 8-bit vertex snapping), 0 coverage px differing."""
    scene = sphere_scene(256)
    f, g, t = run_both(available, scene)
    s = ssim(f.color, g.color)
    err = float(np.abs(f.color - g.color).max())
    n_diff = coverage_diff(f, g)
    rel = depth_rel_err(f, g)
    report("blinn-phong sphere (phong) 256x256", integrator=available.integrator, ssim=s,
           max_abs=err, coverage_px_differing=n_diff, depth_rel=rel, time_s=t)
    assert n_diff == 0
    assert s >= 0.99
    if available.integrator == "unshadowed":
        assert s >= 0.9999
        assert err < 2e-3
    assert rel < 1e-3


def test_rgb_cube_depth_and_vertex_colors(available: MitsubaRenderer) -> None:
    """Measured: depth rel 5.4e-5 over the 5,331 pixels covered in both (edge px; the
    oracle snaps vertices to 1/256 px), colors max abs 1.3e-4, 0 coverage px differing."""
    scene = cube_scene(128)
    f, g, t = run_both(available, scene)
    m = both_covered(f, g)
    rel = depth_rel_err(f, g)
    err = float(np.abs(f.color[m] - g.color[m]).max())
    n_diff = coverage_diff(f, g)
    report("rgb cube 128x128", depth_rel=rel, max_abs=err, coverage_px_differing=n_diff,
           covered=int(m.sum()), time_s=t)
    assert m.sum() > 2000
    assert rel < 1e-3
    assert err < 1e-3
    assert n_diff <= 2


def test_flat_shading_one_color_per_face(available: MitsubaRenderer) -> None:
    """Measured (llvm, unshadowed, lit at the face centroid as the oracle): SSIM 0.99998,
    2 px > 1e-2 (pixel centers on a shared edge that the two tie-break rules give to
    different faces). With ``direct`` (lit at the hit point): SSIM 0.9948, max abs 0.083."""
    scene = sphere_scene(256, shading="flat")
    f, g, t = run_both(available, scene)
    s = ssim(f.color, g.color)
    d = np.abs(f.color - g.color).max(axis=-1)
    n_big = int(np.count_nonzero(d > 1e-2))
    report("blinn-phong sphere (flat) 256x256", integrator=available.integrator, ssim=s,
           max_abs=float(d.max()), px_over_1e2=n_big, time_s=t)
    assert coverage_diff(f, g) == 0
    assert s >= 0.99
    if available.integrator == "unshadowed":
        assert n_big <= 10
        assert float(np.median(d[both_covered(f, g)])) < 1e-5


def test_orthographic_camera(available: MitsubaRenderer) -> None:
    """Measured: 0 coverage px differing, SSIM 1.000000, max abs 2.5e-4, depth rel 4.4e-4
    (silhouette px; the oracle's snapped vertices at grazing angles)."""
    scene = sphere_scene(256, kind="orthographic")
    f, g, t = run_both(available, scene)
    s = ssim(f.color, g.color)
    err = float(np.abs(f.color - g.color).max())
    rel = depth_rel_err(f, g)
    n_diff = coverage_diff(f, g)
    report("orthographic sphere 256x256", ssim=s, max_abs=err, depth_rel=rel,
           coverage_px_differing=n_diff, time_s=t)
    assert n_diff == 0
    assert s >= 0.99
    assert rel < 1e-3
    if available.integrator == "unshadowed":
        assert err < 2e-3


def test_multiple_point_lights(available: MitsubaRenderer) -> None:
    """Measured: SSIM 1.000000, max abs 2.8e-4 (two lights, colored)."""
    lights = (PointLight([2.0, 2.5, 3.0], [8.0, 8.0, 8.0]),
              PointLight([-3.0, -1.0, 2.0], [2.0, 4.0, 6.0]))
    scene = sphere_scene(256, lights=lights)
    f, g, t = run_both(available, scene)
    one = oracle_render(sphere_scene(256, lights=lights[:1]))
    s = ssim(f.color, g.color)
    err = float(np.abs(f.color - g.color).max())
    report("two lights sphere 256x256", ssim=s, max_abs=err, time_s=t)
    assert ssim(f.color, one.color) < 0.99  # the second light matters
    assert s >= 0.99
    if available.integrator == "unshadowed":
        assert err < 2e-3


def test_near_plane_clipping(available: MitsubaRenderer) -> None:
    """A triangle straddling the near plane (and one cut by the far plane). Measured: 0 px
    differing in both; colors 5.6e-5, depth rel 5.2e-5."""
    tri = Mesh("t", [[-1.5, -1.0, -0.3], [1.5, -1.2, -0.3], [0.2, 1.0, -4.0]], [[0, 1, 2]],
               material=Material(kind="vertex_color"), colors=np.eye(3))
    near = Camera(eye=[0, 0, 0], target=[0, 0, -1], up=[0, 1, 0],
                  fov_y=math.radians(60.0), near=1.0, far=10.0)
    far = Camera(eye=[0, 0, 0], target=[0, 0, -1], up=[0, 1, 0],
                 fov_y=math.radians(60.0), near=0.5, far=3.0)
    for cam, label in ((near, "near"), (far, "far")):
        scene = Scene(f"{label}_clip", 128, 128, cam, (tri,), background=BACKGROUND)
        f, g, t = run_both(available, scene)
        if label == "near":
            assert "clip" in g.passes
        n_diff = coverage_diff(f, g)
        m = both_covered(f, g)
        err = float(np.abs(f.color[m] - g.color[m]).max())
        rel = depth_rel_err(f, g)
        report(f"{label}-plane clip triangle 128x128", coverage_px_differing=n_diff,
               covered=int(m.sum()), max_abs=err, depth_rel=rel, time_s=t)
        assert n_diff == 0
        assert err < 1e-3 and rel < 1e-4
        assert np.all(f.depth[m] >= cam.near * (1 - 1e-6))
        assert np.all(f.depth[m] <= cam.far * (1 + 1e-6))


def test_specular_gate(available: MitsubaRenderer) -> None:
    """A grazing light and a wide lobe, where n.l <= 0 < n.h on many pixels: the gated and
    ungated oracle images differ (3,754 px by > 1e-2), and the unshadowed integrator
    follows each (max abs 1.3e-3). ``direct`` cannot reproduce the ungated seed model:
    where the light is below a face's plane the shadow ray starts into the sphere itself,
    which acts like a gate at the geometric (not the shading-normal) terminator (measured in
    scalar_rgb: SSIM 0.9995 gated, max abs 0.21; 0.902 ungated, max abs 0.40)."""
    lights = (PointLight([2.5, 0.0, -1.2], [6.0, 6.0, 6.0]),)
    gated = sphere_scene(128, lights=lights, shininess=2.0, specular_gate=True)
    plain = sphere_scene(128, lights=lights, shininess=2.0, specular_gate=False)
    fg, gg, _ = run_both(available, gated)
    fp, gp, _ = run_both(available, plain)
    differs = int(np.count_nonzero(np.abs(gg.color - gp.color).max(axis=-1) > 1e-2))
    assert differs > 100
    err_g = float(np.abs(fg.color - gg.color).max())
    err_p = float(np.abs(fp.color - gp.color).max())
    s_g, s_p = ssim(fg.color, gg.color), ssim(fp.color, gp.color)
    report("specular gate 128x128", integrator=available.integrator, px_gate_matters=differs,
           max_abs_gated=err_g, max_abs_ungated=err_p, ssim_gated=s_g, ssim_ungated=s_p)
    assert s_g >= 0.99
    if available.integrator == "unshadowed":
        assert err_g < 2e-3 and err_p < 2e-3
        assert s_p >= 0.99
    else:  # shadow rays cut the specular term at the geometric terminator, a de-facto gate
        assert s_p < s_g


def test_direct_integrator_self_shadows_near_the_terminator(available: MitsubaRenderer) -> None:
    """Mitsuba's ``direct`` traces shadow rays: faces of the tessellated sphere whose
    geometric plane hides the light while the interpolated normal does not are shadowed.
    Measured (256x256, same scene as the Phong test): 240 of 33,606 covered px darker by
    > 1e-3, 122 by > 1e-2, max 0.036, all with exact-sphere n.l in [0.002, 0.066];
    SSIM 0.99978 vs the oracle; the unshadowed integrator has none."""
    require(available.integrator == "unshadowed",
            "the unshadowed integrator needs the llvm_ad_rgb variant (Debian libllvm19)")
    scene = sphere_scene(256)
    direct = MitsubaRenderer("direct")
    fd, td = timed(direct.render, scene)
    fd, td = timed(direct.render, scene)
    fu = available.render(scene)
    g = oracle_render(scene)
    diff = (fu.color - fd.color).max(axis=-1)
    darker = int(np.count_nonzero(diff > 1e-3))
    darker2 = int(np.count_nonzero(diff > 1e-2))
    s_direct = ssim(fd.color, g.color)
    covered = int(np.count_nonzero(g.aovs["mask"]))
    report("self-shadowing with direct 256x256", covered=covered, px_darker_1e3=darker,
           px_darker_1e2=darker2,
           max_darkening=float(diff.max()), ssim_direct=s_direct,
           ssim_unshadowed=ssim(fu.color, g.color), time_direct_s=td)
    assert float((fd.color - fu.color).max()) < 1e-4  # shadow rays only remove light
    assert 0 < darker < 0.01 * scene.width * scene.height
    assert s_direct >= 0.99
    # the shadowed pixels sit near the terminator: n.l is small there
    n_dot_l = _sphere_n_dot_l(scene, fu)
    band = (n_dot_l > -0.02) & (n_dot_l < 0.1) & (fu.aovs["mask"] > 0)
    assert np.all(band[diff > 1e-3])
    assert band.sum() < 0.1 * covered  # 2,292 px; the shadowed px have n.l in [0.002, 0.066]


def _sphere_n_dot_l(scene: Scene, frame: Frame) -> np.ndarray:
    """Per pixel, n.l of the exact unit sphere's normal with the scene's first light."""
    inv = np.linalg.inv(np.asarray(scene.camera.view()))
    h, w = frame.depth.shape
    # reconstruct world positions from eye depth
    fov = scene.camera.fov_y
    ys, xs = np.mgrid[0:h, 0:w]
    ndc_x = (xs + 0.5) / w * 2 - 1
    ndc_y = 1 - (ys + 0.5) / h * 2
    t = math.tan(fov / 2)
    d = np.where(np.isfinite(frame.depth), frame.depth, 0.0)
    pe = np.stack([ndc_x * t * scene.aspect * d, ndc_y * t * d, -d, np.ones_like(d)], -1)
    pw = pe @ inv.T
    n = pw[..., :3] / np.maximum(np.linalg.norm(pw[..., :3], axis=-1, keepdims=True), 1e-12)
    to_l = scene.lights[0].position - pw[..., :3]
    to_l /= np.linalg.norm(to_l, axis=-1, keepdims=True)
    return np.sum(n * to_l, axis=-1)


def test_unsupported_scene_features_raise(available: MitsubaRenderer) -> None:
    """Analytic coverage (exact pixel areas) and Gouraud vertices under shadowed lights raise."""
    base = triangle_scene(16)
    with pytest.raises(ValueError, match="analytic"):
        available.render(Scene("analytic", 16, 16, base.camera, base.meshes, samples="analytic"))
    p, idx, n = icosphere(1)
    gouraud = Mesh("g", p, idx, material=Material(shading="gouraud"), normals=n)
    light = PointLight([2.0, 2.0, 2.0], [5.0] * 3, shadow=Shadow(method="ray"))
    with pytest.raises(ValueError, match="gouraud"):
        available.render(Scene("gouraud", 16, 16, base.camera, (gouraud,), lights=(light,)))


def test_empty_scene_is_background(available: MitsubaRenderer) -> None:
    base = triangle_scene(16)
    f = available.render(Scene("empty", 16, 12, base.camera, (), background=[0.3, 0.2, 0.1]))
    assert f.color.shape == (12, 16, 3)
    assert np.all(f.color == np.float32([0.3, 0.2, 0.1]))
    assert np.all(np.isinf(f.depth)) and not f.aovs["mask"].any()


# ---------------------------------------------------------------- textures
def color_errors(f: Frame, g: Frame) -> np.ndarray:
    """Per-pixel max abs color difference over the pixels both cover."""
    return np.abs(f.color.astype(np.float64) - g.color).max(axis=-1)[both_covered(f, g)]


# scene -> (max abs, p99 abs) bounds. Measured (llvm_ad_rgb; scalar_rgb in brackets):
# magnification nearest/bilinear 0 (0 / 1.8e-7), tiling 6.0e-8 (7.7e-6), perspective_correct
# max 1.17e-4 / p99 1.02e-4 (same); 0 coverage px differing in all four.
TEXTURE_SCENES = {
    "texture_magnification_nearest": (1e-5, 1e-5),
    "texture_magnification_bilinear": (1e-5, 1e-5),
    "texture_tiling": (5e-5, 5e-5),
    "texture_perspective_correct": (1e-3, 5e-4),
}


@pytest.mark.parametrize("name", sorted(TEXTURE_SCENES))
def test_texture_scene_matches_the_oracle(available: MitsubaRenderer, name: str) -> None:
    """The canonical magnified texture scenes (uv_gradient: red = u, green = v at texel
    centers, so a half-texel offset or a flipped v would be an error of 1/16 or more)."""
    sf = load_scene(name)
    assert available.missing(sf.requires) == []
    f, g, t = run_both(available, sf.scene)
    err = color_errors(f, g)
    n_diff = coverage_diff(f, g)
    report(name, coverage_px_differing=n_diff, max_abs=float(err.max()),
           p99=float(np.percentile(err, 99)), time_s=t)
    max_tol, p99_tol = TEXTURE_SCENES[name]
    assert n_diff == 0
    assert float(err.max()) < max_tol
    assert float(np.percentile(err, 99)) < p99_tol


def test_texture_minification_without_mipmaps(available: MitsubaRenderer) -> None:
    """texture_minification_none (bilinear, no mipmaps, up to 2^11.4 texels per pixel at
    the horizon): Mitsuba's one lookup per pixel center is the oracle's single bilinear
    lookup at the exact uv. The oracle snaps vertices for coverage only and evaluates
    attributes on the exact triangle, so snapping leaves uv unchanged (it used to move
    uv by up to 3.3 texels at the horizon when attributes were evaluated on snapped
    vertices). Measured: max abs 4.5e-3, p99 8.1e-4 (Mitsuba's float32 uv)."""
    sf = load_scene("texture_minification_none")
    assert available.missing(sf.requires) == []
    f, g, t = run_both(available, sf.scene)
    g16 = oracle_render(dataclasses.replace(sf.scene, subpixel_bits=16))
    assert coverage_diff(f, g) == 0 and coverage_diff(f, g16) == 0
    e8 = color_errors(f, g)
    m = both_covered(f, g)
    h, w = sf.scene.meshes[0].material.texture.image.shape[:2]
    duv = g.aovs["duv"][m] * np.array([w, h, w, h])
    lam = np.log2(np.maximum(np.hypot(duv[:, 0], duv[:, 1]), np.hypot(duv[:, 2], duv[:, 3])))
    shift = np.hypot(*((g.aovs["uv"][m] - g16.aovs["uv"][m]) * np.array([w, h])).T)
    report("texture_minification_none", max=float(e8.max()), p99=float(np.percentile(e8, 99)),
           max_lambda=float(lam.max()), snap_uv_shift_texels=float(shift.max()), time_s=t)
    assert lam.max() > 10  # heavily minified
    assert float(e8.max()) < 1e-2 and float(np.percentile(e8, 99)) < 2e-3
    assert shift.max() < 1e-6  # snapping no longer moves texture coordinates


def _textured_quad(filt: str, wrap: str, kind: str = "unlit", shading: str = "phong",
                   perspective: bool = False, size: int = 96, shape: tuple[int, int] = (5, 7)) -> Scene:
    """A quad with a random texture and uvs in [-0.8, 2.1], so every wrap mode shows."""
    img = np.random.default_rng(7).random(shape + (3,))
    tex = Texture("rnd", img, min_filter=filt, mag_filter=filt, wrap=wrap)
    if kind == "unlit":
        mat = Material(kind="unlit", color=[0.9, 0.7, 1.0], texture=tex)
    else:
        mat = Material(kind="blinn_phong", ka=[0.1, 0.1, 0.2], kd=[0.8, 0.6, 0.9], ks=0.3,
                       shininess=20.0, shading=shading, texture=tex)
    p = np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], float)
    uv = np.array([[-0.8, -0.56], [1.9, -0.56], [1.9, 2.09], [-0.8, 2.09]])
    mesh = Mesh("q", p, np.array([[0, 1, 2], [0, 2, 3]]), material=mat,
                normals=np.tile([0.0, 0.0, 1.0], (4, 1)), uvs=uv)
    if perspective:
        cam = Camera(eye=[0.3, -1.6, 1.6], target=[0, 0, 0], up=[0, 0, 1], fov_y=math.radians(50.0))
    else:
        cam = Camera(eye=[0, 0, 2], target=[0, 0, 0], up=[0, 1, 0], kind="orthographic",
                     ortho_height=2.0, near=0.5, far=10.0)
    return Scene("textured_quad", size, size, cam, (mesh,), lights=(PointLight([0.5, 0.8, 1.5], [3.0] * 3),),
                 ambient=[0.3, 0.3, 0.3], background=BACKGROUND)


@pytest.mark.parametrize("wrap", ["repeat", "clamp_to_edge", "mirrored_repeat"])
@pytest.mark.parametrize("filt", ["nearest", "linear"])
def test_texel_addressing_and_wrap_modes_match_gl(available: MitsubaRenderer, filt: str, wrap: str) -> None:
    """A random 5 x 7 texture (no structure that hides an offset) with uvs outside [0, 1].
    Orthographic, where the oracle's snapping cannot move a uv: Dr.Jit's bilinear is GL's
    ``i0 = floor(u w - 1/2)`` and its wraps are GL's. Measured: max abs 0 (nearest), 1.7e-6
    (bilinear, float32 weights); also for 4 x 1, 1 x 3 and 1 x 1 textures (size-1 axes are
    repeated to 2). Perspective: bilinear max 3.2e-4; nearest (repeat, mirrored_repeat) 1 px
    differs: its unsnapped uv is 8e-5 texels from a texel edge, which the oracle's 1/256 px
    vertex snapping crosses (0 px differ from the oracle at subpixel_bits = 16)."""
    shapes = [(5, 7), (1, 4), (3, 1), (1, 1)]
    errs = []
    for shape in shapes:
        f, g, _ = run_both(available, _textured_quad(filt, wrap, shape=shape))
        assert coverage_diff(f, g) == 0
        errs.append(float(color_errors(f, g).max()))
    fp, gp, t = run_both(available, _textured_quad(filt, wrap, perspective=True))
    ep = color_errors(fp, gp)
    n_big = int(np.count_nonzero(ep > 1e-3))
    report(f"textured quad {filt} {wrap}", ortho_max_abs=max(errs), persp_max_abs=float(ep.max()),
           persp_px_over_1e3=n_big, time_s=t)
    assert max(errs) < 1e-5
    assert coverage_diff(fp, gp) == 0
    if filt == "linear":
        assert float(ep.max()) < 2e-3
    else:
        assert n_big <= 3 and float(np.percentile(ep, 99)) < 1e-5


@pytest.mark.parametrize("shading", ["phong", "flat"])
def test_texture_multiplies_kd_in_blinn_phong(available: MitsubaRenderer, shading: str) -> None:
    """The texture is k_d (ambient stays ka Ia). Measured (llvm, unshadowed, perspective,
    bilinear mirrored_repeat): phong max abs 1.8e-4, flat 2.3e-4; the texture changes the
    image by up to 1.1 (phong) and 0.7 (flat). ``direct`` lights flat faces at the hit point,
    not at the centroid (scalar_rgb: max abs 0.55 here), so flat is compared in llvm only."""
    scene = _textured_quad("linear", "mirrored_repeat", kind="blinn_phong", shading=shading,
                           perspective=True)
    f, g, t = run_both(available, scene)
    mesh = scene.meshes[0]
    plain = dataclasses.replace(scene, meshes=(dataclasses.replace(
        mesh, material=dataclasses.replace(mesh.material, texture=None)),))
    effect = float(np.abs(oracle_render(plain).color - g.color).max())
    err = color_errors(f, g)
    report(f"textured blinn-phong ({shading})", integrator=available.integrator,
           max_abs=float(err.max()), texture_effect=effect, time_s=t)
    assert effect > 0.1
    assert coverage_diff(f, g) == 0
    require(shading != "flat" or available.integrator == "unshadowed",
            "flat faces are lit at the centroid only by the unshadowed integrator (llvm_ad_rgb, Debian libllvm19)")
    assert float(err.max()) < 2e-3


def _assert_na_and_refused(r: MitsubaRenderer, expected: dict[str, tuple[list[str], str]]) -> None:
    """Each scene lacks exactly the listed capabilities (so the runner says n/a), and
    rendering it anyway raises a ValueError whose message matches the reason."""
    for name, (missing, why) in expected.items():
        sf = load_scene(name)
        assert r.missing(sf.requires) == missing, name
        with pytest.raises(ValueError, match=why):
            r.render(sf.scene)


def test_mipmapped_and_other_filters_are_not_applicable(available: MitsubaRenderer) -> None:
    """bitmap has no mipmaps, anisotropy, EWA or bicubic: those scenes are n/a (their
    requirement is missing), and drawing them anyway raises, naming the reason."""
    expected = {
        "texture_minification_trilinear": (["texture.mipmap_linear"], "mipmap"),
        "texture_minification_nearest_mip": (["texture.mipmap_nearest"], "mipmap"),
        "texture_minification_anisotropic": (["texture.anisotropic"], "mipmap"),
        "texture_minification_ewa": (["texture.ewa"], "mipmap"),
        "texture_magnification_bicubic": (["texture.bicubic"], "bicubic"),
    }
    _assert_na_and_refused(available, expected)


def test_clamp_to_border_is_not_supported(available: MitsubaRenderer) -> None:
    scene = _textured_quad("linear", "repeat", size=16)
    mesh = scene.meshes[0]
    tex = dataclasses.replace(mesh.material.texture, wrap="clamp_to_border")
    border = dataclasses.replace(scene, meshes=(dataclasses.replace(
        mesh, material=dataclasses.replace(mesh.material, texture=tex)),))
    with pytest.raises(ValueError, match="clamp_to_border"):
        available.render(border)


_CHILD_SCRIPT = """
import json, pickle, sys, time
import numpy as np
from conformance.renderers.mitsuba import MitsubaRenderer
from conformance.runner import reference
r = MitsubaRenderer()
ok, why = r.availability()
out = {"ok": ok, "why": why, "info": r.info()}
if ok:
    with open(sys.argv[1], "rb") as fh:
        scene = pickle.load(fh)
    t = time.perf_counter(); f = r.render(scene); out["time_s"] = time.perf_counter() - t
    out["passes"] = f.passes
    np.savez(sys.argv[2], color=f.color, depth=f.depth, mask=f.aovs["mask"])
print(json.dumps(out))
"""


def _render_in_scalar_child(scene: Scene, tmp_path: Path) -> tuple[dict, np.lib.npyio.NpzFile]:
    """Render ``scene`` with the scalar_rgb variant in a child process (a variant is chosen
    once per process); returns the child's JSON report and its frame arrays."""
    scene_file, frame_file = tmp_path / "scene.pkl", tmp_path / "frame.npz"
    scene_file.write_bytes(pickle.dumps(scene))
    env = dict(os.environ, GFX_ORACLE_MITSUBA_VARIANT="scalar_rgb")
    out = subprocess.run([sys.executable, "-c", _CHILD_SCRIPT, str(scene_file), str(frame_file)],
                         cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    res = json.loads(out.stdout.strip().splitlines()[-1])
    require(res["ok"], res["why"])
    assert res["info"]["variant"] == "scalar_rgb"
    return res, np.load(frame_file)


@pytest.mark.slow
def test_scalar_rgb_fallback_in_a_child_process(available: MitsubaRenderer, tmp_path) -> None:
    """The scalar_rgb path (``direct``, one pass per point light plus an emission pass,
    Python BSDF) in a child process with GFX_ORACLE_MITSUBA_VARIANT=scalar_rgb, against
    this process's ``direct`` renderer and the oracle. Measured (128x128, a sphere, an
    unlit triangle, two lights): scalar vs llvm ``direct`` max abs 1.2e-7 (notes: up to
    1e-5); vs the oracle 0 coverage px, SSIM 0.9955 (the second light's terminator crosses
    the sphere's bottom: self-shadowing); ~0.3 s per render (Python BSDF in scalar)."""
    p, idx, n = icosphere(3)
    mat = Material(kind="blinn_phong", ka=[0.2, 0.1, 0.1], kd=[0.8, 0.4, 0.3], ks=0.5,
                   shininess=40.0)
    tri = Mesh("t", [[-1.5, 0.9, 1.2], [-0.7, 0.9, 1.2], [-1.1, 1.6, 1.2]], [[0, 1, 2]],
               material=Material(kind="unlit", color=[0.2, 0.9, 0.3]))
    lights = (PointLight([2.0, 2.5, 3.0], [8.0, 8.0, 8.0]),
              PointLight([-3.0, -1.0, 2.0], [2.0, 4.0, 6.0]))
    scene = Scene("scalar", 128, 128, sphere_scene().camera,
                  (Mesh("s", p, idx, material=mat, normals=n), tri), lights=lights,
                  ambient=[0.5, 0.5, 0.5], background=BACKGROUND)
    res, child = _render_in_scalar_child(scene, tmp_path)
    assert res["info"]["integrator"] == "direct"
    assert res["passes"] == ["mitsuba:aov+path(max_depth=1)", "mitsuba:direct(light 0)",
                             "mitsuba:direct(light 1)"]
    direct = MitsubaRenderer("direct").render(scene)
    g = oracle_render(scene)
    vs_direct = float(np.abs(child["color"] - direct.color).max())
    cov = int(np.count_nonzero((child["mask"] > 0) != (g.aovs["mask"] > 0)))
    s = ssim(child["color"], g.color)
    report("scalar_rgb child 128x128", scalar_vs_this_direct=vs_direct,
           coverage_px_differing=cov, ssim=s, max_abs=float(np.abs(child["color"] - g.color).max()),
           time_s=res["time_s"])
    assert np.array_equal(child["mask"], direct.aovs["mask"])
    assert vs_direct < 1e-4
    assert cov == 0
    assert s >= 0.99


@pytest.mark.slow
def test_scalar_rgb_textures_in_a_child_process(available: MitsubaRenderer, tmp_path) -> None:
    """The texture path in scalar_rgb (the Python BSDF's kd texture and a textured area
    emitter, ``direct``): a textured Blinn-Phong quad (Phong shading) and, beside it in
    its plane (so that no shadow rays are blocked), an unlit textured triangle. Measured:
    0 coverage px (1,997 covered), max abs 4.5e-4 vs the oracle (as llvm: perspective bilinear, float32
    uvs and vertex snapping)."""
    quad = _textured_quad("linear", "mirrored_repeat", kind="blinn_phong", perspective=True, size=64)
    tex = Texture("rnd2", np.random.default_rng(3).random((4, 6, 3)), min_filter="linear",
                  mag_filter="linear", wrap="repeat")
    tri = Mesh("t", [[0.1, -0.9, 0.0], [0.95, -0.9, 0.0], [0.1, 0.8, 0.0]], [[0, 1, 2]],
               material=Material(kind="unlit", color=[1.0, 0.8, 0.6], texture=tex),
               uvs=[[0.0, 0.0], [2.3, 0.0], [0.0, 1.7]])
    left = dataclasses.replace(quad.meshes[0], model=compose(translate(-0.5, 0.0, 0.0), scale(0.5, 1.0, 1.0)))
    scene = dataclasses.replace(quad, meshes=(left, tri))
    res, child = _render_in_scalar_child(scene, tmp_path)
    g = oracle_render(scene)
    cov = int(np.count_nonzero((child["mask"] > 0) != (g.aovs["mask"] > 0)))
    m = (child["mask"] > 0) & (g.aovs["mask"] > 0)
    err = float(np.abs(child["color"] - g.color).max(axis=-1)[m].max())
    report("scalar_rgb textures child 64x64", coverage_px_differing=cov, max_abs=err,
           time_s=res["time_s"])
    assert cov == 0
    assert err < 2e-3


# ---------------------------------------------------------------- lights, shadows, environments
def floor_ball_scene(lights: tuple, box: bool = False, size: tuple[int, int] = (160, 120)) -> Scene:
    """A Phong ball on a Phong floor (and, with ``box``, a flat-shaded box beside it)."""
    p, idx, n = icosphere(2)
    ball = Mesh("ball", p, idx, normals=n, material=Material(
        kind="blinn_phong", ka=[0.2, 0.1, 0.1], kd=[0.8, 0.4, 0.3], ks=0.5, shininess=40.0))
    floor = Mesh("floor", [[-3, -1, -3], [-3, -1, 3], [3, -1, 3], [3, -1, -3]], [[0, 1, 2], [0, 2, 3]],
                 normals=np.tile([0.0, 1.0, 0.0], (4, 1)),
                 material=Material(kind="blinn_phong", ka=0.05, kd=[0.6, 0.6, 0.55], ks=0.2, shininess=10.0))
    meshes = [floor, ball]
    if box:
        cp, ci, _ = cube(0.8)
        meshes.append(Mesh("box", cp, ci, model=compose(translate(-1.3, -0.6, 0.3), rotate_y(math.radians(25.0))),
                           material=Material(kind="blinn_phong", shading="flat", kd=[0.3, 0.6, 0.3], ks=0.2)))
    cam = Camera(eye=[0.0, 1.5, 4.0], target=[0.0, -0.3, 0.0], up=[0.0, 1.0, 0.0], fov_y=math.radians(45.0))
    return Scene("floor_ball", size[0], size[1], cam, tuple(meshes), lights=lights, ambient=[0.3] * 3,
                 background=BACKGROUND)


SPOT = SpotLight([1.0, 3.0, 1.5], [0.2, -1.0, 0.0], [14.0] * 3, cutoff=math.radians(25.0))
SUN = DirectionalLight([-0.4, -1.0, -0.5], [1.1, 1.0, 0.9])


def unshadowed_only(r: MitsubaRenderer) -> None:
    require(r.integrator == "unshadowed",
            "`direct` traces shadow rays for every light; the oracle's lights cast none unless they have a "
            "shadow: needs the unshadowed integrator (llvm_ad_rgb, Debian libllvm19)")


def test_spot_emitter_with_beam_width_at_the_cutoff_is_a_hard_cone(available: MitsubaRenderer) -> None:
    """Mitsuba's spot ramps linearly from ``beam_width`` to ``cutoff_angle``; the adapter sets
    both to the cutoff, which leaves the oracle's hard cone (OpenGL 2.1 spot, exponent 0):
    the emitter's own weight times r^2 is 1 up to 1e-4 degrees inside the cone, 0 beyond."""
    mi, dr = mva.import_mitsuba()
    spot = SpotLight([0.0, 0.0, 0.0], [0.0, 0.0, 5.0], [1.0, 2.0, 3.0], cutoff=math.radians(40.0))
    em = mi.load_dict(msb.light_emitter(mi, spot))
    deg = np.array([0.0, 10.0, 30.0, 39.9, 39.9999, 40.0001, 40.1, 60.0])
    it = dr.zeros(mi.Interaction3f, len(deg))
    a = np.radians(deg)
    it.p = mi.Point3f(np.sin(a).astype(np.float32), np.zeros(len(a), np.float32), np.cos(a).astype(np.float32))
    _, w = em.sample_direction(it, mi.Point2f(0.5, 0.5), True)
    w = np.array(w)  # (3, n): intensity * falloff / r^2 with r = 1
    want = np.outer([1.0, 2.0, 3.0], deg < 40.0)
    report("spot falloff profile", weights_red=w[0].tolist())
    assert np.abs(w - want).max() < 1e-5


def _cone_edge_px(scene: Scene) -> int:
    """Covered pixels on the spot cone's edge in the oracle image (lit on one side only)."""
    wide = dataclasses.replace(scene, lights=(dataclasses.replace(scene.lights[0], cutoff=math.radians(80.0)),))
    inside = np.abs(oracle_render(wide).color - oracle_render(scene).color).max(axis=-1) < 1e-9
    edge = np.zeros_like(inside)
    edge[1:-1, 1:-1] = (inside[1:-1, 1:-1] != inside[:-2, 1:-1]) | (inside[1:-1, 1:-1] != inside[2:, 1:-1]) \
        | (inside[1:-1, 1:-1] != inside[1:-1, :-2]) | (inside[1:-1, 1:-1] != inside[1:-1, 2:])
    return int(np.count_nonzero(edge))


@pytest.mark.parametrize("which", ["spot", "directional", "mixed"])
def test_spot_and_directional_lights_without_shadows(available: MitsubaRenderer, which: str) -> None:
    """Unshadowed spot (hard cone across floor and ball), directional, and a mix of spot,
    directional and point lights in one integrator pass.
    Measured (160x120, llvm): 0 coverage px; max abs 7.6e-6 (spot: none of the 518 cone-edge
    px flips), 2.1e-6 (directional), 2.3e-5 (mixed)."""
    unshadowed_only(available)
    lights = {"spot": (SPOT,), "directional": (SUN,),
              "mixed": (SPOT, DirectionalLight([0.6, -0.5, -0.6], [0.4, 0.5, 0.7]),
                        PointLight([-2.0, 2.0, 2.0], [4.0] * 3))}[which]
    scene = floor_ball_scene(lights)
    f, g, t = run_both(available, scene)
    err = float(np.abs(f.color - g.color).max())
    edge = _cone_edge_px(scene) if which == "spot" else 0
    report(f"{which} light 160x120", coverage_px_differing=coverage_diff(f, g), max_abs=err,
           cone_edge_px=edge, time_s=t)
    assert coverage_diff(f, g) == 0
    assert err < 1e-4
    if which == "spot":
        assert edge > 200  # the hard edge crosses the image, and no edge pixel flips


def shadow_masks(r: MitsubaRenderer, scene: Scene, g: Frame | None = None
                 ) -> tuple[np.ndarray, np.ndarray, Frame, Frame]:
    """(Mitsuba's, the oracle's) shadowed pixels: darker by > 1e-4 than the oracle's image of
    the same scene without shadows (the unshadowed images agree to 2e-5; ``direct`` cannot
    draw one). ``g``: the oracle's image of ``scene``, if already rendered."""
    free = dataclasses.replace(scene, lights=tuple(dataclasses.replace(li, shadow=None) for li in scene.lights))
    f, g0 = r.render(scene), oracle_render(free)
    g = oracle_render(scene) if g is None else g
    return (g0.color - f.color).max(axis=-1) > 1e-4, (g0.color - g.color).max(axis=-1) > 1e-4, f, g


@pytest.mark.parametrize("which", ["directional", "point+spot"])
def test_ray_traced_shadows_match_the_oracle(available: MitsubaRenderer, which: str) -> None:
    """Shadow.method = "ray": Mitsuba's shadow rays against the oracle's watertight ones (a
    flat-shaded box, lit and shadow-tested at its face centroids, beside the ball).
    Measured (llvm, 160x120): directional 429 shadowed px, IoU 1.0; point (shadowed) + spot
    (not) 1,329 px, 1 px differs (IoU 0.99925): its shadow ray grazes the ball, and Mitsuba
    starts it (1 + max|p|) RayEpsilon = 3.1e-4 off the floor along the normal where the
    oracle starts at t = 1e-6 (the oracle's own ray test from Mitsuba's origin agrees with
    Mitsuba); with that pixel aside, max abs 8.8e-6. (A spot alone over the ball at 192x160:
    1 of 2,620 px, the same cause.)"""
    ray = Shadow(method="ray")
    lights = {"directional": (dataclasses.replace(SUN, shadow=ray),),
              "point+spot": (PointLight([1.5, 2.5, 2.0], [9.0] * 3, shadow=ray),
                             SpotLight([-1.0, 3.0, 1.5], [-0.5, -1.0, 0.0], [10.0] * 3, cutoff=math.radians(30.0)))}
    scene = floor_ball_scene(lights[which], box=True)
    ms, mo, f, g = shadow_masks(available, scene)
    iou = shadow_iou(ms, mo)
    xor = ms != mo
    err = np.abs(f.color - g.color).max(axis=-1)
    report(f"ray-traced shadows ({which})", integrator=available.integrator, shadowed_px=int(mo.sum()),
           iou=iou, px_differing=int(xor.sum()), max_abs_elsewhere=float(err[~xor].max()))
    assert mo.sum() > 300
    assert coverage_diff(f, g) == 0
    assert iou >= 0.999 and xor.sum() <= 2
    if available.integrator == "unshadowed" or which == "directional":  # direct shadows the spot too
        assert float(err[~xor].max()) < 1e-4


# scene -> measured (llvm, both integrators): shadowed px, px differing; IoU 0.99746 / 0.99806
SHADOW_SCENES = {"shadow_directional_exact": (393, 1), "shadow_spot_exact": (872, 1)}


@pytest.mark.parametrize("integrator", ["auto", "direct"])
@pytest.mark.parametrize("name", sorted(SHADOW_SCENES))
def test_exact_shadow_scenes(available: MitsubaRenderer, name: str, integrator: str) -> None:
    """The scene files whose truth is ray-traced visibility (judged against the golden).
    Measured (llvm, unshadowed and direct alike; scalar_rgb too): 0 coverage px; shadowed px
    394 vs 393 (directional, IoU 0.99746) and 873 vs 872 (spot, IoU 0.99886): the same pixel
    (62, 57) in both, whose center lies on a box edge. The oracle's snapped coverage gives
    it to the lit face (exact barycentric -9.5e-6: just beyond that face); Mitsuba's exact
    ray hits the adjacent face, which faces away from the light, so its shadow ray enters
    the box. SSIM 0.99988 / 0.99989 (linear; the runner, against the reference at Mitsuba's declared
    precision, 1.0); every other pixel max abs 1.2e-5."""
    sf = load_scene(name)
    r = available if integrator == "auto" else MitsubaRenderer(integrator)
    assert r.missing(sf.requires) == []
    ms, mo, f, g = shadow_masks(r, sf.scene, reference(sf)[0])  # the golden (the oracle's ray shadows are slow)
    iou = shadow_iou(ms, mo)
    xor = ms != mo
    err = np.abs(f.color - g.color).max(axis=-1)
    s = ssim(f.color, g.color)
    report(name, integrator=r.integrator, shadowed_px_mitsuba=int(ms.sum()), shadowed_px_oracle=int(mo.sum()),
           iou=iou, px_differing=int(xor.sum()), ssim=s, max_abs_elsewhere=float(err[~xor].max()))
    assert mo.sum() > 0.8 * SHADOW_SCENES[name][0]
    assert coverage_diff(f, g) == 0
    assert iou >= 0.99 and xor.sum() <= 3
    assert float(err[~xor].max()) < 1e-4
    assert s >= 0.999


def test_shadow_maps_and_solid_textures_are_not_applicable(available: MitsubaRenderer) -> None:
    """A ray tracer has no shadow map (its bias, resolution and PCF artifacts are what those
    scenes measure); solid textures are not implemented. Those scenes are n/a, and drawing
    them anyway raises, naming the reason."""
    expected = {
        "shadow_directional_map": (["shadow_map"], "shadow map"),
        "shadow_spot_map": (["shadow_map"], "shadow map"),
        "shadow_acne": (["shadow_map"], "shadow map"),
        "solid_texture_marble": (["solid_texture"], "solid"),
    }
    _assert_na_and_refused(available, expected)


def test_envmap_emitter_lookup_equals_the_oracle_latlong_lookup(available: MitsubaRenderer) -> None:
    """Mitsuba's own ``envmap`` emitter (its lat-long mapping and bilinear filter) on the
    re-laid-out image (:func:`mtx.latlong_for_mitsuba`) against oracle.envmap.latlong_lookup,
    for random images (odd and even widths, 1-texel axes) and 20,000 random directions plus
    near-pole and seam directions. Measured: max abs 1.4e-6 (float32). Not at the exact
    poles (x = z = 0): there the oracle sets u = 1/2 and Mitsuba's atan2(-0, 0) gives u = 0."""
    mi, dr = mva.import_mitsuba()
    rng = np.random.default_rng(5)
    d = np.concatenate([rng.normal(size=(20000, 3)),
                        [[1e-7, 1, 0], [0, -1, 1e-7], [0, 0, 1], [0, 0, -1], [1e-4, 1, 0], [-1e-9, 0.3, 1]]])
    d /= np.linalg.norm(d, axis=1, keepdims=True)  # the emitter takes unit directions (acos of y)
    si = dr.zeros(mi.SurfaceInteraction3f, len(d))
    si.wi = mi.Vector3f(*(-d).T.astype(np.float32))  # the emitter looks up direction -wi
    errs = []
    for shape in [(5, 7), (4, 8), (3, 1), (1, 2)]:
        img = rng.random(shape + (3,))
        em = mtx.environment_emitter(mi, EnvironmentMap("rnd", "latlong", img))
        got = np.array(em.eval(si)).T
        errs.append(float(np.abs(got - envmap.latlong_lookup(img, d)).max()))
    report("envmap emitter vs latlong_lookup", max_abs=max(errs))
    assert max(errs) < 1e-5


def test_latlong_for_mitsuba_layout() -> None:
    """Rows at odd multiples of 1/2H are the image's, even ones the midpoints, the poles the
    edge rows (no mitsuba needed)."""
    img = np.arange(2 * 3 * 3, dtype=float).reshape(2, 3, 3)
    out = mtx.latlong_for_mitsuba(img)
    assert out.shape == (5, 3, 3)
    assert np.array_equal(out[[0, 1, 3, 4]], img[[0, 0, 1, 1]])
    assert np.array_equal(out[2], 0.5 * (img[0] + img[1]))
    assert mtx.latlong_for_mitsuba(img[:, :1]).shape == (5, 2, 3)


def test_envmap_latlong_scene(available: MitsubaRenderer) -> None:
    """envmap_latlong (a near-mirror sphere, the whole sphere of directions reflected).
    Measured: 0 coverage px, max abs 1.3e-5, SSIM 1.000000."""
    sf = load_scene("envmap_latlong")
    assert available.missing(sf.requires) == []
    f, g, t = run_both(available, sf.scene)
    err = float(np.abs(f.color - g.color).max())
    s = ssim(f.color, g.color)
    plain = dataclasses.replace(sf.scene, meshes=tuple(dataclasses.replace(
        m, material=dataclasses.replace(m.material, environment=None)) for m in sf.scene.meshes))
    effect = float(np.abs(oracle_render(plain).color - g.color).max())
    report("envmap_latlong", coverage_px_differing=coverage_diff(f, g), max_abs=err, ssim=s,
           reflection_effect=effect, passes=",".join(f.passes), time_s=t)
    assert effect > 0.5
    assert coverage_diff(f, g) == 0
    assert err < 1e-4 and s >= 0.9999
    assert "mitsuba:envmap:0:latlong" in f.passes


def test_two_environments_on_phong_unlit_and_flat_meshes(available: MitsubaRenderer) -> None:
    """Two lat-long environments in one scene (one emitter each, chosen per face), on a
    Phong sphere and an unlit one (color + reflection, normals interpolated as the oracle),
    and a flat-shaded sphere whose environment the oracle ignores. Measured: 0 coverage
    px, max abs 4.4e-5 (a random 6 x 10 environment: sharp texels), p99 1.8e-6."""
    p, idx, n = icosphere(3)
    sky = EnvironmentMap("sky", "latlong", sky_latlong(64, 32))
    rnd = EnvironmentMap("rnd", "latlong", np.random.default_rng(5).random((6, 10, 3)))
    a = Mesh("a", p, idx, normals=n, model=translate(-1.1, 0.0, 0.0), material=Material(
        kind="blinn_phong", ka=0.0, kd=0.1, ks=0.3, shininess=60.0, environment=sky, reflectivity=[0.85, 0.8, 0.9]))
    b = Mesh("b", p, idx, normals=n, model=translate(1.1, 0.0, 0.0), material=Material(
        kind="unlit", color=[0.1, 0.05, 0.0], environment=rnd, reflectivity=[0.5, 0.3, 0.2]))
    c = Mesh("c", p * 0.5, idx, normals=n, model=translate(0.0, 1.2, -0.5),
             material=Material(kind="blinn_phong", shading="flat", environment=sky))
    cam = Camera(eye=[0.0, 0.4, 4.5], target=[0.0, 0.2, 0.0], up=[0.0, 1.0, 0.0], fov_y=math.radians(45.0))
    scene = Scene("two_envs", 192, 128, cam, (a, b, c), lights=(PointLight([2.0, 3.0, 3.0], [6.0] * 3),),
                  ambient=[1.0] * 3, background=BACKGROUND)
    if available.integrator != "unshadowed":
        with pytest.raises(ValueError, match="unshadowed"):
            available.render(scene)
        return
    f, g, t = run_both(available, scene)
    err = color_errors(f, g)
    report("two environments 192x128", coverage_px_differing=coverage_diff(f, g), max_abs=float(err.max()),
           p99=float(np.percentile(err, 99)), passes=",".join(f.passes), time_s=t)
    assert coverage_diff(f, g) == 0
    assert float(err.max()) < 5e-4
    assert [x for x in f.passes if x.startswith("mitsuba:envmap")] == [
        "mitsuba:envmap:0:latlong", "mitsuba:envmap:1:latlong"]


def test_cube_maps_and_direct_are_not_applicable(available: MitsubaRenderer) -> None:
    """Mitsuba has only lat-long environment emitters. Resampling a cube map to one would
    call the oracle's own lookup (what the scene tests) and filter twice: measured (factor 8
    resampling) SSIM 0.9954, max abs 0.45, 100 px > 1e-2 on the face seams (where r has tied
    major axes and GL's tie rule picks the face). So it is n/a; the ``direct`` integrator
    draws no reflections at all."""
    sf = load_scene("envmap_cube_reflection")
    assert available.missing(sf.requires) == ["envmap.cube"]
    with pytest.raises(ValueError, match="kind 'cube'"):
        available.render(sf.scene)
    direct = MitsubaRenderer("direct")
    assert direct.availability() == (True, "")
    assert direct.missing(["envmap.latlong", "envmap.sphere", "light.spot", "shadow.ray"]) == [
        "envmap.latlong", "envmap.sphere"]
    with pytest.raises(ValueError, match="unshadowed integrator"):
        direct.render(load_scene("envmap_latlong").scene)
    nearest = dataclasses.replace(load_scene("envmap_latlong").scene.meshes[0].material.environment,
                                  filter="nearest")
    sc = load_scene("envmap_latlong").scene
    mesh = dataclasses.replace(sc.meshes[0], material=dataclasses.replace(sc.meshes[0].material,
                                                                          environment=nearest))
    with pytest.raises(ValueError, match="bilinearly"):
        available.render(dataclasses.replace(sc, meshes=(mesh,)))


@pytest.mark.slow
def test_scalar_rgb_spot_shadows_in_a_child_process(available: MitsubaRenderer, tmp_path) -> None:
    """shadow_spot_exact in scalar_rgb (``direct``: a spot emitter and Mitsuba's shadow rays,
    Python BSDF). Measured: 0 coverage px, the same 1 px as llvm differs (max abs 0.216),
    every other pixel max abs 1.9e-5."""
    scene = load_scene("shadow_spot_exact").scene
    res, child = _render_in_scalar_child(scene, tmp_path)
    g = oracle_render(scene)
    err = np.abs(child["color"] - g.color).max(axis=-1)
    n_big = int(np.count_nonzero(err > 1e-3))
    report("scalar_rgb shadow_spot_exact", coverage_px_differing=int(np.count_nonzero(
        (child["mask"] > 0) != (g.aovs["mask"] > 0))), px_over_1e3=n_big, max_abs=float(err.max()),
        time_s=res["time_s"])
    assert np.array_equal(child["mask"] > 0, g.aovs["mask"] > 0)
    assert n_big <= 3
    assert float(np.sort(err.ravel())[-4]) < 1e-4


# ---------------------------------------------------------------- MSAA / SSAA, Gouraud, detail maps
#: Vulkan 1.3 Table 43, standard locations for 4 samples (origin upper-left, y down).
VULKAN_4 = [(0.375, 0.125), (0.875, 0.375), (0.125, 0.625), (0.625, 0.875)]
#: ... and for 16 samples (the sweep's top MSAA rung).
VULKAN_16 = [(0.5625, 0.5625), (0.4375, 0.3125), (0.3125, 0.625), (0.75, 0.4375), (0.1875, 0.375), (0.625, 0.8125),
             (0.8125, 0.6875), (0.6875, 0.1875), (0.375, 0.875), (0.5, 0.0625), (0.25, 0.125), (0.125, 0.75),
             (0.0, 0.5), (0.9375, 0.25), (0.875, 0.9375), (0.0625, 0.0)]


def pixel_scene(kind: str, meshes: tuple[Mesh, ...], samples: str = "point", size: int = 8,
                lights: tuple = (), ambient: float = 0.0) -> Scene:
    """An 8 x 8 image where pixel (x, y) (y up) covers world [x, x + 1] x [y, y + 1] on z = 0:
    orthographic, or perspective with a 90 degree field of view from z = size / 2."""
    h = size / 2.0
    cam = Camera(eye=[h, h, h], target=[h, h, 0.0], up=[0.0, 1.0, 0.0], kind=kind,
                 fov_y=math.radians(90.0), ortho_height=float(size), near=0.1, far=100.0)
    return Scene("px", size, size, cam, meshes, lights=lights, ambient=[ambient] * 3,
                 background=[0.0] * 3, samples=samples)


def quad(x1: float, y1: float, material: Material, x0: float = -2.0, y0: float = -2.0, **kw) -> Mesh:
    return Mesh("quad", [[x0, y0, 0.0], [x1, y0, 0.0], [x1, y1, 0.0], [x0, y1, 0.0]], [[0, 1, 2], [0, 2, 3]],
                material=material, **kw)


@pytest.mark.parametrize("kind", ["orthographic", "perspective"])
def test_msaa_and_ssaa_coverage_fractions_are_the_sample_patterns(available: MitsubaRenderer, kind: str) -> None:
    """A white quad covering x < 3.7, y < 2.7 (world = pixels): column 3 / row 2 are cut at 0.7
    of a pixel. Vulkan's 4 locations (converted to y up) put 3 of 4 samples at x < 0.7, 3 of 4 at
    y < 0.7 and 2 in the corner; a 4 x 4 ordered grid puts 12 of 16, 12 of 16 and 9 of 16. Both
    cameras (shifted principal point, translated orthographic camera). Measured: exact."""
    white = Material(kind="unlit", color=[1.0, 1.0, 1.0])
    inside = [(x, 1.0 - y) for x, y in VULKAN_4]
    msaa_x = sum(x < 0.7 for x, _ in inside) / 4
    msaa_corner = sum(x < 0.7 and y < 0.7 for x, y in inside) / 4
    in16 = [(x, 1.0 - y) for x, y in VULKAN_16]
    m16_x, m16_y = sum(x < 0.7 for x, _ in in16) / 16, sum(y < 0.7 for _, y in in16) / 16
    m16_corner = sum(x < 0.7 and y < 0.7 for x, y in in16) / 16
    for samples, edge, edge_y, corner in (("msaa4", msaa_x, msaa_x, msaa_corner), ("ssaa4", 12 / 16, 12 / 16, 9 / 16),
                                          ("msaa16", m16_x, m16_y, m16_corner)):
        f = available.render(pixel_scene(kind, (quad(3.7, 2.7, white),), samples))
        img = f.color[::-1, :, 0]  # img[y, x], y up
        report(f"{samples} {kind} quad corner", column=float(img[0, 3]), corner=float(img[2, 3]))
        assert np.allclose(img[:2, :3], 1.0) and np.allclose(img[3:], 0.0) and np.allclose(img[:, 4:], 0.0)
        assert np.allclose(img[:2, 3], edge, atol=1e-6) and np.allclose(img[2, :3], edge_y, atol=1e-6)
        assert abs(float(img[2, 3]) - corner) < 1e-6
        assert np.allclose(f.aovs["mask"][::-1][2, 3], corner)
        assert f"mitsuba:samples:{samples}:{4 if samples == 'msaa4' else 16}_renders" in f.passes
    assert (msaa_x, msaa_corner) == (0.75, 0.5) and (m16_x, m16_y, m16_corner) == (12 / 16, 11 / 16, 8 / 16)


def test_msaa_shades_each_primitive_once_at_the_pixel_center(available: MitsubaRenderer) -> None:
    """MSAA (OpenGL 4.6 14.3.1): a pixel cut by an edge gets coverage x the primitive's color at
    the pixel center, even where the center is outside it (attributes extrapolated), and the
    depth there. A vertex-color quad with red = x / 8 cut at y = 2.5: 2 of the 4 Vulkan samples
    are covered, so row 2 is 0.5 * (x + 1/2) / 8 (per-sample shading would give the samples'
    mean x offset, 3/8 instead of 1/2). Measured: max error 6e-8."""
    pos = [[-2.0, -2.0, 0.0], [10.0, -2.0, 0.0], [10.0, 2.5, 0.0], [-2.0, 2.5, 0.0]]
    colors = [[p[0] / 8.0, 0.0, 0.0] for p in pos]
    mesh = Mesh("ramp", pos, [[0, 1, 2], [0, 2, 3]], material=Material(kind="vertex_color"), colors=colors)
    for kind in ("orthographic", "perspective"):
        f = available.render(pixel_scene(kind, (mesh,), "msaa4"))
        row = f.color[::-1][2, :, 0]
        expect = 0.5 * (np.arange(8) + 0.5) / 8.0
        err = float(np.abs(row - expect).max())
        report(f"msaa center shading {kind}", max_err=err)
        assert err < 1e-6
        assert np.allclose(f.color[::-1][1, :, 0], (np.arange(8) + 0.5) / 8.0, atol=1e-6)
    # the direct integrator shades per sample: MSAA is not claimed there
    direct = MitsubaRenderer("direct")
    assert direct.availability() == (True, "")
    assert direct.missing(["msaa", "ssaa"]) == ["msaa"]
    with pytest.raises(ValueError, match="unshadowed integrator"):
        direct.render(pixel_scene("orthographic", (mesh,), "msaa4"))


@pytest.mark.parametrize("name", ["jaggies_msaa4", "jaggies_ssaa4", "zbuffer_interpenetrating_msaa4",
                                  "sphere_msaa4", "slivers_msaa4"])
def test_antialiased_scenes_match_the_oracle(available: MitsubaRenderer, name: str) -> None:
    """The oracle's MSAA/SSAA scenes (another implementation of the same rules). Measured:
    jaggies msaa4/ssaa4 exact; zbuffer_interpenetrating_msaa4 p99 0, 2 px off by one sample
    (0.225), depth rel 1e-7 (depth of the nearest sample's primitive at the pixel center;
    per-sample depth was 2e-3 off);
    sphere_msaa4 p99 3e-7, 8 px > 1e-4 (max 0.087); slivers_msaa4 2 px off by one sample
    (0.25). The pixels that differ are the oracle's vertex snapping to 1/256 px (a ray tracer
    intersects the exact triangle): against the oracle with 16 subpixel bits all of them
    agree (sphere_msaa4 to 1.8e-6, float32)."""
    sc = load_scene(name).scene
    f = available.render(sc)
    g = oracle_render(sc)
    g16 = oracle_render(dataclasses.replace(sc, subpixel_bits=16))
    err = np.abs(f.color - g.color).max(axis=-1)
    err16 = np.abs(f.color - g16.color).max(axis=-1)
    report(name, max_abs=float(err.max()), px_over_1e4=int((err > 1e-4).sum()),
           p99=float(np.percentile(err, 99)), max_abs_vs_16_bits=float(err16.max()))
    assert float(err16.max()) < 1e-5
    assert int((err > 1e-4).sum()) <= 10
    assert float(np.percentile(err, 99)) < 1e-5
    if name.startswith("zbuffer"):
        assert depth_rel_err(f, g) < 1e-5


@pytest.mark.parametrize("integrator, samples", [("unshadowed", "msaa4"), ("unshadowed", "ssaa4"),
                                                  ("direct", "ssaa2")])
@pytest.mark.parametrize("kind", ["perspective", "orthographic"])
def test_moving_the_sensor_equals_rebuilding_the_scene(available: MitsubaRenderer, kind: str, integrator: str,
                                                       samples: str) -> None:
    """render() builds the Mitsuba scenes once and, per sample position, only changes the
    sensors' traversed parameters (principal point / to_world) and the MSAA shift. Each
    position's image equals, bit for bit, the one of scenes built from scratch at that position
    (Mitsuba's plugin constructor: the previous per-sample rebuild); and the positions really
    differ (the edges of a lit sphere and a two-light scene move between them)."""
    r = MitsubaRenderer(integrator)
    assert r.availability() == (True, "")
    mi, _ = mva.import_mitsuba()
    lights = (PointLight([2.0, 2.5, 3.0], [12.0] * 3), PointLight([-2.0, 1.0, 2.0], [4.0] * 3))
    sc = dataclasses.replace(sphere_scene(24, kind, subdivisions=2, lights=lights), samples=samples)
    offsets = sample_offsets(samples)
    once = r._prepare(mi, sc, r.integrator, offsets[0], center=samples.startswith("msaa"))
    images = []
    for off in offsets:
        moved = r._render_at(mi, sc, once, off)
        rebuilt = r._render_at(mi, sc, r._prepare(mi, sc, r.integrator, off, center=samples.startswith("msaa")), off)
        for a, b in zip(moved, rebuilt, strict=True):
            assert np.array_equal(a, b)
        images.append(moved[0])
    assert all(not np.array_equal(images[0], img) for img in images[1:])
    assert len(once["scenes"]) == (1 if integrator == "unshadowed" else 1 + len(lights))


#: Gouraud vertex cases, each lit by hand (seed "L = L_a + L_d + L_s" with ka = 0.1, Ia = 2, so
#: L_a = 0.2): (lights, eye, shininess, specular_gate, vertex positions, unit normals, expected
#: colors). KD and KS_G are the material's kd and ks.
KD = np.array([0.5, 0.4, 0.3])
KS_G = 0.25
_R5 = 1.0 / math.sqrt(5.0)
GOURAUD_CASES = {
    # light 4 at (0, 0, 2), eye (0, 0, 5): E = 1 at the origin, l = v = h = +z. Normal +z: n.l = n.h = 1;
    # (1, 0, 1)/sqrt 2: both 1/sqrt 2; -x: back-lit, both terms clamp at 0.
    "point": ((PointLight([0.0, 0.0, 2.0], [4.0] * 3),), [0.0, 0.0, 5.0], 10.0, False,
              [[0.0, 0.0, 0.0]] * 3, [[0.0, 0.0, 1.0], [1.0, 0.0, 1.0], [-1.0, 0.0, 0.0]],
              [0.2 + KD + KS_G, 0.2 + KD / math.sqrt(2.0) + KS_G * 2.0**-5, [0.2] * 3]),
    # spot 4 at (0, 0, 2) aimed at the origin, cutoff 0.7 rad (cos 0.7648). Vertex (1.5, 0, 0): l =
    # (-0.6, 0, 0.8), -l.axis = 0.8 >= cos: inside, E = 4 / 2.5^2 = 0.64; the eye (-1.5, 0, 4) is on
    # the ray through the light, so v = l = h: normal +z has n.l = n.h = 0.8, normal l has 1. Vertex
    # (2, 0, 0): -l.axis = 1/sqrt 2 < cos: outside, E = 0 although n.l > 0 (the hard cone).
    "spot_inside_and_outside": (
        (SpotLight([0.0, 0.0, 2.0], [0.0, 0.0, 0.0], [4.0] * 3, cutoff=0.7),), [-1.5, 0.0, 4.0], 10.0, False,
        [[1.5, 0.0, 0.0], [1.5, 0.0, 0.0], [2.0, 0.0, 0.0]], [[0.0, 0.0, 1.0], [-0.6, 0.0, 0.8], [0.0, 0.0, 1.0]],
        [0.2 + 0.64 * 0.8 * KD + 0.64 * KS_G * 0.8**10, 0.2 + 0.64 * KD + 0.64 * KS_G, [0.2] * 3]),
    # directional, irradiance 2 along (-3, 0, -4)/5: l = (0.6, 0, 0.8) everywhere, no falloff. The eye
    # (3, 0, 4) sees the origin and (-3, 0, -4) (twice as far) along v = l = h: normal +z gives the
    # same n.l = n.h = 0.8 at both; normal l gives 1; normal (-0.8, 0, 0.6), perpendicular to l, 0.
    "directional": (
        (DirectionalLight([-3.0, 0.0, -4.0], [2.0] * 3),), [3.0, 0.0, 4.0], 10.0, False,
        [[0.0, 0.0, 0.0], [-3.0, 0.0, -4.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]],
        [[0.0, 0.0, 1.0], [0.0, 0.0, 1.0], [0.6, 0.0, 0.8], [-0.8, 0.0, 0.6]],
        [0.2 + 2 * 0.8 * KD + 2 * KS_G * 0.8**10] * 2 + [0.2 + 2 * KD + 2 * KS_G, [0.2] * 3]),
    # light 25 at (4, 0, -3) (l = (0.8, 0, -0.6), E = 1), eye (0, 0, 5) (v = +z), p = 2:
    # h = (2, 0, 1)/sqrt 5. Normal +z: n.l = -0.6 < 0 but n.h = 1/sqrt 5, so ungated the specular
    # term ks / 5 remains; normal (0.8, 0, 0.6): n.l = 0.28, n.h = 2.2/sqrt 5, lit either way.
    "specular_ungated": (
        (PointLight([4.0, 0.0, -3.0], [25.0] * 3),), [0.0, 0.0, 5.0], 2.0, False,
        [[0.0, 0.0, 0.0]] * 2, [[0.0, 0.0, 1.0], [0.8, 0.0, 0.6]],
        [0.2 + KS_G / 5.0 + 0 * KD, 0.2 + 0.28 * KD + KS_G * (2.2 * _R5) ** 2]),
    # the same with specular_gate: the back-lit vertex (n.l <= 0) loses its specular term
    "specular_gated": (
        (PointLight([4.0, 0.0, -3.0], [25.0] * 3),), [0.0, 0.0, 5.0], 2.0, True,
        [[0.0, 0.0, 0.0]] * 2, [[0.0, 0.0, 1.0], [0.8, 0.0, 0.6]],
        [[0.2] * 3, 0.2 + 0.28 * KD + KS_G * (2.2 * _R5) ** 2]),
    # light 4 at (0, 0, -2), eye (0, 0, 5): l = -z = -v, so v + l = 0 and there is no h: no specular
    # term. Normal -z faces the light (n.l = 1: diffuse only); normal +z is back-lit (ambient only).
    # (v + l is exactly 0 here, so the result is finite and 0 whatever guards the normalization.)
    "v_plus_l_zero": (
        (PointLight([0.0, 0.0, -2.0], [4.0] * 3),), [0.0, 0.0, 5.0], 10.0, False,
        [[0.0, 0.0, 0.0]] * 2, [[0.0, 0.0, -1.0], [0.0, 0.0, 1.0]],
        [0.2 + KD, [0.2] * 3]),
}


@pytest.mark.parametrize("case", sorted(GOURAUD_CASES))
def test_gouraud_vertex_colors_are_the_closed_form_blinn_phong(case: str) -> None:
    """:func:`mgo.gouraud_colors` (the adapter's own per-vertex lighting: Mitsuba only
    interpolates its output) against the seed's formula evaluated by hand for point, spot
    (inside and outside the hard cone), directional lights, the specular gate and v + l = 0;
    each case's geometry is in ``GOURAUD_CASES``."""
    lights, eye, shininess, gate, pos, normals, expect = GOURAUD_CASES[case]
    cam = Camera(eye=eye, target=[0.0, 0.0, 0.0], up=[0.0, 1.0, 0.0])
    mat = Material(kind="blinn_phong", ka=0.1, kd=KD, ks=KS_G, shininess=shininess, shading="gouraud",
                   specular_gate=gate)
    scene = Scene("g", 4, 4, cam, (), lights=lights, ambient=[2.0] * 3)
    n = np.array(normals, dtype=np.float64)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    got = mgo.gouraud_colors(scene, mat, np.array(pos, dtype=np.float64), n)
    expect = np.array([np.broadcast_to(e, (3,)) for e in expect])
    assert np.allclose(got, expect, rtol=0, atol=1e-12), got - expect


def test_gouraud_spot_cone_and_two_lights_sum() -> None:
    """Two lights add (the seed's sum over lights), and the spot's cone is a hard step in
    -l.axis: the spot of the spot case plus the directional light of the directional case, at
    vertices on the x axis from inside the cone (x = 1.5: -l.axis = 0.8) to outside (x = 2, 3).
    Expected: the directional term alone outside, both terms inside (by hand, n = +z, eye far
    up +z so that only diffuse terms are compared: ks = 0)."""
    mat = Material(kind="blinn_phong", ka=0.1, kd=KD, ks=0.0, shininess=10.0, shading="gouraud")
    lights = (SpotLight([0.0, 0.0, 2.0], [0.0, 0.0, 0.0], [4.0] * 3, cutoff=0.7),
              DirectionalLight([-3.0, 0.0, -4.0], [2.0] * 3))
    scene = Scene("g", 4, 4, Camera(eye=[0.0, 0.0, 50.0], target=[0.0, 0.0, 0.0], up=[0.0, 1.0, 0.0]), (),
                  lights=lights, ambient=[2.0] * 3)
    pos = np.array([[1.5, 0.0, 0.0], [2.0, 0.0, 0.0], [3.0, 0.0, 0.0]])
    got = mgo.gouraud_colors(scene, mat, pos, np.tile([0.0, 0.0, 1.0], (3, 1)))
    directional = 0.2 + 2 * 0.8 * KD
    assert np.allclose(got, [directional + 0.64 * 0.8 * KD, directional, directional], rtol=0, atol=1e-12)


def test_gouraud_interpolates_vertex_colors_with_mitsubas_barycentrics(available: MitsubaRenderer) -> None:
    """A screen-parallel triangle (orthographic: perspective-correct = affine) with three
    different vertex normals: each pixel is the barycentric mix of the three closed-form vertex
    colors (:func:`mgo.gouraud_colors`), computed here from the pixel centers. Then the
    shading_gouraud scene against the oracle. Measured: 6e-8; scene max abs 9.8e-7."""
    tri = np.array([[0.2, 0.3, 0.0], [7.6, 0.9, 0.0], [2.1, 7.4, 0.0]])
    n = np.array([[0.3, -0.2, 1.0], [-0.4, 0.1, 1.0], [0.0, 0.5, 0.8]])
    mat = Material(kind="blinn_phong", ka=0.1, kd=[0.5, 0.4, 0.3], ks=0.4, shininess=20.0, shading="gouraud")
    mesh = Mesh("tri", tri, [[0, 1, 2]], material=mat, normals=n)
    scene = pixel_scene("orthographic", (mesh,), lights=(PointLight([6.0, 7.0, 3.0], [30.0] * 3),), ambient=1.0)
    f = available.render(scene)
    vcol = mgo.gouraud_colors(scene, mat, tri, n / np.linalg.norm(n, axis=1, keepdims=True))
    ys, xs = np.nonzero(f.aovs["mask"][::-1] > 0)
    p = np.stack([xs + 0.5, ys + 0.5], axis=1)
    a, b, c = tri[0, :2], tri[1, :2], tri[2, :2]
    def cross(u, w):  # z of the 2-D cross product (np.cross on 2-vectors is deprecated)
        return u[..., 0] * w[..., 1] - u[..., 1] * w[..., 0]

    area = cross(b - a, c - a)
    lam = np.stack([cross(c - b, p - b), cross(a - c, p - c), cross(b - a, p - a)], axis=1) / area
    expect = lam @ vcol
    err = float(np.abs(f.color[::-1][ys, xs] - expect).max())
    sf = load_scene("shading_gouraud")
    assert available.missing(sf.requires) == []
    fs, gs = available.render(sf.scene), oracle_render(sf.scene)
    scene_err = float(np.abs(fs.color - gs.color).max())
    report("gouraud", covered=len(xs), max_err=err, scene_max_abs=scene_err)
    assert len(xs) > 15 and np.all(lam > -1e-9)
    assert err < 1e-5
    assert coverage_diff(fs, gs) == 0 and scene_err < 1e-5


#: The light's direction to the quad, (1, 2, 2) / 3: tilted in x and y, so that T's and B's signs matter.
L_DETAIL = np.array([1.0, 2.0, 2.0]) / 3.0


def _detail_quad(**material) -> Scene:
    mat = Material(kind="blinn_phong", ka=0.2, kd=[0.6, 0.5, 0.4], ks=0.0, shininess=1.0, **material)
    mesh = quad(10.0, 10.0, mat, uvs=[[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]],
                normals=[[0.0, 0.0, 1.0]] * 4)
    return pixel_scene("perspective", (mesh,), lights=(DirectionalLight(-L_DETAIL, [1.0] * 3),), ambient=0.5)


def test_detail_maps_in_closed_form(available: MitsubaRenderer) -> None:
    """On a quad (T = +x = dp/du, B = +y, N = +z) lit by a directional light (E = 1, l = (1, 2,
    2) / 3; ks = 0): a constant normal-map texel encoding n = (0.48, 0.6, 0.64) gives kd n.l;
    a height h = k_u i + k_v j (texel i along u, j along v; bilinear, so linear between texel
    centers) with bump scale c gives the seed's one-texel forward differences c k_u, c k_v and
    n' = normalize(-c k_u, -c k_v, 1); a constant AO of 0.25 gives 0.25 ka Ia. The image sees
    uv in [1/6, 5/6] only, away from the clamped edges. Measured: max error 6e-8."""
    kd, amb = np.array([0.6, 0.5, 0.4]), 0.2 * 0.5
    n_map = np.array([0.48, 0.6, 0.64])
    nm = Texture("nm", np.broadcast_to((n_map + 1.0) / 2.0, (4, 4, 3)), min_filter="linear")
    ku, kv, c, w, h = 0.02, 0.01, 5.0, 32, 16
    height = ku * np.arange(w)[None, :] + kv * np.arange(h)[::-1, None]  # row 0 is the top (v = 1)
    ramp = Texture("h", np.repeat(height[..., None], 3, axis=-1), min_filter="linear", wrap="clamp_to_edge")
    ao = Texture("ao", np.full((4, 4, 3), 0.25), min_filter="linear")
    bumped = np.array([-c * ku, -c * kv, 1.0])
    cases = {"normal_map": (dict(normal_map=nm), amb + kd * float(n_map @ L_DETAIL)),
             "bump": (dict(bump=ramp, bump_scale=c), amb + kd * float(bumped @ L_DETAIL) / np.linalg.norm(bumped)),
             "ao": (dict(ao=ao), 0.25 * amb + kd * float(L_DETAIL[2]))}
    for name, (material, expect) in cases.items():
        f = available.render(_detail_quad(**material))
        err = float(np.abs(f.color - expect).max())
        report(f"detail map {name}", max_err=err)
        assert err < 1e-5, name


@pytest.mark.parametrize("name", ["normal_mapping", "bump_mapping", "ao_map"])
def test_detail_map_scenes_match_the_oracle(available: MitsubaRenderer, name: str) -> None:
    """The canonical bump, normal and AO map scenes against the oracle (its detail_normal and
    ambient_with_occlusion; here Mitsuba's bitmap lookups at the hit's uv and the adapter's
    tangent frame). Measured: max abs 3.2e-6 (bump), 9.3e-6 (normal map), 2.3e-5 (AO, on the
    displaced grid), coverage exact."""
    sf = load_scene(name)
    assert available.missing(sf.requires) == []
    f, g = available.render(sf.scene), oracle_render(sf.scene)
    err = float(np.abs(f.color - g.color).max())
    plain = dataclasses.replace(sf.scene, meshes=tuple(dataclasses.replace(m, material=dataclasses.replace(
        m.material, bump=None, normal_map=None, ao=None)) for m in sf.scene.meshes))
    effect = float(np.abs(oracle_render(plain).color - g.color).max())
    report(name, max_abs=err, effect=effect, ssim=ssim(f.color, g.color))
    assert effect > 0.05
    assert coverage_diff(f, g) == 0
    assert err < 1e-4


@pytest.mark.parametrize("up", [(0.0, 1.0, 0.0), (1.0, 0.0, 0.0)])
def test_sphere_map_coordinates_in_closed_form(available: MitsubaRenderer, up: tuple) -> None:
    """A mirror quad (n = -gaze) under a 90 degree perspective camera: in eye space the
    reflection of pixel (x, y)'s view ray is r = normalize(dx, dy, 1), (dx, dy) the pixel
    center in NDC, whatever the camera's roll. A sphere map whose red and green are the
    texel centers' s and t (linear, so bilinear filtering returns s and t in the interior)
    then shows GL's ``s = rx / m + 1/2``, ``t = ry / m + 1/2``, ``m = 2 sqrt(rx^2 + ry^2 +
    (rz + 1)^2)`` (OpenGL 2.1 2.11.4). The rolled camera (up = +x) fails if r is not taken
    to eye space. Measured: 1.2e-7."""
    n = 16
    s_ramp = (np.arange(n) + 0.5) / n
    img = np.zeros((n, n, 3))
    img[..., 0] = s_ramp[None, :]
    img[..., 1] = s_ramp[::-1, None]  # row 0 is the top: t = 1
    env = EnvironmentMap("ramp", "sphere", img)
    mat = Material(kind="blinn_phong", ka=0.0, kd=0.0, ks=0.0, environment=env, reflectivity=1.0)
    mesh = quad(10.0, 10.0, mat, normals=[[0.0, 0.0, 1.0]] * 4)
    scene = pixel_scene("perspective", (mesh,))
    scene = dataclasses.replace(scene, camera=dataclasses.replace(scene.camera, up=np.array(up)))
    f = available.render(scene)
    y, x = np.mgrid[0:8, 0:8]
    r = np.stack([(x + 0.5) / 4 - 1, (y + 0.5) / 4 - 1, np.ones((8, 8))], axis=-1)
    r /= np.linalg.norm(r, axis=-1, keepdims=True)
    m = 2.0 * np.sqrt(r[..., 0] ** 2 + r[..., 1] ** 2 + (r[..., 2] + 1.0) ** 2)
    expect = np.stack([r[..., 0] / m + 0.5, r[..., 1] / m + 0.5], axis=-1)
    err = float(np.abs(f.color[::-1][..., :2] - expect).max())
    report(f"sphere map coordinates up={up}", max_err=err, passes=",".join(f.passes))
    assert err < 1e-5
    assert np.allclose(f.color[..., 2], 0.0)
    assert "mitsuba:envmap:0:sphere" in f.passes


def test_envmap_sphere_map_scene(available: MitsubaRenderer) -> None:
    """envmap_sphere_map against the oracle (its sphere_map_lookup; here the adapter's own
    coordinates and Mitsuba's bitmap filter, no resampling). Measured: 0 coverage px, max abs
    1.0e-5, SSIM 1.000000."""
    sf = load_scene("envmap_sphere_map")
    assert available.missing(sf.requires) == []
    f, g = available.render(sf.scene), oracle_render(sf.scene)
    err = float(np.abs(f.color - g.color).max())
    plain = dataclasses.replace(sf.scene, meshes=tuple(dataclasses.replace(
        m, material=dataclasses.replace(m.material, environment=None)) for m in sf.scene.meshes))
    effect = float(np.abs(oracle_render(plain).color - g.color).max())
    report("envmap_sphere_map", max_abs=err, effect=effect, ssim=ssim(f.color, g.color))
    assert effect > 0.3
    assert coverage_diff(f, g) == 0
    assert err < 1e-4
