"""Expectations: the failures a renderer is known to have, so that a run of a correct setup
is green and a new failure is red (as deqp-runner's baseline ``fails.txt`` and piglit's
expected-failure lists do).

An expectations file is TOML::

    renderer = "pyrender"            # default for every entry (a spec or a glob)

    [[expect]]
    scene = "far_from_origin"        # a scene name or glob (fnmatch)
    verdict = "fail"                 # fail, error, crash, timeout, or flake
    reason = "float32 vertex positions at 1e6 keep ~0.06 units"
    renderer = "pyrender"            # optional, overrides the top-level one
    scope = { gl_renderer = "llvmpipe*" }   # optional: globs on the renderer's reported
                                            # configuration (``conformance list`` shows it)

Applied to a judged pair (:meth:`Expectations.apply`): a ``fail`` / ``error`` / ``crash``
/ ``timeout`` that a line lists becomes ``expected-fail`` (exit 0, the reason shown); a
pair a failure line lists that now passes becomes ``unexpected-pass`` (exit 1 until the
line is removed); a ``flake`` line lets the pair pass or fail (a failure becomes
``expected-fail`` with the reason). A failure of another kind than the one listed stays
what it is (a listed ``fail`` that now crashes is a ``crash``).

The built-in renderers' files ship in this folder (``expectations/<renderer>.toml``) and
are used for them unless ``--no-builtin-expectations`` is given.
"""

from __future__ import annotations

import dataclasses
import fnmatch
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import tomllib

from conformance.runner.record import FAILURES, Result

BUILTIN_DIR = Path(__file__).resolve().parent / "expectations"
KINDS = ("fail", "error", "crash", "timeout", "flake")


class ExpectationsError(ValueError):
    """An expectations file that cannot be read (a usage error: exit status 2)."""


@dataclass(frozen=True)
class Expectation:
    scene: str
    renderer: str
    verdict: str
    reason: str
    scope: dict[str, str] = field(default_factory=dict)
    #: ``file:entry`` for messages.
    where: str = ""

    def matches(self, scene: str, renderer: str, config: dict[str, Any]) -> bool:
        if not (fnmatch.fnmatchcase(scene, self.scene) and fnmatch.fnmatchcase(renderer, self.renderer)):
            return False
        return all(fnmatch.fnmatchcase(str(config.get(k, "")), pat) for k, pat in self.scope.items())


def _entry(e: Any, i: int, default_renderer: str | None, source: str) -> Expectation:
    where = f"{source}: expect[{i}]"
    if not isinstance(e, dict):
        raise ExpectationsError(f"{where}: must be a table with scene, verdict, reason")
    unknown = set(e) - {"scene", "renderer", "verdict", "reason", "scope"}
    if unknown:
        raise ExpectationsError(f"{where}: unknown field(s) {', '.join(sorted(unknown))}; "
                                "accepted: scene, renderer, verdict, reason, scope")
    for k in ("scene", "verdict", "reason"):
        if not isinstance(e.get(k), str) or not e[k].strip():
            raise ExpectationsError(f"{where}.{k}: required, a non-empty string")
    renderer = e.get("renderer", default_renderer)
    if not isinstance(renderer, str) or not renderer:
        raise ExpectationsError(f"{where}.renderer: required here (no top-level renderer), a string")
    if e["verdict"] not in KINDS:
        raise ExpectationsError(f"{where}.verdict: {e['verdict']!r} is not one of {', '.join(KINDS)}")
    scope = e.get("scope", {})
    if not isinstance(scope, dict) or not all(isinstance(v, str) for v in scope.values()):
        raise ExpectationsError(f"{where}.scope: a table of configuration key = glob string")
    return Expectation(e["scene"], renderer, e["verdict"], e["reason"].strip(), dict(scope), where)


