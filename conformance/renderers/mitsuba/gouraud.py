"""Gouraud shading for the Mitsuba adapter: the seed's Blinn-Phong lit at the vertices.

Mitsuba has no per-vertex lighting, so for ``shading = "gouraud"`` the adapter lights
each vertex itself (:func:`gouraud_colors`, float64, every light kind and the specular
gate) and Mitsuba only interpolates: the mesh becomes an area emitter whose radiance is
that ``mesh_attribute``, interpolated by Mitsuba's (perspective-correct) barycentrics.
A Mitsuba match on a Gouraud scene therefore checks interpolation and coverage, not an
independent lighting implementation. Visibility at the vertices is not traced, so
shadowed lights are refused (:mod:`.checks`).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from oracle.scene import DirectionalLight, Scene, SpotLight


def gouraud_colors(scene: Scene, mat: Any, pos: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """Per-vertex colors of the seed's Blinn-Phong (the adapter's own code, float64):
    ``ka Ia + sum_lights kd E max(0, n.l) + ks E max(0, n.h)^p``, ``h = normalize(v + l)``,
    ``v`` towards the eye point; ``E = I / r^2`` (point; spot inside its hard cone
    ``-l . axis >= cos(cutoff)``, else 0) or the irradiance (directional, ``l = -direction``).
    Where ``v + l = 0`` there is no h and the specular term is 0; with ``specular_gate`` it
    is 0 where ``n.l <= 0``."""
    out = np.broadcast_to(mat.ka * scene.ambient, pos.shape).copy()
    to_eye = scene.camera.eye - pos
    v = to_eye / np.linalg.norm(to_eye, axis=-1, keepdims=True)
    for light in scene.lights:
        if isinstance(light, DirectionalLight):
            l_dir = np.broadcast_to(-light.direction / np.linalg.norm(light.direction), pos.shape)
            energy = np.broadcast_to(light.intensity, pos.shape)
        else:
            to_l = light.position - pos
            r2 = np.sum(to_l * to_l, axis=-1, keepdims=True)
            l_dir = to_l / np.sqrt(r2)
            energy = light.intensity / r2
            if isinstance(light, SpotLight):
                energy = energy * (np.sum(-l_dir * light.axis, axis=-1, keepdims=True) >= math.cos(light.cutoff))
        n_dot_l = np.sum(normals * l_dir, axis=-1, keepdims=True)
        half = v + l_dir
        length = np.linalg.norm(half, axis=-1, keepdims=True)
        n_dot_h = np.where(length > 1e-12, np.sum(normals * half, axis=-1, keepdims=True)
                           / np.maximum(length, 1e-300), 0.0)
        lobe = np.maximum(n_dot_h, 0.0) ** mat.shininess
        if mat.specular_gate:
            lobe = np.where(n_dot_l > 0, lobe, 0.0)
        out += mat.kd * energy * np.maximum(n_dot_l, 0.0) + mat.ks * energy * lobe
    return out
