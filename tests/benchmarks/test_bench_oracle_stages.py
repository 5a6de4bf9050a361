"""Oracle stages, each timed alone on the inputs the pipeline gives it: raster + z-buffer,
Blinn-Phong shading, texture sampling (trilinear, anisotropic, EWA) and the shadow map.
Run with ``make bench`` (``pytest tests/benchmarks --benchmark-only``)."""

from __future__ import annotations

import dataclasses as dc

import numpy as np
import pytest
from bench_support import at_size, bench, raster_inputs, sphere_scene  # tests/benchmarks/bench_support.py

from conformance.scene import load_scene
from oracle import pipeline
from oracle import texture as tx
from oracle.lighting import light_matrix
from oracle.shadow import depth_map


@pytest.mark.parametrize("samples", ["point", "msaa4", "ssaa4"])
def test_raster_zbuffer(benchmark, samples):
    """Coverage of every sample (exact integer edge functions) and the LESS z-buffer:
    sphere_blinn_phong at 512^2 (1,280 triangles)."""
    scene = at_size(load_scene("sphere_blinn_phong").scene, 512)
    fixed, screen, depth, offs, bits = raster_inputs(dc.replace(scene, samples=samples))
    benchmark.group = "stage: raster+zbuffer"
    zbuf, prim = bench(benchmark, pipeline.zbuffer, fixed, screen, depth, 512, 512, offs, bits)
    assert (prim >= 0).any()


@pytest.mark.parametrize("dtype", ["float64"])
def test_shading_blinn_phong(benchmark, dtype):
    """The seed's Blinn-Phong on the sphere's fragments at 512^2 (~80k), one point light."""
    sf = load_scene("sphere_blinn_phong")
    scene = sf.scene
    from conformance.sweep import sphere_fragments

    pos, n = sphere_fragments(scene, 512)
    mat = scene.meshes[0].material
    benchmark.group = "stage: shading"
    benchmark.extra_info["fragments"] = len(pos)
    out = bench(benchmark, pipeline.blinn_phong, scene, mat, pos, n)
    assert out.shape == pos.shape


@pytest.fixture(scope="module")
def texture_inputs():
    """uv and exact screen derivatives of texture_minification's floor at every covered
    pixel (from the oracle's uv / duv AOVs), and its texture's mip pyramid."""
    from oracle.pipeline import render

    sc = load_scene("texture_minification_trilinear").scene
    f = render(sc)
    ok = np.isfinite(f.aovs["uv"][..., 0])
    tex = sc.meshes[0].material.texture
    h, w = tex.image.shape[:2]
    uv, duv = f.aovs["uv"][ok], f.aovs["duv"][ok]
    d = duv * np.array([w, h, w, h])
    return tx.mip_pyramid(tex.image), uv[:, 0], uv[:, 1], d


@pytest.mark.parametrize("filt", ["trilinear", "anisotropic16", "ewa"])
def test_texture_sampling(benchmark, texture_inputs, filt):
    pyr, s, t, d = texture_inputs
    benchmark.group = "stage: texture sampling"
    benchmark.extra_info["samples"] = len(s)
    if filt == "trilinear":
        lam = tx.mip_level(d[:, 0], d[:, 1], d[:, 2], d[:, 3])
        out = bench(benchmark, tx.sample_trilinear, pyr, s, t, lam)
    elif filt == "anisotropic16":
        out = bench(benchmark, tx.sample_anisotropic, pyr, s, t, d[:, 0], d[:, 1], d[:, 2], d[:, 3], 16.0)
    else:
        out = bench(benchmark, tx.sample_ewa, pyr, s, t, d[:, 0], d[:, 1], d[:, 2], d[:, 3], 16.0)
    assert out.shape == (len(s), 3)


@pytest.mark.parametrize("size", [256, 1024, 4096])
def test_shadow_map(benchmark, size):
    """The light's depth pass of shadow_directional_map (floor, box, ball: 644 triangles)."""
    sc = load_scene("shadow_directional_map").scene
    tris = np.concatenate([(np.c_[m.positions, np.ones(len(m.positions))] @ m.model.T)[:, :3][m.indices]
                           for m in sc.meshes])
    vp = light_matrix(sc.lights[0])
    benchmark.group = "stage: shadow map"
    benchmark.extra_info["triangles"] = len(tris)
    depth, _ = bench(benchmark, depth_map, tris, vp, size, rounds=3 if size >= 4096 else 5)
    assert depth.min() < 1.0


def test_sphere_scene_setup_is_cheap(benchmark):
    """Building the 20,480-triangle icosphere scene (outside every timed render)."""
    benchmark.group = "stage: setup"
    s = bench(benchmark, sphere_scene, 5)
    assert len(s.meshes[0].indices) == 20480
