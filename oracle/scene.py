"""The scene data model: plain dataclasses of arrays, and the Frame a renderer returns.

No file I/O here (``conformance.scene`` reads TOML into these). Angles in radians,
colors linear RGB, positions in world units. Constructors validate what they hold and
raise ``ValueError`` naming the field and the accepted range.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from oracle import camera as cam
from oracle.raster import parse_samples

Array = NDArray[np.float64]

MAX_IMAGE_SIDE = 8192


def _arr(x: Any, shape: tuple[int, ...], name: str, dtype=np.float64) -> NDArray:
    a = np.asarray(x, dtype=dtype)
    if a.shape != shape and not (len(shape) == 2 and shape[0] == -1 and a.ndim == 2
                                 and a.shape[1] == shape[1]):
        raise ValueError(f"{name}: expected shape {shape}, got {a.shape}")
    if a.dtype.kind == "f" and not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: values must be finite (no NaN or Inf)")
    return a


@dataclass(frozen=True)
class Camera:
    """A pinhole (perspective) or orthographic camera, seed "View / Camera transformation".

    ``eye``, ``target``, ``up`` in world space; ``fov_y`` radians in (0, pi); ``near`` and
    ``far`` positive distances with near < far; ``ortho_height`` the full height of the
    orthographic view volume (top - bottom).
    """

    eye: Array
    target: Array
    up: Array
    kind: str = "perspective"
    fov_y: float = math.radians(45.0)
    near: float = 0.1
    far: float = 100.0
    ortho_height: float = 2.0

    def __post_init__(self) -> None:
        for k in ("eye", "target", "up"):
            object.__setattr__(self, k, _arr(getattr(self, k), (3,), f"camera.{k}"))
        if self.kind not in ("perspective", "orthographic"):
            raise ValueError(f"camera.kind: expected 'perspective' or 'orthographic', got {self.kind!r}")
        if not (0.0 < self.near < self.far < math.inf):
            raise ValueError(f"camera: need 0 < near < far, got near={self.near}, far={self.far}")
        if self.kind == "perspective" and not (0.0 < self.fov_y < math.pi):
            raise ValueError(f"camera.fov_y: must be in (0, 180) degrees, got {math.degrees(self.fov_y):g}")
        if self.kind == "orthographic" and not (self.ortho_height > 0):
            raise ValueError(f"camera.ortho_height: must be > 0, got {self.ortho_height}")
        self.view()  # raises for a zero gaze or up parallel to gaze

    def view(self) -> Array:
        """``M_view`` (seed): :func:`oracle.camera.look_at`."""
        return cam.look_at(self.eye, self.target, self.up)

    def projection(self, aspect: float) -> Array:
        """``M_proj``: :func:`oracle.camera.perspective`, or the seed's ``M_ortho``."""
        if self.kind == "perspective":
            return cam.perspective(self.fov_y, aspect, self.near, self.far)
        t = self.ortho_height / 2.0
        r = t * aspect
        return cam.orthographic(-r, r, -t, t, -self.near, -self.far)


MIN_FILTERS = ("nearest", "linear", "nearest_mipmap_nearest", "linear_mipmap_nearest",
               "nearest_mipmap_linear", "linear_mipmap_linear", "anisotropic", "ewa")
MAG_FILTERS = ("nearest", "linear", "bicubic")
WRAPS = ("repeat", "clamp_to_edge", "mirrored_repeat", "clamp_to_border")


