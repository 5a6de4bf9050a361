"""Speed against error (conformance sweep) and the runner's executors (local, dask)."""

import json

import numpy as np
import pytest
from strict import require  # tests/strict.py (tests/ has no __init__.py)

from conformance import cli, runner, sweep
from conformance.scene import load_scene, select_scenes
from oracle.raster import analytic_coverage
from oracle.raycast import certified_first_hit, pixel_rays

MSAA = ["point", "msaa2", "msaa4", "msaa8", "msaa16"]


# ------------------------------------------------------------------ references
def test_exact_coverage_equals_the_oracles_analytic_coverage():
    rng = np.random.default_rng(7)
    for _ in range(25):
        tri = rng.uniform(-4, 22, (3, 2))
        np.testing.assert_allclose(sweep.exact_coverage(tri, 17, 13), analytic_coverage(tri, 17, 13), atol=1e-12)
    # a horizontal edge and an edge along a pixel boundary
    for tri in ([[0.5, 1.0], [9.5, 1.0], [5.0, 7.0]], [[2.0, 0.0], [2.0, 6.0], [9.0, 3.3]]):
        np.testing.assert_allclose(sweep.exact_coverage(np.array(tri), 12, 8), analytic_coverage(tri, 12, 8),
                                   atol=1e-12)


def test_lanczos_downsample_keeps_constants_and_the_reference_is_band_limited():
    img = np.full((32, 48, 3), 0.25)
    np.testing.assert_allclose(sweep.lanczos_downsample(img, 4), 0.25, atol=1e-12)
    # jaggies: the reference holds the triangle's exact area (to the Lanczos kernel's
    # renormalization at the image border) and differs from the box-filtered exact
    # coverage only along the edge, by at most its ringing
    sc = load_scene("jaggies_point").scene
    ref = sweep.analytic_reference(sc, 8)
    assert ref.shape == (sc.height, sc.width, 3)
    box = sweep.exact_coverage(sweep.screen_triangles(sc, sc.width, sc.height)[0], sc.width, sc.height)
    cov = (ref[..., 0] - 0.05) / 0.95
    assert abs(cov.sum() - box.sum()) < 0.005 * box.sum()
    inner = np.abs(cov - box)[4:-4, 4:-4]
    assert inner.max() < 0.2 and np.median(inner) < 1e-3


