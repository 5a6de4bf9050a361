"""An oracle :class:`~oracle.scene.Scene` as a pyrender scene the adapter's renderer draws.

The camera, one pyrender point light per oracle light (:mod:`.lights`), and one
primitive per mesh carrying the vertex arrays of :func:`primitive_arrays` plus what
pyrender has no slot for: ``oracle_uniforms`` (material and light uniforms),
``oracle_aux`` (maps) and ``oracle_texture``, read by
:class:`~conformance.renderers.pyrender.gl_renderer.OracleGLRenderer` before each draw.
Nodes carry ``oracle_order``, the scene's order, which the renderer draws in. Building
imports pyrender (:func:`build`); :func:`primitive_arrays` is plain NumPy.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from conformance.renderers.pyrender.context import import_pyrender
from conformance.renderers.pyrender.lights import light_uniforms
from conformance.renderers.pyrender.limits import MAX_VERTICES
from conformance.renderers.pyrender.textures import aux_maps
from conformance.renderers.pyrender.uniforms import f32, mesh_uniforms
from oracle.scene import DirectionalLight, Mesh, Scene
from oracle.shading import face_normals, vertex_normals
from oracle.surface import triangle_tangents


def build(scene: Scene, plan: dict[str, Any] | None = None):
    """A pyrender Scene mirroring ``scene`` (with the shadow plan for the shadow pass).

    pyrender 0.1.45 work-arounds: every mesh gets its bounds precomputed (``Mesh.bounds``
    uses ``np.infty``, gone in NumPy 2); only float color factors are passed (integers
    would be read as 0-255); ``SpecularGlossinessMaterial`` (whose ``glossinessFactor``
    getter recurses) is not used.
    """
    pyrender = import_pyrender()
    from conformance.renderers.pyrender.gl_renderer import OrderedScene

    bg = [float(c) for c in scene.background] + [0.0]  # alpha 0: the mask is alpha
    ps = OrderedScene(bg_color=bg, ambient_light=[float(c) for c in scene.ambient])
    c = scene.camera
    if c.kind == "perspective":
        camera = pyrender.PerspectiveCamera(
            yfov=float(c.fov_y), znear=float(c.near), zfar=float(c.far),
            aspectRatio=float(scene.aspect))
    else:
        ymag = float(c.ortho_height) / 2.0
        camera = pyrender.OrthographicCamera(
            xmag=ymag * scene.aspect, ymag=ymag, znear=float(c.near), zfar=float(c.far))
    ps.add(camera, pose=np.linalg.inv(c.view()))
    for order, light in enumerate(scene.lights):
        pose = np.eye(4)
        if not isinstance(light, DirectionalLight):  # a directional light's is unused
            pose[:3, 3] = light.position
        # color carries I exactly (float, any magnitude); intensity 1.0
        node = ps.add(pyrender.PointLight(color=f32(light.intensity), intensity=1.0),
                      pose=pose)
        node.oracle_order = order
    ps.oracle_shadow = plan
    lights = light_uniforms(scene, plan)
    for order, mesh in enumerate(scene.meshes):
        if len(mesh.indices) == 0:
            continue
        arrays = primitive_arrays(mesh)
        if len(arrays["positions"]) > MAX_VERTICES:
            raise ValueError(
                f"mesh {mesh.name!r}: {len(arrays['positions'])} vertices; pyrender "
                f"stores indices as float32, exact only up to {MAX_VERTICES}")
        prim = pyrender.Primitive(
            positions=f32(arrays["positions"]),
            normals=f32(arrays["normals"]) if "normals" in arrays else None,
            tangents=f32(arrays["tangents"]) if "tangents" in arrays else None,
            texcoord_0=f32(arrays["texcoord_0"]) if "texcoord_0" in arrays else None,
            color_0=f32(arrays["color_0"]) if "color_0" in arrays else None,
            indices=np.asarray(arrays["indices"], dtype=np.uint32),
            material=pyrender.MetallicRoughnessMaterial(doubleSided=True),
            mode=pyrender.constants.GLTF.TRIANGLES,
        )
        prim.oracle_uniforms = {**mesh_uniforms(mesh), **lights}
        prim.oracle_aux = aux_maps(mesh.material)
        prim.oracle_texture = mesh.material.texture
        pm = pyrender.Mesh([prim], name=mesh.name)
        pos = prim.positions
        pm._bounds = np.array([pos.min(axis=0), pos.max(axis=0)])  # np.infty bug
        node = ps.add(pm, pose=np.asarray(mesh.model, dtype=np.float64))
        node.oracle_order = order
    return ps


def _world_positions(mesh: Mesh) -> np.ndarray:
    hom = np.concatenate([mesh.positions, np.ones((len(mesh.positions), 1))], axis=1)
    world_h = hom @ mesh.model.T
    return world_h[:, :3] / world_h[:, 3:]


def primitive_arrays(mesh: Mesh) -> dict[str, np.ndarray]:
    """Vertex arrays for one mesh, in model space.

    Flat shading needs one normal and one shading point per face, which a vertex
    shader only sees if the vertices are unshared: each face gets its own three
    vertices carrying the face normal and (in the tangent slot) the face centroid.
    Both are computed from world positions, as the oracle does, and mapped back to
    model space so that the shader's inverse-transpose and model matrix return them.
    Normal and bump maps get per-face T, B (``oracle.surface.triangle_tangents``, world
    space) on unshared vertices in the tangent and color_0 slots.
    """
    m = mesh.material
    if m.kind == "blinn_phong" and m.shading == "flat":
        model = mesh.model
        world = _world_positions(mesh)
        fn_world = face_normals(world, mesh.indices)  # (F, 3)
        fn_model = fn_world @ model[:3, :3]  # M3^T n: the normal matrix maps it back
        centroid_world = world[mesh.indices].mean(axis=1)
        centroid_model = np.concatenate(
            [centroid_world, np.ones((len(centroid_world), 1))], axis=1
        ) @ np.linalg.inv(model).T
        out = {
            "positions": mesh.positions[mesh.indices].reshape(-1, 3),
            "normals": np.repeat(fn_model, 3, axis=0),
            "tangents": np.repeat(centroid_model, 3, axis=0),
            "indices": np.arange(3 * len(mesh.indices)).reshape(-1, 3),
        }
        if m.texture is not None:
            out["texcoord_0"] = mesh.uvs[mesh.indices].reshape(-1, 2)
        return out
    if m.bump is not None or m.normal_map is not None:
        # per-face tangent frames (oracle.pipeline._detail_normal) on unshared vertices
        world = _world_positions(mesh)[mesh.indices]
        uv = mesh.uvs[mesh.indices]
        t, b = triangle_tangents(world[:, 0], world[:, 1], world[:, 2],
                                 uv[:, 0], uv[:, 1], uv[:, 2])
        normals = (mesh.normals if mesh.normals is not None
                   else vertex_normals(mesh.positions, mesh.indices))
        ones = np.ones((3 * len(t), 1))
        return {
            "positions": mesh.positions[mesh.indices].reshape(-1, 3),
            "normals": normals[mesh.indices].reshape(-1, 3),
            "texcoord_0": uv.reshape(-1, 2),
            "tangents": np.concatenate([np.repeat(t, 3, axis=0), ones], axis=1),
            "color_0": np.concatenate([np.repeat(b, 3, axis=0), ones], axis=1),
            "indices": np.arange(3 * len(mesh.indices)).reshape(-1, 3),
        }
    out = {"positions": mesh.positions, "indices": mesh.indices}
    if m.needs_uvs:
        out["texcoord_0"] = mesh.uvs
    if m.kind == "blinn_phong" or m.environment is not None:
        out["normals"] = (mesh.normals if mesh.normals is not None
                          else vertex_normals(mesh.positions, mesh.indices))
    if m.kind == "vertex_color":
        out["color_0"] = np.concatenate([mesh.colors, np.ones((len(mesh.colors), 1))], axis=1)
    return out
