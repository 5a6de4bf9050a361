"""The result record of one (scene, renderer) pair and the reader of results files."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

VERDICTS = ("pass", "fail", "n/a", "error", "unavailable")


@dataclass
class Result:
    scene: str
    renderer: str
    verdict: str
    metrics: dict[str, float] = field(default_factory=dict)
    thresholds: dict[str, dict[str, Any]] = field(default_factory=dict)
    time_s: float | None = None
    message: str = ""
    reference: str = ""
    passes: list[str] = field(default_factory=list)
    work: dict[str, int] = field(default_factory=dict)
    #: For a fail: the pipeline stages the difference is attributed to, most pixels first
    #: (conformance.judging.attribution; "unattributed" when nothing explains it).
    stages: list[str] = field(default_factory=list)
    #: ... and the findings behind them: stage, hypothesis, pixels, message, values.
    findings: list[dict[str, Any]] = field(default_factory=list)
    #: What the judge noticed about how the frame was made, verdict aside (e.g. "imported
    #: oracle.pipeline": a candidate that loaded the oracle's renderer; docs/SECURITY.md).
    flags: list[str] = field(default_factory=list)

    def to_json(self) -> str:
        def clean(v: Any) -> Any:
            if isinstance(v, float) and not np.isfinite(v):
                return None if np.isnan(v) else ("inf" if v > 0 else "-inf")
            if isinstance(v, dict):
                return {k: clean(x) for k, x in v.items()}
            return v

        return json.dumps(clean(asdict(self)), sort_keys=True)


def load_results(path: Path) -> list[dict]:
    """Results already in a results.jsonl; a torn last line (a run killed mid-write) is dropped."""
    out = []
    if not path.exists():
        return out
    for line in path.read_text().splitlines():
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return out
