"""Run against run (``conformance compare OLD NEW``, ``conformance run --baseline OLD``),
in the manner of piglit's summaries: regressions, fixes, other verdict changes, metric
changes beyond a threshold, added and removed pairs.

- regression: the pair passed in OLD (``pass`` or ``flake``) and NEW gives it ``fail``,
  ``error``, ``crash``, ``timeout`` or ``unexpected-pass`` (exit 1);
- fix: the pair failed in OLD (a failure or ``expected-fail``) and passes in NEW;
- metric change: a metric both runs measured with
  ``|new - old| > threshold * max(|old|, 1e-9)`` (default threshold 0.1, i.e. 10 %);
- added / removed: pairs only in NEW / only in OLD.

The HTML page (``compare.html``) shows, for each changed pair, OLD's and NEW's frames
side by side with the golden (PNG, sRGB).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

from conformance.runner.record import FAILURES

PASSING = ("pass", "flake")


class CompareError(ValueError):
    """OLD or NEW is not a run folder (exit status 2)."""


@dataclass
class Change:
    scene: str
    renderer: str
    kind: str  # regression, fix, changed, metric, added, removed
    old: str = ""
    new: str = ""
    detail: str = ""


@dataclass
class Comparison:
    old: Path
    new: Path
    changes: list[Change] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)

    def of(self, kind: str) -> list[Change]:
        return [c for c in self.changes if c.kind == kind]

    @property
    def regressed(self) -> bool:
        return bool(self.of("regression"))

    def text(self) -> str:
        counts = {k: len(self.of(k)) for k in ("regression", "fix", "changed", "metric", "added", "removed")}
        lines = [f"compare {self.old} -> {self.new}: " + ", ".join(f"{k} {n}" for k, n in counts.items())]
        for c in self.changes:
            head = f"  {c.kind:<10} {c.scene} x {c.renderer}"
            if c.kind in ("regression", "fix", "changed"):
                head += f": {c.old} -> {c.new}"
            lines.append(head + (f" ({c.detail})" if c.detail else ""))
        return "\n".join(lines)


def _records(out: Path, warnings: list[str]) -> dict[tuple[str, str], dict]:
    from conformance.runner import record

    p = Path(out) / "results.jsonl"
    if not p.is_file():
        raise CompareError(f"{out}: no results.jsonl here (not a run's output folder)")
    w: list[str] = []
    recs = record.read_results(p, record.run_key(Path(out)), w)
    warnings += [f"{out}: {x}" for x in w]
    return {(d["scene"], d["renderer"]): d for d in recs}


def _num(v) -> float | None:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return None
    return float(v)


def compare(old: Path, new: Path, threshold: float = 0.1) -> Comparison:
    cmp = Comparison(Path(old), Path(new))
    a, b = _records(old, cmp.warnings), _records(new, cmp.warnings)
    for pair in [*b, *(p for p in a if p not in b)]:
        s, r = pair
        if pair not in a:
            cmp.changes.append(Change(s, r, "added", new=b[pair]["verdict"]))
            continue
        if pair not in b:
            cmp.changes.append(Change(s, r, "removed", old=a[pair]["verdict"]))
            continue
        vo, vn = a[pair]["verdict"], b[pair]["verdict"]
        if vo in PASSING and (vn in FAILURES or vn == "unexpected-pass"):
            msg = str(b[pair].get("message") or "").split("\n")[0]
            cmp.changes.append(Change(s, r, "regression", vo, vn, msg))
        elif (vo in FAILURES or vo == "expected-fail") and vn in PASSING:
            cmp.changes.append(Change(s, r, "fix", vo, vn))
        elif vo != vn:
            cmp.changes.append(Change(s, r, "changed", vo, vn))
        mo, mn = a[pair].get("metrics") or {}, b[pair].get("metrics") or {}
        moved = []
        for k in mo:
            x, y = _num(mo[k]), _num(mn.get(k))
            if x is None or y is None or not (math.isfinite(x) and math.isfinite(y)):
                continue
            if abs(y - x) > threshold * max(abs(x), 1e-9):
                moved.append(f"{k} {x:.6g} -> {y:.6g}")
        if moved:
            cmp.changes.append(Change(s, r, "metric", vo, vn, "; ".join(moved)))
    return cmp


def write_html(cmp: Comparison, path: Path) -> Path:
    """The side-by-side page of the changed pairs (frames as PNG next to the page): per
    pair, the golden, OLD's frame and NEW's frame."""
    from jinja2 import Environment, FileSystemLoader

    from conformance.report import TEMPLATES, slug

    path = Path(path)
    img_dir = path.parent / (path.stem + "_images")
    img_dir.mkdir(parents=True, exist_ok=True)
    rows, pairs = [], {}
    for c in cmp.changes:  # one section per changed pair, with all its changes
        pairs.setdefault((c.scene, c.renderer), []).append(c)
    for i, changes in enumerate(pairs.values()):
        c = changes[0]
        imgs = []
        for label, folder, name in (("golden", cmp.new, "golden"), ("old", cmp.old, c.renderer),
                                    ("new", cmp.new, c.renderer)):
            src = _png(folder, c.scene, name, img_dir / f"{i}_{slug(label)}.png")
            imgs.append({"label": label, "src": f"{img_dir.name}/{src.name}" if src else ""})
        rows.append({"c": c, "changes": changes, "imgs": imgs})
    import base64
    import hashlib

    env = Environment(loader=FileSystemLoader(TEMPLATES), autoescape=True)
    css = env.get_template("report.css").render()
    h = base64.b64encode(hashlib.sha256(css.encode()).digest()).decode()
    csp = f"default-src 'none'; img-src 'self'; style-src 'sha256-{h}'; base-uri 'none'; form-action 'none'"
    html = env.get_template("compare.html").render(cmp=cmp, rows=rows, csp=csp, title=f"{cmp.old} -> {cmp.new}")
    path.write_text(html, encoding="utf-8")
    return path


def _png(out: Path, scene: str, renderer: str, dest: Path) -> Path | None:
    import numpy as np

    from conformance.report.png import encode_png, to_srgb8
    from conformance.runner.loop import safe_name

    f = Path(out) / "frames" / safe_name(scene) / f"{safe_name(renderer)}.npz"
    try:
        with np.load(f, allow_pickle=False) as z:
            color = np.asarray(z["color"], dtype=np.float64)
    except (OSError, KeyError, ValueError):
        return None
    if color.ndim != 3 or color.shape[2] != 3:
        return None
    dest.write_bytes(encode_png(to_srgb8(np.nan_to_num(color))))
    return dest


def summary_line(cmp: Comparison) -> str:
    return (f"baseline {cmp.old / 'results.jsonl'}: {len(cmp.of('regression'))} regression(s), "
            f"{len(cmp.of('fix'))} fix(es), {len(cmp.of('added'))} added, {len(cmp.of('removed'))} removed")


def to_json(cmp: Comparison) -> str:
    return json.dumps([c.__dict__ for c in cmp.changes], indent=1)
