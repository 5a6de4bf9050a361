"""Golden images: the oracle's frame for each scene at the scene's own sampling.

Layout: ``golden/<scene>.<sha12>.npz`` (float32 ``color``, ``depth``, ``mask``: lossless)
and ``golden/manifest.json`` recording per scene its file, the file's sha256, the scene
file's sha256, the oracle version and the settings.

The hashes are also pinned in the installed package: ``conformance/golden/pins.json``
(file name -> sha256 of every golden and reference file, committed with the code;
``golden regenerate`` of the default folder rewrites it). Before a golden is used its
bytes must match the manifest and the pin; a mismatch raises :class:`GoldenError` (the
pair's verdict ``error``, naming the file), never a silent live render. A folder chosen
with ``GFX_ORACLE_GOLDEN_DIR`` may hold files the pins do not name (its own goldens):
those are used, and the reference says "unpinned".

Regeneration is atomic: new files get new content-addressed names (old ones are never
overwritten), the manifest is replaced in one ``os.replace``, and only then are files the
manifest no longer names deleted. Killed at any point, the manifest names a complete,
consistent set.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from conformance.judging.reference import bandlimited
from conformance.scene import SceneFile
from oracle import __version__ as ORACLE_VERSION
from oracle.pipeline import render
from oracle.scene import Frame

DEFAULT_DIR = Path(__file__).resolve().parent.parent.parent / "golden"
MANIFEST = "manifest.json"
FORMAT = 1
PINS = Path(__file__).resolve().parent / "pins.json"


class GoldenError(RuntimeError):
    """A golden file whose bytes do not match its manifest entry or its pin (tampered)."""


def read_pins(path: Path | None = None) -> dict[str, str]:
    """The pinned sha256 of every golden file, by file name (empty when there is no pin file)."""
    path = path or PINS
    try:
        doc = json.loads(path.read_text())
    except FileNotFoundError:
        return {}
    files = doc.get("files") if isinstance(doc, dict) else None
    if not isinstance(files, dict):
        raise GoldenError(f"{path}: not a pin file (expected {{\"format\": 1, \"files\": {{name: sha256}}}})")
    return {str(k): str(v) for k, v in files.items()}


def write_pins(entries: dict, path: Path | None = None) -> None:
    """Pin every file a manifest's ``scenes`` entries name, with its sha256."""
    path = path or PINS
    files = {}
    for e in entries.values():
        files[e["file"]] = e["sha256"]
        if "reference_file" in e:
            files[e["reference_file"]] = e["reference_sha256"]
    doc = {"format": FORMAT, "files": dict(sorted(files.items()))}
    _write_atomic(path, (json.dumps(doc, indent=2, sort_keys=True) + "\n").encode())


def _is_default(root: Path) -> bool:
    try:
        return root.resolve() == DEFAULT_DIR.resolve()
    except OSError:
        return False


def checked_bytes(root: Path, name: str, manifest_sha: str) -> tuple[bytes | None, str]:
    """A golden file's bytes once they match the manifest's sha256 and the pin: ``(bytes,
    "")``, ``(bytes, "unpinned")`` in a non-default folder, ``(None, why)`` when the file is
    missing; raises :class:`GoldenError` on any mismatch."""
    p = root / name
    try:
        if not p.is_file():
            return None, f"golden file {name} is missing"
        data = p.read_bytes()
    except OSError as e:
        return None, f"golden file {name} is unreadable ({e.strerror})"
    sha = hashlib.sha256(data).hexdigest()
    if sha != manifest_sha:
        raise GoldenError(f"golden file {p} does not match its sha256 in {root / MANIFEST} (tampered or torn); "
                          "restore it (git checkout golden/) or run: conformance golden regenerate")
    pinned = read_pins().get(name)
    if pinned is None:
        if _is_default(root):
            raise GoldenError(f"golden file {p} is not pinned in {PINS.name} (the manifest names a file the package "
                              "does not know); restore golden/ or run: conformance golden regenerate")
        return data, "unpinned"
    if pinned != sha:
        raise GoldenError(f"golden file {p} has sha256 {sha[:12]}..., but {PINS.name} pins {pinned[:12]}... "
                          "(tampered); restore it or run: conformance golden regenerate")
    return data, ""


