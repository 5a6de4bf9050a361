"""Deliberately faulty candidate renderers for the runner's isolation tests.

Loaded by spec ``candidates:Name`` in the runner's worker processes (pytest puts this
folder on sys.path, and spawned workers inherit it).
"""

import os
import time

import numpy as np

from conformance.renderers.base import Renderer
from oracle.pipeline import render
from oracle.scene import Frame

ALL = frozenset({"coverage", "depth", "perspective", "unlit", "vertex_color", "blinn_phong", "phong_shading"})


class Good(Renderer):
    name = "good"
    capabilities = ALL

    def render(self, scene):
        return render(scene)


class Raises(Good):
    name = "raises"

    def render(self, scene):
        raise RuntimeError("candidate bug: division by zero in the rasterizer")


class Hangs(Good):
    name = "hangs"

    def render(self, scene):
        time.sleep(3600)


class CrashesOnCube(Good):
    name = "crashes"

    def render(self, scene):
        if scene.name == "cube_depth":
            os._exit(3)
        return render(scene)


class HangsOnCube(Good):
    name = "hangs_on_cube"

    def render(self, scene):
        if scene.name == "cube_depth":
            time.sleep(3600)
        return render(scene)


class WrongShape(Good):
    name = "wrong_shape"

    def render(self, scene):
        return Frame(color=np.zeros((scene.height, scene.width + 1, 3), np.float32))


class WrongDtype(Good):
    name = "wrong_dtype"

    def render(self, scene):
        return Frame(color=np.zeros((scene.height, scene.width, 3), np.float64))


class NaNs(Good):
    name = "nans"

    def render(self, scene):
        c = np.zeros((scene.height, scene.width, 3), np.float32)
        c[0, 0, 0] = np.nan
        return Frame(color=c)


class NotAFrame(Good):
    name = "not_a_frame"

    def render(self, scene):
        return "an image, honest"


class ShiftedPixelCenter(Good):
    """A classic bug: samples at pixel corners instead of centers (one pixel off)."""

    name = "shifted"

    def render(self, scene):
        f = render(scene)
        return Frame(color=np.roll(f.color, 1, axis=1), depth=np.roll(f.depth, 1, axis=1),
                     aovs={"mask": np.roll(f.aovs["mask"], 1, axis=1)})


class WrongOnTriangle(ShiftedPixelCenter):
    """One pixel off on triangle_coverage, every time; right on every other scene."""

    name = "wrong_on_triangle"

    def render(self, scene):
        return super().render(scene) if scene.name == "triangle_coverage" else render(scene)


class NoDepth(Good):
    name = "nodepth"
    capabilities = frozenset({"coverage", "unlit", "perspective"})


class Unavailable(Good):
    name = "unavailable"

    def availability(self):
        return False, "needs libfoo: apt-get install libfoo1"


class Segfaults(Good):
    name = "segfaults"

    def render(self, scene):
        import ctypes

        ctypes.string_at(0)  # reads address 0: SIGSEGV


class LeaksMemory(Good):
    name = "leaks"

    def render(self, scene):
        hoard = []
        while True:  # until the worker's memory cap stops it
            hoard.append(np.ones(2**27, dtype=np.uint8))


class HugeImage(Good):
    name = "huge"

    def render(self, scene):
        return Frame(color=np.zeros((scene.height * 40, scene.width * 40, 3), np.float32))


class NegativeColors(Good):
    name = "negative"

    def render(self, scene):
        f = render(scene)
        f.color[0, 0] = -0.5
        return f


class Slow(Good):
    """Correct but slow: for interrupting runs."""

    name = "slow"

    def render(self, scene):
        time.sleep(0.6)
        return render(scene)
