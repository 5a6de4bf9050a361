"""The result record of one (scene, renderer) pair, the verdict vocabulary, and the
results file: written by the judge alone, one signed line per pair.

Verdicts (:class:`Verdict`, the one vocabulary the runner, CLI, report, JUnit writer and
pytest plugin use):

===================  ===========================================================  ======
verdict              meaning                                                      exit
===================  ===========================================================  ======
``pass``             every check of the scene holds                               0
``fail``             a check does not hold                                        1
``error``            the renderer returned something unusable (or raised)         1
``crash``            the renderer's process died                                  1
``timeout``          the render took longer than ``--timeout`` and was killed     1
``n/a``              the renderer lacks a capability the scene requires           0
``unavailable``      a built-in renderer whose system libraries are missing       0 (1 strict)
``expected-fail``    a fail / error / crash / timeout listed in the expectations  0
``unexpected-pass``  a listed failure that now passes (remove the line)            1
``flake``            failed, then passed on a retry (``--retries``)               0
===================  ===========================================================  ======

Integrity of ``results.jsonl``: every line carries ``seq`` (its position in the judge's
writing order) and ``mac``, an HMAC-SHA256 of the line's other fields under a random key
of the run. The key lives in the judge's memory and, for later readers (``report``,
``--resume``, ``compare``, ``merge``), in a 0600 file outside the output folder
(:func:`key_path`: ``$GFX_ORACLE_KEY_DIR``, default ``~/.local/state/gfx-oracle/keys``;
a sandboxed candidate sees neither the output folder nor the home folder). A reader that
has the key drops every line whose MAC does not verify (a line appended by anyone but
the judge) with a warning; of several valid lines for one pair the one written last
wins. A reader without the key (a folder copied from another machine, a CI artifact)
takes the lines as written and says that they could not be verified.
"""

from __future__ import annotations

import hashlib
import hmac
import json
import os
import secrets
from dataclasses import asdict, dataclass, field
from enum import Enum
from pathlib import Path
from typing import Any

import numpy as np


class Verdict(str, Enum):
    """A pair's verdict (see the module docstring for each one's meaning and exit status)."""

    PASS = "pass"
    FAIL = "fail"
    ERROR = "error"
    CRASH = "crash"
    TIMEOUT = "timeout"
    NA = "n/a"
    UNAVAILABLE = "unavailable"
    EXPECTED_FAIL = "expected-fail"
    UNEXPECTED_PASS = "unexpected-pass"
    FLAKE = "flake"

    def __str__(self) -> str:
        return self.value


#: Every verdict, in display order (summaries, report legends, counts).
VERDICTS: tuple[str, ...] = tuple(v.value for v in Verdict)
#: What the renderer got wrong: judged failures that make a run exit 1 unless expected.
FAILURES = frozenset({"fail", "error", "crash", "timeout"})
#: Verdicts that make ``conformance run`` exit 1 (``unavailable`` too under CONFORMANCE_STRICT).
EXIT_FAILING = FAILURES | {"unexpected-pass"}
#: A regression in ``conformance compare``: a pair that passed now has one of these.
REGRESSED = FAILURES | {"unexpected-pass"}
#: Verdicts that count as passing for ``compare`` and ``flake`` detection.
PASSING = frozenset({"pass", "flake"})


def exit_failing(verdict: str, strict: bool = False) -> bool:
    """Whether a pair with this verdict makes the run exit 1."""
    return verdict in EXIT_FAILING or (strict and verdict == "unavailable")


