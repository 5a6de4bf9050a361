"""Mesh geometry as the Mitsuba adapter hands it over: world space, normals, tangents, winding.

Positions and normals are taken to world space here, as the oracle computes them
(``oracle.shading.vertex_normals`` when a mesh has none, ``oracle.transform.normal_matrix``),
so that Mitsuba's shapes carry the identity transform.
"""

from __future__ import annotations

import numpy as np

from oracle.scene import EnvironmentMap, Mesh, Scene
from oracle.shading import vertex_normals
from oracle.transform import normal_matrix


def world_normals(mesh: Mesh) -> np.ndarray:
    """Unit world-space vertex normals, as the oracle computes them (given or averaged)."""
    n = mesh.normals if mesh.normals is not None else vertex_normals(mesh.positions,
                                                                     mesh.indices)
    n = n @ normal_matrix(mesh.model).T
    length = np.linalg.norm(n, axis=-1, keepdims=True)
    if np.any(length == 0):
        raise ValueError(f"mesh {mesh.name!r}: a vertex normal has zero length")
    return n / length


def world_geometry(mesh: Mesh) -> tuple[np.ndarray, np.ndarray | None]:
    """World-space positions, and unit world-space vertex normals (Phong meshes only)."""
    hom = np.concatenate([mesh.positions, np.ones((len(mesh.positions), 1))], axis=1)
    world = hom @ mesh.model.T
    pos = world[:, :3] / world[:, 3:]
    mat = mesh.material
    if mat.kind != "blinn_phong" or mat.shading != "phong":
        return pos, None
    return pos, world_normals(mesh)


def reflects(mesh: Mesh) -> bool:
    """Whether the oracle adds an environment reflection to this mesh (phong or unlit only:
    its flat and vertex_color paths return before the lookup)."""
    mat = mesh.material
    return mat.environment is not None and (
        mat.kind == "unlit" or (mat.kind == "blinn_phong" and mat.shading == "phong"))



def face_tangents(p: np.ndarray, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-face ``dp/du``, ``dp/dv`` (F, 3) from world triangles p (F, 3, 3) and their uvs
    (F, 3, 2): ``[T B] = [e1 e2] [[du1, du2], [dv1, dv2]]^-1`` (Lengyel 2001), ``e1 = p1 - p0``,
    ``e2 = p2 - p0``. Raises where a face's uv area is zero (no tangent frame)."""
    e1, e2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    d1, d2 = uv[:, 1] - uv[:, 0], uv[:, 2] - uv[:, 0]
    det = d1[:, 0] * d2[:, 1] - d2[:, 0] * d1[:, 1]
    if np.any(det == 0):
        raise ValueError("mesh uvs: a face has zero uv area, so a normal or bump map has no tangent frame")
    t = (e1 * d2[:, 1:2] - e2 * d1[:, 1:2]) / det[:, None]
    b = (e2 * d1[:, 0:1] - e1 * d2[:, 0:1]) / det[:, None]
    return t, b


def facing_camera(scene: Scene, pos: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Faces re-wound so that their geometric normal points towards the camera."""
    a, b, c = pos[faces[:, 0]], pos[faces[:, 1]], pos[faces[:, 2]]
    n = np.cross(b - a, c - a)
    cam = scene.camera
    if cam.kind == "perspective":
        to_eye = cam.eye - (a + b + c) / 3.0
    else:
        to_eye = np.broadcast_to(cam.eye - cam.target, n.shape)
    back = np.einsum("ij,ij->i", n, to_eye) < 0
    out = faces.copy()
    out[back, 1], out[back, 2] = faces[back, 2], faces[back, 1]
    return out


def environments(scene: Scene) -> list[EnvironmentMap]:
    """The distinct environment maps (by identity) that the scene's meshes reflect."""
    out: list[EnvironmentMap] = []
    for mesh in scene.meshes:
        env = mesh.material.environment
        if reflects(mesh) and len(mesh.indices) and not any(e is env for e in out):
            out.append(env)
    return out
