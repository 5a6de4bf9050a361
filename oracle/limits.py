"""Inputs that keep the oracle's own output finite, checked before anything is drawn.

The oracle computes in float64 and returns float32 frames. A scene whose numbers are each
finite can still make that output non-finite: ``near = 5e-324`` makes the frustum extent
``near tan(fov/2)`` round to a denormal whose reciprocal overflows; ``ortho_height =
1e-320`` puts ``2 / h = inf`` in the projection and ``inf * 0 = NaN`` in every vertex; a
background of 1e39 or a light of 1e300 overflow float32 when the frame is stored. Rather
than list such values, the accepted ranges are derived from the scene itself:

* **Projection** (:func:`check_camera`, :func:`check_shadow`): the projection and view
  matrices, and the NDC depths of the near and far planes, must be finite in float64 with
  near in front of far. When they are not, the accepted range of the offending field is
  found by bisection with the other fields fixed and stated in the message.
* **Geometry** (:func:`check_geometry`): eye- and clip-space coordinates of every vertex
  must be finite and within float32 range (what every GPU renderer stores them in).
* **Radiance** (:func:`check_radiance`): an upper bound of every term of the shading sum
  (seed "Blinn-Phong": ``k_a I_a + k_d (I / r^2) max(0, n.l) + k_s (I / r^2) max(0, n.h)^p``,
  plus environment reflection), with ``r`` the exact smallest distance from each light to
  the scene's triangles, must stay below :data:`RADIANCE_MAX`.

Errors are :class:`FieldError`, which carries the scene-file field they are about.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from oracle import camera as cam

#: Largest finite float32: the oracle's frames are float32.
FLOAT32_MAX = float(np.finfo(np.float32).max)
#: Largest radiance a scene may produce: float32 max / 16, a margin for the band-limited
#: reference's Lanczos-3 filter (2-D absolute weight sum below 2), resolve sums and rounding.
RADIANCE_MAX = FLOAT32_MAX / 16


class FieldError(ValueError):
    """A value outside its accepted range; ``field`` names it as in a scene file
    (``camera.near``, ``lights[0].intensity``, ``meshes[1].material.kd``)."""

    def __init__(self, field: str, reason: str) -> None:
        super().__init__(f"{field}: {reason}")
        self.field = field
        self.reason = reason


# --------------------------------------------------------------------------- projections
def _finite_projection(build: Callable[[], tuple[NDArray, NDArray]], near: float, far: float) -> bool:
    """Whether ``P`` and ``P @ V`` are finite in float64 and within float32 range (renderers
    upload them as float32), and the near plane maps in front of the far plane."""
    try:
        with np.errstate(all="ignore"):
            p, v = build()
            pv = p @ v
            ends = p @ np.array([[0.0, 0.0, -near, 1.0], [0.0, 0.0, -far, 1.0]]).T
            z = ends[2] / ends[3]
    except (ValueError, ArithmeticError):
        return False
    if not (np.all(np.isfinite(p)) and np.all(np.isfinite(pv)) and np.all(np.isfinite(z))):
        return False
    return bool(np.max(np.abs(p)) <= FLOAT32_MAX and np.max(np.abs(pv)) <= FLOAT32_MAX and z[0] > z[1])


def _boundary(ok: Callable[[float], bool], good: float, bad: float, log: bool) -> float:
    """The accepted value nearest to ``bad`` between ``good`` (accepted) and ``bad`` (not)."""
    for _ in range(200):
        if log:
            mid = math.sqrt(good) * math.sqrt(bad)
        else:
            mid = good / 2 + bad / 2
        if mid in (good, bad):
            break
        if ok(mid):
            good = mid
        else:
            bad = mid
    return good


def _farthest(params: dict[str, float], fields: list[tuple[str, float, bool]]) -> list[tuple[str, float, bool]]:
    """``fields`` ordered by how far each value is from its accepted trial value (log or
    relative), the most extreme first: that is the one to blame."""
    def dist(f: tuple[str, float, bool]) -> float:
        name, good, log = f
        v = params[name]
        if log:
            return abs(math.log(v) - math.log(good)) if v > 0 and good > 0 else math.inf
        return abs(v - good) / abs(good)

    return sorted(fields, key=dist, reverse=True)


def _refuse(what: str, params: dict[str, float], ok: Callable[[dict[str, float]], bool],
            fields: list[tuple[str, float, bool]], labels: dict[str, str]) -> None:
    """Raise a :class:`FieldError` for the field of ``fields`` (name, an accepted value, log
    scale) farthest from its accepted value that alone makes ``ok`` false, with its bound."""
    for name, good, log in _farthest(params, fields):
        trial = dict(params, **{name: good})
        if not ok(trial):
            continue
        bad = params[name]
        bound = _boundary(lambda x, n=name: ok(dict(params, **{n: x})), good, bad, log)
        side = ">=" if bad < good else "<="
        shown = bound * (1 + 1e-3) if side == ">=" else bound * (1 - 1e-3)
        others = ", ".join(f"{labels[k]} = {v:g}" for k, v in params.items() if k != name)
        raise FieldError(labels[name], f"must be {side} {shown:.4g} with {others} (beyond it the {what} is not "
                                       f"finite in float64 or leaves float32's range), got {bad:g}")
    shown = ", ".join(f"{labels[k]} = {v:g}" for k, v in params.items())  # no single field explains it
    raise FieldError(labels[fields[0][0]].rsplit(".", 1)[0],
                     f"the {what} is not finite in float64 with {shown}")


def check_camera(camera: Any, aspect: float) -> None:
    """Raise :class:`FieldError` unless the camera's projection is finite (module docstring)."""
    import dataclasses

    persp = camera.kind == "perspective"
    params = {"near": camera.near, "far": camera.far}
    params["fov_y" if persp else "ortho_height"] = math.degrees(camera.fov_y) if persp else camera.ortho_height

    def ok(q: dict[str, float]) -> bool:
        if not 0 < q["near"] < q["far"] < math.inf:
            return False
        if persp and not 0 < q["fov_y"] < 180:
            return False
        if not persp and not 0 < q["ortho_height"] < math.inf:
            return False
        kw = {"fov_y": math.radians(q["fov_y"])} if persp else {"ortho_height": q["ortho_height"]}
        try:
            c = dataclasses.replace(camera, near=q["near"], far=q["far"], **kw)
        except (ValueError, ArithmeticError):
            return False
        return _finite_projection(lambda: (c.projection(aspect), c.view()), q["near"], q["far"])

    if ok(params):
        return
    labels = {"near": "camera.near", "far": "camera.far", "fov_y": "camera.fov_y_deg",
              "ortho_height": "camera.ortho_height"}
    n, f = params["near"], params["far"]
    fields = [("near", min(0.1, f / 1000), True), ("far", n * 1000, True)]
    fields.append(("fov_y", 45.0, False) if persp else ("ortho_height", 2.0, True))
    _refuse("projection matrix", params, ok, fields, labels)


