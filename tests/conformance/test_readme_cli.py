"""The README's "Command line" synopsis and the CLI agree: every option the synopsis
names for a subcommand is one that subcommand's parser accepts, and every option a
parser accepts is named in the synopsis (``--help`` aside), so neither can drift."""

from __future__ import annotations

import argparse
import re
from pathlib import Path

from conformance.cli import parser

ROOT = Path(__file__).resolve().parents[2]


def _synopsis() -> dict[str, set[str]]:
    """Subcommand -> the options its README synopsis lines name."""
    text = (ROOT / "README.md").read_text()
    block = text.split("## Command line", 1)[1].split("```", 2)[1]
    out: dict[str, set[str]] = {}
    sub = None
    for line in block.splitlines():
        m = re.match(r"conformance (\w+)", line)
        if m:
            sub = m.group(1)
        if sub:
            # only the synopsis column: the description starts after a run of spaces
            syntax = re.split(r"\s{3,}(?=[a-z])", line.strip(), maxsplit=1)[0]
            out.setdefault(sub, set()).update(re.findall(r"--[a-z][a-z-]*", syntax))
    return out


def _parser_options() -> dict[str, set[str]]:
    subs = next(a for a in parser()._actions if isinstance(a, argparse._SubParsersAction))
    return {name: {o for a in sp._actions for o in a.option_strings if o.startswith("--") and o != "--help"}
            for name, sp in subs.choices.items()}


def test_readme_synopsis_lists_every_subcommand_and_option_of_the_cli():
    readme, cli = _synopsis(), _parser_options()
    assert set(readme) == set(cli)
    for name in cli:
        assert readme[name] == cli[name], (name, "README only:", readme[name] - cli[name],
                                           "CLI only:", cli[name] - readme[name])


def test_run_help_names_every_kind_of_renderer_spec():
    subs = next(a for a in parser()._actions if isinstance(a, argparse._SubParsersAction))
    help_text = " ".join(subs.choices["run"].format_help().split())
    for kind in ("oracle", "pyrender", "mitsuba", "pygfx", "entry-point", "package.module:Class", "cmd:"):
        assert kind in help_text, kind
