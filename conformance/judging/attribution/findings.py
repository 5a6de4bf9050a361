"""Attribution's result records: a :class:`Finding` per explained (or unexplained) part of a
difference, and the summaries the runner and the report read."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

#: The stages a finding can name, in pipeline order; ``unattributed`` is what no hypothesis explains.
STAGES = ("coverage", "geometry", "depth", "interpolation", "texture", "environment", "shading", "shadow",
          "output", "unattributed")


@dataclass
class Finding:
    """One explained (or unexplained) part of a difference.

    ``stage``: one of :data:`STAGES`; ``message``: a sentence with the numbers (how many
    pixels, what fraction, by how much); ``mask``: (H, W) the pixels this finding claims;
    ``hypothesis``: a short name of what explained them (``shift``, ``lod_offset``, ...);
    ``values``: the numbers behind the message.
    """

    stage: str
    message: str
    mask: NDArray[np.bool_]
    hypothesis: str = ""
    values: dict[str, float] = field(default_factory=dict)

    @property
    def pixels(self) -> int:
        return int(np.count_nonzero(self.mask))

    def to_json(self) -> dict[str, Any]:
        """The finding without its mask, for results.jsonl."""
        return {"stage": self.stage, "hypothesis": self.hypothesis, "pixels": self.pixels,
                "message": self.message,
                "values": {k: float(v) if np.isfinite(v) else None for k, v in self.values.items()}}


def stages(findings: list[Finding]) -> list[str]:
    """The stages named, most pixels (summed over a stage's findings) first."""
    total: dict[str, int] = {}
    for f in findings:
        total[f.stage] = total.get(f.stage, 0) + f.pixels
    return sorted(total, key=lambda k: -total[k])


def primary_stage(findings: list[Finding]) -> str | None:
    """The stage claiming the most pixels (``unattributed`` when most of the difference is unexplained);
    None when nothing differs."""
    s = stages(findings)
    return s[0] if s else None


def summary(findings: list[Finding], limit: int = 3) -> str:
    """The first ``limit`` messages joined, for a one-line verdict message."""
    if not findings:
        return ""
    parts = [f.message for f in findings[:limit]]
    if len(findings) > limit:
        parts.append(f"(+{len(findings) - limit} more)")
    return "; ".join(parts)
