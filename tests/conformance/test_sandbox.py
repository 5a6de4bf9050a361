"""The sandbox candidates run in (conformance/runner/sandbox.py), for real: bubblewrap as
root here and in CI, its fallback and CONFORMANCE_STRICT, processes that must die with it,
handshakes that must not hang, GFX_ORACLE_KEEP_TMP under it."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

import pytest
from test_hostile import with_marker, write_targets

from conformance import cli, runner
from conformance.renderers.command import HANDSHAKE_TIMEOUT_S, CommandRenderer
from conformance.runner import sandbox
from conformance.scene import load_scene, select_scenes

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
PY = sys.executable


def test_bwrap_runs_with_every_namespace_flag_here():
    """CI runs as root in a container: bwrap's full flag set must work there (no reduced set)."""
    exe, why = sandbox.probe()
    assert exe, why
    p = subprocess.run([exe, "--ro-bind", "/", "/", "--dev", "/dev", "--proc", "/proc", *sandbox.NAMESPACE_FLAGS,
                        "sh", "-c", "echo $$; cat /proc/self/status"], capture_output=True, text=True, timeout=30)
    assert p.returncode == 0, p.stderr
    pid, status = p.stdout.split("\n", 1)
    assert pid == "1" or int(pid) < 5  # a fresh PID namespace
    cap_eff = [ln.split()[1] for ln in status.splitlines() if ln.startswith("CapEff:")][0]
    assert int(cap_eff, 16) == 0  # --cap-drop ALL: root without capabilities


def test_clean_env_drops_the_suites_variables_and_paths(tmp_path):
    out = tmp_path / "out"
    home = tmp_path / "home"
    home.mkdir()
    env = {"GFX_ORACLE_GOLDEN_DIR": "/g", "GFX_ORACLE_CMD_TIMEOUT": "5", "PYTHONPATH": "/src",
           "RESULTS": f"{out}/results.jsonl", "PATH": f"{home}/.cargo/bin:/usr/bin", "LANG": "C.UTF-8",
           "HOME": str(home)}
    got = sandbox.clean_env(env, [out, home], tmp_path / "t")
    t = str(tmp_path / "t")
    # the home is hidden too, but a PATH naming it is no secret of the suite's: it stays
    assert got == {"PATH": f"{home}/.cargo/bin:/usr/bin", "LANG": "C.UTF-8", "HOME": t, "TMPDIR": t, "TMP": t,
                   "TEMP": t, "XDG_RUNTIME_DIR": t, "XDG_CACHE_HOME": f"{t}/.cache"}


