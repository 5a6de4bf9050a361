"""The first slice end to end: three scenes x (oracle, pyrender, Mitsuba), real renders.

What it must show: all 9 pairs pass; 0 differing coverage pixels for pyrender and
Mitsuba on triangle_coverage; SSIM >= 0.999 (pyrender) and >= 0.99 (Mitsuba) on
sphere_blinn_phong; depth within 1e-3 relative on cube_depth.
"""

import json

import pytest
from strict import require

from conformance import runner
from conformance.scene import select_scenes

NAMES = ["triangle_coverage", "cube_depth", "sphere_blinn_phong"]


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    out = tmp_path_factory.mktemp("slice")
    res, meta = runner.run(select_scenes(NAMES), ["oracle", "pyrender", "mitsuba"], out)
    return {(r.scene, r.renderer): r for r in res}, meta, out


@pytest.mark.parametrize("renderer", ["pyrender", "mitsuba"])
def test_external_renderers_are_available(results, renderer):
    _, meta, _ = results
    info = meta["renderers"][renderer]
    require(info["available"], f"{renderer}: {info['reason']}")
    assert info["info"], "a renderer reports its version and configuration"


def test_all_nine_pairs_pass(results):
    res, meta, _ = results
    for r in ("pyrender", "mitsuba"):
        require(meta["renderers"][r]["available"], f"{r}: {meta['renderers'][r]['reason']}")
    bad = {k: (v.verdict, v.message) for k, v in res.items() if v.verdict != "pass"}
    assert not bad
    assert len(res) == 9


def test_done_when_margins(results):
    res, meta, _ = results
    for r in ("pyrender", "mitsuba"):
        require(meta["renderers"][r]["available"], f"{r}: {meta['renderers'][r]['reason']}")
    for r in ("pyrender", "mitsuba"):
        assert res[("triangle_coverage", r)].metrics["coverage_diff_px"] == 0
        assert res[("cube_depth", r)].metrics["depth_rel_err"] <= 1e-3
    assert res[("sphere_blinn_phong", "pyrender")].metrics["ssim"] >= 0.999
    assert res[("sphere_blinn_phong", "mitsuba")].metrics["ssim"] >= 0.99


def test_report_and_results_written(results):
    from conformance import report

    _, _, out = results
    index = report.build(out)
    html = index.read_text()
    for name in NAMES:
        assert f'href="scenes/{name}.html"' in html
        page = (out / "scenes" / f"{name}.html").read_text()
        for r in ("oracle", "pyrender", "mitsuba"):
            assert f"../images/{name}/{r}_err.png" in page or "unavailable" in page
    lines = (out / "results.jsonl").read_text().splitlines()
    assert len(lines) == 9 and all(json.loads(x)["verdict"] for x in lines)
