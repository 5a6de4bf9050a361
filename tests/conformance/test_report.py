"""The HTML report: built from real runs, checked as files and in real headless Chromium.

Browser checks go through the DevTools protocol (tests/conformance/browser.py, standard
library only): every page loads without console errors, failed loads or CSP violations;
every image decodes; nothing outside the report folder is requested; the failures filter
hides passing rows; an index cell leads to the wrong pixels; screenshots are not blank;
markup from a scene file or a renderer is shown as text and runs nothing.
"""

from __future__ import annotations

import io
import json
import re
import shutil
import time
from html import unescape
from pathlib import Path

import numpy as np
import pytest
from strict import require

from conformance import cli, report, runner
from conformance.renderers.base import Renderer
from conformance.scene import load_scene, select_scenes

CHROMIUM = shutil.which("chromium")
XSS_TOPIC = "<script>alert(1)</script> topic"
XSS_DESCRIPTION = "<script>alert(1)</script> & <b>not bold</b>"
XSS_NAME = "xss_<img src=x onerror=alert(1)>"
XSS_SOURCE = "<i>source</i> & co"
MARKUP_MESSAGE = "<img src=x onerror=alert(2)><script>alert(3)</script> & <b>oops</b>"
SHIFTED, RAISES, UNAVAILABLE = "candidates:ShiftedPixelCenter", "candidates:Raises", "candidates:Unavailable"
MARKUP = "test_report:MarkupRaises"


class MarkupRaises(Renderer):
    """A candidate whose error message is markup (loaded by the runner's worker process)."""

    name = "markup"
    capabilities = frozenset({"coverage", "unlit", "perspective"})

    def render(self, scene):
        raise RuntimeError(MARKUP_MESSAGE)


def _xss_scene(tmp: Path) -> Path:
    text = (Path(load_scene("triangle_coverage").path)).read_text()
    text = re.sub(r'(?m)^topic = .*$', f"topic = '{XSS_TOPIC}'\nname = '{XSS_NAME}'", text)
    text = re.sub(r'(?s)description = """.*?"""', f"description = '{XSS_DESCRIPTION}'", text)
    text = text.replace('source = "unlit constant color: exact in float32 (measured 0)"', f"source = '{XSS_SOURCE}'")
    p = tmp / "xss.toml"
    p.write_text(text)
    return p


@pytest.fixture(scope="module")
def small_run(tmp_path_factory):
    """oracle + failing, raising, unavailable and markup candidates on 4 scenes (one of
    them only the oracle can render, one without a golden, with markup in its fields)."""
    tmp = tmp_path_factory.mktemp("report")
    scenes = select_scenes(["triangle_coverage", "jaggies_point", "jaggies_msaa4", str(_xss_scene(tmp))])
    out = tmp / "out"
    results, meta = runner.run(scenes, ["oracle", SHIFTED, RAISES, UNAVAILABLE, MARKUP], out, jobs=5, timeout=60)
    t0 = time.perf_counter()
    index = report.build(out)
    return out, index, {(r.scene, r.renderer): r for r in results}, time.perf_counter() - t0


@pytest.fixture(scope="module")
def page():
    require(CHROMIUM is not None, "chromium: apt-get install chromium")
    import browser

    with browser.Browser(CHROMIUM) as b:
        yield b.new_page()


def _pages(out: Path) -> list[Path]:
    return [out / "index.html", *sorted((out / "scenes").glob("*.html"))]


def _url(p: Path) -> str:
    return p.resolve().as_uri()


# --------------------------------------------------------------------------- files
def test_run_has_every_verdict_and_the_report_is_small_and_fast(small_run):
    out, index, res, build_s = small_run
    verdicts = {r.verdict for r in res.values()}
    assert {"pass", "fail", "error", "unavailable", "n/a"} <= verdicts
    assert res[("triangle_coverage", SHIFTED)].verdict == "fail"
    assert res[(XSS_NAME, MARKUP)].verdict == "error"
    assert res[(XSS_NAME, "oracle")].reference.startswith("live oracle render")
    size = sum(f.stat().st_size for d in ("images", "scenes") for f in (out / d).rglob("*") if f.is_file())
    assert size + index.stat().st_size < 3_000_000, size  # 4 scenes; a full run is ~4 MB
    assert build_s < 20, build_s
    assert not list(out.glob(".report-build-*"))


