"""What a renderer declares about itself: raster conventions and precision.

A renderer class may set ``conventions`` (a dict), and a command-protocol program may put
a ``"conventions"`` object in its ``--capabilities`` handshake. The keys (docs/CANDIDATES.md
explains each with examples for GL, Vulkan and D3D-style renderers):

``origin``
    ``"top-left"`` (default): the renderer rasterizes in image coordinates, row 0 at the
    top, as the Frame stores them (D3D, Vulkan, Metal). ``"bottom-left"``: it rasterizes
    in OpenGL window coordinates (OpenGL 4.6 section 14.6, y up, memory row 0 at the
    bottom), so its fill rule and sample pattern, stated for its own rows, are mirrored in
    y in the image; the suite mirrors the reference accordingly. The Frame it returns is
    row 0 at the top either way.
``sample_positions``
    ``"standard"`` (default: the Vulkan 1.3 / D3D11 standard sample locations, Vulkan 1.3
    section 28.4, in the renderer's own origin convention), or a dict from sample count
    (1, 2, 4, 8, 16) to a list of that many ``[x, y]`` positions in ``[0, 1)^2`` of the
    pixel, measured from the pixel's corner at the renderer's origin (upper-left for
    ``top-left``, lower-left for ``bottom-left``, as GL's ``GL_SAMPLE_POSITION`` reports them).
``color_format``
    The render target's format: ``"float32"`` (default), ``"float16"``, ``"unorm8"`` or
    ``"srgb8"`` (8-bit sRGB-encoded storage, linear blending).
``vertex_precision``
    The arithmetic of the vertex transform and the viewport mapping: ``"float32"``
    (default, GPU-like) or ``"float64"``.
``subpixel_bits``
    Fractional bits of the fixed-point window coordinates vertices are snapped to before
    coverage is decided (OpenGL 4.6 section 14.6; default 8, D3D11 3.4.2's value).

:func:`parse` validates a declaration and fills the defaults; anything unknown raises
:class:`ConventionsError` (a usage error: ``conformance run`` exits 2 naming the key and
the accepted values).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from oracle.raster import custom_samples, parse_samples, standard_locations
from oracle.scene import Camera, Frame, Scene

ORIGINS = ("top-left", "bottom-left")
COLOR_FORMATS = ("float32", "float16", "unorm8", "srgb8")
VERTEX_PRECISIONS = ("float32", "float64")
SAMPLE_COUNTS = (1, 2, 4, 8, 16)
KEYS = ("origin", "sample_positions", "color_format", "vertex_precision", "subpixel_bits")
SUBPIXEL_RANGE = (1, 16)


class ConventionsError(ValueError):
    """A renderer's declared conventions are malformed (a usage error: exit status 2)."""


@dataclass(frozen=True)
class Conventions:
    """A validated declaration (see the module docstring for each field).

    ``sample_positions`` maps a sample count to its positions, each ``(x, y)`` in the
    renderer's own origin convention; counts not in it use the standard locations.
    ``declared`` lists the keys the renderer actually set.
    """

    origin: str = "top-left"
    sample_positions: dict[int, tuple[tuple[float, float], ...]] = field(default_factory=dict)
    color_format: str = "float32"
    vertex_precision: str = "float32"
    subpixel_bits: int = 8
    declared: tuple[str, ...] = ()

    def positions(self, n: int) -> tuple[tuple[float, float], ...]:
        """The ``n`` sample positions of the renderer, in its own origin convention."""
        if n in self.sample_positions:
            return self.sample_positions[n]
        return tuple(tuple(p) for p in standard_locations(n))

    def standard_positions(self, n: int) -> bool:
        """Whether the renderer's ``n``-sample pattern is the standard one."""
        return self.positions(n) == tuple(tuple(p) for p in standard_locations(n))

    def to_json(self) -> dict[str, Any]:
        """The declaration with defaults filled, as plain JSON (for run.json and the report)."""
        sp: Any = "standard" if not self.sample_positions else {
            str(n): [list(p) for p in pos] for n, pos in sorted(self.sample_positions.items())}
        return {"origin": self.origin, "sample_positions": sp, "color_format": self.color_format,
                "vertex_precision": self.vertex_precision, "subpixel_bits": self.subpixel_bits,
                "declared": list(self.declared)}

    def describe(self) -> str:
        """One line for the report: ``origin bottom-left, sample positions standard, ...``."""
        return describe_json(self.to_json())


DEFAULT = Conventions()