def check_shadow(shadow: Any, kind: str, prefix: str, fov_y: float | None = None) -> None:
    """The same for a shadow-casting light's camera (``kind`` directional or spot)."""
    if shadow is None or shadow.method != "map" or kind not in ("directional", "spot"):
        return
    params = {"near": shadow.near, "far": shadow.far}
    if kind == "directional":
        params["extent"] = shadow.extent

    def ok(q: dict[str, float]) -> bool:
        if not 0 < q["near"] < q["far"] < math.inf:
            return False
        if kind == "directional":
            e = q["extent"]
            if not 0 < e < math.inf:
                return False
            build = lambda: (cam.orthographic(-e, e, -e, e, -q["near"], -q["far"]), np.eye(4))  # noqa: E731
        else:
            build = lambda: (cam.perspective(fov_y, 1.0, q["near"], q["far"]), np.eye(4))  # noqa: E731
        return _finite_projection(build, q["near"], q["far"])

    if ok(params):
        return
    labels = {k: f"{prefix}.shadow.{k}" for k in ("near", "far", "extent")}
    fields = [("near", min(0.1, params["far"] / 1000), True), ("far", params["near"] * 1000, True)]
    if kind == "directional":
        fields.append(("extent", 5.0, True))
    _refuse("shadow camera's projection matrix", params, ok, fields, labels)


