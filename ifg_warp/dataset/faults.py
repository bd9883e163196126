"""The crash-test hook of the dataset writer: with ``IFG_WARP_DATASET_KILL_AT=K`` in the environment the process
kills itself (SIGKILL, no clean-up) at its K-th write step (:func:`write_step`), so a test can stop a run at a
chosen point between writing a shard, renaming it and updating the manifest. Unset (the normal case) it does
nothing."""

from __future__ import annotations

import os
import signal

#: the environment variable that arms the hook
KILL_AT_ENV = "IFG_WARP_DATASET_KILL_AT"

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