@dataclass(frozen=True)
class Texture:
    """An image texture and how it is sampled (seed "Texture mapping"; GL 4.6 section 8.14).

    ``image``: (H, W, 3) linear RGB, row 0 at the top; uv (0, 0) is the bottom-left.
    ``min_filter``: the GL names (``linear_mipmap_linear`` is trilinear), ``anisotropic``
    (EXT_texture_filter_anisotropic over trilinear probes, up to ``max_anisotropy``) or
    ``ewa`` (Heckbert, as pbrt-v4). ``mag_filter``: nearest, linear (bilinear) or bicubic.
    """

    name: str
    image: Array
    min_filter: str = "linear_mipmap_linear"
    mag_filter: str = "linear"
    wrap: str = "repeat"
    max_anisotropy: float = 16.0
    lod_bias: float = 0.0

    def __post_init__(self) -> None:
        img = np.asarray(self.image, dtype=np.float64)
        if img.ndim != 3 or img.shape[2] != 3 or min(img.shape[:2]) < 1:
            raise ValueError(f"texture {self.name!r}: image must be (H, W, 3) with H, W >= 1, got {img.shape}")
        if not np.all(np.isfinite(img)):
            raise ValueError(f"texture {self.name!r}: image values must be finite")
        object.__setattr__(self, "image", img)
        for k, allowed in (("min_filter", MIN_FILTERS), ("mag_filter", MAG_FILTERS), ("wrap", WRAPS)):
            if getattr(self, k) not in allowed:
                raise ValueError(f"texture {self.name!r}: {k} must be one of {', '.join(allowed)}, "
                                 f"got {getattr(self, k)!r}")
        if not 1.0 <= self.max_anisotropy <= 64.0:
            raise ValueError(f"texture {self.name!r}: max_anisotropy must be in [1, 64], got {self.max_anisotropy}")

    @property
    def mipmapped(self) -> bool:
        """Whether minification reads a mip pyramid (everything but plain nearest/linear)."""
        return self.min_filter not in ("nearest", "linear")


@dataclass(frozen=True)
class EnvironmentMap:
    """Light from the environment, assumed at infinity (seed "Environment map").

    ``kind``: ``cube`` (``image`` (6, N, N, 3), faces in GL order +x, -x, +y, -y, +z, -z,
    GL 4.6 Table 8.19), ``latlong`` (the seed's spherical map, (H, W, 3), world
    directions) or ``sphere`` (the GL sphere map, eye-space reflection vectors, GL 2.1
    section 2.11.4). ``filter``: nearest or linear.
    """

    name: str
    kind: str
    image: Array
    filter: str = "linear"

    def __post_init__(self) -> None:
        img = np.asarray(self.image, dtype=np.float64)
        want = 4 if self.kind == "cube" else 3
        if self.kind not in ("cube", "latlong", "sphere"):
            raise ValueError(f"environment {self.name!r}: kind must be cube, latlong or sphere, got {self.kind!r}")
        if img.ndim != want or img.shape[-1] != 3 or (self.kind == "cube" and img.shape[0] != 6):
            raise ValueError(f"environment {self.name!r}: bad image shape {img.shape} for kind {self.kind}")
        if self.filter not in ("nearest", "linear"):
            raise ValueError(f"environment {self.name!r}: filter must be nearest or linear, got {self.filter!r}")
        object.__setattr__(self, "image", img)


SOLID_TEXTURES = ("marble", "wood")


