"""An oracle :class:`~oracle.scene.Scene` as the Mitsuba scenes of one render.

:func:`prepare` builds them once per render: with the ``unshadowed`` integrator one
scene (meshes, lights, the integrator with its environment maps); with ``direct`` the
emitting meshes under ``aov`` + ``path`` (max_depth 1) and one ``direct`` scene per
light, summed afterwards (``direct`` picks one emitter at random per sample). Meshes
(:func:`mesh_shape`) are world-space ``mi.Mesh`` objects carrying the BSDF or area
emitter of their material and the face and vertex attributes the integrator reads;
lights are :func:`light_emitter`.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from conformance.renderers.mitsuba.geometry import (
    environments,
    face_tangents,
    facing_camera,
    reflects,
    world_geometry,
    world_normals,
)
from conformance.renderers.mitsuba.gouraud import gouraud_colors
from conformance.renderers.mitsuba.plugins import BSDF_PLUGIN, INTEGRATOR_PLUGIN
from conformance.renderers.mitsuba.sensors import camera_axes, center_shift, sensor_props
from conformance.renderers.mitsuba.textures import bitmap_texture, environment_emitter
from oracle.scene import DirectionalLight, EnvironmentMap, Mesh, PointLight, Scene, SpotLight


def light_emitter(mi: Any, light: Any) -> dict[str, Any]:
    """The Mitsuba emitter of an oracle light (RGB intensity or irradiance).

    ``point``: intensity I, so I / r^2 arrives. ``spot``: Mitsuba ramps linearly from
    ``beam_width`` to ``cutoff_angle``; with both equal to the cutoff it is the oracle's
    hard cone (1 inside, 0 outside, no angular falloff). ``directional``: irradiance E
    arriving along ``direction``, no falloff.
    """
    rgb = {"type": "rgb", "value": light.intensity.tolist()}
    if isinstance(light, PointLight):
        return {"type": "point", "position": light.position.tolist(), "intensity": rgb}
    if isinstance(light, SpotLight):
        axis = light.axis
        up = [0.0, 0.0, 1.0] if abs(axis[1]) > 0.9 else [0.0, 1.0, 0.0]  # any up off the axis
        deg = math.degrees(light.cutoff)
        return {"type": "spot", "intensity": rgb, "cutoff_angle": deg, "beam_width": deg,
                "to_world": mi.ScalarTransform4f.look_at(origin=light.position.tolist(),
                                                         target=light.target.tolist(), up=up)}
    if isinstance(light, DirectionalLight):
        return {"type": "directional", "direction": light.direction.tolist(), "irradiance": rgb}
    raise ValueError(f"light type {type(light).__name__} not supported by the mitsuba adapter")



def lights_of(mi: Any, lights: Any) -> dict[str, Any]:
    """The emitters of ``lights`` by scene id (``light_k``, the ids the integrator's
    ``shadowed`` list names)."""
    return {f"light_{k}": light_emitter(mi, light) for k, light in enumerate(lights)}


def shapes_of(mi: Any, scene: Scene, emitting: bool,
              envs: list[EnvironmentMap] | None = None) -> dict[str, Any]:
    """Every non-empty mesh as :func:`mesh_shape` (id ``mesh_k``); ``envs``: the distinct
    environment maps of the scene, whose index a reflecting mesh's faces carry."""
    shapes: dict[str, Any] = {}
    for k, mesh in enumerate(scene.meshes):
        if len(mesh.indices) == 0:
            continue
        env_id = -1
        if envs and reflects(mesh):
            env_id = next(i for i, e in enumerate(envs) if e is mesh.material.environment)
        shapes[f"mesh_{k}"] = mesh_shape(mi, scene, mesh, k, emitting, env_id)
    return shapes