@dataclass
class Result:
    scene: str
    renderer: str
    verdict: str
    metrics: dict[str, float] = field(default_factory=dict)
    thresholds: dict[str, dict[str, Any]] = field(default_factory=dict)
    time_s: float | None = None
    message: str = ""
    reference: str = ""
    #: When the pair was judged against a reference other than the scene's golden (a live
    #: render for the renderer's declared conventions): that frame's file, relative to the
    #: output folder (``frames/<scene>/<renderer>.reference.npz``); the report compares with it.
    reference_frame: str = ""
    passes: list[str] = field(default_factory=list)
    work: dict[str, int] = field(default_factory=dict)
    #: For a fail: the pipeline stages the difference is attributed to, most pixels first
    #: (conformance.judging.attribution; "unattributed" when nothing explains it).
    stages: list[str] = field(default_factory=list)
    #: ... and the findings behind them: stage, hypothesis, pixels, message, values.
    findings: list[dict[str, Any]] = field(default_factory=list)
    #: What the judge noticed about how the frame was made, verdict aside (e.g. "imported
    #: oracle.pipeline": a candidate that loaded the oracle's renderer; docs/SECURITY.md).
    flags: list[str] = field(default_factory=list)
    #: The verdict the judge gave before expectations and retries (``verdict`` is final).
    judged: str = ""
    #: The expectation line that matched (its reason), for expected-fail / unexpected-pass / flake.
    expectation: str = ""
    #: Renders of this pair (1 + the retries used).
    attempts: int = 1
    #: Hash of the scene file's content (checks included) and of the renderer's reported
    #: configuration: what ``--resume`` keys a finished pair by.
    scene_hash: str = ""
    config_hash: str = ""

    def to_dict(self) -> dict:
        def clean(v: Any) -> Any:
            if isinstance(v, float) and not np.isfinite(v):
                return None if np.isnan(v) else ("inf" if v > 0 else "-inf")
            if isinstance(v, (np.floating, np.integer)):
                return clean(v.item())
            if isinstance(v, dict):
                return {str(k): clean(x) for k, x in v.items()}
            if isinstance(v, (list, tuple)):
                return [clean(x) for x in v]
            return v

        d = clean(asdict(self))
        d["verdict"] = str(self.verdict)
        return d

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True)

    @classmethod
    def from_dict(cls, d: dict) -> Result:
        """A Result from a results-file record (unknown fields dropped; types checked by
        :func:`check_record` first)."""
        fields = set(cls.__dataclass_fields__)
        return cls(**{k: v for k, v in d.items() if k in fields})


#: Types a results record's fields must have (what :func:`check_record` enforces).
_TYPES: dict[str, tuple[type, ...]] = {
    "scene": (str,), "renderer": (str,), "verdict": (str,), "metrics": (dict,), "thresholds": (dict,),
    "time_s": (int, float, type(None)), "message": (str,), "reference": (str,), "reference_frame": (str,),
    "passes": (list,), "work": (dict,), "stages": (list,), "findings": (list,), "judged": (str,), "expectation": (str,),
    "attempts": (int,), "scene_hash": (str,), "config_hash": (str,), "seq": (int,), "mac": (str,), "flags": (list,),
}


def check_record(d: Any) -> str:
    """Why a parsed results line is not a usable record ('' if it is)."""
    if not isinstance(d, dict):
        return f"a JSON {type(d).__name__}, not an object"
    for k in ("scene", "renderer", "verdict"):
        if k not in d:
            return f"no {k!r} field"
    for k, types in _TYPES.items():
        if k in d and (not isinstance(d[k], types) or isinstance(d[k], bool)):
            return f"field {k!r} is a {type(d[k]).__name__}, expected {' or '.join(t.__name__ for t in types)}"
    if d["verdict"] not in VERDICTS:
        return f"unknown verdict {d['verdict']!r}"
    return ""


# --------------------------------------------------------------------------- signing
def key_dir() -> Path:
    return Path(os.environ.get("GFX_ORACLE_KEY_DIR") or Path.home() / ".local" / "state" / "gfx-oracle" / "keys")


def key_path(run_id: str) -> Path:
    """Where the key of run ``run_id`` is kept (outside the output folder, mode 0600)."""
    safe = "".join(ch for ch in run_id if ch.isalnum() or ch == "-")[:64] or "none"
    return key_dir() / f"{safe}.key"


def new_run_id() -> str:
    return secrets.token_hex(16)


