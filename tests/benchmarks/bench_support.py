"""Fixtures for the benchmarks (pytest-benchmark; skipped unless --benchmark-only, as in
``make bench``): scenes built in memory, stage inputs, and one renderer instance per
spec for the whole session (pyrender allows one per process; its context is created
here, outside every timed region)."""

from __future__ import annotations

import dataclasses as dc

import numpy as np
import pytest

from oracle import camera as cam
from oracle import pipeline
from oracle.primitives import grid, icosphere
from oracle.raster import offsets_to_fixed, sample_offsets, snap
from oracle.scene import Camera, Material, Mesh, PointLight, Scene

#: Rounds per benchmark after one warm-up round (the warm-up compiles shaders and kernels).
ROUNDS = 5


def bench(benchmark, fn, *args, rounds: int = ROUNDS):
    """Time ``fn(*args)``: one warm-up call, then ``rounds`` calls of one iteration each."""
    return benchmark.pedantic(fn, args=args, rounds=rounds, iterations=1, warmup_rounds=1)


def raster_inputs(scene: Scene):
    """What the pipeline's raster stage receives: snapped and exact window triangles,
    window depth, fixed-point sample offsets (oracle.pipeline.render, steps 1-3)."""
    view, proj = scene.camera.view(), scene.camera.projection(scene.aspect)
    _, clips = pipeline.setup(scene, view, proj)
    prims = pipeline.clip(scene, clips, [])
    w = prims.clip[..., 3]
    ndc = prims.clip[..., :3] / w[..., None]
    vp = cam.viewport(scene.width, scene.height)
    screen = np.einsum("ij,tkj->tki", vp[:2, :3], ndc) + vp[:2, 3]
    depth = cam.window_depth(ndc[..., 2])
    bits = scene.subpixel_bits
    return snap(screen, bits), screen, depth, offsets_to_fixed(sample_offsets(scene.samples), bits), bits


def _lit_scene(name: str, mesh: Mesh, px: int, eye=(0.0, 0.0, 3.2)) -> Scene:
    camera = Camera(eye=np.array(eye), target=np.zeros(3), up=np.array([0.0, 1.0, 0.0]))
    light = PointLight(position=np.array([2.0, 2.5, 3.0]), intensity=np.full(3, 12.0))
    return Scene(name, px, px, camera, (mesh,), (light,), ambient=np.ones(3))


SHINY = Material(kind="blinn_phong", ka=[0.05, 0.04, 0.03], kd=[0.55, 0.25, 0.15], ks=[0.4, 0.4, 0.4],
                 shininess=48.0, shading="phong")


def grid_scene(triangles: int, px: int = 512) -> Scene:
    """A Blinn-Phong grid of about ``triangles`` triangles (2 per quad) filling the view."""
    seg = max(1, int(round(np.sqrt(triangles / 2))))
    p, f, _ = grid(2.6, 2.6, seg)
    n = np.tile([0.0, 0.0, 1.0], (len(p), 1))
    return _lit_scene(f"grid{2 * seg * seg}", Mesh("grid", p, f, SHINY, normals=n), px)


def sphere_scene(subdivisions: int, px: int = 512) -> Scene:
    """An icosphere (20 4^s faces) with exact normals, as sphere_blinn_phong."""
    p, f, n = icosphere(subdivisions, 1.0)
    return _lit_scene(f"icosphere{len(f)}", Mesh("sphere", p, f, SHINY, normals=n), px)


def at_size(scene: Scene, px: int) -> Scene:
    """The scene at px x px (same camera and field of view)."""
    return dc.replace(scene, width=px, height=px)


class _Renderers:
    def __init__(self) -> None:
        self.cache: dict[str, tuple] = {}

    def get(self, spec: str):
        if spec not in self.cache:
            from conformance.renderers import load_renderer

            try:
                r = load_renderer(spec)
                ok, why = r.availability()
            except Exception as e:  # noqa: BLE001 - cannot start: the benchmark is skipped
                r, ok, why = None, False, f"{type(e).__name__}: {e}"
            self.cache[spec] = (r, ok, why)
        return self.cache[spec]

    def close(self) -> None:
        for r, _, _ in self.cache.values():
            if r is not None:
                try:
                    r.close()
                except Exception:  # noqa: BLE001
                    pass


@pytest.fixture(scope="session")
def renderers():
    rs = _Renderers()
    yield rs
    rs.close()
