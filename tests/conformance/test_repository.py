"""The repository stands on its own and keeps its shape.

- Every document a file cites is in the repository: each ``docs/NAME.md`` exists, each
  "hard case N" is a row of docs/HARD_CASES.md, and nothing cites a file outside the
  repository (design notes, notes files, the course notes by file path or line number) or
  an issue number.
- The harness keeps the shape its docs describe (CONTRIBUTING.md): no module of
  ``conformance/`` over 800 lines, no function over 100 lines without a reason written
  beside it (a comment containing "long:" on the line above the ``def`` or in its first
  lines), and no class defined inside a function.
- Every check of every canonical scene says where its bar comes from.
"""

from __future__ import annotations

import ast
import re
import sys
from pathlib import Path

import pytest

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

ROOT = Path(__file__).resolve().parents[2]
TEXT_SUFFIXES = {".py", ".md", ".toml", ".html", ".js", ".css", ".wgsl", ".vert", ".frag", ".txt"}
SEARCHED = ("oracle", "conformance", "docs", "examples", "tests", "README.md", "CONTRIBUTING.md", "Makefile",
            "pyproject.toml", ".ci")

#: Citations of things a user who clones the repository cannot open.
OUTSIDE = re.compile(
    r"DESIGN\.md|DESIGN \"|\(DESIGN\b|notes/[\w-]+\.md|\b(?:hard-cases|renderers|metrics|peers|ci-peers|sandbox)\.md\b"
    r"|\.\./shared|\bshared/(?:notes|seed)|000_5acde|\bseed lines? \d|\bissue \d+|\bissues? #\d+")
DOC = re.compile(r"\bdocs/([A-Z][A-Z_]*\.md)")
HARD_CASE = re.compile(r"\bhard cases? (\d+)")


def _files() -> list[Path]:
    out = []
    for name in SEARCHED:
        p = ROOT / name
        if p.is_file():
            out.append(p)
        elif p.is_dir():
            out += [f for f in sorted(p.rglob("*")) if f.is_file() and f.suffix in TEXT_SUFFIXES
                    and "__pycache__" not in f.parts]
    return out


def _hard_cases() -> set[int]:
    rows = re.findall(r"^\| (\d+) \|", (ROOT / "docs" / "HARD_CASES.md").read_text(), flags=re.M)
    return {int(r) for r in rows}


def test_no_citation_leaves_the_repository():
    this = Path(__file__).resolve()
    bad = []
    for f in _files():
        if f.resolve() == this:
            continue
        for i, line in enumerate(f.read_text(encoding="utf-8", errors="replace").splitlines(), 1):
            m = OUTSIDE.search(line)
            if m:
                bad.append(f"{f.relative_to(ROOT)}:{i}: {m.group(0)!r}")
    assert bad == [], "citations of documents outside the repository or of issue numbers:\n" + "\n".join(bad)


def test_every_cited_document_exists():
    docs = {p.name for p in (ROOT / "docs").glob("*.md")}
    cases = _hard_cases()
    assert cases == set(range(1, len(cases) + 1)), "docs/HARD_CASES.md numbers its cases 1..N"
    bad = []
    for f in _files():
        if f.resolve() == Path(__file__).resolve():
            continue
        text = f.read_text(encoding="utf-8", errors="replace")
        bad += [f"{f.relative_to(ROOT)}: docs/{d}" for d in DOC.findall(text) if d not in docs]
        bad += [f"{f.relative_to(ROOT)}: hard case {n}" for n in HARD_CASE.findall(text) if int(n) not in cases]
    assert bad == [], "cited documents that do not exist:\n" + "\n".join(bad)


def _python_modules() -> list[Path]:
    return sorted(p for p in (ROOT / "conformance").rglob("*.py") if "__pycache__" not in p.parts)


def test_no_module_of_the_harness_is_over_800_lines():
    big = {str(p.relative_to(ROOT)): n for p in _python_modules() if (n := p.read_text().count("\n")) > 800}
    assert big == {}


def _has_reason(lines: list[str], node: ast.FunctionDef) -> bool:
    start = (node.decorator_list[0].lineno if node.decorator_list else node.lineno) - 1
    window = lines[max(0, start - 2):start] + lines[start:start + 4]
    return any("long:" in line for line in window)


def test_functions_are_short_or_say_why_and_classes_live_at_module_level():
    long_fns, inner = [], []
    for p in _python_modules():
        src = p.read_text()
        lines = src.splitlines()
        for node in ast.walk(ast.parse(src)):
            if not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            where = f"{p.relative_to(ROOT)}:{node.lineno} {node.name}"
            if node.end_lineno - node.lineno + 1 > 100 and not _has_reason(lines, node):
                long_fns.append(f"{where} ({node.end_lineno - node.lineno + 1} lines)")
            inner += [f"{where}: class {c.name}" for c in ast.walk(node) if isinstance(c, ast.ClassDef)]
    assert long_fns == [], "functions over 100 lines without a 'long:' reason beside them"
    assert inner == [], "classes defined inside functions"


@pytest.mark.parametrize("path", sorted((ROOT / "conformance" / "scenes").glob("*.toml")), ids=lambda p: p.stem)
def test_every_check_says_where_its_bar_comes_from(path):
    checks = tomllib.loads(path.read_text()).get("checks", [])
    assert checks, f"{path.name} has no checks"
    for c in checks:
        source = str(c.get("source", "")).strip()
        assert len(source) >= 12, f"{path.name}: check {c.get('metric')} has no source of its bar"
