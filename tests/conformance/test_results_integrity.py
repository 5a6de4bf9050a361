"""Results written by the judge alone: signed lines, the output folder's lock, --resume
keyed by content and configuration, Ctrl-C, frame folder names."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conformance import cli, report, runner
from conformance.runner import record
from conformance.scene import select_scenes

ROOT = Path(__file__).resolve().parents[2]
HERE = Path(__file__).resolve().parent
SCENES = ["triangle_coverage", "cube_depth"]


@pytest.fixture(autouse=True)
def _keys(tmp_path, monkeypatch):
    monkeypatch.setenv("GFX_ORACLE_KEY_DIR", str(tmp_path / "keys"))
    monkeypatch.syspath_prepend(str(HERE))


def _env(tmp_path):
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(HERE), str(ROOT), env.get("PYTHONPATH", "")])
    env["GFX_ORACLE_KEY_DIR"] = str(tmp_path / "keys")
    return env


def test_a_forged_line_does_not_override_the_judges_verdict(tmp_path):
    out = tmp_path / "out"
    runner.run(select_scenes(SCENES[:1]), ["ci_candidates:AlwaysWrong"], out)
    path = out / "results.jsonl"
    real = json.loads(path.read_text().splitlines()[0])
    assert real["verdict"] == "fail"
    forged = dict(real, verdict="pass", message="")
    forged_signed_elsewhere = json.loads(record.signed_line(forged, real["seq"] + 1, b"k" * 32))
    with path.open("a") as f:  # what a detached child of the candidate would append
        f.write(json.dumps(forged) + "\n")
        f.write(json.dumps(forged_signed_elsewhere) + "\n")
    warnings = []
    recs = report.load_results(out, warnings)
    assert [(d["scene"], d["verdict"]) for d in recs] == [("triangle_coverage", "fail")]
    assert sum("not signed by the judge" in w for w in warnings) == 2
    report.build(out)
    assert ">fail</a>" in (out / "index.html").read_text()
    # --resume keeps the judge's verdict too, and its final record drops the forged lines
    res, _ = runner.run(select_scenes(SCENES[:1]), ["ci_candidates:AlwaysWrong"], out, resume=True)
    assert [r.verdict for r in res] == ["fail"]
    assert [json.loads(x)["verdict"] for x in path.read_text().splitlines()] == ["fail"]


def test_a_second_run_on_a_locked_folder_exits_2(tmp_path, capsys):
    out = tmp_path / "out"
    with runner.locked(out):
        code = cli.main(["run", "--renderer", "oracle", "--scene", "triangle_coverage", "--out", str(out)])
    assert code == 2
    err = capsys.readouterr().err
    assert f"pid {os.getpid()}" in err and "another run" in err and "Traceback" not in err
    assert not (out / "results.jsonl").exists()
    assert cli.main(["run", "--renderer", "oracle", "--scene", "triangle_coverage", "--out", str(out)]) == 0


def test_resume_refuses_another_configuration_and_redoes_a_changed_scene(tmp_path, capsys):
    out = tmp_path / "out"
    text = (ROOT / "conformance/scenes/triangle_coverage.toml").read_text()
    scene = tmp_path / "triangle_coverage.toml"
    scene.write_text(text)
    base = ["run", "--scene", str(scene), "--scene", "cube_depth", "--out", str(out)]
    assert cli.main([*base, "--renderer", "oracle"]) == 0
    assert cli.main([*base, "--renderer", "oracle,ci_candidates:Toggle", "--resume"]) == 2
    assert "another configuration (renderers" in capsys.readouterr().err
    before = {(d["scene"]): d for d in record.load_results(out / "results.jsonl")}
    # a threshold edited: the image is the same (golden still valid) but the verdict may not be
    scene.write_text(text + '\n[[checks]]\nmetric = "ssim"\nmin = 0.5\nsource = "an extra check"\n')
    res, _ = runner.run(select_scenes([str(scene), "cube_depth"]), ["oracle"], out, resume=True)
    after = {r.scene: r for r in res}
    assert "ssim" in after["triangle_coverage"].thresholds and "ssim" not in before["triangle_coverage"]["thresholds"]
    assert after["cube_depth"].scene_hash == before["cube_depth"]["scene_hash"]
    assert len((out / "results.jsonl").read_text().splitlines()) == 2


@pytest.mark.parametrize("junk", ["garbage\n", "42\n", '{"scene": 1, "renderer": "oracle", "verdict": "pass"}\n',
                                  '{"scene": "cube_depth", "renderer": "oracle", "verdict": "pass", "metrics": 3}\n'])
def test_resume_over_garbage_warns_and_ignores_the_line(tmp_path, junk, capsys):
    out = tmp_path / "out"
    args = ["run", "--renderer", "oracle", "--scene", "triangle_coverage", "--out", str(out)]
    assert cli.main(args) == 0
    with (out / "results.jsonl").open("a") as f:
        f.write(junk)
    capsys.readouterr()
    assert cli.main([*args, "--resume"]) == 0
    cap = capsys.readouterr()
    assert "warning: results.jsonl line 2" in cap.err and "Traceback" not in cap.err
    assert [json.loads(x)["verdict"] for x in (out / "results.jsonl").read_text().splitlines()] == ["pass"]


def test_resume_without_a_run_there_exits_2(tmp_path, capsys):
    (tmp_path / "results.jsonl").write_text("42\n")
    assert cli.main(["run", "--renderer", "oracle", "--scene", "cube_depth", "--out", str(tmp_path), "--resume"]) == 2
    assert "no run.json" in capsys.readouterr().err


def test_ctrl_c_exits_130_keeps_finished_pairs_and_drops_the_pair_in_flight(tmp_path):
    args = [sys.executable, "-m", "conformance.cli", "run", "--renderer", "ci_candidates:Slow",
            "--scene", "triangle_coverage", "--scene", "cube_depth", "--scene", "fan_shared_edges",
            "--out", str(tmp_path / "out")]
    p = subprocess.Popen(args, env=_env(tmp_path), cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True, start_new_session=True)
    results = tmp_path / "out" / "results.jsonl"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not (results.exists() and results.read_text().count("\n") >= 1):
        time.sleep(0.05)
    time.sleep(0.5)  # the second pair is in flight
    os.killpg(p.pid, signal.SIGINT)  # Ctrl-C reaches the whole foreground process group
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130, err
    lines = [json.loads(x) for x in results.read_text().splitlines()]
    assert 1 <= len(lines) < 3
    assert all(d["verdict"] == "pass" for d in lines), lines
    r = subprocess.run([*args, "--resume"], env=_env(tmp_path), cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert [json.loads(x)["verdict"] for x in results.read_text().splitlines()] == ["pass"] * 3


def test_names_that_differ_get_different_frame_folders(tmp_path):
    """Renderer specs hold ':' and '/' (scene names are restricted at load): a name that is
    not file-safe gets a hash, so two names never share a folder."""
    names = ["x y", "x_y", "x:y", "x/y", "pkg.mod:Class", "pkg.mod_Class", "..", "."]
    assert len({runner.safe_name(n) for n in names}) == len(names)
    assert runner.safe_name("x_y") == "x_y" and runner.safe_name("cube_depth") == "cube_depth"
    assert all("/" not in runner.safe_name(n) and not runner.safe_name(n).startswith(".") for n in names)
    runner.run(select_scenes(["cube_depth"]), ["oracle", "ci_candidates:Toggle"], tmp_path / "out")
    files = sorted(p.name for p in (tmp_path / "out" / "frames" / "cube_depth").iterdir())
    assert len(files) == 3 and "oracle.npz" in files and "golden.npz" in files


def test_resume_redoes_pairs_whose_renderer_configuration_changed(tmp_path, monkeypatch):
    """ci_candidates:Toggle reports $CI_CANDIDATE_BREAK in its info(): a changed value is a
    changed renderer configuration, so --resume must not keep the old verdicts."""
    monkeypatch.delenv("CI_CANDIDATE_BREAK", raising=False)
    scenes = select_scenes(SCENES)
    out = tmp_path / "out"
    first, _ = runner.run(scenes, ["ci_candidates:Toggle"], out)
    assert [r.verdict for r in first] == ["pass", "pass"]
    again, _ = runner.run(scenes, ["ci_candidates:Toggle"], out, resume=True)
    assert [(r.config_hash, r.time_s) for r in again] == [(r.config_hash, r.time_s) for r in first]  # kept
    monkeypatch.setenv("CI_CANDIDATE_BREAK", "cube_depth")
    changed, _ = runner.run(scenes, ["ci_candidates:Toggle"], out, resume=True)
    assert {r.scene: r.verdict for r in changed} == {"triangle_coverage": "pass", "cube_depth": "fail"}
    assert all(r.config_hash != first[0].config_hash for r in changed)
    assert len((out / "results.jsonl").read_text().splitlines()) == 2
