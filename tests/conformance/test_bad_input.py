"""The bad-input catalog: every malformed scene or command line gets a clear error naming
the file, the field and the accepted range, exit status 2, and no traceback."""

import os
import struct
import zlib
from pathlib import Path

import numpy as np
import pytest
from scene_text import minimal_scene

from conformance import cli

BASE = minimal_scene(32)

TEXTURED = BASE.replace('[materials.m]\ntype = "unlit"', '[textures.t]\nfile = "TEX"\n[materials.m]\ntype = "unlit"\ntexture = "t"') \
    .replace('primitive = "triangles"', 'primitive = "quad"').replace(
        'positions = [[0, 0, 0], [1, 0, 0], [0, 1, 0]]\nindices = [[0, 1, 2]]\n', "")


LIT = BASE.replace('type = "unlit"', 'type = "blinn_phong"') + "[[lights]]\nposition = [0, 0, 1]\nintensity = INTENSITY\n"
IMPLICIT = BASE.replace('primitive = "triangles"', 'primitive = "implicit"\nimplicit = "EXPR"\n'
                        "bounds = [[-1, -1, -1], [1, 1, 1]]\nresolution = 8").replace(
    "positions = [[0, 0, 0], [1, 0, 0], [0, 1, 0]]\nindices = [[0, 1, 2]]\n", "")


def _balanced_union(depth: int) -> str:
    """An implicit expression: a full binary tree of unions ``depth`` levels deep."""
    return "sphere([0, 0, 0], 1)" if depth == 0 else f"union({_balanced_union(depth - 1)}, {_balanced_union(depth - 1)})"


def _png(w, h, rgb=(200, 100, 50)) -> bytes:
    raw = b"".join(b"\x00" + bytes(rgb) * w for _ in range(h))

    def chunk(tag, data):
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data))
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b""))


def run_cli(args, capsys):
    rc = cli.main(args)
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def _edit(old, new, base=BASE):
    assert old in base, old
    return base.replace(old, new, 1)