def test_index_matrix_counts_and_metadata(small_run):
    out, index, res, _ = small_run
    html = index.read_text()
    for v in ("pass", "fail", "error", "unavailable", "n/a"):
        n = sum(1 for r in res.values() if r.verdict == v)
        assert f">{v}: {n}<" in html
    assert 'href="scenes/triangle_coverage.html#r-candidates_ShiftedPixelCenter"' in html
    assert "coverage_diff_px = " in html  # the worst metric of the failing cell
    meta = json.loads((out / "run.json").read_text())
    for k in ("git_commit", "suite_version", "date"):
        assert str(meta[k]) in html
    assert "needs libfoo: apt-get install libfoo1" in html  # the unavailable renderer's reason
    for k, v in meta["renderers"]["oracle"]["info"].items():
        assert f"<dt>{k}</dt><dd>{v}</dd>" in html
    # failing rows are marked for the filter; the msaa scene only the oracle can render is not
    rows = re.findall(r'<tr class="(has-failure|no-failure)">\s*<td><a href="scenes/([^"]+)\.html"', html)
    assert ("no-failure", "jaggies_msaa4") in rows and ("has-failure", "triangle_coverage") in rows


def test_scene_page_contents(small_run):
    out, _, _, _ = small_run
    page = (out / "scenes" / "jaggies_point.html").read_text()
    for f in ("golden.png", "oracle.png", "candidates_ShiftedPixelCenter_err.png",
              "candidates_ShiftedPixelCenter_flip.png", "candidates_ShiftedPixelCenter_mask.png",
              "candidates_ShiftedPixelCenter_residual.png", "spectra.svg"):
        assert f'src="../images/jaggies_point/{f}"' in page
        assert (out / "images" / "jaggies_point" / f).stat().st_size > 0
    assert "against the golden" in page and "null-test floor" in page
    assert "black 0 \u2192 yellow" in page  # the heat map's scale is stated
    assert "renderer lacks: msaa" in (out / "scenes" / "jaggies_msaa4.html").read_text()
    # the failing pair shows its error mask first
    sec = page.split('id="r-candidates_ShiftedPixelCenter"')[1].split("</section>")[0]
    assert sec.index("fig-mask") < sec.index("fig-render")
    assert "violated" in sec and "candidate bug" not in sec
    # integer zoom, pixel-exact upscaling
    for w, dw in re.findall(r'width="(\d+)" height="\d+" data-w="(\d+)"', page):
        assert int(w) % int(dw) == 0
    assert "image-rendering: pixelated" in page


def test_static_and_self_contained(small_run):
    out, _, _, _ = small_run
    for p in _pages(out):
        html = p.read_text()
        csp = re.search(r'http-equiv="Content-Security-Policy" content="([^"]+)"', html)
        assert csp and "default-src 'none'" in unescape(csp.group(1))
        for url in re.findall(r'(?:src|href)="([^"]*)"', html):
            assert not re.match(r"^[a-z]+:|^//|^/", url), (p.name, url)  # relative only
            target = (p.parent / url.split("#")[0]).resolve() if url.split("#")[0] else p
            assert target.exists(), (p.name, url)