def mesh_shape(mi: Any, scene: Scene, mesh: Mesh, k: int, emitting: bool, env_id: int = -1) -> Any:
    """``mesh`` as a world-space ``mi.Mesh``: ``blinn_phong`` (Phong or flat) with the
    ``gfx_blinn_phong`` BSDF and its maps; ``unlit``, ``vertex_color`` and Gouraud as a black
    BSDF whose faces are re-wound towards the camera, an area emitter when ``emitting``
    (radiance: the color, the texture, or the ``vertex_color`` attribute). Attributes read
    by the integrator on every mesh: ``face_flat``, ``face_centroid``, the triangle
    (``face_p0``, ``face_e1``, ``face_e2``), ``face_env`` (``env_id``, -1: none),
    ``face_reflectivity``, ``vertex_env_normal``; ``face_t``, ``face_b`` with detail maps."""
    mat = mesh.material
    pos, normals = world_geometry(mesh)
    faces = mesh.indices
    tex = mat.texture
    props = mi.Properties()
    gouraud = mat.kind == "blinn_phong" and mat.shading == "gouraud"
    if mat.kind == "blinn_phong" and not gouraud:
        bsdf: dict[str, Any] = {
            "type": BSDF_PLUGIN, "kd": mat.kd.tolist(), "ks": mat.ks.tolist(),
            "ka": mat.ka.tolist(), "shininess": float(mat.shininess),
            "specular_gate": bool(mat.specular_gate)}
        if tex is not None:
            bsdf["kd_texture"] = bitmap_texture(mi, tex, mat.kd)
        # the oracle filters detail maps bilinearly on level 0, whatever the texture's filters
        if mat.ao is not None:
            bsdf["ao_texture"] = bitmap_texture(mi, mat.ao, np.ones(3), "linear")
        if mat.normal_map is not None:
            bsdf["normal_texture"] = bitmap_texture(mi, mat.normal_map, np.ones(3), "linear")
        if mat.bump is not None:
            hgt, wid = mat.bump.image.shape[:2]
            bsdf.update(bump_texture=bitmap_texture(mi, mat.bump, np.ones(3), "linear"),
                        bump_scale=float(mat.bump_scale), bump_du=1.0 / wid, bump_dv=1.0 / hgt)
        if scene.camera.kind == "orthographic":
            bsdf["viewer"] = scene.camera.eye.tolist()
        props["bsdf"] = mi.load_dict(bsdf)
    else:
        props["bsdf"] = mi.load_dict({"type": "diffuse",
                                      "reflectance": {"type": "rgb", "value": [0.0] * 3}})
        faces = facing_camera(scene, pos, faces)
        if emitting:
            radiance: dict[str, Any] = (
                {"type": "mesh_attribute", "name": "vertex_color"} if mat.kind == "vertex_color" or gouraud
                else bitmap_texture(mi, tex, mat.color) if tex is not None
                else {"type": "rgb", "value": mat.color.tolist()})
            props["emitter"] = mi.load_dict({"type": "area", "radiance": radiance})
    uvs = mesh.uvs if mat.needs_uvs else None
    m = mi.Mesh(f"{mesh.name}#{k}", len(pos), len(faces), props=props,
                has_vertex_normals=normals is not None, has_vertex_texcoords=uvs is not None)
    if mat.kind == "vertex_color":
        m.add_attribute("vertex_color", 3, mesh.colors.astype(np.float32).ravel())
    if gouraud:  # seed "Gouraud shading": lit at the vertices, the colors interpolated
        m.add_attribute("vertex_color", 3, gouraud_colors(scene, mat, pos, world_normals(mesh))
                        .astype(np.float32).ravel())
    if mat.normal_map is not None or mat.bump is not None:
        t, b = face_tangents(pos[faces], mesh.uvs[faces])
        m.add_attribute("face_t", 3, t.astype(np.float32).ravel())
        m.add_attribute("face_b", 3, b.astype(np.float32).ravel())
    # read by the unshadowed integrator (every mesh needs them: a missing attribute raises)
    flat = mat.kind == "blinn_phong" and mat.shading == "flat"
    m.add_attribute("face_flat", 1, np.full(len(faces), 1.0 if flat else 0.0, np.float32))
    m.add_attribute("face_centroid", 3, pos[faces].mean(axis=1).astype(np.float32).ravel())
    # the triangle (p0, p1 - p0, p2 - p0): MSAA's pixel-center evaluation extrapolates on its plane
    tri = pos[faces]
    for name, arr in (("face_p0", tri[:, 0]), ("face_e1", tri[:, 1] - tri[:, 0]),
                      ("face_e2", tri[:, 2] - tri[:, 0])):
        m.add_attribute(name, 3, arr.astype(np.float32).ravel())
    # environment reflection (face_env = -1: none); normals as the oracle interpolates them
    m.add_attribute("face_env", 1, np.full(len(faces), float(env_id), np.float32))
    m.add_attribute("face_reflectivity", 3, np.tile(mat.reflectivity, len(faces)).astype(np.float32))
    env_n = world_normals(mesh) if env_id >= 0 else np.zeros_like(pos)
    m.add_attribute("vertex_env_normal", 3, env_n.astype(np.float32).ravel())
    params = mi.traverse(m)
    for key, arr in (("vertex_positions", pos.astype(np.float32)),
                     ("faces", faces.astype(np.uint32)),
                     ("vertex_normals", None if normals is None else normals.astype(np.float32)),
                     ("vertex_texcoords", None if uvs is None else uvs.astype(np.float32))):
        if arr is None:
            continue
        params[key] = type(params[key])(arr.ravel())
    params.update()
    return m



