"""The suite's own bug-detection rate, measured with mutant renderers (mutants.py).

Every mutant (the oracle with one deliberate bug) runs through :func:`conformance.runner.run`
on the canonical scenes that should catch it, as any candidate would: one worker process
per renderer, judged against the goldens by the scenes' checks. Then
:func:`conformance.judging.attribution.attribute` reads the saved frames
(``out/frames/<scene>/<renderer>.npz``: color, depth, mask, as a candidate's) against a
live oracle render of the scene (goldens carry no AOVs) and must name the stage the bug
is in. Mutants with a ``hole`` note are the bugs no canonical scene catches today: the
test asserts that they are still missed (so the note stays true) and that the proposed
checks and scenes in mutants.py would catch them.
"""

from __future__ import annotations

import dataclasses
import io
import os
import time

import mutants as M
import numpy as np
import pytest

from conformance import golden, runner
from conformance.judging import attribution
from conformance.report import power
from conformance.runner.loop import safe_name
from conformance.scene import load_scene, scene_names, select_scenes
from oracle.pipeline import render

CLEAN = M.spec(M.Clean)


@pytest.fixture(scope="module")
def outcome(tmp_path_factory):
    """Run every mutant and the control; attribute every frame of a scene meant to catch it."""
    root = tmp_path_factory.mktemp("mutants")
    t0 = time.perf_counter()
    proposed_dir = root / "proposed"
    proposed_dir.mkdir()
    proposed = []
    for name, text in M.PROPOSED_SCENES.items():
        (proposed_dir / f"{name}.toml").write_text(text)
        proposed.append(load_scene(proposed_dir / f"{name}.toml"))
    # one run per stage: its mutants and the control on the scenes meant to catch them (the
    # runner renders every scene with every renderer, so this keeps the product small)
    loaded: dict[str, object] = {}
    groups = []
    for stage in attribution.STAGES:
        members = [c for c in M.MUTANTS if c.stage == stage and c.catches]
        names = sorted({n for c in members for n in c.catches})
        if members:
            sfs = [loaded.setdefault(n, load_scene(n)) for n in names]
            groups.append((root / stage, sfs, [CLEAN] + [M.spec(c) for c in members]))
    groups.append((root / "proposed_run", proposed, [CLEAN] + [M.spec(c) for c in M.MUTANTS if c.proposed]))
    results, frames, scenefiles = {}, {}, {}
    for out, sfs, specs in groups:
        res, _ = runner.run(sfs, specs, out, jobs=2, progress_stream=io.StringIO())
        for r in res:
            results[(r.scene, r.renderer)] = r
            frames[(r.scene, r.renderer)] = out / "frames" / safe_name(r.scene) / f"{safe_name(r.renderer)}.npz"
        scenefiles.update({sf.name: sf for sf in sfs})
    t_run = time.perf_counter() - t0
    return {"results": results, "frames": frames, "scenes": scenefiles, "t_run": t_run}


def measure(outcome) -> dict:
    """The suite's power per stage (what docs/POWER.md and the report publish): for each
    stage, its mutants and how many are caught (verdict ``fail`` on a scene meant to catch
    them), the failing (mutant, scene) pairs and how many the runner's attribution names
    the right stage for (the stage claiming most pixels), and the pairs where it also
    names a wrong stage (a false claim: any stage other than the right one and
    ``unattributed``)."""
    res = outcome["results"]
    stages: dict[str, dict] = {}
    problems = []
    for cls in M.MUTANTS:
        spec = M.spec(cls)
        row = stages.setdefault(cls.stage, {"mutants": 0, "caught": 0, "pairs": 0, "right": 0, "false_claims": 0})
        row["mutants"] += 1
        fails = [n for n in cls.catches + cls.proposed if res[(n, spec)].verdict == "fail"]
        row["caught"] += any(n in cls.catches for n in fails)
        for n in fails:
            named = list(res[(n, spec)].stages)
            row["pairs"] += 1
            row["right"] += bool(named) and named[0] == cls.stage
            wrong = [x for x in named if x not in (cls.stage, "unattributed")]
            row["false_claims"] += bool(wrong)
            if not named or named[0] != cls.stage or wrong:
                problems.append(f"{cls.__name__} on {n}: stages {named}, expected {cls.stage}: {res[(n, spec)].message}")
    order = [s for s in attribution.STAGES if s in stages]
    rows = [{"stage": s, **stages[s], "detection": stages[s]["caught"] / stages[s]["mutants"],
             "right_stage": stages[s]["right"] / stages[s]["pairs"] if stages[s]["pairs"] else 0.0} for s in order]
    total = {k: sum(r[k] for r in rows) for k in ("mutants", "caught", "pairs", "right", "false_claims")}
    total["detection"] = total["caught"] / total["mutants"]
    total["right_stage"] = total["right"] / total["pairs"] if total["pairs"] else 0.0
    return {"stages": rows, "total": total, "problems": problems}


def test_clean_oracle_passes_every_scene(outcome):
    clean = {k: r for k, r in outcome["results"].items() if k[1] == CLEAN}
    assert len(clean) == len(outcome["scenes"])
    bad = {k[0]: f"{r.verdict}: {r.message}" for k, r in clean.items() if r.verdict != "pass"}
    assert not bad, bad


def test_clean_oracle_passes_every_canonical_scene(tmp_path):
    """The control (the oracle with every capability it has) passes all canonical scenes' checks."""
    res, _ = runner.run(select_scenes(None), [CLEAN], tmp_path, jobs=2, progress_stream=io.StringIO())
    bad = {r.scene: f"{r.verdict}: {r.message}" for r in res if r.verdict != "pass"}
    assert len(res) == len(scene_names()) and not bad, bad


