"""Each renderer on each canonical scene: the time of ``render(scene)`` after a warm-up
render (context creation, shader and kernel compilation excluded), one renderer
instance per spec for the session. A pair whose scene needs a capability the renderer
lacks is skipped (the runner's ``n/a``); the oracle renders every scene.

``sphere_blinn_phong@512`` is the scene at 512^2, the target of docs/BENCHMARKS.md
(oracle at most 3x pyrender's time per frame at 1 sample).

``test_harness`` times, per scene and renderer, what ``conformance run`` does around one
pair besides rendering it (docs/BENCHMARKS.md's harness column): load the scene file,
read its reference (the golden), save the reference and the frame, check and judge the
frame against the reference for the renderer's declared conventions, as on a first run
(no remembered judgement). The frame is rendered beforehand, outside the timed region;
attribution runs only for failing pairs and is not timed."""

from __future__ import annotations

import pytest
from bench_support import at_size, bench, renderers  # noqa: F401 - renderers is a fixture
from strict import require

from conformance.judging import conventions
from conformance.judging.judge import check_frame, judge, reference, reference_for
from conformance.runner.loop import save_frame
from conformance.scene import load_scene, scene_names

RENDERERS = ["oracle", "pyrender", "mitsuba"]
SCENES = [*scene_names(), "sphere_blinn_phong@512"]


def _scene(name: str):
    base, _, px = name.partition("@")
    sc = load_scene(base).scene
    return at_size(sc, int(px)) if px else sc


def _drawing(pool, spec: str, scene):
    """The session's renderer ``spec`` (unavailable: a failure under CONFORMANCE_STRICT);
    a pair whose scene needs a capability it lacks is the runner's ``n/a``, not timed."""
    r, ok, why = pool.get(spec)
    if not ok:
        require(False, f"{spec} unavailable: {why}")
    missing = [c for c in scene.requires if c not in r.capabilities] if spec != "oracle" else []
    if missing:
        pytest.skip(f"n/a: {spec} lacks {', '.join(missing)}")
    return r


@pytest.mark.parametrize("scene_name", SCENES)
@pytest.mark.parametrize("spec", RENDERERS)
def test_render(benchmark, renderers, spec, scene_name):  # noqa: F811 - the fixture
    scene = _scene(scene_name)
    r = _drawing(renderers, spec, scene)
    benchmark.group = f"render: {scene_name}"
    benchmark.extra_info.update(renderer=spec, scene=scene_name, pixels=scene.width * scene.height,
                                triangles=sum(len(m.indices) for m in scene.meshes))
    frame = bench(benchmark, r.render, scene)
    assert frame.color.shape == (scene.height, scene.width, 3)


@pytest.mark.parametrize("scene_name", scene_names())
@pytest.mark.parametrize("spec", RENDERERS)
def test_harness(benchmark, tmp_path, renderers, spec, scene_name):  # noqa: F811 - the fixture
    sc = load_scene(scene_name).scene
    r = _drawing(renderers, spec, sc)
    frame = r.render(sc)
    declared = conventions.of_renderer(r, spec)

    def pair():
        sf = load_scene(scene_name)
        ref = reference(sf)
        save_frame(tmp_path, sf.name, "golden", ref[0])
        assert not check_frame(frame, sf.scene)
        save_frame(tmp_path, sf.name, spec, frame)
        rf = reference_for(sf, ref, declared)
        return judge(sf, spec, frame, rf[0], declared)

    benchmark.group = f"harness: {scene_name}"
    benchmark.extra_info.update(renderer=f"harness {spec}", scene=scene_name, pixels=sc.width * sc.height,
                                triangles=sum(len(m.indices) for m in sc.meshes))
    verdict = bench(benchmark, pair)[0]
    # the oracle is its own reference; a real renderer's verdict is the run's (a few expected fails)
    assert verdict in (("pass",) if spec == "oracle" else ("pass", "fail"))
