"""Command-protocol renderers: a candidate in any language, run as a program.

Spec ``cmd:<command line>``, e.g. ``cmd:python3 examples/mini_raster/cmd_render.py`` or
``cmd:./build/myrast --fast``. The command line is split with :func:`shlex.split` and run
without a shell (an argv list), in the current directory, with the worker's environment
(in a run: the sandbox's, without the suite's variables; :mod:`conformance.runner.sandbox`).
Nothing from a scene (names, paths) is ever put on a command line except the two paths
the suite creates itself.

Protocol, version 1 (documented for users in README.md, "The command protocol"):

* Handshake, once per worker: ``<command> --capabilities``. Print a JSON list of
  capability strings on stdout and exit 0 (or a JSON object ``{"capabilities": [...],
  "name": "...", "info": {...}, "conventions": {...}}``; ``conventions`` as a renderer
  class declares them, :mod:`conformance.judging.conventions`). If the program fails, prints something else or takes
  longer than :data:`HANDSHAKE_TIMEOUT_S`, the renderer gets :data:`DEFAULT_CAPABILITIES`
  (coverage, unlit, perspective: enough for ``triangle_coverage``) and ``info()`` says why.
* Render, once per scene: the suite writes the fully resolved scene to
  ``<tmp>/scene.json`` in a fresh temporary directory, creates the empty directory
  ``<tmp>/out`` and runs ``<command> <tmp>/scene.json <tmp>/out``. The program writes

  - ``color.npy``: float32 (H, W, 3) linear RGB, row 0 at the top (``numpy.save``
    format; other float dtypes are converted), or ``color.pfm`` (PF, 3 channels; PFM
    stores the bottom row first, as its spec says, and the suite flips it);
  - ``depth.npy`` (or ``depth.pfm``, Pf): float32 (H, W) linear eye depth, the positive
    distance along the camera's -z, ``inf`` where nothing was drawn (optional);
  - ``mask.npy``: float32 (H, W) coverage fraction in [0, 1] (optional);

  at least one of depth and mask (coverage is scored from them), and exits 0. ``.npy``
  files are loaded with ``allow_pickle=False``.
* A nonzero exit, a missing or unreadable file, a wrong shape or a non-float dtype raise
  :class:`CandidateError` (the runner's verdict ``error``) with the reason and the last
  lines of the program's stderr. In a run the worker (and so the program) is sandboxed
  (:mod:`conformance.runner.sandbox`): its own PID namespace, so when the runner's
  per-render timeout kills the worker, every process the program started dies, and after
  each render the worker kills whatever the program left running. Unsandboxed, a reaper
  process kills the candidate's whole process group when the worker dies. Inside the
  worker, the render itself also has a timeout (``GFX_ORACLE_CMD_TIMEOUT`` seconds, passed
  to a sandboxed worker by the runner, default :data:`DEFAULT_TIMEOUT_S`), after which the
  process group is killed. ``GFX_ORACLE_KEEP_TMP=1`` keeps the temporary directories for
  debugging (in a run: the worker's own temporary folder, named in the message).
* Handshake and render read the program's output from files, never from a pipe, so a
  process it left running with stdout open cannot stall them.

``scene.json`` (all numbers in JSON; matrices are lists of 4 rows, i.e. row-major, acting
on column vectors ``p' = M @ p``, exactly as the oracle computes them)::

    {
      "schema_version": 1,
      "name": "cube_depth", "requires": ["depth", ...],
      "image": {"width": 192, "height": 192, "samples": "point", "subpixel_bits": 8},
      "background": [r, g, b], "ambient": [r, g, b],
      "camera": {"kind": "perspective" | "orthographic",
                 "eye": [x, y, z], "target": [x, y, z], "up": [x, y, z],
                 "fov_y": radians, "fov_y_deg": degrees, "near": n, "far": f,
                 "ortho_height": h, "aspect": W / H,
                 "view": 4x4, "projection": 4x4, "viewport": 4x4},
      "meshes": [{"name": "...", "positions": [[x, y, z], ...], "indices": [[i, j, k], ...],
                  "normals": [[x, y, z], ...] | null, "colors": [[r, g, b], ...] | null,
                  "uvs": [[u, v], ...] | null, "model": 4x4,
                  "material": {"kind": "unlit" | "vertex_color" | "blinn_phong",
                               "color": [r, g, b], "ka": [...], "kd": [...], "ks": [...],
                               "shininess": p, "shading": "flat" | "gouraud" | "phong",
                               "specular_gate": false,
                               "texture": null | {"name": "...", "image": "texture_0.npy",
                                                  "width": w, "height": h,
                                                  "min_filter": "...", "mag_filter": "...",
                                                  "wrap": "...", "max_anisotropy": a,
                                                  "lod_bias": b}}}],
      "lights": [{"type": "point", "position": [x, y, z], "intensity": [r, g, b],
                  "shadow": null | {...}},
                 {"type": "spot", "position": [...], "target": [...], "intensity": [...],
                  "cutoff": radians, "shadow": ...},
                 {"type": "directional", "direction": [...], "intensity": [...], "shadow": ...}]
    }

A texture's ``image`` names a file beside ``scene.json``: float64 (H, W, 3) linear RGB,
row 0 at the top, uv (0, 0) at its bottom-left (filters and wrap modes use the GL names
of the scene format). A light's fields are those of :mod:`oracle.scene`'s light classes
(``shadow``: the :class:`oracle.scene.Shadow` fields, or null). Any field the model gains
before this layout names it appears under its own name (images as ``array_<i>.npy``).

Conventions are the suite's (README "Conventions"): right-handed, camera looking down
-z; ``projection`` maps to NDC with z = +1 at near and -1 at far (clip w = -z_eye);
window depth ``(1 - z_ndc) / 2``, test LESS; ``viewport`` maps NDC to pixels with y up
and pixel (x, y) centered at (x + 0.5, y + 0.5); vertices snapped to ``subpixel_bits``;
top-left fill rule; faces counterclockwise; Blinn-Phong per the seed.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import shlex
import shutil
import signal
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from conformance.renderers.base import Renderer
from oracle import camera as cam
from oracle.scene import Frame, Scene

SCHEMA_VERSION = 1
#: What a candidate without a working ``--capabilities`` handshake is assumed to support.
DEFAULT_CAPABILITIES = frozenset({"coverage", "unlit", "perspective"})
HANDSHAKE_TIMEOUT_S = 10.0
#: The runner's default per-render timeout (120 s) plus slack, so the runner acts first.
DEFAULT_TIMEOUT_S = 130.0
TIMEOUT_ENV = "GFX_ORACLE_CMD_TIMEOUT"
KEEP_ENV = "GFX_ORACLE_KEEP_TMP"
STDERR_TAIL_LINES = 20
#: Set by a sandboxed worker (its environment has no ``GFX_ORACLE_*``): ``timeout`` (the
#: render timeout, None: from the environment), ``keep`` (keep temp folders), ``sweep``
#: (after each program run, kill every other process of the worker's PID namespace),
#: ``reaper`` (start the reaper process; not needed in a PID namespace).
SETTINGS: dict[str, Any] = {"timeout": None, "keep": None, "sweep": False, "reaper": True}


class CandidateError(RuntimeError):
    """The candidate program failed; the message says how, with its stderr's last lines."""


