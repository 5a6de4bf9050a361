"""The oracle's textures and maps as WebGPU textures and samplers (wgpu passed in).

``Material.texture``: rgba32float (``float32-filterable``), the oracle's own mip levels
(``oracle.texture.mip_pyramid``, not a generated chain), rows uploaded bottom first (the
oracle's image row 0 is the top and uv (0, 0) the bottom-left; WebGPU's texture
coordinate (0, 0) is the first row in memory), the texture's filters and wrap mode;
``anisotropic`` is trilinear with the sampler's ``maxAnisotropy`` (min(max_anisotropy, 16)).
The AO, normal, bump and 2-D environment maps: level 0 only, rows bottom first, filtered
bilinearly (the environment map: with its own filter), as ``oracle.texture.
sample_bilinear`` and ``oracle.envmap`` sample. A cube map: its six faces stacked as
stored (face f's row j at texel row f N + j), read with textureLoad in mesh.wgsl.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from conformance.renderers.pygfx.scene_data import MIN_FILTERS, WRAPS, f32


def upload(device, wgpu, levels: list[np.ndarray]):
    """An rgba32float texture holding ``levels`` (each (h, w, 3), in memory row order)."""
    h, w = levels[0].shape[:2]
    t = device.create_texture(size=(w, h, 1), format="rgba32float", mip_level_count=len(levels),
                              usage=wgpu.TextureUsage.TEXTURE_BINDING | wgpu.TextureUsage.COPY_DST)
    for i, level in enumerate(levels):
        lh, lw = level.shape[:2]
        rgba = np.concatenate([level, np.ones((lh, lw, 1))], axis=2)
        device.queue.write_texture({"texture": t, "mip_level": i, "origin": (0, 0, 0)}, f32(rgba),
                                   {"offset": 0, "bytes_per_row": 16 * lw, "rows_per_image": lh},
                                   (lw, lh, 1))
    return t


def material_texture(device, wgpu, tex) -> tuple[Any, Any]:
    """``Material.texture`` as (texture, sampler); a 1 x 1 texture without one."""
    if tex is None:
        return upload(device, wgpu, [np.ones((1, 1, 3))]), device.create_sampler()
    from oracle.texture import mip_pyramid

    levels = mip_pyramid(tex.image) if tex.mipmapped else [tex.image]
    min_f, mip_f = MIN_FILTERS[tex.min_filter]
    wrap = WRAPS[tex.wrap]
    # anisotropic: trilinear plus maxAnisotropy, clamped to 16 (wgpu's limit)
    aniso = int(min(16.0, tex.max_anisotropy)) if tex.min_filter == "anisotropic" else 1
    sampler = device.create_sampler(address_mode_u=wrap, address_mode_v=wrap, mag_filter=tex.mag_filter,
                                    min_filter=min_f, mipmap_filter=mip_f or "nearest", max_anisotropy=aniso)
    return upload(device, wgpu, [lv[::-1] for lv in levels]), sampler


def _map(device, wgpu, image, wrap_u: str, wrap_v: str, filt: str) -> tuple[Any, Any]:
    sampler = device.create_sampler(address_mode_u=WRAPS[wrap_u], address_mode_v=WRAPS[wrap_v],
                                    mag_filter=filt, min_filter=filt)
    return upload(device, wgpu, [np.asarray(image)[::-1]]), sampler


def material_maps(device, wgpu, m) -> dict[str, Any]:
    """Bindings 3-9 of mesh.wgsl for a material: (texture, sampler) of the AO, detail
    (normal or bump) and 2-D environment map, and the stacked cube map; 1 x 1 stand-ins
    for what the material lacks (every binding must be bound)."""
    blank = upload(device, wgpu, [np.ones((1, 1, 3))])
    sampler = device.create_sampler()
    out = {"ao": (blank, sampler), "detail": (blank, sampler), "env": (blank, sampler), "cube": blank}
    if m.ao is not None:
        out["ao"] = _map(device, wgpu, m.ao.image, m.ao.wrap, m.ao.wrap, "linear")
    detail = m.normal_map if m.normal_map is not None else m.bump
    if detail is not None:
        out["detail"] = _map(device, wgpu, detail.image, detail.wrap, detail.wrap, "linear")
    e = m.environment
    if e is not None and e.kind == "cube":
        out["cube"] = upload(device, wgpu, [e.image.reshape(-1, *e.image.shape[2:])])
    elif e is not None:
        wrap_u = "repeat" if e.kind == "latlong" else "clamp_to_edge"
        out["env"] = _map(device, wgpu, e.image, wrap_u, "clamp_to_edge", e.filter)
    return out