# --------------------------------------------------------------------------- geometry
def world_positions(mesh: Any) -> NDArray[np.float64]:
    """The mesh's vertices in world space, ``M p`` (float64)."""
    with np.errstate(all="ignore"):
        return mesh.positions @ mesh.model[:3, :3].T + mesh.model[:3, 3]


def check_geometry(scene: Any) -> list[NDArray[np.float64]]:
    """Raise :class:`FieldError` unless every vertex is finite and within float32 range in
    world, eye and clip space; returns the world positions of each mesh."""
    view = scene.camera.view()
    proj = scene.camera.projection(scene.aspect)
    worlds = []
    for i, mesh in enumerate(scene.meshes):
        w = world_positions(mesh)
        with np.errstate(all="ignore"):
            eye = w @ view[:3, :3].T + view[:3, 3]
            clip = np.concatenate([eye, np.ones((len(eye), 1))], axis=1) @ proj.T
        worst = max(float(np.max(np.abs(a))) if np.all(np.isfinite(a)) else math.inf for a in (w, eye, clip))
        big = float(np.max(np.abs(mesh.model)))
        if big > FLOAT32_MAX:
            raise FieldError(f"meshes[{i}].transform",
                             f"the model matrix has an entry of {big:.3g}, beyond float32's {FLOAT32_MAX:.3g}: "
                             "scales and translations must keep every entry within it")
        if worst > FLOAT32_MAX:
            gain = max(1.0, float(np.max(np.sum(np.abs(proj @ view @ mesh.model), axis=1))))
            raise FieldError(f"meshes[{i}].positions",
                             f"world, eye or clip coordinates reach {worst:.3g} (after the mesh's transform "
                             f"and the camera), beyond float32's {FLOAT32_MAX:.3g}; with this transform and camera "
                             f"positions must stay within +-{FLOAT32_MAX / gain:.3g}")
        if mesh.material.needs_normals:
            from oracle.shading import normal_matrix_robust

            try:
                normal_matrix_robust(mesh.model)
            except ValueError:
                raise FieldError(f"meshes[{i}].transform",
                                 "its 3x3 part is singular even scaled to a largest entry of 1 (det < 1e-300), so "
                                 "normals cannot be transformed; scales along the axes may differ by up to about "
                                 "1e100") from None
        worlds.append(w)
    return worlds


def point_triangle_distance(p: NDArray, a: NDArray, b: NDArray, c: NDArray) -> NDArray[np.float64]:
    """Exact distance from the point ``p`` (3,) to triangles ``a, b, c`` (T, 3): to the plane
    where the projection falls inside, else to the nearest edge (degenerate triangles: edges)."""
    def seg(u: NDArray, v: NDArray) -> NDArray:
        d = v - u
        dd = np.sum(d * d, axis=1)
        t = np.clip(np.sum((p - u) * d, axis=1) / np.where(dd > 0, dd, 1.0), 0.0, 1.0)
        return np.linalg.norm(u + t[:, None] * d - p, axis=1)

    edges = np.minimum(np.minimum(seg(a, b), seg(b, c)), seg(c, a))
    n = np.cross(b - a, c - a)
    nn = np.sum(n * n, axis=1)
    with np.errstate(all="ignore"):
        s = np.sum((p - a) * n, axis=1) / nn
        q = p - s[:, None] * n
        inside = (np.sum(np.cross(b - a, q - a) * n, axis=1) >= 0) & (np.sum(np.cross(c - b, q - b) * n, axis=1) >= 0) \
            & (np.sum(np.cross(a - c, q - c) * n, axis=1) >= 0)
        plane = np.abs(s) * np.sqrt(nn)
    return np.where((nn > 0) & inside, np.minimum(plane, edges), edges)