def describe_json(d: dict[str, Any]) -> str:
    """One line from :meth:`Conventions.to_json`'s record (as run.json keeps it)."""
    sp = d.get("sample_positions")
    sp = "standard" if sp == "standard" else "declared for " + ", ".join(f"{k} samples" for k in (sp or {}))
    declared = d.get("declared") or []
    src = "declared: " + ", ".join(declared) if declared else "defaults, nothing declared"
    return (f"origin {d.get('origin')}, sample positions {sp}, color {d.get('color_format')}, vertices "
            f"{d.get('vertex_precision')}, {d.get('subpixel_bits')} subpixel bits ({src})")


def key(conv: Conventions) -> str:
    """A hashable identity of a declaration (its JSON without the list of declared keys,
    plus whether subpixel bits were declared: that alone changes the reference)."""
    import json

    d = conv.to_json()
    d["declared"] = "subpixel_bits" in conv.declared
    return json.dumps(d, sort_keys=True)


def _choice(who: str, key: str, value: Any, accepted: tuple[str, ...]) -> str:
    if not isinstance(value, str) or value not in accepted:
        raise ConventionsError(f"{who}: conventions.{key} = {value!r} is not accepted; use one of "
                               + ", ".join(repr(a) for a in accepted))
    return value


def _positions(who: str, value: Any) -> dict[int, tuple[tuple[float, float], ...]]:
    key = "conventions.sample_positions"
    if value == "standard":
        return {}
    if not isinstance(value, dict):
        raise ConventionsError(f"{who}: {key} = {value!r} is not accepted; use 'standard' or an object "
                               "from sample count (1, 2, 4, 8, 16) to a list of [x, y] positions in [0, 1)")
    out: dict[int, tuple[tuple[float, float], ...]] = {}
    for k, pos in value.items():
        try:
            n = int(k)
        except (TypeError, ValueError):
            n = -1
        if isinstance(k, bool) or n not in SAMPLE_COUNTS or str(k).strip() != str(n):
            raise ConventionsError(f"{who}: {key}: sample count {k!r} is not accepted; use one of "
                                   + ", ".join(str(c) for c in SAMPLE_COUNTS))
        if not isinstance(pos, (list, tuple)) or len(pos) != n:
            raise ConventionsError(f"{who}: {key}[{k}]: expected a list of {n} [x, y] positions, got {pos!r}")
        pts = []
        for i, p in enumerate(pos):
            ok = isinstance(p, (list, tuple)) and len(p) == 2 and all(
                isinstance(c, (int, float)) and not isinstance(c, bool) and math.isfinite(c) and 0 <= c < 1
                for c in p)
            if not ok:
                raise ConventionsError(f"{who}: {key}[{k}][{i}] = {p!r}: expected [x, y] with 0 <= x, y < 1")
            pts.append((float(p[0]), float(p[1])))
        out[n] = tuple(pts)
    return out


def parse(raw: Any, who: str = "renderer") -> Conventions:
    """Validate a declaration (a dict, or None for the defaults) into :class:`Conventions`.

    ``who`` names the renderer in messages. Raises :class:`ConventionsError` naming the
    key and the accepted values for an unknown key, a value out of range, or sample
    positions the declared subpixel grid cannot hold (OpenGL 4.6 section 14.6: sample
    locations lie on the subpixel grid).
    """
    if raw is None:
        return DEFAULT
    if not isinstance(raw, dict):
        raise ConventionsError(f"{who}: conventions must be an object with keys {', '.join(KEYS)}; got {raw!r}")
    unknown = [k for k in raw if k not in KEYS]
    if unknown:
        raise ConventionsError(f"{who}: unknown conventions key {unknown[0]!r}; accepted keys: {', '.join(KEYS)}")
    kw: dict[str, Any] = {}
    if "origin" in raw:
        kw["origin"] = _choice(who, "origin", raw["origin"], ORIGINS)
    if "color_format" in raw:
        kw["color_format"] = _choice(who, "color_format", raw["color_format"], COLOR_FORMATS)
    if "vertex_precision" in raw:
        kw["vertex_precision"] = _choice(who, "vertex_precision", raw["vertex_precision"], VERTEX_PRECISIONS)
    if "subpixel_bits" in raw:
        b = raw["subpixel_bits"]
        lo, hi = SUBPIXEL_RANGE
        if isinstance(b, bool) or not isinstance(b, int) or not lo <= b <= hi:
            raise ConventionsError(f"{who}: conventions.subpixel_bits = {b!r} is not accepted; "
                                   f"use an integer in {lo}..{hi}")
        kw["subpixel_bits"] = b
    if "sample_positions" in raw:
        kw["sample_positions"] = _positions(who, raw["sample_positions"])
    c = Conventions(**kw, declared=tuple(k for k in KEYS if k in raw))
    one = 1 << c.subpixel_bits
    for n in SAMPLE_COUNTS:
        for x, y in c.positions(n) if n in c.sample_positions else ():
            if x * one != int(x * one) or y * one != int(y * one):
                raise ConventionsError(f"{who}: conventions.sample_positions[{n}]: ({x:g}, {y:g}) is not on the "
                                       f"grid of {c.subpixel_bits} subpixel bits (multiples of 1/{one})")
    return c