def test_markup_is_escaped_in_the_html(small_run):
    out, index, _, _ = small_run
    pages = list((out / "scenes").glob("xss_*.html"))
    assert len(pages) == 1
    scene_html, index_html = pages[0].read_text(), index.read_text()
    for html in (scene_html, index_html):
        assert "<script>alert" not in html and "<img src=x" not in html
        assert "<b>not bold</b>" not in html and "<b>oops</b>" not in html and "<i>source" not in html
        assert html.count("<script>") == 1  # the report's own
    assert "golden.png" in scene_html and "oracle.png" in scene_html  # its frames were found
    assert "&lt;script&gt;alert(1)&lt;/script&gt; &amp; &lt;b&gt;not bold&lt;/b&gt;" in scene_html
    assert "&lt;script&gt;alert(1)&lt;/script&gt; topic" in scene_html
    assert "xss_&lt;img src=x onerror=alert(1)&gt;" in index_html
    assert "&lt;i&gt;source&lt;/i&gt; &amp; co" in scene_html
    assert "&lt;img src=x onerror=alert(2)&gt;&lt;script&gt;alert(3)&lt;/script&gt;" in scene_html


def test_rebuild_is_robust_to_broken_input(small_run, tmp_path):
    src, _, _, _ = small_run
    out = tmp_path / "broken"
    shutil.copytree(src, out)
    (out / "images" / "stale.png").write_bytes(b"x")
    (out / "frames" / "triangle_coverage" / "oracle.npz").unlink()  # a missing frame
    (out / "frames" / "jaggies_point" / "golden.npz").unlink()  # a scene without reference frame
    (out / "frames" / "jaggies_msaa4" / "oracle.npz").write_bytes(b"not a zip")  # unreadable
    (out / "run.json").unlink()
    lines = (out / "results.jsonl").read_text().splitlines()
    r = json.loads(lines[0])
    r["metrics"].update(ssim=None, psnr="inf", max_abs="-inf")  # NaN and infinities as the runner writes them
    r["thresholds"]["ssim"] = {"min": 0.99, "max": None, "source": "test"}
    lines[0] = json.dumps(r)
    lines.append(json.dumps({"scene": "ghost", "renderer": "oracle", "verdict": "weird", "metrics": None}))
    lines.append('{"scene": "truncated", "rend')  # a run killed while writing
    (out / "results.jsonl").write_text("\n".join(lines) + "\n")
    assert cli.main(["report", str(out)]) == 0
    index = (out / "index.html").read_text()
    assert "run.json is missing" in index and "line " in index and "not valid JSON" in index
    assert not (out / "images" / "stale.png").exists()
    assert (out / "scenes" / "ghost.html").exists()
    tri = (out / "scenes" / "triangle_coverage.html").read_text()
    assert "no frame was saved for this pair" in tri and "NaN" in tri
    assert "no reference frame was saved" in (out / "scenes" / "jaggies_point.html").read_text()
    assert "could not be read" in (out / "scenes" / "jaggies_msaa4.html").read_text()