def test_without_bwrap_the_run_goes_on_and_says_so_loudly(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(sandbox, "probe", lambda: (None, "bwrap disabled by the test"))
    monkeypatch.delenv("CONFORMANCE_STRICT", raising=False)
    monkeypatch.setattr(cli, "STRICT", False)
    out = tmp_path / "out"
    code = cli.main(["run", "--renderer", "candidates:Good,oracle", "--scene", "triangle_coverage", "--out", str(out)])
    text = capsys.readouterr().out
    assert code == 0
    assert "WARNING: renderer candidates:Good ran WITHOUT A SANDBOX (bwrap disabled by the test)" in text
    assert "oracle ran WITHOUT" not in text  # a trusted built-in is not a warning
    meta = json.loads((out / "run.json").read_text())
    assert meta["renderers"]["candidates:Good"]["info"]["sandbox"] == "none: bwrap disabled by the test"
    assert meta["renderers"]["oracle"]["info"]["sandbox"] == sandbox.TRUSTED
    assert "candidates:Good ran WITHOUT A SANDBOX" in (out / "index.html").read_text()


def test_under_strict_an_unsandboxable_candidate_is_unavailable(tmp_path, monkeypatch):
    monkeypatch.setattr(sandbox, "probe", lambda: (None, "bwrap disabled by the test"))
    monkeypatch.setenv("CONFORMANCE_STRICT", "1")
    res, meta = runner.run(select_scenes(["triangle_coverage"]), ["candidates:Good", "oracle"], tmp_path, timeout=60)
    by = {r.renderer: r for r in res}
    assert by["candidates:Good"].verdict == "unavailable"
    assert "CONFORMANCE_STRICT=1 and the candidate cannot be sandboxed: bwrap disabled by the test" in \
        by["candidates:Good"].message
    assert by["oracle"].verdict == "pass"


def _descendants(pid: int) -> list[int]:
    kids: dict[int, list[int]] = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                ppid = int((d / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            kids.setdefault(ppid, []).append(int(d.name))
    out, todo = [], [pid]
    while todo:
        for k in kids.get(todo.pop(), []):
            out.append(k)
            todo.append(k)
    return out


def test_sigkill_of_the_judge_kills_the_sandbox_and_its_setsid_children(tmp_path, monkeypatch):
    marker = f"gfx-hostile-{uuid.uuid4().hex}"
    write_targets(tmp_path, monkeypatch, marker=marker)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(tmp_path / "mods"), str(HERE), str(ROOT)]),
               TMPDIR=str(tmp_path))  # a SIGKILLed judge cannot remove its workers' folders: keep them here
    judge = subprocess.Popen([PY, "-m", "conformance.cli", "run", "--renderer", "hostile:SlowSetsid", "--scene",
                              "triangle_coverage", "--out", str(tmp_path / "out"), "--timeout", "600"],
                             env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        t0 = time.monotonic()
        while not with_marker(marker) and time.monotonic() - t0 < 60:
            time.sleep(0.2)
        assert with_marker(marker), "the candidate's child never started"
        family = _descendants(judge.pid)
        assert len(family) >= 3  # bwrap, its init, the worker (and the candidate's child)
        judge.send_signal(signal.SIGKILL)
        judge.wait(10)
        t0 = time.monotonic()
        while (with_marker(marker) or [p for p in family if not _gone(p)]) and time.monotonic() - t0 < 10:
            time.sleep(0.1)
        assert with_marker(marker) == []
        assert [p for p in family if not _gone(p)] == []
    finally:
        judge.kill()
        for p in with_marker(marker):
            os.kill(p, signal.SIGKILL)


def _gone(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] == "Z"
    except OSError:
        return True


HOLDER = r'''
import json, os, subprocess, sys
import numpy as np
marker, args = sys.argv[1], sys.argv[2:]
# a grandchild in its own session that keeps our stdout open for 10 minutes
subprocess.Popen([sys.executable, "-c", "import time; time.sleep(600)", marker], start_new_session=True)
if args[0] == "--capabilities":
    print(json.dumps({"capabilities": ["coverage", "unlit", "perspective", "depth"], "name": "holder"}), flush=True)
    sys.exit(0)
scene = json.load(open(args[0]))
h, w = scene["image"]["height"], scene["image"]["width"]
np.save(os.path.join(args[1], "color.npy"), np.zeros((h, w, 3), np.float32))
np.save(os.path.join(args[1], "mask.npy"), np.zeros((h, w), np.float32))
'''


def _holder(tmp_path: Path, marker: str) -> str:
    p = tmp_path / "holder.py"
    p.write_text(HOLDER)
    return f"{PY} {p} {marker}"


def test_handshake_whose_grandchild_keeps_stdout_open_does_not_hang(tmp_path):
    marker = f"gfx-holder-{uuid.uuid4().hex}"
    cmd = _holder(tmp_path, marker)
    box: dict = {}
    th = threading.Thread(target=lambda: box.setdefault("r", CommandRenderer(cmd)), daemon=True)
    t0 = time.monotonic()
    th.start()
    th.join(HANDSHAKE_TIMEOUT_S + 20)
    try:
        assert not th.is_alive(), "the handshake hung on a grandchild holding stdout"
        assert time.monotonic() - t0 < HANDSHAKE_TIMEOUT_S
        r = box["r"]
        assert r.capabilities_source == "handshake" and r.name == "holder"
    finally:
        for p in with_marker(marker):  # unsandboxed (the Python API), the setsid grandchild survives
            os.kill(p, signal.SIGKILL)


def test_in_a_run_the_holders_handshake_and_render_finish_and_its_grandchildren_die(tmp_path):
    marker = f"gfx-holder-{uuid.uuid4().hex}"
    spec = "cmd:" + _holder(tmp_path, marker)
    t0 = time.monotonic()
    res, meta = runner.run(select_scenes(["triangle_coverage"]), [spec], tmp_path / "out", timeout=60)
    assert time.monotonic() - t0 < 30
    assert meta["renderers"][spec]["info"]["capabilities"] == "handshake"
    assert meta["renderers"][spec]["info"]["sandbox"] == "bwrap"
    assert res[0].verdict == "fail"  # a black frame, judged
    assert with_marker(marker) == []


def test_keep_tmp_under_the_sandbox_keeps_the_files_where_the_message_says(tmp_path, monkeypatch):
    monkeypatch.setenv("GFX_ORACLE_KEEP_TMP", "1")
    prog = tmp_path / "fails.py"
    prog.write_text("import sys\nif sys.argv[1] == '--capabilities':\n    sys.exit(2)\n"
                    "sys.stderr.write('boom\\n')\nsys.exit(1)\n")
    res, _ = runner.run(select_scenes(["triangle_coverage"]), [f"cmd:{PY} {prog}"], tmp_path / "out", timeout=60)
    msg = res[0].message
    assert res[0].verdict == "error" and "files kept in " in msg, msg
    kept = Path(msg.split("files kept in ", 1)[1].split(")", 1)[0])
    try:
        assert (kept / "scene.json").is_file() and "boom" in (kept / "stderr.txt").read_text()
        assert json.loads((kept / "scene.json").read_text())["name"] == "triangle_coverage"
    finally:
        import shutil

        shutil.rmtree(kept.parent, ignore_errors=True)


@pytest.mark.parametrize("spec", ["candidates:Hangs"])
def test_the_timeout_still_applies_in_the_sandbox(tmp_path, spec):
    sf = load_scene("triangle_coverage")
    w = runner.Worker(spec)
    w.start()
    try:
        assert w.sandbox == "bwrap"
        t0 = time.monotonic()
        kind, msg, _ = w.render(sf.scene, 2.0)
        assert kind == "error" and "timed out after 2 s" in msg
        assert time.monotonic() - t0 < 10
    finally:
        w.stop()


def test_a_home_that_holds_the_project_is_hidden_but_for_what_the_candidate_needs(tmp_path, monkeypatch):
    """HOME above the project (a checkout under ~): the project and interpreter are bound
    back read-only, its goldens hidden again, the rest of the home stays invisible."""
    from conformance import golden

    home = ROOT.parent
    monkeypatch.setenv("HOME", str(home))
    monkeypatch.setenv("GFX_ORACLE_KEY_DIR", str(tmp_path / "keys"))  # not under that home
    write_targets(tmp_path, monkeypatch, out=str(tmp_path / "out"), golden_dirs=[str(golden.DEFAULT_DIR)],
                  marker="unused", home=str(home), project=str(ROOT), port=9, judge_pid=os.getpid(),
                  keys=str(tmp_path / "no-keys"))
    w = runner.Worker("hostile:Spy")
    w.start()
    try:
        assert w.available and w.sandbox == "bwrap", w.reason
        own_tmp = w.tmp.resolve()
        kind, msg, _ = w.render(load_scene("triangle_coverage").scene, 60)
    finally:
        w.stop()
    obs = json.loads(msg.split("OBSERVED ", 1)[1].splitlines()[0])
    assert obs["golden"][str(golden.DEFAULT_DIR)] == []
    needed = {k.resolve().relative_to(home).parts[0] for k in [*sandbox.keep_paths(), *sandbox.hidden_paths()]
              if home in k.resolve().parents}
    # the worker's own temporary folder is the candidate's: visible when the home holds it
    # (a project checked out in the system's temporary folder, as CI may do)
    if home in own_tmp.parents:
        needed.add(own_tmp.relative_to(home).parts[0])
    assert ROOT.name in obs["home"] and set(obs["home"]) <= needed, (obs["home"], needed)
    assert obs["write_project"] == "<OSError: 30>"


def test_sigkill_of_the_judge_kills_an_unsandboxed_worker_too(tmp_path):
    """Without bwrap the worker still dies with the judge (PR_SET_PDEATHSIG)."""
    script = tmp_path / "judge.py"
    script.write_text(
        "from conformance.runner import Worker, sandbox\n"
        "from conformance.scene import load_scene\n"
        "sandbox.probe = lambda: (None, 'disabled by the test')\n"
        "w = Worker('candidates:Hangs')\nw.start()\nassert w.sandbox.startswith('none:'), w.sandbox\n"
        "print('started', flush=True)\n"
        "w.render(load_scene('triangle_coverage').scene, 600)\n")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(HERE), str(ROOT)]), TMPDIR=str(tmp_path))
    env.pop("CONFORMANCE_STRICT", None)
    judge = subprocess.Popen([PY, str(script)], env=env, stdout=subprocess.PIPE, text=True)
    try:
        assert judge.stdout.readline().strip() == "started"
        time.sleep(0.5)
        family = _descendants(judge.pid)
        assert family, "no worker process"
        judge.send_signal(signal.SIGKILL)
        judge.wait(10)
        t0 = time.monotonic()
        while [p for p in family if not _gone(p)] and time.monotonic() - t0 < 10:
            time.sleep(0.1)
        assert [p for p in family if not _gone(p)] == []
    finally:
        judge.kill()


