"""The sandbox a candidate renderer runs in: bubblewrap (``bwrap``), or nothing, loudly.

Every renderer that is not one of the trusted built-ins (the names in
:data:`conformance.renderers.BUILTIN`: ``oracle``, ``pyrender``, ``mitsuba``, ``pygfx``,
adapters of this project over libraries it pins) runs its worker process
under ``bwrap`` (docs/SECURITY.md, "Security model"):

- ``--ro-bind / /``: the system and the project read-only (the candidate's code, the
  installed venv and its own files stay importable and runnable; nothing can be written);
- ``--tmpfs`` over the folders a candidate must not read: the goldens, the run's output
  folder, the project's ``reports/`` and git folders, the user's home (folders it needs
  under the home, such as the venv, the project or a toolchain on ``PATH`` like
  ``~/.pyenv``, are bound back read-only);
- its own empty, writable temporary folder (``TMPDIR``, ``HOME``), made by the judge for
  this worker and deleted after it;
- ``--unshare-net`` (no network, not even abstract unix sockets), ``--unshare-pid`` with
  ``--die-with-parent`` (its own PID namespace: when the worker ends or the judge dies,
  every process it started dies, ``setsid`` ones included), ``--unshare-ipc``,
  ``--unshare-uts``, ``--cap-drop ALL`` (as root: no capability, so no remount), and
  ``bwrap`` sets ``no_new_privs``;
- ``--args FD``: bwrap's own arguments (which name the hidden folders) come through a pipe,
  so the sandbox's PID 1 has no telling command line;
- a cleaned environment: no ``GFX_ORACLE_*``, no ``PYTHONPATH``, no variable whose value
  names a hidden folder of the suite.

Where ``bwrap`` cannot run (not installed, user namespaces refused, not Linux),
:func:`probe` says why, the worker runs unsandboxed with the cleaned environment and its
info says ``"sandbox": "none: <why>"``; under ``CONFORMANCE_STRICT=1`` the renderer is
unavailable instead.
"""

from __future__ import annotations

import functools
import os
import shutil
import subprocess
import sys
from pathlib import Path

from conformance.renderers import BUILTIN

ROOT = Path(__file__).resolve().parent.parent.parent
STRICT_ENV = "CONFORMANCE_STRICT"
#: Environment variables a candidate never sees (prefixes).
SECRET_PREFIXES = ("GFX_ORACLE_",)
SECRET_NAMES = frozenset({"PYTHONPATH", "PYTHONSTARTUP", "PYTHONHOME", "OLDPWD"})
#: Folders of the home that hold more than one tool's files (state, configuration, keys):
#: a ``PATH`` entry inside one is bound back alone, never the whole folder.
SHARED_HOME_FOLDERS = frozenset({".local", ".config", ".cache", ".ssh", ".gnupg", ".var"})
SANDBOXED = "bwrap"
TRUSTED = "none (trusted built-in)"
#: The namespace flags; as root in a container every one of them works (tested in
#: tests/conformance/test_sandbox.py), so there is no reduced set to fall back to.
NAMESPACE_FLAGS = ("--unshare-pid", "--unshare-net", "--unshare-ipc", "--unshare-uts", "--die-with-parent",
                   "--cap-drop", "ALL")


def strict() -> bool:
    """``CONFORMANCE_STRICT=1``: running a candidate without a sandbox is an error."""
    return os.environ.get(STRICT_ENV, "") not in ("", "0")


def trusted(spec: str) -> bool:
    """The built-in renderers are this project's own adapters: they run unsandboxed."""
    return spec in BUILTIN


@functools.lru_cache(maxsize=1)
def probe() -> tuple[str | None, str]:
    """``(path of bwrap, "")`` when a sandbox with every flag above starts here, else
    ``(None, why not)``. Run once per process (a ``bwrap ... true``, ~10 ms)."""
    if not sys.platform.startswith("linux"):
        return None, f"bubblewrap needs Linux (this is {sys.platform})"
    exe = shutil.which("bwrap")
    if exe is None:
        return None, "bwrap is not installed (Debian: apt-get install bubblewrap)"
    argv = [exe, "--ro-bind", "/", "/", "--dev", "/dev", "--proc", "/proc", *NAMESPACE_FLAGS, "true"]
    try:
        p = subprocess.run(argv, capture_output=True, text=True, timeout=20, stdin=subprocess.DEVNULL)
    except (OSError, subprocess.TimeoutExpired) as e:
        return None, f"bwrap does not start: {type(e).__name__}: {e}"
    if p.returncode != 0:
        err = (p.stderr.strip().splitlines() or [f"exit status {p.returncode}"])[-1]
        return None, f"bwrap cannot create its namespaces here ({err}; are user namespaces disabled?)"
    return exe, ""


def _git_dirs(root: Path) -> list[Path]:
    """The project's git folder(s): ``.git``, or for a worktree the folder its ``.git`` file
    names and the common folder above it (git history holds every golden ever made)."""
    g = root / ".git"
    if g.is_dir():
        return [g]
    out = []
    try:
        text = g.read_text()
    except OSError:
        return out
    if text.startswith("gitdir:"):
        d = Path(text[len("gitdir:"):].strip())
        d = d if d.is_absolute() else (root / d)
        out.append(d.resolve())
        common = d / "commondir"
        try:
            out.append((d / common.read_text().strip()).resolve())
        except OSError:
            pass
    return out


