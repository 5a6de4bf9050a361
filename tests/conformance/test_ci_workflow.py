"""The suite in a renderer team's CI: expectations, exit codes that cannot lie, retries
and flakes, JUnit, shards and merge, run against run, tags."""

import os
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from conformance import cli, runner
from conformance.ci import select, shards
from conformance.runner import record
from conformance.scene import SceneError, scene_names, select_scenes

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
CHEAP = ["triangle_coverage", "cube_depth", "fan_shared_edges", "barycentric_colors"]


@pytest.fixture(autouse=True)
def _setup(tmp_path, monkeypatch):
    monkeypatch.setenv("GFX_ORACLE_KEY_DIR", str(tmp_path / "keys"))
    monkeypatch.syspath_prepend(str(HERE))
    monkeypatch.delenv("CI_CANDIDATE_BREAK", raising=False)


def _run(tmp_path, name, *args):
    out = tmp_path / name
    return cli.main(["run", "--out", str(out), *args]), out


def _scenes(*names):
    return [a for n in names for a in ("--scene", n)]


# ----------------------------------------------------------------------------- expectations
def test_listed_failures_are_expected_and_removing_a_line_names_the_pair(tmp_path, capsys):
    exp = tmp_path / "exp.toml"
    exp.write_text('renderer = "ci_candidates:AlwaysWrong"\n'
                   '[[expect]]\nscene = "triangle_coverage"\nverdict = "fail"\nreason = "known off-by-one"\n'
                   '[[expect]]\nscene = "fan_*"\nverdict = "fail"\nreason = "same bug"\n')
    args = ["--renderer", "ci_candidates:AlwaysWrong,oracle", *_scenes("triangle_coverage", "fan_shared_edges"),
            "--expectations", str(exp)]
    code, out = _run(tmp_path, "a", *args)
    text = capsys.readouterr().out
    assert code == 0, text
    assert "2 failure(s) were expected" in text and "known off-by-one" in text
    recs = {(d["scene"], d["renderer"]): d for d in record.load_results(out / "results.jsonl")}
    d = recs[("triangle_coverage", "ci_candidates:AlwaysWrong")]
    assert (d["verdict"], d["judged"], d["expectation"]) == ("expected-fail", "fail", "known off-by-one")
    assert recs[("triangle_coverage", "oracle")]["verdict"] == "pass"
    exp.write_text(exp.read_text().split("[[expect]]\nscene = \"fan_*\"")[0])  # one line removed
    code, _ = _run(tmp_path, "b", *args)
    text = capsys.readouterr().out
    assert code == 1
    failing = [line for line in text.splitlines() if line.startswith("  fail ")]
    assert len(failing) == 1 and "fan_shared_edges x ci_candidates:AlwaysWrong" in failing[0]


def test_a_listed_failure_that_passes_is_an_unexpected_pass(tmp_path, capsys):
    exp = tmp_path / "exp.toml"
    exp.write_text('[[expect]]\nscene = "cube_depth"\nrenderer = "oracle"\nverdict = "fail"\nreason = "was broken"\n')
    code, out = _run(tmp_path, "a", "--renderer", "oracle", *_scenes("cube_depth"), "--expectations", str(exp))
    assert code == 1
    assert "unexpected-pass cube_depth x oracle: listed as an expected fail" in capsys.readouterr().out


def test_builtin_expectations_make_pyrender_green_on_far_from_origin(tmp_path, capsys):
    """The shipped pyrender file lists far_from_origin, which fails by design (float32 at 1e6)."""
    from strict import require

    args = ["--renderer", "pyrender", *_scenes("far_from_origin", "triangle_coverage")]
    code, out = _run(tmp_path, "a", *args)
    text = capsys.readouterr().out
    unavailable = [d for d in record.load_results(out / "results.jsonl") if d["verdict"] == "unavailable"]
    require(not unavailable, unavailable[0]["message"] if unavailable else "")
    assert code == 0, text
    assert "1 failure(s) were expected" in text and "far_from_origin x pyrender (fail)" in text
    code, _ = _run(tmp_path, "b", *args, "--no-builtin-expectations")
    assert code == 1 and "fail            far_from_origin x pyrender" in capsys.readouterr().out


def test_write_expectations_gives_a_file_that_makes_the_run_green(tmp_path, capsys):
    written = tmp_path / "w.toml"
    args = ["--renderer", "ci_candidates:AlwaysWrong", *_scenes("triangle_coverage", "cube_depth")]
    assert _run(tmp_path, "a", *args, "--write-expectations", str(written))[0] == 1
    assert written.read_text().count("[[expect]]") == 2
    assert _run(tmp_path, "b", *args, "--expectations", str(written))[0] == 0