CASES = {
    # name: (scene text or bytes, expected fragments of the message)
    "malformed_toml": ("topic = [\n", ["not valid TOML"]),
    "empty_file": ("", ["the file is empty"]),
    "binary_garbage": (b"\x00\xff\xfe\x89garbage\x81", ["not a UTF-8 text file"]),
    "unknown_field": (_edit("[camera]", "[camera]\nfovy = 30"), ["field 'camera.fovy'", "unknown field"]),
    "misspelled_top_level": (_edit('topic = "t"', 'topic = "t"\nbackgruond = 0.5'),
                             ["field 'backgruond'", "did you mean 'background'"]),
    "misspelled_table": (_edit("[image]", "[imgae]"), ["field 'imgae'", "did you mean 'image'"]),
    "wrong_type_width": (_edit("width = 32", 'width = "big"'), ["field 'image.width'", "expected an integer, got str"]),
    "wrong_type_table": (_edit('[materials.m]\ntype = "unlit"\n', "", _edit('topic = "t"', 'topic = "t"\nmaterials = 5')),
                         ["field 'materials'", "expected a table"]),
    "missing_required_camera": (BASE.replace("[camera]\neye = [0, 0, 2]\ntarget = [0, 0, 0]\n", ""),
                                ["field 'camera'", "missing required field"]),
    "missing_required_meshes": (BASE[:BASE.index("[[meshes]]")], ["field 'meshes'", "missing required field"]),
    "nan_coordinate": (_edit("[0, 1, 0]]", "[0, nan, 0]]"), ["meshes[0].positions[2][1]", "must be finite, got nan"]),
    "inf_coordinate": (_edit("[0, 1, 0]]", "[inf, 1, 0]]"), ["meshes[0].positions[2][0]", "must be finite, got inf"]),
    "huge_coordinate": (_edit("[0, 1, 0]]", "[0, 1e300, 0]]"), ["meshes[0].positions", "within +-1e12"]),
    "index_out_of_range": (_edit("indices = [[0, 1, 2]]", "indices = [[0, 1, 7]]"),
                           ["meshes[0].indices", "must be in [0, 2], got [0, 7]"]),
    "index_not_integer": (_edit("indices = [[0, 1, 2]]", "indices = [[0, 1, 1.5]]"), ["meshes[0].indices", "3 integers"]),
    "fov_zero": (_edit("[camera]", "[camera]\nfov_y_deg = 0"), ["camera.fov_y_deg", "must be in (0, 180), got 0"]),
    "fov_180": (_edit("[camera]", "[camera]\nfov_y_deg = 180"), ["camera.fov_y_deg", "must be in (0, 180), got 180"]),
    "near_zero": (_edit("[camera]", "[camera]\nnear = 0"), ["camera.near", "must be in (0, inf), got 0"]),
    "near_negative": (_edit("[camera]", "[camera]\nnear = -1"), ["camera.near", "got -1"]),
    "near_ge_far": (_edit("[camera]", "[camera]\nnear = 10\nfar = 10"), ["camera.far", "greater than camera.near = 10"]),
    "up_parallel_to_gaze": (_edit("target = [0, 0, 0]", "target = [0, 0, 0]\nup = [0, 0, -3]"),
                            ["field 'camera'", "up must not be parallel"]),
    "eye_equals_target": (_edit("target = [0, 0, 0]", "target = [0, 0, 2]"), ["field 'camera'", "gaze must have nonzero length"]),
    "zero_resolution": (_edit("width = 32", "width = 0"), ["image.width", "must be in [1, 8192], got 0"]),
    "enormous_resolution": (_edit("height = 32", "height = 1000000"), ["image.height", "must be in [1, 8192], got 1000000"]),
    "bad_samples": (_edit("[image]", '[image]\nsamples = "msaa3"'), ["msaa count must be 1, 2, 4, 8 or 16"]),
    "unknown_material": (_edit('material = "m"', 'material = "mm"'), ["meshes[0].material", "no material named 'mm'"]),
    "negative_intensity": (BASE + '[[lights]]\nposition = [0, 1, 1]\nintensity = -2\n',
                           ["lights[0].intensity", "must be in [0, 2.12676e+37], got -2"]),
    "light_missing_position": (BASE + '[[lights]]\ntype = "point"\n', ["lights[0].position", "required for a point light"]),
    "implicit_code": (_edit('primitive = "triangles"', 'primitive = "implicit"\nimplicit = "__import__(\'os\')"\n'
                            'bounds = [[-1, -1, -1], [1, 1, 1]]'), ["meshes[0].implicit", "unknown function '__import__'"]),
    "missing_texture": (TEXTURED.replace("TEX", "nope.png"), ["textures.t.file", "cannot read nope.png"]),
    "texture_escapes_folder": (TEXTURED.replace("TEX", "../outside.png"), ["textures.t.file", "inside the scene's folder"]),
    "texture_absolute_path": (TEXTURED.replace("TEX", "/etc/passwd"), ["textures.t.file", "inside the scene's folder"]),
    "corrupt_texture": (TEXTURED.replace("TEX", "corrupt.png"), ["textures.t.file", "corrupt.png is not a readable image"]),
    "zero_size_texture": (TEXTURED.replace("TEX", "empty.png"), ["textures.t.file", "empty.png is empty (0 bytes)"]),
    "unknown_texture_ref": (_edit('[materials.m]\ntype = "unlit"', '[materials.m]\ntype = "unlit"\ntexture = "wood"'),
                            ["materials.m.texture", "no texture named 'wood'"]),
    "mesh_file_unparsable": (_edit('primitive = "triangles"', 'primitive = "file"\nfile = "broken.obj"'),
                             ["meshes[0].file", "'broken.obj'"]),
    "mesh_file_missing": (_edit('primitive = "triangles"', 'primitive = "file"\nfile = "gone.obj"'),
                          ["meshes[0].file", "'gone.obj' does not exist"]),
    # values whose every number is finite but that make the oracle's own output non-finite;
    # the bounds are float64's smallest normal (2.2e-308) and float32's largest (3.4e38), scaled
    "near_denormal": (_edit("[camera]", "[camera]\nnear = 5e-324"), ["camera.near", "must be >= 1.3", "e-308"]),
    "near_subnormal": (_edit("[camera]", "[camera]\nnear = 1e-310"), ["camera.near", "must be >= 1.3", "e-308"]),
    "far_overflows_near_times_far": (_edit("[camera]", "[camera]\nnear = 10\nfar = 1e308"),
                                     ["camera.far", "must be <= 1.7", "e+307"]),
    "fov_tiny": (_edit("[camera]", "[camera]\nfov_y_deg = 1e-300"), ["camera.fov_y_deg", "must be >= 3.", "e-37"]),
    "ortho_height_denormal": (_edit("[camera]", '[camera]\ntype = "orthographic"\northo_height = 1e-320'),
                              ["camera.ortho_height", "must be >=", "e-39"]),
    "background_above_float32": (_edit('topic = "t"', 'topic = "t"\nbackground = 1e39'),
                                 ["field 'background'", "must be in [0, 2.12676e+37], got 1e+39"]),
    "intensity_1e300": (LIT.replace("INTENSITY", "1e300"), ["lights[0].intensity", "[0, 2.12676e+37], got 1e+300"]),
    "intensity_near_surface": (LIT.replace("INTENSITY", "1e30").replace("[0, 0, 1]", "[0.2, 0.2, 1e-5]"),
                               ["lights[0].intensity", "the light is 1e-05 from mesh 'tri'", "must be in [0, 1.77"]),
    "ambient_times_ka": (LIT.replace("INTENSITY", "1").replace('topic = "t"', 'topic = "t"\nambient = 1e30')
                         .replace('type = "blinn_phong"', 'type = "blinn_phong"\nka = 1e30'),
                         ["field 'ambient'", "radiance of 1e+60", "must be in [0, 2.1"]),
    "unlit_color_times_texture": (BASE.replace('[materials.m]\ntype = "unlit"', '[textures.t]\nprocedural = "checker"\n'
                                               'color0 = 1e20\n[materials.m]\ntype = "unlit"\ncolor = 1e20\ntexture = "t"')
                                  .replace('primitive = "triangles"', 'primitive = "quad"'),
                                  ["materials.m.color", "radiance of 1e+40"]),
    "vertex_colors_1e300": (_edit('type = "unlit"', 'type = "vertex_color"').replace(
        "indices = [[0, 1, 2]]", "indices = [[0, 1, 2]]\ncolors = [[1e300, 0, 0], [0, 0, 0], [0, 0, 0]]"),
        ["meshes[0].colors", "radiance of 1e+300"]),
    "transform_scale_overflow": (BASE + "[meshes.transform]\nscale = 1e300\n", ["meshes[0].transform", "float32"]),
    "shadow_extent_denormal": (LIT.replace("INTENSITY", "1").replace("position = [0, 0, 1]",
                                                                     'type = "directional"\ndirection = [0, 0, -1]')
                               + "[lights.shadow]\nextent = 1e-320\n", ["lights[0].shadow.extent", "must be >="]),
    "zero_length_normal": (LIT.replace("INTENSITY", "1").replace(
        "indices = [[0, 1, 2]]", "indices = [[0, 1, 2]]\nnormals = [[0, 0, 1], [0, 0, 0], [0, 0, 1]]"),
        ["meshes[0].normals[1]", "length in [1e-12, 1e12]", "[0.0, 0.0, 0.0]"]),
    "huge_normal": (LIT.replace("INTENSITY", "1").replace(
        "indices = [[0, 1, 2]]", "indices = [[0, 1, 2]]\nnormals = [[0, 0, 1], [0, 0, 1e300], [0, 0, 1]]"),
        ["meshes[0].normals[1]", "length in [1e-12, 1e12]"]),
    "implicit_bounds_beyond_coordinates": (IMPLICIT.replace("EXPR", "sphere([0, 0, 0], 1)").replace(
        "[[-1, -1, -1], [1, 1, 1]]", "[[-1e300, -1, -1], [1, 1, 1]]"), ["meshes[0].bounds", "within +-1e12"]),
    "light_on_the_surface": (LIT.replace("INTENSITY", "1").replace("[0, 0, 1]", "[0.25, 0.25, 0]"),
                             ["lights[0].position", "lies on mesh 'tri' (distance 0)"]),
    "eye_beyond_coordinate_range": (_edit("eye = [0, 0, 2]", "eye = [1e20, 0, 2]"),
                                    ["field 'camera.eye[0]'", "must be in [-1e+12, 1e+12], got 1e+20"]),
    "uv_scale_beyond_coordinate_range": (TEXTURED.replace("TEX", "t.png").replace('material = "m"', 'material = "m"\n'
                                         "uv_scale = [1e300, 1, 1]"), ["meshes[0].uv_scale[0]", "[-1e+12, 1e+12]"]),
    "light_beyond_coordinate_range": (LIT.replace("INTENSITY", "1").replace("[0, 0, 1]", "[0, 0, 1e300]"),
                                      ["field 'lights[0].position[2]'", "must be in [-1e+12, 1e+12]"]),
    "lit_transform_singular_for_normals": (LIT.replace("INTENSITY", "1") + "[meshes.transform]\nscale = [1, 1, 1e-301]\n",
                                           ["meshes[0].transform", "singular", "normals cannot be transformed"]),
    "two_8192_shadow_maps": (LIT.replace("INTENSITY", "1").replace(
        "position = [0, 0, 1]", 'type = "spot"\nposition = [0, 0, 1]\ntarget = [0, 0, 0]') + "[lights.shadow]\nsize = 8192\n"
        + '[[lights]]\ntype = "spot"\nposition = [0, 1, 1]\ntarget = [0, 0, 0]\n[lights.shadow]\nsize = 8192\n',
        ["field 'lights[1].shadow.size'", "shadow maps 8192^2 + 8192^2 texels", "exceeds the budget"]),
    # vocabularies, with a did-you-mean
    "misspelled_capability": (_edit('topic = "t"', 'topic = "t"\nrequires = ["coverage", "perspectiv"]'),
                              ["field 'requires[1]'", "unknown capability 'perspectiv'", "did you mean 'perspective'"]),
    "misspelled_metric": (BASE + '[[checks]]\nmetric = "ssmi"\nmin = 0.9\nsource = "s"\n',
                          ["field 'checks[0].metric'", "unknown metric 'ssmi'", "did you mean 'ssim'"]),
    "ssim_on_1x1": (_edit("height = 32", "height = 1", _edit("width = 32", "width = 1"))
                    + '[[checks]]\nmetric = "ssim"\nmin = 0.9\nsource = "s"\n',
                    ["checks[0].metric", "at least 7 px per side", "1x1"]),
    # budgets, checked before anything is allocated
    "ssaa16_2048": (_edit("height = 32", 'height = 2048\nsamples = "ssaa16"', _edit("width = 32", "width = 2048")),
                    ["field 'image'", "2048 x 2048 x 256 = 1,073,741,824 exceeds the budget", "GFX_ORACLE_WORKER_MEMORY_GB"]),
    "reference_at_1024": (_edit('topic = "t"', 'topic = "t"\nreference = "lanczos3"',
                                _edit("height = 32", "height = 1024", _edit("width = 32", "width = 1024"))),
                          ["field 'image'", "1024 x 1024 x 64", "band-limited reference"]),
    "ao_bumps_2048": (_edit("[materials.m]", '[textures.ao]\nprocedural = "ao_bumps"\nwidth = 2048\nheight = 2048\n'
                                             "[materials.m]"), ["field 'textures.ao'", "ao_bumps lookups", "exceeds"]),
    "environments_over_texel_budget": (_edit("[materials.m]", '[environments.e]\nprocedural = "sphere_map"\nsize = 2048\n'
                                                              "[materials.m]"), ["field 'environments.e'", "texels", "exceeds the budget of 16,777,216"]),
    "checker_8192": (_edit("[materials.m]", '[textures.c]\nprocedural = "checker"\nwidth = 8192\nheight = 8192\n'
                                            "[materials.m]"), ["field 'textures.c'", "67,108,864", "exceeds"]),
    "implicit_too_deep": (IMPLICIT.replace("EXPR", "union(" * 40 + "sphere([0, 0, 0], 1)" + ", sphere([0, 0, 0], 1))" * 40),
                          ["meshes[0].implicit", "nested more than 32 deep"]),
    "implicit_too_many_nodes": (IMPLICIT.replace("EXPR", _balanced_union(9)),  # 511 unions + 512 spheres
                                ["meshes[0].implicit", "more than 256 shapes and operators"]),
    "implicit_over_eval_budget": (IMPLICIT.replace("EXPR", "union(" * 17 + "sphere([0, 0, 0], 1)" +
                                                   ", sphere([0, 0, 0], 1))" * 17).replace("resolution = 8", "resolution = 256"),
                                  ["meshes[0].resolution", "256^3 x 35", "exceeds the budget of 268,435,456"]),
    "toml_nested_5000_deep": (BASE + "deep = " + "[" * 5000 + "]" * 5000 + "\n", ["nested more than 32 deep"]),
    "toml_inline_tables_deep": (BASE + "deep = " + "{a = " * 200 + "1" + "}" * 200 + "\n", ["nested more than 32 deep"]),
    # a scene name becomes a golden file name and a frames folder
    "name_with_slash": (_edit('topic = "t"', 'topic = "t"\nname = "a/b"'), ["field 'name'", "got 'a/b'"]),
    "name_with_dotdot": (_edit('topic = "t"', 'topic = "t"\nname = "..x"'), ["field 'name'", "'..'"]),
    "name_with_control_character": (_edit('topic = "t"', 'topic = "t"\nname = "a\\u0007b"'),
                                    ["field 'name'", "printable characters", "'a\\x07b'"]),
    "name_with_backslash": (_edit('topic = "t"', 'topic = "t"\nname = "a\\\\b"'), ["field 'name'", "without '/'", "got 'a"]),
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_bad_scene_file(name, tmp_path, capsys):
    text, expect = CASES[name]
    (tmp_path / "corrupt.png").write_bytes(b"\x89PNG\r\n\x1a\nthis is not a png")
    (tmp_path / "empty.png").write_bytes(b"")
    (tmp_path / "broken.obj").write_text("v 1 2\nf 1 2 99 x\n")
    path = tmp_path / f"{name}.toml"
    path.write_bytes(text if isinstance(text, bytes) else text.encode())
    rc, out, err = run_cli(["run", "--renderer", "oracle", "--scene", str(path), "--out", str(tmp_path / "o")], capsys)
    assert rc == 2, (out, err)
    assert "Traceback" not in err and "Traceback" not in out
    assert str(path) in err  # names the file
    for frag in expect:
        assert frag in err, f"{frag!r} not in {err!r}"
    assert not (tmp_path / "o" / "results.jsonl").exists()  # nothing ran, nothing half-written


def test_symlinked_asset_pointing_outside_is_refused(tmp_path, capsys):
    outside = tmp_path / "outside"
    outside.mkdir()
    (outside / "secret.png").write_bytes(_png(4, 4))
    scenes = tmp_path / "scenes"
    scenes.mkdir()
    os.symlink(outside / "secret.png", scenes / "link.png")
    path = scenes / "s.toml"
    path.write_text(TEXTURED.replace("TEX", "link.png"))
    rc, _, err = run_cli(["run", "--renderer", "oracle", "--scene", str(path), "--out", str(tmp_path / "o")], capsys)
    assert rc == 2 and "resolves outside the scene's folder" in err


def test_non_power_of_two_texture_is_accepted(tmp_path, capsys):
    # GL 2.0+ and Vulkan allow NPOT textures; the oracle's pyramid averages odd sizes exactly
    (tmp_path / "npot.png").write_bytes(_png(5, 3))
    path = tmp_path / "npot.toml"
    path.write_text(TEXTURED.replace("TEX", "npot.png"))
    rc, out, err = run_cli(["run", "--renderer", "oracle", "--scene", str(path), "--out", str(tmp_path / "o")], capsys)
    assert rc == 0, err
    assert "pass 1" in out


def test_degenerate_and_zero_area_triangles_render_nothing_without_nan(tmp_path, capsys):
    text = _edit("positions = [[0, 0, 0], [1, 0, 0], [0, 1, 0]]\nindices = [[0, 1, 2]]",
                 "positions = [[0, 0, 0], [1, 1, 0], [2, 2, 0], [0.5, 0.5, 0]]\nindices = [[0, 1, 2], [3, 3, 3]]")
    path = tmp_path / "degenerate.toml"
    path.write_text(text)
    from conformance.scene import load_scene
    from oracle.pipeline import render

    fr = render(load_scene(path).scene)
    assert fr.aovs["mask"].sum() == 0 and np.all(np.isfinite(fr.color)) and np.all(np.isinf(fr.depth))
    rc, _, err = run_cli(["run", "--renderer", "oracle", "--scene", str(path), "--out", str(tmp_path / "o")], capsys)
    assert rc == 0, err


@pytest.mark.parametrize("args, expect", [
    (["run", "--renderer", "nosuch"], "unknown renderer 'nosuch'"),
    (["run", "--renderer", "pyrendr"], "did you mean 'pyrender'"),
    (["run", "--renderer", "oracle,", "--scene", "triangle_coverage"], None),  # trailing comma ignored
    (["run", "--renderer", "cmd:"], "cmd:"),
    # an importable-looking spec that fails to import is bad usage, with the reason
    (["run", "--renderer", "no.such.module:Cls", "--scene", "triangle_coverage"], "cannot import module 'no.such.module'"),
    (["run", "--scene", "nope*"], "--scene 'nope*' matches no scene"),
    (["run", "--scene", "cube_dept"], "did you mean 'cube_depth'"),
    (["run", "--jobs", "0"], "--jobs must be >= 1"),
    (["run", "--jobs", "-3"], "accepted: an integer in [1, 256]), got -3"),
    (["run", "--jobs", "100000"], "accepted: an integer in [1, 256]), got 100000"),
    (["run", "--timeout", "-1"], "--timeout must be > 0"),
    (["run", "--timeout", "0"], "accepted: a number in (0, 86400]), got 0.0"),
    (["run", "--timeout", "inf"], "accepted: a number in (0, 86400]), got inf"),
    (["run", "--timeout", "nan"], "accepted: a number in (0, 86400]), got nan"),
    (["run", "--timeout", "1e9"], "accepted: a number in (0, 86400]), got 1000000000.0"),
    (["run", "--threshold", "nan"], "--threshold must be >= 0 and finite"),
    (["run", "--threshold", "-1"], "accepted: a number in [0, inf)), got -1.0"),
    (["run", "--threshold", "inf"], "accepted: a number in [0, inf)), got inf"),
    (["golden", "regenerate", "--scene", "../triangle_coverage"], "must not contain '/', '\\' or '..'"),
    (["golden", "regenerate", "--scene", "a/b"], "must not contain '/', '\\' or '..'"),
    (["golden", "verify", "--scene", "x/../y*"], "must not contain '/', '\\' or '..'"),
    (["golden", "verify", "--scene", "zz*"], "matches no scene"),
])
def test_bad_command_lines(args, expect, tmp_path, capsys):
    rc, out, err = run_cli([*args, *(["--out", str(tmp_path)] if args[0] == "run" else [])], capsys)
    assert "Traceback" not in err
    if expect is None:
        assert rc in (0, 1, 2)
        return
    assert rc == 2, (out, err)
    assert expect in err


# --------------------------------------------------------------------------- valid extremes render
@pytest.mark.parametrize("edit", [
    ("[camera]", "[camera]\nnear = 1e-300"),                        # tiny but normal: 1 / near is finite
    ("[camera]", "[camera]\nnear = 10\nfar = 1e300"),                # a far/near ratio of 1e299
    ("[camera]", "[camera]\nfov_y_deg = 179.99999999999997"),        # the largest double below 180
    ("[camera]", '[camera]\ntype = "orthographic"\northo_height = 1e-30'),
    ('topic = "t"', 'topic = "t"\nbackground = 1e37'),               # below float32 max / 16
])
def test_extreme_but_finite_values_render_finite(edit, tmp_path):
    from conformance.scene import parse_scene
    from oracle.pipeline import render

    fr = render(parse_scene(_edit(*edit), str(tmp_path / "x.toml")).scene)
    assert np.all(np.isfinite(fr.color)) and not np.any(np.isnan(fr.depth))


def test_lit_mesh_scaled_by_2e12_renders():
    # its normal matrix shrinks unit normals to 5e-13 < 1e-12: the oracle rescales it instead of refusing
    from conformance.scene import parse_scene
    from oracle.pipeline import render

    text = LIT.replace("INTENSITY", "1").replace("[0, 0, 1]", "[0, 0, 1e12]") + "[meshes.transform]\nscale = 2e12\n"
    text = text.replace("eye = [0, 0, 2]", "eye = [0.1e12, 0.1e12, 5e11]").replace(
        "target = [0, 0, 0]", "target = [0.1e12, 0.1e12, 0]").replace("[camera]", "[camera]\nfar = 1e12")
    fr = render(parse_scene(text, "big.toml").scene)
    assert np.all(np.isfinite(fr.color)) and fr.aovs["mask"].sum() > 100 and fr.color.max() > 0


def test_lit_mesh_scaled_by_1e_minus_101_renders():
    # det(M) = 1e-303 is "singular" to the inverse: the normal matrix is formed from M scaled to 1
    from conformance.scene import parse_scene
    from oracle.pipeline import render

    text = LIT.replace("INTENSITY", "1") + "[meshes.transform]\nscale = 1e-101\n"
    fr = render(parse_scene(text, "small.toml").scene)
    assert np.all(np.isfinite(fr.color))


def test_one_8192_shadow_map_fits_the_budget():
    from conformance.scene import parse_scene

    text = LIT.replace("INTENSITY", "1").replace("position = [0, 0, 1]", 'type = "spot"\nposition = [0, 0, 1]\n'
                                                 'target = [0, 0, 0]') + "[lights.shadow]\nsize = 8192\n"
    assert parse_scene(text, "one_map.toml").scene.lights[0].shadow.size == 8192


def test_bright_light_within_float32_renders_finite():
    # I = 1e37 at distance 1 from the triangle, k_d + k_s = 1.2: radiance <= 1.2e37 < 3.4e38 / 16
    from conformance.scene import parse_scene
    from oracle.pipeline import render

    fr = render(parse_scene(LIT.replace("INTENSITY", "1e37"), "lit.toml").scene)
    assert np.all(np.isfinite(fr.color)) and fr.color.max() > 1e35


@pytest.mark.parametrize("shading", ["phong", "gouraud", "flat"])
def test_lit_mesh_without_normals_with_a_zero_area_face_renders(shading, tmp_path, capsys):
    # vertex normals are computed (no normals given); face [0, 1, 3] has zero area (3 = 2 * 1 - 0 on a line)
    text = LIT.replace("INTENSITY", "1").replace('type = "blinn_phong"', f'type = "blinn_phong"\nshading = "{shading}"') \
        .replace("[0, 1, 0]]", "[0, 1, 0], [2, 0, 0]]").replace("indices = [[0, 1, 2]]", "indices = [[0, 1, 2], [0, 1, 3]]")
    path = tmp_path / "zero_area.toml"
    path.write_text(text)
    from conformance.scene import load_scene
    from oracle.pipeline import render

    fr = render(load_scene(path).scene)
    # the lit triangle covers about half of the 32 x 32 pixels it spans from z = 2 (exact count: 178)
    assert np.all(np.isfinite(fr.color)) and fr.aovs["mask"].sum() > 100 and fr.color.max() > 0
    rc, out, err = run_cli(["run", "--renderer", "oracle", "--scene", str(path), "--out", str(tmp_path / "o")], capsys)
    assert rc == 0, err


def test_vertex_normals_skip_zero_area_faces():
    from oracle.shading import vertex_normals

    pos = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [2, 0, 0.0]])
    n = vertex_normals(pos, [[0, 1, 2], [0, 1, 3]])
    # the only face with area lies in z = 0, counterclockwise seen from +z: every normal is +z
    assert np.array_equal(n, np.tile([0.0, 0.0, 1.0], (4, 1)))
    for w in ("area", "angle"):
        assert np.all(np.isfinite(vertex_normals(pos, [[0, 1, 2], [0, 1, 3], [3, 3, 3]], w)))


