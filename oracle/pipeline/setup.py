"""Set-up: model, view and projection (the course notes' "MVP"), and vertex normals.

Per mesh: world positions ``M p``, eye-space z, clip coordinates ``P V M p``, and, when
the material is lit or reflective, unit world-space vertex normals (the mesh's own, or
the normalized sum of its face normals, "Gouraud shading"), carried to world space by
the normal matrix ``(M^-1)^T``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from oracle.pipeline.records import Vertices
from oracle.scene import Scene
from oracle.shading import transform_normals, vertex_normals


def setup(scene: Scene, view: NDArray, proj: NDArray,
          all_normals: bool = False) -> tuple[list[Vertices], list[NDArray]]:
    """Every mesh's :class:`Vertices` and its clip-space vertices (N, 4); ``all_normals``:
    vertex normals for every lit mesh, also flat-shaded ones (a shading-frequency variant)."""
    data, clips = [], []
    for mesh in scene.meshes:
        hom = np.concatenate([mesh.positions, np.ones((len(mesh.positions), 1))], axis=1)
        world = hom @ mesh.model.T
        eye = world @ view.T
        clips.append(eye @ proj.T)
        normals = None
        if mesh.material.needs_normals or (all_normals and mesh.material.kind == "blinn_phong"):
            n = mesh.normals if mesh.normals is not None else vertex_normals(
                mesh.positions, mesh.indices)
            normals = transform_normals(n, mesh.model)
        data.append(Vertices(world[:, :3] / world[:, 3:], eye[:, 2] / eye[:, 3], normals))
    return data, clips


def world_triangles(scene: Scene, vertices: list[Vertices]) -> NDArray:
    """All meshes' triangles in world space (F, 3, 3), in face-id order."""
    if not vertices:
        return np.zeros((0, 3, 3))
    return np.concatenate([v.world[m.indices] for v, m in zip(vertices, scene.meshes, strict=True)])
