"""Surface detail through the pipeline: bump, normal, environment, solid and AO maps.

Each against an independent fact: a flat detail map changes nothing; a mirror's center
pixel reflects the view ray straight back; a solid texture's k_d is the texture at the
shaded point; an AO map scales only the ambient term.
"""

import numpy as np
import pytest

from oracle import envmap
from oracle import scene as S
from oracle.pipeline import render
from oracle.primitives import icosphere, quad
from oracle.shading import blinn_phong
from oracle.surface import marble

CAM = S.Camera(eye=[0, 0, 3], target=[0, 0, 0], up=[0, 1, 0], fov_y=0.7, near=0.1, far=20)
LIGHT = S.PointLight([1.0, 1.5, 2.0], [5, 5, 5])


def _quad_scene(mat, size=48):
    p, f, uv = quad(2.0, 2.0)
    return S.Scene("q", size, size, CAM, (S.Mesh("q", p, f, mat, uvs=uv, normals=np.tile([0.0, 0, 1], (4, 1))),),
                   lights=(LIGHT,), ambient=[0.2] * 3)


def test_flat_bump_and_flat_normal_maps_change_nothing():
    plain = render(_quad_scene(S.Material()))
    flat_h = S.Texture("h", np.full((16, 16, 3), 0.7), min_filter="linear")
    flat_n = S.Texture("n", np.broadcast_to([0.5, 0.5, 1.0], (16, 16, 3)), min_filter="linear")
    bumped = render(_quad_scene(S.Material(bump=flat_h, bump_scale=5.0)))
    mapped = render(_quad_scene(S.Material(normal_map=flat_n)))
    np.testing.assert_allclose(bumped.color, plain.color, atol=1e-6)
    np.testing.assert_allclose(mapped.color, plain.color, atol=1e-6)


def test_a_slope_in_the_height_field_tilts_the_normal_away_from_uphill():
    # h = u: the seed's dp/du = c (h(u+1) - h(u)) > 0, n = (-dp/du, 0, 1) leans to -x,
    # so a light at -x gets brighter and one at +x darker than on the flat quad
    ramp = np.broadcast_to(np.linspace(0, 1, 16)[None, :, None], (16, 16, 3)).copy()
    tex = S.Texture("h", ramp, min_filter="linear", wrap="clamp_to_edge")
    p, f, uv = quad(2.0, 2.0)
    n = np.tile([0.0, 0, 1], (4, 1))

    def scene(m, light):
        return S.Scene("q", 32, 32, CAM, (S.Mesh("q", p, f, m, uvs=uv, normals=n),), lights=(light,))

    for lx, sign in ((-3.0, 1), (3.0, -1)):
        light = S.PointLight([lx, 0.0, 1.0], [5, 5, 5])
        flat = render(scene(S.Material(ks=[0, 0, 0]), light))
        bumped = render(scene(S.Material(ks=[0, 0, 0], bump=tex, bump_scale=20.0), light))
        assert sign * (bumped.color[16, 16, 0] - flat.color[16, 16, 0]) > 0.01


def test_mirror_sphere_center_reflects_the_face_behind_the_camera():
    faces = np.random.default_rng(3).random((6, 8, 8, 3))
    env = S.EnvironmentMap("e", "cube", faces)
    p, f, n = icosphere(4)
    mat = S.Material(ka=[0, 0, 0], kd=[0, 0, 0], ks=[0, 0, 0], environment=env, reflectivity=[0.8] * 3)
    fr = render(S.Scene("m", 33, 33, CAM, (S.Mesh("s", p, f, mat, normals=n),), lights=(LIGHT,)))
    # at the center the normal faces the eye: r = reflect(-v, n) = +z, the +z face's center
    expect = 0.8 * envmap.cube_lookup(faces, [0.0, 0.0, 1.0])
    np.testing.assert_allclose(fr.color[16, 16], expect, atol=2e-3)


