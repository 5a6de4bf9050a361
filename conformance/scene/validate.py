"""Whole-scene checks of a parsed scene file, beyond each field's own type and range.

* **Nesting**: :func:`toml_nesting` measures the deepest ``[`` / ``{`` nesting of TOML
  text (outside strings and comments) before it is parsed; tomllib is recursive, and a
  file nested a few thousand deep would raise RecursionError inside it.
* **Names**: a scene name becomes a golden file name and a frames folder: it can never
  hold a path separator or ``..`` (:func:`name_problem`).
* **Vocabularies**: ``requires`` against ``conformance.renderers.base.CAPABILITIES``,
  check metrics against ``conformance.judging.metrics.CHECK_METRICS``, with a did-you-mean,
  and ``catches`` against the variants of :mod:`oracle.pipeline.variants`.
* **Budgets** (:mod:`conformance.scene.budgets`): samples, texels, procedural texture
  cost and implicit-surface evaluation cost, checked before anything is generated.
"""

from __future__ import annotations

import difflib
import re
from collections.abc import Iterable
from typing import Any

from conformance.scene import budgets, textures

#: The schema needs at most 3 levels (a matrix in an array of tables); 32 leaves room.
MAX_TOML_NESTING = 32

#: Longest scene name (it names a golden file and a frames folder).
MAX_NAME = 100

_TOML_TOKENS = re.compile(r'#[^\n]*|"""(?:\\.|[^\\])*?"""|\'\'\'.*?\'\'\'|"(?:\\.|[^"\\\n])*"|\'[^\'\n]*\'|[\[\]{}]',
                          re.S)


def toml_nesting(text: str, limit: int = MAX_TOML_NESTING) -> int:
    """The deepest bracket nesting of TOML text, counted up to ``limit + 1`` (strings and
    comments skipped; table headers ``[a]`` and ``[[a]]`` count like arrays)."""
    if text.count("[") + text.count("{") <= limit:
        return 0
    depth = best = 0
    for m in _TOML_TOKENS.finditer(text):
        t = m.group()
        if t in ("[", "{"):
            depth += 1
            if depth > best:
                best = depth
                if best > limit:
                    return best
        elif t in ("]", "}"):
            depth = max(0, depth - 1)
    return best


def read_toml(text: str) -> dict[str, Any]:
    """Parse TOML text after checking its nesting; ValueError with the reason otherwise
    (tomllib's RecursionError never escapes)."""
    import sys

    if sys.version_info >= (3, 11):
        import tomllib
    else:  # pragma: no cover
        import tomli as tomllib

    depth = toml_nesting(text)
    if depth > MAX_TOML_NESTING:
        raise ValueError(f"arrays or inline tables nested more than {MAX_TOML_NESTING} deep (accepted: "
                         f"1-{MAX_TOML_NESTING}; the scene format needs at most 3)")
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ValueError(f"not valid TOML: {e}") from None
    except RecursionError:
        raise ValueError("nested too deeply for the TOML parser") from None


def field_in_file(field: str, d: dict[str, Any]) -> str:
    """An oracle FieldError's field as the scene file names it (a mesh's material by name)."""
    m = re.fullmatch(r"meshes\[(\d+)\]\.material\.(\w+)", field)
    if m:
        return f"materials.{d['meshes'][int(m.group(1))]['material']}.{m.group(2)}"
    return field


def pattern_problem(pat: str) -> str:
    """Why a ``--scene`` pattern is refused ("" if it is not): a name or glob cannot hold a
    path separator or ``..`` (a path to a file ends in ``.toml``)."""
    if pat.endswith(".toml") or not any(x in pat for x in ("/", "\\", "..", "\0")):
        return ""
    return (f"--scene {pat!r}: a scene name or glob must not contain '/', '\\' or '..' (names are letters, "
            "digits, '_', '-', '.'; give a path ending in .toml for a file)")


def suggest(key: str, options: Iterable[str]) -> str:
    """A did-you-mean for ``key`` among ``options`` ("" when none is close)."""
    close = difflib.get_close_matches(key, list(options), n=1)
    return f" (did you mean '{close[0]}'?)" if close else ""