# --------------------------------------------------------------------------- files that are not plain files
@pytest.fixture
def alarm():
    """Fail instead of hanging: SIGALRM after 60 s interrupts a blocking open() or read()."""
    import signal

    def boom(*_):
        raise TimeoutError("blocked for 60 s: a FIFO or device was opened for reading")

    old = signal.signal(signal.SIGALRM, boom)
    signal.alarm(60)
    yield
    signal.alarm(0)
    signal.signal(signal.SIGALRM, old)


def _refused(path, tmp_path, capsys, *expect):
    rc, out, err = run_cli(["run", "--renderer", "oracle", "--scene", str(path), "--out", str(tmp_path / "o")], capsys)
    assert rc == 2, (out, err)
    assert "Traceback" not in err + out
    for frag in expect:
        assert frag in err, f"{frag!r} not in {err!r}"
    return err


def test_scene_file_that_is_a_fifo_is_refused_unopened(tmp_path, capsys, alarm):
    path = tmp_path / "pipe.toml"
    os.mkfifo(path)  # nobody writes: opening it for reading would block forever
    _refused(path, tmp_path, capsys, str(path), "is a FIFO (named pipe); only regular files are read")


def test_scene_file_that_is_a_directory_is_refused(tmp_path, capsys):
    path = tmp_path / "dir.toml"
    path.mkdir()
    _refused(path, tmp_path, capsys, str(path), "is a directory")


