"""Oracle lights as pyrender point lights plus the shaders' per-light uniforms.

Every oracle light is a pyrender ``PointLight`` (``color = I``, intensity 1, so the light
arrives as ``I`` exactly, any magnitude), whose position, color and count pyrender sets
in its own uniforms. What pyrender's point lights lack travels in
``oracle_light_{kind,axis,cos}[i]``: spot lights (hard cone) and directional lights,
evaluated in the shaders as ``oracle.lighting.incident`` does, and
``oracle_shadow_*``: each light's shadow-map slot (:mod:`.shadow_pass`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from conformance.renderers.pyrender.uniforms import f32
from oracle.scene import DirectionalLight, Scene, SpotLight

#: Point lights per draw. pyrender's default is 4 and it silently keeps the 4 nearest
#: to each mesh; the renderer subclass raises the array size and ``render`` refuses more.
MAX_POINT_LIGHTS = 64

#: Light kinds understood by ``oracle_light_kind`` in the shaders.
LIGHT_POINT, LIGHT_SPOT, LIGHT_DIRECTIONAL = range(3)


def light_uniforms(scene: Scene, plan: dict[str, Any] | None = None) -> dict[str, Any]:
    """Per-light kind, axis and cos(cutoff) (the rest travels as a pyrender point light),
    and each light's shadow slot (-1: unshadowed) with the slots' matrices and parameters."""
    out: dict[str, Any] = {}
    slot_of = {}
    for s, slot in enumerate(plan["slots"] if plan is not None else ()):
        slot_of[slot["light"]] = s
        out[f"oracle_shadow_vp[{s}]"] = slot["vp"]
        out[f"oracle_shadow_row0[{s}]"] = slot["row0"]
        out[f"oracle_shadow_size[{s}]"] = slot["size"]
        out[f"oracle_shadow_pcf[{s}]"] = slot["pcf"]
        out[f"oracle_shadow_bias[{s}]"] = f32(slot["bias"])
    for i, light in enumerate(scene.lights):
        if isinstance(light, SpotLight):
            kind, axis, cos = LIGHT_SPOT, light.axis, float(np.cos(light.cutoff))
        elif isinstance(light, DirectionalLight):
            kind, axis, cos = LIGHT_DIRECTIONAL, light.direction, 0.0
        else:
            kind, axis, cos = LIGHT_POINT, np.zeros(3), 0.0
        out[f"oracle_light_kind[{i}]"] = kind
        out[f"oracle_light_axis[{i}]"] = f32(axis)
        out[f"oracle_light_cos[{i}]"] = cos
        out[f"oracle_shadow_index[{i}]"] = slot_of.get(i, -1)
    return out
