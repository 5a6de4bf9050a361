"""Shared test configuration. ``require`` lives in ``tests/strict.py`` (import it from there)."""

from hypothesis import settings
from strict import STRICT, require  # noqa: F401 - re-exported for older imports

# Property tests draw the same examples on every run ("repeatable", derandomized), so a
# verdict of `make test` never depends on a run's luck; `pytest --hypothesis-profile=explore`
# draws fresh random examples, five times as many, to look for new counterexamples.
settings.register_profile("repeatable", derandomize=True)
settings.register_profile("explore", max_examples=500)


def pytest_configure(config):
    if not config.getoption("hypothesis_profile", None):
        settings.load_profile("repeatable")