def test_texture_and_mesh_file_that_are_fifos_are_refused(tmp_path, capsys, alarm):
    os.mkfifo(tmp_path / "t.png")
    path = tmp_path / "fifo_tex.toml"
    path.write_text(TEXTURED.replace("TEX", "t.png"))
    _refused(path, tmp_path, capsys, "textures.t.file", "t.png is a FIFO")
    os.mkfifo(tmp_path / "m.obj")
    path = tmp_path / "fifo_mesh.toml"
    path.write_text(_edit('primitive = "triangles"', 'primitive = "file"\nfile = "m.obj"'))
    _refused(path, tmp_path, capsys, "meshes[0].file", "m.obj is a FIFO")


def test_gltf_whose_buffer_is_a_fifo_is_refused_unopened(tmp_path, capsys, alarm):
    # only the mesh file itself is read (from bytes, no resolver): its external buffer never is
    os.mkfifo(tmp_path / "buf.bin")
    (tmp_path / "m.gltf").write_text(
        '{"asset": {"version": "2.0"}, "buffers": [{"uri": "buf.bin", "byteLength": 36}], "bufferViews": '
        '[{"buffer": 0, "byteLength": 36}], "accessors": [{"bufferView": 0, "componentType": 5126, "count": 3, '
        '"type": "VEC3", "max": [1, 1, 0], "min": [0, 0, 0]}], "meshes": [{"primitives": [{"attributes": '
        '{"POSITION": 0}}]}], "nodes": [{"mesh": 0}], "scenes": [{"nodes": [0]}], "scene": 0}')
    path = tmp_path / "gltf.toml"
    path.write_text(_edit('primitive = "triangles"', 'primitive = "file"\nfile = "m.gltf"'))
    _refused(path, tmp_path, capsys, "meshes[0].file", "'m.gltf' is not a readable mesh", "use .glb")


