"""The run's progress line."""

from __future__ import annotations

import sys
import threading
import time

from conformance.runner.record import Result


class Progress:
    """A progress bar with ETA on a terminal; plain log lines otherwise."""

    def __init__(self, total: int, stream=None) -> None:
        self.total, self.done, self.t0 = total, 0, time.monotonic()
        self.stream = stream or sys.stderr
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self.lock = threading.Lock()

    def step(self, r: Result) -> None:
        with self.lock:
            self.done += 1
            el = time.monotonic() - self.t0
            eta = el / self.done * (self.total - self.done)
            if self.tty:
                w = 30
                k = int(w * self.done / max(self.total, 1))
                self.stream.write(f"\r[{'#' * k}{'.' * (w - k)}] {self.done}/{self.total} "
                                  f"ETA {eta:4.0f}s  {r.scene} x {r.renderer}: {r.verdict}\x1b[K")
                if self.done == self.total:
                    self.stream.write("\n")
            else:
                t = f"{r.time_s:.2f} s" if r.time_s is not None else "-"
                self.stream.write(f"[{self.done}/{self.total}] {r.scene} x {r.renderer}: "
                                  f"{r.verdict} ({t}) ETA {eta:.0f}s\n")
            self.stream.flush()
