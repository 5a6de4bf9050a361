"""The run loop renders one scene ahead: the worker renders scene i+1 while the judge
judges frame i. These tests record, in the judge's process, when each scene was sent,
when its answer arrived, when it was collected and when each frame was judged (the
judging slowed on purpose), and check the order of those events, not a wall-time bar."""

import json
import threading
import time

import pytest

from conformance import runner
from conformance.judging import memo
from conformance.runner.worker import Worker
from conformance.scene import select_scenes

THREE = ["triangle_coverage", "cube_depth", "jaggies_point"]


class Trace:
    """Events of a run, on ``time.perf_counter``: ``(what, renderer, scene, t)``."""

    def __init__(self) -> None:
        self.events: list[tuple[str, str, str, float]] = []
        self.workers: list[Worker] = []
        #: scene name -> seconds the judge sleeps before judging that scene's frame
        self.slow: dict[str, float] = {}
        #: scene name -> exception the judge raises on that scene's frame
        self.fail: dict[str, BaseException] = {}
        self.lock = threading.Lock()

    def add(self, what: str, spec: str, scene: str, t: float) -> None:
        with self.lock:
            self.events.append((what, spec, scene, t))

    def order(self, what: str, spec: str | None = None) -> list[str]:
        return [s for w, r, s, _ in self.events if w == what and spec in (None, r)]

    def t(self, what: str, scene: str, nth: int = 0) -> float:
        return [t for w, _, s, t in self.events if w == what and s == scene][nth]


@pytest.fixture
def trace(monkeypatch):
    tr = Trace()
    start, collect, judged, kill = Worker.start_render, Worker.collect, memo.judged, Worker._kill

    def start_render(self, scene, timeout):
        r = start(self, scene, timeout)
        tr.add("sent", self.spec, scene.name, r.sent)
        if self not in tr.workers:
            tr.workers.append(self)
        return r

    def collect_(self, r):
        try:
            return collect(self, r)
        finally:
            if r.arrived is not None:
                tr.add("arrived", self.spec, r.scene.name, r.arrived)
            tr.add("collected", self.spec, r.scene.name, time.perf_counter())

    def judged_(sf, name, frame, ref, conventions=None, remember=False):
        tr.add("judging", name, sf.name, time.perf_counter())
        time.sleep(tr.slow.get(sf.name, 0.0))
        if sf.name in tr.fail:
            raise tr.fail[sf.name]
        try:
            return judged(sf, name, frame, ref, conventions, remember=remember)
        finally:
            tr.add("judged", name, sf.name, time.perf_counter())

    def kill_(self):
        if self.proc is not None:
            tr.add("killed", self.spec, "", time.perf_counter())
        kill(self)

    monkeypatch.setattr(Worker, "start_render", start_render)
    monkeypatch.setattr(Worker, "collect", collect_)
    monkeypatch.setattr(Worker, "_kill", kill_)
    monkeypatch.setattr(memo, "judged", judged_)
    return tr


def _by(results):
    return {(r.scene, r.renderer): r for r in results}


def test_the_next_scene_renders_while_the_current_frame_is_judged(trace, tmp_path):
    trace.slow = dict.fromkeys(THREE, 1.5)  # Slow renders in 0.6 s + the oracle's time
    res, _ = runner.run(select_scenes(THREE), ["candidates:Slow"], tmp_path, timeout=60)
    assert [r.verdict for r in res] == ["pass"] * 3
    lines = [json.loads(x) for x in (tmp_path / "results.jsonl").read_text().splitlines()]
    assert [d["scene"] for d in lines] == THREE  # the same results, in the same order
    assert trace.order("sent") == THREE and trace.order("judged") == THREE
    for a, b in zip(THREE[:-1], THREE[1:], strict=True):
        assert trace.t("sent", b) < trace.t("judging", a)  # sent before frame a is judged ...
        assert trace.t("arrived", b) < trace.t("judged", a)  # ... and rendered while it was
    # one render in flight: the one after next is sent once the next one is collected
    assert trace.t("sent", THREE[2]) > trace.t("collected", THREE[1]) > trace.t("judged", THREE[0])


