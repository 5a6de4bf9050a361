"""Scene images drawn while the run is still going.

A scene's images (:func:`conformance.report.assets.scene_assets`) depend only on its
results and frame files, so once every renderer of the run has a result for a scene they
can be drawn, in a background thread of the judge, while the renderers work on later
scenes: the run loop waits on its renderers' processes most of the time. They go into a
staging folder with their key (:func:`conformance.report.job_key`), and
:func:`conformance.report.build` takes them from there as it takes unchanged scenes from
the previous build; a scene whose results changed after it was drawn (a key that no
longer matches) is simply drawn again by the build.
"""

from __future__ import annotations

import json
import queue
import shutil
import threading
from pathlib import Path

from conformance.runner.record import Result
from conformance.scene import SceneFile

#: The staging folder inside the output folder.
STAGED = ".report-staged"


class Prefetch:
    """Collects a run's results and draws each scene once all its renderers have one."""

    def __init__(self, out: Path, scenes: list[SceneFile], renderers: list[str]) -> None:
        self.out = Path(out)
        self.folder = self.out / STAGED
        shutil.rmtree(self.folder, ignore_errors=True)
        self.scenes = [sf.name for sf in scenes]
        self.topics = {sf.name: sf.topic for sf in scenes}
        self.renderers = list(renderers)
        from conformance import report

        # the slugs the whole run's scene list gives, as the build will name the folders
        self.slugs = {j["scene"]: j["slug"] for j in report.scene_jobs(self.out, self.folder, self.scenes, [], {}, {})}
        self.cells: dict[tuple[str, str], dict] = {}
        self.drawn = 0
        self._lock = threading.Lock()
        self._queue: queue.Queue[str | None] = queue.Queue()
        self._cancel = threading.Event()
        self._thread = threading.Thread(target=self._draw_all, name="report-prefetch", daemon=True)
        self._thread.start()

    def result(self, r: Result) -> None:
        """Record one result (any thread); a scene complete with it is queued for drawing."""
        cell = json.loads(json.dumps(r.to_dict(), sort_keys=True))  # as results.jsonl will hold it
        with self._lock:
            self.cells[(r.scene, r.renderer)] = cell
            done = all((r.scene, rn) in self.cells for rn in self.renderers)
        if done and r.scene in self.topics:
            self._queue.put(r.scene)

    def _draw_all(self) -> None:
        from conformance import report
        from conformance.report import assets

        while (scene := self._queue.get()) is not None:
            if self._cancel.is_set():
                continue
            with self._lock:
                cells = dict(self.cells)
            (job,) = report.scene_jobs(self.out, self.folder, [scene], self.renderers, cells, self.topics)
            job["slug"] = self.slugs[scene]
            job["img_dir"] = str(self.folder / job["slug"])
            try:
                key = report.job_key(job)
                report.remember_assets(Path(job["img_dir"]), key, assets.scene_assets(job))
                self.drawn += 1
            except Exception:  # noqa: BLE001 - the build draws what is not staged
                shutil.rmtree(job["img_dir"], ignore_errors=True)

    def close(self, cancel: bool = False) -> None:
        """Wait for the queued scenes to be drawn (``cancel``: drop them)."""
        if cancel:
            self._cancel.set()
        self._queue.put(None)
        self._thread.join()

    def discard(self) -> None:
        """Remove the staging folder (after the build took what it could)."""
        shutil.rmtree(self.folder, ignore_errors=True)
