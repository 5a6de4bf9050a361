"""pytest plugin: the conformance suite as test items in any project's pytest run.

    pytest --gfx-renderer=SPEC [--gfx-renderer=SPEC2 ...] [--gfx-scene=NAME|GLOB|FILE.toml ...]
           [--gfx-out=DIR] [--gfx-timeout=SECONDS] [--gfx-expectations=FILE] [--gfx-retries=N]

Each selected scene becomes one item per renderer, ``gfx-oracle::test_<scene>[<SPEC>]``,
run through the same isolation and judging as ``conformance run``
(:class:`conformance.runner.Worker` and :func:`conformance.runner.run_pair`), with the
verdicts of :class:`conformance.runner.record.Verdict`: ``pass`` and ``flake`` pass;
``fail``, ``error``, ``crash``, ``timeout`` and ``unexpected-pass`` fail with the
verdict's message; ``expected-fail`` (listed in the built-in expectations or a
``--gfx-expectations`` file) is xfail with the reason; ``n/a`` is skipped; ``unavailable``
is skipped with the reason (it fails under ``CONFORMANCE_STRICT=1``). A renderer spec
that does not resolve (import error, no such class) fails every item of it. At
the end of the session ``DIR/results.jsonl``, ``DIR/run.json`` and the HTML report
``DIR/index.html`` are written, as ``conformance run --out DIR`` does. DIR defaults to
``reports/pytest`` under the directory pytest was started in.

Without ``--gfx-renderer`` the plugin adds nothing and changes nothing. It is installed as
the ``pytest11`` entry point ``gfx_oracle`` (so ``-p no:gfx_oracle`` disables it and
``-p gfx_oracle`` loads it when plugin autoloading is off); in a source checkout that is
not installed, load it with ``-p conformance.pytest_plugin``.

pytest-xdist: every process runs its own renderer workers and appends its results to
``DIR/.partial/<worker id>.results.jsonl``; the controller (or the single process without
xdist) merges them into ``results.jsonl`` in scene x renderer order and builds the report
once everything has finished.
"""

from __future__ import annotations

import json
import os
import shutil
import sys
import time

import pytest

ENTRY_POINT_NAME = "gfx_oracle"  # [project.entry-points.pytest11] in pyproject.toml
STRICT_ENV = "CONFORMANCE_STRICT"
PARTIAL = ".partial"


def pytest_plugin_registered(plugin, plugin_name, manager) -> None:
    """Loaded by ``-p conformance.pytest_plugin`` while the entry point is installed too:
    block the entry point's name, or pytest would register this module twice and stop
    with "Plugin already registered under a different name"."""
    if plugin is sys.modules[__name__] and plugin_name != ENTRY_POINT_NAME:
        manager.set_blocked(ENTRY_POINT_NAME)


def pytest_addoption(parser: pytest.Parser) -> None:
    g = parser.getgroup("gfx-oracle", "gfx-oracle conformance suite")
    g.addoption("--gfx-renderer", action="append", default=[], metavar="SPEC",
                help="run the conformance scenes with this renderer (repeatable): oracle, an installed "
                     "entry-point name, package.module:Class, or cmd:<command line>")
    g.addoption("--gfx-scene", action="append", default=[], metavar="NAME|GLOB|FILE.toml",
                help="scenes to run (repeatable); default: every canonical scene")
    g.addoption("--gfx-out", default=None, metavar="DIR",
                help="where results.jsonl and the report go (default: reports/pytest)")
    g.addoption("--gfx-timeout", type=float, default=None, metavar="SECONDS",
                help="per-render timeout (default: the runner's, 120 s)")
    g.addoption("--gfx-expectations", action="append", default=[], metavar="FILE",
                help="expectations TOML of known failures (repeatable); listed failures are xfail")
    g.addoption("--gfx-retries", type=int, default=0, metavar="N",
                help="render a pair that fails unexpectedly up to N more times (a pass is a flake)")


def pytest_configure(config: pytest.Config) -> None:
    specs = config.getoption("gfx_renderer")
    if not specs:
        return
    config.pluginmanager.register(GfxSession(config, specs), "gfx-oracle-session")


class GfxFailure(Exception):
    """A pair's verdict was fail or error (reported without a traceback)."""


