"""The memory and time limits of a render, applied to work the judge does itself.

Loading scenes and rendering a live reference run in the judge's own process. Under
:func:`limited` they get the same budget as a render in a worker: at most
:data:`conformance.runner.worker.MEMORY_LIMIT` more bytes of address space (``RLIMIT_AS``,
soft limit, restored afterwards: NumPy's allocations then fail with MemoryError instead
of the machine running out) and the render timeout (``SIGALRM``; in the main thread only,
elsewhere the memory cap alone applies). Either one raises :class:`LimitExceeded` with a
message naming what was being done and the limit.
"""

from __future__ import annotations

import contextlib
import math
import os
import signal
import threading
from collections.abc import Iterator


class LimitExceeded(RuntimeError):
    """Work in the judge went past the memory or time limit of a render."""


# RLIMIT_AS is per process: blocks in several threads share one cap, set by the first to
# enter and restored by the last to leave (else one thread's restore would undo another's).
_LOCK = threading.Lock()
_DEPTH = 0
_SAVED: tuple[int, int] | None = None


def _enter_memory(memory: int) -> None:
    global _DEPTH, _SAVED
    with _LOCK:
        _DEPTH += 1
        if _DEPTH > 1:
            return
        try:
            import resource

            soft, hard = resource.getrlimit(resource.RLIMIT_AS)
            new = _vm_size() + memory
            if hard != resource.RLIM_INFINITY:
                new = min(new, hard)
            if soft == resource.RLIM_INFINITY or new < soft:
                resource.setrlimit(resource.RLIMIT_AS, (new, hard))
                _SAVED = (soft, hard)
        except (ImportError, ValueError, OSError):
            pass


def _leave_memory() -> None:
    global _DEPTH, _SAVED
    with _LOCK:
        _DEPTH -= 1
        if _DEPTH == 0 and _SAVED is not None:
            try:
                import resource

                resource.setrlimit(resource.RLIMIT_AS, _SAVED)
            except (ValueError, OSError):
                pass
            _SAVED = None


def _vm_size() -> int:
    """This process's current address-space size in bytes (/proc/self/statm), or 0."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[0]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        return 0


@contextlib.contextmanager
def limited(what: str, timeout: float | None, memory: int | None = None) -> Iterator[None]:
    """Run the block with ``memory`` more bytes of address space at most (default: a
    worker's limit) and ``timeout`` seconds (None or inf: no timer). ``what`` names the
    work in the message ("loading the scenes", "the reference render of cube_depth")."""
    from conformance.runner.worker import MEMORY_LIMIT

    memory = MEMORY_LIMIT if memory is None else memory
    timer = (timeout is not None and math.isfinite(timeout) and timeout > 0
             and threading.current_thread() is threading.main_thread() and hasattr(signal, "setitimer"))
    prev = None
    if timer:
        def _alarm(signum, frame):
            raise LimitExceeded(f"{what} took longer than {timeout:g} s (the render timeout, --timeout)")

        prev = signal.signal(signal.SIGALRM, _alarm)
        signal.setitimer(signal.ITIMER_REAL, timeout)
    _enter_memory(memory)
    try:
        yield
    except MemoryError:
        raise LimitExceeded(f"{what} needs more than {memory / 2**30:g} GiB of memory (the worker memory "
                            "limit, GFX_ORACLE_WORKER_MEMORY_GB)") from None
    finally:
        if timer:
            signal.setitimer(signal.ITIMER_REAL, 0)
            signal.signal(signal.SIGALRM, prev)
        _leave_memory()