def test_a_candidates_time_ends_when_its_answer_arrives_not_when_it_is_judged(trace, tmp_path):
    trace.slow = {"triangle_coverage": 2.0}
    res, _ = runner.run(select_scenes(THREE[:2]), ["candidates:Slow"], tmp_path, timeout=60)
    cube = _by(res)[("cube_depth", "candidates:Slow")]
    assert cube.verdict == "pass"
    sent, arrived = trace.t("sent", "cube_depth"), trace.t("arrived", "cube_depth")
    assert arrived < trace.t("judged", "triangle_coverage") < trace.t("collected", "cube_depth")
    assert cube.time_s == pytest.approx(arrived - sent, abs=1e-3)  # the judge's clock: send -> arrival
    assert 0.6 <= cube.time_s < 2.0  # its 0.6 s sleep, not the 2 s the triangle was judged for


def test_a_crash_of_the_scene_sent_ahead_is_that_scenes_crash(trace, tmp_path):
    trace.slow = {"triangle_coverage": 1.0}
    res, _ = runner.run(select_scenes(THREE), ["candidates:CrashesOnCube"], tmp_path, timeout=60)
    by = _by(res)
    assert trace.t("sent", "cube_depth") < trace.t("judging", "triangle_coverage")  # it was sent ahead
    assert by[("triangle_coverage", "candidates:CrashesOnCube")].verdict == "pass"
    cube = by[("cube_depth", "candidates:CrashesOnCube")]
    assert cube.verdict == "crash" and "crashed (exit code 3)" in cube.message
    # not sent ahead to a dead worker: rendered after the crash was recorded, on a new process
    assert trace.t("sent", "jaggies_point") > trace.t("collected", "cube_depth")
    assert by[("jaggies_point", "candidates:CrashesOnCube")].verdict == "pass"


def test_a_timeout_of_the_scene_sent_ahead_kills_at_its_deadline(trace, tmp_path):
    trace.slow = {"triangle_coverage": 5.0}
    res, _ = runner.run(select_scenes(THREE), ["candidates:HangsOnCube"], tmp_path, timeout=2.0)
    by = _by(res)
    assert by[("triangle_coverage", "candidates:HangsOnCube")].verdict == "pass"
    cube = by[("cube_depth", "candidates:HangsOnCube")]
    assert cube.verdict == "timeout" and "timed out after 2 s" in cube.message
    # killed at the deadline, while the triangle was still being judged, not when collected
    killed = trace.t("killed", "")
    assert trace.t("sent", "cube_depth") + 2.0 - 0.01 <= killed < trace.t("judged", "triangle_coverage")
    assert 2.0 <= cube.time_s < 5.0
    assert by[("jaggies_point", "candidates:HangsOnCube")].verdict == "pass"


def test_retries_with_a_scene_sent_ahead(trace, tmp_path):
    specs = ["candidates:WrongOnTriangle", "ci_candidates:FlakyOnce"]
    res, _ = runner.run(select_scenes(THREE[:2]), specs, tmp_path, timeout=60, retries=2)
    by = _by(res)
    tri, cube = by[("triangle_coverage", specs[0])], by[("cube_depth", specs[0])]
    assert (tri.verdict, tri.attempts) == ("fail", 3)
    assert (cube.verdict, cube.attempts) == ("pass", 1)  # its answer, kept across the retries
    # the cube was sent ahead; the retries waited for its answer, then re-rendered the triangle
    assert trace.order("sent", specs[0]) == ["triangle_coverage", "cube_depth", "triangle_coverage",
                                             "triangle_coverage"]
    for s in THREE[:2]:  # wrong on each scene's first render, right on its retry
        assert (by[(s, specs[1])].verdict, by[(s, specs[1])].attempts) == ("flake", 2)
    assert trace.order("sent", specs[1]) == ["triangle_coverage", "cube_depth", "triangle_coverage",
                                             "cube_depth"]


