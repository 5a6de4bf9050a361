"""The pygfx adapter: oracle scenes rasterized by WebGPU (wgpu-py) on Mesa's lavapipe.

The device is pygfx's shared one (``pygfx.renderers.wgpu.get_shared``) on the Vulkan
adapter (lavapipe, ``mesa-vulkan-drivers``); the passes are drawn with wgpu-py, the GPU
layer pygfx is built on, not with pygfx's own renderer (whose color target is 8-bit
sRGB, which has no MSAA, and whose output pass gamma-encodes: docs/RENDERERS.md).

- Conventions, declared (``conventions``) rather than corrected: WebGPU's framebuffer
  origin is the top-left (row 0 is the image's top row, no flip), its 4x sample
  positions are Vulkan's standard ones, its vertex transform float32, lavapipe's
  subpixel precision 8 bits; color is rendered into rgba32float.
- Matrices: the scene's own view and projection, composed in float64 and converted
  to WebGPU's clip depth ``0 <= z <= w`` by ``CLIP_DEPTH`` (the oracle's NDC z is +1
  at near: ``z' = (w - z) / 2``, so the depth buffer holds the oracle's window depth
  ``(1 - z_ndc) / 2``), depth test ``less`` (ties go to the first mesh drawn, as in the
  oracle), no culling.
- Shaders: ``shaders/mesh.wgsl`` (the seed's Blinn-Phong at Phong, Gouraud and flat
  frequencies, unlit, vertex colors, point / spot / directional lights, the texture as
  ``color`` or ``k_d``; linear output) and ``shaders/resolve.wgsl`` (mean color and
  coverage, the nearest sample's eye depth), both with ``N`` samples (1 or 4).
- Textures: rgba32float (``float32-filterable``), the oracle's mip pyramid
  (``oracle.texture.mip_pyramid``) level by level, rows bottom first; WebGPU's sampler
  filters (nearest / linear for min, mag and mip) and wraps (repeat, mirror-repeat,
  clamp-to-edge); ``lod_bias`` through ``textureSampleBias``. ``clamp_to_border``,
  anisotropic, bicubic and EWA are not WebGPU sampler modes: ``render`` refuses them.
"""

from __future__ import annotations

import os
import threading
import time
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from conformance.renderers.base import Renderer, RendererUnavailable
from oracle.raster import parse_samples
from oracle.scene import DirectionalLight, Frame, Mesh, Scene, SpotLight
from oracle.shading import face_normals, vertex_normals

SHADER_DIR = Path(__file__).resolve().parent / "shaders"

INSTALL_HINT = (
    "install the Debian packages mesa-vulkan-drivers libvulkan1 (Mesa's lavapipe Vulkan "
    "driver and the Vulkan loader) and the pip extra gfx-oracle[pygfx] (pygfx, wgpu)"
)

#: Features the device needs: filtering of rgba32float textures, and (wgpu-native) the
#: adapter's own format capabilities, under which lavapipe multisamples rgba32float and
#: r32float (WebGPU core does not).
FEATURES = ("float32-filterable", "texture-adapter-specific-format-features")

#: Maps the oracle's clip z (NDC +1 at near, -1 at far) to WebGPU's (0 at near, 1 at far):
#: z' = (w - z) / 2, the oracle's window depth times w.
CLIP_DEPTH = np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0], [0, 0, -0.5, 0.5], [0, 0, 0, 1.0]])

#: Sample counts of the forward pass (lavapipe's multisample counts are 1 and 4).
MSAA_COUNTS = (4,)

#: Shading modes of ``Object.mode`` and light kinds of ``Light.kind`` in mesh.wgsl.
MODE_UNLIT, MODE_VERTEX_COLOR, MODE_PHONG, MODE_GOURAUD, MODE_FLAT = range(5)
_MODES = {"phong": MODE_PHONG, "gouraud": MODE_GOURAUD, "flat": MODE_FLAT}
LIGHT_POINT, LIGHT_SPOT, LIGHT_DIRECTIONAL = range(3)