def parse_command(command: str) -> list[str]:
    """``shlex.split`` a command line; ValueError when it is empty or badly quoted."""
    try:
        argv = shlex.split(command)
    except ValueError as e:
        raise ValueError(f"cmd: cannot split the command line {command!r}: {e}") from None
    if not argv:
        raise ValueError("cmd: the command line is empty (use cmd:<program> [args...])")
    return argv


# --------------------------------------------------------------------------- scene -> JSON
def _rows(m: np.ndarray) -> list:
    return np.asarray(m, dtype=np.float64).tolist()


class _Files:
    """Side files beside scene.json: images are too big for JSON."""

    def __init__(self) -> None:
        self.arrays: dict[str, np.ndarray] = {}
        self.names: dict[int, str] = {}

    def add(self, key: object, prefix: str, arr: np.ndarray) -> str:
        if id(key) not in self.names:
            self.names[id(key)] = f"{prefix}_{len([n for n in self.arrays if n.startswith(prefix + '_')])}.npy"
            self.arrays[self.names[id(key)]] = np.asarray(arr)
        return self.names[id(key)]


def _plain(v: Any, files: _Files) -> Any:
    """Scene-model values as JSON data: dataclasses -> objects, arrays -> nested lists
    (images, ndim >= 3, -> the name of a side file), NumPy scalars -> numbers."""
    if dataclasses.is_dataclass(v) and not isinstance(v, type):
        return {f.name: _plain(getattr(v, f.name), files) for f in dataclasses.fields(v)}
    if isinstance(v, np.ndarray):
        return files.add(v, "array", v) if v.ndim >= 3 else v.tolist()
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, (list, tuple)):
        return [_plain(x, files) for x in v]
    if isinstance(v, dict):
        return {str(k): _plain(x, files) for k, x in v.items()}
    return v