def hidden_paths(extra: list[Path] | tuple[Path, ...] = ()) -> list[Path]:
    """The folders a candidate must not see: ``extra`` (the run's output folder), the golden
    folders, the results' signing keys (:func:`conformance.runner.record.key_dir`), the
    project's ``reports/`` and git folders and the user's home."""
    from conformance import golden
    from conformance.runner import record

    keys = record.key_dir()  # the keys that sign results: made now, so it exists to be hidden
    try:
        keys.mkdir(parents=True, exist_ok=True, mode=0o700)
    except OSError:
        pass
    cands = [*extra, golden.golden_dir(), golden.DEFAULT_DIR, keys, ROOT / "reports", *_git_dirs(ROOT)]
    home = os.environ.get("HOME")
    if home and home != "/":
        cands.append(Path(home))
    out: list[Path] = []
    for p in cands:
        try:
            r = Path(p).resolve()
        except (OSError, RuntimeError):
            continue
        if r.exists() and r != Path("/") and r not in out:
            out.append(r)
    return out


def _inside(p: Path, d: Path) -> bool:
    return p == d or d in p.parents


def clean_env(env: dict[str, str], hidden: list[Path], tmp: Path) -> dict[str, str]:
    """The environment a candidate gets: ``env`` without the suite's variables, without any
    value that names a hidden folder of the suite (goldens, output, reports, git), with its
    own temporary folder as TMPDIR, HOME and the XDG runtime and cache folders (the real
    ones are hidden or empty in the sandbox)."""
    home = Path(env["HOME"]).resolve() if env.get("HOME") else None
    names = [str(h) for h in hidden if h != home]  # the home is hidden, but PATH may name it
    out = {}
    for k, v in env.items():
        if k.startswith(SECRET_PREFIXES) or k in SECRET_NAMES:
            continue
        if any(n in v for n in names):
            continue
        out[k] = v
    out.update(TMPDIR=str(tmp), TMP=str(tmp), TEMP=str(tmp), HOME=str(tmp), XDG_RUNTIME_DIR=str(tmp),
               XDG_CACHE_HOME=str(tmp / ".cache"))
    return out


def bwrap_args(hidden: list[Path], keep: list[Path], tmp: Path) -> list[str]:
    """bwrap's arguments (before the command): read-only root, fresh /dev, /proc and /run,
    ``tmpfs`` over each hidden folder, the ``keep`` folders that lie under the hidden home
    bound back read-only (never one inside another hidden folder), ``tmp`` writable.

    Order matters (bwrap mounts in order): the home's tmpfs, the folders bound back into
    it and ``tmp``, then the other hidden folders (so a folder bound back gets its goldens
    hidden again), and only then the read-only remounts of the tmpfs mounts."""
    args = ["--ro-bind", "/", "/", "--dev", "/dev", "--proc", "/proc", "--tmpfs", "/run", *NAMESPACE_FLAGS]
    home = Path(os.environ["HOME"]).resolve() if os.environ.get("HOME") else None
    others = sorted((h for h in hidden if h != home), key=lambda p: len(p.parts))
    others = [h for h in others if not any(o != h and _inside(h, o) for o in others)]  # nested: hidden already
    hide_home = home is not None and home in hidden
    if hide_home:
        args += ["--tmpfs", str(home)]
        for k in keep:
            k = k.resolve()
            if _inside(k, home) and k != home and not any(_inside(k, h) for h in others):
                args += ["--ro-bind", str(k), str(k)]
    args += ["--bind", str(tmp), str(tmp)]
    for h in others:
        args += ["--tmpfs", str(h), "--remount-ro", str(h)]
    if hide_home:
        args += ["--remount-ro", str(home)]
    cwd = Path.cwd()
    inside_hidden = any(_inside(cwd, h) for h in others) or (hide_home and _inside(cwd, home)
                                                              and not any(_inside(cwd, k.resolve()) for k in keep))
    args += ["--chdir", str(tmp if inside_hidden else cwd)]
    return args


def _toolchains(env: dict[str, str]) -> list[Path]:
    """Toolchains installed under the home that a command may need: for each ``PATH`` entry
    under it, the home's folder that holds it (``~/.pyenv`` for ``~/.pyenv/shims``,
    ``~/.cargo``), and ``*_ROOT`` / ``*_HOME`` variables naming a folder there
    (``PYENV_ROOT``, ``RUSTUP_HOME``; not the ``XDG_*`` ones: configuration, not tools)."""
    home = Path(env["HOME"]).resolve() if env.get("HOME") else None
    if home is None or home == Path("/"):
        return []
    out = []
    for p in env.get("PATH", "").split(os.pathsep):
        if p and os.path.isabs(p):
            r = Path(p).resolve()
            if home in r.parents:
                top = home / r.relative_to(home).parts[0]
                # ~/.local, ~/.config, ...: shared folders (state, keys), so the entry alone
                out.append(r if top.name in SHARED_HOME_FOLDERS else top)
    for k, v in env.items():
        if k.endswith(("_ROOT", "_HOME")) and not k.startswith("XDG_") and v and os.path.isabs(v):
            r = Path(v).resolve()
            if home in r.parents and r.is_dir():
                out.append(r)
    return out


def keep_paths(argv0: str | None = None) -> list[Path]:
    """Folders a candidate needs to run: the interpreter's prefixes, the project, the
    current folder, every ``sys.path`` entry, a command's program folder and the
    toolchains under the home on its ``PATH`` (:func:`_toolchains`)."""
    ks = [Path(sys.prefix), Path(sys.base_prefix), ROOT, Path.cwd()]
    ks += [Path(p) for p in sys.path if p and os.path.isabs(p)]
    ks += _toolchains(dict(os.environ))
    if argv0 and os.sep in argv0:
        ks.append(Path(argv0).resolve().parent)
    out = []
    for k in ks:
        if k.exists() and k not in out:
            out.append(k)
    return out
