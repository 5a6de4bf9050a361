"""Named variants of the pipeline's formulas: the textbook one and its classic alternatives.

Every replaceable formula of the pipeline is a *slot* named ``stage.formula`` (for
example ``shading.specular``: the specular cosine). A slot has its ``textbook`` function
(the course notes' formula, what :func:`oracle.pipeline.render` uses by default) and any
number of named alternatives, each a small function with the same signature whose
docstring says what it models (a Phong lobe, affine interpolation, another LOD rule...).
Stage modules register their functions with :func:`register`; a render picks one variant
per slot with :class:`Variants`::

    render(scene, variant={"shading.specular": "phong"})
    render(scene, variants=Variants({"texturing.lod": "bias:1", "output.quantize": "unorm8"}))

A variant that takes a parameter is chosen as ``"name:value"`` (a number or a word) or
``("name", value)`` (any value, e.g. a list of sample positions); without a value it
gets its declared default. ``docs/PIPELINE.md`` lists every slot and variant.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from typing import Any

#: The name of every slot's default variant.
TEXTBOOK = "textbook"


@dataclass(frozen=True)
class Variant:
    """One registered formula: ``slot`` (``stage.formula``), ``name``, the function, and
    whether it takes a parameter (passed as the keyword ``param``; ``default`` when the
    choice names none)."""

    slot: str
    name: str
    fn: Callable[..., Any]
    takes_param: bool = False
    default: Any = None

    @property
    def doc(self) -> str:
        """The first paragraph of the function's docstring: what the variant models."""
        text = (self.fn.__doc__ or "").strip()
        return " ".join(text.split("\n\n")[0].split())


_REGISTRY: dict[str, dict[str, Variant]] = {}

#: The stages in pipeline order (the first part of a slot's name), for listings.
STAGES = ("clipping", "raster", "depth", "interpolation", "texturing", "environment", "lights", "shading",
          "shadows", "resolve", "output")


def _order(slot: str) -> int:
    stage = slot.split(".")[0]
    return STAGES.index(stage) if stage in STAGES else len(STAGES)


def register(slot: str, name: str = TEXTBOOK, *, param: bool = False,
             default: Any = None) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """Decorator: register ``fn`` as variant ``name`` of ``slot`` (the textbook one by
    default). ``param``: the function takes a keyword ``param``, with ``default`` when the
    choice gives no value."""
    if "." not in slot:
        raise ValueError(f"register: slot {slot!r} must be 'stage.formula'")

    def deco(fn: Callable[..., Any]) -> Callable[..., Any]:
        table = _REGISTRY.setdefault(slot, {})
        if name in table:
            raise ValueError(f"register: variant {name!r} of {slot!r} registered twice")
        table[name] = Variant(slot, name, fn, param, default)
        return fn

    return deco


def registry() -> dict[str, dict[str, Variant]]:
    """Every slot and its variants (a copy), slots in pipeline order (:data:`STAGES`)."""
    return {s: dict(_REGISTRY[s]) for s in sorted(_REGISTRY, key=_order)}


def catalog() -> Iterator[Variant]:
    """Every registered variant, textbook ones included, in pipeline order."""
    for table in registry().values():
        yield from table.values()


def _parse_value(text: str) -> Any:
    try:
        return float(text)
    except ValueError:
        return text


def _format(name: str, param: Any) -> str:
    if param is None:
        return name
    if isinstance(param, (int, float)) and not isinstance(param, bool):
        return f"{name}:{param:g}"
    return f"{name}:{param}" if isinstance(param, str) else f"{name}:{param!r}"


def _parse(slot: str, choice: Any) -> tuple[str, Any]:
    if slot not in _REGISTRY:
        raise ValueError(f"variant slot {slot!r}: unknown; accepted: {', '.join(_REGISTRY)}")
    if isinstance(choice, str):
        name, _, value = choice.partition(":")
        param = _parse_value(value) if value else None
    elif isinstance(choice, tuple) and len(choice) == 2 and isinstance(choice[0], str):
        name, param = choice
    else:
        raise ValueError(f"variant {slot!r}: expected 'name', 'name:value' or (name, value), got {choice!r}")
    table = _REGISTRY[slot]
    if name not in table:
        raise ValueError(f"variant {slot!r}: unknown name {name!r}; accepted: {', '.join(table)}")
    v = table[name]
    if param is not None and not v.takes_param:
        raise ValueError(f"variant {slot!r} = {name!r} takes no value, got {param!r}")
    if v.takes_param and param is None:
        param = v.default
    return name, param


class Variants:
    """One choice of variant per slot (the textbook where none is chosen).

    ``Variants({"shading.specular": "phong", "texturing.lod": "bias:0.5"})``; unknown slots,
    names or values raise ``ValueError`` naming what is accepted. Hashable and comparable,
    so renders can be cached by it."""

    def __init__(self, choices: Mapping[str, Any] | None = None) -> None:
        parsed = {}
        for slot, choice in (choices or {}).items():
            name, param = _parse(slot, choice)
            if name != TEXTBOOK:
                parsed[slot] = (name, param)
        self._choices: dict[str, tuple[str, Any]] = parsed

    def fn(self, slot: str) -> Callable[..., Any]:
        """The function for ``slot``: the chosen variant's (its parameter bound), or the textbook."""
        name, param = self._choices.get(slot, (TEXTBOOK, None))
        v = _REGISTRY[slot][name]
        return functools.partial(v.fn, param=param) if v.takes_param else v.fn

    def name(self, slot: str) -> str:
        """The chosen variant's name for ``slot`` (``textbook`` when none)."""
        return self._choices.get(slot, (TEXTBOOK, None))[0]

    def param(self, slot: str) -> Any:
        """The chosen variant's parameter for ``slot`` (None when it takes none)."""
        return self._choices.get(slot, (TEXTBOOK, None))[1]

    def is_textbook(self, slot: str) -> bool:
        return slot not in self._choices

    def __bool__(self) -> bool:
        """True when any slot is not the textbook."""
        return bool(self._choices)

    def spec(self) -> dict[str, str]:
        """The choices as ``{slot: "name"}`` or ``{slot: "name:value"}`` strings."""
        return {s: _format(n, p) for s, (n, p) in self._choices.items()}

    def _key(self) -> tuple:
        return tuple(sorted((s, n, repr(p)) for s, (n, p) in self._choices.items()))

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Variants) and self._key() == other._key()

    def __hash__(self) -> int:
        return hash(self._key())

    def __repr__(self) -> str:
        return f"Variants({self.spec()!r})"


def as_variants(variants: Variants | None = None, variant: Mapping[str, Any] | None = None) -> Variants:
    """The :class:`Variants` a render was given (``variants=`` or the mapping ``variant=``)."""
    if variants is not None and variant is not None:
        raise ValueError("render: give variants= or variant=, not both")
    if variants is not None:
        if not isinstance(variants, Variants):
            raise ValueError(f"render: variants must be a Variants, got {type(variants).__name__}")
        return variants
    return Variants(variant)
