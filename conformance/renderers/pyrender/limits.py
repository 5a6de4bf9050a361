"""What this OpenGL can do, and the refusals of scenes beyond it, before anything is drawn.

:func:`gl_texture_limits` queries the current context once (anisotropy, LOD bias,
texture, renderbuffer and viewport sizes). :func:`check_sizes` and :func:`check_texture`
turn a scene this GL cannot render as the oracle defines it into a ``ValueError`` naming
the scene field and the GL limit, instead of a GL error mid-render or a viewport GL
silently clamps (GL 4.6 sections 8.5, 9.2.4, 13.6.1).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from conformance.renderers.pyrender.context import LOCK, SHARED, gl
from conformance.renderers.pyrender.textures import (
    ANISOTROPY_EXTENSIONS,
    GL_MAG_FILTERS,
    GL_MAX_TEXTURE_MAX_ANISOTROPY,
    GL_MIN_FILTERS,
)
from oracle.scene import Mesh, Scene

#: MSAA sample counts the adapter renders (llvmpipe's only multisample count is 4).
MSAA_COUNTS = (4,)

#: pyrender uploads indices as float32: exact integers only below 2**24.
MAX_VERTICES = 2**24


def gl_texture_limits() -> dict[str, Any]:
    """What the current context offers for textures and targets (queried once per context):
    ``anisotropic`` (an anisotropy extension, or GL 4.6), ``max_anisotropy``
    (GL_MAX_TEXTURE_MAX_ANISOTROPY, 1 without it), ``max_lod_bias``, and the sizes
    :func:`check_sizes` compares against: ``max_texture_size`` (GL_MAX_TEXTURE_SIZE),
    ``max_renderbuffer_size`` (GL_MAX_RENDERBUFFER_SIZE), ``max_viewport_dims``
    (GL_MAX_VIEWPORT_DIMS, width and height)."""
    with LOCK:
        if "limits" in SHARED:
            return SHARED["limits"]
        GL = gl()
        n = int(np.asarray(GL.glGetIntegerv(GL.GL_NUM_EXTENSIONS)).ravel()[0])
        names = set()
        for i in range(n):
            e = GL.glGetStringi(GL.GL_EXTENSIONS, i)
            names.add(e.decode() if isinstance(e, bytes) else str(e))
        version = GL.glGetString(GL.GL_VERSION)
        version = version.decode() if isinstance(version, bytes) else str(version)
        major_minor = tuple(int(x) for x in version.split()[0].split(".")[:2])
        found = [e for e in ANISOTROPY_EXTENSIONS if e in names]
        aniso = bool(found) or major_minor >= (4, 6)
        max_aniso = float(np.asarray(GL.glGetFloatv(GL_MAX_TEXTURE_MAX_ANISOTROPY)).ravel()[0]) if aniso else 1.0
        limits = {
            "anisotropic": aniso,
            "anisotropy_extension": found[0] if found else ("core GL 4.6" if aniso else "none"),
            "max_anisotropy": max_aniso,
            "max_lod_bias": float(np.asarray(GL.glGetFloatv(GL.GL_MAX_TEXTURE_LOD_BIAS)).ravel()[0]),
            "max_texture_size": int(np.asarray(GL.glGetIntegerv(GL.GL_MAX_TEXTURE_SIZE)).ravel()[0]),
            "max_renderbuffer_size": int(np.asarray(GL.glGetIntegerv(GL.GL_MAX_RENDERBUFFER_SIZE)).ravel()[0]),
            "max_viewport_dims": tuple(int(v) for v in np.asarray(
                GL.glGetIntegerv(GL.GL_MAX_VIEWPORT_DIMS)).ravel()[:2]),
        }
        SHARED["limits"] = limits
        return limits


def check_texture(mesh: Mesh, limits: dict[str, Any]) -> None:
    """Refuse textures GL cannot sample as the oracle defines them (ValueError)."""
    tex = mesh.material.texture
    if tex is None:
        return
    where = f"mesh {mesh.name!r}, texture {tex.name!r}"
    if tex.min_filter not in GL_MIN_FILTERS:
        raise ValueError(f"{where}: min_filter {tex.min_filter!r} is not an OpenGL filter "
                         f"(the pyrender adapter supports {', '.join(GL_MIN_FILTERS)})")
    if tex.mag_filter not in GL_MAG_FILTERS:
        raise ValueError(f"{where}: mag_filter {tex.mag_filter!r} is not an OpenGL filter "
                         f"(the pyrender adapter supports {', '.join(GL_MAG_FILTERS)})")
    if tex.min_filter == "anisotropic" and not limits["anisotropic"]:
        raise ValueError(f"{where}: anisotropic filtering needs "
                         f"{' or '.join(ANISOTROPY_EXTENSIONS)}, which this GL lacks")
    if abs(tex.lod_bias) > limits["max_lod_bias"]:
        raise ValueError(f"{where}: lod_bias {tex.lod_bias:g} is beyond this GL's "
                         f"MAX_TEXTURE_LOD_BIAS {limits['max_lod_bias']:g} (GL would clamp it)")


def check_sizes(scene: Scene, grid: int, samples: int, plan: dict[str, Any] | None,
                limits: dict[str, Any]) -> None:
    """Refuse (ValueError, naming the scene field and the GL limit) a scene whose targets or
    textures this GL cannot allocate, before anything is allocated.

    GL 4.6 raises INVALID_VALUE for a renderbuffer beyond GL_MAX_RENDERBUFFER_SIZE
    (9.2.4) and a texture beyond GL_MAX_TEXTURE_SIZE (8.5, multisample ones included,
    8.8), and silently clamps a viewport to GL_MAX_VIEWPORT_DIMS (13.6.1), which would
    draw into part of the image only. Checked: the forward framebuffer ``width x height``
    times the ssaa grid ``K`` (ssaaK renders ``W K x H K``; single-sample color, eye depth and
    depth are renderbuffers, ``msaa4``'s eye depth and depth multisample textures), the
    shadow texture and its depth renderbuffer (``max shadow.size`` wide, the sum of the
    shadowed lights' ``shadow.size`` tall, see ``shadow_pass.shadow_plan``) and each map's
    viewport (``shadow.size`` square), and every uploaded image (``Material.texture`` level
    0, the AO, normal, bump and environment maps; a cube map's six faces stacked as 6 N rows).
    """
    vw, vh = limits["max_viewport_dims"]
    rb, tx = limits["max_renderbuffer_size"], limits["max_texture_size"]
    w, h = scene.width * grid, scene.height * grid
    lim_w, lim_h = min(rb, vw), min(rb, vh)
    names = f"GL_MAX_RENDERBUFFER_SIZE {rb}, GL_MAX_VIEWPORT_DIMS {vw}x{vh}"
    if samples > 1:
        lim_w, lim_h = min(lim_w, tx), min(lim_h, tx)
        names += f", GL_MAX_TEXTURE_SIZE {tx} (multisample depth textures)"
    if w > lim_w or h > lim_h:
        size = (f"width x height {scene.width}x{scene.height} x the {scene.samples} grid {grid} = {w}x{h}"
                if grid > 1 else f"width x height {w}x{h}")
        raise ValueError(f"scene {scene.name!r}: {size} is beyond this GL's framebuffer limit "
                         f"{lim_w}x{lim_h} ({names})")
    if plan is not None:
        _check_shadow_sizes(scene, plan, vw, vh, min(tx, rb), tx, rb)
    for mesh in scene.meshes:
        m = mesh.material
        images = [("texture", m.texture.image if m.texture is not None else None)]
        images += [(k, getattr(m, k).image if getattr(m, k) is not None else None)
                   for k in ("ao", "normal_map", "bump")]
        if m.environment is not None:
            img = m.environment.image
            images.append(("environment", img.reshape(-1, *img.shape[2:]) if m.environment.kind == "cube"
                           else img))
        for field_name, img in images:
            if img is not None and max(img.shape[0], img.shape[1]) > tx:
                raise ValueError(f"mesh {mesh.name!r}: material.{field_name} is {img.shape[1]}x{img.shape[0]} "
                                 f"texels (as uploaded), beyond this GL's GL_MAX_TEXTURE_SIZE {tx}")


def _check_shadow_sizes(scene: Scene, plan: dict[str, Any], vw: int, vh: int, lim: int,
                        tx: int, rb: int) -> None:
    """The shadow part of :func:`check_sizes`: each map's viewport and the shared texture."""
    for slot in plan["slots"]:
        if slot["size"] > min(vw, vh):
            raise ValueError(f"scene {scene.name!r}: light {slot['light']}: shadow.size {slot['size']} is "
                             f"beyond this GL's GL_MAX_VIEWPORT_DIMS {vw}x{vh}")
    if plan["width"] > lim or plan["height"] > lim:
        sizes = " + ".join(str(s["size"]) for s in plan["slots"])
        raise ValueError(f"scene {scene.name!r}: the shadow maps (shadow.size {sizes}, one band of rows "
                         f"each) need a {plan['width']}x{plan['height']} texture, beyond this GL's limit "
                         f"{lim} (GL_MAX_TEXTURE_SIZE {tx}, GL_MAX_RENDERBUFFER_SIZE {rb})")