@pytest.mark.parametrize("content, words", [
    ('[[expect]]\nscene = "x"\nrenderer = "oracle"\nverdict = "fial"\nreason = "r"\n', "verdict: 'fial'"),
    ('[[expect]]\nscene = "x"\nverdict = "fail"\nreason = "r"\n', "expect[0].renderer: required"),
    ("[[expect]\n", "not valid TOML"),
])
def test_bad_expectations_files_exit_2(tmp_path, capsys, content, words):
    exp = tmp_path / "exp.toml"
    exp.write_text(content)
    assert _run(tmp_path, "a", "--renderer", "oracle", *_scenes("cube_depth"), "--expectations", str(exp))[0] == 2
    err = capsys.readouterr().err
    assert words in err and str(exp) in err and "Traceback" not in err


# ----------------------------------------------------------------------------- exit codes that cannot lie
@pytest.mark.parametrize("spec, words", [("ci_candidates:Toggel", "has no 'Toggel'"),
                                         ("ci_candidatez:Toggle", "No module named 'ci_candidatez'")])
def test_a_misspelled_candidate_spec_exits_2_with_the_import_error(tmp_path, capsys, spec, words):
    code, out = _run(tmp_path, "a", "--renderer", f"oracle,{spec}", *_scenes("cube_depth"))
    err = capsys.readouterr().err
    assert code == 2 and words in err and "Traceback" not in err
    assert not (out / "results.jsonl").exists()
    assert cli.main(["sweep", "--renderer", spec, "--quick", "--out", str(tmp_path / "s")]) == 2
    assert words in capsys.readouterr().err


def test_module_class_specs_find_modules_in_the_current_directory(tmp_path, monkeypatch, capsys):
    (tmp_path / "my_local_renderer.py").write_text(
        "from oracle.pipeline import render\nfrom conformance.renderers.base import Renderer\n"
        "class R(Renderer):\n    name = 'local'\n    capabilities = frozenset({'coverage', 'unlit', 'perspective'})\n"
        "    def render(self, scene):\n        return render(scene)\n")
    monkeypatch.chdir(tmp_path)
    assert _run(tmp_path, "a", "--renderer", "my_local_renderer:R", *_scenes("triangle_coverage"))[0] == 0
    assert "pass 1" in capsys.readouterr().out


# ----------------------------------------------------------------------------- retries, flakes
def test_retries_turn_a_pass_on_retry_into_a_flake(tmp_path, capsys):
    args = ["--renderer", "ci_candidates:FlakyOnce", *_scenes("triangle_coverage")]
    assert _run(tmp_path, "a", *args)[0] == 1
    capsys.readouterr()
    code, out = _run(tmp_path, "b", *args, "--retries", "2")
    text = capsys.readouterr().out
    assert code == 0 and "1 flake(s)" in text
    (d,) = record.load_results(out / "results.jsonl")
    assert d["verdict"] == "flake" and d["attempts"] == 2 and d["message"].startswith("fail on attempt 1")
    res, _ = runner.run(select_scenes(["triangle_coverage"]), ["ci_candidates:AlwaysWrong"], tmp_path / "c",
                        retries=2)
    assert res[0].verdict == "fail" and res[0].attempts == 3


# ----------------------------------------------------------------------------- JUnit
def test_junit_has_one_case_per_pair_and_real_consumers_read_it(tmp_path):
    exp = tmp_path / "exp.toml"
    exp.write_text('[[expect]]\nscene = "cube_depth"\nrenderer = "ci_candidates:AlwaysWrong"\nverdict = "fail"\n'
                   'reason = "tracked in our bug tracker"\n')
    junit = tmp_path / "junit.xml"
    code, out = _run(tmp_path, "a", "--renderer", "oracle,ci_candidates:AlwaysWrong",
                     *_scenes("triangle_coverage", "cube_depth"), "--expectations", str(exp), "--junit", str(junit))
    assert code == 1
    cases = ET.parse(junit).getroot().findall("./testsuite/testcase")
    assert sorted((c.get("classname"), c.get("name")) for c in cases) == sorted(
        (r, s) for r in ("oracle", "ci_candidates:AlwaysWrong") for s in ("triangle_coverage", "cube_depth"))
    by = {(c.get("classname"), c.get("name")): c for c in cases}
    fail = by[("ci_candidates:AlwaysWrong", "triangle_coverage")].find("failure")
    assert fail is not None and "coverage_diff_px" in fail.get("message") and "> max 0" in fail.get("message")
    skipped = by[("ci_candidates:AlwaysWrong", "cube_depth")].find("skipped")
    assert skipped is not None and "tracked in our bug tracker" in skipped.get("message")
    assert by[("oracle", "cube_depth")].find("failure") is None
    link = by[("oracle", "cube_depth")].find("./properties/property[@name='report']").get("value")
    assert (junit.parent / link.split("#")[0]).resolve() == (out / "scenes" / "cube_depth.html").resolve()
    import junitparser

    xml = junitparser.JUnitXml.fromfile(str(junit))
    results = {(c.classname, c.name): [type(x).__name__ for x in c.result] for s in xml for c in s}
    assert len(results) == 4
    assert results[("ci_candidates:AlwaysWrong", "triangle_coverage")] == ["Failure"]
    assert results[("ci_candidates:AlwaysWrong", "cube_depth")] == ["Skipped"]
    assert results[("oracle", "triangle_coverage")] == []
    assert sum(s.failures for s in xml) == 1 and sum(s.skipped for s in xml) == 1