def _with_rest(obj: Any, known: dict[str, Any], files: _Files, skip: tuple[str, ...] = ()) -> dict[str, Any]:
    """``known`` plus every other dataclass field of ``obj`` (so the JSON follows the model)."""
    for f in dataclasses.fields(obj):
        if f.name not in known and f.name not in skip:
            known[f.name] = _plain(getattr(obj, f.name), files)
    return known


def _light_type(light: Any) -> str:
    """``PointLight`` -> ``point``, ``SpotLight`` -> ``spot``, ``DirectionalLight`` -> ``directional``."""
    n = type(light).__name__
    return (n[: -len("Light")] if n.endswith("Light") else n).lower()


def scene_to_json(scene: Scene) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """The fully resolved scene as plain JSON data, and the side files it names.

    Texture images are too big for JSON: each distinct texture becomes ``texture_<i>.npy``
    (float64 (H, W, 3) linear RGB, row 0 at the top) beside ``scene.json``, and the
    material's ``texture.image`` holds that file name. Fields of the scene model that
    the documented layout does not name yet are included under their own names.
    """
    c = scene.camera
    files = _Files()

    def texture(t) -> dict[str, Any] | None:
        if t is None:
            return None
        h, w = np.asarray(t.image).shape[:2]
        return _with_rest(t, {"name": t.name, "image": files.add(t, "texture", np.asarray(t.image, np.float64)),
                              "width": int(w), "height": int(h)}, files)

    meshes = []
    for m in scene.meshes:
        mat = m.material
        material = _with_rest(mat, {
            "kind": mat.kind, "color": _rows(mat.color), "ka": _rows(mat.ka), "kd": _rows(mat.kd),
            "ks": _rows(mat.ks), "shininess": float(mat.shininess), "shading": mat.shading,
            "specular_gate": bool(mat.specular_gate), "texture": texture(mat.texture)}, files)
        meshes.append(_with_rest(m, {
            "name": m.name,
            "positions": _rows(m.positions),
            "indices": np.asarray(m.indices, dtype=np.int64).tolist(),
            "normals": None if m.normals is None else _rows(m.normals),
            "colors": None if m.colors is None else _rows(m.colors),
            "uvs": None if m.uvs is None else _rows(m.uvs),
            "model": _rows(m.model),
            "material": material,
        }, files))
    camera = _with_rest(c, {
        "kind": c.kind, "eye": _rows(c.eye), "target": _rows(c.target), "up": _rows(c.up),
        "fov_y": float(c.fov_y), "fov_y_deg": math.degrees(c.fov_y),
        "near": float(c.near), "far": float(c.far), "ortho_height": float(c.ortho_height),
        "aspect": scene.aspect,
        "view": _rows(c.view()), "projection": _rows(c.projection(scene.aspect)),
        "viewport": _rows(cam.viewport(scene.width, scene.height)),
    }, files)
    data = _with_rest(scene, {
        "schema_version": SCHEMA_VERSION,
        "name": scene.name,
        "requires": list(scene.requires),
        "image": {"width": int(scene.width), "height": int(scene.height), "samples": scene.samples,
                  "subpixel_bits": int(scene.subpixel_bits)},
        "background": _rows(scene.background),
        "ambient": _rows(scene.ambient),
        "camera": camera,
        "meshes": meshes,
        "lights": [{"type": _light_type(lt), **_plain(lt, files)} for lt in scene.lights],
    }, files, skip=("width", "height", "samples", "subpixel_bits"))
    return data, files.arrays


