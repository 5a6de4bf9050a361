"""The pygfx adapter's :class:`PygfxRenderer`: device, pipelines, passes, readback.

See the package docstring for what is drawn and how; docs/RENDERERS.md for what was
measured.
"""

from __future__ import annotations

import os
import threading
import time
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from conformance.renderers.base import Renderer, RendererUnavailable
from conformance.renderers.pygfx import textures
from conformance.renderers.pygfx.scene_data import (
    CLIP_DEPTH,
    VERTEX_ATTRIBUTES,
    VERTEX_FLOATS,
    check_scene,
    f32,
    globals_uniform,
    index_array,
    lights_storage,
    object_uniform,
    permutation_storage,
    shadow_plan,
    vertex_array,
    world_triangles,
)
from conformance.renderers.supersample import box_downsample
from oracle.scene import Frame, Mesh, Scene

SHADER_DIR = Path(__file__).resolve().parent / "shaders"

INSTALL_HINT = (
    "install the Debian packages mesa-vulkan-drivers libvulkan1 (Mesa's lavapipe Vulkan "
    "driver and the Vulkan loader) and the pip extra gfx-oracle[pygfx] (pygfx, wgpu)"
)

#: Features the device needs: filtering of rgba32float textures, and (wgpu-native) the
#: adapter's own format capabilities, under which lavapipe multisamples rgba32float and
#: r32float (WebGPU core does not).
FEATURES = ("float32-filterable", "texture-adapter-specific-format-features")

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