# ----------------------------------------------------------------------------- shards and merge
def _pairs(out: Path) -> dict:
    keep = ("verdict", "judged", "metrics", "thresholds", "message", "scene_hash", "config_hash")
    return {(d["scene"], d["renderer"]): {k: d.get(k) for k in keep}
            for d in record.load_results(out / "results.jsonl")}


def test_two_shards_merged_equal_a_single_run_pair_for_pair(tmp_path, capsys):
    args = ["--renderer", "oracle,ci_candidates:AlwaysWrong", *_scenes(*CHEAP)]
    assert _run(tmp_path, "single", *args)[0] == 1
    assert _run(tmp_path, "s1", *args, "--shard", "1/2")[0] == 1
    assert _run(tmp_path, "s2", *args, "--shard", "2/2")[0] == 1
    s1, s2 = _pairs(tmp_path / "s1"), _pairs(tmp_path / "s2")
    assert s1 and s2 and not set(s1) & set(s2)
    assert cli.main(["merge", str(tmp_path / "s1"), str(tmp_path / "s2"), "--out", str(tmp_path / "m")]) == 1
    assert _pairs(tmp_path / "m") == _pairs(tmp_path / "single")
    assert (tmp_path / "m" / "index.html").exists()
    assert (tmp_path / "m" / "frames" / "cube_depth" / "oracle.npz").exists()
    capsys.readouterr()
    assert cli.main(["merge", str(tmp_path / "s1"), str(tmp_path / "s1"), "--out", str(tmp_path / "m1")]) == 2
    assert "shard 1/2 is both" in capsys.readouterr().err
    assert cli.main(["merge", str(tmp_path / "s1"), "--out", str(tmp_path / "m1")]) == 1
    assert "shard(s) 2/2 not given: the merged run is partial" in capsys.readouterr().err
    # a shard of another configuration is refused
    assert _run(tmp_path, "other", "--renderer", "oracle", *_scenes(*CHEAP), "--shard", "2/2")[0] == 0
    assert cli.main(["merge", str(tmp_path / "s1"), str(tmp_path / "other"), "--out", str(tmp_path / "m2")]) == 2
    assert "another configuration" in capsys.readouterr().err


def test_shards_are_deterministic_disjoint_complete_and_balanced_by_cost():
    scenes = select_scenes(None)
    costs = shards.scene_costs(scenes)
    assert sum(n in shards.costs() for n in costs) >= len(costs) - 2  # measured, bar newly added scenes
    for n in (2, 3, 4):
        parts = shards.split(scenes, n)
        assert parts == shards.split(scenes, n)
        names = [s.name for p in parts for s in p]
        assert sorted(names) == sorted(s.name for s in scenes)
        loads = [sum(costs[s.name] for s in p) for p in parts]
        # greedy longest-first: no shard exceeds the mean by more than the costliest scene
        assert max(loads) - sum(loads) / n <= max(costs.values())
    with pytest.raises(shards.ShardError, match="1 <= I <= N"):
        shards.parse_shard("3/2")


