"""Texture images for scenes: procedural patterns and image files beside a scene.

Procedural textures are generated exactly (no assets to keep in sync); files are read
with imageio, must stay inside the scene's folder, and are decoded from sRGB to linear
unless ``srgb = false``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from conformance.scene import cache

PROCEDURAL = ("checker", "zone_plate", "stripes", "uv_gradient", "height_bumps", "normal_bumps", "ao_bumps")
ENVIRONMENTS = ("cube_faces", "sky_latlong", "sphere_map")
MAX_TEXTURE_SIDE = 8192


def checker(width: int, height: int, checks: int, c0, c1) -> NDArray[np.float64]:
    """A checkerboard of ``checks`` x ``checks`` squares; texel (0, 0) (bottom-left) is c0."""
    y, x = np.mgrid[0:height, 0:width]
    row_up = height - 1 - y
    k = ((x * checks // width) + (row_up * checks // height)) % 2
    return np.where(k[..., None] == 0, np.asarray(c0, float), np.asarray(c1, float))


def zone_plate(width: int, height: int) -> NDArray[np.float64]:
    """I = 0.5 + 0.5 cos(pi k r^2), k = 1.5 / N (docs/METRICS.md, "ZP-OOB"), gray, centered."""
    n = max(width, height)
    y, x = np.mgrid[0:height, 0:width]
    r2 = (x + 0.5 - width / 2) ** 2 + (y + 0.5 - height / 2) ** 2
    v = 0.5 + 0.5 * np.cos(np.pi * (1.5 / n) * r2)
    return np.repeat(v[..., None], 3, axis=2)


def stripes(width: int, height: int, checks: int, c0, c1) -> NDArray[np.float64]:
    """``checks`` vertical stripes alternating c0, c1 (u varies, v does not)."""
    x = np.arange(width)
    k = (x * checks // width) % 2
    img = np.where(k[:, None] == 0, np.asarray(c0, float), np.asarray(c1, float))
    return np.broadcast_to(img, (height, width, 3)).copy()


def uv_gradient(width: int, height: int) -> NDArray[np.float64]:
    """Red = u, green = v at texel centers: makes any uv error visible as a color error."""
    y, x = np.mgrid[0:height, 0:width]
    u = (x + 0.5) / width
    v = (height - 1 - y + 0.5) / height
    return np.stack([u, v, np.full_like(u, 0.25)], axis=-1)


def procedural(kind: str, width: int, height: int, checks: int, c0, c1, relief: float = 1.0) -> NDArray[np.float64]:
    """The procedural texture ``kind``, computed once per content (conformance/scene/cache.py)."""
    return cache.cached(kind, (width, height, checks, c0, c1, relief),
                        lambda: _procedural(kind, width, height, checks, c0, c1, relief))


def _procedural(kind: str, width: int, height: int, checks: int, c0, c1, relief: float) -> NDArray[np.float64]:
    if kind == "checker":
        return checker(width, height, checks, c0, c1)
    if kind == "zone_plate":
        return zone_plate(width, height)
    if kind == "stripes":
        return stripes(width, height, checks, c0, c1)
    if kind == "height_bumps":
        return height_bumps(width, height, checks)
    if kind == "normal_bumps":
        return normal_bumps(width, height, checks)
    if kind == "ao_bumps":
        return ao_bumps(width, height, checks, relief)
    return uv_gradient(width, height)


def srgb_decode(v: NDArray) -> NDArray[np.float64]:
    """IEC 61966-2-1 inverse transfer function, [0, 1] -> linear."""
    v = np.asarray(v, dtype=np.float64)
    return np.where(v <= 0.04045, v / 12.92, ((v + 0.055) / 1.055) ** 2.4)


def contained_path(scene_file: Path, rel: str) -> Path:
    """Resolve an asset path; raise ValueError unless it stays inside the scene's folder.

    Rejects absolute paths, ``..`` components and symlinks that point outside.
    """
    if not rel or Path(rel).is_absolute() or ".." in Path(rel).parts:
        raise ValueError(f"must be a relative path inside the scene's folder, got {rel!r}")
    base = scene_file.resolve().parent
    p = (base / rel).resolve()
    if base != p and base not in p.parents:
        raise ValueError(f"{rel!r} resolves outside the scene's folder (symlink?)")
    return p


PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
#: Channels per PNG color type (PNG specification, section 11.2.2 "IHDR Image header").
PNG_CHANNELS = {0: 1, 2: 3, 3: 1, 4: 2, 6: 4}


def png_header(data: bytes, name: str) -> tuple[int, int, int, int]:
    """(width, height, bit depth, channels) from a PNG's IHDR chunk, before any decoding
    (PNG specification 11.2.2: the first chunk, 4-byte big-endian width and height, then
    bit depth and color type). Raises ValueError for anything that is not a PNG."""
    import struct

    if not data.startswith(PNG_SIGNATURE):
        raise ValueError(f"{name} is not a readable image (textures must be PNG files; the PNG signature "
                         "is missing)")
    if len(data) < 33 or data[12:16] != b"IHDR":
        raise ValueError(f"{name} is not a readable image (PNG without an IHDR header chunk)")
    w, h, depth, ctype = struct.unpack(">IIBB", data[16:26])
    if ctype not in PNG_CHANNELS or depth not in (1, 2, 4, 8, 16) or w < 1 or h < 1:
        raise ValueError(f"{name} is not a readable image (PNG header: {w}x{h}, bit depth {depth}, "
                         f"color type {ctype})")
    return w, h, depth, PNG_CHANNELS[ctype]


def read_image(path: Path, srgb: bool = True, max_texels: int | None = None) -> NDArray[np.float64]:
    """Read an 8- or 16-bit PNG (gray, RGB or RGBA) as linear float RGB, row 0 at the top.

    Only a regular file of at most ``files.MAX_TEXTURE_FILE_BYTES`` is read, and its size
    once decoded is taken from the header first: sides above ``MAX_TEXTURE_SIDE`` or more
    than ``max_texels`` texels are refused before decoding."""
    import imageio.v3 as iio

    from conformance.scene.files import MAX_TEXTURE_FILE_BYTES, read_regular

    data = read_regular(path, MAX_TEXTURE_FILE_BYTES, "texture")
    if not data:
        raise ValueError(f"{path.name} is empty (0 bytes)")
    w, h, _depth, _ch = png_header(data, path.name)
    if max(w, h) > MAX_TEXTURE_SIDE:
        raise ValueError(f"{path.name}: sides must be in [1, {MAX_TEXTURE_SIDE}], got {w}x{h} (from the PNG header)")
    if max_texels is not None and w * h > max_texels:
        raise ValueError(f"{path.name}: {w}x{h} = {w * h:,} texels (from the PNG header) exceeds the scene's "
                         f"texel budget, {max_texels:,} texels left (docs/SCENE_FORMAT.md, \"Limits and budgets\")")
    try:
        img = np.asarray(iio.imread(data, extension=".png"))
    except MemoryError:
        raise
    except Exception as e:  # noqa: BLE001 - any decoder failure is a corrupt file
        raise ValueError(f"{path.name} is not a readable image ({type(e).__name__}: {e})") from None
    if img.ndim == 2:
        img = np.repeat(img[..., None], 3, axis=2)
    if img.ndim != 3 or img.shape[2] not in (2, 3, 4) or img.shape[:2] != (h, w):
        raise ValueError(f"{path.name}: expected a {w}x{h} image as its header says, got shape {img.shape}")
    if img.shape[2] == 2:  # gray + alpha
        img = np.repeat(img[..., :1], 3, axis=2)
    scale = 65535.0 if img.dtype == np.uint16 else 255.0
    v = img[..., :3].astype(np.float64) / scale
    return srgb_decode(v) if srgb else v


def ao_lookups(width: int, height: int, checks: int) -> int:
    """Bilinear lookups :func:`ao_bumps` makes: 16 directions x ``floor(2 width / checks)``
    steps of half a texel up to ``width / checks`` texels, per texel."""
    return width * height * 16 * int(np.floor((width / checks) / 0.5))


def environment_texels(kind: str, size: int) -> int:
    """Texels :func:`environment` builds, intermediates included (the sphere map samples a
    4 size x 2 size latitude-longitude image)."""
    return {"cube_faces": 6 * size * size, "sky_latlong": 2 * size * size}.get(kind, 9 * size * size)


def height_bumps(width: int, height: int, checks: int) -> NDArray[np.float64]:
    """A height field of ``checks`` x ``checks`` round bumps in [0, 1] (gray):
    ``h = sin^2(pi k u) sin^2(pi k v)`` at texel centers."""
    y, x = np.mgrid[0:height, 0:width]
    u, v = (x + 0.5) / width, (height - 1 - y + 0.5) / height
    h = np.sin(np.pi * checks * u) ** 2 * np.sin(np.pi * checks * v) ** 2
    return np.repeat(h[..., None], 3, axis=2)


def normal_bumps(width: int, height: int, checks: int, strength: float = 4.0) -> NDArray[np.float64]:
    """The tangent-space normal map of :func:`height_bumps` (scaled by ``strength`` per uv
    unit / (k pi)), encoded ``rgb = (n + 1) / 2`` (OpenGL convention, +y up the texture)."""
    y, x = np.mgrid[0:height, 0:width]
    u, v = (x + 0.5) / width, (height - 1 - y + 0.5) / height
    k = np.pi * checks
    dhdu = strength / k * 2 * k * np.sin(k * u) * np.cos(k * u) * np.sin(k * v) ** 2
    dhdv = strength / k * 2 * k * np.sin(k * v) * np.cos(k * v) * np.sin(k * u) ** 2
    n = np.stack([-dhdu, -dhdv, np.ones_like(u)], axis=-1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    return (n + 1.0) / 2.0


def ao_bumps(width: int, height: int, checks: int, relief: float) -> NDArray[np.float64]:
    """Precomputed ambient occlusion of the :func:`height_bumps` field with peaks ``relief``
    texels high, by oracle.surface.ambient_occlusion_heightfield."""
    from oracle.surface import ambient_occlusion_heightfield

    h = height_bumps(width, height, checks)[..., 0] * relief
    ao = ambient_occlusion_heightfield(h, texel_size=1.0, n_directions=16, max_distance=width / checks)
    return np.repeat(ao[..., None], 3, axis=2)


def cube_faces(size: int) -> NDArray[np.float64]:
    """Six distinct faces (GL order +x, -x, +y, -y, +z, -z), each a tinted 4 x 4 grid, so a
    wrong face or a flipped face coordinate shows."""
    tints = np.array([[0.9, 0.2, 0.2], [0.2, 0.8, 0.8], [0.3, 0.9, 0.2], [0.8, 0.3, 0.8],
                      [0.25, 0.35, 0.95], [0.95, 0.85, 0.2]])
    y, x = np.mgrid[0:size, 0:size]
    grid = ((x * 4 // size + y * 4 // size) % 2)[..., None] * 0.5 + 0.5
    ramp = ((x + 0.5) / size)[..., None] * 0.3  # s increases: brighter to the right
    return np.stack([t * grid * 0.7 + ramp for t in tints])


def sky_latlong(width: int, height: int) -> NDArray[np.float64]:
    """A latitude-longitude environment: blue-to-white sky above, brown ground below,
    vertical stripes every 30 degrees of azimuth (so rotation errors show)."""
    y, x = np.mgrid[0:height, 0:width]
    v = 1 - (y + 0.5) / height
    u = (x + 0.5) / width
    sky = np.stack([0.4 + 0.6 * v, 0.6 + 0.4 * v, np.ones_like(v)], -1)
    ground = np.broadcast_to(np.array([0.35, 0.25, 0.15]), sky.shape)
    img = np.where((v > 0.5)[..., None], sky, ground).copy()
    img[(np.floor(u * 12) % 2 == 0) & (np.abs(v - 0.5) < 0.1)] *= 0.3
    return img


def sphere_map(size: int) -> NDArray[np.float64]:
    """A GL sphere map of :func:`sky_latlong` (each texel the environment in its direction)."""
    from oracle.envmap import latlong_lookup, sphere_map_direction

    y, x = np.mgrid[0:size, 0:size]
    s, t = (x + 0.5) / size, (size - 1 - y + 0.5) / size
    inside = (2 * s - 1) ** 2 + (2 * t - 1) ** 2 < 1.0
    img = np.zeros((size, size, 3))
    d = sphere_map_direction(s[inside], t[inside])
    img[inside] = latlong_lookup(sky_latlong(4 * size, 2 * size), d)
    return img


def environment(kind: str, size: int) -> tuple[str, NDArray[np.float64]]:
    """(environment-map kind, image) of a procedural environment, computed once per
    content (conformance/scene/cache.py)."""
    mapped = {"cube_faces": "cube", "sky_latlong": "latlong"}.get(kind, "sphere")
    return mapped, cache.cached(kind, (size,), lambda: _environment(kind, size)[1])


def _environment(kind: str, size: int) -> tuple[str, NDArray[np.float64]]:
    if kind == "cube_faces":
        return "cube", cube_faces(size)
    if kind == "sky_latlong":
        return "latlong", sky_latlong(2 * size, size)
    return "sphere", sphere_map(size)