def write_scene(scene: Scene, directory: Path) -> Path:
    """Write ``scene.json`` (and its texture files) into ``directory``; returns its path."""
    data, files = scene_to_json(scene)
    for name, arr in files.items():
        np.save(directory / name, arr, allow_pickle=False)
    path = directory / "scene.json"
    path.write_text(json.dumps(data, allow_nan=False))
    return path


# --------------------------------------------------------------------------- reading outputs
def read_pfm(path: Path) -> np.ndarray:
    """A PFM image as float32, row 0 at the top (PFM stores the bottom row first)."""
    with open(path, "rb") as f:
        kind = f.readline().strip()
        if kind not in (b"PF", b"Pf"):
            raise ValueError(f"not a PFM file (header {kind[:10]!r}, expected PF or Pf)")
        dims = f.readline().split()
        scale = float(f.readline().strip())
        w, h = int(dims[0]), int(dims[1])
        ch = 3 if kind == b"PF" else 1
        data = np.frombuffer(f.read(), dtype="<f4" if scale < 0 else ">f4")
    if data.size != w * h * ch:
        raise ValueError(f"PFM {w}x{h}x{ch} needs {w * h * ch} floats, the file holds {data.size}")
    img = data.reshape((h, w, ch) if ch == 3 else (h, w))[::-1]
    return np.ascontiguousarray(img, dtype=np.float32)


def _load_image(out: Path, stem: str, shape: tuple[int, ...], required: bool) -> np.ndarray | None:
    npy, pfm = out / f"{stem}.npy", out / f"{stem}.pfm"
    path = npy if npy.exists() else pfm if pfm.exists() else None
    if path is None:
        if required:
            raise CandidateError(f"wrote no {stem}.npy (or {stem}.pfm) in the output directory")
        return None
    try:
        a = np.load(path, allow_pickle=False) if path.suffix == ".npy" else read_pfm(path)
    except Exception as e:  # noqa: BLE001 - any unreadable file is the candidate's error
        raise CandidateError(f"{path.name} is unreadable: {type(e).__name__}: {e}") from None
    if not isinstance(a, np.ndarray) or a.dtype.kind != "f":
        raise CandidateError(f"{path.name} has dtype {getattr(a, 'dtype', type(a).__name__)}, "
                             "expected float32")
    if a.shape != shape:
        axes = "(H, W, 3)" if len(shape) == 3 else "(H, W)"
        raise CandidateError(f"{path.name} has shape {a.shape}, expected {shape} {axes}")
    return a.astype(np.float32, copy=False)


def _tail(path: Path, n: int = STDERR_TAIL_LINES) -> str:
    try:
        text = path.read_text(errors="replace")
    except OSError:
        return ""
    lines = text.rstrip().splitlines()[-n:]
    return "\n".join(f"  | {line[:300]}" for line in lines)


def _kill_group(pgid: int) -> None:
    try:
        os.killpg(pgid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass


def _run_to_files(argv: list[str], timeout: float) -> tuple[int | None, bytes]:
    """Run ``argv`` with stdout to a temporary file: ``(exit status or None on timeout, stdout)``.

    Waiting for the process, not for EOF on a pipe, means a grandchild that keeps stdout
    open (or any descendant still running) cannot stall the caller; the program's process
    group is killed afterwards either way (and, sandboxed, every other process it left).
    """
    with tempfile.TemporaryFile() as so:
        p = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=so, stderr=subprocess.DEVNULL,
                             start_new_session=True)
        try:
            code: int | None = p.wait(timeout)
        except subprocess.TimeoutExpired:
            code = None
        finally:
            _kill_group(p.pid)
            p.wait()
            if SETTINGS["sweep"]:
                sweep_namespace()
        so.seek(0)
        return code, so.read(1 << 20)