def load_scene(mi: Any, sensor: dict[str, Any], shapes: dict[str, Any], integrator: Any) -> Any:
    """A loaded Mitsuba scene of ``shapes`` (and emitters) seen by ``sensor``."""
    return mi.load_dict({"type": "scene", "integrator": integrator, "sensor": sensor, **shapes})


def prepare(mi: Any, scene: Scene, integrator: str, offset: np.ndarray,
            center: bool = False) -> dict[str, Any]:
    """The Mitsuba scenes of ``scene``, their sensors placed for rays through ``offset`` (see
    ``MitsubaRenderer._render_at``): ``unshadowed``: one scene with the Python integrator (``center``:
    MSAA's pixel-center evaluation); ``direct``: the emitting meshes under ``aov`` + ``path``
    (max_depth 1), then one ``direct`` scene per light. Returns ``scenes`` (in that order),
    ``sensors`` (one per scene), ``integrator`` (the Python integrator object, or None),
    ``offset``, ``passes`` and ``view`` (the camera's view matrix, for the eye depth)."""
    sensor = sensor_props(mi, scene, offset)
    passes: list[str] = []
    envs = environments(scene)
    scenes = []
    inner_obj = None
    if integrator == "unshadowed":
        shapes = shapes_of(mi, scene, emitting=True, envs=envs)
        lights = lights_of(mi, scene.lights)
        shadowed = [f"light_{k}" for k, light in enumerate(scene.lights) if light.shadow is not None]
        cam = scene.camera
        inner: dict[str, Any] = {"type": INTEGRATOR_PLUGIN, "eye": cam.eye.tolist(),
                                 "shadowed": ",".join(shadowed), "env_count": len(envs),
                                 "center": center, "ortho": cam.kind == "orthographic",
                                 "fwd": camera_axes(scene)[2].tolist(),
                                 "shift": center_shift(scene, offset).tolist()}
        view = scene.camera.view()
        inner.update({f"view_{i}": view[i, :3].tolist() for i in range(3)})
        for k, env in enumerate(envs):
            inner[f"env_{k}"] = environment_emitter(mi, env)
            inner[f"env_kind_{k}"] = env.kind
            passes.append(f"mitsuba:envmap:{k}:{env.kind}")
        # the integrator's own AOVs: position and ka where it evaluated the color, and the hit
        inner_obj = mi.load_dict(inner)
        scenes.append(load_scene(mi, sensor, {**shapes, **lights}, inner_obj))
        passes.append("mitsuba:gfx_unshadowed")
        passes.extend(f"mitsuba:shadow_ray:{s.removeprefix('light_')}" for s in shadowed)
    else:
        shapes = shapes_of(mi, scene, emitting=True)
        scenes.append(load_scene(mi, sensor, shapes, {
            "type": "aov", "aovs": "pos:position,alb:albedo,hit:depth",
            "integrator": {"type": "path", "max_depth": 1}}))
        passes.append("mitsuba:aov+path(max_depth=1)")
        for k, light in enumerate(scene.lights):
            shapes_k = shapes_of(mi, scene, emitting=False)
            scenes.append(load_scene(mi, sensor, {**shapes_k, **lights_of(mi, (light,))}, {
                "type": "direct", "emitter_samples": 1, "bsdf_samples": 0}))
            passes.append(f"mitsuba:direct(light {k})")
    return {"scenes": scenes, "sensors": [sc.sensors()[0] for sc in scenes], "integrator": inner_obj,
            "offset": np.array(offset, dtype=np.float64), "passes": passes, "view": scene.camera.view()}