@dataclass(frozen=True)
class Material:
    """Surface appearance.

    ``kind``: ``unlit`` (constant ``color``), ``vertex_color`` (interpolated per-vertex
    colors, unlit) or ``blinn_phong`` (seed's model with ``ka``, ``kd``, ``ks``, exponent
    ``shininess`` = p, at shading frequency ``shading``: flat, gouraud or phong).
    ``texture``: its color multiplies ``kd`` (seed: "texcolor ... the diffuse coefficient
    k_d in Blinn-Phong") or, for ``unlit``, ``color``.
    """

    kind: str = "blinn_phong"
    color: Array = field(default_factory=lambda: np.ones(3))
    ka: Array = field(default_factory=lambda: np.full(3, 0.1))
    kd: Array = field(default_factory=lambda: np.full(3, 0.7))
    ks: Array = field(default_factory=lambda: np.full(3, 0.5))
    shininess: float = 32.0
    shading: str = "phong"
    specular_gate: bool = False
    texture: Texture | None = None
    bump: Texture | None = None
    bump_scale: float = 1.0
    normal_map: Texture | None = None
    environment: EnvironmentMap | None = None
    reflectivity: Array = field(default_factory=lambda: np.ones(3))
    solid: str | None = None
    solid_scale: float = 1.0
    solid_colors: Array = field(default_factory=lambda: np.array([[0.9, 0.9, 0.85], [0.25, 0.2, 0.2]]))
    ao: Texture | None = None

    @property
    def needs_normals(self) -> bool:
        """Per-fragment normals: lighting (unless flat) or an environment lookup."""
        return (self.kind == "blinn_phong" and self.shading != "flat") or self.environment is not None

    @property
    def needs_uvs(self) -> bool:
        return any(t is not None for t in (self.texture, self.bump, self.normal_map, self.ao))

    def __post_init__(self) -> None:
        if self.kind not in ("unlit", "vertex_color", "blinn_phong"):
            raise ValueError(f"material.kind: expected unlit, vertex_color or blinn_phong, got {self.kind!r}")
        for k in ("color", "ka", "kd", "ks"):
            a = np.broadcast_to(np.asarray(getattr(self, k), dtype=np.float64), (3,)).copy()
            if not np.all(np.isfinite(a)) or np.any(a < 0):
                raise ValueError(f"material.{k}: expected 3 finite values >= 0, got {a.tolist()}")
            object.__setattr__(self, k, a)
        if not (np.isfinite(self.shininess) and self.shininess >= 0):
            raise ValueError(f"material.shininess: expected a finite value >= 0, got {self.shininess}")
        if self.shading not in ("flat", "gouraud", "phong"):
            raise ValueError(f"material.shading: expected flat, gouraud or phong, got {self.shading!r}")
        if self.texture is not None and self.kind == "blinn_phong" and self.shading == "gouraud":
            raise ValueError("material: a texture is k_d per sample, which Gouraud shading (colors per vertex) "
                             "cannot carry; use phong or flat shading")
        if self.texture is not None and self.kind == "vertex_color":
            raise ValueError("material: vertex_color materials take no texture")
        object.__setattr__(self, "reflectivity", np.broadcast_to(
            np.asarray(self.reflectivity, dtype=np.float64), (3,)).copy())
        object.__setattr__(self, "solid_colors", np.asarray(self.solid_colors, dtype=np.float64).reshape(2, 3))
        detail = [k for k in ("bump", "normal_map", "solid", "ao") if getattr(self, k) is not None]
        if detail and not (self.kind == "blinn_phong" and self.shading == "phong"):
            raise ValueError(f"material: {', '.join(detail)} need blinn_phong with phong shading (per-pixel)")
        if self.bump is not None and self.normal_map is not None:
            raise ValueError("material: use bump or normal_map, not both")
        if self.solid is not None and self.solid not in SOLID_TEXTURES:
            raise ValueError(f"material.solid: must be one of {', '.join(SOLID_TEXTURES)}, got {self.solid!r}")


@dataclass(frozen=True)
class Mesh:
    """A triangle mesh: ``positions`` (N, 3), ``indices`` (M, 3) counterclockwise faces,
    optional per-vertex ``normals`` (N, 3) and ``colors`` (N, 3), a ``model`` matrix."""

    name: str
    positions: Array
    indices: NDArray[np.int64]
    material: Material = field(default_factory=Material)
    normals: Array | None = None
    colors: Array | None = None
    model: Array = field(default_factory=lambda: np.eye(4))
    uvs: Array | None = None

    def __post_init__(self) -> None:
        p = _arr(self.positions, (-1, 3), f"mesh {self.name!r}: positions")
        if len(p) == 0:
            raise ValueError(f"mesh {self.name!r}: positions must not be empty")
        idx = np.asarray(self.indices)
        if idx.ndim != 2 or idx.shape[1] != 3 or idx.dtype.kind not in "iu":
            raise ValueError(f"mesh {self.name!r}: indices must be integer (M, 3), got {idx.shape} {idx.dtype}")
        if idx.size and (idx.min() < 0 or idx.max() >= len(p)):
            raise ValueError(
                f"mesh {self.name!r}: indices must be in [0, {len(p) - 1}], "
                f"got [{idx.min()}, {idx.max()}]"
            )
        object.__setattr__(self, "positions", p)
        object.__setattr__(self, "indices", idx.astype(np.int64))
        for k in ("normals", "colors"):
            v = getattr(self, k)
            if v is not None:
                object.__setattr__(self, k, _arr(v, (len(p), 3), f"mesh {self.name!r}: {k}"))
        if self.uvs is not None:
            object.__setattr__(self, "uvs", _arr(self.uvs, (len(p), 2), f"mesh {self.name!r}: uvs"))
        if self.material.needs_uvs and self.uvs is None:
            raise ValueError(f"mesh {self.name!r}: a textured material needs per-vertex uvs")
        object.__setattr__(self, "model", _arr(self.model, (4, 4), f"mesh {self.name!r}: model"))
        if self.material.kind == "vertex_color" and self.colors is None:
            raise ValueError(f"mesh {self.name!r}: material vertex_color needs per-vertex colors")


