"""Scene files: TOML -> :class:`oracle.scene.Scene`, with validation and clear errors.

Every field is declared once in ``SCHEMA`` below (type, range, default); the README's
"Scene format" section is the same table in prose. Unknown fields are errors with a
did-you-mean. Angles are degrees in files, radians in the oracle. Scene files are data:
loading one never executes code.
"""

from __future__ import annotations

import difflib
import hashlib
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from conformance.scene import budgets, cache, files, textures, validate
from oracle import primitives
from oracle import scene as osc
from oracle.limits import RADIANCE_MAX, FieldError
from oracle.transform import compose, rodrigues, rotate_x, rotate_y, rotate_z, scale, translate

SCENES_DIR = Path(__file__).parent.parent / "scenes"


#: Coordinates (mesh positions, eye, target, light positions, translations) are within
#: +-COORD_MAX: squared distances stay far inside float64 and positions inside float32.
COORD_MAX = 1e12


class SceneError(ValueError):
    """A scene file is malformed; the message names the file, the field and the range."""


# --------------------------------------------------------------------------- schema
@dataclass(frozen=True)
class F:
    """One field: ``kind`` in str, bool, int, float, vec3, color (float or vec3), list[str],
    matrix (list of equal-length number lists), table, tables (array of tables), dict
    (table of tables)."""

    kind: str
    default: Any = None
    required: bool = False
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    choices: tuple[str, ...] | None = None
    sub: dict[str, F] | None = None
    doc: str = ""


_OP = {
    "translate": F("vec3", None, lo=-COORD_MAX, hi=COORD_MAX),
    "scale": F("color", None, lo=0.0, lo_open=True),
    "rotate_x_deg": F("float", None),
    "rotate_y_deg": F("float", None),
    "rotate_z_deg": F("float", None),
    "axis": F("vec3", None, lo=-COORD_MAX, hi=COORD_MAX),
    "angle_deg": F("float", None),
}

_TRANSFORM = {
    "ops": F("tables", [], sub=_OP, doc="explicit sequence, first listed acts first (seed: right to left)"),
    "translate": F("vec3", [0.0, 0.0, 0.0], lo=-COORD_MAX, hi=COORD_MAX, doc="translation, applied last"),
    "rotate_deg": F("vec3", [0.0, 0.0, 0.0], doc="Euler angles R_x R_y R_z, degrees"),
    "axis": F("vec3", None, lo=-COORD_MAX, hi=COORD_MAX, doc="Rodrigues rotation axis (with angle_deg)"),
    "angle_deg": F("float", 0.0, doc="Rodrigues rotation angle, degrees"),
    "scale": F("color", 1.0, lo=0.0, lo_open=True, doc="uniform or per-axis scale, applied first"),
}

_MESH = {
    "name": F("str", required=True),
    "material": F("str", required=True, doc="a key of [materials]"),
    "primitive": F("str", required=True,
                   choices=("triangles", "icosphere", "cube", "quad", "grid", "implicit", "file")),
    "file": F("str", None, doc="file: an OBJ, PLY, STL or glTF mesh beside the scene (read with trimesh)"),
    "segments": F("int", 32, lo=1, hi=1024, doc="grid: quads per side"),
    "displace": F("str", None, doc="a height texture (red channel) moving vertices along normals"),
    "displace_scale": F("float", 0.1, lo=-100.0, hi=100.0),
    "implicit": F("str", None, doc="implicit: an expression over oracle.implicit (conformance/scene/implicit_expr.py)"),
    "bounds": F("matrix", None, doc="implicit: [[xmin, ymin, zmin], [xmax, ymax, zmax]] meshed by marching cubes"),
    "resolution": F("int", 64, lo=4, hi=256, doc="implicit: grid points per axis"),
    "positions": F("matrix", doc="triangles: (N, 3) vertex positions"),
    "indices": F("matrix", doc="triangles: (M, 3) counterclockwise vertex indices"),
    "colors": F("matrix", doc="(N, 3) per-vertex linear RGB"),
    "normals": F("matrix", doc="(N, 3) per-vertex normals"),
    "uvs": F("matrix", doc="(N, 2) per-vertex texture coordinates, (0, 0) = bottom-left"),
    "uv_scale": F("vec3", [1.0, 1.0, 1.0], lo=-COORD_MAX, hi=COORD_MAX,
                  doc="multiplies u and v (tiling; third entry unused)"),
    "subdivisions": F("int", 3, lo=0, hi=7, doc="icosphere subdivisions"),
    "radius": F("float", 1.0, lo=0.0, lo_open=True, doc="icosphere radius"),
    "size": F("float", 1.0, lo=0.0, lo_open=True, doc="cube edge length"),
    "width": F("float", 2.0, lo=0.0, lo_open=True, doc="quad width"),
    "height": F("float", 2.0, lo=0.0, lo_open=True, doc="quad height"),
    "transform": F("table", {}, sub=_TRANSFORM),
}