def make_key(run_id: str) -> bytes:
    """A fresh random key for ``run_id``, saved 0600 under :func:`key_dir` (in memory if
    that folder cannot be written: the run then cannot be verified later, and says so)."""
    key = secrets.token_bytes(32)
    p = key_path(run_id)
    try:
        p.parent.mkdir(parents=True, exist_ok=True, mode=0o700)
        fd = os.open(p, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        with os.fdopen(fd, "wb") as f:
            f.write(key)
    except OSError:
        pass
    return key


def read_key(run_id: str) -> bytes | None:
    try:
        key = key_path(run_id).read_bytes()
    except (OSError, ValueError):
        return None
    return key if len(key) == 32 else None


def _mac(key: bytes, d: dict) -> str:
    body = json.dumps({k: v for k, v in d.items() if k != "mac"}, sort_keys=True).encode()
    return hmac.new(key, body, hashlib.sha256).hexdigest()


def signed_line(r: Result | dict, seq: int, key: bytes | None) -> str:
    """One results.jsonl line: the record with ``seq`` and its ``mac``."""
    d = r.to_dict() if isinstance(r, Result) else dict(r)
    d.pop("mac", None)
    d["seq"] = seq
    if key is not None:
        d["mac"] = _mac(key, d)
    return json.dumps(d, sort_keys=True)


class ResultsFile:
    """The judge's writer of ``results.jsonl``: one process, one writer, every line
    signed, each line flushed and fsynced before the next pair starts."""

    def __init__(self, path: Path, key: bytes | None, start_seq: int = 0) -> None:
        self.path, self.key, self.seq = path, key, start_seq

    def rewrite(self, records: list[dict]) -> None:
        """Replace the file atomically with ``records`` (re-signed, in order)."""
        tmp = self.path.with_name(self.path.name + ".tmp")
        lines = []
        for d in records:
            self.seq += 1
            lines.append(signed_line(d, self.seq, self.key) + "\n")
        with tmp.open("w") as f:
            f.write("".join(lines))
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, self.path)

    def append(self, r: Result) -> None:
        self.seq += 1
        with self.path.open("a") as f:
            f.write(signed_line(r, self.seq, self.key) + "\n")
            f.flush()
            os.fsync(f.fileno())


def read_results(path: Path, key: bytes | None, warnings: list[str] | None = None,
                 strict: bool = True) -> list[dict]:
    """The judge's records in a results file, one per pair, in writing order.

    Lines that are not JSON objects with well-typed fields are skipped (a torn last line,
    garbage); with ``key``, so are lines whose MAC does not verify. Each skip is noted in
    ``warnings``. Of several records of one pair the last valid one is kept. Not
    ``strict`` (the report, which shows what it can): a record needs only string
    ``scene`` and ``renderer`` fields.
    """
    warnings = warnings if warnings is not None else []
    try:
        text = path.read_text(errors="replace")
    except FileNotFoundError:
        return []
    except OSError as e:
        warnings.append(f"{path}: cannot read ({e.strerror or e})")
        return []
    by_pair: dict[tuple[str, str], dict] = {}
    unsigned = 0
    lines = text.splitlines()
    for i, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            d = json.loads(line)
        except (json.JSONDecodeError, RecursionError) as e:
            torn = i == len(lines) and not text.endswith("\n")
            if not torn:
                warnings.append(f"{path.name} line {i} is not valid JSON ({getattr(e, 'msg', e)}): skipped")
            continue
        why = check_record(d) if strict else (
            "" if isinstance(d, dict) and isinstance(d.get("scene"), str) and isinstance(d.get("renderer"), str)
            else "no scene and renderer")
        if why:
            warnings.append(f"{path.name} line {i}: {why}: skipped")
            continue
        if key is not None:
            if not isinstance(d.get("mac"), str) or not hmac.compare_digest(d["mac"], _mac(key, d)):
                warnings.append(f"{path.name} line {i} ({d['scene']} x {d['renderer']}) is not signed by "
                                "the judge of this run: ignored")
                continue
        else:
            unsigned += 1
        pair = (d["scene"], d["renderer"])
        by_pair.pop(pair, None)
        by_pair[pair] = d
    if key is None and unsigned:
        warnings.append(f"{path.name}: no key of this run on this machine: {unsigned} line(s) taken as written, "
                        "not verified")
    return list(by_pair.values())


def load_results(path: Path) -> list[dict]:
    """Records of a results.jsonl, verified with its run's key when this machine has it
    (the run id is in the ``run.json`` beside it); bad lines are dropped."""
    return read_results(path, run_key(path.parent))


def run_key(out: Path) -> bytes | None:
    """The signing key of the run whose output folder is ``out`` (None if unknown here)."""
    try:
        meta = json.loads((out / "run.json").read_text())
    except (OSError, ValueError, RecursionError):
        meta = None
    rid = meta.get("run_id") if isinstance(meta, dict) else None
    if not isinstance(rid, str):
        try:
            rid = (out / ".run_id").read_text().strip()
        except OSError:
            return None
    return read_key(rid)