def test_large_images_are_reduced_and_error_maps_keep_every_wrong_pixel(tmp_path):
    from conformance import golden
    from oracle.scene import Frame

    out = tmp_path / "big"
    h, w = 40, 2100  # longer than images.MAX_SIDE: shown reduced 3x
    ref = Frame(color=np.full((h, w, 3), 0.5, np.float32), depth=np.ones((h, w), np.float32))
    bad = ref.color.copy()
    bad[7, 1001] = 0.0  # a single wrong pixel
    (out / "frames" / "big").mkdir(parents=True)
    (out / "frames" / "big" / "golden.npz").write_bytes(golden.frame_bytes(ref))
    (out / "frames" / "big" / "cand.npz").write_bytes(golden.frame_bytes(Frame(color=bad, depth=ref.depth)))
    (out / "results.jsonl").write_text(json.dumps({"scene": "big", "renderer": "cand", "verdict": "fail",
                                                   "metrics": {"max_abs": 0.5}, "message": "max_abs"}) + "\n")
    report.build(out)
    page = (out / "scenes" / "big.html").read_text()
    assert "shown reduced 3x" in page and f'width="{w * 1}" height="{h * 1}" data-w="{w}"' in page
    from PIL import Image

    heat = np.asarray(Image.open(out / "images" / "big" / "cand_err.png").convert("RGB"))
    assert heat.shape == (h // 3, w // 3, 3)
    assert np.count_nonzero(heat.sum(axis=-1) > 200) == 1  # the wrong pixel survived max-pooling


def test_worst_metric():
    th = {"ssim": {"min": 0.99, "max": None, "source": "s"}, "coverage_diff_px": {"min": None, "max": 0, "source": "s"},
          "max_abs": {"min": None, "max": 0.01, "source": "s"}}
    r = {"verdict": "pass", "metrics": {"ssim": 0.999, "coverage_diff_px": 0, "max_abs": 0.002}, "thresholds": th}
    assert report.worst_metric(r) == "max_abs = 0.002 (max 0.01)"  # 20% of its tolerance; ssim 10%
    r["metrics"]["max_abs"] = 0.0005
    assert report.worst_metric(r) == "ssim = 0.999 (min 0.99)"
    r = {"verdict": "fail", "metrics": {"ssim": 0.98, "coverage_diff_px": 3, "max_abs": 0.02}, "thresholds": th}
    assert report.worst_metric(r) == "coverage_diff_px = 3 (max 0)"
    r["metrics"]["ssim"] = None
    assert report.worst_metric(r).startswith("ssim = NaN")
    assert report.worst_metric({"verdict": "error", "message": "boom\ntrace"}) == "boom"
    assert report.slug("../x y") == "_.._x_y" and report.slug("") == "_"


# --------------------------------------------------------------------------- browser
def _assert_page_ok(page, p: Path) -> None:
    page.goto(_url(p))
    assert page.problems() == [], (p.name, page.problems())
    bad = page.eval("[...document.images].filter(i => !(i.complete && i.naturalWidth > 0)).map(i => i.src)")
    assert bad == [], (p.name, bad)
    foreign = [u for u in page.requested_urls() if not u.startswith("file://")]
    assert foreign == [], (p.name, foreign)


def _distinct_colors(png: bytes) -> int:
    from PIL import Image

    a = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).reshape(-1, 3)
    return len(np.unique(a[:: max(1, len(a) // 200_000)], axis=0))


def test_pages_load_cleanly_in_chromium(small_run, page):
    out, _, _, _ = small_run
    for p in _pages(out):
        _assert_page_ok(page, p)
    page.goto(_url(out / "scenes" / "jaggies_point.html"))
    assert page.eval("getComputedStyle(document.querySelector('img.px')).imageRendering") == "pixelated"
    n = page.eval("document.images.length")
    assert n >= 20
    assert _distinct_colors(page.screenshot()) > 50


def test_failures_filter_hides_passing_rows(small_run, page):
    out, index, _, _ = small_run
    page.goto(_url(index))
    visible = ("[...document.querySelectorAll('#matrix tbody tr')].filter(r => r.offsetParent !== null)"
               ".map(r => r.querySelector('td a').textContent)")
    everything = page.eval(visible)
    assert "jaggies_msaa4" in everything and "triangle_coverage" in everything
    page.eval("document.getElementById('failures-only').click()")
    failing = page.eval(visible)
    assert "jaggies_msaa4" not in failing  # all pass or n/a
    assert {"triangle_coverage", "jaggies_point", XSS_NAME} <= set(failing)
    assert page.eval("document.getElementById('shown-count').textContent") == f"{len(failing)} of {len(everything)} scenes shown"
    page.eval("document.getElementById('failures-only').click()")
    assert page.eval(visible) == everything
    assert _distinct_colors(page.screenshot()) > 16


def test_two_clicks_from_the_index_to_the_wrong_pixels(small_run, page):
    out, index, _, _ = small_run
    page.goto(_url(index))
    page.eval("document.getElementById('failures-only').click()")  # click 1: only failures
    page.click("[...document.querySelectorAll('#matrix tr.has-failure a')].find(a => a.getAttribute('href')"
               ".endsWith('triangle_coverage.html#r-candidates_ShiftedPixelCenter'))")  # click 2: the cell
    assert page.eval("location.pathname").endswith("/scenes/triangle_coverage.html")
    first = page.eval("(() => { const s = document.getElementById(location.hash.slice(1));"
                      " const img = s.querySelector('figure img');"
                      " return [img.closest('figure').className, img.naturalWidth,"
                      " Math.round(s.getBoundingClientRect().top), window.scrollY, window.innerHeight]; })()")
    assert first[0] == "fig-mask" and first[1] > 0  # the coverage error mask comes first
    top, scroll_y, height = first[2:]
    assert scroll_y > 0 and -5 <= top < height / 2  # scrolled to the renderer's section
    assert page.problems() == []


def test_markup_renders_as_text_and_runs_nothing(small_run, page):
    out, index, _, _ = small_run
    for p in [index, *(out / "scenes").glob("xss_*.html")]:
        page.goto(_url(p))
        time.sleep(0.2)  # give an injected handler the chance to fire
        assert page.events("Page.javascriptDialogOpening") == []
        text = page.eval("document.body.innerText")
        assert XSS_NAME in text
        if p != index:
            for s in (XSS_TOPIC, XSS_DESCRIPTION, XSS_SOURCE, MARKUP_MESSAGE):
                assert s in text, s
        assert page.eval("document.scripts.length") == 1
        assert page.eval("[...document.images].filter(i => i.getAttribute('src') === 'x').length") == 0
        assert page.problems() == []


def test_report_with_real_renderers(tmp_path, page):
    out = tmp_path / "real"
    _, meta = runner.run(select_scenes(["sphere_blinn_phong"]), ["oracle", "pyrender", "mitsuba"], out, jobs=3)
    for r in ("pyrender", "mitsuba"):
        require(meta["renderers"][r]["available"], f"{r}: {meta['renderers'][r]['reason']}")
    index = report.build(out)
    html = index.read_text()
    assert "GL_RENDERER" in html and "variant" in html  # renderer configurations
    for p in _pages(out):
        _assert_page_ok(page, p)
    assert page.eval("document.images.length") >= 3 + 4 * 3
    assert _distinct_colors(page.screenshot()) > 50


def test_speed_page_from_a_sweep(tmp_path):
    from conformance import report, runner
    from conformance.report.png import write_png
    from conformance.scene import select_scenes

    runner.run(select_scenes(["triangle_coverage"]), ["oracle"], tmp_path)
    sw = tmp_path / "sweep"
    sw.mkdir()
    (sw / "sweep.json").write_text(json.dumps({"machine": {"cpus": 2}, "points": [], "plots": [
        {"ladder": "coverage", "family": "jaggies", "png": "sweep_coverage_jaggies.png"}]}))
    write_png(sw / "sweep_coverage_jaggies.png", np.zeros((4, 4, 3), np.uint8))
    (sw / "tables.md").write_text("| ladder | <b>time</b> |\n")
    report.build(tmp_path)
    page = (tmp_path / "speed.html").read_text()
    assert 'src="sweep/sweep_coverage_jaggies.png"' in page and "&lt;b&gt;time&lt;/b&gt;" in page
    assert 'href="speed.html"' in (tmp_path / "index.html").read_text()


def test_power_page_shows_the_published_measurement(tmp_path):
    """power.html: one row per stage of conformance/report/power.json (the measurement
    test_mutants checks), with its rates, and the index links it."""
    from conformance import report, runner
    from conformance.report import power
    from conformance.scene import select_scenes

    doc = power.load()
    assert doc and doc["stages"]
    runner.run(select_scenes(["triangle_coverage"]), ["oracle"], tmp_path)
    report.build(tmp_path)
    page = unescape((tmp_path / "power.html").read_text())
    for r in doc["stages"]:
        row = (f"<td>{r['stage']}</td><td>{r['mutants']}</td><td>{r['caught']}</td>\n<td>{r['detection']:.0%}</td>"
               f"<td>{r['pairs']}</td><td>{r['right']}</td><td>{r['right_stage']:.0%}</td>")
        assert row in page, row
    assert all(m["name"] in page for m in doc["mutants"])
    assert 'href="power.html"' in (tmp_path / "index.html").read_text()


REPORT_AFTER_FLIP = '''
import sys
from pathlib import Path

import numpy as np

from conformance import report, runner
from conformance.judging import metrics
from conformance.scene import select_scenes

if __name__ == "__main__":
    out = Path(sys.argv[1])
    a = np.random.default_rng(0).random((64, 64, 3)).astype(np.float32)
    metrics.flip(a, a * 0.9)  # FLIP's native (OpenMP) thread pool now exists in this process
    runner.run(select_scenes(["jaggies_*", "siemens_star_*", "triangle_coverage", "cube_depth"]), ["oracle"], out)
    report.PARALLEL_MIN_PAIRS = 9
    report.build(out)  # >= PARALLEL_MIN_PAIRS pairs: built in worker processes
    print("built", len(list((out / "scenes").glob("*.html"))))
'''


def test_parallel_report_build_after_flip_in_the_parent(tmp_path):
    """Regression: report workers were forked; a process that had run FLIP once (as a test
    session or a ``conformance run`` does) hung forever in the workers' first FLIP call."""
    import subprocess
    import sys

    script = tmp_path / "build_after_flip.py"
    script.write_text(REPORT_AFTER_FLIP)
    p = subprocess.run([sys.executable, str(script), str(tmp_path / "out")], capture_output=True, text=True,
                       timeout=300, cwd=Path(__file__).resolve().parents[2])
    assert p.returncode == 0, p.stderr[-2000:]
    assert p.stdout.strip().endswith("built 9")


def test_spectra_svg_is_the_numbers_drawn():
    """The hand-written spectra plot: well-formed SVG, one polyline per drawable curve (zero
    bins left out), larger power drawn higher, names escaped, every curve in the legend
    (an identical renderer too), the same bytes for the same numbers."""
    import xml.etree.ElementTree as ET

    from conformance.report import spectra

    f = np.linspace(0.01, 0.7, 40)
    ref = (f, 1e4 * np.exp(-5 * f))
    floor = (f, 1e-2 + 0.0 * f, -30.0)
    rising = np.where(f < 0.2, 0.0, 1e-3 * f)  # zero bins below 0.2
    curves = [("<b>evil</b>", f, rising, -40.0), ("same", f, np.zeros_like(f), float("-inf"))]
    svg = spectra.plot_svg(curves, floor, ref)
    assert svg == spectra.plot_svg(curves, floor, ref)
    root = ET.fromstring(svg)
    ns = "{http://www.w3.org/2000/svg}"
    lines = root.findall(f"{ns}polyline")
    assert len(lines) == 3  # ref, floor, the rising curve; "same" has no drawable bin
    pts = [np.array([[float(v) for v in p.split(",")] for p in ln.get("points").split()]) for ln in lines]
    assert len(pts[2]) == int(np.count_nonzero(rising))
    x0, y0, x1, y1 = spectra._AREA
    for p in pts:
        assert np.all(np.diff(p[:, 0]) > 0) and p[:, 0].min() >= x0 and p[:, 0].max() <= x1
    assert np.all(np.diff(pts[0][:, 1]) > 0)  # the falling spectrum goes down the page
    assert np.all(np.diff(pts[2][:, 1]) < 0)  # the rising residual goes up
    assert float(np.ptp(pts[1][:, 1])) < 1e-6  # a constant floor is a horizontal line
    text = "".join(t.text or "" for t in root.iter(f"{ns}text"))
    assert "<b>evil</b>: AE = -40.0 dB" in text and b"<b>" not in svg
    assert "same: AE = -inf dB (no residual)" in text and "null-test floor" in text
