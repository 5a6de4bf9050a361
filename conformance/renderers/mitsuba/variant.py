"""Which Mitsuba variant this process renders with, and importing Mitsuba in it.

``llvm_ad_rgb`` when libLLVM 19 is found and a child process renders with it
(``DRJIT_LIBLLVM_PATH`` is set before Dr.Jit is imported; older Debian libLLVM abort the
process in kernel compilation, hence the child), else ``scalar_rgb``;
``GFX_ORACLE_MITSUBA_VARIANT`` forces a variant. Decided once per process
(:func:`choose_variant`). :func:`import_mitsuba` imports mitsuba and drjit, sets the
variant and registers the adapter's Python plugins (:mod:`.plugins`) in it. Importing
this module imports neither.
"""

from __future__ import annotations

import glob
import importlib.util
import os
import subprocess
import sys
from typing import Any

from conformance.renderers.base import RendererUnavailable

VARIANT_ENV = "GFX_ORACLE_MITSUBA_VARIANT"
LLVM_VARIANT = "llvm_ad_rgb"
SCALAR_VARIANT = "scalar_rgb"
INSTALL_HINT = (
    "install Mitsuba 3 with `pip install 'gfx-oracle[mitsuba]'` (mitsuba>=3.5, drjit>=1.0); "
    "for the fast llvm_ad_rgb variant also the Debian package libllvm19"
)
#: Where libLLVM 19 is looked for (any architecture directory under /usr/lib).
LIBLLVM19_PATTERNS = (
    "/usr/lib/llvm-19/lib/libLLVM.so.19*",
    "/usr/lib/llvm-19/lib/libLLVM-19.so*",
    "/usr/lib/*/libLLVM.so.19*",
    "/usr/lib/*/libLLVM-19.so*",
    "/usr/lib/libLLVM.so.19*",
    "/usr/lib/libLLVM-19.so*",
)

# The variant decision, once per process.
_VARIANT: tuple[str, str, str | None] | None = None

_PROBE = """
import mitsuba as mi, drjit as dr
mi.set_variant({variant!r})
x = dr.minimum(mi.Float([1.0, 2.0, 3.0]), mi.Float(2.5)) + dr.maximum(mi.Float(0.5), 1.0)
dr.eval(x)
s = mi.load_dict({{'type': 'scene', 'integrator': {{'type': 'direct'}},
    's': {{'type': 'sphere'}}, 'l': {{'type': 'point', 'position': [0, 0, 3]}}, 'sensor': {{'type': 'perspective',
    'film': {{'type': 'hdrfilm', 'width': 4, 'height': 4}}}}}})
img = mi.render(s, spp=1)
dr.eval(img)
print('ok')
"""


def find_libllvm19() -> str | None:
    """Path of a libLLVM 19 shared library under /usr/lib, or None."""
    for pattern in LIBLLVM19_PATTERNS:
        for path in sorted(glob.glob(pattern)):
            if os.path.isfile(path):
                return os.path.realpath(path)
    return None


def _probe_variant(variant: str, env: dict[str, str]) -> tuple[bool, str]:
    """Try a variant in a child process (a bad libLLVM aborts the process, not raises)."""
    try:
        r = subprocess.run([sys.executable, "-c", _PROBE.format(variant=variant)],
                           env=env, capture_output=True, text=True, timeout=120)
    except (OSError, subprocess.TimeoutExpired) as e:
        return False, f"probe of {variant} failed: {e}"
    if r.returncode != 0:
        tail = (r.stderr or r.stdout).strip().splitlines()[-1:] or [f"exit {r.returncode}"]
        return False, f"probe of {variant} exited with {r.returncode}: {tail[0]}"
    return True, ""


def choose_variant() -> tuple[str, str, str | None]:
    """``(variant, reason, libllvm_path)``, decided once per process.

    ``GFX_ORACLE_MITSUBA_VARIANT`` forces a variant. Otherwise ``llvm_ad_rgb`` when libLLVM
    19 is found and a child process renders with it, else ``scalar_rgb``. Sets
    ``DRJIT_LIBLLVM_PATH`` for the llvm variant (unless already set).
    """
    global _VARIANT
    if _VARIANT is not None:
        return _VARIANT
    forced = os.environ.get(VARIANT_ENV, "").strip()
    preset = os.environ.get("DRJIT_LIBLLVM_PATH")
    lib = preset if preset and os.path.isfile(preset) else find_libllvm19()
    if forced:
        if forced.startswith("llvm") and lib and not preset:
            os.environ["DRJIT_LIBLLVM_PATH"] = lib
        _VARIANT = (forced, f"forced by {VARIANT_ENV}={forced}", lib)
        return _VARIANT
    if importlib.util.find_spec("mitsuba") is None:
        _VARIANT = (SCALAR_VARIANT, "mitsuba is not installed", None)
        return _VARIANT
    if lib is None:
        _VARIANT = (SCALAR_VARIANT, "libLLVM 19 not found under /usr/lib (install the Debian "
                    "package libllvm19 for llvm_ad_rgb); using scalar_rgb", None)
        return _VARIANT
    env = dict(os.environ, DRJIT_LIBLLVM_PATH=lib)
    ok, why = _probe_variant(LLVM_VARIANT, env)
    if not ok:
        _VARIANT = (SCALAR_VARIANT, f"libLLVM 19 found at {lib} but {why}; using scalar_rgb",
                    None)
        return _VARIANT
    if not preset:
        os.environ["DRJIT_LIBLLVM_PATH"] = lib
    how = "DRJIT_LIBLLVM_PATH already set" if preset else "DRJIT_LIBLLVM_PATH set"
    if "drjit" in sys.modules and not preset:
        how += " (after drjit was imported: it may not take effect)"
    _VARIANT = (LLVM_VARIANT, f"libLLVM 19 found at {lib} ({how})", lib)
    return _VARIANT


def import_mitsuba() -> tuple[Any, Any]:
    """``(mi, dr)``: mitsuba and drjit imported (after the variant decision), the variant set
    and the adapter's plugins registered in it (:func:`.plugins.register`)."""
    variant, _, _ = choose_variant()
    try:
        import drjit as dr
        import mitsuba as mi
    except Exception as e:  # ImportError, or a broken native library
        raise RendererUnavailable(f"mitsuba cannot be imported ({type(e).__name__}: {e}); "
                                  f"{INSTALL_HINT}") from e
    rgb = [v for v in mi.variants() if v.endswith("_rgb")]
    if variant not in rgb:
        raise RendererUnavailable(
            f"Mitsuba variant {variant!r} is not an RGB variant of this build (the adapter "
            f"needs one of {', '.join(rgb)}); unset {VARIANT_ENV} or pick one of these")
    if mi.variant() != variant:
        mi.set_variant(variant)
    from conformance.renderers.mitsuba.plugins import register

    register(mi, variant)
    return mi, dr
