"""The camera as a Mitsuba sensor, and the moves that aim its rays at a sample position.

One ray per pixel through a chosen point (the pixel center for point sampling, each
sample position of ``oracle.raster.sample_offsets`` in turn for msaaN and ssaaK):
sampler ``stratified`` with one sample and no jitter, a ``box`` reconstruction filter,
and the principal point (perspective) or the camera (orthographic) shifted by the
sample's offset from the center. ``perspective`` with ``fov_axis='y'`` and ``to_world =
look_at(eye, target, up)`` is the GL / oracle camera; near and far clip planar, as GL.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from oracle.scene import Scene


def camera_axes(scene: Scene) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unit right, up and forward vectors of the camera (``look_at``'s frame)."""
    cam = scene.camera
    fwd = cam.target - cam.eye
    fwd = fwd / np.linalg.norm(fwd)
    right = np.cross(fwd, cam.up)
    right /= np.linalg.norm(right)
    return right, np.cross(right, fwd), fwd


def sensor_placement(mi: Any, scene: Scene, offset: np.ndarray) -> dict[str, Any]:
    """The sensor parameters that send each pixel's ray through ``offset`` (px, y up, from the
    pixel's bottom-left corner) instead of its center, ``(dx, dy) = offset - 1/2``, by the names
    both the plugin and ``mi.traverse`` use. Perspective: ``to_world = look_at(eye, target, up)``
    and the principal point shifted by ``(dx / W, -dy / H)`` film widths and heights (Mitsuba's
    film y runs down). Orthographic (Mitsuba's sensor sees x in [-1, 1], y in [-1/aspect,
    1/aspect]): ``to_world = T(px (dx right + dy up)) look_at scale(s, s, 1)``, ``s = ortho_height
    aspect / 2``, ``px = ortho_height / H`` the world size of a (square) pixel."""
    cam = scene.camera
    dx, dy = float(offset[0]) - 0.5, float(offset[1]) - 0.5
    look = mi.ScalarTransform4f.look_at(origin=cam.eye.tolist(), target=cam.target.tolist(), up=cam.up.tolist())
    if cam.kind == "perspective":
        return {"to_world": look, "principal_point_offset_x": dx / scene.width,
                "principal_point_offset_y": -dy / scene.height}
    s = cam.ortho_height * scene.aspect / 2.0
    right, upv, _ = camera_axes(scene)
    px = cam.ortho_height / scene.height
    shift = mi.ScalarTransform4f.translate((px * (dx * right + dy * upv)).tolist())
    return {"to_world": shift @ look @ mi.ScalarTransform4f.scale([s, s, 1.0])}


def center_shift(scene: Scene, offset: np.ndarray) -> np.ndarray:
    """The sample's offset from the pixel center in the camera's right / up plane: at unit
    distance (perspective, the plane the MSAA integrator's center ray is built on) or in world
    units (orthographic), ``px ((x - 1/2) right + (y - 1/2) up)`` with ``px`` one square pixel."""
    right, upv, _ = camera_axes(scene)
    cam = scene.camera
    px = (2.0 * math.tan(cam.fov_y / 2.0) if cam.kind == "perspective" else cam.ortho_height) / scene.height
    return px * ((offset[0] - 0.5) * right + (offset[1] - 0.5) * upv)


def sensor_props(mi: Any, scene: Scene, offset: np.ndarray | None = None) -> dict[str, Any]:
    """The camera, its rays through ``offset`` (px, y up, from each pixel's bottom-left corner;
    default the center) instead of the pixel center (:func:`sensor_placement`)."""
    cam = scene.camera
    film = {"type": "hdrfilm", "width": int(scene.width), "height": int(scene.height),
            "rfilter": {"type": "box"}, "pixel_format": "rgba"}
    sampler = {"type": "stratified", "sample_count": 1, "jitter": False}
    sensor: dict[str, Any] = {"near_clip": float(cam.near), "far_clip": float(cam.far),
                              "film": film, "sampler": sampler,
                              **sensor_placement(mi, scene, np.array([0.5, 0.5]) if offset is None else offset)}
    if cam.kind == "perspective":
        sensor.update(type="perspective", fov_axis="y", fov=math.degrees(cam.fov_y))
    else:
        sensor.update(type="orthographic")
    return sensor