def test_scene_and_texture_that_are_character_devices_are_refused(tmp_path, capsys, alarm):
    # /dev/zero never ends: a scene path linked to it, and a device node (1, 5) as a texture
    os.symlink("/dev/zero", tmp_path / "zero.toml")
    _refused(tmp_path / "zero.toml", tmp_path, capsys, "zero.toml is a character device")
    try:
        os.mknod(tmp_path / "zero.png", 0o600 | __import__("stat").S_IFCHR, os.makedev(1, 5))
    except PermissionError:  # no CAP_MKNOD here: the scene case above covers the check
        return
    path = tmp_path / "dev_tex.toml"
    path.write_text(TEXTURED.replace("TEX", "zero.png"))
    _refused(path, tmp_path, capsys, "textures.t.file", "zero.png is a character device")


def test_multi_gigabyte_sparse_scene_and_texture_are_refused_from_their_size(tmp_path, capsys):
    import time

    path = tmp_path / "sparse.toml"
    with open(path, "wb") as f:
        f.truncate(6 * 2**30)  # 6 GiB, no blocks on disk
    t0 = time.perf_counter()
    _refused(path, tmp_path, capsys, str(path), "6,442,450,944 bytes; the limit is 16,777,216 bytes")
    with open(tmp_path / "sparse.png", "wb") as f:
        f.write(_png(4, 4))
        f.truncate(5 * 2**30)
    path = tmp_path / "sparse_tex.toml"
    path.write_text(TEXTURED.replace("TEX", "sparse.png"))
    _refused(path, tmp_path, capsys, "textures.t.file", "5,368,709,120 bytes; the limit is 134,217,728")
    assert time.perf_counter() - t0 < 30  # refused from the stat size, never read


