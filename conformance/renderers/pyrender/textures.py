"""Oracle textures and maps as the adapter's own GL textures (not pyrender's ``Texture``).

pyrender's ``Texture`` would quantize to 8 bits and call glGenerateMipmap. Here every
image is uploaded as linear RGB32F floats, rows bottom first (the oracle's image row 0 is
the top, uv (0, 0) the bottom-left; GL's t = 0 is the first row uploaded; the y-flipped
projection mirrors the window only, not texture coordinates):

- ``Material.texture`` (:func:`upload_texture`): the oracle's own mip pyramid
  (``oracle.texture.mip_pyramid``) level by level for mipmapping filters, the GL filter
  of the same name (:data:`GL_MIN_FILTERS`, :data:`GL_MAG_FILTERS`), the wrap mode on s
  and t, border color 0 (the oracle's), ``TEXTURE_LOD_BIAS``; ``anisotropic`` is
  LINEAR_MIPMAP_LINEAR plus ``TEXTURE_MAX_ANISOTROPY``.
- AO, normal, bump and environment maps (:func:`upload_aux_texture`, chosen by
  :func:`aux_maps`): level 0 only, filtered bilinearly (or with the environment map's
  filter); a cube map's six faces stacked in one 2-D texture, read with texelFetch.

The tables are plain data; the upload functions import PyOpenGL on use and need the
current context.
"""

from __future__ import annotations

from typing import Any

import numpy as np

#: Texture filters and wraps GL has, by oracle name (oracle.scene.Texture). ``anisotropic``
#: is LINEAR_MIPMAP_LINEAR plus TEXTURE_MAX_ANISOTROPY; ``ewa`` (min) and ``bicubic``
#: (mag) are not GL filters: scenes using them require texture.ewa / texture.bicubic,
#: which this adapter does not claim, so they are n/a, and render() refuses them.
GL_MIN_FILTERS = {
    "nearest": "GL_NEAREST", "linear": "GL_LINEAR",
    "nearest_mipmap_nearest": "GL_NEAREST_MIPMAP_NEAREST",
    "linear_mipmap_nearest": "GL_LINEAR_MIPMAP_NEAREST",
    "nearest_mipmap_linear": "GL_NEAREST_MIPMAP_LINEAR",
    "linear_mipmap_linear": "GL_LINEAR_MIPMAP_LINEAR",
    "anisotropic": "GL_LINEAR_MIPMAP_LINEAR",
}
GL_MAG_FILTERS = {"nearest": "GL_NEAREST", "linear": "GL_LINEAR"}
GL_WRAPS = {"repeat": "GL_REPEAT", "clamp_to_edge": "GL_CLAMP_TO_EDGE",
            "mirrored_repeat": "GL_MIRRORED_REPEAT", "clamp_to_border": "GL_CLAMP_TO_BORDER"}

#: EXT/ARB_texture_filter_anisotropic (core in GL 4.6): same enum values in both.
GL_TEXTURE_MAX_ANISOTROPY = 0x84FE
GL_MAX_TEXTURE_MAX_ANISOTROPY = 0x84FF
ANISOTROPY_EXTENSIONS = ("GL_EXT_texture_filter_anisotropic", "GL_ARB_texture_filter_anisotropic")


def aux_maps(m) -> dict[str, tuple]:
    """Sampler uniform -> :func:`upload_aux_texture` arguments for the material's maps."""
    aux: dict[str, tuple] = {}
    if m.ao is not None:
        aux["oracle_ao_texture"] = (m.ao.image, m.ao.wrap, m.ao.wrap, "linear", False)
    detail = m.normal_map if m.normal_map is not None else m.bump
    if detail is not None:
        aux["oracle_detail_texture"] = (detail.image, detail.wrap, detail.wrap, "linear", False)
    e = m.environment
    if e is not None:
        if e.kind == "cube":
            aux["oracle_env_cube"] = (e.image, "clamp_to_edge", "clamp_to_edge", e.filter, True)
        elif e.kind == "latlong":
            aux["oracle_env_2d"] = (e.image, "repeat", "clamp_to_edge", e.filter, False)
        else:
            aux["oracle_env_2d"] = (e.image, "clamp_to_edge", "clamp_to_edge", e.filter, False)
    return aux