#: Texture filters by oracle name (oracle.scene.Texture): (min filter, mipmap filter).
_MIN_FILTERS = {
    "nearest": ("nearest", None), "linear": ("linear", None),
    "nearest_mipmap_nearest": ("nearest", "nearest"), "linear_mipmap_nearest": ("linear", "nearest"),
    "nearest_mipmap_linear": ("nearest", "linear"), "linear_mipmap_linear": ("linear", "linear"),
}
_MAG_FILTERS = ("nearest", "linear")
_WRAPS = {"repeat": "repeat", "mirrored_repeat": "mirror-repeat", "clamp_to_edge": "clamp-to-edge"}

#: Floats per vertex: position 3, normal 3, color 3, uv 2, centroid 4 (mesh.wgsl VertexIn).
_VERTEX_FLOATS = 15
_COLOR_FORMAT = "rgba32float"
_EYE_FORMAT = "r32float"
_DEPTH_FORMAT = "depth32float"

_LOCK = threading.RLock()
_DEVICE: dict[str, Any] = {}


def _import_wgpu():
    import wgpu

    return wgpu


def _device():
    """pygfx's shared device on the Vulkan adapter, with ``FEATURES`` (created once per
    process; a process forked after its parent made it is refused, not left to hang)."""
    with _LOCK:
        if "device" in _DEVICE:
            if _DEVICE["pid"] != os.getpid():
                raise RendererUnavailable(
                    "pygfx: this process was forked after its parent created the wgpu device, "
                    "which does not survive fork; start renderer processes with spawn")
            return _DEVICE["device"]
        wgpu = _import_wgpu()
        import pygfx.renderers.wgpu as pgw

        try:  # only Vulkan: enumerating the GL backend would open an EGL display too
            from wgpu.backends.wgpu_native.extras import set_instance_extras

            set_instance_extras(backends=["Vulkan"])
        except Exception:  # the instance exists already (another user of wgpu): keep it
            pass

        adapters = [a for a in wgpu.gpu.enumerate_adapters_sync() if a.info["backend_type"] == "Vulkan"]
        if not adapters:
            raise RendererUnavailable(f"no Vulkan adapter (lavapipe) is visible to wgpu; {INSTALL_HINT}")
        adapter = adapters[0]
        missing = [f for f in FEATURES if f not in adapter.features]
        if missing:
            raise RendererUnavailable(
                f"the Vulkan adapter {adapter.summary!r} lacks the wgpu features {', '.join(missing)}")
        pgw.select_adapter(adapter)
        wgpu.preconfigure_default_device("gfx-oracle", required_features={FEATURES[0]},
                                         preferred_features={FEATURES[1]})
        device = pgw.get_shared().device
        missing = [f for f in FEATURES if f not in device.features]
        if missing:
            raise RendererUnavailable(f"pygfx's shared device lacks the wgpu features {', '.join(missing)} "
                                      "(was it created before this adapter configured it?)")
        _DEVICE.update(device=device, adapter=adapter, pid=os.getpid())
        return device


def _f32(a) -> np.ndarray:
    return np.ascontiguousarray(np.asarray(a, dtype=np.float64), dtype=np.float32)


def _vec4(v, w: float = 0.0) -> list[float]:
    v = np.asarray(v, dtype=np.float64)
    return [*v[:3].tolist(), w]


def _globals(scene: Scene) -> np.ndarray:
    """The ``Globals`` uniform of mesh.wgsl (matrices column-major, as WGSL stores them)."""
    view = scene.camera.view()
    vp = CLIP_DEPTH @ scene.camera.projection(scene.aspect) @ view
    data = np.zeros(16 * 2 + 4 * 2 + 4, dtype=np.float32)
    data[0:16] = _f32(vp.T.ravel())
    data[16:32] = _f32(view.T.ravel())
    data[32:36] = _vec4(scene.camera.eye, 1.0)
    data[36:40] = _vec4(scene.ambient)
    data[40:44].view(np.uint32)[0] = len(scene.lights)
    return data