def _png_header_only(w: int, h: int, depth: int, ctype: int) -> bytes:
    """A valid PNG signature and IHDR (PNG spec 11.2.2) for w x h, followed by a tiny IDAT
    that does not hold the image: it claims w x h texels in under 100 bytes."""
    def chunk(tag, data):
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data))
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, depth, ctype, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(b"\x00" * 64)) + chunk(b"IEND", b""))


@pytest.mark.parametrize("w, h, depth, ctype, expect", [
    (8192, 8192, 16, 6, "8192x8192 = 67,108,864 texels (from the PNG header) exceeds the scene's texel budget"),
    (5000, 5000, 8, 2, "5000x5000 = 25,000,000 texels (from the PNG header)"),
    (100000, 2, 8, 2, "sides must be in [1, 8192], got 100000x2 (from the PNG header)"),
])
def test_png_whose_header_decodes_too_large_is_refused_before_decoding(w, h, depth, ctype, expect, tmp_path, capsys):
    import tracemalloc

    data = _png_header_only(w, h, depth, ctype)
    assert len(data) < 200
    (tmp_path / "bomb.png").write_bytes(data)
    path = tmp_path / "bomb.toml"
    path.write_text(TEXTURED.replace("TEX", "bomb.png"))
    tracemalloc.start()
    _refused(path, tmp_path, capsys, "textures.t.file", expect)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 64 * 2**20  # nothing of the claimed size (8192^2 16-bit RGBA = 512 MiB) was allocated


