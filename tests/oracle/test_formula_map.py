"""docs/FORMULA_MAP.md stays true: every name and test it cites exists, and it maps every
public oracle function (a new function needs a row in the map before the suite passes)."""

from __future__ import annotations

import ast
import functools
import importlib
import inspect
import re
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
MAP = ROOT / "docs" / "FORMULA_MAP.md"

#: Modules whose every public function must appear in the map.
MAPPED_MODULES = (
    "vector", "transform", "camera", "raster", "interpolate", "shading", "signal",
    "texture", "envmap", "surface", "shadow", "implicit", "painter", "raycast",
)
HELPERS_HEADING = "Helpers not from the seed"
#: Sections whose tables are not seed rows (no "#" numbering).
NON_SEED_HEADINGS = (HELPERS_HEADING, "Where the seed is silent")

CODE = re.compile(r"`([^`]+)`")
NAME = re.compile(r"^[a-z_][a-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)+$")
TEST_ID = re.compile(r"^(tests/[\w/]+\.py)::(\w+)$")
DOCTEST_ID = re.compile(r"^(oracle/\w+\.py)::(oracle(?:\.\w+)+)$")
SCENE = re.compile(r"^conformance/scenes/[\w./-]+\.toml$")
EMPTY = {"", "—", "-"}


@dataclass
class Row:
    heading: str
    line: int
    cells: dict[str, str]


def _split(line: str) -> list[str]:
    """Cells of a Markdown table line; ``\\|`` is a literal pipe, not a separator."""
    body = line.strip()
    body = body[1:] if body.startswith("|") else body
    body = body[:-1] if body.endswith("|") and not body.endswith("\\|") else body
    return [c.strip().replace("\\|", "|") for c in re.split(r"(?<!\\)\|", body)]


@functools.lru_cache(maxsize=1)
def _rows() -> tuple[Row, ...]:
    """Every body row of every table, with the cells keyed by their header."""
    rows: list[Row] = []
    heading = ""
    header: list[str] | None = None
    lines = MAP.read_text(encoding="utf-8").splitlines()
    for n, line in enumerate(lines, start=1):
        if line.startswith("#"):
            heading = line.lstrip("#").strip()
            header = None
            continue
        if not line.lstrip().startswith("|"):
            header = None
            continue
        cells = _split(line)
        if header is None:
            header = cells
            continue
        if all(re.fullmatch(r":?-{3,}:?", c) for c in cells):
            continue
        assert len(cells) == len(header), f"FORMULA_MAP.md:{n}: {len(cells)} cells, header has {len(header)}"
        rows.append(Row(heading, n, dict(zip(header, cells, strict=True))))
    return tuple(rows)


def _column(row: Row, title: str) -> str | None:
    for key, value in row.cells.items():
        if key.lower().startswith(title.lower()):
            return value
    return None


def _codes(text: str | None) -> list[str]:
    return CODE.findall(text or "")


def _seed_rows() -> list[Row]:
    return [r for r in _rows() if "#" in r.cells and not r.heading.startswith(NON_SEED_HEADINGS)]


def _resolve(dotted: str) -> object:
    """``module.attr[.attr]`` relative to the oracle package."""
    first, *rest = dotted.split(".")
    obj: object = importlib.import_module(f"oracle.{first}")
    for part in rest:
        obj = getattr(obj, part)
    return obj


@functools.cache
def _test_functions(path: str) -> frozenset[str]:
    tree = ast.parse((ROOT / path).read_text(encoding="utf-8"))
    return frozenset(n.name for n in tree.body if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef)))


def _check_test_id(tid: str) -> str | None:
    """None when ``tid`` names an existing test, else what is wrong."""
    m = TEST_ID.match(tid)
    if m:
        path, name = m.groups()
        if not (ROOT / path).is_file():
            return f"{tid}: no file {path}"
        if name not in _test_functions(path):
            return f"{tid}: {path} defines no function {name}"
        return None
    m = DOCTEST_ID.match(tid)
    if m:
        path, dotted = m.groups()
        if not (ROOT / path).is_file():
            return f"{tid}: no file {path}"
        module = path[: -len(".py")].replace("/", ".")
        if not dotted.startswith(module + "."):
            return f"{tid}: the doctest name does not start with {module}"
        try:
            obj = _resolve(dotted[len("oracle."):])
        except (ImportError, AttributeError) as exc:
            return f"{tid}: {exc}"
        if ">>>" not in (inspect.getdoc(obj) or ""):
            return f"{tid}: the docstring has no >>> example"
        return None
    return f"{tid}: neither tests/...py::test_name nor oracle/x.py::oracle.x.name"


