"""Timing renders: every job of one renderer in its own worker process, one at a time."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from conformance.sweep.common import MIN_REPEATS, Job, stats


def measure_renderer(spec: str, jobs: list[Job], repeats: int = MIN_REPEATS, timeout: float = 600.0,
                     log: Callable[[str], None] | None = None) -> tuple[dict, list[tuple[Job, dict, Any]]]:
    """Time every job on one renderer in its own worker process, one render at a time.

    Returns the worker's ``{available, reason, info, capabilities}`` and, per job,
    ``(job, record, frame-or-None)`` where the record holds the time statistics or a
    ``status`` of ``skipped`` / ``error`` with the reason.
    """
    from conformance.runner import Worker

    w = Worker(spec)
    w.start()
    meta = {"name": w.name, "available": w.available, "reason": w.reason, "info": w.info,
            "capabilities": w.capabilities}
    out: list[tuple[Job, dict, Any]] = []
    try:
        for job in jobs:
            if not w.available:
                out.append((job, {"status": "skipped", "message": f"unavailable: {w.reason}"}, None))
                continue
            # the oracle adapter under-declares (it renders every ladder); others must claim the knob
            if spec != "oracle" and job.needs and job.needs not in w.capabilities:
                out.append((job, {"status": "skipped", "message": f"renderer lacks: {job.needs}"}, None))
                continue
            times: list[float] = []
            frame = None
            rec: dict[str, Any] = {}
            for i in range(repeats + 1):  # run 0 is the warm-up
                kind, payload, dt = w.render(job.scene, timeout)
                if kind != "frame":
                    first = str(payload).strip().splitlines()
                    rec = {"status": "skipped" if i == 0 else "error", "message": first[0] if first else kind}
                    break
                if i == 0:
                    frame = payload
                else:
                    times.append(dt)
            if times and len(times) == repeats:
                rec = {"status": "ok", **stats(times)}
            out.append((job, rec, frame))
            if log:
                t = f"{rec['time_median_s'] * 1e3:9.2f} ms" if rec.get("status") == "ok" else rec.get("message", "")
                log(f"  {spec:<9} {job.family:<22} {job.series:<28} {job.setting:<24} {t}")
    finally:
        w.stop()
    return meta, out