def _lights(scene: Scene) -> np.ndarray:
    """The ``lights`` storage array of mesh.wgsl (at least one entry: no empty bindings)."""
    out = np.zeros((max(1, len(scene.lights)), 16), dtype=np.float32)
    for i, light in enumerate(scene.lights):
        if isinstance(light, SpotLight):
            kind, axis, cos = LIGHT_SPOT, light.axis, float(np.cos(light.cutoff))
        elif isinstance(light, DirectionalLight):
            kind, axis, cos = LIGHT_DIRECTIONAL, light.direction, 0.0
        else:
            kind, axis, cos = LIGHT_POINT, np.zeros(3), 0.0
        pos = np.zeros(3) if isinstance(light, DirectionalLight) else light.position
        out[i, 0:12] = [*_vec4(pos, 1.0), *_vec4(light.intensity), *_vec4(axis)]
        out[i, 12:13].view(np.uint32)[0] = kind
        out[i, 13] = cos
    return out


def _object(mesh: Mesh) -> np.ndarray:
    """The ``Object`` uniform of mesh.wgsl: model, normal matrix (float64 inverse
    transpose of the model's 3x3), material and mode."""
    m = mesh.material
    mode = {"unlit": MODE_UNLIT, "vertex_color": MODE_VERTEX_COLOR}.get(m.kind)
    if mode is None:
        mode = _MODES[m.shading]
    nm = np.zeros((4, 4))
    nm[:3, :3] = np.linalg.inv(mesh.model[:3, :3]).T
    data = np.zeros(16 * 2 + 4 * 4 + 8, dtype=np.float32)
    data[0:16] = _f32(mesh.model.T.ravel())
    data[16:32] = _f32(nm.T.ravel())
    data[32:48] = [*_vec4(m.color), *_vec4(m.ka), *_vec4(m.kd), *_vec4(m.ks)]
    data[48] = m.shininess
    data[49:52].view(np.uint32)[:] = [mode, int(bool(m.specular_gate)), int(m.texture is not None)]
    data[52] = m.texture.lod_bias if m.texture is not None else 0.0
    return data


def vertex_array(mesh: Mesh) -> np.ndarray:
    """Interleaved float32 vertices (mesh.wgsl ``VertexIn``) of one mesh, model space.

    Flat shading needs one normal and one shading point per face: each face gets its own
    three vertices carrying the face normal and the centroid, computed from world
    positions as the oracle does and mapped back to model space (the shader's normal
    matrix and model matrix return them). Otherwise vertices are shared and the faces
    index them; normals are the mesh's or ``oracle.shading.vertex_normals``.
    """
    m = mesh.material
    flat = m.kind == "blinn_phong" and m.shading == "flat"
    idx = mesh.indices
    n = len(mesh.positions)
    out = np.zeros((3 * len(idx) if flat else n, _VERTEX_FLOATS))
    if flat:
        hom = np.concatenate([mesh.positions, np.ones((n, 1))], axis=1) @ mesh.model.T
        world = hom[:, :3] / hom[:, 3:]
        fn_model = face_normals(world, idx) @ mesh.model[:3, :3]  # M3^T n
        centroid = np.concatenate([world[idx].mean(axis=1), np.ones((len(idx), 1))], axis=1)
        out[:, 0:3] = mesh.positions[idx].reshape(-1, 3)
        out[:, 3:6] = np.repeat(fn_model, 3, axis=0)
        out[:, 11:15] = np.repeat(centroid @ np.linalg.inv(mesh.model).T, 3, axis=0)
        if mesh.uvs is not None:
            out[:, 9:11] = mesh.uvs[idx].reshape(-1, 2)
        return _f32(out)
    out[:, 0:3] = mesh.positions
    if m.kind == "blinn_phong":
        out[:, 3:6] = mesh.normals if mesh.normals is not None else vertex_normals(mesh.positions, idx)
    if mesh.colors is not None:
        out[:, 6:9] = mesh.colors
    if mesh.uvs is not None:
        out[:, 9:11] = mesh.uvs
    return _f32(out)


