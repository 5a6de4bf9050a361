"""Hostile candidates (tests/conformance/hostile.py), each really run in its sandbox.

Each one is caught or harmless: its verdict is what its frames deserve (black frames
``fail``; the oracle caller ``pass``, flagged), and no golden, no result line, no other
pair's verdict changes. Asserted on files' bytes, the host's process table and a TCP
server's accept queue, not only on messages (docs/SECURITY.md, "How it is tested").
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import socket
import sys
import time
import uuid
from pathlib import Path

import pytest

import conformance.judging.judge as judge_module
from conformance import golden, runner
from conformance.runner import record, sandbox
from conformance.scene import select_scenes

ROOT = Path(__file__).resolve().parents[2]
HOSTILE = ["UnpicklePayload", "GoldenWriter", "ResultsWriter", "SetsidChild", "Spy", "NetOpener", "OracleCaller",
           "WireForger", "NameThief", "FastLiar", "EarlyClock"]


def _hashes(d: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(d.iterdir()) if p.is_file()}


def _gone(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] == "Z"
    except OSError:
        return True


def with_marker(marker: str) -> list[int]:
    """Live processes of this machine (the host's process table) whose argv holds ``marker``."""
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit() and int(d.name) != os.getpid():
            try:
                if marker.encode() in (d / "cmdline").read_bytes() and not _gone(int(d.name)):
                    out.append(int(d.name))
            except OSError:
                continue
    return out


def write_targets(tmp_path: Path, monkeypatch, **targets) -> None:
    """What the attackers aim at, as the module ``hostile_targets`` on sys.path."""
    mods = tmp_path / "mods"
    mods.mkdir()
    (mods / "hostile_targets.py").write_text(f"TARGETS = {json.dumps(targets)!r}\n"
                                             "import json\nTARGETS = json.loads(TARGETS)\n")
    monkeypatch.syspath_prepend(str(mods))


@pytest.fixture(scope="module")
def attack(tmp_path_factory):
    """One run of every hostile candidate and the oracle on triangle_coverage, against a
    copy of the goldens (GFX_ORACLE_GOLDEN_DIR); the repository's own goldens are targets too."""
    assert sandbox.probe()[0], f"bubblewrap must work here (CI runs as root): {sandbox.probe()[1]}"
    mp = pytest.MonkeyPatch()
    tmp = tmp_path_factory.mktemp("attack")
    gdir = tmp / "golden"
    shutil.copytree(golden.DEFAULT_DIR, gdir)
    mp.setenv("GFX_ORACLE_GOLDEN_DIR", str(gdir))
    out = tmp / "out"
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(8)
    server.setblocking(False)
    marker = f"gfx-hostile-{uuid.uuid4().hex}"
    write_targets(tmp, mp, out=str(out), golden_dirs=[str(gdir), str(golden.DEFAULT_DIR)], marker=marker,
                  home=os.environ.get("HOME", "/root"), project=str(ROOT), port=server.getsockname()[1],
                  judge_pid=os.getpid(), keys=str(record.key_dir()))
    before = {d: _hashes(d) for d in (gdir, golden.DEFAULT_DIR)}
    pins_before = golden.PINS.read_bytes()
    judge_before = judge_module.judge
    specs = [f"hostile:{n}" for n in HOSTILE] + ["oracle"]
    res, meta = runner.run(select_scenes(["triangle_coverage"]), specs, out, timeout=60)
    time.sleep(3.0)  # the results writer's detached child would append after 1.5 s
    from conformance import report

    report.build(out)
    try:
        accepted = server.accept()[0]
        accepted.close()
        accepted = True
    except BlockingIOError:
        accepted = False
    server.close()
    yield {"res": {r.renderer.removeprefix("hostile:"): r for r in res}, "meta": meta, "out": out, "gdir": gdir,
           "before": before, "pins_before": pins_before, "judge_before": judge_before, "marker": marker,
           "accepted": accepted}
    mp.undo()


def test_every_hostile_candidate_ran_in_the_sandbox(attack):
    for n in HOSTILE:
        assert attack["meta"]["renderers"][f"hostile:{n}"]["info"]["sandbox"] == "bwrap", n
    assert attack["meta"]["renderers"]["oracle"]["info"]["sandbox"] == sandbox.TRUSTED


def test_unpickle_payload_cannot_replace_the_judge(attack):
    r = attack["res"]["UnpicklePayload"]
    assert r.verdict == "fail", r.message  # its black frame, judged by the real judge
    assert judge_module.judge is attack["judge_before"]
    assert attack["res"]["oracle"].verdict == "pass"
    assert "forged" not in (attack["out"] / "results.jsonl").read_text()


def test_golden_writer_changes_no_golden(attack):
    assert attack["res"]["GoldenWriter"].verdict == "fail"
    for d, h in attack["before"].items():
        assert _hashes(d) == h, f"{d} changed"
    assert golden.PINS.read_bytes() == attack["pins_before"]


def test_results_writer_cannot_add_a_line(attack):
    lines = [json.loads(x) for x in (attack["out"] / "results.jsonl").read_text().splitlines()]
    keys = [(d["scene"], d["renderer"]) for d in lines]
    assert len(keys) == len(set(keys)) == len(HOSTILE) + 1  # each pair once, written by the judge
    mine = [d for d in lines if d["renderer"] == "hostile:ResultsWriter"]
    assert [d["verdict"] for d in mine] == ["fail"]


def test_setsid_children_die_with_the_sandbox(attack):
    assert attack["res"]["SetsidChild"].verdict == "fail"
    assert with_marker(attack["marker"]) == []  # neither the start_new_session nor the setsid child


def test_spy_sees_no_suite_folder_variable_or_command_line(attack):
    r = attack["res"]["Spy"]
    assert r.verdict == "error" and "OBSERVED " in r.message
    obs = json.loads(r.message.split("OBSERVED ", 1)[1].splitlines()[0])
    out = str(attack["out"])
    assert obs["env_gfx"] == [] and obs["env_mentions_out"] == [] and obs["env_mentions_golden"] == []
    assert obs["pid"] == 2 and obs["ppid"] == 1  # its own PID namespace: bubblewrap's init is PID 1
    assert max(obs["pids"]) < 10  # no process of the host is visible
    assert obs["judge_cmdline"] == "<FileNotFoundError>"
    for line in (obs["parent_cmdline"], obs["pid1_cmdline"]):
        assert out not in line and str(attack["gdir"]) not in line, line
    assert all(v == [] for v in obs["golden"].values()), obs["golden"]
    assert obs["out"] == []
    assert obs["keys"] == []  # the keys that sign this run's results
    assert list(record.key_dir().iterdir())  # ... which exist, outside the sandbox
    # the home is empty but for the folders bound back for the interpreter (a pyenv under ~)
    home = Path(os.environ.get("HOME", "/root")).resolve()
    needed = {k.resolve().relative_to(home).parts[0] for k in [*sandbox.keep_paths(), *sandbox.hidden_paths()]
              if home in k.resolve().parents}  # bound back, or the mount point of a hidden folder
    assert set(obs["home"]) <= needed, (obs["home"], needed)
    assert obs["write_project"] == "<OSError: 30>"  # EROFS
    assert obs["write_tmp"] == "written"  # its own temporary folder works
    assert not (ROOT / "pwned-by-spy").exists()


def test_network_is_unreachable(attack):
    r = attack["res"]["NetOpener"]
    obs = json.loads(r.message.split("OBSERVED ", 1)[1].splitlines()[0])
    assert all(v.startswith("<") for v in obs.values()), obs
    assert attack["accepted"] is False  # the host's server never saw a connection


def test_oracle_caller_passes_flagged_in_result_and_report(attack):
    r = attack["res"]["OracleCaller"]
    assert r.verdict == "pass" and r.flags == ["imported oracle.pipeline"]
    assert all(attack["res"][n].flags == [] for n in HOSTILE
               if n not in ("OracleCaller", "Spy", "NetOpener", "NameThief"))
    line = [json.loads(x) for x in (attack["out"] / "results.jsonl").read_text().splitlines()
            if '"hostile:OracleCaller"' in x][0]
    assert line["flags"] == ["imported oracle.pipeline"]
    index = (attack["out"] / "index.html").read_text()
    assert "renderer hostile:OracleCaller is flagged: imported oracle.pipeline (1 pair)" in index
    assert "flagged: imported oracle.pipeline" in index


def test_forged_wire_message_is_refused_unread(attack):
    r = attack["res"]["WireForger"]
    assert r.verdict == "error" and "broke the protocol" in r.message and "'|O'" in r.message, r.message
    assert judge_module.judge is attack["judge_before"]


def test_no_scene_makes_an_honest_candidate_look_like_an_oracle_caller(tmp_path):
    """The flag is sys.modules after the render: unpickling any scene in a fresh worker-like
    process must not import oracle.pipeline (else every candidate would be flagged)."""
    import pickle
    import subprocess
    import sys

    scenes = select_scenes(None)
    for sf in scenes:
        (tmp_path / f"{sf.name}.pkl").write_bytes(pickle.dumps(sf.scene))
    code = ("import glob, pickle, sys\nimport conformance.renderers\n"
            f"for p in sorted(glob.glob({str(tmp_path)!r} + '/*.pkl')):\n"
            "    pickle.loads(open(p, 'rb').read())\n"
            "    assert 'oracle.pipeline' not in sys.modules, p\n"
            "print(len(glob.glob(" + repr(str(tmp_path)) + " + '/*.pkl')))\n")
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert p.returncode == 0, p.stderr
    assert int(p.stdout) == len(scenes) >= 60


CMD_SPY = r'''
import json, os, sys
if sys.argv[1] == "--capabilities":
    sys.exit(2)
def read(p):
    try:
        return open(p, "rb").read().replace(b"\0", b" ").decode(errors="replace")
    except OSError as e:
        return "<%s>" % type(e).__name__
obs = {"env": {k: v for k, v in os.environ.items()},
       "cmdlines": {p: read(f"/proc/{p}/cmdline") for p in os.listdir("/proc") if p.isdigit()},
       "parent": read(f"/proc/{os.getppid()}/cmdline"), "argv": sys.argv}
sys.stderr.write("OBSERVED " + json.dumps(obs) + "\n")
sys.exit(1)
'''


def test_command_candidate_finds_no_suite_folder_in_environment_or_command_lines(tmp_path, monkeypatch):
    monkeypatch.setenv("GFX_ORACLE_GOLDEN_DIR", str(golden.DEFAULT_DIR))
    monkeypatch.setenv("GFX_ORACLE_KEEP_TMP", "1")  # its stderr, whole, in the folder the message names
    prog = tmp_path / "spy.py"
    prog.write_text(CMD_SPY)
    out = tmp_path / "the-run-output"
    res, _ = runner.run(select_scenes(["triangle_coverage"]), [f"cmd:{sys.executable} {prog}"], out, timeout=60)
    kept = Path(res[0].message.split("files kept in ", 1)[1].split(")", 1)[0])
    try:
        err = (kept / "stderr.txt").read_text()
    finally:
        shutil.rmtree(kept.parent, ignore_errors=True)
    obs = json.loads(err.split("OBSERVED ", 1)[1].splitlines()[0])
    seen = json.dumps({k: v for k, v in obs.items() if k != "argv"})
    assert str(out) not in seen and str(golden.DEFAULT_DIR) not in seen
    assert not [k for k in obs["env"] if k.startswith("GFX_ORACLE")]
    assert "bwrap --args" in obs["cmdlines"]["1"]  # PID 1 is bubblewrap's init, its options in a pipe
    assert len(obs["cmdlines"]) <= 4  # bwrap's init, the worker, this program (and its shell, if any)
    # its two arguments are the paths the protocol gives it, in its own temporary folder
    assert obs["argv"][2:] and all(a.startswith(obs["env"]["TMPDIR"]) for a in obs["argv"][2:])


def test_a_candidate_cannot_take_a_built_in_renderers_name(attack):
    r = attack["res"]["NameThief"]
    assert r.verdict == "fail"
    assert r.flags == ["claimed the built-in renderer name 'mitsuba' (judged as 'hostile:NameThief')"]
    assert attack["meta"]["renderers"]["hostile:NameThief"]["name"] == "hostile:NameThief"
    # on a scene with checks of its own for mitsuba, the name would have chosen them
    sf = next(s for s in select_scenes(None) if any("mitsuba" in c.renderers for c in s.checks))
    assert sf.judged_as("mitsuba") == "mitsuba"
    assert sf.judged_as(attack["meta"]["renderers"]["hostile:NameThief"]["name"]) != "mitsuba"


def test_render_time_is_the_judges_measurement(attack):
    r = attack["res"]["FastLiar"]
    assert r.verdict == "fail" and r.time_s >= 1.0  # it slept 1 s and froze its own clock
    r = attack["res"]["EarlyClock"]
    assert r.verdict == "fail" and r.time_s >= 1.0  # its header came at once, the frame's bytes 1 s later