_TEXTURE = {
    "procedural": F("str", None, choices=textures.PROCEDURAL, doc="a generated pattern"),
    "file": F("str", None, doc="a PNG beside the scene file (inside its folder)"),
    "size": F("vec3", None, doc="unused"),
    "width": F("int", 64, lo=1, hi=textures.MAX_TEXTURE_SIDE, doc="procedural width"),
    "height": F("int", 64, lo=1, hi=textures.MAX_TEXTURE_SIDE, doc="procedural height"),
    "checks": F("int", 8, lo=1, hi=4096, doc="checker squares / stripes per side"),
    "color0": F("color", 1.0, lo=0.0, hi=RADIANCE_MAX),
    "color1": F("color", 0.0, lo=0.0, hi=RADIANCE_MAX),
    "srgb": F("bool", True, doc="file textures: decode sRGB to linear"),
    "relief": F("float", 1.0, lo=0.0, hi=1000.0, doc="ao_bumps: bump height in texels"),
    "min_filter": F("str", "linear_mipmap_linear", choices=osc.MIN_FILTERS),
    "mag_filter": F("str", "linear", choices=osc.MAG_FILTERS),
    "wrap": F("str", "repeat", choices=osc.WRAPS),
    "max_anisotropy": F("float", 16.0, lo=1.0, hi=64.0),
    "lod_bias": F("float", 0.0, lo=-16.0, hi=16.0),
}
del _TEXTURE["size"]

_MATERIAL = {
    "type": F("str", "blinn_phong", choices=("unlit", "vertex_color", "blinn_phong")),
    "texture": F("str", None, doc="a key of [textures]: its color multiplies kd (or color, unlit)"),
    "bump": F("str", None, doc="a texture used as a height field (red channel): bump mapping"),
    "bump_scale": F("float", 1.0, lo=-1000.0, hi=1000.0, doc="c1 = c2 of the seed's dp/du, dp/dv"),
    "normal_map": F("str", None, doc="a tangent-space normal-map texture"),
    "environment": F("str", None, doc="a key of [environments]: adds reflectivity x env(reflect(-v, n))"),
    "reflectivity": F("color", 1.0, lo=0.0, hi=RADIANCE_MAX),
    "solid": F("str", None, choices=osc.SOLID_TEXTURES, doc="a 3-D procedural texture as kd"),
    "solid_scale": F("float", 1.0, lo=0.0, lo_open=True),
    "solid_color0": F("color", [0.9, 0.9, 0.85], lo=0.0, hi=RADIANCE_MAX),
    "solid_color1": F("color", [0.25, 0.2, 0.2], lo=0.0, hi=RADIANCE_MAX),
    "ao": F("str", None, doc="an ambient-occlusion texture (red channel) scaling k_a I_a"),
    "color": F("color", 1.0, lo=0.0, hi=RADIANCE_MAX, doc="unlit color"),
    "ka": F("color", 0.1, lo=0.0, hi=RADIANCE_MAX, doc="ambient coefficient"),
    "kd": F("color", 0.7, lo=0.0, hi=RADIANCE_MAX, doc="diffuse coefficient"),
    "ks": F("color", 0.5, lo=0.0, hi=RADIANCE_MAX, doc="specular coefficient"),
    "shininess": F("float", 32.0, lo=0.0, hi=10000.0, doc="Blinn-Phong exponent p"),
    "shading": F("str", "phong", choices=("flat", "gouraud", "phong")),
    "specular_gate": F("bool", False, doc="zero specular where n.l <= 0 (OpenGL)"),
}

_SHADOW = {
    "method": F("str", "map", choices=("map", "ray")),
    "size": F("int", 512, lo=1, hi=8192, doc="shadow-map texels per side"),
    "constant_bias": F("float", 0.0, lo=-1.0, hi=1.0),
    "slope_bias": F("float", 0.0, lo=-100.0, hi=100.0),
    "pcf": F("int", 1, lo=1, hi=15, doc="odd PCF kernel size"),
    "near": F("float", 0.1, lo=0.0, lo_open=True),
    "far": F("float", 50.0, lo=0.0, lo_open=True),
    "extent": F("float", 5.0, lo=0.0, lo_open=True, doc="directional: orthographic half size"),
    "center": F("vec3", [0.0, 0.0, 0.0], lo=-COORD_MAX, hi=COORD_MAX,
                doc="directional: the point the shadow camera looks at"),
    "distance": F("float", 20.0, lo=0.0, lo_open=True, doc="directional: shadow camera distance"),
}

_LIGHT = {
    "type": F("str", "point", choices=("point", "spot", "directional")),
    "position": F("vec3", None, lo=-COORD_MAX, hi=COORD_MAX, doc="point, spot"),
    "target": F("vec3", None, lo=-COORD_MAX, hi=COORD_MAX, doc="spot: where the cone points"),
    "direction": F("vec3", None, lo=-COORD_MAX, hi=COORD_MAX, doc="directional: the direction light travels"),
    "cutoff_deg": F("float", 30.0, lo=0.0, hi=90.0, lo_open=True, hi_open=True, doc="spot: cone half-angle"),
    "intensity": F("color", 1.0, lo=0.0, hi=RADIANCE_MAX, doc="I in I / r^2 (directional: irradiance)"),
    "shadow": F("table", None, sub=_SHADOW, doc="absent: the light casts no shadow"),
}

_CHECK = {
    "metric": F("str", required=True, doc="a metric of Checks and their sources"),
    "min": F("float", None),
    "max": F("float", None),
    "source": F("str", required=True, doc="where the threshold comes from"),
    "renderers": F("list[str]", ["*"], doc="renderer names, or * for all; a renderer that no check of the scene "
                   "names (a candidate) is held to pyrender's checks, or the oracle's where none names pyrender"),
}

