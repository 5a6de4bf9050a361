"""The golden workflow of ``conformance golden``: see what a regeneration changes before it
replaces anything, and get the exact fixing command from ``verify``.

``regenerate`` renders each selected scene with the oracle, prints per golden whether it
is new, changed (max absolute color difference, pixels changed) or unchanged, writes a
preview page with the old and new frame side by side (and their difference), and only
then swaps in the goldens that changed or are new (atomically, as
:func:`conformance.golden.regenerate` does). ``--stale`` selects only goldens whose scene
file changed since the golden was made or that are missing (like Blender's render tests,
which update only failing or new references).
"""

from __future__ import annotations

import shlex
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from conformance import golden
from conformance.scene import SceneFile


@dataclass
class Planned:
    sf: SceneFile
    status: str  # new, changed, unchanged
    max_abs: float
    changed_px: int
    old: np.ndarray | None
    new: np.ndarray


def is_stale(sf: SceneFile, root: Path | None = None) -> bool:
    entry = golden.read_manifest(root).get("scenes", {}).get(sf.name)
    return entry is None or entry.get("scene_sha256") != sf.sha256 or not ((root or golden.golden_dir())
                                                                            / entry.get("file", "")).is_file()


def plan(scenes: list[SceneFile], root: Path | None = None) -> list[Planned]:
    from oracle.pipeline import render

    out = []
    for sf in scenes:
        new = render(sf.scene).color
        try:
            old, _ = golden.load_golden(sf, root)
        except golden.GoldenError:  # bytes that match neither manifest nor pin: read as they are
            old = None
        if old is None:  # stale or missing: compare with the file the manifest names, if any
            entry = golden.read_manifest(root).get("scenes", {}).get(sf.name)
            p = (root or golden.golden_dir()) / entry["file"] if entry else None
            try:
                old = golden.read_frame(p) if p is not None and p.is_file() else None
            except (OSError, ValueError, KeyError):
                old = None
        if old is None:
            out.append(Planned(sf, "new", float("inf"), new.shape[0] * new.shape[1], None, new))
            continue
        oc = old.color
        if oc.shape != new.shape:
            out.append(Planned(sf, "changed", float("inf"), new.shape[0] * new.shape[1], oc, new))
            continue
        d = np.abs(oc.astype(np.float64) - new).max(axis=-1)
        n = int(np.count_nonzero(d))
        out.append(Planned(sf, "changed" if n else "unchanged", float(d.max()), n, oc, new))
    return out


def write_preview(planned: list[Planned], path: Path) -> Path:
    """The old-against-new page of the goldens that change (PNGs beside it)."""
    from conformance.report.png import encode_png, to_srgb8

    path = Path(path)
    img = path.parent / (path.stem + "_images")
    img.mkdir(parents=True, exist_ok=True)
    rows = []
    for i, p in enumerate(x for x in planned if x.status != "unchanged"):
        cells = []
        for label, a in (("old", p.old), ("new", p.new)):
            if a is not None:
                (img / f"{i}_{label}.png").write_bytes(encode_png(to_srgb8(np.nan_to_num(a))))
                cells.append((label, f"{img.name}/{i}_{label}.png"))
        if p.old is not None and p.old.shape == p.new.shape:
            d = np.abs(p.old.astype(np.float64) - p.new).max(axis=-1)
            g = (255 * np.clip(d / max(float(d.max()), 1e-12), 0, 1)).astype(np.uint8)
            (img / f"{i}_diff.png").write_bytes(encode_png(g))
            cells.append(("|old - new| (scaled to its max)", f"{img.name}/{i}_diff.png"))
        rows.append((p, cells))
    from html import escape

    parts = ["<!doctype html><html lang='en'><head><meta charset='utf-8'>",
             "<meta http-equiv='Content-Security-Policy' content=\"default-src 'none'; img-src 'self'\">",
             "<title>golden regeneration preview</title></head><body><h1>Golden regeneration preview</h1>"]
    if not rows:
        parts.append("<p>No golden changes.</p>")
    for p, cells in rows:
        parts.append(f"<h2>{escape(p.sf.name)}: {p.status}</h2><p>max |diff| {p.max_abs:.3g}, "
                     f"{p.changed_px} px changed</p><div>")
        parts += [f"<figure style='display:inline-block'><img src='{escape(src)}' width='256' "
                  f"alt='{escape(label)}'><figcaption>{escape(label)}</figcaption></figure>" for label, src in cells]
        parts.append("</div>")
    parts.append("</body></html>")
    path.write_text("\n".join(parts), encoding="utf-8")
    return path


def regenerate(scenes: list[SceneFile], stale_only: bool = False, preview: Path | None = None,
               root: Path | None = None, log=print) -> int:
    """Plan, print, preview, then replace the goldens that change; exit status 0."""
    if stale_only:
        scenes = [s for s in scenes if is_stale(s, root)]
        if not scenes:
            log("golden: nothing is stale (every golden matches its scene file)")
            return 0
    planned = plan(scenes, root)
    for p in planned:
        extra = (f": max |diff| {p.max_abs:.3g}, {p.changed_px} px changed" if p.status == "changed" else "")
        log(f"golden {p.sf.name}: {p.status}{extra}")
    if preview is not None and any(p.status != "unchanged" for p in planned):
        Path(preview).parent.mkdir(parents=True, exist_ok=True)
        log(f"preview: {write_preview(planned, Path(preview))}")
    todo = [p.sf for p in planned if p.status != "unchanged"]
    if stale_only:  # a stale golden with an unchanged image still needs its manifest entry renewed
        todo = [p.sf for p in planned]
    if todo:
        golden.regenerate(todo, root, log=lambda line: None)
        log(f"golden: replaced {len(todo)} golden(s)")
    return 0


def fix_command(scene: str) -> str:
    return f"conformance golden regenerate --scene {shlex.quote(scene)}"


def verify(scenes: list[SceneFile], root: Path | None = None, log=print) -> int:
    """``golden verify``: one line per golden; each failure with the command that fixes it."""
    res = golden.verify(scenes, root)
    for v in res:
        log(f"{'ok  ' if v.ok else 'FAIL'} {v.scene}: {v.message}")
        if not v.ok:
            log(f"     fix: {fix_command(v.scene)}   (after checking on the preview page that the change is intended)")
    return 0 if all(v.ok for v in res) else 1
