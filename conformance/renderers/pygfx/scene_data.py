"""An oracle scene as the buffers shaders/mesh.wgsl reads, and what the adapter refuses.

No wgpu here: NumPy arrays laid out as WGSL's uniform and storage layouts (matrices
column-major, vec3 padded to vec4), and the interleaved vertex array of ``VertexIn``.
"""

from __future__ import annotations

import numpy as np

from oracle.raster import parse_samples
from oracle.scene import DirectionalLight, Mesh, Scene, SpotLight
from oracle.shading import face_normals, vertex_normals
from oracle.surface import triangle_tangents

#: Maps the oracle's clip z (NDC +1 at near, -1 at far) to WebGPU's (0 at near, 1 at far):
#: z' = (w - z) / 2, the oracle's window depth times w.
CLIP_DEPTH = np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0], [0, 0, -0.5, 0.5], [0, 0, 0, 1.0]])

#: Sample counts of the forward pass (lavapipe's multisample counts are 1 and 4).
MSAA_COUNTS = (4,)

#: Shading modes of ``Object.mode``, light kinds of ``Light.kind``, environment kinds of
#: ``Object.env_kind`` in mesh.wgsl.
MODE_UNLIT, MODE_VERTEX_COLOR, MODE_PHONG, MODE_GOURAUD, MODE_FLAT = range(5)
_MODES = {"phong": MODE_PHONG, "gouraud": MODE_GOURAUD, "flat": MODE_FLAT}
LIGHT_POINT, LIGHT_SPOT, LIGHT_DIRECTIONAL = range(3)
ENV_KINDS = {"cube": 1, "latlong": 2, "sphere": 3}
SOLIDS = {"marble": 1, "wood": 2}

#: Texture filters by oracle name (oracle.scene.Texture): (min filter, mipmap filter).
MIN_FILTERS = {
    "nearest": ("nearest", None), "linear": ("linear", None),
    "nearest_mipmap_nearest": ("nearest", "nearest"), "linear_mipmap_nearest": ("linear", "nearest"),
    "nearest_mipmap_linear": ("nearest", "linear"), "linear_mipmap_linear": ("linear", "linear"),
    "anisotropic": ("linear", "linear"),
}
MAG_FILTERS = ("nearest", "linear")
WRAPS = {"repeat": "repeat", "mirrored_repeat": "mirror-repeat", "clamp_to_edge": "clamp-to-edge"}

#: Floats per vertex (mesh.wgsl VertexIn): position 3, normal 3, color 3, uv 2, centroid 4,
#: tangent 3, bitangent 3; (format, offset in floats) per shader location.
VERTEX_FLOATS = 21
VERTEX_ATTRIBUTES = (("float32x3", 0), ("float32x3", 3), ("float32x3", 6), ("float32x2", 9),
                     ("float32x4", 11), ("float32x3", 15), ("float32x3", 18))


def f32(a) -> np.ndarray:
    return np.ascontiguousarray(np.asarray(a, dtype=np.float64), dtype=np.float32)


def _vec4(v, w: float = 0.0) -> list[float]:
    v = np.asarray(v, dtype=np.float64)
    return [*v[:3].tolist(), w]


def globals_uniform(scene: Scene, grid: int = 1) -> np.ndarray:
    """``Globals``: CLIP_DEPTH P V and V (float64, then float32), the eye, I_a, the light
    count, and for ssaa (``grid`` K > 1) the snap step K / 2^bits and the target's size."""
    view = scene.camera.view()
    vp = CLIP_DEPTH @ scene.camera.projection(scene.aspect) @ view
    data = np.zeros(44, dtype=np.float32)
    data[0:16] = f32(vp.T.ravel())
    data[16:32] = f32(view.T.ravel())
    data[32:36] = _vec4(scene.camera.eye, 1.0)
    data[36:40] = _vec4(scene.ambient)
    data[40:44].view(np.uint32)[0] = len(scene.lights)
    data[41] = grid / float(1 << scene.subpixel_bits) if grid > 1 else 0.0
    data[42:44] = [scene.width * grid, scene.height * grid]
    return data