def name_problem(name: str) -> str:
    """Why ``name`` cannot be a scene name ("" when it can): it names the golden file and
    the frames folder, so it holds no path separator, no ``..``, no control character, does
    not start with ``.`` and has 1 to :data:`MAX_NAME` characters."""
    if (0 < len(name) <= MAX_NAME and not name.startswith(".") and ".." not in name
            and not any(c in name for c in "/\\") and all(c.isprintable() for c in name)):
        return ""
    return (f"a scene name must have 1-{MAX_NAME} printable characters without '/', '\\' or '..' and not "
            f"start with '.' (it names the golden file and the frames folder), got {name!r}")


def vocabulary_problems(d: dict[str, Any]) -> list[tuple[str, str]]:
    """(field, message) for each unknown capability in ``requires`` and unknown check metric."""
    from conformance.judging.metrics import CHECK_METRICS
    from conformance.renderers.base import CAPABILITIES

    out = []
    for i, cap in enumerate(d["requires"]):
        if cap not in CAPABILITIES:
            out.append((f"requires[{i}]", f"unknown capability {cap!r}{suggest(cap, CAPABILITIES)}; known: "
                                          f"{', '.join(sorted(CAPABILITIES))}"))
    for i, c in enumerate(d["checks"]):
        if c["metric"] not in CHECK_METRICS:
            out.append((f"checks[{i}].metric", f"unknown metric {c['metric']!r}{suggest(c['metric'], CHECK_METRICS)}; "
                                               f"known: {', '.join(CHECK_METRICS)}"))
    for i, entry in enumerate(d.get("catches", [])):
        msg = catches_problem(entry)
        if msg:
            out.append((f"catches[{i}]", msg))
    return out


def catches_problem(entry: str) -> str:
    """Why a ``catches`` entry names no pipeline variant ("" when it does): it must be
    ``slot:name`` or ``slot:name:value``, a choice :class:`oracle.pipeline.variants.Variants`
    accepts (docs/PIPELINE.md lists them); the textbook is not a bug."""
    from oracle.pipeline import Variants, registry

    slot, sep, choice = entry.partition(":")
    if not sep or not choice:
        return (f"expected 'slot:name' or 'slot:name:value' (a variant of docs/PIPELINE.md), got {entry!r}; "
                f"slots: {', '.join(registry())}")
    if slot not in registry():
        return f"unknown variant slot {slot!r}{suggest(slot, list(registry()))}; slots: {', '.join(registry())}"
    try:
        if not Variants({slot: choice}):
            return f"{entry!r} is the textbook variant, which every scene passes"
    except ValueError as e:
        return str(e)
    return ""


def ssim_problem(d: dict[str, Any]) -> tuple[str, str] | None:
    """A check on SSIM for an image SSIM cannot score (a side below its 7 px window)."""
    from conformance.judging.metrics import SSIM_MIN_SIDE

    w, h = d["image"]["width"], d["image"]["height"]
    if min(w, h) >= SSIM_MIN_SIDE:
        return None
    for i, c in enumerate(d["checks"]):
        if c["metric"] == "ssim":
            return (f"checks[{i}].metric", f"SSIM needs images of at least {SSIM_MIN_SIDE} px per side (its "
                                           f"window), the image is {w}x{h}: such images are judged without SSIM; "
                                           "check max_abs or color_p99_abs instead")
    return None