# ----------------------------------------------------------------------------- run against run
def test_compare_names_exactly_the_injected_regression(tmp_path, monkeypatch, capsys):
    args = ["--renderer", "ci_candidates:Toggle,oracle", *_scenes(*CHEAP)]
    assert _run(tmp_path, "old", *args)[0] == 0
    monkeypatch.setenv("CI_CANDIDATE_BREAK", "cube_depth")
    assert _run(tmp_path, "new", *args)[0] == 1
    capsys.readouterr()
    assert cli.main(["compare", str(tmp_path / "old"), str(tmp_path / "new")]) == 1
    text = capsys.readouterr().out
    regressions = [line for line in text.splitlines() if line.startswith("  regression")]
    assert regressions == [next(line for line in regressions if "cube_depth x ci_candidates:Toggle: pass -> fail"
                                in line)]
    metric = [line for line in text.splitlines() if line.startswith("  metric")]
    assert len(metric) == 1 and "cube_depth x ci_candidates:Toggle" in metric[0] and "coverage_diff_px 0 -> " in metric[0]
    page = (tmp_path / "new" / "compare.html").read_text()
    assert "cube_depth" in page and page.count("<img") == 3
    assert cli.main(["compare", str(tmp_path / "old"), str(tmp_path / "old")]) == 0
    assert "regression 0, fix 0" in capsys.readouterr().out
    monkeypatch.delenv("CI_CANDIDATE_BREAK")
    code, _ = _run(tmp_path, "again", *args, "--baseline", str(tmp_path / "new"))
    text = capsys.readouterr().out
    assert code == 0 and f"baseline {tmp_path / 'new' / 'results.jsonl'}: 0 regression(s), 1 fix(es)" in text


# ----------------------------------------------------------------------------- tags
def test_every_canonical_scene_is_tagged_and_tags_select():
    scenes = select_scenes(None)
    stages = {"transform", "rasterization", "visibility", "interpolation", "shading", "texturing", "shadows",
              "geometry"}
    untagged = [s.name for s in scenes if not set(s.tags) & stages]
    assert not untagged, f"give these scenes tags = [<stage>, ...] (one of {sorted(stages)}): {untagged}"
    quick = select.choose(None, tags=["quick"])
    assert quick and all("quick" in s.tags for s in quick)
    no_shadow = select.choose(["!shadow_*"])
    assert len(no_shadow) == len(scene_names()) - sum(n.startswith("shadow_") for n in scene_names())
    assert [s.name for s in select.choose(["cube_*", "!cube_orthographic"])] == ["cube_depth"]
    assert not any("shadows" in s.tags for s in select.choose(None, skip_tags=["shadows"]))
    with pytest.raises(SceneError, match="--tag nosuch: no selected scene carries it"):
        select.choose(None, tags=["nosuch"])
    with pytest.raises(SceneError, match="matches no scene"):
        select.choose(["!zzz*"])


def test_tags_do_not_touch_the_goldens():
    """Tags are labels: a scene's render hash (what makes its golden stale) ignores them."""
    from conformance.scene import parse_scene

    text = (ROOT / "conformance/scenes/cube_depth.toml").read_text()
    retagged = text.replace('tags = ["visibility", "quick"]', 'tags = ["other"]')
    assert retagged != text
    assert parse_scene(retagged, "a.toml").sha256 == parse_scene(text, "a.toml").sha256
    assert os.environ.get("GFX_ORACLE_KEY_DIR")


def test_expectation_lines_match_scope_and_known_flakes_without_rendering():
    from conformance.ci.expectations import Expectations, parse
    from conformance.runner.record import Result

    exp = Expectations(parse(
        'renderer = "pyrender"\n'
        '[[expect]]\nscene = "far_*"\nverdict = "fail"\nreason = "float32"\nscope = { GL_RENDERER = "llvmpipe*" }\n'
        '[[expect]]\nscene = "shadow_acne"\nverdict = "flake"\nreason = "races in the driver"\n', "x.toml"))
    llvmpipe, other = {"GL_RENDERER": "llvmpipe (LLVM 15.0.6, 256 bits)"}, {"GL_RENDERER": "NVIDIA RTX"}

    def verdict(scene, judged, config):
        return exp.apply(Result(scene=scene, renderer="pyrender", verdict=judged), config).verdict

    assert verdict("far_from_origin", "fail", llvmpipe) == "expected-fail"
    assert verdict("far_from_origin", "fail", other) == "fail"  # out of the line's scope
    assert verdict("far_from_origin", "pass", llvmpipe) == "unexpected-pass"
    assert verdict("far_from_origin", "crash", llvmpipe) == "crash"  # another failure than the listed one
    assert verdict("shadow_acne", "fail", other) == "expected-fail"
    assert verdict("shadow_acne", "pass", other) == "pass"
    assert verdict("cube_depth", "fail", llvmpipe) == "fail"
    r = exp.apply(Result(scene="far_from_origin", renderer="mitsuba", verdict="fail"), llvmpipe)
    assert r.verdict == "fail"  # the file's renderer only