def golden_dir() -> Path:
    return Path(os.environ.get("GFX_ORACLE_GOLDEN_DIR", DEFAULT_DIR))


def frame_bytes(frame: Frame) -> bytes:
    """A frame as deterministic npz bytes (zip entries carry a fixed 1980 timestamp)."""
    buf = io.BytesIO()
    depth = frame.depth if frame.depth is not None else np.full(frame.color.shape[:2], np.inf, np.float32)
    mask = frame.aovs.get("mask", np.isfinite(depth).astype(np.float32))
    np.savez_compressed(buf, color=frame.color.astype(np.float32), depth=depth.astype(np.float32),
                        mask=np.asarray(mask, dtype=np.float32))
    return buf.getvalue()


def load_reference(sf: SceneFile, root: Path | None = None) -> Frame | None:
    """The scene's band-limited reference from the goldens (None if it has none or it is stale)."""
    root = root or golden_dir()
    entry = read_manifest(root).get("scenes", {}).get(sf.name)
    if not entry or "reference_file" not in entry or entry["scene_sha256"] != sf.sha256:
        return None
    data, _ = checked_bytes(root, entry["reference_file"], entry["reference_sha256"])
    return None if data is None else frame_from_bytes(data)


def read_frame(path: Path) -> Frame:
    with np.load(path, allow_pickle=False) as z:
        return Frame(color=z["color"], depth=z["depth"], aovs={"mask": z["mask"]})


def frame_from_bytes(data: bytes) -> Frame:
    """A frame from npz bytes already checked (so the file cannot change between check and use)."""
    with np.load(io.BytesIO(data), allow_pickle=False) as z:
        return Frame(color=z["color"], depth=z["depth"], aovs={"mask": z["mask"]})


def _write_atomic(path: Path, data: bytes) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def read_manifest(root: Path | None = None) -> dict:
    root = root or golden_dir()
    p = root / MANIFEST
    if not p.exists():
        return {"format": FORMAT, "oracle_version": ORACLE_VERSION, "scenes": {}}
    return json.loads(p.read_text())


def settings(sf: SceneFile) -> dict:
    s = sf.scene
    return {"width": s.width, "height": s.height, "samples": s.samples,
            "subpixel_bits": s.subpixel_bits}


def load_golden(sf: SceneFile, root: Path | None = None) -> tuple[Frame | None, str]:
    """The scene's golden frame, or (None, why not): missing or stale (a live render then
    stands in); ``why`` is "unpinned" for a file of a custom folder the pins do not name.
    Raises :class:`GoldenError` when the file's bytes match neither manifest nor pin."""
    root = root or golden_dir()
    entry = read_manifest(root).get("scenes", {}).get(sf.name)
    if entry is None:
        return None, "no golden for this scene"
    if entry["scene_sha256"] != sf.sha256:
        return None, "the scene file changed since its golden was made (run: conformance golden regenerate)"
    data, why = checked_bytes(root, entry["file"], entry["sha256"])
    if data is None:
        return None, why
    return frame_from_bytes(data), why


@dataclass
class Change:
    scene: str
    status: str  # new, changed, unchanged
    max_abs: float = 0.0
    changed_px: int = 0


def _holds(path: Path, sha: str) -> bool:
    """Whether ``path`` is a regular file whose bytes hash to ``sha`` (a content-addressed
    name alone is no proof: a file altered in place keeps its name)."""
    try:
        return path.is_file() and hashlib.sha256(path.read_bytes()).hexdigest() == sha
    except OSError:
        return False


