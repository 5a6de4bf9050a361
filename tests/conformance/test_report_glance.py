"""The report at a glance: thumbnails in the index colored by verdict, flicker / swipe
between any two frames on a scene page (in headless Chromium, as the other report tests)."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from strict import require

from conformance import report, runner
from conformance.scene import select_scenes

HERE = Path(__file__).resolve().parent
CHROMIUM = shutil.which("chromium")
WRONG = "ci_candidates:AlwaysWrong"


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    mp = pytest.MonkeyPatch()
    tmp = tmp_path_factory.mktemp("glance")
    mp.setenv("GFX_ORACLE_KEY_DIR", str(tmp / "keys"))
    mp.syspath_prepend(str(HERE))
    out = tmp / "out"
    runner.run(select_scenes(["triangle_coverage", "cube_depth"]), ["oracle", WRONG], out)
    report.build(out)
    yield out
    mp.undo()


@pytest.fixture(scope="module")
def page():
    require(CHROMIUM is not None, "chromium: apt-get install chromium")
    import browser

    with browser.Browser(CHROMIUM) as b:
        yield b.new_page()


def test_index_has_a_thumbnail_per_frame(run):
    html = (run / "index.html").read_text()
    assert html.count('class="thumb golden"') == 2
    assert html.count('class="thumb"') == 4  # 2 scenes x 2 renderers
    for src in ("images/triangle_coverage/golden.png", "images/cube_depth/oracle.png"):
        assert f'src="{src}"' in html and (run / src).is_file()


def test_thumbnails_are_framed_in_the_verdicts_color(run, page):
    page.goto((run / "index.html").resolve().as_uri())
    assert page.problems() == []
    colors = page.eval("[...document.querySelectorAll('#matrix td.cell')].map(td => [td.className, "
                       "getComputedStyle(td.querySelector('img.thumb')).borderTopColor, "
                       "td.querySelector('img.thumb').naturalWidth])")
    by = {}
    for cls, color, w in colors:
        assert w > 0
        by.setdefault(cls.split()[-1], set()).add(color)
    assert set(by) == {"v-pass", "v-fail"} and len(by["v-pass"]) == len(by["v-fail"]) == 1
    assert by["v-pass"] != by["v-fail"]


def test_swipe_and_flicker_between_any_two_frames(run, page):
    page.goto((run / "scenes" / "triangle_coverage.html").resolve().as_uri())
    assert page.problems() == []
    options = page.eval("[...document.querySelectorAll('#cmp-a option')].map(o => o.textContent)")
    assert options == ["golden", "oracle", WRONG]
    assert page.eval("document.getElementById('cmp-img-b').style.clipPath") == "inset(0px 50% 0px 0px)"
    page.eval("(() => { const s = document.getElementById('cmp-b'); s.selectedIndex = 2;"
              " s.dispatchEvent(new Event('change')); const p = document.getElementById('cmp-pos');"
              " p.value = 80; p.dispatchEvent(new Event('input')); })()")
    b = page.eval("[document.getElementById('cmp-img-b').getAttribute('src'),"
                  " document.getElementById('cmp-img-b').style.clipPath]")
    assert "AlwaysWrong" in b[0] and b[1] == "inset(0px 20% 0px 0px)"
    page.eval("document.querySelector('input[name=cmp-mode][value=flicker]').click()")
    seen = page.eval("new Promise(r => { const img = document.getElementById('cmp-img-b'); const v = new Set();"
                     " const t = setInterval(() => v.add(img.style.visibility), 100);"
                     " setTimeout(() => { clearInterval(t); r([...v].sort()); }, 1300); })")
    assert seen == ["hidden", "visible"]
    assert page.eval("document.getElementById('cmp-img-b').style.clipPath") == "none"
    assert page.problems() == []


def test_an_expected_failure_shows_its_reason_in_the_report(tmp_path, monkeypatch):
    from conformance.ci.expectations import Expectations, parse

    monkeypatch.setenv("GFX_ORACLE_KEY_DIR", str(tmp_path / "keys"))
    monkeypatch.syspath_prepend(str(HERE))
    exp = Expectations(parse(f'[[expect]]\nscene = "cube_depth"\nrenderer = "{WRONG}"\nverdict = "fail"\n'
                             'reason = "the depth path is off by one column"\n', "e.toml"))
    runner.run(select_scenes(["cube_depth"]), [WRONG], tmp_path / "out", expectations=exp)
    report.build(tmp_path / "out")
    index = (tmp_path / "out" / "index.html").read_text()
    assert ">expected-fail</a>" in index and "expected: the depth path is off by one column" in index
    page = (tmp_path / "out" / "scenes" / "cube_depth.html").read_text()
    assert "judged fail; expectation: the depth path is off by one column" in page
    assert "Failing pair: the coverage error mask comes first" in page
