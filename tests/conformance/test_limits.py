"""Scene loading and the live reference render run under a render's memory and time limits
(conformance/runner/limits.py): going past them is a clean error, never a crash."""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import pytest

from conformance import cli, runner
from conformance.ci import select
from conformance.judging.judge import reference
from conformance.runner import limits
from conformance.scene import load_scene


def test_memory_past_the_limit_is_limit_exceeded_and_the_limit_is_restored(monkeypatch):
    import resource

    before = resource.getrlimit(resource.RLIMIT_AS)
    with pytest.raises(limits.LimitExceeded, match=r"the test block needs more than 0.25 GiB"):
        with limits.limited("the test block", None, memory=2**28):
            np.ones(2**29, dtype=np.uint8)  # 512 MiB > 256 MiB
    assert resource.getrlimit(resource.RLIMIT_AS) == before
    with limits.limited("a small block", None, memory=2**28):
        assert np.ones(2**20, dtype=np.uint8).sum() == 2**20  # 1 MiB fits


def test_time_past_the_limit_is_limit_exceeded():
    t0 = time.monotonic()
    with pytest.raises(limits.LimitExceeded, match=r"the test block took longer than 0.3 s"):
        with limits.limited("the test block", 0.3):
            time.sleep(5)
    assert time.monotonic() - t0 < 2


def test_a_live_reference_past_the_memory_limit_makes_every_pair_an_error(tmp_path, monkeypatch):
    monkeypatch.setenv("GFX_ORACLE_GOLDEN_DIR", str(tmp_path / "no-goldens"))  # no golden: a live render
    monkeypatch.setattr(runner.worker, "MEMORY_LIMIT", 2**26)  # 64 MiB
    sf = load_scene("sphere_msaa4")  # at 1024^2 x 4 samples: float64 arrays of 32 MiB each
    sf = dataclasses.replace(sf, scene=dataclasses.replace(sf.scene, width=1024, height=1024))
    ref, why = reference(sf)
    assert ref is None and why.startswith("no reference: the reference render of sphere_msaa4 needs more than")
    res, _ = runner.run([sf], ["oracle"], tmp_path / "out", timeout=60)
    assert res[0].verdict == "error" and "the reference render of sphere_msaa4" in res[0].message


def test_a_live_reference_past_the_time_limit_is_an_error(tmp_path, monkeypatch):
    monkeypatch.setenv("GFX_ORACLE_GOLDEN_DIR", str(tmp_path / "no-goldens"))
    ref, why = reference(load_scene("sphere_msaa4"), timeout=0.01)
    assert ref is None and "took longer than 0.01 s" in why


def test_scene_loading_past_the_limits_exits_2_with_a_message(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(select, "choose", lambda *args: time.sleep(10))
    t0 = time.monotonic()
    code = cli.main(["run", "--scene", "triangle_coverage", "--timeout", "0.5", "--out", str(tmp_path / "o")])
    assert code == 2 and time.monotonic() - t0 < 5
    assert "loading the scenes took longer than 0.5 s" in capsys.readouterr().err
    monkeypatch.setattr(runner.worker, "MEMORY_LIMIT", 2**28)
    monkeypatch.setattr(select, "choose", lambda *args: np.ones(2**30, dtype=np.uint8))
    code = cli.main(["run", "--scene", "triangle_coverage", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2 and "loading the scenes needs more than 0.25 GiB" in err and "Traceback" not in err


def test_overlapping_blocks_in_threads_restore_the_original_limit():
    import resource
    import threading

    before = resource.getrlimit(resource.RLIMIT_AS)
    inside, go = threading.Event(), threading.Event()

    def other():
        with limits.limited("thread B", None, memory=2**30):
            inside.set()
            go.wait(10)

    th = threading.Thread(target=other)
    with limits.limited("thread A", None, memory=2**30):
        th.start()
        inside.wait(10)
    assert resource.getrlimit(resource.RLIMIT_AS) != before  # B is still inside: its cap holds
    go.set()
    th.join(10)
    assert resource.getrlimit(resource.RLIMIT_AS) == before
