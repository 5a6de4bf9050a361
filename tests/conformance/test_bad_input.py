"""The bad-input catalog: every malformed scene or command line gets a clear error naming
the file, the field and the accepted range, exit status 2, and no traceback."""

import os
import struct
import zlib

import numpy as np
import pytest
from scene_text import minimal_scene

from conformance import cli

BASE = minimal_scene(32)

TEXTURED = BASE.replace('[materials.m]\ntype = "unlit"', '[textures.t]\nfile = "TEX"\n[materials.m]\ntype = "unlit"\ntexture = "t"') \
    .replace('primitive = "triangles"', 'primitive = "quad"').replace(
        'positions = [[0, 0, 0], [1, 0, 0], [0, 1, 0]]\nindices = [[0, 1, 2]]\n', "")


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
                           ["lights[0].intensity", "must be in [0, inf), got -2"]),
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
    (["run", "--renderer", "oracle,"], None),  # trailing comma ignored
    (["run", "--renderer", "cmd:"], "cmd:"),
    (["run", "--renderer", "no.such.module:Cls", "--scene", "triangle_coverage"], None),
    (["run", "--scene", "nope*"], "--scene 'nope*' matches no scene"),
    (["run", "--scene", "cube_dept"], "did you mean 'cube_depth'"),
    (["run", "--jobs", "0"], "--jobs must be >= 1"),
    (["run", "--timeout", "-1"], "--timeout must be > 0"),
    (["golden", "verify", "--scene", "zz*"], "matches no scene"),
])
def test_bad_command_lines(args, expect, tmp_path, capsys):
    rc, out, err = run_cli([*args, *(["--out", str(tmp_path)] if args[0] == "run" else [])], capsys)
    assert "Traceback" not in err
    if expect is None:
        assert rc in (0, 1, 2)
        if args[2].startswith("no.such"):
            # an importable-looking spec that fails to import: unavailable, with the reason
            from strict import STRICT

            assert rc == (1 if STRICT else 0) and "cannot import module 'no.such.module'" in out + err
        return
    assert rc == 2, (out, err)
    assert expect in err
