"""The report of a full run: every canonical scene, the oracle, pyrender,
Mitsuba and the example candidate ``mini`` (installed as an outside package, entry point
``gfx_oracle.renderers``), plus the quick sweep ``make run`` adds for the speed page,
checked in real headless Chromium.

test_report.py checks each feature of the report on small, contrived runs (every verdict,
markup in scene fields); this module checks that the real thing, at full size, holds up:
every page loads without console errors, every image decodes, the failures filter works
on the full matrix, the folder stays under 50 MB, and a failing cell of a real renderer
leads to its wrong pixels in two clicks.
"""

from __future__ import annotations

import json
import re
import shutil

import pytest
from strict import require
from test_report import _assert_page_ok, _distinct_colors, _pages, _url

from conformance import report, runner, sweep
from conformance.scene import scene_names, select_scenes

CHROMIUM = shutil.which("chromium")
RENDERERS = ["oracle", "pyrender", "mitsuba", "mini"]
MAX_BYTES = 50 * 2**20  # a report a browser opens quickly: under 50 MB


@pytest.fixture(scope="module")
def full_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("full") / "out"
    results, meta = runner.run(select_scenes(None), RENDERERS, out, jobs=2, timeout=300)
    for r in RENDERERS:
        require(meta["renderers"][r]["available"], f"{r}: {meta['renderers'][r].get('reason')}")
    sweep.run_sweep(out / "sweep", quick=True, log=lambda _msg: None)  # what `make run` adds
    index = report.build(out)
    return out, index, results


@pytest.fixture(scope="module")
def page():
    require(CHROMIUM is not None, "chromium: apt-get install chromium")
    import browser

    with browser.Browser(CHROMIUM) as b:
        yield b.new_page()


def test_full_run_is_complete_without_errors(full_run):
    out, index, results = full_run
    names = scene_names()
    assert {(r.scene, r.renderer) for r in results} == {(s, r) for s in names for r in RENDERERS}
    bad = [(r.scene, r.renderer, r.verdict, r.message[:80]) for r in results if r.verdict in ("error", "unavailable")]
    assert bad == []  # a full run has no error and no unavailable
    assert all(r.verdict == "pass" for r in results if r.renderer == "oracle")
    drawn = {k: sum(r.renderer == k and r.verdict in ("pass", "fail") for r in results) / len(names)
             for k in ("pyrender", "mitsuba")}
    assert drawn["pyrender"] >= 0.8 and drawn["mitsuba"] >= 0.6, drawn  # the share of scenes each real renderer must draw
    for r in results:  # every n/a says why
        assert r.verdict != "n/a" or r.message.startswith("renderer lacks: "), (r.scene, r.renderer, r.message)
    assert len(list((out / "scenes").glob("*.html"))) == len(names)
    lines = [json.loads(x) for x in (out / "results.jsonl").read_text().splitlines() if x.strip()]
    assert len(lines) == len(results)


def test_full_report_weighs_under_50_mb(full_run):
    out, _, _ = full_run
    size = sum(f.stat().st_size for f in out.rglob("*") if f.is_file())
    assert 1_000_000 < size < MAX_BYTES, size


def test_every_page_loads_cleanly_and_every_image_decodes(full_run, page):
    out, index, results = full_run
    pages = [*_pages(out), out / "speed.html"]
    for p in pages:
        _assert_page_ok(page, p)
    # a scene every renderer draws shows golden + 4 renders + 3 x (error, FLIP) maps at least
    page.goto(_url(out / "scenes" / "sphere_blinn_phong.html"))
    assert page.eval("document.images.length") >= 1 + 4 + 3 * 2
    assert _distinct_colors(page.screenshot()) > 50
    page.goto(_url(index))
    assert _distinct_colors(page.screenshot()) > 16


def test_failures_filter_on_the_full_matrix(full_run, page):
    out, index, results = full_run
    failing = sorted({r.scene for r in results if r.verdict in ("fail", "error")})
    assert failing  # far_from_origin fails for pyrender and Mitsuba by design (float32 far from the origin)
    page.goto(_url(index))
    visible = ("[...document.querySelectorAll('#matrix tbody tr')].filter(r => r.offsetParent !== null)"
               ".map(r => r.querySelector('td a').textContent)")
    assert len(page.eval(visible)) == len(scene_names())
    page.eval("document.getElementById('failures-only').click()")
    assert sorted(page.eval(visible)) == failing
    page.eval("document.getElementById('failures-only').click()")
    assert len(page.eval(visible)) == len(scene_names())


def test_two_clicks_to_the_wrong_pixels_of_a_real_renderer(full_run, page):
    out, index, results = full_run
    fail = next(r for r in results if r.verdict == "fail" and r.renderer in ("pyrender", "mitsuba"))
    page.goto(_url(index))
    page.eval("document.getElementById('failures-only').click()")  # click 1
    href = f"{fail.scene}.html#r-{report.slug(fail.renderer)}"
    page.click(f"[...document.querySelectorAll('#matrix tr.has-failure a')].find(a => a.getAttribute('href')"
               f".endsWith({json.dumps(href)}))")  # click 2
    assert page.eval("location.pathname").endswith(f"/scenes/{fail.scene}.html")
    fig = page.eval("(() => { const s = document.getElementById(location.hash.slice(1));"
                    " const img = s.querySelector('figure img');"
                    " return [img.closest('figure').className, img.naturalWidth,"
                    " Math.round(s.getBoundingClientRect().top), window.innerHeight]; })()")
    assert fig[0] == "fig-mask" and fig[1] > 0  # the coverage error mask: where the wrong pixels are
    assert -5 <= fig[2] < fig[3] / 2
    text = page.eval("document.getElementById(location.hash.slice(1)).innerText")
    assert re.search(r"coverage_diff_px", text) and "attribution" in text.lower()
    assert page.problems() == []


def test_speed_page_shows_every_ladder_of_the_sweep(full_run, page):
    out, _, _ = full_run
    doc = json.loads((out / "sweep" / "sweep.json").read_text())
    ladders = {p["ladder"] for p in doc["points"]}
    assert set(sweep.LADDERS) <= ladders  # every ladder of the registry ran
    page.goto(_url(out / "speed.html"))
    srcs = page.eval("[...document.images].filter(i => i.naturalWidth > 0).map(i => i.getAttribute('src'))")
    for ladder in sweep.LADDERS:
        assert any(f"sweep_{ladder}_" in s for s in srcs), ladder
    assert page.problems() == []
    assert _distinct_colors(page.screenshot()) > 16