def test_the_map_exists_and_has_seed_rows():
    assert MAP.is_file(), "docs/FORMULA_MAP.md is missing"
    assert len(_seed_rows()) >= 150
    assert any(r.heading == HELPERS_HEADING for r in _rows()), f"no '{HELPERS_HEADING}' table"


def test_seed_rows_are_numbered_without_holes():
    rows = _seed_rows()
    bad = [f"line {r.line}: row {r.cells['#']!r}, expected {i}"
           for i, r in enumerate(rows, start=1) if r.cells["#"] != str(i)]
    assert not bad, "\n".join(bad[:5])


def test_every_seed_row_says_what_the_project_does():
    # a row names an implementation, or its note says why there is none
    bad = []
    for r in _seed_rows():
        oracle, note = _column(r, "Oracle"), _column(r, "Spec")
        if not (r.cells.get("Seed section") or "").strip():
            bad.append(f"line {r.line}: empty seed section")
        if (oracle or "").strip() in EMPTY and (note or "").strip() in EMPTY:
            bad.append(f"line {r.line} (row {r.cells['#']}): no oracle name and no note")
        if (oracle or "").strip() not in EMPTY and not _codes(oracle):
            bad.append(f"line {r.line}: Oracle column without a `module.name`")
    assert not bad, "\n".join(bad)


def test_every_oracle_name_exists():
    bad = []
    for r in _rows():
        for name in _codes(_column(r, "Oracle")):
            if not NAME.match(name):
                bad.append(f"line {r.line}: {name!r} is not module.name")
                continue
            try:
                _resolve(name)
            except (ImportError, AttributeError) as exc:
                bad.append(f"line {r.line}: {name}: {exc}")
    assert not bad, "\n".join(bad)


def test_every_test_named_exists():
    bad = []
    seen = 0
    for r in _rows():
        for tid in _codes(_column(r, "Tests")):
            seen += 1
            problem = _check_test_id(tid)
            if problem:
                bad.append(f"line {r.line}: {problem}")
    assert seen > 300
    assert not bad, "\n".join(bad)


def test_every_scene_named_exists():
    scenes = [(r.line, c) for r in _rows() for cell in r.cells.values() for c in _codes(cell)
              if c.startswith("conformance/")]
    assert scenes
    bad = [f"line {n}: {s}" for n, s in scenes if not SCENE.match(s) or not (ROOT / s).is_file()]
    assert not bad, "scenes named in the map that do not exist:\n" + "\n".join(bad)


def _public_functions(module: str) -> list[str]:
    mod = importlib.import_module(f"oracle.{module}")
    return sorted(
        name for name, obj in vars(mod).items()
        if not name.startswith("_") and inspect.isfunction(obj) and obj.__module__ == mod.__name__
    )


def test_every_public_function_is_mapped():
    mapped = set()
    for r in _rows():
        for name in _codes(_column(r, "Oracle")):
            parts = name.split(".")
            mapped.add(".".join(parts[:2]))
    missing = [f"{m}.{f}" for m in MAPPED_MODULES for f in _public_functions(m) if f"{m}.{f}" not in mapped]
    assert not missing, (
        "public oracle functions missing from docs/FORMULA_MAP.md (give each a seed row, or a row "
        f"under '{HELPERS_HEADING}'): {', '.join(missing)}"
    )


def test_the_checker_rejects_what_does_not_exist():
    # the checks above must be able to fail
    assert _check_test_id("tests/oracle/test_vector.py::test_dot_is_cosine_times_lengths") is None
    assert _check_test_id("oracle/vector.py::oracle.vector.dot") is None
    assert _check_test_id("tests/oracle/test_vector.py::test_no_such_test")
    assert _check_test_id("tests/oracle/test_nothing.py::test_x")
    assert _check_test_id("oracle/vector.py::oracle.vector.cross_matrix")  # no >>> in its docstring
    assert _check_test_id("oracle/vector.py::oracle.transform.dot")
    assert _check_test_id("vector.dot")
    assert _split(r"| 1 | a \| b | `x` |") == ["1", "a | b", "`x`"]
