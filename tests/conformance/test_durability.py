"""Durability and isolation: faulty candidates, SIGKILL and --resume, atomic goldens,
determinism across processes."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conformance import runner
from conformance.scene import select_scenes

ROOT = Path(__file__).resolve().parents[2]
HERE = Path(__file__).resolve().parent
SCENES = ["triangle_coverage", "cube_depth", "barycentric_colors", "jaggies_point", "fan_shared_edges"]


def _env():
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(HERE), str(ROOT), env.get("PYTHONPATH", "")])
    return env


def test_crashing_leaking_and_huge_candidates_are_errors_and_the_run_goes_on(tmp_path, monkeypatch):
    monkeypatch.setenv("GFX_ORACLE_WORKER_MEMORY_GB", "2")
    monkeypatch.setattr(runner.worker, "MEMORY_LIMIT", 2 * 2**30)
    specs = ["candidates:Segfaults", "candidates:LeaksMemory", "candidates:HugeImage", "candidates:NegativeColors",
             "candidates:Good"]
    t0 = time.monotonic()
    res, _ = runner.run(select_scenes(SCENES[:2]), specs, tmp_path, timeout=60)
    by = {(r.scene, r.renderer): r for r in res}
    seg = by[("triangle_coverage", "candidates:Segfaults")]
    assert seg.verdict == "crash" and "crashed (exit code -11)" in seg.message
    leak = by[("triangle_coverage", "candidates:LeaksMemory")]
    assert leak.verdict in ("error", "crash") and ("MemoryError" in leak.message or "crashed" in leak.message)
    huge = by[("triangle_coverage", "candidates:HugeImage")]
    assert huge.verdict == "error" and "expected (128, 128, 3)" in huge.message
    neg = by[("triangle_coverage", "candidates:NegativeColors")]
    assert neg.verdict == "fail" and "negative values" in neg.message
    assert all(by[(s, "candidates:Good")].verdict == "pass" for s in SCENES[:2])
    # the crashing worker was restarted: its second scene also got a verdict
    assert by[("cube_depth", "candidates:Segfaults")].verdict == "crash"
    assert time.monotonic() - t0 < 120


def _comparable(path: Path) -> dict:
    out = {}
    for line in path.read_text().splitlines():
        d = json.loads(line)
        for k in ("time_s", "seq", "mac"):  # when, in which order and under which run's key
            d.pop(k)
        out[(d["scene"], d["renderer"])] = d
    return out


def test_sigkill_then_resume_finishes_without_redoing_and_matches_an_uninterrupted_run(tmp_path):
    args = [sys.executable, "-m", "conformance.cli", "run", "--renderer", "candidates:Slow,oracle"]
    for s in SCENES:
        args += ["--scene", s]
    full = tmp_path / "full"
    subprocess.run([*args, "--out", str(full)], env=_env(), cwd=ROOT, check=True, capture_output=True, timeout=300)
    out = tmp_path / "killed"
    p = subprocess.Popen([*args, "--out", str(out)], env=_env(), cwd=ROOT, stdout=subprocess.DEVNULL,
                         stderr=subprocess.DEVNULL, start_new_session=True)
    results = out / "results.jsonl"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        if results.exists() and len(results.read_text().splitlines()) >= 2:
            break
        time.sleep(0.05)
    os.killpg(p.pid, signal.SIGKILL)  # the run and its workers, mid-run
    p.wait()
    before = results.read_text().splitlines()
    assert 2 <= len(before) < 2 * len(SCENES), "killed mid-run"
    done_before = {(json.loads(x)["scene"], json.loads(x)["renderer"]) for x in before if x.strip().endswith("}")}
    r = subprocess.run([*args, "--out", str(out), "--resume"], env=_env(), cwd=ROOT, capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    after = _comparable(results)
    assert after == _comparable(full / "results.jsonl")
    # the finished pairs were not redone: their lines are the first lines, unchanged
    kept = results.read_text().splitlines()[: len(done_before)]
    assert {(json.loads(x)["scene"], json.loads(x)["renderer"]) for x in kept} == done_before
    assert f"[{2 * len(SCENES) - len(done_before)}/{2 * len(SCENES) - len(done_before)}]" in r.stderr


def test_torn_last_line_is_dropped_on_resume(tmp_path):
    sc = select_scenes(SCENES[:2])
    runner.run(sc, ["oracle"], tmp_path)
    lines = (tmp_path / "results.jsonl").read_text().splitlines()
    (tmp_path / "results.jsonl").write_text(lines[0] + "\n" + lines[1][:25])  # killed mid-write
    res, _ = runner.run(sc, ["oracle"], tmp_path, resume=True)
    assert [r.verdict for r in res] == ["pass", "pass"]
    assert len((tmp_path / "results.jsonl").read_text().splitlines()) == 2


def test_golden_regeneration_killed_at_any_point_leaves_a_consistent_set(tmp_path):
    from conformance import golden

    gdir = tmp_path / "golden"
    env = {**_env(), "GFX_ORACLE_GOLDEN_DIR": str(gdir)}
    cmd = [sys.executable, "-m", "conformance.cli", "golden", "regenerate", "--scene", "cube_depth",
           "--scene", "sphere_blinn_phong", "--scene", "triangle_coverage"]
    subprocess.run(cmd, env=env, cwd=ROOT, check=True, capture_output=True, timeout=120)
    scenes = select_scenes(["cube_depth", "sphere_blinn_phong", "triangle_coverage"])
    for delay in (0.3, 0.6, 0.9, 1.2, 1.5):
        p = subprocess.Popen(cmd, env=env, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        time.sleep(delay)
        p.send_signal(signal.SIGKILL)
        p.wait()
        res = golden.verify(scenes, gdir)
        assert all(v.ok for v in res), [(v.scene, v.message) for v in res]
        names = {e["file"] for e in json.loads((gdir / "manifest.json").read_text())["scenes"].values()}
        assert names <= {q.name for q in gdir.glob("*.npz")}


def test_oracle_output_is_bit_identical_across_processes(tmp_path):
    code = ("import sys, hashlib; from conformance.scene import load_scene; from oracle.pipeline import render;"
            "f = render(load_scene(sys.argv[1]).scene);"
            "print(hashlib.sha256(f.color.tobytes() + f.depth.tobytes()).hexdigest())")
    for scene in ("sphere_msaa4", "texture_minification_ewa", "shadow_directional_map"):
        digests = {subprocess.run([sys.executable, "-c", code, scene], env=_env(), cwd=ROOT, capture_output=True,
                                  text=True, check=True, timeout=120).stdout.strip() for _ in range(2)}
        assert len(digests) == 1


@pytest.mark.parametrize("name", ["<script>alert(1)</script>", "x; touch /tmp/gfx_pwned", "../../escape",
                                  "<img src=x onerror=alert(1)>", "x; touch gfx_pwned", ".hidden", "a\\b"])
def test_hostile_scene_names_stay_inside_the_output_folder(name, tmp_path):
    from conformance.scene import SceneError, parse_scene

    text = (ROOT / "conformance/scenes/triangle_coverage.toml").read_text()
    if any(x in name for x in ("/", "\\", "..")) or name.startswith("."):  # could leave a folder: refused at load
        with pytest.raises(SceneError, match="field 'name'"):
            parse_scene(f'name = {json.dumps(name)}\n' + text, str(tmp_path / "s.toml"))
        return
    sf = parse_scene(f'name = {json.dumps(name)}\n' + text, str(tmp_path / "s.toml"))
    runner.run([sf], ["oracle"], tmp_path / "out")
    made = [p.resolve() for p in (tmp_path / "out").rglob("*")]
    assert all(str(p).startswith(str((tmp_path / "out").resolve())) for p in made)
    assert not Path("/tmp/gfx_pwned").exists() and not Path("gfx_pwned").exists()
