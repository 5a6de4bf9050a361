"""The pytest plugin: the conformance suite as test items in another project's pytest run."""

from __future__ import annotations

import importlib.util
import json
import os
import shlex
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest

from conformance import pytest_plugin
from conformance.renderers.command import TIMEOUT_ENV
from conformance.scene import select_scenes

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "examples" / "mini_raster"


@pytest.fixture()
def project(tmp_path):
    """A tiny unrelated project with one test of its own."""
    p = tmp_path / "someone_elses_project"
    p.mkdir()
    (p / "pytest.ini").write_text("[pytest]\n")
    (p / "test_own.py").write_text("def test_own():\n    assert 1 + 1 == 2\n")
    return p


def _pytest(project: Path, *args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTEST_", "GFX_ORACLE_"))}
    env["PYTHONPATH"] = os.pathsep.join([str(EXAMPLE), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    return subprocess.run([sys.executable, "-m", "pytest", "-p", "conformance.pytest_plugin",
                           "-p", "no:cacheprovider", *args],
                          cwd=project, env=env, capture_output=True, text=True, timeout=timeout)


def _results(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines()]


def test_plugin_runs_the_suite_from_another_project(project):
    p = _pytest(project, "-v", "--gfx-renderer=oracle", "--gfx-scene=triangle_coverage", "--gfx-scene=cube_depth",
                "-k", "triangle or own")
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    assert "gfx-oracle::test_triangle_coverage[oracle] PASSED" in p.stdout
    assert "test_own.py::test_own PASSED" in p.stdout
    assert "2 passed, 1 deselected" in p.stdout
    out = project / "reports" / "pytest"
    lines = _results(out / "results.jsonl")
    assert [(r["scene"], r["renderer"], r["verdict"]) for r in lines] == [("triangle_coverage", "oracle", "pass")]
    assert lines[0]["thresholds"] and lines[0]["reference"] == "golden"
    assert (out / "index.html").exists() and (out / "scenes" / "triangle_coverage.html").exists()
    meta = json.loads((out / "run.json").read_text())
    assert meta["renderers"]["oracle"]["available"] and [s["name"] for s in meta["scenes"]] == ["triangle_coverage"]
    assert not (out / pytest_plugin.PARTIAL).exists()
    assert f"report: {out / 'index.html'}" in p.stdout


def test_plugin_fails_errors_and_skips_with_the_verdicts_message(project):
    exits3 = f"cmd:{shlex.quote(sys.executable)} -c 'import sys; sys.exit(3)'"
    p = _pytest(project, "-rA", "--gfx-renderer=mini_raster:MiniRasterPixelCorner", f"--gfx-renderer={exits3}",
                "--gfx-scene=triangle_coverage", "--gfx-scene=cube_depth", "--gfx-out=conformance-out",
                "--gfx-timeout=60")
    assert p.returncode == 1, p.stdout[-3000:] + p.stderr[-3000:]
    assert "3 failed, 1 passed, 1 skipped" in p.stdout
    assert "FAILED gfx-oracle::test_triangle_coverage[mini_raster:MiniRasterPixelCorner]" in p.stdout
    assert "fail: triangle_coverage x mini_raster:MiniRasterPixelCorner" in p.stdout
    assert "coverage_diff_px = 111 > max 0" in p.stdout
    assert "error: triangle_coverage x cmd:" in p.stdout and "exited with status 3" in p.stdout
    assert "n/a: cube_depth x cmd:" in p.stdout and "renderer lacks: depth, vertex_color" in p.stdout
    assert "def runtest" not in p.stdout  # the verdict's message, not the plugin's stack
    lines = _results(project / "conformance-out" / "results.jsonl")
    assert [(r["scene"], r["renderer"][:4], r["verdict"]) for r in lines] == [
        ("triangle_coverage", "mini", "fail"), ("triangle_coverage", "cmd:", "error"),
        ("cube_depth", "mini", "fail"), ("cube_depth", "cmd:", "n/a")]
    assert (project / "conformance-out" / "index.html").exists()


def test_without_gfx_renderer_the_plugin_does_nothing(project):
    p = _pytest(project, "-q")
    assert p.returncode == 0 and "1 passed" in p.stdout, p.stdout + p.stderr
    assert not (project / "reports").exists()
    h = _pytest(project, "--help")
    assert "--gfx-renderer=SPEC" in h.stdout and "--gfx-scene" in h.stdout and "--gfx-out" in h.stdout
    bad = _pytest(project, "--gfx-renderer=nosuch")
    assert bad.returncode == 4 and "unknown renderer 'nosuch'" in bad.stderr


class _Config:
    """What GfxSession reads from a pytest config, for the controller or an xdist worker."""

    def __init__(self, root: Path, out: str, scenes: list[str], workerid: str | None = None) -> None:
        self.invocation_params = SimpleNamespace(dir=root)
        self.options = {"gfx_scene": scenes, "gfx_timeout": 60.0, "gfx_out": out, "gfx_expectations": [],
                        "gfx_retries": 0}
        if workerid:
            self.workerinput = {"workerid": workerid}

    def getoption(self, name):
        return self.options[name]


def test_partial_results_from_workers_are_merged_in_order(tmp_path, monkeypatch):
    """The xdist path without xdist: two workers each run some pairs, the controller merges."""
    monkeypatch.setenv(TIMEOUT_ENV, "65")
    names = ["triangle_coverage", "cube_depth"]
    specs = ["oracle", "candidates:NoDepth"]
    controller = pytest_plugin.GfxSession(_Config(tmp_path, "out", names), specs)
    workers = [pytest_plugin.GfxSession(_Config(tmp_path, "out", names, f"gw{i}"), specs) for i in (0, 1)]
    assert controller.is_controller and not any(w.is_controller for w in workers)
    sfs = {sf.name: sf for sf in select_scenes(names)}
    # the scheduler hands out pairs in any order
    plan = [(workers[1], "cube_depth", "oracle"), (workers[0], "triangle_coverage", "candidates:NoDepth"),
            (workers[0], "cube_depth", "candidates:NoDepth"), (workers[1], "triangle_coverage", "oracle")]
    for w, scene, spec in plan:
        item = SimpleNamespace(sf=sfs[scene], spec=spec, user_properties=[])
        try:
            w.run_item(item)
        except pytest.skip.Exception:
            assert (scene, spec) == ("cube_depth", "candidates:NoDepth")
        assert ("verdict", "n/a" if (scene, spec) == ("cube_depth", "candidates:NoDepth") else "pass") \
            in item.user_properties
    for w in workers:
        w.pytest_sessionfinish(None, 0)
    assert sorted(p.name for p in (tmp_path / "out" / pytest_plugin.PARTIAL).iterdir()) == [
        "gw0.renderers.json", "gw0.results.jsonl", "gw1.renderers.json", "gw1.results.jsonl"]
    controller.pytest_sessionfinish(None, 0)
    out = tmp_path / "out"
    got = [(r["scene"], r["renderer"], r["verdict"]) for r in _results(out / "results.jsonl")]
    assert got == [("triangle_coverage", "oracle", "pass"), ("triangle_coverage", "candidates:NoDepth", "pass"),
                   ("cube_depth", "oracle", "pass"), ("cube_depth", "candidates:NoDepth", "n/a")]
    meta = json.loads((out / "run.json").read_text())
    assert set(meta["renderers"]) == set(specs) and (out / "index.html").exists()
    assert "pass 3, n/a 1" in controller.summary


def test_plugin_under_xdist(project):
    from strict import require

    require(importlib.util.find_spec("xdist") is not None, "pytest-xdist: pip install 'gfx-oracle[dev]'")
    p = _pytest(project, "-n", "2", "--gfx-renderer=oracle", "--gfx-renderer=mini_raster:MiniRasterPixelCorner",
                "--gfx-scene=triangle_coverage", "--gfx-scene=cube_depth")
    assert p.returncode == 1, p.stdout[-3000:] + p.stderr[-3000:]
    assert "2 failed, 3 passed" in p.stdout and "INTERNALERROR" not in p.stdout + p.stderr
    lines = _results(project / "reports" / "pytest" / "results.jsonl")
    assert [(r["scene"], r["verdict"]) for r in lines] == [
        ("triangle_coverage", "pass"), ("triangle_coverage", "fail"), ("cube_depth", "pass"), ("cube_depth", "fail")]


def test_a_spec_that_does_not_resolve_fails_its_items_and_a_listed_failure_that_passes_fails(project):
    (project / "exp.toml").write_text('[[expect]]\nscene = "cube_depth"\nrenderer = "oracle"\nverdict = "fail"\n'
                                      'reason = "pretend it is broken"\n')
    p = _pytest(project, "-rfxX", "--gfx-renderer=no_such_module:Renderer", "--gfx-renderer=oracle",
                "--gfx-scene=triangle_coverage", "--gfx-scene=cube_depth", "--gfx-expectations=exp.toml")
    assert p.returncode == 1, p.stdout[-3000:]
    # 2 items of the bad spec + the listed pair that passes fail; the other oracle pair and test_own pass
    assert "3 failed, 2 passed" in p.stdout and "skipped" not in p.stdout
    assert p.stdout.count("No module named 'no_such_module'") >= 2
    assert "unexpected-pass: cube_depth x oracle" in p.stdout