SCHEMA: dict[str, F] = {
    "name": F("str", None,
              doc="defaults to the file name; 1-100 printable characters, no `/`, `\\`, `..`, no leading `.`"),
    "description": F("str", ""),
    "topic": F("str", required=True, doc="the seed section this scene exercises"),
    "requires": F("list[str]", [], doc="capabilities a renderer needs to draw the scene (see Capabilities)"),
    "tags": F("list[str]", [], doc="labels for --tag / --skip-tag: the pipeline stage, topics, and quick "
              "(renders in under a second on every built-in renderer)"),
    "reference": F("str", "none", choices=("none", "lanczos3", "gaussian"),
                   doc="also store a band-limited reference (64 spp, filtered) for aliasing metrics"),
    "ambient": F("color", 0.0, lo=0.0, hi=RADIANCE_MAX, doc="ambient intensity I_a"),
    "background": F("color", 0.0, lo=0.0, hi=RADIANCE_MAX, doc="linear RGB of empty pixels"),
    "image": F("table", required=True, sub={
        "width": F("int", required=True, lo=1, hi=osc.MAX_IMAGE_SIDE),
        "height": F("int", required=True, lo=1, hi=osc.MAX_IMAGE_SIDE),
        "samples": F("str", "point", doc="point, msaaN (N = 1, 2, 4, 8, 16) or ssaaK"),
        "subpixel_bits": F("int", 8, lo=1, hi=16),
    }),
    "camera": F("table", required=True, sub={
        "type": F("str", "perspective", choices=("perspective", "orthographic")),
        "eye": F("vec3", required=True, lo=-COORD_MAX, hi=COORD_MAX),
        "target": F("vec3", required=True, lo=-COORD_MAX, hi=COORD_MAX),
        "up": F("vec3", [0.0, 1.0, 0.0], lo=-COORD_MAX, hi=COORD_MAX),
        "fov_y_deg": F("float", 45.0, lo=0.0, hi=180.0, lo_open=True, hi_open=True),
        "near": F("float", 0.1, lo=0.0, lo_open=True),
        "far": F("float", 100.0, lo=0.0, lo_open=True),
        "ortho_height": F("float", 2.0, lo=0.0, lo_open=True),
    }),
    "textures": F("dict", {}, sub=_TEXTURE),
    "environments": F("dict", {}, sub={
        "procedural": F("str", required=True, choices=textures.ENVIRONMENTS),
        "size": F("int", 64, lo=2, hi=2048),
        "filter": F("str", "linear", choices=("nearest", "linear")),
    }),
    "materials": F("dict", required=True, sub=_MATERIAL),
    "meshes": F("tables", required=True, sub=_MESH),
    "lights": F("tables", [], sub=_LIGHT),
    "checks": F("tables", [], sub=_CHECK),
    "catches": F("list[str]", [], doc="pipeline variants the scene must fail, `slot:name` or `slot:name:value` "
                 "(docs/PIPELINE.md); each is rendered and judged in tests/conformance/test_scene_power.py"),
}


def _range_text(f: F) -> str:
    if f.choices:
        return "one of " + ", ".join(f.choices)
    lo = "-inf" if f.lo is None else f"{f.lo:g}"
    hi = "inf" if f.hi is None else f"{f.hi:g}"
    return f"{'(' if f.lo_open or f.lo is None else '['}{lo}, {hi}{')' if f.hi_open or f.hi is None else ']'}"