def light_distance(p: NDArray, worlds: list[NDArray], scene: Any) -> tuple[float, int]:
    """Smallest distance from ``p`` to any triangle of the scene, and that mesh's index."""
    best, where = math.inf, -1
    for i, (w, mesh) in enumerate(zip(worlds, scene.meshes, strict=True)):
        if not len(mesh.indices):
            continue
        a, b, c = (w[mesh.indices[:, k]] for k in range(3))
        ctr = (a + b + c) / 3
        rad = np.max(np.stack([np.linalg.norm(x - ctr, axis=1) for x in (a, b, c)]), axis=0)
        dc = np.linalg.norm(ctr - p, axis=1)
        cand = np.nonzero(dc - rad <= dc.min())[0]  # the nearest triangle is among these
        d = float(point_triangle_distance(p, a[cand], b[cand], c[cand]).min())
        if d < best:
            best, where = d, i
    return best, where


# --------------------------------------------------------------------------- radiance
def _tex_max(t: Any) -> float:
    return 1.0 if t is None else float(np.max(t.image))


def _mesh_terms(scene: Any, i: int, mesh: Any, dist: list[tuple[float, int]]) -> list[tuple[float, str, float]]:
    """Upper bounds of the terms of the mesh's radiance: (bound, field to blame, the bound's
    factor other than that field)."""
    m = mesh.material
    mat = f"meshes[{i}].material"
    if m.kind == "unlit":
        f = _tex_max(m.texture)
        return [(float(np.max(m.color)) * f, f"{mat}.color", f)]
    if m.kind == "vertex_color":
        return [(float(np.max(np.abs(mesh.colors))), f"meshes[{i}].colors", 1.0)]
    kd = float(np.max(m.kd)) * _tex_max(m.texture) * (max(1.0, float(np.max(m.solid_colors))) if m.solid else 1.0)
    ks = float(np.max(m.ks))
    ao = _tex_max(m.ao) if m.ao is not None else 1.0
    terms = [(float(np.max(m.ka)) * float(np.max(scene.ambient)) * ao, "ambient", float(np.max(m.ka)) * ao)]
    for j, light in enumerate(scene.lights):
        g = 1.0
        if hasattr(light, "position"):  # point and spot lights fall off as I / r^2
            r = dist[j][0]
            g = math.inf if r == 0 else 1.0 / (r * r)
        coef = (kd + ks) * g
        terms.append((float(np.max(light.intensity)) * coef, f"lights[{j}].intensity", coef))
    if m.environment is not None:
        e = float(np.max(m.environment.image))
        terms.append((float(np.max(m.reflectivity)) * e, f"{mat}.reflectivity", e))
    return terms


def check_radiance(scene: Any, worlds: list[NDArray]) -> None:
    """Raise :class:`FieldError` unless every pixel's radiance is bounded by
    :data:`RADIANCE_MAX` (module docstring); ``worlds`` from :func:`check_geometry`."""
    bg = float(np.max(scene.background))
    if bg > RADIANCE_MAX:
        raise FieldError("background", f"must be in [0, {RADIANCE_MAX:.4g}] (float32 max / 16), got {bg:g}")
    dist = [light_distance(light.position, worlds, scene) if hasattr(light, "position") else (math.inf, -1)
            for light in scene.lights]
    for j, (r, where) in enumerate(dist):
        if r == 0:
            raise FieldError(f"lights[{j}].position",
                             f"lies on mesh {scene.meshes[where].name!r} (distance 0): the I / r^2 falloff is "
                             "unbounded there; move the light off the surface")
    for i, mesh in enumerate(scene.meshes):
        terms = _mesh_terms(scene, i, mesh, dist)
        total = sum(t[0] for t in terms)
        if total <= RADIANCE_MAX:
            continue
        value, field, factor = max(terms, key=lambda t: t[0])
        rest = total - value
        limit = (RADIANCE_MAX - rest) / factor if factor > 0 and rest < RADIANCE_MAX else 0.0
        why = ""
        if field.startswith("lights") and field.endswith("intensity"):
            j = int(field[7:field.index("]")])
            if dist[j][1] >= 0:
                why = f"; the light is {dist[j][0]:.3g} from mesh {scene.meshes[dist[j][1]].name!r}"
        raise FieldError(field,
                         f"makes mesh {mesh.name!r} reach a radiance of {total:.3g}, above {RADIANCE_MAX:.4g} "
                         f"(float32 max / 16){why}; for this scene it must be in [0, {limit:.4g}]")