def index_array(mesh: Mesh) -> np.ndarray:
    """uint32 indices of ``vertex_array`` (0, 1, 2, ... for flat shading's unshared ones)."""
    m = mesh.material
    if m.kind == "blinn_phong" and m.shading == "flat":
        return np.arange(3 * len(mesh.indices), dtype=np.uint32)
    return np.ascontiguousarray(mesh.indices.ravel(), dtype=np.uint32)


def check_scene(scene: Scene, max_side: int) -> int:
    """The forward pass's sample count; ValueError (naming the field and what this adapter
    accepts) for what WebGPU or the adapter cannot draw as the oracle defines it."""
    kind, n = parse_samples(scene.samples)
    if kind == "point" or (kind == "msaa" and n == 1):
        samples = 1
    elif kind == "msaa" and n in MSAA_COUNTS:
        samples = n
    else:
        raise ValueError(f"scene {scene.name!r}: samples {scene.samples!r} is not supported by the pygfx "
                         "adapter (point or msaa4)")
    if max(scene.width, scene.height) > max_side:
        raise ValueError(f"scene {scene.name!r}: width x height {scene.width}x{scene.height} is beyond this "
                         f"device's max-texture-dimension-2d {max_side}")
    for light in scene.lights:
        if light.shadow is not None:
            raise ValueError(f"scene {scene.name!r}: shadows (method {light.shadow.method!r}) are not rendered "
                             "by the pygfx adapter")
    for mesh in scene.meshes:
        m = mesh.material
        extra = [k for k in ("bump", "normal_map", "environment", "solid", "ao") if getattr(m, k) is not None]
        if extra:
            raise ValueError(f"mesh {mesh.name!r}: material.{extra[0]} is not rendered by the pygfx adapter")
        t = m.texture
        if t is None:
            continue
        where = f"mesh {mesh.name!r}, texture {t.name!r}"
        if t.min_filter not in _MIN_FILTERS:
            raise ValueError(f"{where}: min_filter {t.min_filter!r} is not a WebGPU sampler filter (the pygfx "
                             f"adapter supports {', '.join(_MIN_FILTERS)})")
        if t.mag_filter not in _MAG_FILTERS:
            raise ValueError(f"{where}: mag_filter {t.mag_filter!r} is not a WebGPU sampler filter (the pygfx "
                             f"adapter supports {', '.join(_MAG_FILTERS)})")
        if t.wrap not in _WRAPS:
            raise ValueError(f"{where}: wrap {t.wrap!r} is not a WebGPU address mode (the pygfx adapter "
                             f"supports {', '.join(_WRAPS)})")
        if not -16.0 <= t.lod_bias < 16.0:
            raise ValueError(f"{where}: lod_bias {t.lod_bias:g} is outside textureSampleBias's [-16, 16)")
        if max(t.image.shape[:2]) > max_side:
            raise ValueError(f"{where}: {t.image.shape[1]}x{t.image.shape[0]} texels, beyond this device's "
                             f"max-texture-dimension-2d {max_side}")
    return samples


