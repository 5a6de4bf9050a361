"""Implicit-surface expressions in scene files: a tiny, safe language over oracle.implicit.

A scene's ``implicit`` field is a string such as::

    smooth_union(sphere([-0.4, 0, 0], 0.6), box([0.5, 0, 0], [0.4, 0.4, 0.4]), 0.25)

parsed by a recursive-descent parser into a field ``f(p)`` (inside is ``f < 0``). Only
the names in ``SHAPES`` and ``OPERATORS`` exist; numbers and lists of numbers are the
only literals. Nothing is evaluated as Python, so a scene file stays data. Expressions
nest at most ``MAX_DEPTH`` calls or lists deep and hold at most ``MAX_NODES`` calls (the
parser and the field it builds are recursive; the meshing cost is resolution^3 x nodes).
"""

from __future__ import annotations

import re
from collections.abc import Callable

import numpy as np

from oracle import implicit as imp

Field = Callable[[np.ndarray], np.ndarray]


def _shift(c) -> np.ndarray:
    return np.asarray(c, dtype=np.float64).reshape(3)


SHAPES: dict[str, tuple[int, Callable[..., Field]]] = {
    # name: (number of arguments, builder(args) -> field); centers come first
    "sphere": (2, lambda c, r: lambda p: imp.sdf_sphere(p - _shift(c), r)),
    "box": (2, lambda c, h: lambda p: imp.sdf_box(p - _shift(c), h)),
    "round_box": (3, lambda c, h, r: lambda p: imp.sdf_round_box(p - _shift(c), h, r)),
    "torus": (3, lambda c, big, small: lambda p: imp.sdf_torus(p - _shift(c), big, small)),
    "plane": (2, lambda n, h: lambda p: imp.sdf_plane(p, n, h)),
    "capsule": (3, lambda a, b, r: lambda p: imp.sdf_capsule(p, a, b, r)),
    "algebraic_sphere": (2, lambda c, r: lambda p: imp.algebraic_sphere(p - _shift(c), r)),
    "algebraic_torus": (3, lambda c, big, small: lambda p: imp.algebraic_torus(p - _shift(c), big, small)),
    "algebraic_heart": (2, lambda c, s: lambda p: imp.algebraic_heart((p - _shift(c)) / s)),
}

OPERATORS: dict[str, tuple[int, Callable[..., Field]]] = {
    "union": (2, lambda a, b: lambda p: imp.csg_union(a(p), b(p))),
    "intersection": (2, lambda a, b: lambda p: imp.csg_intersection(a(p), b(p))),
    "difference": (2, lambda a, b: lambda p: imp.csg_difference(a(p), b(p))),
    "smooth_union": (3, lambda a, b, k: lambda p: imp.smooth_union(a(p), b(p), k)),
    "smooth_intersection": (3, lambda a, b, k: lambda p: imp.smooth_intersection(a(p), b(p), k)),
    "smooth_difference": (3, lambda a, b, k: lambda p: imp.smooth_difference(a(p), b(p), k)),
}

MAX_DEPTH = 32
MAX_NODES = 256
MAX_LENGTH = 65536

_TOKEN = re.compile(r"\s*(?:([A-Za-z_][A-Za-z_0-9]*)|([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)|(.))")


class ExprError(ValueError):
    """The expression is not valid; the message says where and what was expected."""


