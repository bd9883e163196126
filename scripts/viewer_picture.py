#!/usr/bin/env python
"""A picture of ``ifg-warp view PATH`` from headless Chromium (what docs/viewer.png shows).

Examples::

    ifg-warp demo && python scripts/viewer_picture.py outputs/demo/grasps.npz docs/viewer.png --require lift pick_shake
    python scripts/viewer_picture.py datasets/mug /tmp/mug.png --unit 1 --pose pregrasp

Serves PATH with :func:`ifg_warp.viewer.view`, picks the unit, filters, grasp and pose, and writes the page as
:func:`ifg_warp.viewer.screenshot` sees it (the code path of the viewer's browser test), as a palette PNG.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], epilog=__doc__.split("\n\n", 1)[1],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("path", help="dataset folder or grasp file")
    ap.add_argument("out", type=Path, help="PNG file to write")
    ap.add_argument("--unit", type=int, default=0, help="unit index (datasets)")
    ap.add_argument("--require", nargs="*", default=(), help="tasks a shown grasp must pass (lift, pick_shake)")
    ap.add_argument("--grasp", type=int, default=None, help="grasp index (default: the first that passes)")
    ap.add_argument("--pose", default="grasp", help="pregrasp, grasp or squeeze")
    ap.add_argument("--size", type=int, nargs=2, default=(1100, 640), metavar=("W", "H"))
    ap.add_argument("--colours", type=int, default=128, help="palette size of the PNG (smaller files)")
    a = ap.parse_args(argv)

    from PIL import Image

    from ifg_warp.viewer import screenshot, view
    from ifg_warp.viewer.browser import DISMISS_NOTIFICATIONS

    v = view(a.path, port=8090)
    try:
        v.show(unit=a.unit, require=tuple(a.require), pose=a.pose)
        if a.grasp is not None:
            v.show(grasp=a.grasp)
        shot = screenshot(v.url, a.out, size=tuple(a.size), script=DISMISS_NOTIFICATIONS)
    finally:
        v.stop()
    Image.open(shot.path).convert("RGB").quantize(a.colours, method=Image.Quantize.MEDIANCUT).save(shot.path, optimize=True)
    print(f"{shot.path}: {shot.path.stat().st_size / 1024:.0f} KiB, {shot.seconds:.1f} s; the page requested "
          f"{', '.join(shot.page_requests)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