class GfxSuite(pytest.Collector):
    """The collector holding the conformance items."""

    def __init__(self, *, gfx: GfxSession, **kw) -> None:
        super().__init__(**kw)
        self.gfx = gfx

    def collect(self):
        return [GfxItem.from_parent(self, name=f"test_{sf.name}[{spec}]", sf=sf, spec=spec, gfx=self.gfx)
                for sf in self.gfx.scenes for spec in self.gfx.specs]


class GfxItem(pytest.Item):
    """One (scene, renderer) pair."""

    def __init__(self, *, sf, spec: str, gfx: GfxSession, **kw) -> None:
        super().__init__(**kw)
        self.sf, self.spec, self.gfx = sf, spec, gfx
        self.keywords[sf.name] = True

    def runtest(self) -> None:
        self.gfx.run_item(self)

    def repr_failure(self, excinfo, style=None):
        if isinstance(excinfo.value, GfxFailure):
            return str(excinfo.value)
        return super().repr_failure(excinfo, style=style)

    def reportinfo(self):
        return self.sf.path, None, f"gfx-oracle {self.sf.name} x {self.spec}"


class GfxSession:
    """The plugin's state for one pytest process (the controller or one xdist worker)."""

    def __init__(self, config: pytest.Config, specs: list[str]) -> None:
        from conformance import runner
        from conformance.renderers import RendererSpecError, resolve
        from conformance.renderers.command import TIMEOUT_ENV
        from conformance.scene import SceneError, select_scenes

        self.config = config
        self.specs = list(dict.fromkeys(specs))
        for s in self.specs:
            try:
                resolve(s)
            except RendererSpecError as e:
                raise pytest.UsageError(f"--gfx-renderer: {e}") from None
        try:
            self.scenes = select_scenes(config.getoption("gfx_scene") or None)
        except SceneError as e:
            raise pytest.UsageError(f"--gfx-scene: {e}") from None
        from conformance.ci.expectations import Expectations, ExpectationsError

        try:
            self.expectations = Expectations.load(config.getoption("gfx_expectations"), self.specs)
        except ExpectationsError as e:
            raise pytest.UsageError(f"--gfx-expectations: {e}") from None
        self.retries = config.getoption("gfx_retries") or 0
        if not 0 <= self.retries <= 100:
            raise pytest.UsageError(f"--gfx-retries must be in 0..100, got {self.retries}")
        self.timeout = config.getoption("gfx_timeout") or runner.DEFAULT_TIMEOUT_S
        if not self.timeout > 0:
            raise pytest.UsageError(f"--gfx-timeout must be > 0 seconds, got {self.timeout}")
        # a command candidate's own timeout: just past the runner's, so the runner acts first
        os.environ.setdefault(TIMEOUT_ENV, f"{self.timeout + 5:g}")
        out = config.getoption("gfx_out") or "reports/pytest"
        self.out = (config.invocation_params.dir / out).resolve()
        workerinput = getattr(config, "workerinput", None)
        self.is_controller = workerinput is None
        self.worker_id = workerinput["workerid"] if workerinput else "main"
        self.partial = self.out / PARTIAL
        self.t_start = time.monotonic()
        self.workers: dict = {}
        self.infos: dict[str, dict] = {}
        self.refs: dict = {}
        self.results: list = []
        self.summary = ""
        if self.is_controller:  # runs before any xdist worker starts
            self.out.mkdir(parents=True, exist_ok=True)
            shutil.rmtree(self.partial, ignore_errors=True)
            (self.out / "results.jsonl").unlink(missing_ok=True)
        self.partial.mkdir(parents=True, exist_ok=True)

    # ------------------------------------------------------------------ collection
    @pytest.hookimpl(tryfirst=True)  # before -k / -m deselection
    def pytest_collection_modifyitems(self, session: pytest.Session, config, items: list) -> None:
        suite = GfxSuite.from_parent(session, name="gfx-oracle", nodeid="gfx-oracle", gfx=self)
        items.extend(session.genitems(suite))

    # ------------------------------------------------------------------ running
    def _worker(self, spec: str):
        from conformance.runner import loop

        w = self.workers.get(spec)
        if w is None:
            w = self.workers[spec] = loop.start_worker(spec, self.out)
            if w.conventions_error:  # a bad declaration is a usage error, as for conformance run
                pytest.exit(f"gfx-oracle: {w.conventions_error}", returncode=2)
            self.infos[spec] = loop.worker_info(w)
            (self.partial / f"{self.worker_id}.renderers.json").write_text(json.dumps(self.infos, indent=1))
        return w

    def _reference(self, sf):
        from conformance import runner

        if sf.name not in self.refs:
            self.refs[sf.name] = runner.reference(sf)
        return self.refs[sf.name]

    def run_item(self, item: GfxItem) -> None:
        from conformance import runner

        w = self._worker(item.spec)
        why = runner.loop.spec_error(item.spec, w)
        if why:  # a spec that does not resolve fails its items (never skipped as unavailable)
            raise GfxFailure(f"renderer spec {item.spec!r} does not resolve: {why}")
        r = runner.run_pair(w, item.spec, item.sf, self.out, self.timeout, ref=self._reference(item.sf),
                            retries=self.retries, expectations=self.expectations)
        with (self.partial / f"{self.worker_id}.results.jsonl").open("a") as f:
            f.write(r.to_json() + "\n")
        item.user_properties.append(("verdict", r.verdict))
        # plain floats: xdist sends user_properties to the controller (execnet: no NumPy types)
        item.user_properties.extend((f"metric.{k}", float(v)) for k, v in r.metrics.items()
                                    if isinstance(v, (int, float)))
        if r.verdict in ("pass", "flake"):
            return
        head = f"{r.verdict}: {r.scene} x {r.renderer}"
        if r.verdict == "n/a":
            pytest.skip(f"{head}: {r.message}")
        if r.verdict == "expected-fail":
            pytest.xfail(f"{head} ({r.judged}): {r.expectation}")
        if r.verdict == "unavailable" and os.environ.get(STRICT_ENV, "") in ("", "0"):
            pytest.skip(f"{head}: {r.message}")
        metrics = ", ".join(f"{k} = {v:.6g}" for k, v in r.metrics.items() if isinstance(v, (int, float)))
        raise GfxFailure(f"{head}\n{r.message}" + (f"\nmetrics: {metrics}" if metrics else ""))

    # ------------------------------------------------------------------ the end
    def pytest_sessionfinish(self, session: pytest.Session, exitstatus) -> None:
        for w in self.workers.values():
            w.stop()
        self.workers.clear()
        if self.is_controller:
            self._merge()

    def _merge(self) -> None:
        from conformance import report, runner

        results, infos = [], {}
        for p in sorted(self.partial.glob("*.results.jsonl")):
            results += [json.loads(line) for line in p.read_text().splitlines() if line.strip()]
        for p in sorted(self.partial.glob("*.renderers.json")):
            for spec, info in json.loads(p.read_text()).items():
                if spec not in infos or (info["available"] and not infos[spec]["available"]):
                    infos[spec] = info
        order = {(sf.name, spec): i for i, (sf, spec) in
                 enumerate((sf, spec) for sf in self.scenes for spec in self.specs)}
        results.sort(key=lambda r: order.get((r["scene"], r["renderer"]), len(order)))
        from conformance.runner import record

        run_id = record.new_run_id()
        record.ResultsFile(self.out / "results.jsonl", record.make_key(run_id)).rewrite(results)
        shutil.rmtree(self.partial, ignore_errors=True)
        self.results = results
        if not results:
            return
        refs = {r["scene"]: r.get("reference", "") for r in results}
        ran = [sf for sf in self.scenes if sf.name in refs]
        meta = {**runner.run_metadata(ran, refs, infos, time.monotonic() - self.t_start), "run_id": run_id,
                "complete": True,
                "config": runner.run_config(ran, self.specs, self.timeout, self.retries)}
        (self.out / "run.json").write_text(json.dumps(meta, indent=2, sort_keys=True) + "\n")
        try:
            where = str(report.build(self.out))
        except Exception as e:  # noqa: BLE001 - the results are written; say why the HTML is not
            where = f"not built ({type(e).__name__}: {e})"
        counts = {v: sum(1 for r in results if r["verdict"] == v) for v in runner.VERDICTS}
        self.summary = (", ".join(f"{k} {n}" for k, n in counts.items() if n)
                        + f"\nreport: {where}\nresults: {self.out / 'results.jsonl'}")

    def pytest_terminal_summary(self, terminalreporter) -> None:
        if self.is_controller and self.summary:
            terminalreporter.write_sep("-", "gfx-oracle conformance")
            terminalreporter.write_line(self.summary)