# ------------------------------------------------------------------ the sweep
@pytest.fixture(scope="module")
def jaggies_sweep(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep")
    doc = sweep.run_sweep(out, ["jaggies_point"], ["oracle", "pyrender"], ladders=["coverage"],
                          settings={"coverage": MSAA})
    return out, doc


def test_sweep_writes_sweep_json_plots_and_tables(jaggies_sweep):
    out, doc = jaggies_sweep
    on_disk = json.loads((out / "sweep.json").read_text())
    assert on_disk["points"] and on_disk["machine"]["cpus"] and on_disk["repeats"] >= 5
    ok = [p for p in on_disk["points"] if p["status"] == "ok"]
    for p in ok:
        assert set(p) >= {"ladder", "family", "scene", "renderer", "setting", "time_median_s", "time_spread_s",
                          "error", "metric", "floor"}
        assert p["n_runs"] >= 5 and len(p["times_s"]) == p["n_runs"]
        assert p["time_median_s"] > 0 and p["time_spread_s"] >= 0
        assert p["metric"] == "ae_db" and np.isfinite(p["floor"])
    assert any(p["pareto"] for p in ok)
    for ext in ("png", "svg"):
        f = out / f"sweep_coverage_jaggies.{ext}"
        assert f.exists() and f.stat().st_size > 5000
    md = (out / "tables.md").read_text()
    assert "Equal time" in md and "Equal quality" in md and "coverage/jaggies" in md


def test_ae_falls_with_msaa_count_on_jaggies(jaggies_sweep):
    """Each doubling of the MSAA count estimates every edge pixel's coverage with about
    twice as many levels, so AE must not rise by more than 1 dB from one level to the
    next, unless both are within 3 dB of the floor (alias-free, docs/METRICS.md).
    Measured: point -22.0, msaa2 -26.3, msaa4 -30.5, msaa8 -31.5, msaa16 -35.2 dB
    (floor -32.0 dB)."""
    _, doc = jaggies_sweep
    ae = {p["setting"]: p["error"] for p in doc["points"] if p["renderer"] == "oracle"}
    floor = next(p["floor"] for p in doc["points"] if p["renderer"] == "oracle")
    for a, b in zip(MSAA, MSAA[1:], strict=False):
        assert ae[b] <= ae[a] + 1.0 or ae[b] <= floor + 3.0, (a, b, ae)
    assert ae["point"] - ae["msaa16"] >= 10.0, ae
    assert ae["msaa16"] <= floor + 3.0, (ae, floor)


def test_pyrender_is_on_the_same_coverage_ladder(jaggies_sweep):
    """pyrender's coverage equals the oracle's (test_pyrender: 0 px differ), so its point
    and msaa4 AE are the oracle's; the MSAA counts its adapter lacks are skipped with why."""
    _, doc = jaggies_sweep
    pts = {p["setting"]: p for p in doc["points"] if p["renderer"] == "pyrender"}
    require(pts["point"]["status"] == "ok", pts["point"].get("message", ""))
    ora = {p["setting"]: p["error"] for p in doc["points"] if p["renderer"] == "oracle"}
    for s in ("point", "msaa4"):
        assert abs(pts[s]["error"] - ora[s]) < 0.5, (s, pts[s]["error"], ora[s])
    assert pts["msaa8"]["status"] == "skipped" and "msaa8" in pts["msaa8"]["message"]


def test_texture_and_shadow_ladders_rank_their_settings(tmp_path):
    """Zone plate: nearest without mipmaps aliases (measured +15 dB) far more than
    trilinear (-4 dB). Shadow maps: a 128^2 map misclassifies more pixels than a 1024^2
    one at the same bias (measured 50 vs 12 px on the directional scene)."""
    doc = sweep.run_sweep(tmp_path, ["zone_plate_trilinear", "shadow_directional_map"], ["oracle"],
                          ladders=["texture", "shadow"], texture_factor=2,
                          settings={"texture": ["nearest", "linear_mipmap_linear"], "shadow": ["size128", "size1024"]})
    err = {(p["family"], p["setting"]): p["error"] for p in doc["points"] if p["status"] == "ok"}
    assert err[("zone_plate", "nearest")] > err[("zone_plate", "linear_mipmap_linear")] + 10.0, err
    biased = [p for p in doc["points"] if p["family"] == "shadow_directional"]
    by_size = {p["setting"]: p["error"] for p in biased if p["series"].startswith("oracle bias 0.0005+1.5m")}
    assert by_size["size128"] > by_size["size1024"] >= 0, by_size
    assert all(p["metric"] == "misclassified_px" and p["floor"] == 0 for p in biased)
    assert (tmp_path / "sweep_shadow_shadow_directional.png").exists()


def test_precision_ladder_float32_error_is_above_the_storage_floor(tmp_path):
    doc = sweep.run_sweep(tmp_path, ["sphere_blinn_phong"], ["oracle"], ladders=["precision"])
    pts = {p["setting"]: p for p in doc["points"]}
    assert pts["float64 oracle.shading"]["error"] == 0.0
    assert pts["float64 one formula"]["error"] < 1e-12  # the same formula as the oracle's
    f32 = pts["float32 one formula"]
    assert f32["floor"] < f32["error"] < 1e-4


def test_sweep_cli(tmp_path, capsys):
    assert cli.main(["sweep", "--scene", "slivers_point", "--quick", "--renderer", "oracle",
                     "--out", str(tmp_path)]) == 0
    assert "sweep.json" in capsys.readouterr().out
    pts = json.loads((tmp_path / "sweep.json").read_text())["points"]
    # slivers_point starts two families: the coverage ladder and the raster precision one
    assert {p["setting"] for p in pts if p["ladder"] == "coverage"} == set(sweep.REGISTRY["coverage"].quick["coverage"])
    assert {p["setting"] for p in pts if p["ladder"] == "precision"} == {v[1] for v in sweep.RASTER_VARIANTS}
    assert cli.main(["sweep", "--scene", "nosuch*", "--out", str(tmp_path)]) == 2
    assert "matches no scene" in capsys.readouterr().err
    assert cli.main(["sweep", "--scene", "cube_depth", "--out", str(tmp_path)]) == 2
    assert "no sweepable scene" in capsys.readouterr().err
    assert cli.main(["sweep", "--repeats", "3", "--scene", "slivers_point", "--out", str(tmp_path)]) == 2
    assert cli.main(["sweep", "--ladder", "nosuch", "--out", str(tmp_path)]) == 2


# ------------------------------------------------------------------ executors
def _by_pair(results):
    return {(r.scene, r.renderer): r for r in results}


def test_dask_executor_gives_the_same_results_as_the_local_run(tmp_path):
    """The same pairs on a dask.distributed LocalCluster (loopback only: one worker
    process, two threads, reached through ``dask://127.0.0.1:PORT`` as the CLI does): the
    same verdicts, metrics and frames; a crashing candidate still costs only its pair.
    dask's worker processes are daemonic, as by default: renderer workers are plain
    subprocesses, which a daemonic process may start."""
    try:
        import dask
        import distributed
    except ImportError as e:  # a failure under CONFORMANCE_STRICT=1, as every missing part
        require(False, f"dask.distributed: pip install 'gfx-oracle[dask]' ({e})")

    scenes = select_scenes(["triangle_coverage", "cube_depth", "jaggies_msaa4"])
    specs = ["oracle", "candidates:CrashesOnCube", "gl_candidate:GLWindowRaster"]
    local, _ = runner.run(scenes, specs, tmp_path / "local", timeout=60)
    with dask.config.set({"distributed.worker.daemon": True}), distributed.LocalCluster(
            n_workers=1, threads_per_worker=2, processes=True, host="127.0.0.1", dashboard_address=None) as cluster:
        url = "dask://" + cluster.scheduler_address.removeprefix("tcp://")  # dask://127.0.0.1:PORT
        with runner.open_executor(url) as executor:
            remote, meta = runner.run(scenes, specs, tmp_path / "dask", timeout=60, executor=executor)
        with distributed.Client(cluster) as client:  # open_executor stopped the kept renderer processes
            assert all(n == 0 for n in client.run(runner.release_workers).values())
    a, b = _by_pair(local), _by_pair(remote)
    assert a.keys() == b.keys()
    for k in a:
        assert (a[k].verdict, a[k].metrics, a[k].thresholds, a[k].reference, a[k].reference_frame) == \
            (b[k].verdict, b[k].metrics, b[k].thresholds, b[k].reference, b[k].reference_frame), k
    assert b[("cube_depth", "candidates:CrashesOnCube")].verdict == "crash"
    assert "crashed" in b[("cube_depth", "candidates:CrashesOnCube")].message
    assert b[("triangle_coverage", "oracle")].verdict == "pass"
    assert meta["renderers"]["oracle"]["available"]
    lines = (tmp_path / "dask" / "results.jsonl").read_text().splitlines()
    assert len(lines) == 9
    # a bottom-left renderer's own reference comes back from the executor with its frame
    own = b[("jaggies_msaa4", "gl_candidate:GLWindowRaster")].reference_frame
    assert own.endswith(".reference.npz")
    assert (tmp_path / "dask" / own).read_bytes() == (tmp_path / "local" / own).read_bytes()
    for sc in ("triangle_coverage", "cube_depth"):
        assert (tmp_path / "dask" / "frames" / sc / "oracle.npz").read_bytes() == \
            (tmp_path / "local" / "frames" / sc / "oracle.npz").read_bytes()


def test_executor_option_errors_are_usage_errors(tmp_path, capsys):
    assert cli.main(["run", "--scene", "triangle_coverage", "--executor", "ftp://x", "--out", str(tmp_path)]) == 2
    assert "dask://HOST:PORT" in capsys.readouterr().err


# ------------------------------------------------------------------ implicit ladders
def _ray_sphere(o, d, r=1.0):
    """First hit of rays o + t d (unit d) with the sphere |p| = r: closed form."""
    b = d @ o
    disc = b * b - (o @ o - r * r)
    t = -b - np.sqrt(np.where(disc >= 0, disc, 0.0))
    return np.where((disc >= 0) & (t > 0), t, np.inf)


def _ray_torus(o, d, big, small):
    """First hit with the seed's torus about z, ``(|p|^2 + R^2 - r^2)^2 = 4 R^2 (x^2 + y^2)``,
    from the real roots of its quartic in t (numpy.roots per ray)."""
    out = np.full(len(d), np.inf)
    for i, di in enumerate(d):
        a = np.array([1.0, 2 * di @ o, o @ o + big * big - small * small])  # |p|^2 + R^2 - r^2
        q = np.array([di[0] ** 2 + di[1] ** 2, 2 * (o[0] * di[0] + o[1] * di[1]), o[0] ** 2 + o[1] ** 2])
        r = np.roots(np.polysub(np.polymul(a, a), 4 * big * big * q))
        r = r.real[(np.abs(r.imag) < 1e-7) & (r.real > 0)]
        if r.size:
            out[i] = r.min()
    return out


def test_implicit_reference_equals_the_closed_form_ray_intersections():
    """The certified march (no tracer, no mesh) against closed forms: ray-sphere on the
    algebraic sphere (Lipschitz bound 2 rho) and on its SDF (bound 1), ray-torus (the
    quartic) on a row of the torus scene's rays. Hit masks agree except on the rays the
    reference itself reports uncertain (grazing ones), hit distances agree to 1e-9, and
    the exact first hit lies in the certified interval [lower, t] of every hit."""
    sc = load_scene("implicit_sphere").scene
    eye, dirs, _ = pixel_rays(sc)
    exact = _ray_sphere(eye, dirs)
    bounds = np.array([[-1.3] * 3, [1.3] * 3])
    for f, lam in ((lambda p: np.sum(p * p, axis=-1) - 1.0, 2 * np.linalg.norm(eye)),
                   (lambda p: np.linalg.norm(p, axis=-1) - 1.0, 1.0)):
        res = certified_first_hit(f, eye, dirs, bounds, lam)
        t = res.t
        assert np.count_nonzero(np.isfinite(t) != np.isfinite(exact)) <= res.uncertain <= 20
        both = np.isfinite(t) & np.isfinite(exact)
        assert both.sum() > 10000 and np.max(np.abs(t[both] - exact[both])) < 1e-9
        assert np.all(res.lower[both] <= exact[both] + 1e-12) and np.all(exact[both] <= t[both] + 1e-12)
    tsf = load_scene("implicit_torus")
    surf = sweep.implicit_surface(tsf)
    eye, dirs, _ = pixel_rays(tsf.scene)
    rows = dirs.reshape(160, 160, 3)[[60, 80, 100]].reshape(-1, 3)
    res = certified_first_hit(surf.f, eye, rows, surf.bounds, surf.lipschitz)
    t = res.t
    exact = _ray_torus(eye, rows, 1.0, 0.35)
    assert np.isfinite(exact).sum() > 100
    assert np.count_nonzero(np.isfinite(t) != np.isfinite(exact)) <= res.uncertain
    both = np.isfinite(t) & np.isfinite(exact)
    assert np.max(np.abs(t[both] - exact[both])) < 1e-7
    assert np.all(res.lower[both] <= exact[both] + 1e-9)


def test_lipschitz_bounds_of_the_implicit_scenes():
    """1 for SDFs and their (smooth) CSG; 2 rho for |p|^2 - r^2 (its gradient is 2 p)."""
    b = np.array([[-1.5] * 3, [1.5] * 3])
    eye = np.array([0.0, 0.0, 4.0])
    assert sweep.lipschitz_bound("smooth_union(sphere([0, 0, 0], 1), box([1, 0, 0], [1, 1, 1]), 0.2)", b, eye) == 1
    assert sweep.lipschitz_bound("algebraic_sphere([0, 0, 0], 1.0)", b, eye) == pytest.approx(8.0)
    assert sweep.lipschitz_bound("algebraic_torus([0, 0, 0], 1.0, 0.3)", b, eye) == pytest.approx(10.0)
    assert sweep.lipschitz_bound("algebraic_heart([0, 0, 0], 1.0)", b, eye) is None


def test_sphere_tracing_oversteps_a_field_steeper_than_lambda():
    """|p|^2 - 1 from the eye (|eye| = 3.27): lambda = 1 makes a first step of |eye|^2 - 1
    = 9.7, longer than the whole way through the sphere (|eye| + 1 = 4.3), so every ray
    steps over it (hard case 16): every hit pixel is lost, none gained. With the
    field's bound (2 |eye|) 128 steps find all but a few grazing pixels."""
    sf = load_scene("implicit_sphere")
    pts, info = sweep.sphere_tracing_points("trace_implicit_sphere", sf, quick=True)
    px = {(p["series"], p["setting"]): p for p in pts if p["metric"] == "misclassified_px"}
    hit_px = info["hit_px"]
    over = px[("lambda 1 (oversteps), eps 0.001", "steps128")]
    assert over["error"] == hit_px and over["extra"]["false_hit_px"] == 0
    bound = px[(f"lambda {info['lipschitz']:.3g} (bound), eps 0.001", "steps128")]
    assert bound["error"] < 0.01 * hit_px < px[(bound["series"], "steps16")]["error"]
    assert all(p["n_runs"] >= 5 and p["time_median_s"] > 0 for p in pts)
    depth = [p for p in pts if p["family"] == "trace_implicit_sphere_depth"]
    assert all(p["status"] == "no_hits" for p in depth if p["series"].startswith("lambda 1 "))


def test_sphere_tracing_depth_error_falls_with_epsilon_on_an_sdf():
    """On an SDF (csg_difference, lambda = 1) the trace stops where f < eps, so the hit
    depth error scales with eps: measured ~1.4 eps (a decade of eps, a decade of error);
    asserted: at least 25x smaller for two decades, and 16 steps misclassify far more pixels
    than 512 at eps 1e-4 (rays that ran out of steps)."""
    sf = load_scene("csg_difference")
    pts, _ = sweep.sphere_tracing_points("trace_csg_difference", sf, settings=["steps16", "steps512"],
                                         eps_values=[1e-2, 1e-4])
    err = {(p["params"]["eps"], p["setting"], p["metric"]): p["error"] for p in pts}
    d = [err[(e, "steps512", "depth_mean_abs")] for e in (1e-2, 1e-4)]
    assert d[0] > 25 * d[1] > 0, d
    assert d[1] < 5e-4
    assert err[(1e-4, "steps16", "misclassified_px")] > 10 * err[(1e-4, "steps512", "misclassified_px")] + 10


def test_marching_cubes_ladder_converges_to_the_implicit_surface(tmp_path):
    """Meshing the sphere finer moves the mesh toward f = 0: fewer misclassified pixels
    and a depth error falling like the grid spacing squared (linear interpolation on
    grid edges: 16x per 4x resolution; measured 0.0138 -> 0.00086); time = meshing +
    render, per run."""
    doc = sweep.run_sweep(tmp_path, ["implicit_sphere"], ["oracle"], ladders=["marching_cubes"],
                          settings={"marching_cubes": ["res16", "res64"]})
    px = {p["setting"]: p for p in doc["points"] if p["family"] == "mc_implicit_sphere"}
    dep = {p["setting"]: p for p in doc["points"] if p["family"] == "mc_implicit_sphere_depth"}
    assert px["res16"]["error"] > px["res64"]["error"] >= 0
    assert dep["res16"]["error"] > 4 * dep["res64"]["error"] > 0
    for p in px.values():
        assert p["time_median_s"] >= p["extra"]["mesh_median_s"] and p["time_median_s"] >= p["extra"]["render_median_s"]
        assert p["extra"]["triangles"] > 0 and len(p["times_s"]) == p["n_runs"] >= 5
    assert (tmp_path / "sweep_marching_cubes_mc_implicit_sphere.png").exists()
    assert (tmp_path / "sweep_marching_cubes_mc_implicit_sphere_depth.png").exists()


def test_float32_raster_loses_far_from_origin_and_z_fighting():
    """far_from_origin sits at 1e6, where float32 spacing is 0.0625 units (the scene's
    own description), about 4 px at this camera: float32 transforms move the cube's
    outline by pixels; float64 does not. z_fighting_near_far's window depths differ by
    ~1e-7, ~2 float32 ulps: float32 interpolation lets the back quad through. The
    inclusive rule (``e >= 0``) covers the quads' shared diagonal twice."""
    far, _ = sweep.raster_precision_points("fp_far_from_origin", load_scene("far_from_origin"))
    e = {(p["series"], p["setting"]): p for p in far}
    assert e[("fixed point (oracle)", "snapped, integer edges")]["error"] == 0
    assert e[("float64", "top-left")]["error"] <= 5
    assert e[("float32", "top-left")]["error"] > 100
    zf, _ = sweep.raster_precision_points("fp_z_fighting_near_far", load_scene("z_fighting_near_far"))
    z = {(p["series"], p["setting"]): p for p in zf}
    assert z[("float64", "top-left")]["error"] == 0 and z[("float32", "top-left")]["error"] > 0
    assert z[("float64", "top-left")]["extra"]["double_hit_px"] == 0
    assert z[("float64", "e >= 0")]["extra"]["double_hit_px"] > 0
    # the quads cover the same pixels: every float32 difference is the depth test's
    assert z[("float32", "top-left")]["extra"]["depth_decided_px"] == z[("float32", "top-left")]["error"]
    # far_from_origin's float32 outline moves: its differences are coverage's
    assert e[("float32", "top-left")]["extra"]["coverage_decided_px"] == e[("float32", "top-left")]["error"]


def test_fixed_point_reference_is_the_oracles_visibility_and_float64_differs_by_rounding_only():
    """The precision ladder's reference is what oracle.pipeline.render draws: its winner
    per pixel is the render's face_id AOV (another path: the pipeline's own transforms,
    clipping and z-buffer), on far_from_origin at 1e6 and on the 1,280-triangle sphere.
    The reference's depth is the pipeline's (the exact triangle, not the snapped one), so
    float64's depth differs from it by rounding (measured 3e-16 / 5e-16 relative; a
    reference interpolating on the snapped triangle differed by 9.4e-6 / 6e-6) and no
    pixel is decided by the depth test; the sphere's 8 px are coverage (1/256 px
    snapping, which float64 does not do)."""
    from oracle.pipeline import render

    for name in ("far_from_origin", "sphere_blinn_phong"):
        sc = load_scene(name).scene
        ref = sweep.raster_visibility(sc)
        assert np.array_equal(ref.winner, render(sc).aovs["face_id"]), name
        v64 = sweep.raster_visibility(sc, np.float64, True)
        same = (v64.winner == ref.winner) & (ref.winner >= 0)
        assert same.sum() > 1000
        assert np.max(np.abs(v64.depth[same] - ref.depth[same]) / ref.depth[same]) < 1e-14, name
        diff = sweep.visibility_differences(ref, v64)
        assert diff["depth_decided_px"] == 0
        assert diff["coverage_decided_px"] == np.count_nonzero(v64.winner != ref.winner)
        if name == "sphere_blinn_phong":
            assert 0 < diff["coverage_decided_px"] < 50
