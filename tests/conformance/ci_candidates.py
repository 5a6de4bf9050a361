"""Candidates for the CI workflow tests (expectations, retries, compare, shards).

Loaded by spec ``ci_candidates:Name`` in the runner's worker processes (the tests put
this folder on the path).
"""

import os
import time

import numpy as np

from conformance.renderers.base import Renderer
from oracle.pipeline import render
from oracle.scene import Frame

ALL = frozenset({"coverage", "depth", "perspective", "orthographic", "unlit", "vertex_color", "blinn_phong", "top_left_rule",
                 "phong_shading"})


def _shifted(f: Frame) -> Frame:
    """One pixel to the right: fails coverage_diff_px on any scene with an edge."""
    return Frame(color=np.roll(f.color, 1, axis=1), depth=np.roll(f.depth, 1, axis=1),
                 aovs={"mask": np.roll(f.aovs["mask"], 1, axis=1)})


class Toggle(Renderer):
    """Correct, except on the scenes named in $CI_CANDIDATE_BREAK (comma-separated),
    which it draws one pixel off: a regression to inject between two runs."""

    name = "toggle"
    capabilities = ALL

    def info(self):
        return {"broken scenes": os.environ.get("CI_CANDIDATE_BREAK", "")}

    def render(self, scene):
        f = render(scene)
        broken = os.environ.get("CI_CANDIDATE_BREAK", "").split(",")
        return _shifted(f) if scene.name in broken else f


class FlakyOnce(Toggle):
    """Wrong on the first render of each scene in this process, right afterwards."""

    name = "flaky"
    seen: set = set()

    def render(self, scene):
        f = render(scene)
        if scene.name not in self.seen:
            self.seen.add(scene.name)
            return _shifted(f)
        return f


class AlwaysWrong(Toggle):
    name = "always_wrong"

    def render(self, scene):
        return _shifted(render(scene))


class Slow(Toggle):
    """Correct, 1.5 s per frame: for interrupting runs."""

    name = "slow"

    def render(self, scene):
        time.sleep(1.5)
        return render(scene)
