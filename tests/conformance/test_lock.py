"""requirements.lock pins every dependency pyproject.toml names, with hashes, at versions
the specifiers accept (what `make setup` installs with --require-hashes --no-deps)."""

import re
from pathlib import Path

import tomllib
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

ROOT = Path(__file__).resolve().parents[2]


def _pins() -> dict[str, tuple[str, int]]:
    text = (ROOT / "requirements.lock").read_text()
    pins = {}
    for block in re.split(r"\n(?=[A-Za-z0-9])", text):
        m = re.match(r"([A-Za-z0-9_.\-]+)==([^\s\\;]+)", block)
        if m:
            pins[canonicalize_name(m.group(1))] = (m.group(2), block.count("--hash=sha256:"))
    return pins


def test_every_dependency_is_locked_with_hashes_at_an_accepted_version():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    reqs = [*project["dependencies"], *(r for extra in project["optional-dependencies"].values() for r in extra)]
    pins = _pins()
    assert pins, "requirements.lock has no pins"
    missing, wrong = [], []
    for text in reqs:
        req = Requirement(text)
        name = canonicalize_name(req.name)
        if name == "gfx-oracle" or (req.marker is not None and not req.marker.evaluate()):
            continue
        if name not in pins:
            missing.append(name)
        elif not req.specifier.contains(pins[name][0], prereleases=True):
            wrong.append(f"{name}=={pins[name][0]} (pyproject: {req.specifier})")
    assert not missing and not wrong, f"run `make lock`: not locked {missing}, outside pyproject's range {wrong}"
    assert all(n >= 1 for _, n in pins.values()), "every pin needs its sha256 hashes (--generate-hashes)"