def test_solid_texture_is_kd_at_the_shaded_point():
    p, f, uv = quad(2.0, 2.0)
    colors = np.array([[0.9, 0.9, 0.8], [0.2, 0.1, 0.1]])
    mat = S.Material(ka=[0, 0, 0], ks=[0, 0, 0], solid="marble", solid_scale=2.0, solid_colors=colors)
    sc = S.Scene("s", 33, 33, CAM, (S.Mesh("q", p, f, mat, normals=np.tile([0.0, 0, 1], (4, 1))),), lights=(LIGHT,))
    fr = render(sc)
    # the center pixel's ray hits the quad at the origin
    kd = mat.kd * (colors[0] + marble(np.zeros(3) * 2.0) * (colors[1] - colors[0]))  # k_d x solid color
    expect = blinn_phong([0, 0, 1], [0, 0, 0], CAM.eye, LIGHT.position, LIGHT.intensity, 0, kd, 0, 1, 0)
    np.testing.assert_allclose(fr.color[16, 16], expect, rtol=1e-5)


def test_ao_map_scales_the_ambient_term_only():
    ao = S.Texture("ao", np.full((8, 8, 3), 0.25), min_filter="linear")
    base = dict(ka=[0.4, 0.4, 0.4], kd=[0, 0, 0], ks=[0, 0, 0])
    plain = render(_quad_scene(S.Material(**base)))
    occl = render(_quad_scene(S.Material(ao=ao, **base)))
    covered = plain.aovs["mask"] > 0
    np.testing.assert_allclose(occl.color[covered], 0.25 * plain.color[covered], rtol=1e-6)


def test_detail_maps_need_per_pixel_shading():
    tex = S.Texture("h", np.zeros((4, 4, 3)), min_filter="linear")
    with pytest.raises(ValueError, match="phong shading"):
        S.Material(shading="gouraud", bump=tex)


def test_displacement_moves_vertices_by_the_height_texture():
    from conformance.scene import load_scene

    sf = load_scene("displacement_mapping")
    z = sf.scene.meshes[0].positions[:, 2]
    assert z.min() >= -1e-12 and z.max() == pytest.approx(0.15, abs=0.01)  # h in [0, 1] times scale


@pytest.mark.parametrize("kind", ["bump", "normal_map"])
def test_detail_normals_from_per_face_tangents_equal_per_fragment_ones(kind):
    """Tangents computed once per face drawn and gathered are, to the bit, those the
    literal per-fragment form computes (Lengyel's formula on each fragment's triangle),
    on a mesh of many triangles with fragments in arbitrary face order."""
    from oracle.pipeline.environment import detail_normal

    rng = np.random.default_rng(7)
    p, f, _ = icosphere(2)
    uv = np.stack([0.5 + 0.5 * np.arctan2(p[:, 0], p[:, 2]) / np.pi, 0.5 + 0.5 * p[:, 1]], axis=1) + rng.uniform(
        0, 1e-3, size=(len(p), 2))
    tex = S.Texture("d", rng.uniform(size=(16, 16, 3)), min_filter="linear")
    mat = S.Material(bump=tex, bump_scale=2.0) if kind == "bump" else S.Material(normal_map=tex)
    mesh = S.Mesh("s", p, f, mat, uvs=uv)
    face = rng.integers(0, len(f), size=3000)
    face[:5] = face[0]  # repeated faces
    w = rng.uniform(size=(face.size, 3))
    w /= w.sum(axis=1, keepdims=True)
    frag_uv = np.einsum("nk,nkj->nj", w, uv[f[face]])
    n = p[f[face]].mean(axis=1)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    literal = detail_normal(mesh, p, f[face], frag_uv, n)
    fast = detail_normal(mesh, p, f[face], frag_uv, n, face)
    np.testing.assert_array_equal(fast.view(np.int64), literal.view(np.int64))
    assert np.all(np.isfinite(literal)) and not np.allclose(literal, n)  # the detail map did something