def test_png_with_a_bad_header_is_refused(tmp_path, capsys):
    (tmp_path / "gif.png").write_bytes(b"GIF89a" + b"\x00" * 40)
    path = tmp_path / "gif.toml"
    path.write_text(TEXTURED.replace("TEX", "gif.png"))
    _refused(path, tmp_path, capsys, "textures.t.file", "gif.png is not a readable image", "PNG signature")


def test_deeply_nested_inputs_never_raise_recursion_error(tmp_path, capsys):
    # deeper than Python's recursion limit (1000): tomllib and a recursive parser would overflow
    for name, text in [("arrays", BASE + "deep = " + "[" * 20000 + "]" * 20000 + "\n"),
                       ("tables", BASE + "deep = " + "{a = " * 20000 + "1" + "}" * 20000 + "\n"),
                       ("implicit", IMPLICIT.replace("EXPR", "union(" * 3000 + "sphere([0, 0, 0], 1)"
                                                     + ", sphere([0, 0, 0], 1))" * 3000))]:
        path = tmp_path / f"{name}.toml"
        path.write_text(text)
        err = _refused(path, tmp_path, capsys, str(path))
        assert "RecursionError" not in err and ("nested more than 32 deep" in err or "at most 65536" in err)


def test_two_scene_files_with_one_name_are_an_error_naming_both(tmp_path, capsys):
    a, b = tmp_path / "a.toml", tmp_path / "b.toml"
    for p in (a, b):
        p.write_text(_edit('topic = "t"', 'topic = "t"\nname = "same"'))
    rc, out, err = run_cli(["run", "--scene", str(a), "--scene", str(b), "--out", str(tmp_path / "o")], capsys)
    assert rc == 2 and "Traceback" not in err
    assert "two scene files define the scene name 'same'" in err and str(a) in err and str(b) in err
    # the same file twice is one scene, not a conflict
    rc, out, err = run_cli(["run", "--scene", str(a), "--scene", str(a), "--out", str(tmp_path / "o")], capsys)
    assert rc == 0, err


# --------------------------------------------------------------------------- output folders
@pytest.mark.parametrize("where, expect", [
    ("file", "is a file, not a folder"),
    ("/proc/gfx-oracle-out", "cannot write there"),
    ("/proc", "cannot write there"),
    ("results_dir", "results.jsonl is not a regular file"),
])
def test_bad_out_folders(where, expect, tmp_path, capsys):
    if where == "file":
        out = tmp_path / "f"
        out.write_text("x")
    elif where == "results_dir":
        out = tmp_path / "o"
        (out / "results.jsonl").mkdir(parents=True)
    else:
        out = where
    rc, _out, err = run_cli(["run", "--scene", "triangle_coverage", "--out", str(out)], capsys)
    assert rc == 2 and "Traceback" not in err, err
    assert f"--out {out}" in err and expect in err, err


def test_read_only_out_folder_is_refused(tmp_path, capsys):
    # a read-only mount refuses writes even to root (chmod does not); without the right to
    # mount, sysfs (read-only in containers, no regular files anywhere) does the same
    import subprocess

    ro = tmp_path / "ro"
    ro.mkdir()
    mounted = os.geteuid() == 0 and not subprocess.run(["mount", "-t", "tmpfs", "-o", "ro,size=64k", "tmpfs", str(ro)],
                                                      capture_output=True).returncode
    out = ro / "o" if mounted else Path("/sys/fs/gfx-oracle-out")
    try:
        rc, _out, err = run_cli(["run", "--scene", "triangle_coverage", "--out", str(out)], capsys)
    finally:
        if mounted:
            subprocess.run(["umount", str(ro)])
    assert rc == 2 and "Traceback" not in err and f"--out {out}: cannot write there" in err, err
    if mounted:
        assert "(Read-only file system)" in err


def test_report_over_a_results_directory_is_refused(tmp_path, capsys):
    (tmp_path / "results.jsonl").mkdir()
    rc, _out, err = run_cli(["report", str(tmp_path)], capsys)
    assert rc == 2 and "Traceback" not in err and "is not a regular file" in err


SMALL_RUN = ["run", "--renderer", "oracle", "--scene", "triangle_coverage", "--scene", "cube_depth",
             "--scene", "sphere_blinn_phong"]


def test_full_disk_under_out_is_a_clean_error(tmp_path, capsys):
    # a real full disk: a 24 KiB tmpfs fills while the run writes frames and results
    import subprocess

    disk = tmp_path / "disk"
    disk.mkdir()
    if os.geteuid() != 0 or subprocess.run(["mount", "-t", "tmpfs", "-o", "size=24k", "tmpfs", str(disk)],
                                           capture_output=True).returncode:
        return test_file_size_limit_under_out_is_a_clean_error(tmp_path)  # no right to mount here
    try:
        rc, _out, err = run_cli([*SMALL_RUN, "--out", str(disk / "o")], capsys)
        kept = sorted(p.name for p in (disk / "o").rglob("*"))
    finally:
        subprocess.run(["umount", str(disk)])
    assert rc == 2 and "Traceback" not in err, err
    assert "No space left on device" in err and "files already written are kept" in err
    assert "frames" in kept  # what was written before the disk filled is still there


