#!/usr/bin/env python3
"""mini_raster over the command protocol: reads only the scene JSON, no gfx-oracle imports.

    cmd_render.py [--bug=pixel_corner|affine] --capabilities
    cmd_render.py [--bug=pixel_corner|affine] SCENE.json OUTPUT_DIR

writes OUTPUT_DIR/color.npy (float32 H x W x 3 linear RGB, row 0 at the top),
depth.npy (float32 H x W eye depth, inf where empty) and mask.npy (float32 H x W).
The protocol is described in the README, "The command protocol".
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

USAGE = "usage: cmd_render.py [--bug=pixel_corner|affine] (--capabilities | SCENE.json OUTPUT_DIR)"


def main(argv: list[str]) -> int:
    # the core sits next to this script; it imports NumPy only
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import mini_raster_core as core
    import numpy as np

    bug = ""
    args = []
    for a in argv:
        if a.startswith("--bug="):
            bug = a.split("=", 1)[1]
        else:
            args.append(a)
    if args == ["--capabilities"]:
        print(json.dumps({"name": "mini-cmd" + (f"-{bug}" if bug else ""), "capabilities": list(core.CAPABILITIES),
                          "info": {"core": "mini_raster_core", "bug": bug or "none"}}))
        return 0
    if len(args) != 2:
        print(USAGE, file=sys.stderr)
        return 2
    scene = json.loads(Path(args[0]).read_text())
    if scene.get("schema_version") != 1:
        print(f"cmd_render.py: scene schema_version {scene.get('schema_version')!r}, expected 1", file=sys.stderr)
        return 2
    color, depth, mask = core.render(scene, bug=bug)
    out = Path(args[1])
    np.save(out / "color.npy", color)
    np.save(out / "depth.npy", depth)
    np.save(out / "mask.npy", mask)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
