"""JUnit XML of a run, the test-report format CI systems read (Jenkins, GitLab, GitHub
Actions reporters): the widely used Jenkins/Ant schema (``testsuites`` > ``testsuite`` >
``testcase`` with ``failure`` / ``error`` / ``skipped`` children and ``properties``).

One ``testcase`` per (scene, renderer) pair: ``classname`` is the renderer spec, ``name``
the scene. ``fail`` and ``unexpected-pass`` are ``<failure>`` whose message is the
failing check and its margin (the first line of the verdict's message); ``error``,
``crash`` and ``timeout`` are ``<error>``; ``expected-fail`` is ``<skipped>`` with the
expectation's reason, and so are ``n/a`` and ``unavailable``; ``flake`` passes and says so
in ``<system-out>``. Each case carries the relative link of its scene page in the report
(property ``report``) and its verdict (property ``verdict``).
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from pathlib import Path

FAILURE = ("fail", "unexpected-pass")
ERROR = ("error", "crash", "timeout")
SKIPPED = ("expected-fail", "n/a", "unavailable")


def _page(out: Path, scene: str, renderer: str, junit_dir: Path) -> str:
    from conformance.report import slug

    page = out / "scenes" / f"{slug(scene)}.html"
    return os.path.relpath(page, junit_dir).replace(os.sep, "/") + f"#r-{slug(renderer)}"


def _clean(text: str) -> str:
    """Text without the characters XML 1.0 cannot hold."""
    return "".join(ch for ch in str(text) if ch in "\t\n\r" or (ord(ch) >= 0x20 and ord(ch) not in (0xFFFE, 0xFFFF)))


def write(path: Path, records: list[dict], out: Path, suite: str = "gfx-oracle conformance") -> Path:
    """Write the JUnit file for ``records`` (results of the run in ``out``)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    root = ET.Element("testsuites", name=suite)
    by_renderer: dict[str, list[dict]] = {}
    for d in records:
        by_renderer.setdefault(d["renderer"], []).append(d)
    totals = {"tests": 0, "failures": 0, "errors": 0, "skipped": 0, "time": 0.0}
    for renderer, recs in by_renderer.items():
        ts = ET.SubElement(root, "testsuite", name=f"{suite}: {renderer}")
        counts = {"tests": 0, "failures": 0, "errors": 0, "skipped": 0, "time": 0.0}
        for d in recs:
            t = d.get("time_s") if isinstance(d.get("time_s"), (int, float)) else 0.0
            tc = ET.SubElement(ts, "testcase", classname=_clean(renderer), name=_clean(d["scene"]), time=f"{t:.3f}")
            props = ET.SubElement(tc, "properties")
            ET.SubElement(props, "property", name="verdict", value=str(d["verdict"]))
            ET.SubElement(props, "property", name="report", value=_page(out, d["scene"], renderer, path.parent))
            v, msg = d["verdict"], _clean(d.get("message") or "")
            head = msg.split("\n")[0] or v
            counts["tests"] += 1
            counts["time"] += t
            if v in FAILURE:
                ET.SubElement(tc, "failure", message=f"{v}: {head}", type=v).text = msg
                counts["failures"] += 1
            elif v in ERROR:
                ET.SubElement(tc, "error", message=f"{v}: {head}", type=v).text = msg
                counts["errors"] += 1
            elif v in SKIPPED:
                reason = d.get("expectation") if v == "expected-fail" else head
                ET.SubElement(tc, "skipped", message=_clean(f"{v}: {reason}"))
                counts["skipped"] += 1
            elif v == "flake":
                ET.SubElement(tc, "system-out").text = f"flake: {msg}"
        for k, x in counts.items():
            ts.set(k, f"{x:.3f}" if k == "time" else str(x))
            totals[k] += x
    for k, x in totals.items():
        root.set(k, f"{x:.3f}" if k == "time" else str(x))
    ET.indent(root)
    ET.ElementTree(root).write(path, encoding="utf-8", xml_declaration=True)
    return path
