"""Lights and their shadows for the pipeline: seed "Shading" (I / r^2) and "Shadow mapping".

``incident(light, x)`` gives, per shading point, the unit direction to the light ``l``
and the energy arriving ``E`` (seed: ``I / r^2`` for point and spot lights; the
irradiance itself for a directional light, which is at infinity); ``light_matrix(light)``
the view-projection of a light's shadow map (the pipeline's shadow stage,
:mod:`oracle.pipeline.shadows`, builds the passes and answers visibility).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from oracle import shadow as sh
from oracle.scene import DirectionalLight, Light, PointLight, SpotLight


def incident(light: Light, x: NDArray) -> tuple[NDArray, NDArray]:
    """(l, E) at points x, seed "Diffuse reflection": l the unit vector to the light (n, 3) and
    E the "energy arrived at the shading point" (n, 3): I / r^2 for point and spot lights
    (zero outside a spot light's cone), the irradiance itself for a directional light."""
    if isinstance(light, DirectionalLight):
        l = np.broadcast_to(-light.direction, x.shape)
        return l, np.broadcast_to(light.intensity, x.shape)
    to_l = light.position - x
    r2 = np.sum(to_l * to_l, axis=-1)
    l = to_l / np.sqrt(r2)[..., None]
    e = light.intensity / r2[..., None]
    if isinstance(light, SpotLight):
        inside = np.sum(-l * light.axis, axis=-1) >= np.cos(light.cutoff)
        e = e * inside[..., None]
    return l, e


def light_matrix(light: Light) -> NDArray:
    """The light's view-projection for its shadow map (seed "Step 1: render from light")."""
    s = light.shadow
    if isinstance(light, SpotLight):
        return sh.light_view_projection("spot", light.position, light.target, near=s.near, far=s.far,
                                        fov_y=2.0 * light.cutoff)
    if isinstance(light, DirectionalLight):
        eye = s.center - light.direction * s.distance
        return sh.light_view_projection("directional", eye, s.center, near=s.near, far=s.far,
                                        half_size=s.extent)
    raise ValueError("light_matrix: point lights have no shadow map (use method 'ray')")


__all__ = ["incident", "light_matrix", "PointLight"]