def sweep_namespace() -> int:
    """Kill every process of this PID namespace but PID 1 (bubblewrap's init) and this one.

    Only for a worker in its own PID namespace (``SETTINGS["sweep"]``): whatever a program
    started, ``setsid`` or not, does not outlive its render. Returns how many were killed.
    """
    me, n = os.getpid(), 0
    if me != 2 or os.getppid() != 1:  # not bubblewrap's layout: never sweep a shared namespace
        return 0
    for d in os.listdir("/proc"):
        if d.isdigit() and int(d) not in (1, me):
            try:
                os.kill(int(d), signal.SIGKILL)
                n += 1
            except (ProcessLookupError, PermissionError):
                pass
    for _ in range(n):  # reap the ones that were our children
        try:
            if os.waitpid(-1, os.WNOHANG) == (0, 0):
                break
        except ChildProcessError:
            break
    return n


# --------------------------------------------------------------------------- reaper
_REAPER_CODE = """\
import os, signal, sys
pgid = 0
for line in sys.stdin:
    line = line.strip()
    pgid = int(line) if line.isdigit() else 0
if pgid:
    try:
        os.killpg(pgid, signal.SIGKILL)
    except OSError:
        pass
"""


class _Reaper:
    """A tiny process that kills the running candidate's process group if we die.

    The runner enforces its timeout by killing the worker process (SIGKILL): nothing in
    the worker runs after that, so the candidate (in its own session) would live on. The
    reaper reads process-group ids from a pipe only this process holds; at EOF (this
    process exited, however) it kills the last group that was still running.
    """

    def __init__(self) -> None:
        self.proc: subprocess.Popen | None = None
        try:
            self.proc = subprocess.Popen([sys.executable, "-I", "-c", _REAPER_CODE], stdin=subprocess.PIPE,
                                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                         start_new_session=True, text=True)
        except OSError:
            self.proc = None  # best effort: the per-render timeout still applies

    def watch(self, pgid: int) -> None:
        if self.proc is not None and self.proc.poll() is None:
            try:
                self.proc.stdin.write(f"{pgid}\n")
                self.proc.stdin.flush()
            except OSError:
                pass

    def close(self) -> None:
        if self.proc is None:
            return
        try:
            self.proc.stdin.write("0\n")
            self.proc.stdin.close()
            self.proc.wait(5)
        except (OSError, subprocess.TimeoutExpired):
            self.proc.kill()
        self.proc = None