def parse(text: str, source: str) -> list[Expectation]:
    try:
        d = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ExpectationsError(f"{source}: not valid TOML: {e}") from None
    unknown = set(d) - {"renderer", "expect"}
    if unknown:
        raise ExpectationsError(f"{source}: unknown top-level key(s) {', '.join(sorted(unknown))}; "
                                "accepted: renderer, [[expect]]")
    default = d.get("renderer")
    if default is not None and not isinstance(default, str):
        raise ExpectationsError(f"{source}: renderer must be a string")
    entries = d.get("expect", [])
    if not isinstance(entries, list):
        raise ExpectationsError(f"{source}: expect must be an array of tables ([[expect]])")
    return [_entry(e, i, default, source) for i, e in enumerate(entries)]


def load_file(path: Path) -> list[Expectation]:
    p = Path(path)
    if not p.is_file():
        raise ExpectationsError(f"--expectations {p}: no such file")
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise ExpectationsError(f"--expectations {p}: cannot read: {e}") from None
    return parse(text, str(p))


class Expectations:
    """The expectation lines in force for a run (built-in files plus ``--expectations``)."""

    def __init__(self, entries: list[Expectation] | None = None) -> None:
        self.entries = list(entries or [])

    @classmethod
    def load(cls, files: list[str | Path] | None, renderers: list[str], builtin: bool = True) -> Expectations:
        entries: list[Expectation] = []
        if builtin:
            for spec in renderers:
                p = BUILTIN_DIR / f"{spec}.toml"
                if p.is_file() and spec.isidentifier():
                    entries += load_file(p)
        for f in files or []:
            entries += load_file(Path(f))
        return cls(entries)

    def match(self, scene: str, renderer: str, config: dict[str, Any] | None = None) -> Expectation | None:
        return next((e for e in self.entries if e.matches(scene, renderer, config or {})), None)

    def expects_failure(self, scene: str, renderer: str, config: dict[str, Any] | None = None) -> bool:
        e = self.match(scene, renderer, config)
        return e is not None and e.verdict != "flake"

    def apply(self, r: Result, config: dict[str, Any] | None = None) -> Result:
        """``r`` with its final verdict (see the module docstring); ``r.judged`` keeps the judge's."""
        judged = r.judged or str(r.verdict)
        e = self.match(r.scene, r.renderer, config)
        r = dataclasses.replace(r, judged=judged, verdict=judged if r.verdict != "flake" else "flake",
                                expectation="")
        if e is None:
            return r
        if e.verdict == "flake":
            if judged in FAILURES:
                return dataclasses.replace(r, verdict="expected-fail", expectation=f"known flake: {e.reason}")
            return dataclasses.replace(r, expectation=f"known flake: {e.reason}")
        if judged == e.verdict:
            return dataclasses.replace(r, verdict="expected-fail", expectation=e.reason)
        if r.verdict in ("pass", "flake"):
            return dataclasses.replace(r, verdict="unexpected-pass", expectation=e.reason,
                                       message=(f"listed as an expected {e.verdict} ({e.where}: {e.reason}) but "
                                                f"it passes now: remove the line\n{r.message}").strip())
        if judged in FAILURES:
            return dataclasses.replace(r, message=f"expected {e.verdict} ({e.where}), got {judged}\n{r.message}")
        return r


def write(path: Path, results: list[Result | dict], reason: str = "TODO: say why") -> int:
    """Write the current failures as a starting expectations file; returns how many lines."""
    rows = []
    for r in results:
        d = r.to_dict() if isinstance(r, Result) else r
        judged = d.get("judged") or d.get("verdict")
        if judged in FAILURES:
            why = d.get("expectation") or reason
            rows.append((d["renderer"], d["scene"], judged, why))
    lines = ["# Expectations written by `conformance run --write-expectations`: the failures of this run.",
             "# Replace each reason by why the failure is expected, and delete lines that are bugs to fix.", ""]
    for renderer, scene, verdict, why in sorted(rows):
        lines += ["[[expect]]", f"scene = {_q(scene)}", f"renderer = {_q(renderer)}", f"verdict = {_q(verdict)}",
                  f"reason = {_q(why)}", ""]
    Path(path).write_text("\n".join(lines), encoding="utf-8")
    return len(rows)


def _q(s: str) -> str:
    import json

    return json.dumps(str(s), ensure_ascii=False)
