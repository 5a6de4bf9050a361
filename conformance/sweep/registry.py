"""The registry of quality ladders and the base class each ladder implements.

A ladder is one module of :mod:`conformance.sweep.ladders`: its families (the scenes it
starts from), the jobs a renderer runs for it, or the points it measures in the sweep
process itself, and the scorer that turns a frame into an error. The CLI, the sweep and
the report read :data:`REGISTRY`; adding a ladder is adding a module there.
"""

from __future__ import annotations

import dataclasses as dc
from collections.abc import Callable, Sequence
from typing import Any, ClassVar, Protocol

from conformance.scene import SceneFile
from conformance.sweep.common import Job, ReferenceOptions


@dc.dataclass(frozen=True)
class Family:
    """A family of scenes one ladder sweeps: its name (the plot's), the canonical scene
    names (or prefixes) it covers, and ``base``, the scene the ladder starts from.
    ``points``: for a ladder measured in the sweep process, the function that measures it
    (``points(family, scene_file, repeats, quick, settings) -> (points, info)``)."""

    name: str
    ladder: str
    prefixes: tuple[str, ...]
    base: str
    points: Callable[..., tuple[list[dict], dict]] | None = dc.field(default=None, compare=False)

    def covers(self, scene_name: str) -> bool:
        return any(scene_name == p or scene_name.startswith(p) for p in self.prefixes)


class Scorer(Protocol):
    """The error of a frame on one family (``metric``, with its ``floor``), and what the
    reference is (``info``)."""

    metric: str
    floor: float
    info: dict[str, Any]

    def score_frame(self, frame: Any) -> tuple[float, dict[str, Any]]: ...


class Ladder:
    """A quality ladder. Renderer ladders (``in_process = False``) give :meth:`jobs` that
    every renderer times in its worker and a :meth:`scorer`; in-process ladders measure a
    stage in the sweep process through their families' ``points``."""

    name: ClassVar[str]
    in_process: ClassVar[bool] = False
    #: What ``--quick`` keeps (ladder-specific keys).
    quick: ClassVar[dict[str, tuple]] = {}

    def families(self) -> list[Family]:
        raise NotImplementedError

    def prepare(self, family: Family, sf: SceneFile, repeats: int, quick: bool,
                settings: Sequence[str] | None) -> Any:
        """Work done once per family before any renderer runs (default: none)."""
        return None

    def jobs(self, family: Family, sf: SceneFile, renderer: str, quick: bool, settings: Sequence[str] | None,
             prepared: Any) -> list[Job]:
        raise NotImplementedError

    def scorer(self, family: Family, sf: SceneFile, opts: ReferenceOptions) -> Scorer:
        raise NotImplementedError

    def finish(self, point: dict, scorer: Scorer, prepared: Any) -> list[dict]:
        """The points one scored job contributes (default: itself)."""
        return [point]


#: name -> ladder, in the order the sweep runs and the report shows them.
REGISTRY: dict[str, Ladder] = {}


def register(cls: type[Ladder]) -> type[Ladder]:
    """Class decorator: add a ladder to :data:`REGISTRY`."""
    REGISTRY[cls.name] = cls()
    return cls


def families() -> dict[str, Family]:
    """Every family of every registered ladder, by name."""
    return {f.name: f for lad in REGISTRY.values() for f in lad.families()}
