"""CPU time of judging the oracle's own frames of every scene against their references.

    python tests/benchmarks/judging_cost.py [--profile FILE] [--repeat N]

loads every scene, its reference (golden, else a live render) and an oracle render
outside the timing, then times ``conformance.judging.judge.judge`` over all pairs with
``time.process_time`` (``--repeat``: judge all pairs N times, as a run with N renderers
judges each scene N times; the first pass includes the first-call imports).
``--profile``: also write a cProfile of the judging to FILE.
"""

from __future__ import annotations

import argparse
import cProfile
import time

from conformance.judging.judge import judge, reference
from conformance.scene import load_scene, scene_names
from oracle.pipeline import render


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--profile", default=None)
    ap.add_argument("--repeat", type=int, default=1)
    a = ap.parse_args(argv)
    pairs = []
    for name in scene_names():
        sf = load_scene(name)
        g, _ = reference(sf)
        pairs.append((sf, render(sf.scene), g))
    prof = cProfile.Profile() if a.profile else None
    for i in range(a.repeat):
        t0 = time.process_time()
        if prof:
            prof.enable()
        verdicts = [judge(sf, "oracle", frame, g)[0] for sf, frame, g in pairs]
        if prof:
            prof.disable()
        print(f"pass {i + 1}: judged {len(pairs)} pairs in {time.process_time() - t0:.2f} s CPU "
              f"({verdicts.count('pass')} pass)")
    if prof:
        prof.dump_stats(a.profile)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