class _Validator:
    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, path: str, msg: str) -> SceneError:
        return SceneError(f"{self.source}: field '{path}': {msg}")

    def number(self, v: Any, path: str, f: F, integer: bool = False) -> float:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or (integer and not isinstance(v, int)):
            want = "an integer" if integer else "a number"
            raise self.fail(path, f"expected {want}, got {type(v).__name__} {v!r}")
        if not math.isfinite(v):
            raise self.fail(path, f"must be finite, got {v!r}")
        bad = (f.lo is not None and (v < f.lo or (f.lo_open and v == f.lo))) or (
            f.hi is not None and (v > f.hi or (f.hi_open and v == f.hi)))
        if bad:
            raise self.fail(path, f"must be in {_range_text(f)}, got {v!r}")
        return v

    def value(self, v: Any, path: str, f: F) -> Any:
        k = f.kind
        if k == "str":
            if not isinstance(v, str):
                raise self.fail(path, f"expected a string, got {type(v).__name__}")
            if f.choices and v not in f.choices:
                raise self.fail(path, f"must be {_range_text(f)}, got {v!r}{self.suggest(v, f.choices)}")
            return v
        if k == "bool":
            if not isinstance(v, bool):
                raise self.fail(path, f"expected true or false, got {v!r}")
            return v
        if k in ("int", "float"):
            return self.number(v, path, f, integer=(k == "int"))
        if k in ("vec3", "color"):
            if k == "color" and isinstance(v, (int, float)) and not isinstance(v, bool):
                return [self.number(v, path, f)] * 3
            if not isinstance(v, list) or len(v) != 3:
                alt = " or one number" if k == "color" else ""
                raise self.fail(path, f"expected a list of 3 numbers{alt}, got {v!r}")
            return [self.number(x, f"{path}[{i}]", f) for i, x in enumerate(v)]
        if k == "list[str]":
            if not isinstance(v, list) or not all(isinstance(x, str) for x in v):
                raise self.fail(path, f"expected a list of strings, got {v!r}")
            return v
        if k == "matrix":
            if not isinstance(v, list) or not v or not all(isinstance(r, list) for r in v):
                raise self.fail(path, "expected a non-empty list of rows")
            n = len(v[0])
            for i, r in enumerate(v):
                if len(r) != n:
                    raise self.fail(f"{path}[{i}]", f"expected {n} numbers like row 0, got {len(r)}")
                for j, x in enumerate(r):
                    self.number(x, f"{path}[{i}][{j}]", F("float"))
            return v
        if k == "table":
            return self.table(v, path, f.sub or {})
        if k == "tables":
            if not isinstance(v, list):
                raise self.fail(path, "expected an array of tables ([[...]])")
            return [self.table(t, f"{path}[{i}]", f.sub or {}) for i, t in enumerate(v)]
        if k == "dict":
            if not isinstance(v, dict) or not v:
                raise self.fail(path, "expected a table of named tables")
            return {name: self.table(t, f"{path}.{name}", f.sub or {}) for name, t in v.items()}
        raise AssertionError(k)

    @staticmethod
    def suggest(key: str, options) -> str:
        close = difflib.get_close_matches(key, list(options), n=1)
        return f" (did you mean '{close[0]}'?)" if close else ""

    def table(self, t: Any, path: str, spec: dict[str, F]) -> dict[str, Any]:
        if not isinstance(t, dict):
            raise self.fail(path or "<top>", f"expected a table, got {type(t).__name__}")
        out: dict[str, Any] = {}
        for key in t:
            if key not in spec:
                where = f"{path}.{key}" if path else key
                raise self.fail(where, f"unknown field{self.suggest(key, spec)}; known: {', '.join(spec)}")
        for key, f in spec.items():
            where = f"{path}.{key}" if path else key
            if key in t:
                out[key] = self.value(t[key], where, f)
            elif f.required:
                raise self.fail(where, f"missing required field ({f.kind})")
            elif f.kind == "table" and f.default is not None:
                out[key] = self.table({}, where, f.sub or {})
            elif f.kind == "color" and f.default is not None:
                out[key] = self.value(f.default, where, f)
            else:
                out[key] = f.default
        return out


# --------------------------------------------------------------------------- loading
@dataclass(frozen=True)
class Check:
    """One threshold: ``metric`` must be >= ``min`` and/or <= ``max`` for ``renderers``."""

    metric: str
    min: float | None
    max: float | None
    source: str
    renderers: tuple[str, ...] = ("*",)

    def applies_to(self, renderer: str) -> bool:
        return "*" in self.renderers or renderer in self.renderers


@dataclass(frozen=True)
class SceneFile:
    """A loaded scene file: the oracle scene plus what the harness needs around it."""

    scene: osc.Scene
    path: Path
    topic: str
    description: str
    checks: tuple[Check, ...]
    #: Hash of what the image depends on: the parsed scene without checks, topic,
    #: description, requires, tags and catches, plus the bytes of asset files. Editing a threshold
    #: does not make a golden stale; editing geometry or an asset does.
    sha256: str = ""
    raw: dict[str, Any] = field(default_factory=dict)
    #: The pipeline variants (``slot:name[:value]``) the scene exists to catch: each must fail it.
    catches: tuple[str, ...] = ()

    @property
    def name(self) -> str:
        return self.scene.name

    @property
    def requires(self) -> tuple[str, ...]:
        return self.scene.requires

    @property
    def tags(self) -> tuple[str, ...]:
        return tuple(self.raw.get("tags") or ())

    #: Whose checks a renderer that no check names is held to, in order of preference:
    #: the suite's GL rasterizer first (a candidate is judged as a rasterizer; its bars
    #: are float32-GPU tolerances and the GL spec's texture-LOD band), else the oracle.
    STAND_INS = ("pyrender", "oracle")

    def judged_as(self, renderer: str) -> str:
        """The name whose checks ``renderer`` is held to: itself when a check names it, else
        the first of :attr:`STAND_INS` that a check names (else itself: ``*`` checks only).
        Without this a candidate would meet only the ``*`` checks, and on a scene whose
        checks all name renderers it would pass whatever it drew."""
        named = {r for c in self.checks for r in c.renderers} - {"*"}
        if renderer in named:
            return renderer
        return next((r for r in self.STAND_INS if r in named), renderer)

    def checks_for(self, renderer: str) -> list[Check]:
        """The checks that judge ``renderer`` (see :meth:`judged_as`)."""
        who = self.judged_as(renderer)
        return [c for c in self.checks if c.applies_to(who)]