def test_live_reference_equals_the_golden(outcome):
    """Attribution reads AOVs from a live render; its color must be the golden the pair was judged by."""
    for name, sf in outcome["scenes"].items():
        g, why = golden.load_golden(sf)
        if g is not None:
            np.testing.assert_array_equal(render(sf.scene).color, g.color, err_msg=name)


def test_every_mutant_is_caught_and_attributed(outcome, capsys):
    res = outcome["results"]
    rows, problems = [], []
    for cls in M.MUTANTS:
        spec = M.spec(cls)
        verdicts = {n: res[(n, spec)].verdict for n in cls.catches}
        errors = {n: res[(n, spec)].message for n in cls.catches if res[(n, spec)].verdict == "error"}
        assert not errors, f"{cls.__name__}: {errors}"
        is_caught = any(v == "fail" for v in verdicts.values())
        if cls.hole and is_caught:
            problems.append(f"{cls.__name__} is now caught by "
                            f"{[n for n, v in verdicts.items() if v == 'fail']}: delete its `hole` note")
        if not cls.hole and not is_caught:
            problems.append(f"{cls.__name__} ({cls.bug}) is missed by {list(cls.catches)}")
        for n in cls.catches + cls.proposed:
            r = res[(n, spec)]
            rows.append(f"  {cls.__name__:24s} {n:32s} {r.verdict:5s} -> {list(r.stages)} {r.message[:140]}")
    m = measure(outcome)
    with capsys.disabled():
        print("\n" + power.table(m) + f"\nruns {outcome['t_run']:.0f} s")
        print("\n".join(rows))
    assert not problems + m["problems"], "\n".join(problems + m["problems"])
    for row in m["stages"]:  # the targets docs/POWER.md states
        assert row["detection"] >= 0.95 and row["right_stage"] >= 0.9 and row["false_claims"] == 0, row
    assert {r["stage"] for r in m["stages"]} >= power.EXERCISED, "a stage without mutants"
    assert all(r["mutants"] >= 3 for r in m["stages"]), m["stages"]


def test_the_published_power_is_the_measured_one(outcome):
    """docs/POWER.md's table and the report's power page (conformance/report/power.json) say
    what this run measures. ``GFX_ORACLE_WRITE_POWER=1`` rewrites both from the run."""
    m = measure(outcome)
    doc = {"stages": m["stages"], "total": m["total"],
           "mutants": [{"name": c.__name__, "stage": c.stage, "pipeline_stage": pipeline_stage(c), "bug": c.bug,
                        "scenes": list(c.catches + c.proposed)} for c in M.MUTANTS]}
    if os.environ.get("GFX_ORACLE_WRITE_POWER") == "1":
        power.write(doc)
    assert power.load() == doc, "the published power is stale: rerun with GFX_ORACLE_WRITE_POWER=1"
    assert power.table(doc) in power.DOC.read_text(), "docs/POWER.md's table is stale"
    assert power.per_pipeline_stage(doc) in power.DOC.read_text(), "docs/POWER.md's per-stage count is stale"


def pipeline_stage(cls: type) -> str:
    """The pipeline stage a mutant's bug is in: its variant's slot's stage, ``setup`` for the
    bugs before the pipeline (scene loading, the camera's matrices)."""
    variant = getattr(cls, "variant", None)
    return next(iter(variant)).split(".")[0] if variant else "setup"


def test_every_pipeline_stage_has_three_mutants():
    """At least three mutants in each stage of the pipeline (oracle.pipeline.variants.STAGES)."""
    from oracle.pipeline.variants import STAGES as PIPELINE

    count = {s: sum(pipeline_stage(c) == s for c in M.MUTANTS) for s in PIPELINE}
    assert all(n >= 3 for n in count.values()), count


def test_hole_mutants_fail_the_proposed_checks_and_scenes(outcome):
    """The checks and scenes mutants.py proposes close the holes, and the clean oracle passes them."""
    res, scenes, frames = outcome["results"], outcome["scenes"], outcome["frames"]
    for name, extra in M.PROPOSED_CHECKS.items():
        sf = dataclasses.replace(scenes[name], checks=scenes[name].checks + extra)
        ref = runner.reference(sf)[0]
        clean = golden.read_frame(frames[(name, CLEAN)])
        assert runner.judge(sf, "oracle", clean, ref)[0] == "pass", name
        for cls in M.MUTANTS:
            if cls.hole and name in cls.catches:
                v, _, _, msg = runner.judge(sf, "oracle", golden.read_frame(frames[(name, M.spec(cls))]), ref)
                assert v == "fail" and "ssim" in msg, (cls.__name__, name, v, msg)
    for cls in M.MUTANTS:
        for name in cls.proposed:
            assert res[(name, CLEAN)].verdict == "pass", res[(name, CLEAN)].message
            assert res[(name, M.spec(cls))].verdict == "fail", (cls.__name__, name)
    covered = {c.__name__ for c in M.MUTANTS if c.proposed or set(c.catches) & set(M.PROPOSED_CHECKS)}
    assert {c.__name__ for c in M.MUTANTS if c.hole} <= covered


def test_mutants_restore_what_they_patch():
    """A mutant's render leaves the oracle as it found it: the next clean render is unchanged."""
    sf = load_scene("triangle_coverage")
    before = render(sf.scene).color
    for cls in M.MUTANTS:
        if cls.catches:
            cls().render(load_scene(cls.catches[0]).scene)
    np.testing.assert_array_equal(render(sf.scene).color, before)
    import oracle.camera as cam
    import oracle.pipeline.shading as ps

    assert ps.n_dot_half.__module__ == "oracle.shading"
    assert cam.look_at.__module__ == "oracle.camera" and cam.look_at.__name__ == "look_at"
