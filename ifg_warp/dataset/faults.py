"""The crash-test hooks of the dataset engine. With ``IFG_WARP_DATASET_KILL_AT=K`` in the environment the process
kills itself (SIGKILL, no clean-up) at its K-th write step (:func:`write_step`), so a test can stop a run at a
chosen point between writing a shard, renaming it and updating the manifest; with
``IFG_WARP_DATASET_CRASH_UNIT=<unit_id>`` the process that starts computing that unit kills itself
(:func:`unit_start`), so a test can lose a worker mid-run. Unset (the normal case) they do nothing."""

from __future__ import annotations

import os
import signal

#: the environment variable that arms the write-step hook
KILL_AT_ENV = "IFG_WARP_DATASET_KILL_AT"
#: the environment variable that arms the unit hook (a unit id)
CRASH_UNIT_ENV = "IFG_WARP_DATASET_CRASH_UNIT"

#: write steps taken so far in this process
_steps = [0]


def write_step(name: str) -> None:
    """Count one write step (``name`` says which: shard-partial, shard-closed, shard-renamed, manifest-written,
    manifest-renamed); at the armed count, SIGKILL this process."""
    at = os.environ.get(KILL_AT_ENV)
    if not at:
        return
    _steps[0] += 1
    if _steps[0] == int(at):
        os.kill(os.getpid(), signal.SIGKILL)


def unit_start(unit_id: str) -> None:
    """A unit starts computing; SIGKILL this process when it is the armed unit."""
    if os.environ.get(CRASH_UNIT_ENV) == unit_id:
        os.kill(os.getpid(), signal.SIGKILL)