def _op_matrix(op: dict[str, Any], v: _Validator, path: str) -> np.ndarray:
    given = [k for k, x in op.items() if x is not None]
    if given == ["axis", "angle_deg"] or given == ["angle_deg", "axis"]:
        return rodrigues(op["axis"], math.radians(op["angle_deg"]))
    if len(given) != 1 or given[0] in ("axis", "angle_deg"):
        raise v.fail(path, "each op needs exactly one of translate, scale, rotate_x_deg, rotate_y_deg, "
                           f"rotate_z_deg, or axis with angle_deg; got {', '.join(given) or 'nothing'}")
    k = given[0]
    if k == "translate":
        return translate(*op[k])
    if k == "scale":
        return scale(*op[k])
    return {"rotate_x_deg": rotate_x, "rotate_y_deg": rotate_y, "rotate_z_deg": rotate_z}[k](math.radians(op[k]))


def _light(lt: dict[str, Any], v: _Validator, path: str):
    need = {"point": ("position",), "spot": ("position", "target"), "directional": ("direction",)}[lt["type"]]
    for k in need:
        if lt[k] is None:
            raise v.fail(f"{path}.{k}", f"required for a {lt['type']} light")
    shadow = None
    if lt["shadow"] is not None:
        s = lt["shadow"]
        try:
            shadow = osc.Shadow(**s)
        except ValueError as e:
            raise v.fail(f"{path}.shadow", str(e)) from None
    try:
        if lt["type"] == "point":
            return osc.PointLight(lt["position"], lt["intensity"], shadow)
        if lt["type"] == "spot":
            return osc.SpotLight(lt["position"], lt["target"], lt["intensity"], math.radians(lt["cutoff_deg"]), shadow)
        return osc.DirectionalLight(lt["direction"], lt["intensity"], shadow)
    except ValueError as e:
        raise v.fail(path, str(e)) from None


def _implicit_mesh(m: dict[str, Any], v: _Validator, path: str):
    from conformance.scene.implicit_expr import ExprError, parse
    from oracle.implicit import marching_cubes

    if m["implicit"] is None or m["bounds"] is None:
        raise v.fail(path, "primitive = 'implicit' needs implicit (an expression) and bounds")
    stats: dict[str, int] = {}
    try:
        field_fn = parse(m["implicit"], stats)
    except ExprError as e:
        raise v.fail(f"{path}.implicit", str(e)) from None
    too_much = validate.implicit_problem(m["resolution"], stats["nodes"], stats["depth"])
    if too_much:
        raise v.fail(f"{path}.resolution", too_much)
    b = np.array(m["bounds"], dtype=np.float64)
    if b.shape != (2, 3) or np.any(b[1] <= b[0]) or np.any(np.abs(b) > COORD_MAX):
        raise v.fail(f"{path}.bounds",
                     f"expected [[xmin, ymin, zmin], [xmax, ymax, zmax]] with min < max, within +-1e12, "
                     f"got {m['bounds']}")
    try:
        pos, idx, normals = cache.cached_mesh((m["implicit"], b, np.broadcast_to(m["resolution"], 3)),
                                              lambda: marching_cubes(field_fn, b, m["resolution"]))
    except (ValueError, RuntimeError) as e:
        raise v.fail(f"{path}.implicit", f"no surface inside bounds ({e})") from None
    return pos, idx.astype(np.int64), normals


def _texture(name: str, t: dict[str, Any], v: _Validator, source: Path, texels_left: int) -> osc.Texture:
    path = f"textures.{name}"
    if (t["procedural"] is None) == (t["file"] is None):
        raise v.fail(path, "give exactly one of procedural or file")
    if t["file"] is not None:
        try:
            img = textures.read_image(textures.contained_path(source, t["file"]), t["srgb"], texels_left)
        except ValueError as e:
            raise v.fail(f"{path}.file", str(e)) from None
    else:
        img = textures.procedural(t["procedural"], t["width"], t["height"], t["checks"], t["color0"], t["color1"],
                                  t["relief"])
    return osc.Texture(name=name, image=img, min_filter=t["min_filter"], mag_filter=t["mag_filter"],
                       wrap=t["wrap"], max_anisotropy=t["max_anisotropy"], lod_bias=t["lod_bias"])


def _transform(t: dict[str, Any], v: _Validator, path: str) -> np.ndarray:
    """``T R S`` from translate, rotation and scale, after the explicit ``ops`` sequence:
    ``M = T R S A_n ... A_1`` (seed "Composing transform": matrices apply right to left)."""
    ops = [_op_matrix(op, v, f"{path}.ops[{i}]") for i, op in enumerate(t["ops"])]
    seq = compose(*reversed(ops)) if ops else np.eye(4)
    rx, ry, rz = (math.radians(a) for a in t["rotate_deg"])
    rot = rotate_x(rx) @ rotate_y(ry) @ rotate_z(rz)
    if t["axis"] is not None:
        rot = rodrigues(t["axis"], math.radians(t["angle_deg"])) @ rot
    s = t["scale"]
    return compose(translate(*t["translate"]), rot, scale(*s), seq)


def _ref(name: str | None, table: dict, v: _Validator, path: str, what: str):
    if name is None:
        return None
    if name not in table:
        raise v.fail(path, f"no {what} named {name!r}{v.suggest(name, table)}; defined: {', '.join(table) or 'none'}")
    return table[name]


