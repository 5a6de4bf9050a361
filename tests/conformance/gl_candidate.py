"""Candidate renderers with other conventions than the oracle's, for the tests of declared
conventions and precision (``tests/conformance/test_conventions.py``).

:class:`GLWindowRaster` is an independent float32 rasterizer written the way OpenGL
hardware works, not the way the oracle does: vertices transformed by one float32 MVP
matrix, divided and mapped by GL's viewport transform into window coordinates with y up
(OpenGL 4.6 section 13.8.1), snapped to 8 subpixel bits with round-half-to-even (as
D3D11 3.4.2 converts), and rasterized with exact integer edge functions, the D3D11
3.4.2.1 top-left rule and the standard sample locations applied literally to the
framebuffer's own rows, memory row 0 being window y = 0 (the bottom of the picture).
The image is read back the way every GL program does (glReadPixels returns the bottom row
first) and stored row 0 at the top. It declares what it does: origin bottom-left, the
standard positions (as GL_SAMPLE_POSITION reports them: from the pixel's lower-left
corner), float32 vertices. It draws unlit, vertex-colored and Phong-shaded Blinn-Phong
meshes under point lights, point sampled or with MSAA (one evaluation per pixel at its
center), with a per-sample z-buffer.

:class:`Unorm8Oracle` is the oracle read back through an 8-bit unorm render target;
:class:`Unorm8PhongReflection` adds a real bug (Phong's reflection vector instead of
Blinn-Phong's half vector) to it. :class:`TrilinearOnly` is the oracle behind an API with
trilinear as its only mipmapped filter (``tests/conformance/test_texture_capabilities.py``).
"""

from __future__ import annotations

import numpy as np

from conformance.renderers.base import Renderer
from oracle.pipeline import render
from oracle.scene import Frame, Scene

F32 = np.float32
#: D3D11 / Vulkan standard sample locations (Vulkan 1.3 Table 43), as the hardware
#: applies them: offsets from the corner of the pixel at the framebuffer's origin.
STANDARD = {1: [(0.5, 0.5)], 4: [(0.375, 0.125), (0.875, 0.375), (0.125, 0.625), (0.625, 0.875)]}


def _look_at(eye, target, up) -> np.ndarray:
    eye, target, up = (np.asarray(a, np.float64) for a in (eye, target, up))
    w = eye - target
    w /= np.linalg.norm(w)
    u = np.cross(up, w)
    u /= np.linalg.norm(u)
    v = np.cross(w, u)
    m = np.eye(4)
    m[0, :3], m[1, :3], m[2, :3] = u, v, w
    m[:3, 3] = -m[:3, :3] @ eye
    return m


def _projection(scene: Scene) -> np.ndarray:
    c, aspect = scene.camera, scene.width / scene.height
    n, f = c.near, c.far
    if c.kind == "perspective":
        t = 1.0 / np.tan(c.fov_y / 2.0)
        return np.array([[t / aspect, 0, 0, 0], [0, t, 0, 0], [0, 0, (f + n) / (f - n), 2 * f * n / (f - n)],
                         [0, 0, -1, 0]])
    t = c.ortho_height / 2.0
    r = t * aspect
    return np.array([[1 / r, 0, 0, 0], [0, 1 / t, 0, 0], [0, 0, 2 / (f - n), (f + n) / (f - n)], [0, 0, 0, 1]])


