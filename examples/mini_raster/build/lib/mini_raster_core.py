"""A tiny independent NumPy rasterizer: the core of the example candidate.

Pure NumPy, no gfx-oracle imports: it reads the plain scene data of the command
protocol (README.md, "The command protocol"; lists or arrays) and computes everything itself,
including the view and projection matrices.

What it does (and nothing more):

* one sample per pixel at the pixel center (x + 0.5, y + 0.5), viewport y up,
  images stored row 0 at the top;
* coverage: vertices snapped to ``subpixel_bits`` (round half up), exact integer edge
  functions, the top-left fill rule restated for y up, both windings drawn (no culling);
  depth and attributes use barycentrics of the exact (unsnapped) triangle;
* a z-buffer on window depth (1 - z_ndc) / 2, linear in screen space, test LESS, samples
  outside [0, 1] dropped; triangles with a vertex behind the eye are skipped (no near
  clipping: the renderer does not claim ``near_clip``);
* perspective-correct attributes (divide by w, interpolate, renormalize);
* materials ``unlit``, ``vertex_color`` and ``blinn_phong`` with Phong shading (the seed's
  L = ka Ia + sum kd I/r^2 max(0, n.l) + ks I/r^2 max(0, n.h)^p, per pixel).

``bug`` switches on a deliberate mistake, for showing that the suite catches it:
``pixel_corner`` samples at (x, y) instead of the pixel center, ``affine`` interpolates
attributes linearly in screen space.
"""

from __future__ import annotations

import numpy as np

CAPABILITIES = ("coverage", "depth", "perspective", "orthographic", "unlit", "vertex_color",
                "blinn_phong", "phong_shading", "multiple_lights", "top_left_rule")
BUGS = ("", "pixel_corner", "affine")


