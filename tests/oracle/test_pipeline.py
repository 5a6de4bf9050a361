"""oracle.pipeline end to end, against independent ray-cast facts."""

import math

import numpy as np
import pytest

from oracle import scene as S
from oracle.pipeline import render
from oracle.shading import blinn_phong

W = H = 48
# Ray-cast facts are exact for the continuous triangle; the rasterizer works on vertices
# snapped to subpixel_bits (GL 4.6 14.6). 16 bits put the snapping error (< 2^-17 px) below
# the tolerances used here; at the default 8 bits a vertex may move 1/512 px, which a
# grazing floor amplifies to ~1e-4 relative depth (allowed by the spec, and measured).


def _cam(**kw):
    args = dict(eye=[0, 0, 0], target=[0, 0, -1], up=[0, 1, 0], fov_y=math.radians(60), near=0.5, far=50.0)
    args.update(kw)
    return S.Camera(**args)


def _ray(cam: S.Camera, x: int, row: int) -> np.ndarray:
    """Eye-space direction through the center of pixel (x, row) (row 0 at the top)."""
    t = math.tan(cam.fov_y / 2)
    u = ((x + 0.5) / W * 2 - 1) * t * (W / H)
    v = ((H - 1 - row + 0.5) / H * 2 - 1) * t
    return np.array([u, v, -1.0])


def _floor_scene(material: S.Material, colors=None) -> S.Scene:
    # a floor y = -1 from z = +5 (behind the eye) to z = -40: crosses the near plane
    p = np.array([[-20, -1, 5], [20, -1, 5], [20, -1, -40], [-20, -1, -40]], dtype=float)
    mesh = S.Mesh("floor", p, np.array([[0, 1, 2], [0, 2, 3]]), material, colors=colors,
                  normals=np.tile([0.0, 1.0, 0.0], (4, 1)))
    return S.Scene("floor", W, H, _cam(), (mesh,), subpixel_bits=16,
                   lights=(S.PointLight([0.5, 2.0, -3.0], [6.0, 6.0, 6.0]),), ambient=[0.3] * 3)


def test_floor_crossing_near_plane_depth_is_exact_ray_depth():
    sc = _floor_scene(S.Material(kind="unlit"))
    fr = render(sc)
    assert "clip" in fr.passes
    for row in range(H):
        for x in (0, 17, W - 1):
            d = _ray(sc.camera, x, row)
            if d[1] < 0:
                t = -1.0 / d[1]  # ray hits y = -1 at eye depth t (d_z = -1)
                expect = t if sc.camera.near <= t <= sc.camera.far else np.inf
            else:
                expect = np.inf
            if np.isfinite(expect):
                assert fr.depth[row, x] == pytest.approx(expect, rel=2e-6)
            else:
                assert not np.isfinite(fr.depth[row, x]) or abs(d[1]) < 0.03  # near the horizon


def test_perspective_correct_colors_equal_ray_cast_barycentrics():
    # vertex colors on a receding triangle: the color at a pixel must be the 3-D
    # barycentric interpolation at the point the pixel's ray hits (not the screen-space one)
    p = np.array([[-1.0, -1.0, -1.0], [3.0, -1.0, -12.0], [-1.0, 2.0, -6.0]])
    col = np.eye(3)
    mesh = S.Mesh("t", p, np.array([[0, 1, 2]]), S.Material(kind="vertex_color"), colors=col)
    sc = S.Scene("t", W, H, _cam(), (mesh,), subpixel_bits=16)
    fr = render(sc)
    n = np.cross(p[1] - p[0], p[2] - p[0])
    checked = 0
    for row in range(0, H, 3):
        for x in range(0, W, 3):
            if fr.aovs["mask"][row, x] == 0:
                continue
            d = _ray(sc.camera, x, row)
            q = d * (n @ p[0]) / (n @ d)
            areas = [np.linalg.norm(np.cross(p[(i + 1) % 3] - q, p[(i + 2) % 3] - q)) for i in range(3)]
            bary = np.array(areas) / np.linalg.norm(n)
            np.testing.assert_allclose(fr.color[row, x], bary, atol=2e-5)
            assert fr.depth[row, x] == pytest.approx(-q[2], rel=1e-5)
            checked += 1
    assert checked > 50


