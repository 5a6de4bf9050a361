"""Outside candidates: the example package three ways, its broken copies, and the command protocol.

The example (``examples/mini_raster``) is a separate package; the entry-point test needs it
installed (``pip install --no-deps -e examples/mini_raster``, which ``make`` does), the other
tests put its folder on sys.path (spawned workers inherit sys.path).
"""

from __future__ import annotations

import dataclasses
import importlib.util
import json
import os
import shlex
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from strict import require  # tests/strict.py (tests/ has no __init__.py)

from conformance import cli, runner
from conformance.renderers import RendererSpecError, load_renderer, plugin_specs, resolve
from conformance.renderers.command import (
    DEFAULT_CAPABILITIES,
    CandidateError,
    CommandRenderer,
    scene_to_json,
    write_scene,
)
from conformance.scene import load_scene, select_scenes
from oracle import scene as osc

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "examples" / "mini_raster"
if importlib.util.find_spec("mini_raster") is None:  # not installed: use the source folder
    sys.path.insert(0, str(EXAMPLE))

import mini_raster_core  # noqa: E402 - after the sys.path fallback above

PY = shlex.quote(sys.executable)
CMD = f"cmd:{PY} {shlex.quote(str(EXAMPLE / 'cmd_render.py'))}"
SCENES = ["triangle_coverage", "cube_depth", "sphere_blinn_phong"]
GOOD = {"class": "mini_raster:MiniRaster", "command": CMD}
BROKEN = {"corner": "mini_raster:MiniRasterPixelCorner", "affine": "mini_raster:MiniRasterAffine",
          "cmd_affine": f"{CMD} --bug=affine", "cmd_corner": f"{CMD} --bug=pixel_corner"}


def _run(scenes, specs, out, timeout=60.0):
    results, meta = runner.run(scenes, specs, out, jobs=len(specs), timeout=timeout)
    return {(r.scene, r.renderer): r for r in results}, meta


@pytest.fixture(scope="module")
def matrix(tmp_path_factory):
    """Every example spec on the three first-slice scenes, in one parallel run."""
    return _run(select_scenes(SCENES), [*GOOD.values(), *BROKEN.values()], tmp_path_factory.mktemp("matrix"))


# --------------------------------------------------------------------------- the example
@pytest.mark.parametrize("way", list(GOOD))
def test_example_candidate_passes(matrix, way):
    res, meta = matrix
    spec = GOOD[way]
    for s in SCENES:
        r = res[(s, spec)]
        assert r.verdict == "pass", (s, r.message)
        assert r.thresholds or s == "sphere_blinn_phong"
    # sphere_blinn_phong has no check that applies to a candidate's name: hold it to the
    # bar the scene sets for the oracle and pyrender (measured: bit-identical to the golden)
    m = res[("sphere_blinn_phong", spec)].metrics
    assert m["ssim"] >= 0.999 and m["coverage_diff_px"] == 0 and m["color_p99_abs"] < 1e-3
    for s in ("triangle_coverage", "cube_depth"):
        assert res[(s, spec)].metrics["coverage_diff_px"] == 0
    if way == "command":
        info = meta["renderers"][spec]
        assert info["name"] == "mini-cmd" and info["info"]["capabilities"] == "handshake"
        assert set(info["capabilities"]) == set(mini_raster_core.CAPABILITIES)


def test_broken_copies_are_caught(matrix):
    res, _ = matrix
    for spec in (BROKEN["corner"], BROKEN["cmd_corner"]):
        r = res[("triangle_coverage", spec)]
        assert r.verdict == "fail" and "coverage_diff_px" in r.message, r.message
    for spec in (BROKEN["affine"], BROKEN["cmd_affine"]):
        r = res[("cube_depth", spec)]
        assert r.verdict == "fail" and "color_p99_abs" in r.message, r.message
        # an unlit constant color does not care how attributes are interpolated
        assert res[("triangle_coverage", spec)].verdict == "pass"


def test_entry_point_is_listed_and_runs_by_name(tmp_path, capsys):
    installed = plugin_specs().get("mini") == "mini_raster:MiniRaster"
    require(installed, "the example is not installed: pip install --no-deps -e examples/mini_raster")
    assert cli.main(["list", "--json"]) == 0
    mini = next(r for r in json.loads(capsys.readouterr().out)["renderers"] if r["name"] == "mini")
    assert mini["available"] and set(mini["capabilities"]) == set(mini_raster_core.CAPABILITIES)
    res, _ = _run(select_scenes(SCENES[:2]), ["mini"], tmp_path)
    assert all(r.verdict == "pass" for r in res.values()), [r.message for r in res.values()]


