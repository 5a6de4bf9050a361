"""conformance.judging.memo: a remembered judgement is the live one, keyed by everything it
depends on, kept on disk across processes, never used for a candidate."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys

import numpy as np
import pytest

from conformance.judging import judge as judge_mod
from conformance.judging import memo
from conformance.judging.conventions import Conventions
from conformance.scene import load_scene
from oracle.pipeline import render


@pytest.fixture
def cache_home(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    monkeypatch.delenv(memo.OFF_SWITCH, raising=False)
    monkeypatch.delenv("GFX_ORACLE_DISK_CACHE", raising=False)
    memo.clear_memory()
    yield tmp_path / "cache" / "gfx-oracle" / "judgements"
    memo.clear_memory()


@pytest.fixture
def counted(monkeypatch):
    calls = []
    live = judge_mod.judge

    def counting(*a, **k):
        calls.append(a[1])
        return live(*a, **k)

    monkeypatch.setattr(judge_mod, "judge", counting)
    return calls


def _pair(name="texture_magnification_bilinear"):
    sf = load_scene(name)
    ref = judge_mod.reference(sf)[0]
    return sf, render(sf.scene), ref


def test_remembered_judgement_is_the_live_one_and_survives_the_process(cache_home, counted):
    sf, frame, ref = _pair()
    live = judge_mod.judge(sf, "pyrender", frame, ref)
    counted.clear()
    first = memo.judged(sf, "pyrender", frame, ref, remember=True)
    second = memo.judged(sf, "pyrender", frame, ref, remember=True)
    assert counted == ["pyrender"]  # judged once
    assert json.dumps(first, sort_keys=True) == json.dumps(second, sort_keys=True) == json.dumps(live, sort_keys=True)
    assert len(list(cache_home.glob("*.json"))) == 1
    # a new process reads it from disk: same judgement, judge never called there
    script = (
        "import json, sys\n"
        "from conformance.judging import judge as j, memo\n"
        "from conformance.scene import load_scene\n"
        "from oracle.pipeline import render\n"
        "sf = load_scene('texture_magnification_bilinear')\n"
        "ref = j.reference(sf)[0]\n"
        "frame = render(sf.scene)\n"
        "j.judge = None\n"  # a miss would crash
        "print(json.dumps(memo.judged(sf, 'pyrender', frame, ref, remember=True), sort_keys=True))\n")
    p = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    assert p.stdout.strip() == json.dumps(live, sort_keys=True)


def test_key_covers_frame_reference_scene_renderer_and_conventions(cache_home, counted):
    sf, frame, ref = _pair()
    memo.judged(sf, "pyrender", frame, ref, remember=True)
    changed = frame.color.copy()
    changed[5, 7, 1] += 0.25
    f2 = dataclasses.replace(frame, color=changed)
    r2 = dataclasses.replace(ref, color=changed)
    raw = json.loads(json.dumps(sf.raw))
    raw["checks"][0]["source"] = raw["checks"][0]["source"] + " (edited)"
    sf2 = dataclasses.replace(sf, raw=raw)
    for args in ((sf, "pyrender", f2, ref, None), (sf, "pyrender", frame, r2, None), (sf2, "pyrender", frame, ref, None),
                 (sf, "mitsuba", frame, ref, None),
                 (sf, "pyrender", frame, ref, Conventions(color_format="unorm8", declared=("color_format",)))):
        counted.clear()
        memo.judged(*args, remember=True)
        assert len(counted) == 1, args[1:]
    assert len({memo.key(sf, "pyrender", frame, ref, None), memo.key(sf, "pyrender", f2, ref, None)}) == 2


def test_candidates_and_the_switch_are_always_judged_live(cache_home, counted, monkeypatch):
    sf, frame, ref = _pair("triangle_coverage")
    for _ in range(2):
        memo.judged(sf, "mini", frame, ref, remember=False)
    assert counted == ["mini", "mini"] and not cache_home.exists()
    monkeypatch.setenv(memo.OFF_SWITCH, "off")
    counted.clear()
    for _ in range(2):
        memo.judged(sf, "pyrender", frame, ref, remember=True)
    assert counted == ["pyrender", "pyrender"] and not cache_home.exists()


def test_a_damaged_file_is_a_miss(cache_home, counted):
    sf, frame, ref = _pair("triangle_coverage")
    want = memo.judged(sf, "pyrender", frame, ref, remember=True)
    (path,) = cache_home.glob("*.json")
    for damage in ("{not json", json.dumps({"key": "other", "judgement": ["pass", {}, {}, ""]}),
                   json.dumps({"key": path.stem, "judgement": ["pass", [], {}, ""]})):
        path.write_text(damage)
        memo.clear_memory()
        counted.clear()
        assert memo.judged(sf, "pyrender", frame, ref, remember=True)[:2] == want[:2]
        assert counted == ["pyrender"]


def test_a_remembered_failure_stays_a_failure(cache_home):
    sf, frame, ref = _pair("triangle_coverage")
    bad = dataclasses.replace(frame, color=np.zeros_like(frame.color))
    first = memo.judged(sf, "pyrender", bad, ref, remember=True)
    memo.clear_memory()
    again = memo.judged(sf, "pyrender", bad, ref, remember=True)
    assert first[0] == again[0] == "fail" and first[3] == again[3]
