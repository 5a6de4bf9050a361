"""Golden hashes pinned in the package (conformance/golden/pins.json)."""

from __future__ import annotations

import hashlib
import io
import json
import shutil

import numpy as np
import pytest

from conformance import golden, runner
from conformance.scene import select_scenes


def test_pins_name_every_file_of_the_committed_manifest_with_its_bytes_sha256():
    pins = golden.read_pins()
    man = golden.read_manifest(golden.DEFAULT_DIR)["scenes"]
    want = {}
    for e in man.values():
        want[e["file"]] = e["sha256"]
        if "reference_file" in e:
            want[e["reference_file"]] = e["reference_sha256"]
    assert pins == want
    for name, sha in pins.items():  # and each pin is the sha256 of the file's bytes
        assert hashlib.sha256((golden.DEFAULT_DIR / name).read_bytes()).hexdigest() == sha, name


def _black_npz(h: int, w: int) -> bytes:
    buf = io.BytesIO()
    np.savez_compressed(buf, color=np.zeros((h, w, 3), np.float32), depth=np.full((h, w), np.inf, np.float32),
                        mask=np.zeros((h, w), np.float32))
    return buf.getvalue()


def _poison(gdir, scene: str) -> str:
    """Overwrite a golden with a black frame and make the manifest agree (the attack)."""
    man = json.loads((gdir / "manifest.json").read_text())
    e = man["scenes"][scene]
    data = _black_npz(e["settings"]["height"], e["settings"]["width"])
    (gdir / e["file"]).write_bytes(data)
    e["sha256"] = hashlib.sha256(data).hexdigest()
    (gdir / "manifest.json").write_text(json.dumps(man))
    return e["file"]


def test_a_poisoned_golden_is_an_error_for_every_pair_naming_the_file(tmp_path, monkeypatch):
    gdir = tmp_path / "golden"
    shutil.copytree(golden.DEFAULT_DIR, gdir)
    fname = _poison(gdir, "triangle_coverage")
    monkeypatch.setenv("GFX_ORACLE_GOLDEN_DIR", str(gdir))
    scenes = select_scenes(["triangle_coverage", "cube_depth"])
    res, _ = runner.run(scenes, ["oracle", "candidates:NoDepth"], tmp_path / "out", timeout=60)
    by = {(r.scene, r.renderer): r for r in res}
    for spec in ("oracle", "candidates:NoDepth"):
        r = by[("triangle_coverage", spec)]
        assert r.verdict == "error" and fname in r.message and "pins" in r.message, r.message
    assert by[("cube_depth", "oracle")].verdict == "pass"  # the other scene's golden is intact
    assert by[("cube_depth", "oracle")].reference == "golden"


def test_an_unpinned_file_in_the_default_folder_is_an_error(tmp_path, monkeypatch):
    gdir = tmp_path / "golden"
    shutil.copytree(golden.DEFAULT_DIR, gdir)
    monkeypatch.setattr(golden, "DEFAULT_DIR", gdir)
    monkeypatch.setenv("GFX_ORACLE_GOLDEN_DIR", str(gdir))
    man = json.loads((gdir / "manifest.json").read_text())
    e = man["scenes"]["triangle_coverage"]
    data = _black_npz(e["settings"]["height"], e["settings"]["width"])
    e["file"], e["sha256"] = "triangle_coverage.000000000000.npz", hashlib.sha256(data).hexdigest()
    (gdir / e["file"]).write_bytes(data)
    (gdir / "manifest.json").write_text(json.dumps(man))
    sf = select_scenes(["triangle_coverage"])[0]
    with pytest.raises(golden.GoldenError, match=r"triangle_coverage\.000000000000\.npz is not pinned"):
        golden.load_golden(sf)
    v = golden.verify([sf])[0]
    assert not v.ok and "is not pinned" in v.message


def test_regenerate_of_the_default_folder_rewrites_the_pins(tmp_path, monkeypatch):
    gdir = tmp_path / "golden"
    monkeypatch.setattr(golden, "DEFAULT_DIR", gdir)
    monkeypatch.setattr(golden, "PINS", tmp_path / "pins.json")
    sf = select_scenes(["triangle_coverage"])[0]
    golden.regenerate([sf], gdir, log=lambda *_: None)
    pins = json.loads((tmp_path / "pins.json").read_text())["files"]
    (name,) = [p.name for p in gdir.glob("*.npz")]
    assert pins == {name: hashlib.sha256((gdir / name).read_bytes()).hexdigest()}
    assert golden.load_golden(sf, gdir)[1] == ""  # pinned: usable without a note
