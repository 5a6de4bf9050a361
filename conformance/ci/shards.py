"""Shards for a CI matrix (``--shard I/N``) and merging their output folders.

A shard is a set of whole scenes (every renderer of a scene runs in the same shard, so
its reference is computed once). The split is deterministic and balanced by measured
cost: scenes sorted by decreasing cost (name breaking ties) go one by one to the shard
with the least total so far (longest-processing-time first). Costs are the per-scene
render times in ``costs.json`` beside this module (a full run's times, summed over the
built-in renderers and the example candidate); a scene without a measured cost counts as
the median of the table.

``merge`` combines shard folders into one: the same run configuration (suite version,
renderers, timeout, retries) is required of all of them, each pair may appear in one
shard only, and the merged ``results.jsonl`` is re-signed by the merging judge.
"""

from __future__ import annotations

import json
import re
import shutil
import statistics
from pathlib import Path

from conformance.scene import SceneFile

COSTS = Path(__file__).resolve().parent / "costs.json"


class ShardError(ValueError):
    """A malformed ``--shard`` or shards that cannot be merged (exit status 2)."""


def parse_shard(text: str) -> tuple[int, int]:
    m = re.fullmatch(r"\s*(\d+)\s*/\s*(\d+)\s*", text or "")
    if not m:
        raise ShardError(f"--shard {text!r}: use I/N with 1 <= I <= N, e.g. --shard 2/4")
    i, n = int(m.group(1)), int(m.group(2))
    if not 1 <= i <= n or n > 10_000:
        raise ShardError(f"--shard {text!r}: need 1 <= I <= N <= 10000, got I = {i}, N = {n}")
    return i, n


def costs() -> dict[str, float]:
    try:
        return {str(k): float(v) for k, v in json.loads(COSTS.read_text())["scenes"].items()}
    except (OSError, ValueError, KeyError, TypeError):
        return {}


def scene_costs(scenes: list[SceneFile], table: dict[str, float] | None = None) -> dict[str, float]:
    """The cost a shard split counts for each scene (the table's, else its median)."""
    table = costs() if table is None else table
    default = statistics.median(table.values()) if table else 1.0
    return {s.name: max(table.get(s.name, default), 1e-3) for s in scenes}


def split(scenes: list[SceneFile], n: int, table: dict[str, float] | None = None) -> list[list[SceneFile]]:
    """The ``n`` shards of ``scenes`` (each in the input order); see the module docstring."""
    cost = scene_costs(scenes, table)
    loads, members = [0.0] * n, [set() for _ in range(n)]
    for s in sorted(scenes, key=lambda s: (-cost[s.name], s.name)):
        k = min(range(n), key=lambda j: (loads[j], j))
        loads[k] += cost[s.name]
        members[k].add(s.name)
    return [[s for s in scenes if s.name in m] for m in members]


def shard(scenes: list[SceneFile], i: int, n: int) -> list[SceneFile]:
    """Shard ``i`` of ``n`` (1-based)."""
    return split(scenes, n)[i - 1]


def _same(cfg: dict) -> dict:
    return {k: v for k, v in cfg.items() if k not in ("scenes", "shard")}


def _check_shards(folders: list[Path], labels: list[str]) -> list[str]:
    """Shards of one split: the same N, each I once; a warning if some are missing."""
    parsed = [parse_shard(x) if x else None for x in labels]
    if not any(parsed):
        return []
    ns = {p[1] for p in parsed if p}
    if len(ns) > 1 or None in parsed:
        raise ShardError("merge: the folders come from different splits (" + ", ".join(
            f"{f}: {x or 'no --shard'}" for f, x in zip(folders, labels, strict=True)) + ")")
    n = next(iter(ns))
    seen: dict[int, Path] = {}
    for f, (i, _) in zip(folders, parsed, strict=True):
        if i in seen:
            raise ShardError(f"merge: shard {i}/{n} is both {seen[i]} and {f}")
        seen[i] = f
    missing = sorted(set(range(1, n + 1)) - set(seen))
    return [f"merge: shard(s) {', '.join(f'{i}/{n}' for i in missing)} not given: the merged run is partial"] \
        if missing else []


def merge(folders: list[Path], out: Path) -> tuple[list[dict], list[str]]:
    """Combine shard output folders into ``out``: results (re-signed), run.json, frames.

    Returns (records, warnings); raises ShardError for folders of different run
    configurations, a pair in two folders, or a folder that holds no run.
    """
    from conformance.runner import record
    from conformance.runner.loop import _write_meta, locked

    metas, warnings = [], []
    for f in folders:
        try:
            m = json.loads((Path(f) / "run.json").read_text())
        except (OSError, ValueError) as e:
            raise ShardError(f"merge: {f} holds no finished run (run.json: {e})") from None
        if not isinstance(m, dict) or not isinstance(m.get("config"), dict):
            raise ShardError(f"merge: {f}/run.json has no run configuration (made by an older version?)")
        if not m.get("complete"):
            raise ShardError(f"merge: the run in {f} did not finish (interrupted?); rerun it with --resume first")
        metas.append(m)
    base = _same(metas[0]["config"])
    for f, m in zip(folders[1:], metas[1:], strict=True):
        if _same(m["config"]) != base:
            diff = [k for k in base if _same(m["config"]).get(k) != base[k]]
            raise ShardError(f"merge: {f} was run with another configuration than {folders[0]} "
                             f"({', '.join(diff)} differ); shards must come from one command")
    warnings += _check_shards(folders, [str(m["config"].get("shard") or "") for m in metas])
    records, owner = [], {}
    for f, m in zip(folders, metas, strict=True):
        w: list[str] = []
        recs = record.read_results(Path(f) / "results.jsonl", record.read_key(m.get("run_id", "")), w)
        warnings += [f"{f}: {x}" for x in w]
        for d in recs:
            pair = (d["scene"], d["renderer"])
            if pair in owner:
                raise ShardError(f"merge: {d['scene']} x {d['renderer']} is in both {owner[pair]} and {f}")
            owner[pair] = f
            records.append(d)
    out = Path(out)
    with locked(out):
        for f in folders:
            src = Path(f) / "frames"
            if src.is_dir() and src.resolve() != (out / "frames").resolve():
                shutil.copytree(src, out / "frames", dirs_exist_ok=True)
        scenes = [s for m in metas for s in m.get("scenes", [])]
        order = {s["name"]: i for i, s in enumerate(scenes)}
        rorder = {r: i for i, r in enumerate(base.get("renderers", []))}
        records.sort(key=lambda d: (order.get(d["scene"], len(order)), rorder.get(d["renderer"], len(rorder))))
        run_id = record.new_run_id()
        rf = record.ResultsFile(out / "results.jsonl", record.make_key(run_id))
        rf.rewrite(records)
        infos: dict = {}
        for m in metas:
            for spec, info in (m.get("renderers") or {}).items():
                if spec not in infos or (info.get("available") and not infos[spec].get("available")):
                    infos[spec] = info
        meta = {**metas[0], "run_id": run_id, "renderers": infos, "scenes": scenes, "complete": True,
                "total_time_s": sum(float(m.get("total_time_s") or 0) for m in metas),
                "config": {**metas[0]["config"], "scenes": [s["name"] for s in scenes], "shard": ""},
                "merged_from": [str(f) for f in folders]}
        _write_meta(out, meta)
    return records, warnings
