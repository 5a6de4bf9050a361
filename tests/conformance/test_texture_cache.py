"""conformance/scene/cache.py: generated textures computed once per content, in memory and on disk."""

from __future__ import annotations

import numpy as np
import pytest

from conformance.scene import cache, textures


@pytest.fixture
def disk(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    monkeypatch.delenv(cache.OFF_SWITCH, raising=False)
    cache.clear_memory()
    yield tmp_path / "gfx-oracle" / "textures"
    cache.clear_memory()


class Counting:
    """A generator that counts its calls."""

    def __init__(self, img):
        self.img, self.calls = img, 0

    def __call__(self):
        self.calls += 1
        return self.img


def test_computed_once_then_from_memory_then_from_disk(disk):
    gen = Counting(np.random.default_rng(0).random((8, 8, 3)))
    a = cache.cached("ao_bumps", (8, 8, 2, [0, 0, 0], [1, 1, 1], 1.0), gen)
    b = cache.cached("ao_bumps", (8, 8, 2, [0, 0, 0], [1, 1, 1], 1.0), gen)
    assert gen.calls == 1
    files = list(disk.glob("*.npz"))
    assert len(files) == 1
    cache.clear_memory()  # a new process: only the disk is left
    c = cache.cached("ao_bumps", (8, 8, 2, [0, 0, 0], [1, 1, 1], 1.0), gen)
    assert gen.calls == 1
    for x in (a, b, c):
        np.testing.assert_array_equal(x, gen.img)
    a[0, 0, 0] = -5.0  # callers get copies
    assert cache.cached("ao_bumps", (8, 8, 2, [0, 0, 0], [1, 1, 1], 1.0), gen)[0, 0, 0] == gen.img[0, 0, 0]


def test_other_parameters_other_code_other_key(disk, monkeypatch):
    k = cache.key("ao_bumps", 8, 8, 2, 1.0)
    assert cache.key("ao_bumps", 8, 8, 2, 1.5) != k
    assert cache.key("height_bumps", 8, 8, 2, 1.0) != k
    monkeypatch.setattr(cache, "_code_digest", "an edited generator")
    assert cache.key("ao_bumps", 8, 8, 2, 1.0) != k


@pytest.mark.parametrize("damage", ["garbage", "truncated", "wrong digest", "empty"])
def test_a_corrupt_file_is_ignored_and_rewritten(disk, damage):
    img = np.arange(48.0).reshape(4, 4, 3)
    gen = Counting(img)
    cache.cached("sphere_map", (4,), gen)
    (path,) = disk.glob("*.npz")
    if damage == "garbage":
        path.write_bytes(b"not an npz file at all")
    elif damage == "truncated":
        path.write_bytes(path.read_bytes()[:100])
    elif damage == "empty":
        path.write_bytes(b"")
    else:
        np.savez(path, image=img + 1.0, digest=np.array("0" * 64))
    cache.clear_memory()
    np.testing.assert_array_equal(cache.cached("sphere_map", (4,), gen), img)
    assert gen.calls == 2
    cache.clear_memory()
    np.testing.assert_array_equal(cache.cached("sphere_map", (4,), gen), img)
    assert gen.calls == 2  # the rewritten file is good


def test_off_switch_and_cheap_generators_write_nothing(disk, monkeypatch):
    gen = Counting(np.ones((2, 2, 3)))
    cache.cached("checker", (2, 2, 1, [0, 0, 0], [1, 1, 1], 1.0), gen)  # not a DISK_KINDS one
    monkeypatch.setenv(cache.OFF_SWITCH, "off")
    cache.cached("ao_bumps", (2, 2, 1, [0, 0, 0], [1, 1, 1], 1.0), gen)
    assert not disk.exists() or not list(disk.glob("*.npz"))
    assert cache.folder() is None


def test_relative_xdg_cache_home_is_ignored(monkeypatch, tmp_path):
    monkeypatch.delenv(cache.OFF_SWITCH, raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", "relative/dir")
    monkeypatch.setenv("HOME", str(tmp_path))
    assert cache.folder() == tmp_path / ".cache" / "gfx-oracle" / "textures"


def test_an_unwritable_folder_only_costs_time(tmp_path, monkeypatch):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    monkeypatch.setenv("XDG_CACHE_HOME", str(blocker))  # gfx-oracle/ cannot be made under a file
    cache.clear_memory()
    gen = Counting(np.ones((2, 2, 3)))
    np.testing.assert_array_equal(cache.cached("ao_bumps", (2, 2, 1, 0, 0, 1.0), gen), gen.img)
    cache.clear_memory()


def test_procedural_textures_through_the_cache_are_the_generators_images(disk):
    direct = textures.ao_bumps(32, 32, 4, 2.0)
    first = textures.procedural("ao_bumps", 32, 32, 4, [0, 0, 0], [1, 1, 1], 2.0)
    cache.clear_memory()
    from_disk = textures.procedural("ao_bumps", 32, 32, 4, [0, 0, 0], [1, 1, 1], 2.0)
    np.testing.assert_array_equal(first, direct)
    np.testing.assert_array_equal(from_disk, direct)
    kind, env = textures.environment("sphere_map", 16)
    assert kind == "sphere"
    np.testing.assert_array_equal(env, textures.sphere_map(16))
    assert textures.environment("cube_faces", 8)[0] == "cube"
    assert textures.environment("sky_latlong", 8)[0] == "latlong"
    np.testing.assert_array_equal(textures.procedural("checker", 8, 8, 2, [0, 0, 0], [1, 1, 1]),
                                  textures.checker(8, 8, 2, [0, 0, 0], [1, 1, 1]))


def test_pack_mesh_round_trips_exactly():
    rng = np.random.default_rng(3)
    pos, normals = rng.normal(size=(7, 3)) * 1e6, rng.normal(size=(7, 3))
    idx = rng.integers(0, 7, size=(5, 3))
    p, i, n = cache.unpack_mesh(cache.pack_mesh(pos, idx, normals))
    assert i.dtype == np.int64
    for a, b in ((p, pos), (i, idx), (n, normals)):
        np.testing.assert_array_equal(a, b)
    with pytest.raises(ValueError, match="length"):
        cache.unpack_mesh(cache.pack_mesh(pos, idx, normals)[:-1])
    with pytest.raises(ValueError, match="indices"):
        cache.pack_mesh(pos, -idx - 1, normals)


def test_implicit_scene_meshes_from_disk_are_marching_cubes_own(disk, monkeypatch):
    """A scene's marching-cubes mesh is computed once, then read from disk in a new
    process (memory cleared) without meshing again, and equals skimage's mesh exactly."""
    import oracle.implicit as imp
    from conformance.scene import load_scene

    calls = []
    real = imp.marching_cubes

    def counting(*a, **k):
        calls.append(1)
        return real(*a, **k)

    monkeypatch.setattr(imp, "marching_cubes", counting)
    first = load_scene("implicit_torus").scene.meshes[0]
    cache.clear_memory()
    again = load_scene("implicit_torus").scene.meshes[0]
    assert len(calls) == 1 and len(list(disk.glob("*.npz"))) == 1
    import tomllib

    from conformance.scene.implicit_expr import parse

    spec = tomllib.loads(load_scene("implicit_torus").path.read_text())
    (m,) = (x for x in spec["meshes"] if x.get("primitive") == "implicit")
    pos, idx, normals = real(parse(m["implicit"]), np.array(m["bounds"], dtype=np.float64), m["resolution"])
    for mesh in (first, again):
        np.testing.assert_array_equal(mesh.positions, pos)
        np.testing.assert_array_equal(mesh.indices, idx)
        np.testing.assert_array_equal(mesh.normals, normals)
