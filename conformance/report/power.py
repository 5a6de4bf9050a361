"""The suite's power, published: detection rate and right-stage rate per pipeline stage,
measured with the project's mutants (``tests/conformance/mutants.py``: the oracle with one
bug each, run through the runner as any candidate).

``power.json`` (next to this module) holds the last measurement; ``tests/conformance/
test_mutants.py`` checks that it and docs/POWER.md's table are what a run measures, and
rewrites both with ``GFX_ORACLE_WRITE_POWER=1``. The report's ``power.html`` shows it.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

#: The measurement the report and docs/POWER.md publish.
JSON = Path(__file__).with_name("power.json")
#: docs/POWER.md in a source checkout (the table sits between the two markers).
DOC = Path(__file__).resolve().parents[2] / "docs" / "POWER.md"
BEGIN, END = "<!-- power table: begin -->", "<!-- power table: end -->"
#: Attribution's stages the canonical scenes exercise: each must have mutants.
EXERCISED = frozenset({"coverage", "geometry", "depth", "interpolation", "texture", "environment", "shading",
                       "shadow", "output"})


def load(path: Path = JSON) -> dict[str, Any] | None:
    """The published measurement, or None when there is none (or it is unreadable)."""
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def table(doc: dict[str, Any]) -> str:
    """The measurement as a Markdown table, one row per stage and a total."""
    lines = ["| stage | mutants | caught | detection | failing pairs | right stage | right-stage rate | "
             "false claims |", "|---|---|---|---|---|---|---|---|"]
    for r in [*doc["stages"], {"stage": "**all**", **doc["total"]}]:
        lines.append(f"| {r['stage']} | {r['mutants']} | {r['caught']} | {r['detection']:.0%} | {r['pairs']} | "
                     f"{r['right']} | {r['right_stage']:.0%} | {r['false_claims']} |")
    return "\n".join(lines)


def per_pipeline_stage(doc: dict[str, Any]) -> str:
    """One line: how many mutants each stage of the pipeline (oracle.pipeline.variants.STAGES;
    ``setup`` for the bugs before the pipeline) has."""
    from oracle.pipeline.variants import STAGES as PIPELINE

    count: dict[str, int] = {}
    for m in doc.get("mutants", []):
        count[m["pipeline_stage"]] = count.get(m["pipeline_stage"], 0) + 1
    order = [s for s in ("setup", *PIPELINE) if s in count]
    return "Mutants per pipeline stage: " + ", ".join(f"{s} {count[s]}" for s in order) + "."


def write(doc: dict[str, Any], path: Path = JSON, md: Path = DOC) -> None:
    """Write the measurement to ``path`` and its table into ``md`` between the markers."""
    path.write_text(json.dumps(doc, indent=1, sort_keys=True) + "\n")
    text = md.read_text()
    a, b = text.index(BEGIN) + len(BEGIN), text.index(END)
    md.write_text(text[:a] + "\n" + table(doc) + "\n\n" + per_pipeline_stage(doc) + "\n" + text[b:])