def shadow_plan(scene: Scene) -> list[tuple[int, np.ndarray, int]]:
    """(light index, the oracle's light view-projection, shadow.size) of each light with a
    shadow map, in light order; layer L of the map texture is the L-th of them."""
    from oracle.lighting import light_matrix

    return [(i, light_matrix(light), light.shadow.size) for i, light in enumerate(scene.lights)
            if light.shadow is not None and light.shadow.method == "map"]


def lights_storage(scene: Scene) -> np.ndarray:
    """The ``lights`` array (at least one entry: a binding may not be empty)."""
    out = np.zeros((max(1, len(scene.lights)), 36), dtype=np.float32)
    ints = out.view(np.int32)
    layers = {i: (layer, vp) for layer, (i, vp, _) in enumerate(shadow_plan(scene))}
    for i, light in enumerate(scene.lights):
        if isinstance(light, SpotLight):
            kind, axis, cos = LIGHT_SPOT, light.axis, float(np.cos(light.cutoff))
        elif isinstance(light, DirectionalLight):
            kind, axis, cos = LIGHT_DIRECTIONAL, light.direction, 0.0
        else:
            kind, axis, cos = LIGHT_POINT, np.zeros(3), 0.0
        pos = np.zeros(3) if isinstance(light, DirectionalLight) else light.position
        out[i, 0:12] = [*_vec4(pos, 1.0), *_vec4(light.intensity), *_vec4(axis)]
        ints[i, 28] = kind
        out[i, 29] = cos
        ints[i, 30] = -1
        if i in layers:
            layer, vp = layers[i]
            sh = light.shadow
            out[i, 12:28] = f32(vp.T.ravel())
            ints[i, 30:33] = [layer, sh.size, sh.pcf]
            out[i, 33:35] = [sh.constant_bias, sh.slope_bias]
    return out


def world_triangles(scene: Scene) -> np.ndarray:
    """Every mesh's triangles in world space (float64 transform), float32 (T * 3, 3)."""
    tris = []
    for mesh in scene.meshes:
        hom = np.concatenate([mesh.positions, np.ones((len(mesh.positions), 1))], axis=1) @ mesh.model.T
        tris.append((hom[:, :3] / hom[:, 3:])[mesh.indices].reshape(-1, 3))
    return f32(np.concatenate(tris) if tris else np.zeros((0, 3)))


def object_uniform(mesh: Mesh) -> np.ndarray:
    """``Object``: model, normal matrix (the float64 inverse transpose of the model's 3x3),
    material, mode and maps."""
    m = mesh.material
    mode = {"unlit": MODE_UNLIT, "vertex_color": MODE_VERTEX_COLOR}.get(m.kind)
    if mode is None:
        mode = _MODES[m.shading]
    nm = np.zeros((4, 4))
    nm[:3, :3] = np.linalg.inv(mesh.model[:3, :3]).T
    data = np.zeros(76, dtype=np.float32)
    u = data.view(np.uint32)
    data[0:16] = f32(mesh.model.T.ravel())
    data[16:32] = f32(nm.T.ravel())
    data[32:56] = [*_vec4(m.color), *_vec4(m.ka), *_vec4(m.kd), *_vec4(m.ks), *_vec4(m.reflectivity),
                   *(([1.0 / m.bump.image.shape[1], 1.0 / m.bump.image.shape[0]] if m.bump is not None
                      else [0.0, 0.0]) + [0.0, 0.0])]
    data[56] = m.shininess
    u[57:60] = [mode, int(bool(m.specular_gate)), int(m.texture is not None)]
    data[60] = m.texture.lod_bias if m.texture is not None else 0.0
    u[61:63] = [int(m.ao is not None), 1 if m.normal_map is not None else (2 if m.bump is not None else 0)]
    data[63] = m.bump_scale
    e = m.environment
    u[64:66] = [ENV_KINDS[e.kind] if e is not None else 0, int(e is not None and e.filter == "linear")]
    u[66] = SOLIDS.get(m.solid, 0)
    data[67] = m.solid_scale
    data[68:76] = [*_vec4(m.solid_colors[0]), *_vec4(m.solid_colors[1])]
    return data