def test_phong_shading_on_a_plane_equals_blinn_phong_at_the_hit_point():
    mat = S.Material(kind="blinn_phong", ka=[0.2, 0.1, 0.1], kd=[0.6, 0.5, 0.4], ks=[0.3] * 3, shininess=20)
    sc = _floor_scene(mat)
    fr = render(sc)
    light = sc.lights[0]
    for row in range(H // 2 + 2, H, 4):
        for x in range(0, W, 5):
            d = _ray(sc.camera, x, row)
            q = d * (-1.0 / d[1])
            expect = blinn_phong([0, 1, 0], q, sc.camera.eye, light.position, light.intensity,
                                 mat.ka, mat.kd, mat.ks, mat.shininess, sc.ambient)
            np.testing.assert_allclose(fr.color[row, x], expect, rtol=1e-5, atol=1e-6)


def _two_triangles(order):
    near = S.Mesh("near", np.array([[-1, -1, -2], [1, -1, -2], [0, 1, -2.0]]), np.array([[0, 1, 2]]),
                  S.Material(kind="unlit", color=[1, 0, 0]))
    far = S.Mesh("far", np.array([[-2, -2, -4], [2, -2, -4], [0, 2, -4.0]]), np.array([[0, 1, 2]]),
                 S.Material(kind="unlit", color=[0, 0, 1]))
    meshes = (near, far) if order else (far, near)
    return S.Scene("z", W, H, _cam(), meshes)


def test_z_buffer_is_independent_of_drawing_order():
    # seed: "Same result with different orders of drawing triangles"
    a, b = render(_two_triangles(True)), render(_two_triangles(False))
    assert np.array_equal(a.color, b.color) and np.array_equal(a.depth, b.depth)
    assert a.color[H // 2, W // 2].tolist() == [1, 0, 0]  # the near one wins in the middle


def test_msaa_resolves_edges_and_builds_per_sample_passes():
    sc = _two_triangles(True)
    one = render(sc)
    four = render(S.Scene("z4", W, H, sc.camera, sc.meshes, samples="msaa4"))
    assert "resolve" not in one.passes and "resolve" in four.passes
    frac = four.aovs["mask"]
    assert set(np.unique(frac)) <= {0, 0.25, 0.5, 0.75, 1.0}
    assert np.any((frac > 0) & (frac < 1))  # partially covered edge pixels
    inner = one.aovs["mask"] == 1
    interior = inner & (frac == 1)
    np.testing.assert_array_equal(one.color[interior], four.color[interior])


def test_shading_frequencies_differ_as_the_seed_says():
    from oracle.primitives import icosphere

    p, f, n = icosphere(1)
    out = {}
    for mode in ("flat", "gouraud", "phong"):
        mat = S.Material(shading=mode, ks=[0.6] * 3, shininess=40)
        sc = S.Scene(mode, W, H, _cam(eye=[0, 0, 3], target=[0, 0, 0]), (S.Mesh("s", p, f, mat, normals=n),),
                     lights=(S.PointLight([2, 2, 3], [10] * 3),))
        out[mode] = render(sc)
    # flat: one color per face, so far fewer distinct colors than per-pixel shading
    distinct = {m: len(np.unique(out[m].color.reshape(-1, 3), axis=0)) for m in out}
    assert distinct["flat"] <= len(f) + 1 < distinct["gouraud"]
    assert not np.array_equal(out["gouraud"].color, out["phong"].color)


def test_render_is_deterministic():
    sc = _floor_scene(S.Material())
    a, b = render(sc), render(sc)
    assert a.color.tobytes() == b.color.tobytes() and a.depth.tobytes() == b.depth.tobytes()


def test_background_and_nothing_visible():
    mesh = S.Mesh("behind", np.array([[0, 0, 1.0], [1, 0, 1], [0, 1, 1]]), np.array([[0, 1, 2]]),
                  S.Material(kind="unlit"))
    fr = render(S.Scene("b", 8, 8, _cam(), (mesh,), background=[0.1, 0.2, 0.3]))
    assert np.all(np.isinf(fr.depth))
    np.testing.assert_allclose(fr.color, np.broadcast_to([0.1, 0.2, 0.3], (8, 8, 3)), rtol=1e-6)
    assert "shade" not in fr.passes


def test_batched_z_buffer_equals_the_seed_loop_including_ties():
    from oracle.pipeline import zbuffer, zbuffer_literal
    from oracle.raster import offsets_to_fixed, sample_offsets, snap

    rng = np.random.default_rng(7)
    xy = rng.uniform(-4, 36, size=(60, 3, 2))
    xy[30:40] = xy[20:30]  # exact duplicates: equal depths, the earlier triangle must win
    d = rng.uniform(-0.1, 1.1, size=(60, 3))  # some samples beyond near/far are clipped
    d[30:40] = d[20:30]
    for samples in ("point", "msaa4"):
        offs = offsets_to_fixed(sample_offsets(samples))
        fixed = snap(xy)
        za, pa = zbuffer(fixed, xy, d, 32, 32, offs, 8)
        zb, pb = zbuffer_literal(fixed, xy, d, 32, 32, offs, 8)
        assert np.array_equal(za, zb) and np.array_equal(pa, pb)
        assert not np.any((pa >= 30) & (pa < 40))  # duplicates never beat their originals


def test_analytic_sampling_is_the_exact_area_average():
    from oracle.raster import analytic_coverage

    tri = np.array([[-0.9, -0.7, -1.0], [0.8, -0.2, -1.0], [0.1, 0.85, -1.0]])
    cam = S.Camera(eye=[0, 0, 0], target=[0, 0, -1], up=[0, 1, 0], kind="orthographic", ortho_height=2.0,
                   near=0.5, far=5)
    mesh = S.Mesh("t", tri, np.array([[0, 1, 2]]), S.Material(kind="unlit", color=[1.0, 0.5, 0.25]))
    fr = render(S.Scene("a", 32, 32, cam, (mesh,), samples="analytic", background=[0.0, 0.0, 0.1]))
    a = analytic_coverage((tri[:, :2] + 1) * 16, 32, 32)  # orthographic: NDC = xy, viewport to 32 px
    np.testing.assert_allclose(fr.color[..., 0], a, atol=1e-6)
    np.testing.assert_allclose(fr.color[..., 2], 0.25 * a + 0.1 * (1 - a), atol=1e-6)
    assert "analytic_coverage" in fr.passes
    # overlapping triangles are refused rather than approximated
    two = (mesh, S.Mesh("u", tri + [0.1, 0, -0.5], np.array([[0, 1, 2]]), S.Material(kind="unlit")))
    with pytest.raises(ValueError, match="overlap"):
        render(S.Scene("b", 32, 32, cam, two, samples="analytic"))


def test_batched_sample_depth_is_bit_identical_to_the_literal_form():
    from oracle.pipeline import sample_depth as _sample_depth
    from oracle.pipeline import sample_depth_batch as _sample_depth_batch

    rng = np.random.default_rng(11)
    screen = rng.uniform(-50, 600, size=(40, 3, 2))
    screen[5, 2] = screen[5, 0] + 0.5 * (screen[5, 1] - screen[5, 0])  # zero area in float
    depth = rng.uniform(0, 1, size=(40, 3))
    tri = rng.integers(0, 40, 5000)
    x, y = rng.uniform(0, 512, 5000), rng.uniform(0, 512, 5000)
    for sel in (tri != 5, slice(None)):  # without and with the degenerate triangle
        lit = _sample_depth(np.stack([x[sel], y[sel]], -1), screen[tri[sel]], depth[tri[sel]])
        assert np.array_equal(_sample_depth_batch(screen, depth, tri[sel], x[sel], y[sel]), lit)


@pytest.mark.parametrize("bits", [1, 8, 12, 16])
def test_a_huge_triangle_covering_the_screen_covers_every_pixel_at_any_subpixel_precision(bits):
    """Hard case: vertices ~1e6 px off screen. The guard band keeps the snapped coordinates
    within the int64-exact range at every allowed precision (a fixed 2^20 px band drew
    nothing from 12 subpixel bits on: the edge functions overflowed)."""
    from oracle import pipeline as pl
    from oracle.raster import MAX_FIXED

    tri = S.Mesh("big", np.array([[-1e5, -1e5, -2.0], [1e5, -1e5, -2.0], [0.0, 1e5, -2.0]]), np.array([[0, 1, 2]]),
                 S.Material(kind="unlit", color=[0.25, 0.5, 1.0]))
    sc = S.Scene("big", W, H - 8, _cam(), (tri,), subpixel_bits=bits)
    fr = pl.render(sc)
    assert fr.aovs["mask"].min() == 1.0
    assert np.all(fr.color == np.float32([0.25, 0.5, 1.0]))
    # the band's reach (image half-size + guard) in fixed point stays inside the exact range
    assert (0.5 * 8192 + pl.guard_band_px(bits)) * 2**bits <= MAX_FIXED


def test_rasterizers_refuse_coordinates_beyond_the_exact_range():
    from oracle.raster import MAX_FIXED, offsets_to_fixed, rasterize_batch, rasterize_fixed, sample_offsets

    offs = offsets_to_fixed(sample_offsets("point"))
    v = np.array([[0, 0], [MAX_FIXED + 1, 0], [0, 1 << 10]], dtype=np.int64)
    for f in (lambda: rasterize_fixed(v, 8, 8, offs), lambda: rasterize_batch(v[None], 8, 8, offs)):
        with pytest.raises(ValueError, match="guard band"):
            f()


NEARLY_COLLINEAR = [  # float64 (hex): zero area by one way of writing it, not by another; each covers a sample
    ["0x1.8891da151c980p+6", "0x1.a246ccca48e48p+6", "-0x1.4efd6dbed1b5ap+6", "-0x1.2fb60aae757bcp+6",
     "-0x1.2a128e99ee3ccp+6", "-0x1.0b138cb9ea43ep+6"],  # cross product at A is 0, at B is not
    ["0x1.cb4f250e51742p+6", "0x1.990e98d256cf0p+7", "0x1.21157c3c88e58p+3", "0x1.08e27e8186928p+7",
     "0x1.0b05cb73b9996p+5", "0x1.2a0f5c1065260p+7"],
    ["0x1.03d0765336800p+2", "0x1.1f7e2d162f364p+7", "0x1.6b60e2b8d3d4ep+7", "-0x1.48b42b496256cp+5",
     "0x1.5bb55b97b78b9p+6", "0x1.cc246286a9f0cp+5"],  # cross product at A is not 0, a denominator is
]


@pytest.mark.parametrize("hexes", NEARLY_COLLINEAR)
def test_nearly_collinear_triangles_take_their_centroid_depth_in_both_z_buffers(hexes):
    """Found by review: the batched depth tested a different zero-area expression than the
    literal one, so a sliver that covers a sample got depth 3.8e14 (clipped away) in one and
    0.5 in the other; with a zero barycentric denominator the literal form raised."""
    from oracle.pipeline import zbuffer, zbuffer_literal
    from oracle.raster import offsets_to_fixed, sample_offsets, snap

    tri = np.array([float.fromhex(h) for h in hexes]).reshape(1, 3, 2)
    d = np.array([[0.1, 0.5, 0.9]])
    offs = offsets_to_fixed(sample_offsets("point"))
    za, pa = zbuffer(snap(tri), tri, d, 256, 256, offs, 8)
    zb, pb = zbuffer_literal(snap(tri), tri, d, 256, 256, offs, 8)
    assert np.array_equal(za, zb) and np.array_equal(pa, pb)
    assert (pa >= 0).sum() >= 1
    assert np.allclose(za[pa >= 0], 0.5, rtol=0, atol=1e-15)  # the centroid's depth (0.1 + 0.5 + 0.9) / 3


@pytest.mark.parametrize("name,change", [("texture_perspective_correct", ""), ("texture_minification_trilinear", ""),
                                         ("texture_grazing", ""), ("normal_mapping", ""),
                                         ("texture_perspective_correct", "msaa4"),
                                         ("texture_perspective_correct", "clipped")])
def test_texture_coords_per_triangle_equal_the_literal_form(name, change, monkeypatch):
    """The pipeline's texture_coords (terms once per raster triangle) against
    texture_coords_literal (every term per evaluation): the whole frame, AOVs included, bit
    for bit, on textured and detail-normal scenes, with MSAA, and with the textured plane
    cut by the near plane (clipped pieces share a source face but not their terms)."""
    import dataclasses

    import oracle.pipeline as P
    from conformance.scene import load_scene
    from oracle.pipeline import interpolation as I

    sc = load_scene(name).scene
    if change == "msaa4":
        sc = dataclasses.replace(sc, samples="msaa4")
    if change == "clipped":
        (mesh,) = sc.meshes
        world = np.c_[mesh.positions, np.ones(len(mesh.positions))] @ mesh.model.T
        depth = -(world @ sc.camera.view().T)[:, 2]
        assert depth.min() < np.median(depth) < depth.max()  # the near plane cuts the plane
        sc = dataclasses.replace(sc, camera=dataclasses.replace(sc.camera, near=float(np.median(depth))))
    fast = P.render(sc)
    monkeypatch.setattr(P, "texture_coords", I.texture_coords_literal)
    literal = P.render(sc)
    assert np.array_equal(fast.color, literal.color)
    for k in literal.aovs:
        assert np.array_equal(fast.aovs[k], literal.aovs[k], equal_nan=True), k