def _normalize(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(n > 0, n, 1.0)


def look_at(eye, target, up) -> np.ndarray:
    """World -> camera: the camera at the origin looking down -z, +y up."""
    eye, target, up = (np.asarray(a, dtype=np.float64) for a in (eye, target, up))
    w = _normalize(eye - target)
    u = _normalize(np.cross(up, w))
    v = np.cross(w, u)
    m = np.eye(4)
    m[0, :3], m[1, :3], m[2, :3] = u, v, w
    m[:3, 3] = -m[:3, :3] @ eye
    return m


def projection(cam: dict, aspect: float) -> np.ndarray:
    """Camera -> clip space with NDC z = +1 at near, -1 at far, clip w = -z (perspective)."""
    n, f = float(cam["near"]), float(cam["far"])
    if cam["kind"] == "perspective":
        c = 1.0 / np.tan(float(cam["fov_y"]) / 2.0)
        return np.array([[c / aspect, 0, 0, 0], [0, c, 0, 0],
                         [0, 0, (f + n) / (f - n), 2 * f * n / (f - n)], [0, 0, -1, 0]])
    t = float(cam["ortho_height"]) / 2.0
    r = t * aspect
    return np.array([[1 / r, 0, 0, 0], [0, 1 / t, 0, 0],
                     [0, 0, 2 / (f - n), (f + n) / (f - n)], [0, 0, 0, 1]])


def _edge(a, b, px, py):
    """2-D cross product (b - a) x (p - a): > 0 when p is left of a->b (integers: exact)."""
    return (b[0] - a[0]) * (py - a[1]) - (b[1] - a[1]) * (px - a[0])


def _top_left(a, b) -> bool:
    """A top edge runs in -x (horizontal), a left edge runs downward (y up, CCW)."""
    dx, dy = int(b[0] - a[0]), int(b[1] - a[1])
    return (dy == 0 and dx < 0) or dy < 0


def _vertex_normals(pos: np.ndarray, idx: np.ndarray) -> np.ndarray:
    fn = _normalize(np.cross(pos[idx[:, 1]] - pos[idx[:, 0]], pos[idx[:, 2]] - pos[idx[:, 0]]))
    acc = np.zeros_like(pos)
    for k in range(3):
        np.add.at(acc, idx[:, k], fn)
    return _normalize(acc)


def render(scene: dict, bug: str = "") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Render protocol scene data -> (color (H, W, 3) float32, depth (H, W) float32, mask)."""
    if bug not in BUGS:
        raise ValueError(f"mini_raster: unknown bug {bug!r}, expected one of {BUGS}")
    img = scene["image"]
    W, H, bits = int(img["width"]), int(img["height"]), int(img["subpixel_bits"])
    if img["samples"] != "point":
        raise ValueError(f"mini_raster: only point sampling, got samples = {img['samples']!r}")
    cam = scene["camera"]
    view = look_at(cam["eye"], cam["target"], cam["up"])
    proj = projection(cam, W / H)
    one = 1 << bits
    center = 0 if bug == "pixel_corner" else one // 2

    zbuf = np.full((H, W), np.inf)
    owner = np.full((H, W), -1, dtype=np.int64)  # which mesh
    verts = np.zeros((H, W, 3), dtype=np.int64)  # the triangle's vertex indices, as rasterized
    lam = np.zeros((H, W, 3))  # screen-space barycentrics
    meshes = []
    for mi, m in enumerate(scene["meshes"]):
        pos = np.asarray(m["positions"], dtype=np.float64)
        idx = np.asarray(m["indices"], dtype=np.int64).reshape(-1, 3)
        model = np.asarray(m["model"], dtype=np.float64)
        hom = np.c_[pos, np.ones(len(pos))]
        world = hom @ model.T
        eye_p = world @ view.T
        clip = eye_p @ proj.T
        w = clip[:, 3]
        meshes.append({"world": world[:, :3] / world[:, 3:], "eye_depth": -eye_p[:, 2] / eye_p[:, 3],
                       "w": w, "data": m, "pos": pos, "idx": idx, "model": model})
        with np.errstate(divide="ignore", invalid="ignore"):
            ndc = clip[:, :3] / w[:, None]
        sx = (ndc[:, 0] + 1.0) * (W / 2.0)
        sy = (ndc[:, 1] + 1.0) * (H / 2.0)
        d = (1.0 - ndc[:, 2]) / 2.0
        for tri in idx:
            if np.any(w[tri] <= 1e-12):
                continue  # behind the eye: no near clipping here
            if np.any(np.abs(sx[tri]) > 2**24) or np.any(np.abs(sy[tri]) > 2**24):
                continue
            fx = np.floor(sx[tri] * one + 0.5).astype(np.int64)
            fy = np.floor(sy[tri] * one + 0.5).astype(np.int64)
            v = [np.array([fx[k], fy[k]]) for k in range(3)]
            area2 = int(_edge(v[0], v[1], v[2][0], v[2][1]))
            if area2 == 0:
                continue
            order = [0, 1, 2] if area2 > 0 else [0, 2, 1]
            v = [v[k] for k in order]
            t = tri[order]
            area2 = abs(area2)
            x0, x1 = max(0, int(min(fx)) >> bits), min(W - 1, int(max(fx)) >> bits)
            y0, y1 = max(0, int(min(fy)) >> bits), min(H - 1, int(max(fy)) >> bits)
            if x0 > x1 or y0 > y1:
                continue
            px, py = np.meshgrid(np.arange(x0, x1 + 1), np.arange(y0, y1 + 1))
            qx, qy = px * one + center, py * one + center
            e = np.stack([_edge(v[1], v[2], qx, qy), _edge(v[2], v[0], qx, qy),
                          _edge(v[0], v[1], qx, qy)], axis=-1)
            bias = np.array([0 if _top_left(v[a], v[b]) else 1 for a, b in ((1, 2), (2, 0), (0, 1))])
            inside = np.all(e - bias >= 0, axis=-1)
            if not inside.any():
                continue
            # coverage is decided on the snapped triangle; depth and attributes are evaluated
            # on the exact one (as llvmpipe does), with float edge functions at the samples
            fx_t, fy_t = sx[t], sy[t]
            area_f = _edge((fx_t[0], fy_t[0]), (fx_t[1], fy_t[1]), fx_t[2], fy_t[2])
            cx, cy = qx[inside] / one, qy[inside] / one
            if area_f == 0.0:
                b = np.full((len(cx), 3), 1.0 / 3.0)
            else:
                b = np.stack([_edge((fx_t[j], fy_t[j]), (fx_t[k], fy_t[k]), cx, cy)
                              for j, k in ((1, 2), (2, 0), (0, 1))], axis=-1) / area_f
            z = b @ d[t]
            rows, cols = H - 1 - py[inside], px[inside]
            hit = (z < zbuf[rows, cols]) & (z >= 0.0) & (z <= 1.0)
            rows, cols = rows[hit], cols[hit]
            zbuf[rows, cols] = z[hit]
            owner[rows, cols] = mi
            verts[rows, cols] = t
            lam[rows, cols] = b[hit]

    color = np.broadcast_to(np.asarray(scene["background"], dtype=np.float64), (H, W, 3)).copy()
    depth = np.full((H, W), np.inf)
    for mi, md in enumerate(meshes):
        rr, cc = np.nonzero(owner == mi)
        if not len(rr):
            continue
        vi = verts[rr, cc]
        b = lam[rr, cc]
        if bug != "affine":
            q = b / md["w"][vi]
            b = q / q.sum(axis=1, keepdims=True)

        def interp(attr, vi=vi, b=b):
            return np.einsum("ni,nik->nk", b, np.asarray(attr, dtype=np.float64)[vi])

        depth[rr, cc] = np.einsum("ni,ni->n", b, md["eye_depth"][vi])
        color[rr, cc] = _shade(scene, md, interp)
    return color.astype(np.float32), depth.astype(np.float32), np.isfinite(depth).astype(np.float32)


def _shade(scene: dict, md: dict, interp) -> np.ndarray:
    m = md["data"]
    mat = m["material"]
    kind = mat["kind"]
    if kind == "unlit":
        return np.broadcast_to(np.asarray(mat["color"], dtype=np.float64), interp(md["world"]).shape)
    if kind == "vertex_color":
        if m["colors"] is None:
            raise ValueError(f"mini_raster: mesh {m['name']!r} has vertex_color but no colors")
        return interp(m["colors"])
    if kind != "blinn_phong" or mat["shading"] != "phong":
        raise ValueError(f"mini_raster: supports unlit, vertex_color and Phong-shaded blinn_phong, "
                         f"got {kind!r} with shading {mat.get('shading')!r}")
    normals = m["normals"]
    normals = _vertex_normals(md["pos"], md["idx"]) if normals is None else np.asarray(normals, np.float64)
    normal_matrix = np.linalg.inv(md["model"][:3, :3]).T
    normals = _normalize(normals @ normal_matrix.T)
    p = interp(md["world"])
    n = _normalize(interp(normals))
    ka, kd, ks = (np.asarray(mat[k], dtype=np.float64) for k in ("ka", "kd", "ks"))
    out = np.broadcast_to(ka * np.asarray(scene["ambient"], dtype=np.float64), p.shape).copy()
    v = _normalize(np.asarray(scene["camera"]["eye"], dtype=np.float64) - p)
    for light in scene["lights"]:
        if light["type"] != "point":
            raise ValueError(f"mini_raster: only point lights, got a {light['type']!r} light")
        to_l = np.asarray(light["position"], dtype=np.float64) - p
        r2 = np.sum(to_l * to_l, axis=-1, keepdims=True)
        l = to_l / np.sqrt(r2)
        e = np.asarray(light["intensity"], dtype=np.float64) / r2
        n_l = np.sum(n * l, axis=-1, keepdims=True)
        n_h = np.sum(n * _normalize(v + l), axis=-1, keepdims=True)
        spec = np.maximum(0.0, n_h) ** float(mat["shininess"])
        if mat["specular_gate"]:
            spec = np.where(n_l > 0, spec, 0.0)
        out += kd * e * np.maximum(0.0, n_l) + ks * e * spec
    return out