def permutation_storage() -> np.ndarray:
    """``perm``: oracle.surface.PERLIN_PERMUTATION twice, int32 (Perlin's reference table)."""
    from oracle.surface import PERLIN_PERMUTATION

    return np.ascontiguousarray(np.concatenate([PERLIN_PERMUTATION, PERLIN_PERMUTATION]), dtype=np.int32)


def _unshared(mesh: Mesh) -> bool:
    m = mesh.material
    return (m.kind == "blinn_phong" and m.shading == "flat") or m.bump is not None or m.normal_map is not None


def vertex_array(mesh: Mesh) -> np.ndarray:
    """Interleaved float32 vertices (``VertexIn``) of one mesh, model space.

    Flat shading needs one normal and one shading point per face, normal and bump maps one
    tangent frame per face (``oracle.surface.triangle_tangents`` from world positions and
    uvs, as ``oracle.pipeline.detail_normal``): such faces get their own three vertices.
    Flat: the face normal and centroid, from world positions as the oracle computes them,
    mapped back to model space (the shader's normal and model matrices return them).
    Otherwise vertices are shared; normals are the mesh's or
    ``oracle.shading.vertex_normals``.
    """
    m = mesh.material
    idx = mesh.indices
    n = len(mesh.positions)
    normals = None
    if m.kind == "blinn_phong" or m.environment is not None:
        normals = mesh.normals if mesh.normals is not None else vertex_normals(mesh.positions, idx)
    if not _unshared(mesh):
        out = np.zeros((n, VERTEX_FLOATS))
        out[:, 0:3] = mesh.positions
        for k, a, b in ((normals, 3, 6), (mesh.colors, 6, 9), (mesh.uvs, 9, 11)):
            if k is not None:
                out[:, a:b] = k
        return f32(out)
    out = np.zeros((3 * len(idx), VERTEX_FLOATS))
    hom = np.concatenate([mesh.positions, np.ones((n, 1))], axis=1) @ mesh.model.T
    world = hom[:, :3] / hom[:, 3:]
    out[:, 0:3] = mesh.positions[idx].reshape(-1, 3)
    if mesh.uvs is not None:
        out[:, 9:11] = mesh.uvs[idx].reshape(-1, 2)
    if m.kind == "blinn_phong" and m.shading == "flat":
        fn_model = face_normals(world, idx) @ mesh.model[:3, :3]  # M3^T n
        centroid = np.concatenate([world[idx].mean(axis=1), np.ones((len(idx), 1))], axis=1)
        out[:, 3:6] = np.repeat(fn_model, 3, axis=0)
        out[:, 11:15] = np.repeat(centroid @ np.linalg.inv(mesh.model).T, 3, axis=0)
        return f32(out)
    out[:, 3:6] = normals[idx].reshape(-1, 3)
    p, uv = world[idx], mesh.uvs[idx]
    t, b = triangle_tangents(p[:, 0], p[:, 1], p[:, 2], uv[:, 0], uv[:, 1], uv[:, 2])
    out[:, 15:18] = np.repeat(t, 3, axis=0)
    out[:, 18:21] = np.repeat(b, 3, axis=0)
    return f32(out)


def index_array(mesh: Mesh) -> np.ndarray:
    """uint32 indices of :func:`vertex_array` (0, 1, 2, ... for unshared vertices)."""
    if _unshared(mesh):
        return np.arange(3 * len(mesh.indices), dtype=np.uint32)
    return np.ascontiguousarray(mesh.indices.ravel(), dtype=np.uint32)


