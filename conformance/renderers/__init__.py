"""Renderer adapters and how a renderer spec becomes one.

A spec is a built-in name (``oracle``, ``pyrender``, ``mitsuba``, ``pygfx``), the name of an
installed entry point in the group ``gfx_oracle.renderers``, ``package.module:Class``, or
``cmd:<command line>`` for a program speaking the command protocol
(:mod:`conformance.renderers.command`). A ``package.module:Class`` spec finds modules in
the current directory too, as ``python -m`` would.
"""

from __future__ import annotations

import importlib
import os
import sys
from importlib.metadata import entry_points

from conformance.renderers.base import Renderer, RendererUnavailable

BUILTIN = {
    "oracle": "conformance.renderers.oracle_renderer:OracleRenderer",
    "pyrender": "conformance.renderers.pyrender:PyrenderRenderer",
    "mitsuba": "conformance.renderers.mitsuba:MitsubaRenderer",
    "pygfx": "conformance.renderers.pygfx:PygfxRenderer",
}
ENTRY_POINT_GROUP = "gfx_oracle.renderers"
CMD_PREFIX = "cmd:"


class RendererSpecError(ValueError):
    """A renderer spec names nothing that can be loaded (a usage error: exit status 2)."""


def plugin_specs() -> dict[str, str]:
    """Renderers installed by other packages through the ``gfx_oracle.renderers`` group."""
    return {ep.name: ep.value for ep in entry_points(group=ENTRY_POINT_GROUP)}


def known_names() -> list[str]:
    return [*BUILTIN, *sorted(set(plugin_specs()) - set(BUILTIN))]


def resolve(spec: str) -> str:
    """Turn a spec into ``module:Class``; raises RendererSpecError for an unknown name."""
    if spec.startswith(CMD_PREFIX):
        from conformance.renderers.command import parse_command

        try:
            parse_command(spec[len(CMD_PREFIX):])
        except ValueError as e:
            raise RendererSpecError(f"renderer {spec!r}: {e}") from None
        return "conformance.renderers.command:CommandRenderer"
    if spec in BUILTIN:
        return BUILTIN[spec]
    plugins = plugin_specs()
    if spec in plugins:
        return plugins[spec]
    if ":" in spec and not spec.startswith("cmd:"):
        return spec
    import difflib

    close = difflib.get_close_matches(spec, known_names(), n=1)
    hint = f" (did you mean '{close[0]}'?)" if close else ""
    raise RendererSpecError(
        f"unknown renderer {spec!r}{hint}; use one of {', '.join(known_names())} "
        "or package.module:Class or cmd:<command line>"
    )


def load_renderer(spec: str) -> Renderer:
    """Instantiate the renderer a spec names (see the module docstring)."""
    target = resolve(spec)
    if spec.startswith(CMD_PREFIX):
        from conformance.renderers.command import CommandRenderer

        return CommandRenderer(spec[len(CMD_PREFIX):])
    mod_name, _, cls_name = target.partition(":")
    if spec == target and os.getcwd() not in sys.path:
        sys.path.insert(0, os.getcwd())  # module:Class finds modules in the current directory, as python -m does
    try:
        mod = importlib.import_module(mod_name)
    except ImportError as e:
        raise RendererSpecError(f"renderer {spec!r}: cannot import module {mod_name!r}: {e}") from e
    cls = getattr(mod, cls_name, None)
    if cls is None:
        raise RendererSpecError(f"renderer {spec!r}: module {mod_name!r} has no {cls_name!r}")
    r = cls()
    if not callable(getattr(r, "render", None)):
        raise RendererSpecError(f"renderer {spec!r}: {cls_name} has no render(scene) method")
    return r


__all__ = ["Renderer", "RendererUnavailable", "RendererSpecError", "load_renderer", "resolve"]