def test_n_a_and_kept_pairs_are_not_sent(trace, tmp_path):
    names = ["triangle_coverage", "barycentric_colors", "cube_depth", "jaggies_point"]  # barycentric: n/a
    sc = select_scenes(names)
    res, _ = runner.run(sc, ["candidates:Good"], tmp_path, timeout=60)
    assert [r.verdict for r in res] == ["pass", "n/a", "pass", "pass"]
    assert trace.order("sent") == ["triangle_coverage", "cube_depth", "jaggies_point"]
    assert trace.t("sent", "cube_depth") < trace.t("judging", "triangle_coverage")
    lines = (tmp_path / "results.jsonl").read_text().splitlines()
    keep = [x for x in lines if json.loads(x)["scene"] in ("barycentric_colors", "cube_depth")]
    (tmp_path / "results.jsonl").write_text("\n".join(keep) + "\n")
    trace.events.clear()
    res, _ = runner.run(sc, ["candidates:Good"], tmp_path, timeout=60, resume=True)
    assert [r.verdict for r in res] == ["pass", "n/a", "pass", "pass"]
    assert trace.order("sent") == ["triangle_coverage", "jaggies_point"]  # the kept cube is not redone
    assert trace.t("sent", "jaggies_point") < trace.t("judging", "triangle_coverage")


def test_an_interrupted_run_leaves_no_render_in_flight(trace, tmp_path):
    trace.fail = {"triangle_coverage": KeyboardInterrupt()}
    with pytest.raises(KeyboardInterrupt):
        runner.run(select_scenes(THREE[:2]), ["candidates:Slow"], tmp_path, timeout=60)
    assert trace.order("sent") == THREE[:2]  # the cube was in flight when the judge stopped
    assert not [t for t in threading.enumerate() if t.name.startswith("render ")]
    (w,) = trace.workers
    assert w.proc is None and w.rfd == w.wfd == -1 and w.tmp is None
    assert (tmp_path / "results.jsonl").read_text() == ""


@pytest.fixture
def starts(monkeypatch):
    """Workers the run loop starts, with when each start began: ``[(spec, t, worker)]``."""
    from conformance.runner import loop

    got: list = []
    real = loop.start_worker

    def start_worker(spec, out=None):
        t = time.perf_counter()
        w = real(spec, out)
        got.append((spec, t, w))
        return w

    monkeypatch.setattr(loop, "start_worker", start_worker)
    return got


def test_a_renderer_waiting_for_a_thread_has_its_worker_started_meanwhile(trace, starts, tmp_path):
    """--jobs 1, two built-in renderers: the second's worker starts while the first still
    renders and judges (its start-up is off the run's path), and renders as usual."""
    trace.slow = {THREE[1]: 0.5}
    res, _ = runner.run(select_scenes(THREE[:2]), ["oracle", "pyrender"], tmp_path, jobs=1, timeout=60)
    assert [(r.renderer, r.verdict) for r in res] == [("oracle", "pass"), ("pyrender", "pass")] * 2
    assert [s for s, _, _ in starts] in (["oracle", "pyrender"], ["pyrender", "oracle"])
    t_pyrender = next(t for s, t, _ in starts if s == "pyrender")
    judged_oracle = [t for w, r, s, t in trace.events if w == "judged" and r == "oracle"]
    assert t_pyrender < judged_oracle[-1]  # started before the oracle's last frame was judged
    assert len(starts) == 2  # one worker each: the one started ahead was the one used


def test_an_interrupted_run_kills_the_worker_started_ahead(trace, starts, tmp_path):
    trace.fail = {THREE[1]: KeyboardInterrupt()}
    with pytest.raises(KeyboardInterrupt):
        runner.run(select_scenes(THREE[:2]), ["oracle", "pyrender"], tmp_path, jobs=1, timeout=60)
    assert sorted(s for s, _, _ in starts) == ["oracle", "pyrender"]
    assert all(w.proc is None and w.tmp is None for _, _, w in starts)  # none left running
    assert not [t for t in threading.enumerate() if t.name.startswith(("render ", "start worker"))]
