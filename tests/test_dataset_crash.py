"""Crash safety of ``ifg-warp dataset``: runs killed (SIGKILL) at 10 random write steps, each resumed by the next,
give the same dataset as one uninterrupted run: nothing lost, nothing duplicated, no corrupt shard.

The kill points come from the writer's crash-test hook (``IFG_WARP_DATASET_KILL_AT=K``: the process SIGKILLs itself
at its K-th write step: halfway through a shard, after the shard is closed, after its rename, after the manifest's
temporary file, after the manifest's rename), so every window between the writes is hit; the dataset is the tiny
one without simulation (``evaluate: false``) so that each run is a few seconds.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys

import numpy as np
import pytest

from dataset_helpers import assert_same_dataset, tiny_cfg, write_config
from ifg_warp.dataset import build_dataset, read_shard
from ifg_warp.dataset.faults import KILL_AT_ENV

#: write steps per unit (shard partial, closed, renamed; manifest written, renamed) and of a run's start
STEPS_PER_UNIT, START_STEPS = 5, 2


def run_cli(cfg_file, kill_at: int | None) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != KILL_AT_ENV}
    if kill_at is not None:
        env[KILL_AT_ENV] = str(kill_at)
    return subprocess.run([sys.executable, "-m", "ifg_warp.cli", "dataset", str(cfg_file), "--no-progress"],
                          env=env, capture_output=True, text=True, timeout=300)


def check_folder_is_sound(out) -> dict:
    """After a kill: the manifest reads, every finished unit's shard reads, every shard on disk is complete."""
    man = json.loads((out / "manifest.json").read_text())
    for p in (out / "shards").glob("*.h5"):
        read_shard(p, p.stem)  # no corrupt or partial shard under its final name
    for uid, rec in man["units"].items():
        if rec["state"] == "done":
            assert len(read_shard(out / rec["shard"], uid)) == rec["n_grasps"]
    return man


@pytest.mark.slow
def test_ten_sigkills_then_resume_equal_one_uninterrupted_run(tmp_path):
    whole = tmp_path / "whole"
    build_dataset(tiny_cfg(whole))
    out = tmp_path / "killed"
    cfg_file = write_config(tmp_path / "ds.yaml", out)
    rng = np.random.default_rng(20240611)
    # every window of the start and of a unit once (in random order), then two more at random
    window = START_STEPS + STEPS_PER_UNIT + 1
    points = [*rng.permutation(np.arange(1, window + 1)), *rng.integers(1, window + 1, size=10 - window)]
    kills, done_after = [], []
    for k in map(int, points):
        r = run_cli(cfg_file, k)
        assert r.returncode == -signal.SIGKILL, (k, r.returncode, r.stderr[-2000:])
        kills.append(k)
        man = check_folder_is_sound(out)
        done_after.append(sum(rec["state"] == "done" for rec in man["units"].values()))
    assert done_after[-1] < 12, "the runs finished before the tenth kill: the test killed too late"
    assert len(kills) == 10 and set(kills) == set(range(1, window + 1))
    r = run_cli(cfg_file, None)
    assert r.returncode == 0, r.stderr[-2000:]
    summary = json.loads(r.stdout)
    assert summary["done"] == 12 and summary["failed"] == 0 and summary["grasps"] == 48
    assert_same_dataset(whole, out)
    # nothing was computed twice into the final data, and the manifest counts every grasp once
    man = json.loads((out / "manifest.json").read_text())
    assert sum(r["n_grasps"] for r in man["units"].values()) == 48