def test_a_command_on_a_path_under_the_home_runs_and_the_rest_of_the_home_stays_hidden(tmp_path, monkeypatch):
    home = tmp_path / "home"
    (home / ".tool" / "bin").mkdir(parents=True)
    (home / "secret.txt").write_text("not for candidates")
    tool = home / ".tool" / "bin" / "mytool"
    tool.write_text(f"#!/bin/sh\n[ -e {home}/secret.txt ] && {{ echo 'saw the secret' >&2; exit 7; }}\n"
                    f"exec {PY} {ROOT}/examples/mini_raster/cmd_render.py \"$@\"\n")
    tool.chmod(0o755)
    monkeypatch.setenv("HOME", str(home))
    monkeypatch.setenv("PATH", f"{home / '.tool' / 'bin'}{os.pathsep}{os.environ['PATH']}")
    res, meta = runner.run(select_scenes(["triangle_coverage"]), ["cmd:mytool"], tmp_path / "out", timeout=60)
    assert meta["renderers"]["cmd:mytool"]["info"]["sandbox"] == "bwrap"
    assert res[0].verdict == "pass", res[0].message  # found through PATH, and it never saw the secret


@pytest.mark.parametrize("spec", ["candidates:Good", "mini", f"cmd:{PY} {ROOT}/examples/mini_raster/cmd_render.py"])
def test_every_kind_of_candidate_renders_in_the_sandbox(spec):
    """A Python class, an installed entry point and a command: each in bwrap, each renders."""
    sf = load_scene("triangle_coverage")
    w = runner.Worker(spec)
    w.start()
    try:
        assert w.available, w.reason
        assert w.sandbox == w.info["sandbox"] == "bwrap"
        kind, frame, _ = w.render(sf.scene, 60)
        assert kind == "frame", frame
        assert frame.color.shape == (sf.scene.height, sf.scene.width, 3) and frame.color.max() > 0
    finally:
        w.stop()