def _mesh_file(m: dict[str, Any], v: _Validator, path: str, source: Path):
    """Positions, faces, normals and uvs of a mesh file, data only (trimesh, no processing)."""
    import trimesh

    if m["file"] is None:
        raise v.fail(f"{path}.file", "required when primitive = 'file'")
    try:
        p = textures.contained_path(source, m["file"])
    except ValueError as e:
        raise v.fail(f"{path}.file", str(e)) from None
    if not p.exists():
        raise v.fail(f"{path}.file", f"{m['file']!r} does not exist next to the scene")
    try:
        data = files.read_regular(p, files.MAX_MESH_FILE_BYTES, "mesh file")
    except files.FileRefused as e:
        raise v.fail(f"{path}.file", str(e)) from None
    import io

    try:
        mesh = trimesh.load(io.BytesIO(data), file_type=p.suffix.lstrip(".").lower() or None, force="mesh",
                            process=False)
        pos = np.asarray(mesh.vertices, dtype=np.float64)
        idx = np.asarray(mesh.faces, dtype=np.int64)
    except MemoryError:
        raise
    except Exception as e:  # noqa: BLE001 - any parser failure is a bad file
        hint = "; only the file itself is read: embed a .gltf's buffers or use .glb" if p.suffix == ".gltf" else ""
        raise v.fail(f"{path}.file", f"{m['file']!r} is not a readable mesh ({type(e).__name__}: {e}){hint}") from None
    if pos.ndim != 2 or pos.shape[1:] != (3,) or not len(pos) or idx.ndim != 2 or idx.shape[1:] != (3,) or not len(idx):
        raise v.fail(f"{path}.file", f"{m['file']!r} has no triangles")
    if not np.all(np.isfinite(pos)):
        raise v.fail(f"{path}.file", f"{m['file']!r} has non-finite vertex coordinates")
    if idx.min() < 0 or idx.max() >= len(pos):
        raise v.fail(f"{path}.file", f"{m['file']!r} has face indices outside [0, {len(pos) - 1}]")
    uv = getattr(getattr(mesh, "visual", None), "uv", None)
    uvs = np.asarray(uv, dtype=np.float64) if uv is not None and len(uv) == len(pos) else None
    return pos, idx, None, uvs


def _mesh(m: dict[str, Any], materials: dict[str, osc.Material], texs: dict[str, osc.Texture], v: _Validator,
          path: str, source: Path) -> osc.Mesh:
    if m["material"] not in materials:
        raise v.fail(f"{path}.material", f"no material named {m['material']!r}"
                     f"{v.suggest(m['material'], materials)}; defined: {', '.join(materials)}")
    normals = colors = uvs = None
    prim = m["primitive"]
    if prim == "triangles":
        for k in ("positions", "indices"):
            if m[k] is None:
                raise v.fail(f"{path}.{k}", "required when primitive = 'triangles'")
        pos = np.array(m["positions"], dtype=np.float64)
        if pos.shape[1] != 3:
            raise v.fail(f"{path}.positions", f"rows must have 3 numbers, got {pos.shape[1]}")
        if np.any(np.abs(pos) > COORD_MAX):
            raise v.fail(f"{path}.positions", "coordinates must be within +-1e12 (COORD_MAX)")
        idx_raw = np.array(m["indices"], dtype=np.float64)
        if idx_raw.shape[1] != 3 or np.any(idx_raw != np.round(idx_raw)):
            raise v.fail(f"{path}.indices", "rows must be 3 integers")
        idx = idx_raw.astype(np.int64)
        if idx.min() < 0 or idx.max() >= len(pos):
            raise v.fail(f"{path}.indices", f"must be in [0, {len(pos) - 1}], got [{idx.min()}, {idx.max()}]")
    elif prim == "icosphere":
        pos, idx, normals = primitives.icosphere(m["subdivisions"], m["radius"])
    elif prim == "cube":
        pos, idx, colors = primitives.cube(m["size"])
    elif prim == "implicit":
        pos, idx, normals = _implicit_mesh(m, v, path)
    elif prim == "file":
        pos, idx, normals, uvs = _mesh_file(m, v, path, source)
    elif prim == "grid":
        pos, idx, uvs = primitives.grid(m["width"], m["height"], m["segments"])
        normals = np.tile([0.0, 0.0, 1.0], (len(pos), 1))
    else:
        pos, idx, uvs = primitives.quad(m["width"], m["height"])
    for k in ("colors", "normals"):
        if m[k] is not None:
            a = np.array(m[k], dtype=np.float64)
            if a.shape != (len(pos), 3):
                raise v.fail(f"{path}.{k}", f"expected {len(pos)} rows of 3 numbers, got {a.shape}")
            if k == "colors":
                colors = a
            else:
                with np.errstate(over="ignore"):  # 1e300 squared is inf: refused below
                    length = np.sqrt(np.sum(a * a, axis=1))
                bad = np.nonzero(~((length >= 1e-12) & (length <= COORD_MAX)))[0]
                if len(bad):
                    raise v.fail(f"{path}.normals[{bad[0]}]", f"a normal must have a length in [1e-12, 1e12] (it "
                                                              f"is normalized), got {a[bad[0]].tolist()}")
                normals = a
    if m["uvs"] is not None:
        uvs = np.array(m["uvs"], dtype=np.float64)
        if uvs.shape != (len(pos), 2):
            raise v.fail(f"{path}.uvs", f"expected {len(pos)} rows of 2 numbers, got {uvs.shape}")
        if np.any(np.abs(uvs) > COORD_MAX):
            raise v.fail(f"{path}.uvs", "texture coordinates must be within +-1e12 (COORD_MAX)")
    if m["displace"] is not None:
        # seed "displacement mapping": the same texture as bump mapping moves the vertices
        from oracle import texture as tx
        from oracle.shading import vertex_normals
        from oracle.surface import displace

        tex = _ref(m["displace"], texs, v, f"{path}.displace", "texture")
        if uvs is None or normals is None:
            raise v.fail(f"{path}.displace", "needs a primitive with uvs and normals (grid, quad)")
        h = tx.sample_bilinear(tex.image[..., 0], uvs[:, 0], uvs[:, 1], tex.wrap)
        pos = displace(pos, normals, h, m["displace_scale"])
        normals = vertex_normals(pos, idx, "area")
    if uvs is not None:
        uvs = uvs * np.array(m["uv_scale"][:2])
    try:
        return osc.Mesh(name=m["name"], positions=pos, indices=idx, material=materials[m["material"]],
                        normals=normals, colors=colors, uvs=uvs,
                        model=_transform(m["transform"], v, f"{path}.transform"))
    except ValueError as e:
        raise v.fail(path, str(e)) from None


