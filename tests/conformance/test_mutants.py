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
import time

import mutants as M
import numpy as np
import pytest

from conformance import golden, runner
from conformance.judging import attribution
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
    refs = {}
    attributed = {}
    for cls in M.MUTANTS:
        for name in cls.catches + cls.proposed:
            sf = scenefiles[name]
            if name not in refs:
                refs[name] = render(sf.scene)
            test = golden.read_frame(frames[(name, M.spec(cls))])
            attributed[(name, cls.__name__)] = attribution.attribute(test, refs[name], sf.scene)
    return {"results": results, "frames": frames, "scenes": scenefiles, "refs": refs,
            "findings": attributed, "t_run": t_run, "t_all": time.perf_counter() - t0}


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
    for name, ref in outcome["refs"].items():
        g, why = golden.load_golden(outcome["scenes"][name])
        if g is not None:
            np.testing.assert_array_equal(ref.color, g.color, err_msg=name)


def test_every_mutant_is_caught_and_attributed(outcome, capsys):
    res, found = outcome["results"], outcome["findings"]
    rows, caught, correct, tried, problems = [], 0, 0, 0, []
    for cls in M.MUTANTS:
        spec = M.spec(cls)
        verdicts = {n: res[(n, spec)].verdict for n in cls.catches}
        errors = {n: res[(n, spec)].message for n in cls.catches if res[(n, spec)].verdict == "error"}
        assert not errors, f"{cls.__name__}: {errors}"
        is_caught = any(v == "fail" for v in verdicts.values())
        caught += is_caught
        if cls.hole and is_caught:
            problems.append(f"{cls.__name__} is now caught by "
                            f"{[n for n, v in verdicts.items() if v == 'fail']}: delete its `hole` note")
        if not cls.hole and not is_caught:
            problems.append(f"{cls.__name__} ({cls.bug}) is missed by {list(cls.catches)}")
        for n in cls.catches + cls.proposed:
            fs = found[(n, cls.__name__)]
            got = attribution.primary_stage(fs)
            tried += 1
            correct += got == cls.stage
            if got != cls.stage:
                problems.append(f"{cls.__name__} on {n}: attributed to {got}, expected {cls.stage}: "
                                f"{attribution.summary(fs)}")
            top = fs[0].message if fs else "(no difference)"
            rows.append(f"  {cls.__name__:24s} {n:32s} {res[(n, spec)].verdict if (n, spec) in res else '-':5s}"
                        f" -> {top[:160]}")
    n_mut = len(M.MUTANTS)
    holes = [c.__name__ for c in M.MUTANTS if c.hole]
    claimed = n_mut - len(holes)
    with capsys.disabled():
        print(f"\nmutants: detection rate {caught}/{n_mut} = {caught / n_mut:.0%} "
              f"({claimed - (n_mut - caught - len(holes))}/{claimed} of the mutants the suite claims to catch; "
              f"known holes: {', '.join(holes) or 'none'}); attribution accuracy {correct}/{tried} = "
              f"{correct / tried:.0%}; runs {outcome['t_run']:.0f} s, with attribution {outcome['t_all']:.0f} s")
        print("\n".join(rows))
    assert not problems, "\n".join(problems)
    assert correct == tried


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
