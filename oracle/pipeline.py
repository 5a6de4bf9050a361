"""The oracle renderer: Scene -> Frame, building only the passes the scene needs.

The seed's rasterization pipeline, in order:

1. ``setup``: model, view, projection (seed "MVP"); per-vertex world position, normal,
   eye-space z.
2. ``clip``: homogeneous clipping against the near plane and a guard band, before the
   divide (only when a triangle needs it; :func:`oracle.camera.clip_triangle`).
3. ``raster``: perspective divide, viewport (seed "Screen"), snapping and exact coverage
   of every sample (:mod:`oracle.raster`), and the z-buffer test per sample with depth
   linear in screen space (seed "z-buffer"; OpenGL 4.6 section 14.6.1). Snapping decides
   coverage only: depth and attributes are evaluated on the exact triangle.
4. ``shade``: a visibility buffer is shaded once per (pixel, triangle) for MSAA at the
   pixel center (OpenGL 4.6 section 14.3.1: one fragment shader run per pixel per
   primitive), or per sample for point and ordered-grid sampling; attributes are
   interpolated perspective-correctly (:func:`oracle.interpolate.perspective_correct`).
   Textures build their mip pyramid (``mip_pyramid:NAME``) only when a pixel is minified
   with a mipmapping filter; shadow-casting lights build ``shadow_map:K:SIZE`` (or trace
   ``shadow_ray:K``) only when present.
5. ``resolve``: average of the samples of a pixel (a box filter over the pixel; only
   with more than one sample); ``analytic_coverage_fast`` instead for ``samples = "analytic"``.

``Frame.passes`` lists what was built and ``Frame.work`` what it cost, so a test can show
that a scene without a feature pays nothing for it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from oracle import camera as cam
from oracle import envmap as env
from oracle import texture as tx
from oracle.interpolate import barycentric, perspective_correct, perspective_correct_derivatives
from oracle.lighting import Shadows, incident
from oracle.raster import (
    analytic_coverage_fast,
    offsets_to_fixed,
    parse_samples,
    rasterize_batch,
    rasterize_fixed,
    sample_offsets,
    snap,
)
from oracle.scene import Frame, Mesh, Scene
from oracle.shading import ambient, diffuse, face_normals, n_dot_half, specular, transform_normals, vertex_normals
from oracle.surface import ambient_with_occlusion, bump_normal, marble, normal_map, triangle_tangents, wood
from oracle.texture import mip_level
from oracle.texturing import TextureSampler
from oracle.vector import normalize


def guard_band_px(bits: int) -> float:
    """How far beyond the image's center triangles may reach, in pixels, before they are
    clipped: ``2^(28 - bits)`` (2^20 px at 8 subpixel bits, 4,096 at 16).

    Not in the seed (D3D11 section 15.3 "Guard band"). With the image's half-size at most
    2^12 px (``MAX_IMAGE_SIDE`` 8192), snapped coordinates then stay within 2^29 fixed-point
    units, differences within 2^30, and the products of the edge functions within 2^61:
    exact in int64. A fixed 2^20 px band overflowed from 12 subpixel bits on (a triangle
    covering the whole screen drew nothing)."""
    return 2.0 ** (28 - int(bits))


def clip_planes(scene: Scene) -> list[NDArray]:
    """The planes the pipeline clips triangles against, in clip space: the near plane
    (OpenGL 4.6 section 13.7) and the four planes of the guard band (:func:`guard_band_px`)."""
    guard = max(guard_band_px(scene.subpixel_bits) / (0.5 * max(scene.width, scene.height)), 1.0)
    return [cam.NEAR_PLANE, *cam.guard_band_planes(guard)]


@dataclass
class _Primitives:
    """Screen-ready triangles after clipping (T of them)."""

    clip: NDArray[np.float64]  # (T, 3, 4)
    weights: NDArray[np.float64]  # (T, 3, 3) weights on the source face's vertices
    mesh: NDArray[np.int64]  # (T,)
    face: NDArray[np.int64]  # (T,)


@dataclass
class _MeshData:
    world: NDArray[np.float64]  # (N, 3)
    eye_z: NDArray[np.float64]  # (N,)
    normals: NDArray[np.float64] | None  # (N, 3) world space, unit


def _setup(scene: Scene, view: NDArray, proj: NDArray) -> tuple[list[_MeshData], list[NDArray]]:
    data, clips = [], []
    for mesh in scene.meshes:
        hom = np.concatenate([mesh.positions, np.ones((len(mesh.positions), 1))], axis=1)
        world = hom @ mesh.model.T
        eye = world @ view.T
        clips.append(eye @ proj.T)
        normals = None
        if mesh.material.needs_normals:
            n = mesh.normals if mesh.normals is not None else vertex_normals(
                mesh.positions, mesh.indices)
            normals = transform_normals(n, mesh.model)
        data.append(_MeshData(world[:, :3] / world[:, 3:], eye[:, 2] / eye[:, 3], normals))
    return data, clips


def _clip(scene: Scene, clips: list[NDArray], passes: list[str]) -> _Primitives:
    planes = clip_planes(scene)
    out_c, out_w, out_m, out_f = [], [], [], []
    clipped_any = False
    for m, (mesh, clip) in enumerate(zip(scene.meshes, clips, strict=True)):
        tri = clip[mesh.indices]  # (F, 3, 4)
        d = np.stack([tri @ p for p in planes], axis=-1)  # (F, 3, planes)
        ok = np.all(d >= 0, axis=(1, 2))
        keep = np.nonzero(ok)[0]
        out_c.append(tri[keep])
        out_w.append(np.broadcast_to(np.eye(3), (len(keep), 3, 3)))
        out_m.append(np.full(len(keep), m))
        out_f.append(keep)
        for f in np.nonzero(~ok)[0]:
            clipped_any = True
            for c, w in cam.clip_triangle(tri[f], planes):
                out_c.append(c[None])
                out_w.append(w[None])
                out_m.append(np.array([m]))
                out_f.append(np.array([f]))
    if clipped_any:
        passes.append("clip")
    if not out_c:
        return _Primitives(np.zeros((0, 3, 4)), np.zeros((0, 3, 3)),
                           np.zeros(0, np.int64), np.zeros(0, np.int64))
    return _Primitives(np.concatenate(out_c), np.concatenate(out_w),
                       np.concatenate(out_m).astype(np.int64),
                       np.concatenate(out_f).astype(np.int64))


def _shade_blinn_phong(scene: Scene, mat, pos: NDArray, n: NDArray, shadows: Shadows | None = None,
                       occlusion: NDArray | None = None) -> NDArray:
    """Seed "Blinn-Phong Reflection Model": ``k_a I_a`` (times an ambient-occlusion map's
    value, when given) plus, per light, the diffuse and specular terms times the light's
    visibility (seed "Shadow mapping")."""
    out = np.broadcast_to(ambient(mat.ka, scene.ambient), pos.shape).copy()
    if occlusion is not None:
        out = ambient_with_occlusion(mat.ka, scene.ambient, occlusion)
    if not scene.lights:
        return out
    v = normalize(scene.camera.eye - pos)
    for k, light in enumerate(scene.lights):
        l, energy = incident(light, pos)  # energy = I / r^2 (or a directional irradiance)
        n_dot_l = np.sum(n * l, axis=-1)
        term = diffuse(mat.kd, energy, 1.0, n_dot_l) + specular(
            mat.ks, energy, 1.0, n_dot_half(n, v, l), mat.shininess, n_dot_l if mat.specular_gate else None)
        vis = shadows.visibility(k, light, pos) if shadows is not None else None
        out += term if vis is None else term * vis[..., None]
    return out


@dataclass
class _Fragments:
    """What shading needs to know about each (pixel, primitive) evaluation."""

    face: NDArray[np.int64]  # (n,) source face
    bary: NDArray[np.float64]  # (n, 3) perspective-correct weights on the source face
    lam: NDArray[np.float64]  # (n, 3) screen-space barycentrics on the raster triangle
    tri_xy: NDArray[np.float64]  # (n, 3, 2) raster triangle, pixels (snapped)
    w: NDArray[np.float64]  # (n, 3) clip w of the raster triangle
    weights: NDArray[np.float64]  # (n, 3, 3) raster vertices as weights of source vertices
    uv: NDArray[np.float64] | None = None  # (n, 2) texture coordinates, when textured
    duv: NDArray[np.float64] | None = None  # (n, 4) du/dx, dv/dx, du/dy, dv/dy (uv units per pixel)
    normal: NDArray[np.float64] | None = None  # (n, 3) interpolated vertex normal, normalized


def _texture_coords(mesh: Mesh, fr: _Fragments) -> None:
    """Perspective-correct (u, v) at each sample and its exact screen derivatives."""
    uv_src = mesh.uvs[mesh.indices[fr.face]]  # (n, 3, 2)
    uv_raster = np.einsum("nki,nij->nkj", fr.weights, uv_src)
    fr.uv, ddx, ddy = perspective_correct_derivatives(fr.lam, fr.tri_xy, fr.w, uv_raster)
    fr.duv = np.concatenate([ddx, ddy], axis=1)


def _texture_color(mesh: Mesh, fr: _Fragments, sampler: TextureSampler) -> NDArray:
    """Seed "Applying textures": (u, v) at the sample, then texture.sample(u, v)."""
    return sampler.sample(mesh.material.texture, fr.uv, fr.duv[:, :2], fr.duv[:, 2:])


def _shade_mesh(scene: Scene, mesh: Mesh, md: _MeshData, fr: _Fragments, sampler: TextureSampler,
                shadows: Shadows | None) -> NDArray:
    mat = mesh.material
    face, bary = fr.face, fr.bary
    vidx = mesh.indices[face]  # (n, 3)

    def interp(attr: NDArray) -> NDArray:
        return np.einsum("ni,nik->nk", bary, attr[vidx])

    texcolor = _texture_color(mesh, fr, sampler) if mat.texture is not None else None
    if mat.kind == "unlit":
        base = np.broadcast_to(mat.color, (len(face), 3))
        base = base * texcolor if texcolor is not None else base.copy()
        if mat.environment is not None:
            base = base + reflection(scene, mat, interp(md.world), normalize(interp(md.normals)))
        return base
    if mat.kind == "vertex_color":
        return interp(mesh.colors)
    if texcolor is not None:
        # the texture is k_d (seed), so lighting is evaluated per sample whatever the frequency
        mat = _with_kd(mat, texcolor)
    if mat.shading == "flat":
        # one normal and one color per face (seed "Flat shading"); the seed does not say where a
        # face's color is evaluated: the oracle uses the face centroid (so it is constant per face)
        fn = face_normals(md.world, mesh.indices[face])
        centroid = md.world[vidx].mean(axis=1)
        return _shade_blinn_phong(scene, mat, centroid, fn, shadows)
    if mat.shading == "gouraud":
        # colors computed at vertices, interpolated across the triangle (seed "Gouraud")
        vcol = _shade_blinn_phong(scene, mat, md.world, md.normals, shadows)
        return interp(vcol)
    pos = interp(md.world)
    n = fr.normal if fr.normal is not None else normalize(interp(md.normals))  # seed: "... should normalize"
    if mat.bump is not None or mat.normal_map is not None:
        n = _detail_normal(mesh, md, fr, n)
    if mat.solid is not None:
        mat = _with_kd(mat, _solid_kd(mat, pos))  # multiplies k_d, as an image texture does
    occ = None
    if mat.ao is not None:
        occ = tx.sample_bilinear(mat.ao.image[..., 0], fr.uv[:, 0], fr.uv[:, 1], mat.ao.wrap)
    color = _shade_blinn_phong(scene, mat, pos, n, shadows, occ)
    if mat.environment is not None:
        color = color + reflection(scene, mat, pos, n)
    return color


def _solid_kd(mat, pos: NDArray) -> NDArray:
    """Seed "3D procedural noise + solid modeling": the solid texture's color at the point
    (a blend of ``solid_colors`` by marble or wood), which multiplies k_d."""
    f = marble if mat.solid == "marble" else wood
    t = f(pos * mat.solid_scale)[..., None]
    return mat.solid_colors[0] + t * (mat.solid_colors[1] - mat.solid_colors[0])


def _detail_normal(mesh: Mesh, md: _MeshData, fr: _Fragments, n: NDArray) -> NDArray:
    return detail_normal(mesh, md.world, mesh.indices[fr.face], fr.uv, n)


def detail_normal(mesh: Mesh, world: NDArray, vidx: NDArray, frag_uv: NDArray, n: NDArray) -> NDArray:
    """Seed "Bump mapping" (3D form, in the triangle's tangent frame) or a normal map.

    ``world`` (N, 3) the mesh's world positions, ``vidx`` (n, 3) each fragment's face,
    ``frag_uv`` (n, 2) its texture coordinates, ``n`` (n, 3) its interpolated unit normal.
    """
    mat = mesh.material
    p, uv = world[vidx], mesh.uvs[vidx]
    t, b = triangle_tangents(p[:, 0], p[:, 1], p[:, 2], uv[:, 0], uv[:, 1], uv[:, 2])
    s0, t0 = frag_uv[:, 0], frag_uv[:, 1]
    if mat.bump is not None:
        img = mat.bump.image[..., 0]
        hgt, wid = img.shape
        h0 = tx.sample_bilinear(img, s0, t0, mat.bump.wrap)
        # seed: dp/du = c1 (h(u+1) - h(u)), dp/dv = c2 (h(v+1) - h(v)): one texel forward
        du = mat.bump_scale * (tx.sample_bilinear(img, s0 + 1.0 / wid, t0, mat.bump.wrap) - h0)
        dv = mat.bump_scale * (tx.sample_bilinear(img, s0, t0 + 1.0 / hgt, mat.bump.wrap) - h0)
        return bump_normal(n, t, du, dv, b)
    rgb = tx.sample_bilinear(mat.normal_map.image, s0, t0, mat.normal_map.wrap)
    return normal_map(n, t, rgb, b)


def reflection(scene: Scene, mat, pos: NDArray, n: NDArray) -> NDArray:
    """Seed "Environment map": the color the mirror direction sees, times reflectivity."""
    v = normalize(scene.camera.eye - pos)
    r = env.reflect(-v, n)
    e = mat.environment
    if e.kind == "cube":
        c = env.cube_lookup(e.image, r, e.filter)
    elif e.kind == "latlong":
        c = env.latlong_lookup(e.image, r, e.filter)
    else:  # the GL sphere map is indexed by eye-space reflection vectors
        c = env.sphere_map_lookup(e.image, r @ scene.camera.view()[:3, :3].T, e.filter)
    return mat.reflectivity * c


class _PerFragmentKd:
    """A material view whose k_d varies per fragment (a texture), other fields as given."""

    def __init__(self, mat, kd: NDArray) -> None:
        self._mat, self.kd = mat, kd

    def __getattr__(self, name: str):
        return getattr(self._mat, name)


def _with_kd(mat, texcolor: NDArray):
    return _PerFragmentKd(mat, mat.kd * texcolor)


def screen_barycentric(p: NDArray, tri: NDArray) -> NDArray:
    """Screen-space barycentrics (n, 3) of points p (n, 2) in triangles tri (n, 3, 2).

    The seed's general formula (:func:`oracle.interpolate.barycentric`) on the unsnapped
    window positions. Snapping decides coverage only: attributes and depth are evaluated
    on the exact triangle, as llvmpipe and ray tracers do (measured: evaluating them on
    snapped vertices moved uv by up to 3 texels near a horizon).
    """
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    flat = _zero_area_in_float(a, b, c)
    if not flat.any():  # the usual case: no masked copies
        return np.stack(barycentric(p, a, b, c), axis=-1)
    out = np.full((len(p), 3), 1.0 / 3.0)  # zero-area in float, not once snapped: its centroid
    ok = ~flat
    if ok.any():
        out[ok] = np.stack(barycentric(p[ok], a[ok], b[ok], c[ok]), axis=-1)
    return out


def _zero_area_in_float(a: NDArray, b: NDArray, c: NDArray) -> NDArray[np.bool_]:
    """Triangles (rows of a, b, c) that have zero area in float64 by any of the three ways
    of writing it: the cross product at A, and the denominators of
    :func:`oracle.interpolate.barycentric` (at B and at C). For a nearly collinear triangle
    (non-degenerate once snapped, so it covers samples) one can round to 0 while another
    does not; barycentric would then raise, so all three count, and such a triangle is
    evaluated at its centroid."""
    xa, ya, xb, yb, xc, yc = a[:, 0], a[:, 1], b[:, 0], b[:, 1], c[:, 0], c[:, 1]
    area2 = (xb - xa) * (yc - ya) - (yb - ya) * (xc - xa)
    den_a = -(xa - xb) * (yc - yb) + (ya - yb) * (xc - xb)
    den_b = -(xb - xc) * (ya - yc) + (yb - yc) * (xa - xc)
    return (area2 == 0.0) | (den_a == 0.0) | (den_b == 0.0)


def _sample_depth(p: NDArray, tri: NDArray, d: NDArray) -> NDArray:
    """Window depth at samples: linear in screen space, ``z = sum(lambda_i d_i)``."""
    lam = screen_barycentric(p, tri)
    return lam[:, 0] * d[:, 0] + lam[:, 1] * d[:, 1] + lam[:, 2] * d[:, 2]


def _sample_depth_batch(screen: NDArray, depth: NDArray, tri: NDArray, x: NDArray, y: NDArray) -> NDArray:
    """:func:`_sample_depth` for fragments of many triangles: the same arithmetic, with the
    per-triangle terms of :func:`oracle.interpolate.barycentric` (vertex differences and
    denominators) computed once per triangle and gathered, not once per fragment. Bit-for-bit
    equal to the literal form (tested): each fragment sees the same operations on the same
    float64 values.

    ``screen`` (T, 3, 2) exact window positions, ``depth`` (T, 3) window depths, ``tri`` (n,)
    the triangle of each fragment, ``x``, ``y`` (n,) its sample position in pixels.
    """
    a, b, c = screen[:, 0], screen[:, 1], screen[:, 2]
    xa, ya, xb, yb, xc, yc = a[:, 0], a[:, 1], b[:, 0], b[:, 1], c[:, 0], c[:, 1]
    flat = _zero_area_in_float(a, b, c)
    den_a = np.where(flat, 1.0, -(xa - xb) * (yc - yb) + (ya - yb) * (xc - xb))
    den_b = np.where(flat, 1.0, -(xb - xc) * (ya - yc) + (yb - yc) * (xa - xc))
    k = np.stack([xb, yb, yc - yb, xc - xb, den_a, xc, yc, ya - yc, xa - xc, den_b,
                  depth[:, 0], depth[:, 1], depth[:, 2]], axis=-1)[tri]
    alpha = (-(x - k[:, 0]) * k[:, 2] + (y - k[:, 1]) * k[:, 3]) / k[:, 4]
    beta = (-(x - k[:, 5]) * k[:, 7] + (y - k[:, 6]) * k[:, 8]) / k[:, 9]
    z = alpha * k[:, 10] + beta * k[:, 11] + (1.0 - alpha - beta) * k[:, 12]
    f = flat[tri]
    if f.any():  # the literal form's centroid, with its arithmetic
        third = 1.0 / 3.0
        z[f] = third * k[f, 10] + third * k[f, 11] + third * k[f, 12]
    return z


def _sample_xy(x: NDArray, y: NDArray, s: NDArray, offs: NDArray, bits: int) -> NDArray:
    one = float(1 << bits)
    return np.stack([x + offs[s, 0] / one, y + offs[s, 1] / one], axis=-1)


def zbuffer_literal(fixed: NDArray, screen: NDArray, depth: NDArray, w_px: int, h_px: int, offs: NDArray,
                    bits: int) -> tuple[NDArray, NDArray]:
    """The seed's z-buffer pseudo code, triangle by triangle: ``if (z < zbuffer[x, y])``.

    Coverage from the snapped triangle ``fixed``; depth from the exact one ``screen``.
    Depth buffer initialized to infinity; samples outside 0 <= z <= 1 are clipped (the
    far plane, per sample). Returns (zbuffer, primitive id) per sample, (H, W, S).
    """
    zbuf = np.full((h_px, w_px, len(offs)), np.inf)
    prim = np.full((h_px, w_px, len(offs)), -1, dtype=np.int64)
    for t in range(len(fixed)):
        fr = rasterize_fixed(fixed[t], w_px, h_px, offs, bits)
        if fr is None:
            continue
        n = len(fr.x)
        z = _sample_depth(_sample_xy(fr.x, fr.y, fr.s, offs, bits), np.broadcast_to(screen[t], (n, 3, 2)),
                          np.broadcast_to(depth[t], (n, 3)))
        row = h_px - 1 - fr.y
        hit = (z < zbuf[row, fr.x, fr.s]) & (z >= 0.0) & (z <= 1.0)
        zbuf[row[hit], fr.x[hit], fr.s[hit]] = z[hit]
        prim[row[hit], fr.x[hit], fr.s[hit]] = t
    return zbuf, prim


def zbuffer(fixed: NDArray, screen: NDArray, depth: NDArray, w_px: int, h_px: int, offs: NDArray,
            bits: int) -> tuple[NDArray, NDArray]:
    """Same result as :func:`zbuffer_literal`, all triangles at once.

    The sequential LESS test leaves at each sample the smallest z, and among equal z the
    earliest triangle: two unbuffered minimum reductions per sample give exactly that,
    without the loop.
    """
    n_s = len(offs)
    zbuf = np.full(h_px * w_px * n_s, np.inf)
    prim = np.full(h_px * w_px * n_s, -1, dtype=np.int64)
    fb = rasterize_batch(fixed, w_px, h_px, offs, bits)
    if len(fb.tri):
        one = float(1 << bits)
        z = _sample_depth_batch(screen, depth, fb.tri, fb.x + offs[fb.s, 0] / one, fb.y + offs[fb.s, 1] / one)
        keep = (z >= 0.0) & (z <= 1.0)
        sid = (((h_px - 1 - fb.y) * w_px + fb.x) * n_s + fb.s)[keep]
        z, tri = z[keep], fb.tri[keep]
        # smallest z per sample, then the earliest triangle among those at that z
        np.minimum.at(zbuf, sid, z)
        at_min = z == zbuf[sid]
        first_tri = np.full(zbuf.shape, np.iinfo(np.int64).max)
        np.minimum.at(first_tri, sid[at_min], tri[at_min])
        hit = first_tri != np.iinfo(np.int64).max
        prim[hit] = first_tri[hit]
    return zbuf.reshape(h_px, w_px, n_s), prim.reshape(h_px, w_px, n_s)


def render(scene: Scene) -> Frame:
    """Render a scene with the oracle: the seed's pipeline (MVP, clipping, viewport,
    rasterization with the z-buffer, shading, resolve); see the module docstring for the
    passes and the spec clauses where the seed is silent."""
    passes: list[str] = ["setup"]
    work: dict[str, int] = {}
    w_px, h_px = scene.width, scene.height
    kind, n_s = parse_samples(scene.samples)
    bits = scene.subpixel_bits
    offs = offsets_to_fixed(sample_offsets(scene.samples), bits)
    view = scene.camera.view()
    proj = scene.camera.projection(scene.aspect)
    vp = cam.viewport(w_px, h_px)

    meshdata, clips = _setup(scene, view, proj)
    prims = _clip(scene, clips, passes)

    # raster: divide, viewport, snap, coverage, z-buffer (seed pseudo code)
    passes.append("raster")
    w = prims.clip[..., 3]  # (T, 3) > 0 after near clipping
    ndc = prims.clip[..., :3] / w[..., None]
    screen = np.einsum("ij,tkj->tki", vp[:2, :3], ndc) + vp[:2, 3]
    depth = cam.window_depth(ndc[..., 2])
    fixed = snap(screen, bits) if len(screen) else np.zeros((0, 3, 2), np.int64)
    zbuf, prim = zbuffer(fixed, screen, depth, w_px, h_px, offs, bits)
    work["samples"] = h_px * w_px * n_s

    color = np.broadcast_to(scene.background, (h_px, w_px, n_s, 3)).copy()
    eye_depth = np.full((h_px, w_px, n_s), np.inf)
    u_aov: dict[str, NDArray] = {}  # per shading evaluation; NaN (or -1) where not defined
    rr, cc, ss = np.nonzero(prim >= 0)
    if len(rr):
        passes.append("shade")
        pid = prim[rr, cc, ss]
        one = 1 << bits
        if kind == "msaa" and n_s > 1:
            # one shading evaluation per (pixel, primitive), at the pixel center
            key = (rr * w_px + cc) * len(fixed) + pid
            uniq, inv = np.unique(key, return_inverse=True)
            u_pid = uniq % len(fixed)
            u_pix = uniq // len(fixed)
            ex = (u_pix % w_px) * one + one // 2
            ey = (h_px - 1 - u_pix // w_px) * one + one // 2
        else:
            inv = np.arange(len(pid))
            u_pid = pid
            ex = cc * one + offs[ss, 0]
            ey = (h_px - 1 - rr) * one + offs[ss, 1]
        tri_xy = screen[u_pid]  # (n, 3, 2) exact window positions
        lam = screen_barycentric(np.stack([ex, ey], axis=-1) / float(one), tri_xy)
        beta = perspective_correct(lam, w[u_pid])
        b_src = np.einsum("nk,nki->ni", beta, prims.weights[u_pid])
        n_u = len(u_pid)
        u_col = np.zeros((n_u, 3))
        u_depth = np.zeros(n_u)
        offsets = np.cumsum([0] + [len(m.indices) for m in scene.meshes])
        u_aov["face_id"] = (offsets[prims.mesh[u_pid]] + prims.face[u_pid])[:, None].astype(np.float64)
        u_aov["bary"] = b_src
        work["shaded"] = n_u
        sampler = TextureSampler(passes, work)
        shadows = None
        if any(light.shadow is not None for light in scene.lights):
            world_tris = np.concatenate(
                [md.world[mesh.indices] for md, mesh in zip(meshdata, scene.meshes, strict=True)])
            shadows = Shadows(scene, world_tris, passes, work)
        for m, mesh in enumerate(scene.meshes):
            sel = np.nonzero(prims.mesh[u_pid] == m)[0]
            if not len(sel):
                continue
            if len(sel) == n_u:  # one mesh has every evaluation: views, not gathered copies
                sel = slice(None)
            face = prims.face[u_pid[sel]]
            frs = _Fragments(face, b_src[sel], lam[sel], tri_xy[sel], w[u_pid[sel]], prims.weights[u_pid[sel]])
            if mesh.material.needs_uvs:
                _texture_coords(mesh, frs)
                _put(u_aov, "uv", sel, frs.uv, n_u)
                _put(u_aov, "duv", sel, frs.duv, n_u)
                tex = mesh.material.texture
                if tex is not None:
                    size = np.array(tex.image.shape[1::-1] * 2, dtype=np.float64)
                    d = frs.duv * size  # in texels: du/dx, dv/dx, du/dy, dv/dy
                    _put(u_aov, "lod", sel, mip_level(d[:, 0], d[:, 1], d[:, 2], d[:, 3], tex.lod_bias)[:, None], n_u)
            if meshdata[m].normals is not None:  # the AOV is the shading normal before bump/normal maps
                frs.normal = normalize(np.einsum("ni,nik->nk", b_src[sel], meshdata[m].normals[mesh.indices[face]]))
                _put(u_aov, "normal", sel, frs.normal, n_u)
            u_col[sel] = _shade_mesh(scene, mesh, meshdata[m], frs, sampler, shadows)
            u_depth[sel] = -np.einsum("ni,ni->n", b_src[sel], meshdata[m].eye_z[mesh.indices[face]])
        color[rr, cc, ss] = u_col[inv]
        eye_depth[rr, cc, ss] = u_depth[inv]

    covered = prim >= 0
    if n_s > 1:
        passes.append("resolve")
        work["resolved_samples"] = h_px * w_px * n_s
    out_color = color.mean(axis=2)
    nearest = np.argmin(zbuf, axis=2)
    out_depth = np.take_along_axis(eye_depth, nearest[..., None], axis=2)[..., 0]
    aovs = {"mask": covered.mean(axis=2).astype(np.float32)}
    if kind == "analytic":
        out_color, aovs["mask"] = _analytic(scene, screen, prims, passes, work)
    # per-pixel AOVs of the nearest sample: face_id (-1 background), bary, normal, uv, duv, lod
    for name, vals in u_aov.items():
        if n_s == 1:  # the nearest sample is the only one: write per pixel
            near = np.full((h_px, w_px, vals.shape[1]), np.nan)
            near[rr, cc] = vals[inv]
        else:
            per_sample = np.full((h_px, w_px, n_s, vals.shape[1]), np.nan)
            per_sample[rr, cc, ss] = vals[inv]
            near = np.take_along_axis(per_sample, nearest[..., None, None], axis=2)[:, :, 0]
        aovs[name] = near[..., 0] if vals.shape[1] == 1 else near
    if "face_id" in aovs:
        aovs["face_id"] = np.where(np.isnan(aovs["face_id"]), -1, aovs["face_id"]).astype(np.int64)
    return Frame(
        color=out_color.astype(np.float32),
        depth=out_depth.astype(np.float32),
        aovs=aovs,
        passes=passes,
        work=work,
    )


def _analytic(scene: Scene, screen: NDArray, prims: _Primitives, passes: list[str],
              work: dict[str, int]) -> tuple[NDArray, NDArray]:
    """Seed "Antialiasing by averaging values in pixel area": each pixel is the average of
    the scene over its area, the box-filtered limit of infinitely many samples.

    Exact for flat-colored (unlit, untextured) triangles that do not overlap on screen,
    which is what it is for (edges, fans, stars): ``color = sum_t a_t c_t + (1 - sum a_t) bg``
    with ``a_t`` the exact area of triangle t in the pixel. The area comes from
    :func:`oracle.raster.analytic_coverage_fast` (closed form per pixel column; 20-40x faster
    on the canonical scenes, docs/BENCHMARKS.md), which ``tests/oracle/test_raster.py``
    holds equal to the literal polygon clipping of :func:`oracle.raster.analytic_coverage`
    to 1e-12 for vertices within about 100 px of the image; both are float64 formulas whose
    rounding grows with the coordinates (about 1e-10 apart, and from the exact area, at 1e6
    px). Overlapping triangles would need
    hidden-surface removal inside each pixel; the oracle refuses them (sum of areas > 1)
    rather than approximate.
    """
    for mesh in scene.meshes:
        if mesh.material.kind != "unlit" or mesh.material.texture is not None or mesh.material.environment:
            raise ValueError(f"samples 'analytic': mesh {mesh.name!r} must be unlit and untextured")
    passes.append("analytic_coverage")
    h, w = scene.height, scene.width
    area = np.zeros((h, w))
    color = np.zeros((h, w, 3))
    for t in range(len(screen)):
        a = analytic_coverage_fast(screen[t], w, h)
        area += a
        color += a[..., None] * scene.meshes[prims.mesh[t]].material.color
        work["analytic_pixels"] = work.get("analytic_pixels", 0) + int(np.count_nonzero(a))
    if np.any(area > 1.0 + 1e-9):
        raise ValueError("samples 'analytic': triangles overlap on screen (a pixel's areas sum to "
                         f"{area.max():.6g} > 1); use ssaaK for overlapping geometry")
    color += (1.0 - np.minimum(area, 1.0))[..., None] * scene.background
    return color, area.astype(np.float32)


def _put(aovs: dict[str, NDArray], name: str, sel: NDArray, values: NDArray, n: int) -> None:
    """Write one mesh's values of an AOV into the per-evaluation array (NaN elsewhere)."""
    if name not in aovs:
        aovs[name] = np.full((n, values.shape[1]), np.nan)
    aovs[name][sel] = values