def _top_or_left(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> bool:
    """D3D11 3.4.2.1 in a y-down framebuffer: a top edge is horizontal with the third
    vertex below it (larger row); a left edge is not horizontal and has the interior to
    its right (larger x at the third vertex's row)."""
    dx, dy = int(b[0] - a[0]), int(b[1] - a[1])
    if dy == 0:
        return int(c[1]) > int(a[1])
    return (int(c[0] - a[0]) * dy - int(c[1] - a[1]) * dx) * (1 if dy > 0 else -1) > 0


class GLWindowRaster(Renderer):
    """A float32 rasterizer in GL window coordinates (module docstring)."""

    name = "gl-window"
    capabilities = frozenset({"coverage", "depth", "perspective", "orthographic", "unlit", "vertex_color",
                              "blinn_phong", "phong_shading", "msaa", "top_left_rule"})
    conventions = {"origin": "bottom-left", "sample_positions": {"4": [list(p) for p in STANDARD[4]]},
                   "vertex_precision": "float32", "subpixel_bits": 8}
    bits = 8

    def render(self, scene: Scene) -> Frame:
        w_px, h_px = scene.width, scene.height
        kind = scene.samples
        n_s = 1 if kind == "point" else int(kind.removeprefix("msaa"))
        locs = STANDARD[n_s]
        one = 1 << self.bits
        offs = np.array([[round(x * one), round(y * one)] for x, y in locs], np.int64)
        zbuf = np.full((h_px, w_px, n_s), np.inf, F32)  # memory order: row 0 = window y 0
        col = np.broadcast_to(scene.background.astype(F32), (h_px, w_px, n_s, 3)).copy()
        eye_d = np.full((h_px, w_px, n_s), np.inf, F32)
        view, proj = _look_at(scene.camera.eye, scene.camera.target, scene.camera.up), _projection(scene)
        for mesh in scene.meshes:
            mvp = (proj @ view @ mesh.model).astype(F32)  # the one matrix an application uploads
            p = np.concatenate([mesh.positions.astype(F32), np.ones((len(mesh.positions), 1), F32)], 1)
            clip = p @ mvp.T
            eye_z = (p @ (view @ mesh.model).astype(F32).T)[:, 2]
            if np.any(clip[:, 3] <= 0):
                raise ValueError("gl-window: a vertex behind the eye (no near clipping)")
            ndc = clip[:, :3] / clip[:, 3:]
            win = np.stack([F32(w_px / 2) * ndc[:, 0] + F32(w_px / 2),
                            F32(h_px / 2) * ndc[:, 1] + F32(h_px / 2)], 1)  # y up: GL window coordinates
            zw = (F32(1) - ndc[:, 2]) / F32(2)
            fixed = np.rint(win.astype(np.float64) * one).astype(np.int64)  # round half to even
            world, normals = _world(mesh)
            for tri in mesh.indices:
                self._triangle(scene, mesh, tri, fixed[tri], win[tri], zw[tri], clip[tri, 3], eye_z[tri],
                               offs, zbuf, col, eye_d, world, normals)
        color = col.mean(axis=2)
        cov = np.isfinite(zbuf)
        nearest = np.argmin(zbuf, axis=2)
        depth = np.take_along_axis(eye_d, nearest[..., None], axis=2)[..., 0]
        # glReadPixels returns the bottom row first: store row 0 at the top
        return Frame(color=color[::-1].astype(F32).copy(), depth=depth[::-1].copy(),
                     aovs={"mask": cov.mean(axis=2)[::-1].astype(F32).copy()}, passes=["gl-window"])

    def _triangle(self, scene, mesh, tri, v, win, zw, w, eye_z, offs, zbuf, col, eye_d, world, normals) -> None:
        h_px, w_px, n_s = zbuf.shape
        one = 1 << self.bits
        area = int((v[1, 0] - v[0, 0]) * (v[2, 1] - v[0, 1]) - (v[1, 1] - v[0, 1]) * (v[2, 0] - v[0, 0]))
        if area == 0:
            return
        sign = 1 if area > 0 else -1
        x0, x1 = max(0, int(v[:, 0].min()) >> self.bits), min(w_px - 1, int(v[:, 0].max()) >> self.bits)
        y0, y1 = max(0, int(v[:, 1].min()) >> self.bits), min(h_px - 1, int(v[:, 1].max()) >> self.bits)
        if x0 > x1 or y0 > y1:
            return
        gx, gy = np.meshgrid(np.arange(x0, x1 + 1), np.arange(y0, y1 + 1), indexing="xy")
        px = gx[..., None] * one + offs[:, 0]
        py = gy[..., None] * one + offs[:, 1]
        inside = np.ones(px.shape, bool)
        for i, j, k in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
            e = sign * ((v[j, 0] - v[i, 0]) * (py - v[i, 1]) - (v[j, 1] - v[i, 1]) * (px - v[i, 0]))
            inside &= (e > 0) | ((e == 0) & _top_or_left(v[i], v[j], v[k]))
        if not inside.any():
            return
        # depth: window z linear in window coordinates, float32 plane equation on the unsnapped triangle
        sx, sy = (px / F32(one)).astype(F32), (py / F32(one)).astype(F32)
        lam = _bary(win, sx, sy)
        z = lam[0] * zw[0] + lam[1] * zw[1] + lam[2] * zw[2]
        gyy, gxx = gy[..., None] * np.ones(n_s, int), gx[..., None] * np.ones(n_s, int)
        ss = np.broadcast_to(np.arange(n_s), px.shape)
        hit = inside & (z < zbuf[gyy, gxx, ss]) & (z >= 0) & (z <= 1)
        if not hit.any():
            return
        # one evaluation per pixel at its center (MSAA), perspective-correct
        cx, cy = (gx + F32(0.5)).astype(F32), (gy + F32(0.5)).astype(F32)
        lc = _bary(win, cx[..., None], cy[..., None])
        q = [lc[i] / w[i] for i in range(3)]
        s = q[0] + q[1] + q[2]
        if mesh.material.kind == "vertex_color":
            vc = mesh.colors[tri].astype(F32)
            c = sum(q[i][..., None] * vc[i] for i in range(3)) / s[..., None]
        elif mesh.material.kind == "blinn_phong":
            pos = sum(q[i][..., None] * world[tri[i]] for i in range(3)) / s[..., None]
            nrm = sum(q[i][..., None] * normals[tri[i]] for i in range(3))
            c = _blinn_phong(scene, mesh.material, pos, nrm / np.linalg.norm(nrm, axis=-1, keepdims=True))
        else:
            c = np.broadcast_to(mesh.material.color.astype(F32), (*lam[0].shape, 3))
        # eye depth of the evaluation (the pixel center), as the suite's Frame defines it under MSAA
        ez = np.broadcast_to(-(q[0] * eye_z[0] + q[1] * eye_z[1] + q[2] * eye_z[2]) / s, px.shape)
        r, cc, si = gyy[hit], gxx[hit], ss[hit]
        zbuf[r, cc, si] = z[hit]
        col[r, cc, si] = np.broadcast_to(c, (*hit.shape, 3))[hit]
        eye_d[r, cc, si] = ez[hit]


def _world(mesh) -> tuple[np.ndarray, np.ndarray | None]:
    """World positions and unit world normals (a fragment shader's inputs; the suite's
    vertex normals when the mesh has none)."""
    from oracle.shading import vertex_normals
    from oracle.transform import normal_matrix

    hom = np.c_[mesh.positions, np.ones(len(mesh.positions))] @ mesh.model.T
    if mesh.material.kind != "blinn_phong":
        return hom[:, :3], None
    if mesh.material.shading != "phong":
        raise ValueError(f"gl-window: {mesh.material.shading} shading is not implemented")
    n = mesh.normals if mesh.normals is not None else vertex_normals(mesh.positions, mesh.indices)
    n = n @ normal_matrix(mesh.model).T
    return hom[:, :3] / hom[:, 3:], n / np.linalg.norm(n, axis=-1, keepdims=True)


def _blinn_phong(scene: Scene, mat, pos: np.ndarray, n: np.ndarray) -> np.ndarray:
    """ka Ia + sum over point lights of kd (I / r^2) max(0, n.l) + ks (I / r^2) max(0, n.h)^p."""
    out = np.broadcast_to(mat.ka * scene.ambient, pos.shape).copy()
    v = scene.camera.eye - pos
    v /= np.linalg.norm(v, axis=-1, keepdims=True)
    for light in scene.lights:
        to_l = light.position - pos
        r2 = np.sum(to_l * to_l, axis=-1, keepdims=True)
        l = to_l / np.sqrt(r2)
        h = v + l
        h /= np.linalg.norm(h, axis=-1, keepdims=True)
        e = light.intensity / r2
        out += mat.kd * e * np.maximum(0, np.sum(n * l, -1, keepdims=True))
        out += mat.ks * e * np.maximum(0, np.sum(n * h, -1, keepdims=True)) ** mat.shininess
    return out


def _bary(win: np.ndarray, x: np.ndarray, y: np.ndarray) -> list[np.ndarray]:
    (xa, ya), (xb, yb), (xc, yc) = win
    den = (xb - xa) * (yc - ya) - (yb - ya) * (xc - xa)
    lb = ((x - xa) * (yc - ya) - (y - ya) * (xc - xa)) / den
    lc = ((xb - xa) * (y - ya) - (yb - ya) * (x - xa)) / den
    return [F32(1) - lb - lc, lb, lc]


class GLWindowRasterUndeclared(GLWindowRaster):
    """The same renderer declaring nothing: judged as if it rasterized in image terms."""

    name = "gl-window-undeclared"
    conventions = None


class Unorm8Oracle(Renderer):
    """The oracle read back through an 8-bit unorm target: ``round(255 clamp(c)) / 255``."""

    name = "unorm8-oracle"
    conventions = {"color_format": "unorm8", "vertex_precision": "float64"}
    capabilities = frozenset({"coverage", "depth", "perspective", "orthographic", "unlit", "vertex_color",
                              "blinn_phong", "phong_shading", "gouraud_shading", "flat_shading", "msaa", "ssaa",
                              "multiple_lights", "top_left_rule", "texture.nearest", "texture.bilinear",
                              "texture.mipmap_nearest", "texture.mipmap_linear"})

    def frame(self, scene: Scene) -> Frame:
        return render(scene)

    def render(self, scene: Scene) -> Frame:
        f = self.frame(scene)
        q = (np.rint(np.clip(f.color.astype(np.float64), 0, 1) * 255) / 255).astype(F32)
        return Frame(color=q, depth=f.depth, aovs={"mask": f.aovs["mask"]}, passes=[*f.passes, "unorm8"])


class FormatOracle(Unorm8Oracle):
    """The oracle read back through a render target of ``fmt`` (sRGB-encoded 8 bits or
    half floats), declaring it; conversions written out here (IEC 61966-2-1, IEEE 754)."""

    fmt = "srgb8"

    def __init__(self, fmt: str = "srgb8") -> None:
        self.fmt = fmt
        self.conventions = {"color_format": fmt, "vertex_precision": "float64"}

    def render(self, scene: Scene) -> Frame:
        f = self.frame(scene)
        c = np.clip(f.color.astype(np.float64), 0, 1) if self.fmt == "srgb8" else f.color.astype(np.float64)
        if self.fmt == "srgb8":
            e = np.where(c <= 0.0031308, 12.92 * c, 1.055 * c ** (1 / 2.4) - 0.055)
            e = np.rint(e * 255) / 255
            q = np.where(e <= 0.04045, e / 12.92, ((e + 0.055) / 1.055) ** 2.4)
        else:
            q = c.astype(np.float16).astype(np.float64)
        return Frame(color=q.astype(F32), depth=f.depth, aovs={"mask": f.aovs["mask"]}, passes=[*f.passes, self.fmt])


class Unorm8Undeclared(Unorm8Oracle):
    """The same 8-bit frames, declaring nothing (float32 is assumed)."""

    name = "unorm8-undeclared"
    conventions = None


class Unorm8PhongReflection(Unorm8Oracle):
    """An 8-bit renderer with a real bug: Phong's ``(r . v)^p`` instead of Blinn-Phong's
    ``(n . h)^p`` (the seed's "Blinn-Phong Reflection Model" uses the half vector)."""

    name = "unorm8-phong"

    def frame(self, scene: Scene) -> Frame:
        import mutants

        return mutants.PhongReflection().render(scene)


class BadKey(GLWindowRaster):
    """Declares a misspelled key: the run must refuse it at start-up (exit 2)."""

    name = "bad-key"
    conventions = {"orign": "bottom-left"}


class TrilinearOnly(Renderer):
    """The oracle behind an API whose only mipmapped min filter is trilinear (as WebGPU's
    sampler, ``mipmapFilter`` linear, or a GL ES profile exposing LINEAR_MIPMAP_LINEAR
    alone): it declares ``texture.mipmap_linear`` and not ``texture.mipmap_nearest``, and
    refuses a one-level (``*_mipmap_nearest``) filter as such an API would."""

    name = "trilinear-only"
    capabilities = frozenset({"coverage", "depth", "perspective", "orthographic", "unlit", "vertex_color",
                              "texture.nearest", "texture.bilinear", "texture.mipmap_linear"})

    def render(self, scene: Scene) -> Frame:
        for mesh in scene.meshes:
            tex = getattr(mesh.material, "texture", None)
            if tex is not None and tex.min_filter.endswith("_mipmap_nearest"):
                raise ValueError(f"min_filter {tex.min_filter!r}: only trilinear mipmapping is available")
        return render(scene)