@dataclass(frozen=True)
class Shadow:
    """How a light casts shadows (seed "Shadow mapping").

    ``method``: ``map`` (the seed's two passes: a depth image from the light, then a
    depth comparison per visible point, visible iff ``d_light <= map + bias`` with
    ``bias = constant_bias + slope_bias * m``, GL 4.6 eq. 14.13; ``pcf`` x ``pcf``
    percentage-closer filtering) or ``ray`` (exact ray-traced visibility, the truth the
    map is measured against). ``size``: shadow-map texels per side. Directional lights
    look at ``center`` from ``distance`` away through an orthographic frustum of half
    size ``extent``; spot lights use their cone. ``near``/``far``: the light's depth range.
    """

    method: str = "map"
    size: int = 512
    constant_bias: float = 0.0
    slope_bias: float = 0.0
    pcf: int = 1
    near: float = 0.1
    far: float = 50.0
    extent: float = 5.0
    center: Array = field(default_factory=lambda: np.zeros(3))
    distance: float = 20.0

    def __post_init__(self) -> None:
        if self.method not in ("map", "ray"):
            raise ValueError(f"shadow.method: expected 'map' or 'ray', got {self.method!r}")
        if not 1 <= self.size <= 8192:
            raise ValueError(f"shadow.size: must be in [1, 8192], got {self.size}")
        if not (self.pcf >= 1 and self.pcf % 2 == 1):
            raise ValueError(f"shadow.pcf: must be an odd kernel size >= 1, got {self.pcf}")
        if not 0 < self.near < self.far:
            raise ValueError(f"shadow: need 0 < near < far, got {self.near}, {self.far}")
        if not (self.extent > 0 and self.distance > 0):
            raise ValueError("shadow: extent and distance must be > 0")
        object.__setattr__(self, "center", _arr(self.center, (3,), "shadow.center"))


def _intensity(x, name: str) -> Array:
    i = np.broadcast_to(np.asarray(x, dtype=np.float64), (3,)).copy()
    if not np.all(np.isfinite(i)) or np.any(i < 0):
        raise ValueError(f"{name}: expected 3 finite values >= 0, got {i.tolist()}")
    return i


@dataclass(frozen=True)
class PointLight:
    """A point light at ``position`` with RGB ``intensity`` I (seed: energy I / r^2).

    ``shadow``: only ``method = "ray"`` (a point light's shadow map would need a cube map).
    """

    position: Array
    intensity: Array
    shadow: Shadow | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "position", _arr(self.position, (3,), "light.position"))
        object.__setattr__(self, "intensity", _intensity(self.intensity, "light.intensity"))
        if self.shadow is not None and self.shadow.method != "ray":
            raise ValueError("light: a point light's shadows must be method 'ray' (use a spot light for a map)")


@dataclass(frozen=True)
class SpotLight:
    """A point light limited to a cone: ``position``, aimed at ``target``, half-angle
    ``cutoff`` (radians, in (0, pi/2)); hard edge (OpenGL 2.1 spot with exponent 0)."""

    position: Array
    target: Array
    intensity: Array
    cutoff: float = 0.5
    shadow: Shadow | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "position", _arr(self.position, (3,), "light.position"))
        object.__setattr__(self, "target", _arr(self.target, (3,), "light.target"))
        object.__setattr__(self, "intensity", _intensity(self.intensity, "light.intensity"))
        if np.linalg.norm(self.target - self.position) < 1e-12:
            raise ValueError("light.target: must differ from light.position")
        if not 0.0 < self.cutoff < np.pi / 2:
            raise ValueError(f"light.cutoff: must be in (0, 90) degrees, got {np.degrees(self.cutoff):g}")

    @property
    def axis(self) -> Array:
        d = self.target - self.position
        return d / np.linalg.norm(d)