class PygfxRenderer(Renderer):
    """Oracle scenes rasterized by WebGPU (wgpu-py, pygfx's device) on Mesa lavapipe."""

    name: ClassVar[str] = "pygfx"
    # Each capability is exercised by tests/conformance/test_pygfx.py against the oracle.
    # texture.*: WebGPU's own filters on rgba32float with the oracle's mip levels,
    # anisotropic as maxAnisotropy over trilinear; no bicubic or EWA (no such filters).
    # ao_map, normal_map, bump, envmap.*: mesh.wgsl mirrors oracle.pipeline's maps.
    # shadow_map: shadow.wgsl's depth pass and mesh.wgsl's lookup (oracle.shadow's steps).
    # ssaa: K-times larger point sampling on the oracle's snap grid, box-averaged.
    # solid_texture: mesh.wgsl's float32 port of oracle.surface's Perlin noise.
    capabilities: ClassVar[frozenset[str]] = frozenset({
        "coverage", "depth", "perspective", "orthographic", "vertex_color", "unlit",
        "blinn_phong", "phong_shading", "gouraud_shading", "flat_shading", "msaa",
        "near_clip", "multiple_lights", "top_left_rule", "light.spot", "light.directional",
        "texture.nearest", "texture.bilinear", "texture.mipmap_nearest", "texture.mipmap_linear", "texture.anisotropic",
        "ao_map", "normal_map", "bump", "envmap.latlong", "envmap.sphere", "envmap.cube",
        "shadow_map", "ssaa", "solid_texture",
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
                        "anisotropic as maxAnisotropy <= 16, lod_bias by textureSampleBias",
        }

    # -- pipelines -------------------------------------------------------------------

    def _pipeline(self, device, kind: str, samples: int):
        key = (id(device), kind, samples)
        if key in self._pipelines:
            return self._pipelines[key]
        if kind == "forward":
            p = self._forward_pipeline(device, samples)
        elif kind == "shadow":
            p = self._shadow_pipeline(device)
        else:
            p = self._resolve_pipeline(device, samples)
        self._pipelines[key] = p
        return p

    @staticmethod
    def _forward_pipeline(device, samples: int):
        module = device.create_shader_module(code=(SHADER_DIR / "mesh.wgsl").read_text())
        attrs = [{"format": f, "offset": 4 * o, "shader_location": i}
                 for i, (f, o) in enumerate(VERTEX_ATTRIBUTES)]
        return device.create_render_pipeline(
            layout="auto",
            vertex={"module": module, "entry_point": "vs_main",
                    "buffers": [{"array_stride": 4 * VERTEX_FLOATS, "attributes": attrs}]},
            primitive={"topology": "triangle-list", "cull_mode": "none"},
            depth_stencil={"format": _DEPTH_FORMAT, "depth_write_enabled": True, "depth_compare": "less"},
            multisample={"count": samples},
            fragment={"module": module, "entry_point": "fs_main",
                      "targets": [{"format": _COLOR_FORMAT}, {"format": _EYE_FORMAT}]},
        )

    @staticmethod
    def _shadow_pipeline(device):
        module = device.create_shader_module(code=(SHADER_DIR / "shadow.wgsl").read_text())
        return device.create_render_pipeline(
            layout="auto",
            vertex={"module": module, "entry_point": "vs_shadow", "buffers": [
                {"array_stride": 12, "attributes": [{"format": "float32x3", "offset": 0, "shader_location": 0}]}]},
            primitive={"topology": "triangle-list", "cull_mode": "none"},
            depth_stencil={"format": _DEPTH_FORMAT, "depth_write_enabled": True, "depth_compare": "less"},
            fragment={"module": module, "entry_point": "fs_shadow", "targets": [{"format": "rg32float"}]},
        )

    def _shadow_maps(self, device, enc, scene: Scene):
        """Step 1 of shadow mapping, one pass per light of ``shadow_plan`` into its layer of
        an rg32float array texture (each map at the top-left N x N of its layer); a 1 x 1
        layer without shadowed lights. Returns the texture."""
        wgpu = _import_wgpu()
        usage = wgpu.TextureUsage
        plan = shadow_plan(scene)
        side = max([size for _, _, size in plan], default=1)
        maps = device.create_texture(size=(side, side, max(1, len(plan))), format="rg32float",
                                     usage=usage.RENDER_ATTACHMENT | usage.TEXTURE_BINDING)
        if not plan:
            return maps
        depth = device.create_texture(size=(side, side, 1), format=_DEPTH_FORMAT, usage=usage.RENDER_ATTACHMENT)
        tris = world_triangles(scene)
        vbuf = _buffer(device, tris, "VERTEX")
        pipeline = self._pipeline(device, "shadow", 1)
        for layer, (_, vp, size) in enumerate(plan):
            group = device.create_bind_group(layout=pipeline.get_bind_group_layout(0), entries=[
                {"binding": 0, "resource": {"buffer": _buffer(device, f32((CLIP_DEPTH @ vp).T.ravel()), "UNIFORM")}}])
            view = maps.create_view(dimension="2d", base_array_layer=layer, array_layer_count=1)
            rp = enc.begin_render_pass(
                color_attachments=[{"view": view, "load_op": "clear", "store_op": "store",
                                    "clear_value": (1.0, 0.0, 0.0, 0.0)}],
                depth_stencil_attachment={"view": depth.create_view(), "depth_load_op": "clear",
                                          "depth_store_op": "store", "depth_clear_value": 1.0})
            rp.set_viewport(0, 0, size, size, 0.0, 1.0)
            rp.set_scissor_rect(0, 0, size, size)
            rp.set_pipeline(pipeline)
            rp.set_bind_group(0, group)
            rp.set_vertex_buffer(0, vbuf)
            if len(tris):
                rp.draw(len(tris))
            rp.end()
        return maps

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
        samples, grid = check_scene(scene, int(device.limits["max-texture-dimension-2d"]))
        t0 = time.perf_counter()
        with _LOCK:
            color, eye_depth, window = self._draw(device, scene, samples, grid)
        if grid > 1:
            color, eye_depth, window = box_downsample(color, eye_depth, window, grid)
        t1 = time.perf_counter()
        self.last_timings = {"gpu": t1 - t0}
        depth = np.where(window >= 1.0, np.float32(np.inf), eye_depth).astype(np.float32)
        return Frame(
            color=np.ascontiguousarray(color[..., :3], dtype=np.float32),
            depth=depth,
            aovs={"mask": np.ascontiguousarray(color[..., 3], dtype=np.float32)},
            passes=["upload", *(f"shadow_map:{i}:{size}" for i, _, size in shadow_plan(scene)),
                    "forward", "resolve", "readback", *([f"downsample:{grid}x{grid}"] if grid > 1 else [])],
        )

    def _draw(self, device, scene: Scene, samples: int, grid: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        wgpu = _import_wgpu()
        usage = wgpu.TextureUsage
        w, h = scene.width * grid, scene.height * grid

        def target(fmt: str, n: int, extra: int = 0):
            return device.create_texture(size=(w, h, 1), format=fmt, sample_count=n,
                                         usage=usage.RENDER_ATTACHMENT | usage.TEXTURE_BINDING | extra)

        color_t, eye_t, depth_t = (target(_COLOR_FORMAT, samples), target(_EYE_FORMAT, samples),
                                   target(_DEPTH_FORMAT, samples))
        out_color, out_depth = (target("rgba32float", 1, usage.COPY_SRC),
                                target("rgba32float", 1, usage.COPY_SRC))
        forward = self._pipeline(device, "forward", samples)
        bg = [float(c) for c in scene.background]
        enc = device.create_command_encoder()
        shadow_maps = self._shadow_maps(device, enc, scene)
        globals_group = device.create_bind_group(layout=forward.get_bind_group_layout(0), entries=[
            {"binding": 0, "resource": {"buffer": _buffer(device, globals_uniform(scene, grid), "UNIFORM")}},
            {"binding": 1, "resource": {"buffer": _buffer(device, lights_storage(scene), "STORAGE")}},
            {"binding": 2, "resource": shadow_maps.create_view(dimension="2d-array")},
            {"binding": 3, "resource": {"buffer": _buffer(device, permutation_storage(), "STORAGE")}},
        ])
        draws = [self._mesh_draw(device, forward, mesh) for mesh in scene.meshes if len(mesh.indices)]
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
        wgpu = _import_wgpu()
        tex, sampler = textures.material_texture(device, wgpu, mesh.material.texture)
        maps = textures.material_maps(device, wgpu, mesh.material)
        resources = [{"buffer": _buffer(device, object_uniform(mesh), "UNIFORM")}, tex.create_view(), sampler]
        for k in ("ao", "detail", "env"):
            resources += [maps[k][0].create_view(), maps[k][1]]
        resources.append(maps["cube"].create_view())
        group = device.create_bind_group(layout=pipeline.get_bind_group_layout(1), entries=[
            {"binding": i, "resource": r} for i, r in enumerate(resources)])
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


def _read(device, texture, w: int, h: int) -> np.ndarray:
    data = device.queue.read_texture({"texture": texture, "mip_level": 0, "origin": (0, 0, 0)},
                                     {"offset": 0, "bytes_per_row": 16 * w, "rows_per_image": h}, (w, h, 1))
    return np.frombuffer(data, dtype=np.float32).reshape(h, w, 4).copy()


