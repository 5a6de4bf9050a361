"""The README's CI example (examples/ci/conformance-ci.sh), run as a CI job would run it,
on two cheap scenes with test candidates."""

import json
import os
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
SCRIPT = ROOT / "examples" / "ci" / "conformance-ci.sh"


def _job(tmp_path, out, renderer, expectations, baseline="", extra_env=None):
    env = {k: v for k, v in os.environ.items() if k != "CI_CANDIDATE_BREAK"}
    env.update({"PYTHONPATH": os.pathsep.join([str(HERE), str(ROOT), os.environ.get("PYTHONPATH", "")]),
                "GFX_ORACLE_KEY_DIR": str(tmp_path / "keys"), "RENDERER": renderer,
                "EXPECTATIONS": str(expectations), "OUT": str(tmp_path / out), "BASELINE": baseline,
                "SELECT": "--scene triangle_coverage --scene cube_depth", **(extra_env or {})})
    # the `conformance` command of this checkout
    wrapper = tmp_path / "conformance"
    wrapper.write_text(f"#!/bin/sh\nexec {sys.executable} -m conformance.cli \"$@\"\n")
    wrapper.chmod(0o755)
    env["CONFORMANCE"] = str(wrapper)
    return subprocess.run(["bash", str(SCRIPT)], env=env, cwd=ROOT, capture_output=True, text=True, timeout=300)


def test_the_ci_example_is_green_then_names_a_regression(tmp_path):
    exp = tmp_path / "expectations.toml"
    exp.write_text('[[expect]]\nscene = "cube_depth"\nrenderer = "ci_candidates:Toggle"\nverdict = "fail"\n'
                   'reason = "a known bug in our depth path"\n')
    broken = {"CI_CANDIDATE_BREAK": "cube_depth"}
    good = _job(tmp_path, "main", "ci_candidates:Toggle", exp, extra_env=broken)
    assert good.returncode == 0, good.stdout + good.stderr
    assert "exit 0" in good.stdout
    cases = ET.parse(tmp_path / "main" / "junit.xml").getroot().findall("./testsuite/testcase")
    assert sorted(c.get("name") for c in cases) == ["cube_depth", "triangle_coverage"]
    assert [c.get("name") for c in cases if c.find("skipped") is not None] == ["cube_depth"]
    merged = [json.loads(x) for x in (tmp_path / "main" / "all" / "results.jsonl").read_text().splitlines()]
    assert sorted((d["scene"], d["verdict"]) for d in merged) == [("cube_depth", "expected-fail"),
                                                                 ("triangle_coverage", "pass")]
    # a change breaks triangle_coverage too: red, and compare names exactly that pair
    bad = _job(tmp_path, "pr", "ci_candidates:Toggle", exp, baseline=str(tmp_path / "main" / "all"),
               extra_env={"CI_CANDIDATE_BREAK": "cube_depth,triangle_coverage", "SHARDS": "1"})
    assert bad.returncode == 1, bad.stdout + bad.stderr
    regressions = [x for x in bad.stdout.splitlines() if x.startswith("  regression")]
    assert len(regressions) == 1 and "triangle_coverage x ci_candidates:Toggle: pass -> fail" in regressions[0]
    # a misspelled spec: exit 2 before anything runs
    typo = _job(tmp_path, "typo", "ci_candidates:Togle", exp)
    assert typo.returncode == 2 and "has no 'Togle'" in typo.stderr