@dataclass(frozen=True)
class DirectionalLight:
    """A light at infinity travelling along ``direction``: ``l = -direction`` everywhere and
    no falloff (the seed's I / r^2 with the light's irradiance in place of I / r^2)."""

    direction: Array
    intensity: Array
    shadow: Shadow | None = None

    def __post_init__(self) -> None:
        d = _arr(self.direction, (3,), "light.direction")
        n = np.linalg.norm(d)
        if n < 1e-12:
            raise ValueError("light.direction: must have nonzero length")
        object.__setattr__(self, "direction", d / n)
        object.__setattr__(self, "intensity", _intensity(self.intensity, "light.intensity"))


Light = PointLight | SpotLight | DirectionalLight


@dataclass(frozen=True)
class Scene:
    """Everything a renderer needs to draw one image.

    ``samples``: ``point``, ``msaaN`` or ``ssaaK`` (see :mod:`oracle.raster`);
    ``ambient``: the ambient intensity I_a; ``background``: linear RGB of empty pixels.
    """

    name: str
    width: int
    height: int
    camera: Camera
    meshes: tuple[Mesh, ...]
    lights: tuple[Light, ...] = ()
    ambient: Array = field(default_factory=lambda: np.zeros(3))
    background: Array = field(default_factory=lambda: np.zeros(3))
    samples: str = "point"
    subpixel_bits: int = 8
    requires: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        for k in ("width", "height"):
            v = getattr(self, k)
            if not isinstance(v, (int, np.integer)) or not 1 <= v <= MAX_IMAGE_SIDE:
                raise ValueError(f"scene {self.name!r}: {k} must be an integer in [1, {MAX_IMAGE_SIDE}], got {v!r}")
        parse_samples(self.samples)
        if not 1 <= self.subpixel_bits <= 16:
            raise ValueError(f"scene {self.name!r}: subpixel_bits must be in [1, 16], got {self.subpixel_bits}")
        for k in ("ambient", "background"):
            object.__setattr__(self, k, np.broadcast_to(
                _arr(np.broadcast_to(np.asarray(getattr(self, k), dtype=np.float64), (3,)), (3,), k),
                (3,)).copy())
        object.__setattr__(self, "meshes", tuple(self.meshes))
        object.__setattr__(self, "lights", tuple(self.lights))
        self.check_finite()

    def check_finite(self) -> None:
        """Raise :class:`oracle.limits.FieldError` unless the oracle's output for this scene is
        finite: projection, vertex coordinates and radiance bounds (:mod:`oracle.limits`)."""
        from oracle import limits

        limits.check_camera(self.camera, self.aspect)
        for j, light in enumerate(self.lights):
            kind = "spot" if hasattr(light, "target") else "directional" if hasattr(light, "direction") else "point"
            limits.check_shadow(light.shadow, kind, f"lights[{j}]", 2.0 * getattr(light, "cutoff", 0.5))
        limits.check_radiance(self, limits.check_geometry(self))

    @property
    def aspect(self) -> float:
        return self.width / self.height


@dataclass
class Frame:
    """What a renderer returns.

    ``color``: (H, W, 3) float32 linear RGB, row 0 at the top; ``depth``: (H, W) float32
    linear eye depth (distance along -z), ``inf`` where nothing was drawn, or None;
    ``aovs``: optional extra images (``mask`` coverage fraction, ``normal``, ...);
    ``passes``: the pipeline passes the renderer built, in order; ``work``: what each pass
    cost in units of work (samples tested, evaluations shaded, texels built, rays traced),
    so the cost of a feature can be shown without timing it.
    """

    color: NDArray[np.float32]
    depth: NDArray[np.float32] | None = None
    aovs: dict[str, NDArray] = field(default_factory=dict)
    passes: list[str] = field(default_factory=list)
    work: dict[str, int] = field(default_factory=dict)