def _check_map(where: str, t, max_side: int) -> None:
    if t.wrap not in WRAPS:
        raise ValueError(f"{where}: wrap {t.wrap!r} is not a WebGPU address mode (the pygfx adapter "
                         f"supports {', '.join(WRAPS)})")
    if max(t.image.shape[:2]) > max_side:
        raise ValueError(f"{where}: {t.image.shape[1]}x{t.image.shape[0]} texels, beyond this device's "
                         f"max-texture-dimension-2d {max_side}")


def check_scene(scene: Scene, max_side: int) -> tuple[int, int]:
    """(the forward pass's sample count, the ssaa grid K: 1 unless ssaaK); ValueError (naming
    the field and what this adapter accepts) for what WebGPU or the adapter cannot draw as
    the oracle defines it."""
    kind, n = parse_samples(scene.samples)
    samples, grid = 1, 1
    if kind == "msaa" and n in MSAA_COUNTS:
        samples = n
    elif kind == "ssaa":
        grid = int(round(np.sqrt(n)))
        if (1 << scene.subpixel_bits) % (2 * grid):
            # the oracle's rule (oracle.raster.offsets_to_fixed): the grid's centres
            # (i + 1/2) / K must be exact in subpixel_bits bits
            raise ValueError(f"scene {scene.name!r}: samples {scene.samples!r}: sample locations need more "
                             f"than {scene.subpixel_bits} subpixel bits")
    elif not (kind == "point" or (kind == "msaa" and n == 1)):
        raise ValueError(f"scene {scene.name!r}: samples {scene.samples!r} is not supported by the pygfx "
                         "adapter (point, msaa4 or ssaaK)")
    if max(scene.width, scene.height) * grid > max_side:
        raise ValueError(f"scene {scene.name!r}: width x height {scene.width}x{scene.height} (times the "
                         f"{scene.samples} grid {grid}) is beyond this device's max-texture-dimension-2d {max_side}")
    for light in scene.lights:
        if light.shadow is not None and light.shadow.method != "map":
            raise ValueError(f"scene {scene.name!r}: shadows (method {light.shadow.method!r}) are not rendered "
                             "by the pygfx adapter (it has shadow maps, method 'map')")
        if light.shadow is not None and light.shadow.size > max_side:
            raise ValueError(f"scene {scene.name!r}: shadow.size {light.shadow.size} is beyond this device's "
                             f"max-texture-dimension-2d {max_side}")
    for mesh in scene.meshes:
        m = mesh.material
        for k in ("ao", "normal_map", "bump"):
            if getattr(m, k) is not None:
                _check_map(f"mesh {mesh.name!r}, material.{k}", getattr(m, k), max_side)
        e = m.environment
        if e is not None and max(e.image.shape[-3:-1]) * (6 if e.kind == "cube" else 1) > max_side:
            raise ValueError(f"mesh {mesh.name!r}: material.environment {e.name!r} (a cube map's faces "
                             f"stacked) is beyond this device's max-texture-dimension-2d {max_side}")
        t = m.texture
        if t is None:
            continue
        where = f"mesh {mesh.name!r}, texture {t.name!r}"
        if t.min_filter not in MIN_FILTERS:
            raise ValueError(f"{where}: min_filter {t.min_filter!r} is not a WebGPU sampler filter (the pygfx "
                             f"adapter supports {', '.join(MIN_FILTERS)})")
        if t.mag_filter not in MAG_FILTERS:
            raise ValueError(f"{where}: mag_filter {t.mag_filter!r} is not a WebGPU sampler filter (the pygfx "
                             f"adapter supports {', '.join(MAG_FILTERS)})")
        aniso = t.min_filter == "anisotropic"
        if aniso and (t.mag_filter != "linear" or t.max_anisotropy != int(t.max_anisotropy)):
            raise ValueError(f"{where}: anisotropic filtering in WebGPU needs mag_filter 'linear' and an integer "
                             f"max_anisotropy, got {t.mag_filter!r} and {t.max_anisotropy:g}")
        if not -16.0 <= t.lod_bias < 16.0:
            raise ValueError(f"{where}: lod_bias {t.lod_bias:g} is outside textureSampleBias's [-16, 16)")
        _check_map(where, t, max_side)
    return samples, grid
