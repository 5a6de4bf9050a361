"""Load-time budgets: what a scene may cost before anything big is allocated.

Every budget is derived from the memory a render worker may use,
``GFX_ORACLE_WORKER_MEMORY_GB`` (default 8 GiB, the runner's address-space cap), and
from costs measured on the oracle (numbers in docs/SCENE_FORMAT.md, "Limits and
budgets"). A scene over a budget is refused when it loads, with the numbers, instead
of running out of memory or time in a render, a golden regeneration or the judge.
"""

from __future__ import annotations

import os

#: Accepted values of ``GFX_ORACLE_WORKER_MEMORY_GB`` (GiB).
MEMORY_GB_RANGE = (0.25, 4096.0)


def _memory_gb(text: str | None) -> tuple[float, str]:
    """(GiB, problem): the worker memory from the environment variable's text; the default
    8 and a message when the text is not a number in :data:`MEMORY_GB_RANGE`."""
    if text is None or not text.strip():
        return 8.0, ""
    try:
        gb = float(text)
    except ValueError:
        gb = float("nan")
    lo, hi = MEMORY_GB_RANGE
    if not lo <= gb <= hi:
        return 8.0, f"GFX_ORACLE_WORKER_MEMORY_GB must be a number of GiB in [{lo:g}, {hi:g}], got {text!r}"
    return gb, ""


_GB, MEMORY_ENV_PROBLEM = _memory_gb(os.environ.get("GFX_ORACLE_WORKER_MEMORY_GB"))
#: Memory of one render worker (bytes); the runner caps a worker's address space at this.
WORKER_MEMORY_BYTES = int(_GB * 2**30)

#: Peak bytes the oracle allocates per sample (color, depth, z-buffer and primitive id per
#: sample, per-sample AOVs and shading temporaries). Measured with tracemalloc at ssaa4:
#: 222 (msaa16) to 727 (normal mapping) bytes per sample at 49-68 % coverage, so about
#: 1070 at full coverage; 1280 leaves a margin.
BYTES_PER_SAMPLE = 1280

#: Samples one render may take: width x height x samples per pixel, and for a scene with a
#: band-limited reference, width x height x 64 (6.7 million at 8 GiB; the largest canonical
#: scene takes 1.2 million).
SAMPLE_BUDGET = WORKER_MEMORY_BYTES // BYTES_PER_SAMPLE

#: Peak bytes per shadow-map texel (depth-only pass): measured 58-59 bytes with the map
#: fully covered (20 where mostly empty), 64 with a margin. Shadow maps share the render's
#: memory: samples x BYTES_PER_SAMPLE + shadow texels x this must fit the worker.
BYTES_PER_SHADOW_TEXEL = 64

#: Peak bytes per texel while a texture is made and sampled: decoding (16-bit RGBA, 8 B),
#: float64 RGB and its sRGB decode temporaries (~100 B measured), the mip pyramid (+1/3).
BYTES_PER_TEXEL = 128

#: Texels of all textures and environment images of a scene together. A scene is held by
#: the loading process and a copy is sent to every worker, so a quarter of the worker's
#: memory: 2^24 texels (4096^2) at 8 GiB.
TEXEL_BUDGET = WORKER_MEMORY_BYTES // (4 * BYTES_PER_TEXEL)

#: Bilinear height lookups an ``ao_bumps`` texture may take to generate: width x height x
#: 16 directions x (2 width / checks) steps. Measured 53-74 ns per lookup, so 2^27 is about
#: 7-10 s; the canonical ``ao_map`` takes 16.8 million (1.2 s).
AO_LOOKUP_BUDGET = 2**27

#: Grid points times expression nodes an ``implicit`` mesh may evaluate: resolution^3 x
#: nodes. Measured about 80 ns per point and node and 80 + 16 x depth bytes per grid point,
#: so 2^28 is about 20 s (the canonical implicit scenes take at most 96^3 x 5 = 4.4 million).
IMPLICIT_EVAL_BUDGET = 2**28

#: Bytes per grid point of an ``implicit`` mesh: the grid and field (measured 80 for one
#: shape, 112 for a 7-node expression 3 calls deep), plus 16 per level of nesting for the
#: intermediate fields held while the deeper arguments are evaluated. resolution^3 x this
#: must fit half the worker's memory.
IMPLICIT_BYTES_PER_POINT = 80
IMPLICIT_BYTES_PER_LEVEL = 16


MEMORY_BASIS = "derived from the worker memory GFX_ORACLE_WORKER_MEMORY_GB = " \
    f"{WORKER_MEMORY_BYTES / 2**30:g} GiB"
HALF_MEMORY_BASIS = f"half the worker memory GFX_ORACLE_WORKER_MEMORY_GB = {WORKER_MEMORY_BYTES / 2**30:g} GiB"
TIME_BASIS = "a few seconds of loading at the measured rate"


def over(what: str, value: int, budget: int, basis: str, hint: str) -> str:
    """The message of a budget that ``value`` exceeds (``basis``: where the budget comes from)."""
    return f"{what} = {value:,} exceeds the budget of {budget:,} ({basis}; docs/SCENE_FORMAT.md); {hint}"