def sample_problem(d: dict[str, Any]) -> tuple[str, str] | None:
    """width x height x samples per pixel (x 64 with a band-limited reference) over budget."""
    from oracle.raster import parse_samples

    img = d["image"]
    try:
        _, n_s = parse_samples(img["samples"])
    except ValueError:
        return None  # the scene constructor reports the bad name
    per_px = max(n_s, 64 if d["reference"] != "none" else 1)
    total = img["width"] * img["height"] * per_px
    what = (f"width x height x samples = {img['width']} x {img['height']} x {per_px}"
            + (" (the band-limited reference takes 64 per pixel)" if per_px > n_s else ""))
    if total > budgets.SAMPLE_BUDGET:
        return "image", budgets.over(what, total, budgets.SAMPLE_BUDGET,
                                     f"{budgets.BYTES_PER_SAMPLE} bytes per sample, {budgets.MEMORY_BASIS}",
                                     "lower the resolution or the samples")
    maps = [(i, lt["shadow"]["size"]) for i, lt in enumerate(d["lights"])
            if lt["shadow"] is not None and lt["shadow"]["method"] == "map"]
    need = total * budgets.BYTES_PER_SAMPLE + sum(s * s for _, s in maps) * budgets.BYTES_PER_SHADOW_TEXEL
    if need <= budgets.WORKER_MEMORY_BYTES:
        return None
    sizes = " + ".join(f"{s}^2" for _, s in maps)
    return f"lights[{maps[-1][0]}].shadow.size", budgets.over(
        f"render memory: {total:,} samples x {budgets.BYTES_PER_SAMPLE} B + shadow maps {sizes} texels x "
        f"{budgets.BYTES_PER_SHADOW_TEXEL} B (bytes)", need, budgets.WORKER_MEMORY_BYTES, budgets.MEMORY_BASIS,
        "make the shadow maps or the image smaller")


def texture_problems(d: dict[str, Any]) -> tuple[list[tuple[str, str]], int]:
    """Budget problems of procedural textures and environments, and the texels they use
    (over the texel budget, the largest of them is named)."""
    out, sizes = [], {}
    for name, t in d["textures"].items():
        if t["procedural"] is None:
            continue
        sizes[f"textures.{name}"] = t["width"] * t["height"]
        if t["procedural"] == "ao_bumps":
            n = textures.ao_lookups(t["width"], t["height"], t["checks"])
            if n > budgets.AO_LOOKUP_BUDGET:
                out.append((f"textures.{name}", budgets.over(
                    "ao_bumps lookups: width x height x 16 directions x 2 width / checks steps", n,
                    budgets.AO_LOOKUP_BUDGET, budgets.TIME_BASIS, "lower width and height or raise checks")))
    for name, e in d["environments"].items():
        sizes[f"environments.{name}"] = textures.environment_texels(e["procedural"], e["size"])
    used = sum(sizes.values())
    if used > budgets.TEXEL_BUDGET:
        big = max(sizes, key=sizes.get)
        out.append((big, budgets.over(f"texels of the scene's procedural textures and environments ({big}: "
                                      f"{sizes[big]:,})", used, budgets.TEXEL_BUDGET,
                                      f"{budgets.BYTES_PER_TEXEL} bytes per texel, a quarter of "
                                      + budgets.MEMORY_BASIS.replace("derived from ", ""), "make them smaller")))
    return out, used


def implicit_problem(resolution: int, nodes: int, depth: int) -> str:
    """The evaluation and memory budgets of an implicit mesh ("" within them)."""
    n = resolution ** 3 * nodes
    if n > budgets.IMPLICIT_EVAL_BUDGET:
        return budgets.over(f"resolution^3 x expression nodes = {resolution}^3 x {nodes}", n,
                            budgets.IMPLICIT_EVAL_BUDGET, budgets.TIME_BASIS,
                            "lower resolution or simplify the expression")
    per = budgets.IMPLICIT_BYTES_PER_POINT + budgets.IMPLICIT_BYTES_PER_LEVEL * depth
    need = resolution ** 3 * per
    if need > budgets.WORKER_MEMORY_BYTES // 2:
        return budgets.over(f"meshing memory: resolution^3 x ({budgets.IMPLICIT_BYTES_PER_POINT} + "
                            f"{budgets.IMPLICIT_BYTES_PER_LEVEL} x depth {depth}) bytes = {resolution}^3 x {per}",
                            need, budgets.WORKER_MEMORY_BYTES // 2, budgets.HALF_MEMORY_BASIS,
                            "lower resolution or nest the expression less")
    return ""