def _whole_scene_checks(d: dict[str, Any], v: _Validator) -> int:
    """Vocabularies, SSIM's window and the budgets (validate.py); returns the texels left."""
    for fld, msg in validate.vocabulary_problems(d):
        raise v.fail(fld, msg)
    for problem in (validate.ssim_problem(d), validate.sample_problem(d)):
        if problem:
            raise v.fail(*problem)
    problems, used = validate.texture_problems(d)
    for fld, msg in problems:
        raise v.fail(fld, msg)
    return budgets.TEXEL_BUDGET - used


def parse_scene(text: str, source: str = "<string>", name: str | None = None) -> SceneFile:
    """Parse and validate scene TOML text; ``source`` names the file in error messages."""
    v = _Validator(source)
    try:
        raw = validate.read_toml(text)
    except ValueError as e:
        raise SceneError(f"{source}: {e}") from None
    if not raw:
        raise SceneError(f"{source}: the file is empty (a scene needs topic, image, camera, materials, meshes)")
    d = v.table(raw, "", SCHEMA)
    name = d["name"] or name or Path(source).stem
    bad_name = validate.name_problem(name)
    if bad_name:
        raise v.fail("name", bad_name + ("" if d["name"] else " (from the file name)"))
    texels_left = _whole_scene_checks(d, v)
    cam = d["camera"]
    if cam["far"] <= cam["near"]:
        raise v.fail("camera.far", f"must be greater than camera.near = {cam['near']:g}, got {cam['far']:g}")
    try:
        camera = osc.Camera(eye=cam["eye"], target=cam["target"], up=cam["up"], kind=cam["type"],
                            fov_y=math.radians(cam["fov_y_deg"]), near=cam["near"], far=cam["far"],
                            ortho_height=cam["ortho_height"])
    except ValueError as e:
        raise v.fail("camera", str(e)) from None
    texs = {}
    for tname, t in d["textures"].items():
        texs[tname] = _texture(tname, t, v, Path(source), texels_left)
        if t["file"] is not None:
            texels_left -= texs[tname].image.shape[0] * texs[tname].image.shape[1]
    envs = {}
    for ename, e in d["environments"].items():
        kind, img = textures.environment(e["procedural"], e["size"])
        envs[ename] = osc.EnvironmentMap(ename, kind, img, e["filter"])
    materials = {}
    for mname, m in d["materials"].items():
        refs = {k: _ref(m[k], texs, v, f"materials.{mname}.{k}", "texture")
                for k in ("texture", "bump", "normal_map", "ao")}
        refs["environment"] = _ref(m["environment"], envs, v, f"materials.{mname}.environment", "environment")
        try:
            materials[mname] = osc.Material(
                kind=m["type"], color=m["color"], ka=m["ka"], kd=m["kd"], ks=m["ks"], shininess=m["shininess"],
                shading=m["shading"], specular_gate=m["specular_gate"], bump_scale=m["bump_scale"],
                reflectivity=m["reflectivity"], solid=m["solid"], solid_scale=m["solid_scale"],
                solid_colors=[m["solid_color0"], m["solid_color1"]], **refs)
        except ValueError as e:
            raise v.fail(f"materials.{mname}", str(e)) from None
    if not d["meshes"]:
        raise v.fail("meshes", "at least one mesh is required")
    meshes = tuple(_mesh(m, materials, texs, v, f"meshes[{i}]", Path(source)) for i, m in enumerate(d["meshes"]))
    lights = tuple(_light(lt, v, f"lights[{i}]") for i, lt in enumerate(d["lights"]))
    img = d["image"]
    if "(" in str(img["samples"]):  # explicit positions are what a renderer declares, not a scene
        raise v.fail("image.samples", f"must be point, analytic, msaaN or ssaaK, got {img['samples']!r} "
                     "(a renderer's own sample positions are declared by the renderer: docs/CANDIDATES.md)")
    try:
        scene = osc.Scene(name=name, width=img["width"], height=img["height"], camera=camera,
                          meshes=meshes, lights=lights, ambient=d["ambient"], background=d["background"],
                          samples=img["samples"], subpixel_bits=img["subpixel_bits"],
                          requires=tuple(d["requires"]))
    except FieldError as e:
        raise v.fail(validate.field_in_file(e.field, d), e.reason) from None
    except ValueError as e:
        raise v.fail("image", str(e)) from None
    checks = []
    for i, c in enumerate(d["checks"]):
        if c["min"] is None and c["max"] is None:
            raise v.fail(f"checks[{i}]", "needs min or max")
        checks.append(Check(c["metric"], c["min"], c["max"], c["source"], tuple(c["renderers"])))
    return SceneFile(scene=scene, path=Path(source), topic=d["topic"], description=d["description"],
                     checks=tuple(checks), sha256=_render_hash(d, Path(source)), raw=d,
                     catches=tuple(d["catches"]))