class _Parser:
    def __init__(self, text: str) -> None:
        self.text = text
        self.toks: list[tuple[str, str, int]] = []
        for m in _TOKEN.finditer(text):
            if m.group(1):
                self.toks.append(("name", m.group(1), m.start(1)))
            elif m.group(2):
                self.toks.append(("num", m.group(2), m.start(2)))
            elif m.group(3) and not m.group(3).isspace():
                self.toks.append(("sym", m.group(3), m.start(3)))
        self.i = 0
        self.depth = 0
        self.max_depth = 0
        self.nodes = 0

    def err(self, msg: str) -> ExprError:
        pos = self.toks[self.i][2] if self.i < len(self.toks) else len(self.text)
        shown = self.text if len(self.text) <= 120 else self.text[:100] + "..."
        return ExprError(f"{msg} at character {pos} of {shown!r}")

    def peek(self) -> tuple[str, str, int] | None:
        return self.toks[self.i] if self.i < len(self.toks) else None

    def take(self, sym: str) -> None:
        t = self.peek()
        if t is None or t[1] != sym:
            raise self.err(f"expected {sym!r}")
        self.i += 1

    def value(self):
        self.depth += 1
        self.max_depth = max(self.max_depth, self.depth)
        try:
            if self.depth > MAX_DEPTH:
                raise self.err(f"nested more than {MAX_DEPTH} deep (calls and lists; accepted depth: 1-{MAX_DEPTH})")
            return self._value()
        finally:
            self.depth -= 1

    def _value(self):
        t = self.peek()
        if t is None:
            raise self.err("unexpected end")
        if t[0] == "num":
            self.i += 1
            v = float(t[1])
            if not np.isfinite(v):
                raise self.err("numbers must be finite")
            return v
        if t[1] == "[":
            self.i += 1
            items = [self.value()]
            while self.peek() is not None and self.peek()[1] == ",":
                self.i += 1
                items.append(self.value())
            self.take("]")
            if not all(isinstance(x, float) for x in items):
                raise self.err("lists hold numbers only")
            return items
        if t[0] == "name":
            return self.call()
        raise self.err(f"unexpected {t[1]!r}")

    def call(self) -> Field:
        _, name, _ = self.peek()
        table = SHAPES if name in SHAPES else OPERATORS if name in OPERATORS else None
        if table is None:
            import difflib

            close = difflib.get_close_matches(name, [*SHAPES, *OPERATORS], n=1)
            hint = f" (did you mean '{close[0]}'?)" if close else ""
            raise self.err(f"unknown function {name!r}{hint}; known: {', '.join([*SHAPES, *OPERATORS])}")
        self.i += 1
        self.nodes += 1
        if self.nodes > MAX_NODES:
            raise self.err(f"more than {MAX_NODES} shapes and operators (accepted: 1-{MAX_NODES})")
        self.take("(")
        args = [self.value()]
        while self.peek() is not None and self.peek()[1] == ",":
            self.i += 1
            args.append(self.value())
        self.take(")")
        n, build = table[name]
        if len(args) != n:
            raise self.err(f"{name} takes {n} arguments, got {len(args)}")
        fields = [a for a in args if callable(a)]
        if table is OPERATORS and len(fields) != 2:
            raise self.err(f"{name}: its first two arguments must be shapes or operators")
        if table is SHAPES and fields:
            raise self.err(f"{name}: arguments must be numbers or lists")
        try:
            return build(*args)
        except ValueError as e:
            raise self.err(f"{name}: {e}") from None


def parse(text: str, stats: dict[str, int] | None = None) -> Field:
    """Parse an implicit expression into a vectorized field ``f(p)``, p (..., 3); ``stats``
    (if given) receives ``nodes`` (shapes and operators) and ``depth``."""
    if not isinstance(text, str) or not text.strip():
        raise ExprError("an implicit expression must be a non-empty string")
    if len(text) > MAX_LENGTH:
        raise ExprError(f"an implicit expression must be at most {MAX_LENGTH} characters, got {len(text)}")
    p = _Parser(text)
    f = p.value()
    if not callable(f):
        raise p.err("the expression must be a shape or an operator, not a number")
    if p.peek() is not None:
        raise p.err("unexpected text after the expression")
    if stats is not None:
        stats["nodes"] = p.nodes
        stats["depth"] = p.max_depth
    try:  # validate arguments now (e.g. a negative radius) rather than at meshing time
        f(np.zeros((1, 3)))
    except ValueError as e:
        raise ExprError(f"{e} in {text!r}") from None
    return f
