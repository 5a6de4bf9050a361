"""The golden workflow: what a regeneration changes is printed (and previewed) before
anything is replaced; --stale redoes only stale or missing goldens; verify failures
print the command that fixes them. Runs on a private golden folder."""

import hashlib
import json

import numpy as np
import pytest

from conformance import cli, golden
from conformance.scene import load_scene
from oracle.pipeline import render
from oracle.scene import Frame


@pytest.fixture()
def gdir(tmp_path, monkeypatch):
    d = tmp_path / "golden"
    monkeypatch.setenv("GFX_ORACLE_GOLDEN_DIR", str(d))
    return d


def _regen(tmp_path, *args):
    return cli.main(["golden", "regenerate", "--preview", str(tmp_path / "preview.html"), *args])


def test_regenerate_prints_the_change_and_previews_it_before_replacing(gdir, tmp_path, capsys):
    assert _regen(tmp_path, "--scene", "triangle_coverage", "--scene", "cube_depth") == 0
    out = capsys.readouterr().out
    assert "golden triangle_coverage: new" in out and "golden cube_depth: new" in out
    # tamper with one golden: half as bright (a plausible "someone changed the oracle")
    manifest = json.loads((gdir / "manifest.json").read_text())
    entry = manifest["scenes"]["triangle_coverage"]
    fr = golden.read_frame(gdir / entry["file"])
    darker = fr.color * np.float32(0.5)
    data = golden.frame_bytes(Frame(color=darker, depth=fr.depth, aovs={"mask": fr.aovs["mask"]}))
    entry["sha256"] = hashlib.sha256(data).hexdigest()
    entry["file"] = f"triangle_coverage.{entry['sha256'][:12]}.npz"  # content-addressed, as goldens are
    (gdir / entry["file"]).write_bytes(data)
    (gdir / "manifest.json").write_text(json.dumps(manifest))
    # verify: the fresh render differs, and the message says how to fix it
    assert cli.main(["golden", "verify", "--scene", "triangle_coverage"]) == 1
    out = capsys.readouterr().out
    assert "FAIL triangle_coverage" in out and "fix: conformance golden regenerate --scene triangle_coverage" in out
    # regenerate: per golden the max difference and the pixels changed, known from the tampering
    fresh = render(load_scene("triangle_coverage").scene).color
    want_max = float(np.abs(fresh.astype(np.float64) - fresh * np.float32(0.5)).max())
    want_px = int(np.count_nonzero(np.abs(fresh - fresh * np.float32(0.5)).max(axis=-1)))
    assert want_px > 0
    assert _regen(tmp_path, "--scene", "triangle_coverage") == 0
    out = capsys.readouterr().out
    assert f"golden triangle_coverage: changed: max |diff| {want_max:.3g}, {want_px} px changed" in out
    page = (tmp_path / "preview.html").read_text()
    assert page.count("<img") == 3 and "triangle_coverage: changed" in page
    assert "replaced 1 golden" in out
    assert cli.main(["golden", "verify", "--scene", "triangle_coverage", "--scene", "cube_depth"]) == 0


def test_stale_regenerates_only_goldens_whose_scene_changed_or_that_are_missing(gdir, tmp_path, capsys):
    assert _regen(tmp_path, "--scene", "triangle_coverage", "--scene", "cube_depth") == 0
    capsys.readouterr()
    assert _regen(tmp_path, "--stale", "--scene", "triangle_coverage", "--scene", "cube_depth") == 0
    assert "nothing is stale" in capsys.readouterr().out
    manifest = json.loads((gdir / "manifest.json").read_text())
    manifest["scenes"]["cube_depth"]["scene_sha256"] = "0" * 64  # as if the scene file had been edited
    (gdir / "manifest.json").write_text(json.dumps(manifest))
    assert _regen(tmp_path, "--stale", "--scene", "triangle_coverage", "--scene", "cube_depth",
                  "--scene", "fan_shared_edges") == 0
    out = capsys.readouterr().out
    assert "golden cube_depth: unchanged" in out and "golden fan_shared_edges: new" in out
    assert "triangle_coverage" not in out
    after = json.loads((gdir / "manifest.json").read_text())["scenes"]
    assert after["cube_depth"]["scene_sha256"] == load_scene("cube_depth").sha256
    assert "fan_shared_edges" in after
