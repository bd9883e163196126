"""``ifg-warp view PATH``: serve the interactive 3-D view of a dataset folder or a grasp file until Ctrl-C."""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from typing import Annotated

import tyro

from .app import DEFAULT_PORT


@dataclass
class ViewCommand:
    """Open an interactive 3-D view in the browser of a dataset folder (`ifg-warp dataset`) or a grasp file
    (grasps.npz of `ifg-warp demo` / `optimize` / `generate`): the object and its region, the hand at pregrasp /
    grasp / squeeze, the contacts, each grasp's labels and failure reasons, filters by task success. Serves until
    Ctrl-C."""

    path: Annotated[str, tyro.conf.arg(metavar="PATH"), tyro.conf.Positional] = ""
    """dataset folder (with manifest.json) or grasp file (.npz)"""
    mesh: Annotated[str | None, tyro.conf.arg(metavar="MESH")] = None
    """a grasp file's mesh, when the file it records is not there (read with the units, scale and up axis the
    grasp file records)"""
    evaluation: Annotated[str | None, tyro.conf.arg(metavar="EVALUATION_NPZ")] = None
    """a grasp file's simulation outcomes (default: evaluation.npz beside it)"""
    host: str = "127.0.0.1"
    """address the web server listens on (0.0.0.0: every interface, to view from another machine)"""
    port: int = DEFAULT_PORT
    """port of the web server (a busy one moves to the next free port)"""
    open: bool = True
    """open the page in the default web browser (--no-open: print its address only)"""
    device: Annotated[str | None, tyro.conf.arg(metavar="DEVICE")] = None
    """Warp device of the mesh's signed distance (default: $IFG_WARP_DEVICE, else cpu)"""
    debug: tyro.conf.FlagCreatePairsOff[bool] = False
    """on an error, show the full traceback instead of one line"""


def run_view(cmd: ViewCommand) -> dict:
    """Run ``ifg-warp view``: serve until Ctrl-C, then stop; returns what was served (the address, the units)."""
    from .app import view
    from .data import ViewerError

    if not cmd.path:
        raise ViewerError("give the PATH: a dataset folder of `ifg-warp dataset` or a grasp file (.npz)")
    v = view(cmd.path, mesh=cmd.mesh, evaluation=cmd.evaluation, host=cmd.host, port=cmd.port,
             open_browser=cmd.open, device=cmd.device)
    print(f"ifg-warp view: {cmd.path} ({len(v.units)} unit{'s' if len(v.units) != 1 else ''}) at {v.url} "
          "(Ctrl-C stops)", file=sys.stderr, flush=True)
    try:
        while True:
            time.sleep(0.2)
    except KeyboardInterrupt:
        pass
    finally:
        v.stop()
    return {"url": v.url, "units": [u.title for u in v.units]}
