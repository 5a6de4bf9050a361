"""The report's rebuild draws only the scenes whose results lines or frames changed."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from conformance import report, runner
from conformance.report import assets
from conformance.runner import record
from conformance.scene import select_scenes

SHIFTED = "candidates:ShiftedPixelCenter"
SCENES = ["triangle_coverage", "jaggies_point"]


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("incremental") / "out"
    runner.run(select_scenes(SCENES), ["oracle", SHIFTED], out, jobs=2, timeout=60)
    report.build(out)
    return out


@pytest.fixture
def drawn(monkeypatch):
    """The scenes whose images a build draws (the build is serial below 8 scenes)."""
    calls: list[str] = []
    real = assets.scene_assets

    def counting(job):
        calls.append(job["scene"])
        return real(job)

    monkeypatch.setattr(assets, "scene_assets", counting)
    return calls


def _snapshot(out: Path) -> dict[str, bytes]:
    files = [*(out / "scenes").glob("*.html"), *(p for p in (out / "images").rglob("*") if p.is_file())]
    return {str(p.relative_to(out)): p.read_bytes() for p in files}


def _copy(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return dst


def test_nothing_changed_nothing_drawn_and_the_same_report(run_dir, tmp_path, drawn, capsys):
    out = _copy(run_dir, tmp_path / "out")
    before = _snapshot(out)
    report.build(out)
    assert drawn == []
    assert _snapshot(out) == before
    assert "drawing" not in capsys.readouterr().err
    # the same bytes as a build from scratch
    shutil.rmtree(out / "images")
    report.build(out)
    assert sorted(drawn) == sorted(SCENES)
    assert _snapshot(out) == before
    assert "report: drawing the images of 2 of 2 scenes (0 unchanged)" in capsys.readouterr().err


def test_a_changed_frame_or_results_line_redraws_that_scene_only(run_dir, tmp_path, drawn):
    out = _copy(run_dir, tmp_path / "out")
    frame = out / "frames" / "jaggies_point" / f"{runner.safe_name(SHIFTED)}.npz"
    frame.write_bytes(frame.read_bytes() + b"\0")  # other bytes (still a readable zip)
    report.build(out)
    assert drawn == ["jaggies_point"]

    drawn.clear()
    key = record.run_key(out)

    def write(lines):  # as the judge writes them: each line signed, numbered in writing order
        (out / "results.jsonl").write_text("".join(record.signed_line(r, len(lines) - i, key) + "\n"
                                                   for i, r in enumerate(lines)))

    lines = [json.loads(x) for x in (out / "results.jsonl").read_text().splitlines()]
    for r in lines:
        r["time_s"] = 123.0  # a re-run's timings, order and signatures change nothing drawn
    write(lines)
    report.build(out)
    assert drawn == []
    for r in lines:
        if r["scene"] == "triangle_coverage" and r["renderer"] == SHIFTED:
            r["message"] = "another message"
    write(lines)
    report.build(out)
    assert drawn == ["triangle_coverage"]


def test_a_damaged_record_or_missing_image_folder_is_redrawn(run_dir, tmp_path, drawn):
    out = _copy(run_dir, tmp_path / "out")
    (out / "images" / "triangle_coverage" / report.ASSETS_KEY_FILE).write_text("{not json")
    shutil.rmtree(out / "images" / "jaggies_point")
    report.build(out)
    assert sorted(drawn) == sorted(SCENES)
    assert (out / "images" / "jaggies_point" / "golden.png").is_file()


def test_images_drawn_during_the_run_are_the_builds(run_dir, tmp_path, drawn, capsys):
    """conformance.report.prefetch: each scene drawn (in its thread) as soon as every renderer
    has a result, with the candidate among them; the build then draws nothing and gives the
    same bytes as a build from scratch; the staging folder is gone afterwards."""
    from conformance.report.prefetch import Prefetch

    out = tmp_path / "out"
    scenes = select_scenes(SCENES)
    staged = Prefetch(out, scenes, ["oracle", SHIFTED])
    runner.run(scenes, ["oracle", SHIFTED], out, jobs=2, timeout=60, on_result=staged.result)
    staged.close()
    assert sorted(drawn) == sorted(SCENES) and staged.drawn == len(SCENES)  # drawn once each, by the prefetch
    drawn.clear()
    report.build(out, staged=staged.folder)
    staged.discard()
    assert drawn == [] and "drawing" not in capsys.readouterr().err
    assert not (out / ".report-staged").exists()
    prefetched = _snapshot(out)
    shutil.rmtree(out / "images")
    report.build(out)
    assert sorted(drawn) == sorted(SCENES)
    assert _snapshot(out) == prefetched


def test_an_observer_that_raises_costs_no_result(tmp_path):
    def boom(r):
        raise RuntimeError("observer broke")

    results, _ = runner.run(select_scenes(["triangle_coverage"]), ["oracle"], tmp_path / "out", on_result=boom)
    assert [r.verdict for r in results] == ["pass"]
    assert len((tmp_path / "out" / "results.jsonl").read_text().splitlines()) == 1