def of_renderer(renderer: Any, who: str | None = None) -> Conventions:
    """The validated conventions a renderer object (or class) declares (``conventions``)."""
    name = who or str(getattr(renderer, "name", type(renderer).__name__))
    return parse(getattr(renderer, "conventions", None), name)


# --------------------------------------------------------------------------- the reference
@dataclass(frozen=True)
class MirroredCamera(Camera):
    """A camera whose projection is followed by ``y_ndc -> -y_ndc``: the image upside down.

    The oracle rasterizes in image terms (top-left rule, sample positions measured from
    the pixel's upper-left corner). Rendering the upside-down image and flipping its rows
    back gives the image a rasterizer in OpenGL window coordinates makes: the same rule
    and pattern stated for rows counted from the bottom, so mirrored in y. World-space
    shading (lights, normals, textures, environment lookups) does not see the flip.
    """

    def projection(self, aspect: float) -> NDArray:
        return np.diag([1.0, -1.0, 1.0, 1.0]) @ super().projection(aspect)


def reference_scene(scene: Scene, conv: Conventions) -> tuple[Scene, bool, list[str]]:
    """The scene the oracle renders as the reference for a renderer with these conventions:
    ``(scene, mirrored, what changed)``; the scene itself (and ``[]``) for the defaults.

    ``origin = "bottom-left"``: a :class:`MirroredCamera` (flip the frame's rows back,
    :func:`unmirror`). Declared sample positions other than the standard ones become the
    explicit pattern ``msaaN(x y, ...)`` (:func:`oracle.raster.custom_samples`); on the
    mirrored render the renderer's own (x, y) are image terms, so they are used as given
    either way. A declared ``subpixel_bits`` replaces the scene's.
    """
    kind, n = parse_samples(scene.samples)
    notes: list[str] = []
    kw: dict[str, Any] = {}
    mirrored = conv.origin == "bottom-left" and kind != "analytic"
    if mirrored:
        fields = {f.name: getattr(scene.camera, f.name) for f in dataclasses.fields(Camera)}
        kw["camera"] = MirroredCamera(**fields)
        notes.append("origin bottom-left: fill rule and sample pattern mirrored in y")
    if kind == "msaa" and not conv.standard_positions(n):
        kw["samples"] = custom_samples(conv.positions(n))
        notes.append(f"the declared {n} sample positions")
    if "subpixel_bits" in conv.declared and conv.subpixel_bits != scene.subpixel_bits:
        kw["subpixel_bits"] = conv.subpixel_bits
        notes.append(f"{conv.subpixel_bits} subpixel bits")
    return (dataclasses.replace(scene, **kw) if kw else scene), mirrored, notes


def unmirror(frame: Frame) -> Frame:
    """Rows of a :class:`MirroredCamera` render flipped back to the scene's orientation;
    the ``duv`` AOV's y derivatives (columns 2 and 3: du/dy, dv/dy) change sign."""
    aovs = {}
    for k, v in frame.aovs.items():
        v = np.asarray(v)[::-1].copy()
        if k == "duv" and v.ndim == 3 and v.shape[-1] == 4:
            v[..., 2:] = -v[..., 2:]
        aovs[k] = v
    depth = None if frame.depth is None else np.asarray(frame.depth)[::-1].copy()
    return Frame(color=np.asarray(frame.color)[::-1].copy(), depth=depth, aovs=aovs,
                 passes=[*frame.passes, "mirrored_y"], work=dict(frame.work))


def render_reference(scene: Scene, conv: Conventions) -> tuple[Frame | None, list[str]]:
    """A live oracle render of :func:`reference_scene`, in the scene's orientation, and what
    it changed; ``(None, [])`` when the conventions leave the reference as it is."""
    from oracle.pipeline import render

    ref_scene, mirrored, notes = reference_scene(scene, conv)
    if not notes:
        return None, []
    frame = render(ref_scene)
    return (unmirror(frame) if mirrored else frame), notes


__all__ = ["COLOR_FORMATS", "DEFAULT", "KEYS", "ORIGINS", "VERTEX_PRECISIONS", "Conventions", "ConventionsError",
           "MirroredCamera", "of_renderer", "parse", "reference_scene", "render_reference", "unmirror"]