def _render_hash(d: dict[str, Any], source: Path) -> str:
    import json

    keep = {k: val for k, val in d.items()
            if k not in ("checks", "topic", "description", "requires", "tags", "catches")}
    h = hashlib.sha256(json.dumps(keep, sort_keys=True, default=str).encode())
    for t in [*d["textures"].values(), *d["meshes"]]:
        if t.get("file"):
            limit = files.MAX_TEXTURE_FILE_BYTES if "srgb" in t else files.MAX_MESH_FILE_BYTES
            h.update(files.read_regular(textures.contained_path(source, t["file"]), limit))
    return h.hexdigest()


def scene_names() -> list[str]:
    """Names of the canonical scenes shipped in ``conformance/scenes``."""
    return sorted(p.stem for p in SCENES_DIR.glob("*.toml"))


def load_scene(name_or_path: str | Path) -> SceneFile:
    """Load a canonical scene by name, or any scene file by path (a regular file of at most
    ``files.MAX_SCENE_BYTES``; FIFOs, devices and directories are refused unopened)."""
    p = Path(name_or_path)
    if p.suffix != ".toml":
        bad = validate.name_problem(str(name_or_path))
        p = SCENES_DIR / f"{name_or_path}.toml"
        if bad or not p.exists():
            raise SceneError(f"unknown scene {str(name_or_path)!r}"
                             f"{_Validator.suggest(str(name_or_path), scene_names())}; "
                             f"known: {', '.join(scene_names())}")
    try:
        data = files.read_regular(p, files.MAX_SCENE_BYTES, "scene file")
    except files.FileRefused as e:
        raise SceneError(f"{p}: {e}") from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        raise SceneError(f"{p}: not a UTF-8 text file (binary data?)") from None
    return parse_scene(text, source=str(p), name=p.stem)


def select_scenes(patterns: list[str] | None) -> list[SceneFile]:
    """Scenes matching names, globs (fnmatch) or .toml paths; all canonical scenes if None.

    Two different files that define the same scene name are an error naming both (one
    would silently replace the other's results and golden); the same file twice is one."""
    import fnmatch

    if not patterns:
        out = [load_scene(n) for n in scene_names()]
    else:
        out = []
        names = scene_names()
        for pat in patterns:
            bad = validate.pattern_problem(pat)
            if bad:
                raise SceneError(bad)
            if pat.endswith(".toml"):
                out.append(load_scene(pat))
                continue
            hits = [n for n in names if fnmatch.fnmatchcase(n, pat)]
            if not hits:
                raise SceneError(f"--scene {pat!r} matches no scene{_Validator.suggest(pat, names)}; "
                                 f"known: {', '.join(names)}")
            out.extend(load_scene(n) for n in hits)
    seen: dict[str, SceneFile] = {}
    uniq = []
    for s in out:
        first = seen.get(s.name)
        if first is None:
            seen[s.name] = s
            uniq.append(s)
        elif first.path.resolve() != s.path.resolve():
            raise SceneError(f"two scene files define the scene name {s.name!r}: {first.path} and {s.path} "
                             "(give one of them another name = \"...\")")
    return uniq


def schema_markdown() -> str:
    """The scene format reference table, generated from ``SCHEMA`` (docs/SCENE_FORMAT.md
    embeds it; a test keeps the two equal)."""
    rows: list[tuple[str, str, str, str]] = []

    def walk(spec: dict[str, F], prefix: str) -> None:
        for k, f in spec.items():
            name = f"{prefix}{k}"
            if f.kind in ("table", "tables", "dict") and f.sub:
                label = {"table": f"[{name}]", "tables": f"[[{name}]]", "dict": f"[{name}.NAME]"}[f.kind]
                rows.append((label, f.kind, "required" if f.required else "optional", f.doc))
                walk(f.sub, f"{label} ")
                continue
            rng = _range_text(f) if (f.choices or f.lo is not None or f.hi is not None) else ""
            dflt = "required" if f.required else ("" if f.default is None else f"default `{f.default!r}`")
            rows.append((name, f.kind, "; ".join(x for x in (rng, dflt) if x), f.doc))

    walk(SCHEMA, "")
    return "| field | type | range / default | meaning |\n|---|---|---|---|\n" + "".join(
        f"| `{a}` | {b} | {c} | {d} |\n" for a, b, c, d in rows)


if __name__ == "__main__":  # python -m conformance.scene > the table in docs/SCENE_FORMAT.md
    print(schema_markdown(), end="")
