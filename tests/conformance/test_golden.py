"""Goldens: verify passes, regeneration is byte-identical and atomic."""

import json

import pytest

from conformance import golden
from conformance.scene import select_scenes

NAMES = ["triangle_coverage", "cube_depth", "sphere_blinn_phong"]


@pytest.fixture(scope="module")
def scenes():
    return select_scenes(NAMES)


def test_repository_goldens_verify(scenes):
    res = golden.verify(scenes)
    assert all(v.ok for v in res), [(v.scene, v.message) for v in res]
    assert all(v.message == "bit-identical" for v in res)


def test_regenerate_twice_is_byte_identical(scenes, tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    golden.regenerate(scenes, a, log=lambda *_: None)
    golden.regenerate(scenes, b, log=lambda *_: None)
    files_a = sorted(p.name for p in a.iterdir())
    assert files_a == sorted(p.name for p in b.iterdir())
    for name in files_a:
        assert (a / name).read_bytes() == (b / name).read_bytes()
    # and they equal the committed goldens and their manifest entries
    repo = golden.DEFAULT_DIR
    for name in files_a:
        if name != "manifest.json":
            assert (a / name).read_bytes() == (repo / name).read_bytes(), name
    m = json.loads((a / "manifest.json").read_text())
    repo_m = json.loads((repo / "manifest.json").read_text())
    assert all(m["scenes"][n] == repo_m["scenes"][n] for n in NAMES)
    assert set(m["scenes"]) == set(NAMES)
    for e in m["scenes"].values():
        assert {"file", "sha256", "scene_sha256", "oracle_version", "settings"} <= set(e)


def test_regenerate_reports_changes(scenes, tmp_path):
    golden.regenerate(scenes[:1], tmp_path, log=lambda *_: None)
    again = golden.regenerate(scenes[:1], tmp_path, log=lambda *_: None)
    assert [c.status for c in again] == ["unchanged"]


def test_interrupted_regeneration_leaves_previous_goldens_intact(scenes, tmp_path, monkeypatch):
    golden.regenerate(scenes, tmp_path, log=lambda *_: None)
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    calls = {"n": 0}
    real = golden.render

    def dying_render(scene):
        calls["n"] += 1
        if calls["n"] == 2:
            raise KeyboardInterrupt  # as if killed halfway
        f = real(scene)
        f.color[0, 0, 0] += 0.5  # a real change, so new files are written
        return f

    monkeypatch.setattr(golden, "render", dying_render)
    with pytest.raises(KeyboardInterrupt):
        golden.regenerate(scenes, tmp_path, log=lambda *_: None)
    monkeypatch.setattr(golden, "render", real)
    after_manifest = (tmp_path / "manifest.json").read_bytes()
    assert after_manifest == before["manifest.json"]
    for sf in scenes:  # every scene the manifest names is still loadable and unchanged
        frame, why = golden.load_golden(sf, tmp_path)
        assert frame is not None, why
    assert all(v.ok for v in golden.verify(scenes, tmp_path))


def test_stale_and_corrupt_goldens_are_detected(scenes, tmp_path):
    golden.regenerate(scenes[:1], tmp_path, log=lambda *_: None)
    entry = json.loads((tmp_path / "manifest.json").read_text())["scenes"][scenes[0].name]
    (tmp_path / entry["file"]).write_bytes(b"garbage")
    with pytest.raises(golden.GoldenError, match="does not match its sha256"):
        golden.load_golden(scenes[0], tmp_path)


def test_regenerate_rewrites_a_golden_altered_in_place(scenes, tmp_path):
    """A golden's file name holds its hash, but a file altered in place keeps its name:
    regeneration must compare the bytes, not trust the name, and restore them."""
    golden.regenerate(scenes[:1], tmp_path, log=lambda *_: None)
    entry = json.loads((tmp_path / "manifest.json").read_text())["scenes"][NAMES[0]]
    path = tmp_path / entry["file"]
    good = path.read_bytes()
    path.write_bytes(good[:-8] + b"tampered")
    golden.regenerate(scenes[:1], tmp_path, log=lambda *_: None)
    assert path.read_bytes() == good