def upload_texture(tex, max_anisotropy: float, owned: dict[Any, int], key: Any) -> int:
    """A new GL texture of an oracle ``Texture`` (see the module docstring); returns its name.

    RGB32F (linear floats, no 8-bit quantization) from the oracle's own pyramid
    (``oracle.texture.mip_pyramid``) level by level, not glGenerateMipmap, so the
    level contents are the oracle's; rows bottom first (GL's t = 0 is the first
    row; the oracle's image row 0 is the top, uv (0, 0) its bottom-left). The
    y-flipped projection mirrors only the window, not texture coordinates.
    ``max_anisotropy``: the GL's GL_MAX_TEXTURE_MAX_ANISOTROPY (``anisotropic`` only).
    The name is stored as ``owned[key]`` as soon as it exists, so that the owner deletes
    it even when an upload raises.
    """
    from OpenGL import GL

    from oracle.texture import mip_pyramid

    levels = mip_pyramid(tex.image) if tex.mipmapped else [tex.image]
    name = int(GL.glGenTextures(1))
    owned[key] = name
    GL.glBindTexture(GL.GL_TEXTURE_2D, name)
    GL.glPixelStorei(GL.GL_UNPACK_ALIGNMENT, 1)
    for level, img in enumerate(levels):
        data = np.ascontiguousarray(img[::-1], dtype=np.float32)
        GL.glTexImage2D(GL.GL_TEXTURE_2D, level, GL.GL_RGB32F, data.shape[1],
                        data.shape[0], 0, GL.GL_RGB, GL.GL_FLOAT, data)
    GL.glTexParameteri(GL.GL_TEXTURE_2D, GL.GL_TEXTURE_BASE_LEVEL, 0)
    GL.glTexParameteri(GL.GL_TEXTURE_2D, GL.GL_TEXTURE_MAX_LEVEL, len(levels) - 1)
    GL.glTexParameteri(GL.GL_TEXTURE_2D, GL.GL_TEXTURE_MIN_FILTER,
                       getattr(GL, GL_MIN_FILTERS[tex.min_filter]))
    GL.glTexParameteri(GL.GL_TEXTURE_2D, GL.GL_TEXTURE_MAG_FILTER,
                       getattr(GL, GL_MAG_FILTERS[tex.mag_filter]))
    wrap = getattr(GL, GL_WRAPS[tex.wrap])
    GL.glTexParameteri(GL.GL_TEXTURE_2D, GL.GL_TEXTURE_WRAP_S, wrap)
    GL.glTexParameteri(GL.GL_TEXTURE_2D, GL.GL_TEXTURE_WRAP_T, wrap)
    # the oracle's clamp_to_border color is 0 (oracle.texture: border=0.0)
    GL.glTexParameterfv(GL.GL_TEXTURE_2D, GL.GL_TEXTURE_BORDER_COLOR,
                        np.zeros(4, dtype=np.float32))
    GL.glTexParameterf(GL.GL_TEXTURE_2D, GL.GL_TEXTURE_LOD_BIAS, float(tex.lod_bias))
    if tex.min_filter == "anisotropic":
        GL.glTexParameterf(GL.GL_TEXTURE_2D, GL_TEXTURE_MAX_ANISOTROPY,
                           float(min(tex.max_anisotropy, max_anisotropy)))
    GL.glBindTexture(GL.GL_TEXTURE_2D, 0)
    return name


def upload_aux_texture(owned: dict[Any, int], key: Any, image: np.ndarray, wrap_s: str,
                       wrap_t: str, filt: str, layers: bool = False) -> int:
    """A new level-0-only RGB32F texture filtered ``filt`` (nearest / linear) for min and
    mag, as ``oracle.texture.sample_bilinear`` and ``oracle.envmap`` sample:
    ``Material.ao``, ``bump``, ``normal_map`` and 2-D environment maps rows bottom first
    (t = 0 is the image's bottom row); a cube map's six faces (``layers``) stacked in one
    2-D texture, face f's row j (as stored: oracle.envmap's face row ``j = floor(t N)``
    counts from the first row in memory) at texel row ``f N + j``, sampled by texelFetch
    in mesh.frag. Returns the texture's name, stored as ``owned[key]`` once it exists."""
    from OpenGL import GL

    target = GL.GL_TEXTURE_2D
    name = int(GL.glGenTextures(1))
    owned[key] = name
    GL.glBindTexture(target, name)
    GL.glPixelStorei(GL.GL_UNPACK_ALIGNMENT, 1)
    if layers:
        data = np.ascontiguousarray(image.reshape(-1, *image.shape[2:]), dtype=np.float32)
    else:
        data = np.ascontiguousarray(image[::-1], dtype=np.float32)
    GL.glTexImage2D(target, 0, GL.GL_RGB32F, data.shape[1], data.shape[0], 0,
                    GL.GL_RGB, GL.GL_FLOAT, data)
    GL.glTexParameteri(target, GL.GL_TEXTURE_BASE_LEVEL, 0)
    GL.glTexParameteri(target, GL.GL_TEXTURE_MAX_LEVEL, 0)
    f = GL.GL_NEAREST if filt == "nearest" else GL.GL_LINEAR
    GL.glTexParameteri(target, GL.GL_TEXTURE_MIN_FILTER, f)
    GL.glTexParameteri(target, GL.GL_TEXTURE_MAG_FILTER, f)
    GL.glTexParameteri(target, GL.GL_TEXTURE_WRAP_S, getattr(GL, GL_WRAPS[wrap_s]))
    GL.glTexParameteri(target, GL.GL_TEXTURE_WRAP_T, getattr(GL, GL_WRAPS[wrap_t]))
    GL.glTexParameterfv(target, GL.GL_TEXTURE_BORDER_COLOR, np.zeros(4, dtype=np.float32))
    GL.glBindTexture(target, 0)
    return name