def test_file_size_limit_under_out_is_a_clean_error(tmp_path):
    # RLIMIT_FSIZE (SIGXFSZ ignored) makes the first large write fail with EFBIG, like a full disk
    import resource
    import signal
    import subprocess
    import sys
    from pathlib import Path

    def limit():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (16 * 1024, 16 * 1024))

    root = Path(__file__).resolve().parents[2]
    p = subprocess.run([sys.executable, "-m", "conformance.cli", *SMALL_RUN, "--out", str(tmp_path / "o")],
                       capture_output=True, text=True, env=dict(os.environ, PYTHONPATH=str(root)), cwd=root,
                       preexec_fn=limit, timeout=600)
    assert p.returncode == 2 and "Traceback" not in p.stderr, p.stderr
    assert "File too large" in p.stderr and "files already written are kept" in p.stderr
    assert (tmp_path / "o" / "frames").is_dir()


@pytest.mark.parametrize("exc, expect", [
    (MemoryError, "out of memory (MemoryError)"),
    (RecursionError, "nested too deeply (RecursionError)"),
    (PermissionError(13, "Permission denied", "/x/results.jsonl"), "/x/results.jsonl: Permission denied"),
])
def test_cli_turns_resource_errors_into_exit_2(exc, expect, monkeypatch, capsys):
    import conformance.cli as c

    def raise_it(args):
        raise exc

    monkeypatch.setattr(c, "cmd_report", raise_it)
    rc, _out, err = run_cli(["report", "somewhere"], capsys)
    assert rc == 2 and expect in err and "Traceback" not in err


@pytest.mark.parametrize("value", ["abc", "-1", "inf", "nan", "0", "1e9"])
def test_bad_worker_memory_variable_is_exit_2(value):
    # read once at import by the budgets and the runner: a bad value must not be a traceback
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    env = dict(os.environ, GFX_ORACLE_WORKER_MEMORY_GB=value, PYTHONPATH=str(root))
    p = subprocess.run([sys.executable, "-m", "conformance.cli", "golden", "verify", "--scene", "triangle_coverage"],
                       capture_output=True, text=True, env=env, timeout=120, cwd=root)
    assert p.returncode == 2 and "Traceback" not in p.stderr, p.stderr
    assert f"GFX_ORACLE_WORKER_MEMORY_GB must be a number of GiB in [0.25, 4096], got '{value}'" in p.stderr


def test_implicit_memory_budget_is_resolution_cubed_times_bytes_per_point(monkeypatch):
    # 256^3 points x (80 + 16 x 16) B = 5.6e9 B > half of 8 GiB (4.29e9); at depth 8: 3.5e9 B fits
    from conformance.scene import budgets
    from conformance.scene.validate import implicit_problem

    monkeypatch.setattr(budgets, "WORKER_MEMORY_BYTES", 8 * 2**30)  # the default, whatever the environment says
    msg = implicit_problem(256, 16, 16)
    assert "256^3 x 336 = 5,637,144,576 exceeds the budget of 4,294,967,296" in msg
    assert implicit_problem(256, 16, 8) == ""


def test_scene_names_with_spaces_and_markup_are_valid():
    # only path separators, '..', control characters and a leading '.' are refused
    from conformance.scene import parse_scene

    for name in ("x y", "<b>x", "ünïcode", "a.b-c_d"):
        assert parse_scene(_edit('topic = "t"', f'topic = "t"\nname = "{name}"'), "n.toml").name == name


@pytest.mark.parametrize("ext", ["obj", "ply", "stl", "glb"])
def test_valid_mesh_files_render_like_the_same_inline_triangle(ext, tmp_path):
    # read from bytes (no resolver): the same triangle as BASE's inline one gives the same frame
    import trimesh

    from conformance.scene import parse_scene
    from oracle.pipeline import render

    tri = trimesh.Trimesh(vertices=[[0, 0, 0], [1, 0, 0], [0, 1, 0]], faces=[[0, 1, 2]], process=False)
    (tmp_path / f"m.{ext}").write_bytes(tri.export(file_type=ext) if ext != "obj" else tri.export(file_type="obj").encode())
    path = tmp_path / "file.toml"
    path.write_text(_edit('primitive = "triangles"', f'primitive = "file"\nfile = "m.{ext}"').replace(
        "positions = [[0, 0, 0], [1, 0, 0], [0, 1, 0]]\nindices = [[0, 1, 2]]\n", ""))
    from conformance.scene import load_scene

    got = render(load_scene(path).scene)
    want = render(parse_scene(BASE, str(tmp_path / "inline.toml")).scene)
    assert got.aovs["mask"].sum() > 0 and np.array_equal(got.color, want.color)


@pytest.mark.parametrize("w, h, reference", [(1, 1, "none"), (1, 1, "lanczos3"), (6, 3, "gaussian")])
def test_images_smaller_than_ssims_window_are_judged_without_it(w, h, reference, tmp_path, capsys):
    text = _edit("height = 32", f"height = {h}", _edit("width = 32", f"width = {w}"))
    path = tmp_path / "small.toml"
    path.write_text(_edit('topic = "t"', f'topic = "t"\nreference = "{reference}"', text)
                    + '[[checks]]\nmetric = "max_abs"\nmax = 0\nsource = "the oracle against itself"\n')
    rc, out, err = run_cli(["run", "--renderer", "oracle", "--scene", str(path), "--out", str(tmp_path / "o")], capsys)
    assert rc == 0 and "pass 1" in out, err
    import json

    (row,) = [json.loads(line) for line in (tmp_path / "o" / "results.jsonl").read_text().splitlines()]
    assert "ssim" not in row["metrics"] and row["metrics"]["max_abs"] == 0
