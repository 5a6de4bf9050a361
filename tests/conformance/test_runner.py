"""The runner and CLI: verdicts, isolation from faulty candidates, exit codes, report."""

import io
import json

import numpy as np
import pytest

from conformance import cli, runner
from conformance.scene import select_scenes

SCENES = ["triangle_coverage", "cube_depth"]


@pytest.fixture(scope="module")
def scenes():
    return select_scenes(SCENES)


def _run(scenes, specs, tmp_path, timeout=60.0):
    results, meta = runner.run(scenes, specs, tmp_path, timeout=timeout)
    return {(r.scene, r.renderer): r for r in results}, meta


def test_oracle_passes_against_goldens_and_streams_results(scenes, tmp_path):
    res, meta = _run(scenes, ["oracle"], tmp_path)
    assert all(r.verdict == "pass" for r in res.values())
    assert all(r.reference == "golden" for r in res.values())
    lines = [json.loads(x) for x in (tmp_path / "results.jsonl").read_text().splitlines()]
    assert len(lines) == 2
    for line in lines:
        assert set(line) >= {"scene", "renderer", "verdict", "metrics", "thresholds", "time_s", "message"}
        for th in line["thresholds"].values():
            assert th["source"]
    assert meta["renderers"]["oracle"]["available"]


def test_the_start_up_says_what_it_waits_for(scenes, tmp_path):
    """Starting the renderers and reading the references take seconds before the first
    pair: each has its line, before the pairs' lines."""
    stream = io.StringIO()
    runner.run(scenes, ["oracle"], tmp_path, progress_stream=stream)
    lines = stream.getvalue().splitlines()
    assert lines[:2] == ["starting 1 renderer(s): oracle", "reading the references of 2 scene(s)"]
    assert len(lines) == 4 and all(x.startswith("[") for x in lines[2:])


def test_faulty_candidates_get_error_and_the_run_goes_on(scenes, tmp_path):
    specs = ["candidates:Raises", "candidates:WrongShape", "candidates:WrongDtype", "candidates:NaNs",
             "candidates:NotAFrame", "candidates:CrashesOnCube", "candidates:Good"]
    res, _ = _run(scenes, specs, tmp_path)
    msg = {k: r.message for k, r in res.items()}
    assert res[("cube_depth", "candidates:Raises")].verdict == "error"
    assert "RuntimeError: candidate bug" in msg[("cube_depth", "candidates:Raises")]
    shape_msg = msg[("triangle_coverage", "candidates:WrongShape")]
    assert "color has shape (128, 129, 3), expected (128, 128, 3)" in shape_msg
    assert "dtype float64, expected float32" in msg[("triangle_coverage", "candidates:WrongDtype")]
    assert "non-finite" in msg[("triangle_coverage", "candidates:NaNs")]
    assert "returned str, not a Frame" in msg[("triangle_coverage", "candidates:NotAFrame")]
    assert "crashed (exit code 3)" in msg[("cube_depth", "candidates:CrashesOnCube")]
    assert res[("cube_depth", "candidates:CrashesOnCube")].verdict == "crash"
    assert res[("cube_depth", "candidates:Raises")].verdict == "error"
    # the crashing worker was restarted for the next scene, and the good one passed all
    assert res[("triangle_coverage", "candidates:CrashesOnCube")].verdict == "pass"
    assert all(res[(s, "candidates:Good")].verdict == "pass" for s in SCENES)


def test_hanging_candidate_times_out(scenes, tmp_path):
    res, _ = _run(scenes[:1], ["candidates:Hangs"], tmp_path, timeout=3.0)
    r = res[("triangle_coverage", "candidates:Hangs")]
    assert r.verdict == "timeout" and "timed out after 3 s" in r.message


def test_capabilities_and_availability(scenes, tmp_path):
    res, _ = _run(scenes, ["candidates:NoDepth", "candidates:Unavailable"], tmp_path)
    assert res[("cube_depth", "candidates:NoDepth")].verdict == "n/a"
    assert "renderer lacks: depth, vertex_color" in res[("cube_depth", "candidates:NoDepth")].message
    assert res[("triangle_coverage", "candidates:NoDepth")].verdict == "pass"
    assert res[("triangle_coverage", "candidates:Unavailable")].verdict == "unavailable"
    assert "apt-get install libfoo1" in res[("triangle_coverage", "candidates:Unavailable")].message


def test_shifted_pixel_center_bug_is_caught(scenes, tmp_path):
    res, _ = _run(scenes, ["candidates:ShiftedPixelCenter"], tmp_path)
    r = res[("triangle_coverage", "candidates:ShiftedPixelCenter")]
    assert r.verdict == "fail" and "coverage_diff_px" in r.message


def test_cli_exit_codes(tmp_path, capsys):
    assert cli.main(["run", "--renderer", "nosuch", "--out", str(tmp_path)]) == 2
    assert "unknown renderer 'nosuch'" in capsys.readouterr().err
    assert cli.main(["run", "--renderer", "oracle", "--scene", "zzz*", "--out", str(tmp_path)]) == 2
    assert cli.main(["run", "--renderer", "oracle", "--scene", "triangle_coverage", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "summary: pass 1" in out and "index.html" in out
    assert (tmp_path / "index.html").exists() and (tmp_path / "scenes" / "triangle_coverage.html").exists()
    assert cli.main(["run", "--renderer", "candidates:Raises", "--scene", "triangle_coverage",
                     "--out", str(tmp_path / "b")]) == 1
    assert cli.main(["report", str(tmp_path / "nothing")]) == 2
    assert cli.main(["report", str(tmp_path)]) == 0


def test_list_json(capsys):
    assert cli.main(["list", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert {s["name"] for s in data["scenes"]} >= set(SCENES)
    oracle = next(r for r in data["renderers"] if r["name"] == "oracle")
    assert oracle["available"] and "coverage" in oracle["capabilities"]
    assert oracle["conventions"]["vertex_precision"] == "float64" and oracle["conventions_error"] == ""


def test_a_renderer_no_check_names_is_held_to_pyrenders_checks():
    """sphere_blinn_phong's checks all name renderers (oracle, pyrender, mitsuba): a candidate
    must still be judged, by pyrender's bars, not by the ``*`` checks alone (min_color)."""
    import dataclasses

    from conformance import golden
    from conformance.scene import load_scene

    sf = load_scene("sphere_blinn_phong")
    assert not any("*" in c.renderers for c in sf.checks)  # the case this guards
    ref, _ = golden.load_golden(sf)
    dim = dataclasses.replace(ref, color=(ref.color * 0.5).astype(np.float32))  # right coverage, wrong shading
    verdict, m, th, msg = runner.judge(sf, "my_candidate", dim, ref)
    assert verdict == "fail" and "ssim" in msg and m["ssim"] < 0.999
    assert "pyrender's check" in th["ssim"]["source"]
    assert [c.metric for c in sf.checks_for("my_candidate")] == [c.metric for c in sf.checks_for("pyrender")]
    assert runner.judge(sf, "my_candidate", ref, ref)[0] == "pass"
    assert sf.judged_as("mitsuba") == "mitsuba" and sf.judged_as("oracle") == "oracle"
