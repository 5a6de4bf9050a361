"""Choosing scenes for a run: name / glob / path patterns, negative patterns, tags.

``--scene`` takes names, globs (fnmatch) and ``.toml`` paths; a pattern starting with
``!`` removes the scenes it matches (``--scene '!shadow_*'``; with only negative
patterns, they are removed from every canonical scene). ``--tag T`` keeps scenes carrying
any of the given tags, ``--skip-tag T`` drops scenes carrying any of them. Tags are the
scene file's ``tags = [...]`` (stage, topic, and ``quick`` for the set that renders in
under a second on every built-in renderer).
"""

from __future__ import annotations

import fnmatch

from conformance.scene import SceneError, SceneFile, scene_names, select_scenes


def scene_tags(sf: SceneFile) -> tuple[str, ...]:
    tags = sf.raw.get("tags") if isinstance(sf.raw, dict) else None
    return tuple(str(t) for t in (tags or ()))


def choose(patterns: list[str] | None, tags: list[str] | None = None,
           skip_tags: list[str] | None = None) -> list[SceneFile]:
    """The scenes selected by ``patterns`` (see the module docstring) and tag filters;
    raises SceneError for a pattern that matches nothing or a selection left empty."""
    patterns = list(patterns or [])
    neg = [p[1:] for p in patterns if p.startswith("!")]
    pos = [p for p in patterns if not p.startswith("!")]
    for p in neg:
        if not p:
            raise SceneError("--scene '!': give a name or glob after '!'")
        if not p.endswith(".toml") and not any(fnmatch.fnmatchcase(n, p) for n in scene_names()):
            raise SceneError(f"--scene '!{p}' matches no scene; known: {', '.join(scene_names())}")
    scenes = select_scenes(pos or None)
    scenes = [s for s in scenes if not any(fnmatch.fnmatchcase(s.name, p) or str(s.path) == p for p in neg)]
    if tags:
        known = {t for s in scenes for t in scene_tags(s)}
        unknown = [t for t in tags if t not in known]
        if len(unknown) == len(tags):
            raise SceneError(f"--tag {', '.join(tags)}: no selected scene carries it; tags in use: "
                             f"{', '.join(sorted(known)) or 'none'}")
        scenes = [s for s in scenes if set(scene_tags(s)) & set(tags)]
    if skip_tags:
        scenes = [s for s in scenes if not set(scene_tags(s)) & set(skip_tags)]
    if not scenes:
        raise SceneError("the --scene / --tag / --skip-tag selection leaves no scene to run")
    return scenes