# --------------------------------------------------------------------------- the renderer
class CommandRenderer(Renderer):
    """A candidate program speaking the command protocol (see the module docstring)."""

    name = "cmd"

    def __init__(self, command: str, timeout: float | None = None, handshake: bool = True) -> None:
        self.command = command
        self.argv = parse_command(command)
        env_t = SETTINGS["timeout"] if SETTINGS["timeout"] is not None else os.environ.get(TIMEOUT_ENV)
        self.timeout = float(timeout if timeout is not None else env_t if env_t else DEFAULT_TIMEOUT_S)
        self.capabilities = DEFAULT_CAPABILITIES
        self.capabilities_source = "default (no handshake)"
        self.extra_info: dict[str, str] = {}
        self._reaper: _Reaper | None = None
        self._missing = self._find_program()
        if handshake and not self._missing:
            self._handshake()

    def _find_program(self) -> str:
        prog = self.argv[0]
        if os.sep in prog:
            if not (os.path.isfile(prog) and os.access(prog, os.X_OK)):
                return f"program {prog!r} does not exist or is not executable (cwd {os.getcwd()})"
        elif shutil.which(prog) is None:
            return f"program {prog!r} not found on PATH"
        return ""

    def _handshake(self) -> None:
        why = ""
        try:
            code, out = _run_to_files([*self.argv, "--capabilities"], HANDSHAKE_TIMEOUT_S)
            if code is None:
                why = f"--capabilities took longer than {HANDSHAKE_TIMEOUT_S:g} s"
            elif code != 0:
                why = f"--capabilities exited with status {code}"
            else:
                data = json.loads(out.decode("utf-8", errors="replace"))
                if isinstance(data, dict):
                    if isinstance(data.get("name"), str) and data["name"]:
                        self.name = data["name"]
                    if isinstance(data.get("info"), dict):
                        self.extra_info = {str(k): str(v) for k, v in data["info"].items()}
                    if "conventions" in data:  # validated by the runner at start-up (a bad one exits 2)
                        self.conventions = data["conventions"]
                    data = data.get("capabilities")
                if not (isinstance(data, list) and all(isinstance(c, str) for c in data)):
                    why = "--capabilities did not print a JSON list of strings"
                else:
                    self.capabilities = frozenset(data)
                    self.capabilities_source = "handshake"
                    return
        except (OSError, ValueError) as e:
            why = f"--capabilities failed: {type(e).__name__}: {e}"
        self.capabilities_source = f"default ({why})"

    def availability(self) -> tuple[bool, str]:
        return (False, self._missing) if self._missing else (True, "")

    def info(self) -> dict[str, str]:
        return {"command": self.command, "capabilities": self.capabilities_source,
                "timeout_s": f"{self.timeout:g}", **self.extra_info}

    def render(self, scene: Scene) -> Frame:
        if self._missing:
            raise CandidateError(self._missing)
        if self._reaper is None and SETTINGS["reaper"]:
            self._reaper = _Reaper()
        tmp = Path(tempfile.mkdtemp(prefix="gfx-oracle-cmd-"))
        keep = SETTINGS["keep"] if SETTINGS["keep"] is not None else os.environ.get(KEEP_ENV, "") not in ("", "0")
        try:
            return self._render_in(scene, tmp, keep)
        finally:
            if not keep:
                shutil.rmtree(tmp, ignore_errors=True)

    def _render_in(self, scene: Scene, tmp: Path, keep: bool) -> Frame:
        out = tmp / "out"
        out.mkdir()
        scene_path = write_scene(scene, tmp)
        argv = [*self.argv, str(scene_path), str(out)]
        err_path = tmp / "stderr.txt"
        where = f" (files kept in {tmp})" if keep else ""
        with open(tmp / "stdout.txt", "wb") as so, open(err_path, "wb") as se:
            try:
                p = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=so, stderr=se,
                                     start_new_session=True)
            except OSError as e:
                raise CandidateError(f"cannot start {shlex.join(self.argv)}: {e}") from None
            if self._reaper is not None:
                self._reaper.watch(p.pid)
            try:
                code = p.wait(self.timeout)
            except subprocess.TimeoutExpired:
                code = None
            finally:
                _kill_group(p.pid)  # the program and anything it left running
                p.wait()
                if self._reaper is not None:
                    self._reaper.watch(0)
                if SETTINGS["sweep"]:
                    sweep_namespace()

        def fail(what: str) -> CandidateError:
            tail = _tail(err_path) or _tail(tmp / "stdout.txt")
            tail_text = f"\nlast lines of its stderr:\n{tail}" if tail else "\n(its stderr was empty)"
            return CandidateError(f"{what}{where}: {shlex.join(argv)}{tail_text}")

        if code is None:
            raise fail(f"timed out after {self.timeout:g} s (process group killed)")
        if code != 0:
            sig = f" (killed by signal {-code})" if code < 0 else ""
            raise fail(f"exited with status {code}{sig}")
        h, w = scene.height, scene.width
        try:
            color = _load_image(out, "color", (h, w, 3), required=True)
            depth = _load_image(out, "depth", (h, w), required=False)
            mask = _load_image(out, "mask", (h, w), required=False)
        except CandidateError as e:
            raise fail(str(e)) from None
        if depth is None and mask is None:
            raise fail("wrote neither depth.npy nor mask.npy (coverage is scored from one of them)")
        return Frame(color=color, depth=depth, aovs={} if mask is None else {"mask": mask})

    def close(self) -> None:
        if self._reaper is not None:
            self._reaper.close()
            self._reaper = None