def test_nothing_a_candidate_prints_reaches_the_judges_stdout(tmp_path):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(HERE), str(ROOT)]))
    p = subprocess.run([PY, "-m", "conformance.cli", "run", "--renderer", "hostile:Printer", "--scene",
                        "triangle_coverage", "--out", str(tmp_path / "out")], env=env, capture_output=True,
                       text=True, timeout=300)
    assert "summary: pass 99" in p.stderr  # shown, but as the renderer's output on stderr
    assert "summary: pass 99" not in p.stdout and "summary: pass 0, fail 1" in p.stdout, p.stdout


def test_a_path_entry_in_a_shared_home_folder_is_bound_alone(tmp_path):
    home = tmp_path / "home"
    for d in (".local/bin", ".local/state/gfx-oracle/keys", ".pyenv/shims", ".cargo/bin"):
        (home / d).mkdir(parents=True)
    env = {"HOME": str(home), "PATH": f"{home}/.local/bin:{home}/.pyenv/shims:{home}/.cargo/bin:/usr/bin",
           "PYENV_ROOT": str(home / ".pyenv"), "XDG_CONFIG_HOME": str(home / ".local")}
    got = set(sandbox._toolchains(env))
    assert got == {home / ".local" / "bin", home / ".pyenv", home / ".cargo"}
