"""The interface between the adapter and its shaders (``shaders/mesh.vert``, ``mesh.frag``).

pyrender's material model has no ``ka``, exponent or shading mode, so those travel in
``oracle_*`` uniforms that :class:`~conformance.renderers.pyrender.gl_renderer.OracleGLRenderer`
sets before each draw, after checking that every name of :data:`REQUIRED_UNIFORMS`
exists (pyrender's ``set_uniform`` ignores unknown names silently). This module holds
those names, the enumerations the shaders switch on, the texture units and the
per-mesh values (:func:`mesh_uniforms`). The per-light ones are in
:mod:`conformance.renderers.pyrender.lights`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from oracle.scene import Mesh

SHADER_DIR = Path(__file__).resolve().parent / "shaders"

#: Shading modes understood by ``oracle_mode`` in the shaders.
MODE_UNLIT, MODE_VERTEX_COLOR, MODE_PHONG, MODE_GOURAUD, MODE_FLAT = range(5)
_MODES = {"phong": MODE_PHONG, "gouraud": MODE_GOURAUD, "flat": MODE_FLAT}

#: Uniforms each program must have; a missing one would be ignored by pyrender.
REQUIRED_UNIFORMS = (
    "M", "V", "P", "cam_pos", "ambient_light", "n_point_lights",
    "point_lights[0].color", "point_lights[0].intensity", "point_lights[0].position",
    "oracle_mode", "oracle_color", "oracle_ka", "oracle_kd", "oracle_ks",
    "oracle_shininess", "oracle_specular_gate", "oracle_textured",
    "oracle_light_kind[0]", "oracle_light_axis[0]", "oracle_light_cos[0]",
    "oracle_ao", "oracle_detail",
    "oracle_env_kind", "oracle_env_linear", "oracle_reflectivity",
    "oracle_shadow_index[0]", "oracle_shadow_vp[0]", "oracle_shadow_row0[0]",
    "oracle_shadow_size[0]", "oracle_shadow_pcf[0]", "oracle_shadow_bias[0]", "oracle_shadow_maps",
    "oracle_snap", "oracle_viewport",
)

#: The texture image unit Material.texture is bound to (pyrender's own material
#: textures, which the adapter never uses, are allocated from unit 0 up).
TEXTURE_UNIT = 8

#: Units of the maps not filtered as Material.texture, by sampler uniform (each its own).
AUX_UNITS = {"oracle_ao_texture": 9, "oracle_detail_texture": 10, "oracle_env_2d": 11,
             "oracle_env_cube": 12}

#: The texture unit of the shadow-map texture all shadowed lights share
#: (:mod:`conformance.renderers.pyrender.shadow_pass`).
SHADOW_UNIT = 13

#: Material.environment kinds understood by ``oracle_env_kind``.
_ENV_KINDS = {"cube": 1, "latlong": 2, "sphere": 3}


def f32(a) -> np.ndarray:
    """``a`` as a C-contiguous float32 array (rounded once, from float64)."""
    return np.ascontiguousarray(np.asarray(a, dtype=np.float64), dtype=np.float32)


def mesh_uniforms(mesh: Mesh) -> dict[str, Any]:
    """The material's ``oracle_*`` uniforms, by name (ints, floats, float32 vectors)."""
    m = mesh.material
    mode = {"unlit": MODE_UNLIT, "vertex_color": MODE_VERTEX_COLOR}.get(m.kind)
    if mode is None:
        mode = _MODES[m.shading]
    return {
        "oracle_mode": mode,
        "oracle_color": f32(m.color),
        "oracle_ka": f32(m.ka),
        "oracle_kd": f32(m.kd),
        "oracle_ks": f32(m.ks),
        "oracle_shininess": float(m.shininess),
        "oracle_specular_gate": int(bool(m.specular_gate)),
        "oracle_textured": int(m.texture is not None),
        "oracle_ao": int(m.ao is not None),
        "oracle_detail": 1 if m.normal_map is not None else (2 if m.bump is not None else 0),
        "oracle_bump_scale": float(m.bump_scale),
        "oracle_bump_texel": (f32([1.0 / m.bump.image.shape[1], 1.0 / m.bump.image.shape[0]])
                              if m.bump is not None else f32([0.0, 0.0])),
        "oracle_env_kind": _ENV_KINDS[m.environment.kind] if m.environment is not None else 0,
        "oracle_reflectivity": f32(m.reflectivity),
        "oracle_env_linear": int(m.environment is not None and m.environment.filter == "linear"),
    }
