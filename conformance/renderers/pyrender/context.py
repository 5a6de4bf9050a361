"""The process's one pyrender ``OffscreenRenderer`` (one EGL context), shared by every adapter.

Two ``OffscreenRenderer`` objects alive at once break each other in pyrender 0.1.45
(``delete()`` terminates the shared EGL display), so the process holds exactly one,
created on first use and resized as asked. Its ``_renderer`` is replaced by
:class:`~conformance.renderers.pyrender.gl_renderer.OracleGLRenderer`, which is imported
here on first use only (importing this module does not import pyrender or OpenGL).
"""

from __future__ import annotations

import atexit
import os
import threading
from typing import Any

from conformance.renderers.base import RendererUnavailable

#: Guards the context: one render, query or deletion at a time.
LOCK = threading.RLock()
#: ``"osr"``: the OffscreenRenderer, ``"pid"``: its owning process, ``"limits"``: the
#: context's cached limits (:func:`conformance.renderers.pyrender.limits.gl_texture_limits`).
SHARED: dict[str, Any] = {}
#: Renderers inherited from a parent process: kept (their ``__del__`` would terminate the
#: parent's EGL display), never used or deleted.
INHERITED: list[Any] = []


def import_pyrender():
    """Import pyrender on EGL (a headless context through Mesa's EGL and llvmpipe)."""
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    import pyrender

    return pyrender


def gl():
    """PyOpenGL's ``OpenGL.GL`` (imported on first use)."""
    from OpenGL import GL

    return GL


def shared_offscreen(width: int, height: int):
    """The process's single OffscreenRenderer, created on first use, resized as asked.

    A process forked after the context was made cannot render: llvmpipe's rasterizer
    threads stay in the parent, and a new context in the child hangs in glReadPixels
    (measured). That raises RendererUnavailable instead; the inherited renderer is kept
    (its ``__del__`` would terminate the parent's EGL display) and never used.
    """
    with LOCK:
        osr = SHARED.get("osr")
        if INHERITED or (osr is not None and SHARED.get("pid") != os.getpid()):
            if osr is not None:
                INHERITED.append(osr)
                SHARED.clear()
            raise RendererUnavailable(
                "pyrender: this process was forked after its parent created the OpenGL "
                "context, and Mesa's llvmpipe does not survive fork (rendering would hang); "
                "start workers with multiprocessing's 'spawn' method, or create the "
                "renderer only after forking")
        if osr is None:
            pyrender = import_pyrender()
            from conformance.renderers.pyrender.gl_renderer import OracleGLRenderer

            osr = pyrender.OffscreenRenderer(width, height)
            osr._renderer = OracleGLRenderer(width, height)
            SHARED.update(osr=osr, pid=os.getpid())
        osr.viewport_width, osr.viewport_height = width, height
        return osr


def delete_shared() -> None:
    """Delete this process's OffscreenRenderer and forget the context's limits."""
    with LOCK:
        SHARED.pop("limits", None)
        osr = SHARED.pop("osr", None)
        pid = SHARED.pop("pid", None)
        if osr is not None and pid == os.getpid():
            osr.delete()


atexit.register(delete_shared)