class PygfxRenderer(Renderer):
    """Oracle scenes rasterized by WebGPU (wgpu-py, pygfx's device) on Mesa lavapipe."""

    name: ClassVar[str] = "pygfx"
    # Each capability is exercised by tests/conformance/test_pygfx.py against the oracle.
    # texture.*: WebGPU's own filters on rgba32float with the oracle's mip levels; no
    # anisotropic (lavapipe's is not the oracle's probe sum), bicubic or EWA.
    capabilities: ClassVar[frozenset[str]] = frozenset({
        "coverage", "depth", "perspective", "orthographic", "vertex_color", "unlit",
        "blinn_phong", "phong_shading", "gouraud_shading", "flat_shading", "msaa",
        "near_clip", "multiple_lights", "top_left_rule", "light.spot", "light.directional",
        "texture.nearest", "texture.bilinear", "texture.mipmap",
    })
    #: What this renderer's raster and output are (docs/RENDERERS.md, pygfx): WebGPU's
    #: framebuffer y points down from the top-left; Vulkan's standard 4x sample positions
    #: (both measured: test_pygfx's edge-exact grids); float32 vertex math; llvmpipe's 8
    #: subpixel bits; rgba32float targets.
    conventions: ClassVar[dict[str, Any]] = {
        "origin": "top-left",
        "sample_positions": "standard",
        "color_format": "float32",
        "vertex_precision": "float32",
        "subpixel_bits": 8,
    }

    def __init__(self) -> None:
        self._pipelines: dict[Any, Any] = {}
        self.last_timings: dict[str, float] = {}

    def availability(self) -> tuple[bool, str]:
        """Import wgpu and pygfx and create the device; say what is missing."""
        try:
            _import_wgpu()
            import pygfx  # noqa: F401
        except Exception as e:
            return False, f"wgpu / pygfx do not import ({type(e).__name__}: {e}); {INSTALL_HINT}"
        try:
            _device()
        except RendererUnavailable as e:
            return False, str(e)
        except Exception as e:
            return False, f"wgpu cannot create a device ({type(e).__name__}: {e}); {INSTALL_HINT}"
        return True, ""

    def info(self) -> dict[str, str]:
        """pygfx and wgpu versions, the adapter, and the targets the passes draw into."""
        ok, why = self.availability()
        if not ok:
            raise RendererUnavailable(why)
        import pygfx
        import wgpu

        a = _DEVICE["adapter"]
        return {
            "pygfx": pygfx.__version__,
            "wgpu": wgpu.__version__,
            "adapter": a.summary,
            "driver": str(a.info.get("description", "")),
            "features": ", ".join(sorted(_DEVICE["device"].features)),
            "framebuffer": f"{_COLOR_FORMAT} color (alpha = coverage) + {_EYE_FORMAT} eye depth + "
                           f"{_DEPTH_FORMAT}, read back as float32",
            "msaa": "point: 1 sample; msaa4: 4 samples (Vulkan standard positions), one fragment "
                    "shader run per pixel at its center, resolved by shaders/resolve.wgsl",
            "textures": "rgba32float, the oracle's mip pyramid, WebGPU sampler filters and wraps, "
                        "lod_bias by textureSampleBias",
        }

    # -- pipelines -------------------------------------------------------------------

    def _pipeline(self, device, kind: str, samples: int):
        key = (id(device), kind, samples)
        if key in self._pipelines:
            return self._pipelines[key]
        if kind == "forward":
            p = self._forward_pipeline(device, samples)
        else:
            p = self._resolve_pipeline(device, samples)
        self._pipelines[key] = p
        return p

    @staticmethod
    def _forward_pipeline(device, samples: int):
        module = device.create_shader_module(code=(SHADER_DIR / "mesh.wgsl").read_text())
        attrs = [{"format": f, "offset": 4 * o, "shader_location": i} for i, (f, o) in enumerate(
            [("float32x3", 0), ("float32x3", 3), ("float32x3", 6), ("float32x2", 9), ("float32x4", 11)])]
        return device.create_render_pipeline(
            layout="auto",
            vertex={"module": module, "entry_point": "vs_main",
                    "buffers": [{"array_stride": 4 * _VERTEX_FLOATS, "attributes": attrs}]},
            primitive={"topology": "triangle-list", "cull_mode": "none"},
            depth_stencil={"format": _DEPTH_FORMAT, "depth_write_enabled": True, "depth_compare": "less"},
            multisample={"count": samples},
            fragment={"module": module, "entry_point": "fs_main",
                      "targets": [{"format": _COLOR_FORMAT}, {"format": _EYE_FORMAT}]},
        )

    @staticmethod
    def _resolve_pipeline(device, samples: int):
        ms = samples > 1
        code = ((SHADER_DIR / "resolve.wgsl").read_text()
                .replace("COLOR_T", "texture_multisampled_2d<f32>" if ms else "texture_2d<f32>")
                .replace("DEPTH_T", "texture_depth_multisampled_2d" if ms else "texture_depth_2d")
                .replace("< N;", f"< {samples};").replace("f32(N)", f"f32({samples})"))
        module = device.create_shader_module(code=code)
        return device.create_render_pipeline(
            layout="auto",
            vertex={"module": module, "entry_point": "vs_resolve", "buffers": []},
            primitive={"topology": "triangle-list"},
            fragment={"module": module, "entry_point": "fs_resolve",
                      "targets": [{"format": "rgba32float"}, {"format": "rgba32float"}]},
        )

    # -- rendering -------------------------------------------------------------------

    def render(self, scene: Scene) -> Frame:
        """Render ``scene``: forward pass, resolve pass, float readback (module docstring)."""
        ok, why = self.availability()
        if not ok:
            raise RendererUnavailable(why)
        device = _device()
        samples = check_scene(scene, int(device.limits["max-texture-dimension-2d"]))
        t0 = time.perf_counter()
        with _LOCK:
            color, eye_depth, window = self._draw(device, scene, samples)
        t1 = time.perf_counter()
        self.last_timings = {"gpu": t1 - t0}
        depth = np.where(window >= 1.0, np.float32(np.inf), eye_depth).astype(np.float32)
        return Frame(
            color=np.ascontiguousarray(color[..., :3], dtype=np.float32),
            depth=depth,
            aovs={"mask": np.ascontiguousarray(color[..., 3], dtype=np.float32)},
            passes=["upload", "forward", "resolve", "readback"],
        )

    def _draw(self, device, scene: Scene, samples: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        wgpu = _import_wgpu()
        usage = wgpu.TextureUsage
        w, h = scene.width, scene.height

        def target(fmt: str, n: int, extra: int = 0):
            return device.create_texture(size=(w, h, 1), format=fmt, sample_count=n,
                                         usage=usage.RENDER_ATTACHMENT | usage.TEXTURE_BINDING | extra)

        color_t, eye_t, depth_t = (target(_COLOR_FORMAT, samples), target(_EYE_FORMAT, samples),
                                   target(_DEPTH_FORMAT, samples))
        out_color, out_depth = (target("rgba32float", 1, usage.COPY_SRC),
                                target("rgba32float", 1, usage.COPY_SRC))
        forward = self._pipeline(device, "forward", samples)
        bg = [float(c) for c in scene.background]
        globals_group = device.create_bind_group(layout=forward.get_bind_group_layout(0), entries=[
            {"binding": 0, "resource": {"buffer": _buffer(device, _globals(scene), "UNIFORM")}},
            {"binding": 1, "resource": {"buffer": _buffer(device, _lights(scene), "STORAGE")}},
        ])
        draws = [self._mesh_draw(device, forward, mesh) for mesh in scene.meshes if len(mesh.indices)]
        enc = device.create_command_encoder()
        rp = enc.begin_render_pass(
            color_attachments=[
                {"view": color_t.create_view(), "load_op": "clear", "store_op": "store",
                 "clear_value": (*bg, 0.0)},  # alpha 0: the mask is alpha
                {"view": eye_t.create_view(), "load_op": "clear", "store_op": "store",
                 "clear_value": (0.0, 0.0, 0.0, 0.0)},
            ],
            depth_stencil_attachment={"view": depth_t.create_view(), "depth_load_op": "clear",
                                      "depth_store_op": "store", "depth_clear_value": 1.0})
        rp.set_pipeline(forward)
        rp.set_bind_group(0, globals_group)
        for group, vbuf, ibuf, count in draws:
            rp.set_bind_group(1, group)
            rp.set_vertex_buffer(0, vbuf)
            rp.set_index_buffer(ibuf, "uint32")
            rp.draw_indexed(count)
        rp.end()
        resolve = self._pipeline(device, "resolve", samples)
        resolve_group = device.create_bind_group(layout=resolve.get_bind_group_layout(0), entries=[
            {"binding": 0, "resource": color_t.create_view()},
            {"binding": 1, "resource": eye_t.create_view()},
            {"binding": 2, "resource": depth_t.create_view()},
        ])
        rp = enc.begin_render_pass(color_attachments=[
            {"view": t.create_view(), "load_op": "clear", "store_op": "store", "clear_value": (0, 0, 0, 0)}
            for t in (out_color, out_depth)])
        rp.set_pipeline(resolve)
        rp.set_bind_group(0, resolve_group)
        rp.draw(3)
        rp.end()
        device.queue.submit([enc.finish()])
        color = _read(device, out_color, w, h)
        d = _read(device, out_depth, w, h)
        return color, d[..., 0], d[..., 1]

    def _mesh_draw(self, device, pipeline, mesh: Mesh):
        """(bind group, vertex buffer, index buffer, index count) of one mesh."""
        tex, sampler = _texture(device, mesh.material.texture)
        group = device.create_bind_group(layout=pipeline.get_bind_group_layout(1), entries=[
            {"binding": 0, "resource": {"buffer": _buffer(device, _object(mesh), "UNIFORM")}},
            {"binding": 1, "resource": tex.create_view()},
            {"binding": 2, "resource": sampler},
        ])
        indices = index_array(mesh)
        return (group, _buffer(device, vertex_array(mesh), "VERTEX"), _buffer(device, indices, "INDEX"),
                len(indices))

    def close(self) -> None:
        """Drop the cached pipelines (pygfx's shared device lives as long as the process)."""
        self._pipelines.clear()


def _buffer(device, data: np.ndarray, kind: str):
    wgpu = _import_wgpu()
    return device.create_buffer_with_data(data=np.ascontiguousarray(data),
                                          usage=getattr(wgpu.BufferUsage, kind))


def _texture(device, tex):
    """An rgba32float texture with the oracle's levels (rows bottom first) and its sampler;
    a 1 x 1 texture and a nearest sampler without one."""
    wgpu = _import_wgpu()
    if tex is None:
        levels = [np.ones((1, 1, 3))]
        sampler = device.create_sampler()
    else:
        from oracle.texture import mip_pyramid

        levels = mip_pyramid(tex.image) if tex.mipmapped else [tex.image]
        min_f, mip_f = _MIN_FILTERS[tex.min_filter]
        wrap = _WRAPS[tex.wrap]
        sampler = device.create_sampler(
            address_mode_u=wrap, address_mode_v=wrap, mag_filter=tex.mag_filter, min_filter=min_f,
            mipmap_filter=mip_f or "nearest")
    h, w = levels[0].shape[:2]
    t = device.create_texture(size=(w, h, 1), format="rgba32float", mip_level_count=len(levels),
                              usage=wgpu.TextureUsage.TEXTURE_BINDING | wgpu.TextureUsage.COPY_DST)
    for i, level in enumerate(levels):
        lh, lw = level.shape[:2]
        rgba = np.concatenate([level[::-1], np.ones((lh, lw, 1))], axis=2)
        device.queue.write_texture({"texture": t, "mip_level": i, "origin": (0, 0, 0)}, _f32(rgba),
                                   {"offset": 0, "bytes_per_row": 16 * lw, "rows_per_image": lh},
                                   (lw, lh, 1))
    return t, sampler


def _read(device, texture, w: int, h: int) -> np.ndarray:
    data = device.queue.read_texture({"texture": texture, "mip_level": 0, "origin": (0, 0, 0)},
                                     {"offset": 0, "bytes_per_row": 16 * w, "rows_per_image": h}, (w, h, 1))
    return np.frombuffer(data, dtype=np.float32).reshape(h, w, 4).copy()


__all__ = ["PygfxRenderer", "CLIP_DEPTH", "SHADER_DIR", "vertex_array", "index_array", "check_scene"]