def test_command_candidate_imports_nothing_from_the_suite(tmp_path):
    """cmd_render.py reads only the JSON: run it by hand and list what it imported."""
    sf = load_scene("cube_depth")
    out = tmp_path / "out"
    out.mkdir()
    scene_json = write_scene(sf.scene, tmp_path)
    p = subprocess.run([sys.executable, "-X", "importtime", str(EXAMPLE / "cmd_render.py"), str(scene_json), str(out)],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr[-2000:]
    mods = {line.rsplit("|", 1)[-1].strip() for line in p.stderr.splitlines() if line.startswith("import time:")}
    assert "mini_raster_core" in mods
    assert not {m for m in mods if m.split(".")[0] in ("oracle", "conformance", "mini_raster")}
    color = np.load(out / "color.npy")
    assert color.dtype == np.float32 and color.shape == (sf.scene.height, sf.scene.width, 3)


def test_scene_json_matrices_match_an_independent_derivation():
    for name in SCENES:
        sf = load_scene(name)
        data, files = scene_to_json(sf.scene)
        assert files == {}
        json.dumps(data, allow_nan=False)
        c = data["camera"]
        np.testing.assert_allclose(c["view"], mini_raster_core.look_at(c["eye"], c["target"], c["up"]), atol=1e-12)
        np.testing.assert_allclose(c["projection"], mini_raster_core.projection(c, c["aspect"]), atol=1e-12)
        np.testing.assert_allclose(c["view"], sf.scene.camera.view())
        assert c["fov_y_deg"] == pytest.approx(np.degrees(c["fov_y"]))
        assert data["image"] == {"width": sf.scene.width, "height": sf.scene.height, "samples": "point",
                                 "subpixel_bits": 8}


def test_scene_json_covers_every_field_of_the_scene_model():
    """When the scene model grows, the protocol must grow with it (and its docs)."""
    tex = osc.Texture(name="checker", image=np.zeros((4, 2, 3)))
    mat = osc.Material(kind="blinn_phong", texture=tex)
    mesh = osc.Mesh(name="tri", positions=np.eye(3), indices=np.array([[0, 1, 2]]), material=mat,
                    uvs=np.zeros((3, 2)), normals=np.eye(3), colors=np.eye(3))
    camera = osc.Camera(eye=np.array([0.0, 0.0, 3.0]), target=np.zeros(3), up=np.array([0.0, 1.0, 0.0]))
    lights = [osc.PointLight(position=np.ones(3), intensity=2.0)]
    if hasattr(osc, "SpotLight"):  # the light model as it grows
        lights.append(osc.SpotLight(position=np.ones(3), target=np.zeros(3), intensity=1.0))
    if hasattr(osc, "DirectionalLight"):
        lights.append(osc.DirectionalLight(direction=-np.ones(3), intensity=1.0))
    scene = osc.Scene(name="all", width=8, height=4, camera=camera, meshes=(mesh, mesh), lights=tuple(lights))
    data, files = scene_to_json(scene)
    json.dumps(data, allow_nan=False)
    moved = {"width", "height", "samples", "subpixel_bits"}  # under "image"
    assert {f.name for f in dataclasses.fields(osc.Scene)} - moved <= set(data)
    assert moved <= set(data["image"])
    assert {f.name for f in dataclasses.fields(osc.Camera)} <= set(data["camera"])
    assert {f.name for f in dataclasses.fields(osc.Mesh)} <= set(data["meshes"][0])
    assert {f.name for f in dataclasses.fields(osc.Material)} <= set(data["meshes"][0]["material"])
    for light, got in zip(lights, data["lights"], strict=True):
        assert {f.name for f in dataclasses.fields(light)} <= set(got)
        assert got["type"] == type(light).__name__.removesuffix("Light").lower()
    t = data["meshes"][0]["material"]["texture"]
    assert {f.name for f in dataclasses.fields(osc.Texture)} <= set(t)
    assert list(files) == ["texture_0.npy"] and data["meshes"][1]["material"]["texture"]["image"] == "texture_0.npy"
    assert files[t["image"]].shape == (t["height"], t["width"], 3) == (4, 2, 3)


# --------------------------------------------------------------------------- the protocol's failure modes
FAKE = r'''
import os, subprocess, sys, time
import numpy as np
mode = sys.argv[1]
if sys.argv[-1] == "--capabilities":
    sys.exit(2)  # no handshake: the suite must fall back to its default set
scene, out = sys.argv[-2], sys.argv[-1]
H, W = 128, 128
if mode == "exit1":
    print("compiling shaders...", file=sys.stderr)
    print("error: shader.glsl:3: undeclared identifier 'uv'", file=sys.stderr)
    sys.exit(1)
elif mode == "nothing":
    pass
elif mode == "wrong_shape":
    np.save(os.path.join(out, "color.npy"), np.zeros((10, 12, 3), np.float32))
    np.save(os.path.join(out, "mask.npy"), np.zeros((10, 12), np.float32))
elif mode == "garbage":
    open(os.path.join(out, "color.npy"), "wb").write(b"definitely not numpy")
elif mode == "pickle":
    np.save(os.path.join(out, "color.npy"), np.array([{"evil": 1}], dtype=object), allow_pickle=True)
elif mode == "no_coverage":
    np.save(os.path.join(out, "color.npy"), np.zeros((H, W, 3), np.float32))
elif mode == "pfm":
    img = np.arange(H * W * 3, dtype=np.float32).reshape(H, W, 3) / (H * W * 3)
    with open(os.path.join(out, "color.pfm"), "wb") as f:
        f.write(b"PF\n%d %d\n-1.0\n" % (W, H))
        f.write(img[::-1].astype("<f4").tobytes())  # PFM: bottom row first
    np.save(os.path.join(out, "mask.npy"), np.ones((H, W), np.float32))
elif mode == "hang":
    child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(600)", sys.argv[2]])
    try:  # sandboxed in a run, the file system is read-only: the test finds it by its argv
        with open(sys.argv[2], "w") as f:
            f.write(f"{os.getpid()} {child.pid}")
    except OSError:
        pass
    time.sleep(600)
'''


@pytest.fixture()
def fake(tmp_path):
    path = tmp_path / "fake_candidate.py"
    path.write_text(FAKE)
    return lambda mode, *extra: f"cmd:{PY} {shlex.quote(str(path))} {mode} {' '.join(map(shlex.quote, extra))}"


def _gone(pid: int) -> bool:
    """True when the process no longer runs (reaped, or a zombie waiting for its parent)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] == "Z"
    except (FileNotFoundError, ProcessLookupError):
        return True


def _with_marker(marker: str) -> list[int]:
    """Live (non-zombie) processes of this machine whose command line contains ``marker``."""
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit() and int(d.name) != os.getpid():
            try:
                if marker.encode() in (d / "cmdline").read_bytes() and not _gone(int(d.name)):
                    out.append(int(d.name))
            except OSError:
                continue
    return out


def _wait_gone(pids, seconds=10.0) -> bool:
    t0 = time.monotonic()
    while time.monotonic() - t0 < seconds:
        if all(_gone(p) for p in pids):
            return True
        time.sleep(0.1)
    return False


def test_failing_command_candidates_get_error_with_the_reason(fake, tmp_path):
    pidfile = tmp_path / "pids"
    modes = {m: fake(m) for m in ("exit1", "nothing", "wrong_shape", "garbage", "pickle", "no_coverage")}
    modes["hang"] = fake("hang", str(pidfile))
    scenes = select_scenes(["triangle_coverage", "cube_depth"])
    res, meta = _run(scenes, list(modes.values()), tmp_path / "out", timeout=4.0)

    def msg(mode):
        r = res[("triangle_coverage", modes[mode])]
        assert r.verdict == ("timeout" if mode == "hang" else "error"), (mode, r.verdict, r.message)
        return r.message

    m = msg("exit1")
    assert "exited with status 1" in m and "undeclared identifier 'uv'" in m and "last lines of its stderr" in m
    assert "wrote no color.npy (or color.pfm)" in msg("nothing")
    assert "color.npy has shape (10, 12, 3), expected (128, 128, 3)" in msg("wrong_shape")
    assert "color.npy is unreadable" in msg("garbage")
    assert "color.npy is unreadable" in msg("pickle") and "allow_pickle" in msg("pickle")
    assert "wrote neither depth.npy nor mask.npy" in msg("no_coverage")
    assert "timed out after 4 s" in msg("hang")
    # no handshake: the default capabilities, so cube_depth is n/a, and info() says why
    r = res[("cube_depth", modes["exit1"])]
    assert r.verdict == "n/a" and "depth" in r.message
    info = meta["renderers"][modes["exit1"]]
    assert set(info["capabilities"]) == DEFAULT_CAPABILITIES
    assert "--capabilities exited with status 2" in info["info"]["capabilities"]
    # the worker was killed at the timeout, and with it its PID namespace: the candidate and
    # its child (found in the host's process table by the marker in their command lines)
    assert not pidfile.exists()  # the sandbox's file system is read-only
    t0 = time.monotonic()
    while _with_marker(str(pidfile)) and time.monotonic() - t0 < 10:
        time.sleep(0.1)
    assert not _with_marker(str(pidfile)), "candidate processes survived the timeout"


def test_command_timeout_kills_the_process_group(fake, tmp_path, monkeypatch):
    """Outside the runner (Python API), the renderer's own timeout applies."""
    monkeypatch.chdir(tmp_path)
    r = CommandRenderer(fake("hang", str(tmp_path / "pids"))[4:], timeout=1.5)
    try:
        t0 = time.monotonic()
        with pytest.raises(CandidateError, match=r"timed out after 1.5 s \(process group killed\)"):
            r.render(load_scene("triangle_coverage").scene)
        assert time.monotonic() - t0 < 10
    finally:
        r.close()
    pids = [int(p) for p in (tmp_path / "pids").read_text().split()]
    assert _wait_gone(pids, 5.0)


def test_pfm_output_is_read_bottom_row_first(fake):
    r = CommandRenderer(fake("pfm")[4:])
    try:
        f = r.render(load_scene("triangle_coverage").scene)
    finally:
        r.close()
    want = np.arange(128 * 128 * 3, dtype=np.float32).reshape(128, 128, 3) / (128 * 128 * 3)
    assert f.color.dtype == np.float32 and np.array_equal(f.color, want)
    assert f.depth is None and f.aovs["mask"].shape == (128, 128)


def test_scene_names_and_paths_cannot_inject(tmp_path):
    """Nothing from a scene reaches a shell: there is none. A hostile scene name, and a
    candidate living in a folder whose name has spaces and metacharacters, still work."""
    # (a scene name cannot hold '/': the commands name files relative to the working directory)
    hostile = "x; touch pwned; $(touch pwned2) `touch pwned3` | touch pwned4 && echo"
    text = (ROOT / "conformance" / "scenes" / "triangle_coverage.toml").read_text()
    scene_file = tmp_path / "hostile.toml"
    scene_file.write_text(f"name = {json.dumps(hostile)}\n" + text)
    sf = load_scene(scene_file)
    assert sf.name == hostile
    odd = tmp_path / "dir with space; $(touch pwned) 'q"
    odd.mkdir()
    for f in ("cmd_render.py", "mini_raster_core.py"):
        shutil.copy(EXAMPLE / f, odd / f)
    spec = f"cmd:{PY} {shlex.quote(str(odd / 'cmd_render.py'))}"
    res, _ = _run([sf], [spec], tmp_path / "out")
    r = res[(hostile, spec)]
    assert r.verdict == "pass", r.message
    assert "live oracle render" in r.reference  # no golden for this name
    leftovers = [p for p in [*(d / f"pwned{i}" for d in (Path.cwd(), tmp_path, odd) for i in ("", 2, 3, 4))]
                 if p.exists()]
    assert not leftovers


def test_cmd_specs_resolve_and_bad_ones_are_usage_errors(tmp_path, capsys):
    assert resolve(CMD) == "conformance.renderers.command:CommandRenderer"
    r = load_renderer(CMD)
    try:
        assert isinstance(r, CommandRenderer) and r.argv[-1].endswith("cmd_render.py")
    finally:
        r.close()
    for bad, why in (("cmd:", "empty"), ("cmd:  ", "empty"), ("cmd:'unclosed", "cannot split")):
        with pytest.raises(RendererSpecError, match=why):
            resolve(bad)
    assert cli.main(["run", "--renderer", "cmd:'oops", "--out", str(tmp_path)]) == 2
    assert "cannot split" in capsys.readouterr().err
    missing = CommandRenderer("no-such-renderer-program-xyz --fast")
    assert missing.availability() == (False, "program 'no-such-renderer-program-xyz' not found on PATH")
    res, _ = _run(select_scenes(["triangle_coverage"]), ["cmd:./nope/render.sh"], tmp_path)
    r = res[("triangle_coverage", "cmd:./nope/render.sh")]
    assert r.verdict == "unavailable" and "does not exist or is not executable" in r.message


def test_command_renderer_keeps_no_temp_files(fake, tmp_path, monkeypatch):
    import tempfile

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    monkeypatch.delenv("GFX_ORACLE_KEEP_TMP", raising=False)
    good, bad = CommandRenderer(CMD[4:]), CommandRenderer(fake("exit1")[4:])
    try:
        good.render(load_scene("triangle_coverage").scene)
        with pytest.raises(CandidateError):
            bad.render(load_scene("triangle_coverage").scene)
    finally:
        good.close()
        bad.close()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith("gfx-oracle-cmd-")]