def regenerate(scenes: list[SceneFile], root: Path | None = None, log=print) -> list[Change]:
    """Re-render goldens for ``scenes``, say what changed, and swap them in atomically."""
    root = root or golden_dir()
    root.mkdir(parents=True, exist_ok=True)
    manifest = read_manifest(root)
    entries = dict(manifest.get("scenes", {}))
    changes = []
    for sf in scenes:
        frame = render(sf.scene)
        data = frame_bytes(frame)
        sha = hashlib.sha256(data).hexdigest()
        fname = f"{sf.name}.{sha[:12]}.npz"
        old = entries.get(sf.name)
        if old and old["sha256"] == sha:
            ch = Change(sf.name, "unchanged")
        elif old and (root / old["file"]).exists():
            prev = read_frame(root / old["file"])
            if prev.color.shape == frame.color.shape:
                d = np.abs(prev.color.astype(np.float64) - frame.color).max(axis=-1)
                ch = Change(sf.name, "changed", float(d.max()), int(np.count_nonzero(d)))
            else:
                ch = Change(sf.name, "changed", float("inf"), frame.color.shape[0] * frame.color.shape[1])
        else:
            ch = Change(sf.name, "new")
        if not _holds(root / fname, sha):
            _write_atomic(root / fname, data)
        entries[sf.name] = {"file": fname, "sha256": sha, "scene_sha256": sf.sha256,
                            "oracle_version": ORACLE_VERSION, "settings": settings(sf)}
        kind = sf.raw.get("reference", "none")
        if kind != "none":
            # the band-limited reference beside the like-for-like golden (conformance.judging.reference)
            ref_data = frame_bytes(bandlimited(sf.scene, kind))
            ref_sha = hashlib.sha256(ref_data).hexdigest()
            ref_name = f"{sf.name}.ref.{ref_sha[:12]}.npz"
            if not _holds(root / ref_name, ref_sha):
                _write_atomic(root / ref_name, ref_data)
            entries[sf.name].update(reference=kind, reference_file=ref_name, reference_sha256=ref_sha)
        changes.append(ch)
        extra = f" (max |diff| {ch.max_abs:.3g}, {ch.changed_px} px)" if ch.status == "changed" else ""
        log(f"golden {sf.name}: {ch.status}{extra}")
    new_manifest = {"format": FORMAT, "oracle_version": ORACLE_VERSION,
                    "scenes": dict(sorted(entries.items()))}
    _write_atomic(root / MANIFEST, (json.dumps(new_manifest, indent=2, sort_keys=True) + "\n").encode())
    if _is_default(root):
        write_pins(new_manifest["scenes"])
    keep = {e["file"] for e in entries.values()} | {e["reference_file"] for e in entries.values()
                                                     if "reference_file" in e} | {MANIFEST}
    for p in root.glob("*.npz"):
        if p.name not in keep:
            p.unlink()
    return changes


@dataclass
class Verification:
    scene: str
    ok: bool
    message: str


def verify(scenes: list[SceneFile], root: Path | None = None, tolerance: float = 0.0) -> list[Verification]:
    """Check each golden exists, is intact and current, and equals a fresh oracle render.

    ``tolerance`` is the max absolute color difference allowed (0: bit-identical; the
    oracle is deterministic on one machine, so any difference is a real change).
    """
    out = []
    for sf in scenes:
        try:
            frame, why = load_golden(sf, root)
        except GoldenError as e:
            out.append(Verification(sf.name, False, str(e)))
            continue
        if frame is None:
            out.append(Verification(sf.name, False, why))
            continue
        fresh = render(sf.scene)
        if fresh.color.shape != frame.color.shape:
            out.append(Verification(sf.name, False, f"shape {fresh.color.shape} != golden {frame.color.shape}"))
            continue
        d = float(np.abs(fresh.color.astype(np.float64) - frame.color).max())
        same_depth = np.array_equal(np.nan_to_num(fresh.depth, posinf=-1), np.nan_to_num(frame.depth, posinf=-1))
        if d == 0.0 and same_depth:
            out.append(Verification(sf.name, True, "bit-identical"))
        elif d <= tolerance:
            out.append(Verification(sf.name, True, f"max |diff| {d:.3g} <= {tolerance:g}"))
        else:
            out.append(Verification(sf.name, False, f"max |diff| {d:.3g} > {tolerance:g}"
                                    f"{'' if same_depth else '; depth differs'}"))
    return out
