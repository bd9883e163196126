"""The Ray backend of the dataset engine on a real local Ray instance (2 CPUs, started once for the module): the
same dataset as the local backend for the same seeds (shards array for array, manifests equal), the driver's Warp
kernel cache forwarded to the workers, a unit that fails in a worker and a worker that dies recorded failed while the
others finish, a rerun and --status after a Ray run, and the one-line error of an address that cannot be reached.
Skipped without Ray (``pip install "ifg-warp[ray]"``)."""

from __future__ import annotations

import json
import logging
import os
import socket

import pytest

from dataset_helpers import assert_same_dataset, tiny_cfg, write_config
from ifg_warp.cli import main
from ifg_warp.dataset import DatasetCfg, RayCfg, build_dataset, plan_units, read_shard
from ifg_warp.dataset.faults import CRASH_UNIT_ENV
from ifg_warp.dataset.ray_backend import RayRunner

ray = pytest.importorskip("ray")


#: the unit whose worker dies (SIGKILL) in these tests: the mug's handle with seed 7, used by no other test here
CRASH = {"objects": ["builtin:mug"], "prompts": ["handle"], "scales": [1.0], "seeds": [7]}


@pytest.fixture(scope="module", autouse=True)
def ray_instance(tmp_path_factory):
    """One local Ray instance for the module, started without WARP_CACHE_PATH in its environment (the workers get
    it only as the driver forwards it); the runs below connect to it (this process's connection). The crash hook is
    armed for the :data:`CRASH` unit, for the workers only (set after Ray started, as the cache path is)."""
    cache = os.environ.pop("WARP_CACHE_PATH", None)
    try:
        ray.init(address="local", num_cpus=2, include_dashboard=False, logging_level=logging.WARNING,
                 log_to_driver=False)
    finally:
        if cache is not None:
            os.environ["WARP_CACHE_PATH"] = cache
    (crash,) = plan_units(tiny_cfg(tmp_path_factory.mktemp("crash"), **CRASH))
    os.environ[CRASH_UNIT_ENV] = crash.unit_id
    yield crash.unit_id
    del os.environ[CRASH_UNIT_ENV]
    ray.shutdown()


def load_cfg(path) -> DatasetCfg:
    return DatasetCfg.from_yaml(path)


def test_tasks_get_the_drivers_warp_cache_and_hooks(tmp_path, ray_instance):
    runner = RayRunner(tiny_cfg(tmp_path), RayCfg())
    assert not runner.started and runner.gpus == 0  # this process's connection, CPU tasks
    opts = runner.task_options()
    assert opts["num_cpus"] == 1 and opts["num_gpus"] == 0 and opts["max_retries"] == 1

    def env():
        return {k: os.environ.get(k) for k in ("WARP_CACHE_PATH", CRASH_UNIT_ENV)}

    seen = ray.get(ray.remote(env).options(**opts).remote())
    assert seen == {"WARP_CACHE_PATH": os.environ["WARP_CACHE_PATH"], CRASH_UNIT_ENV: ray_instance}
    runner.close()
    assert ray.is_initialized()  # closing a runner leaves a connection it did not make


@pytest.mark.slow
def test_ray_builds_the_local_dataset(tmp_path, capsys):
    """docs/dataset.md's example config, simulated, on two built-in objects: every array and attribute but the
    timings equal."""
    cfg_file = write_config(tmp_path / "ds.yaml", tmp_path / "ray", objects=["builtin:mug", "builtin:hammer"],
                            prompts=["handle"], scales=[1.0], seeds=[0], n_views=8, n_grasps=4, evaluate=True,
                            keep_invalid=True, perturbations=1, optimize={"n_iters": 20, "refine_iters": 0},
                            sim={"object": {"decompose": "never"}})
    local = build_dataset(load_cfg(cfg_file).override(out=str(tmp_path / "local")))
    assert local["done"] == 2 and local["backend"] == "local"
    assert main(["dataset", str(cfg_file), "--backend", "ray", "--no-progress"]) == 0
    out = capsys.readouterr().out
    summary = json.JSONDecoder().raw_decode(out[out.index("{\n"):])[0]  # Ray's notes of a shared connection aside
    assert summary["backend"] == "ray" and summary["device"] == "cpu" and summary["gpus_per_task"] == 0
    assert summary["done"] == 2 and summary["grasps"] == local["grasps"] == 8 and summary["cluster"]["CPU"] == 2
    assert_same_dataset(tmp_path / "local", tmp_path / "ray")


def test_failures_under_ray_are_recorded_and_the_rest_finish(tmp_path, capsys, ray_instance):
    """A mesh that does not load fails in its worker with the local error line; a worker that dies (SIGKILL while
    computing its unit) fails its unit with the Ray error; the others finish; a rerun resumes, --status reports."""
    (tmp_path / "broken.obj").write_text("v 0 0 0\nthis is no mesh\n")
    objects = ["builtin:mug", str(tmp_path / "broken.obj")]
    cfg_file = write_config(tmp_path / "ds.yaml", tmp_path / "ray", objects=objects, prompts=["handle"],
                            scales=[1.0], seeds=[0, 7])
    units = plan_units(load_cfg(cfg_file))
    assert units[1].unit_id == ray_instance  # the mug with seed 7: its worker dies
    # the units of seed 0 in this process (the crashing one would end it)
    local = build_dataset(load_cfg(cfg_file).override(out=str(tmp_path / "local"), seeds=[0]))
    assert (local["done"], local["failed"]) == (1, 1)

    s = build_dataset(load_cfg(cfg_file), backend="ray", ray=RayCfg(max_retries=0))
    assert (s["done"], s["failed"], s["pending"], s["failed_now"], s["ran"]) == (1, 3, 0, 3, 4)
    man = json.loads((tmp_path / "ray" / "manifest.json").read_text())["units"]
    ref = json.loads((tmp_path / "local" / "manifest.json").read_text())["units"]
    assert [man[u.unit_id]["state"] for u in units] == ["done", "failed", "failed", "failed"]
    assert man[units[1].unit_id]["error"].startswith("worker: ") and "Error" in man[units[1].unit_id]["error"]
    for u in (units[0], units[2]):  # seed 0 of each object, as the local backend wrote it
        assert man[u.unit_id] == ref[u.unit_id]
    assert ref[units[2].unit_id]["error"].startswith("load: ObjectMeshError")
    assert man[units[3].unit_id]["error"] == ref[units[2].unit_id]["error"]
    assert sorted(p.name for p in (tmp_path / "ray" / "shards").iterdir()) == [f"{units[0].unit_id}.h5"]
    a, b = (read_shard(d / "shards" / f"{units[0].unit_id}.h5") for d in (tmp_path / "ray", tmp_path / "local"))
    assert sorted(a.arrays) == sorted(b.arrays)
    assert all(a.arrays[k].tobytes() == b.arrays[k].tobytes() for k in a.arrays)

    again = build_dataset(load_cfg(cfg_file), backend="ray")  # a rerun: nothing to run, the failed units stay
    assert (again["ran"], again["done"], again["failed"]) == (0, 1, 3)
    assert main(["dataset", str(cfg_file), "--status"]) == 0
    out = capsys.readouterr().out
    assert "1/4 units done, 3 failed, 0 pending" in out
    assert f"failed {units[1].unit_id} (mug / handle / x1 / seed 7, 1 attempts): worker: " in out


def test_an_address_that_cannot_be_reached_is_one_line(tmp_path, capsys):
    with socket.socket() as sock:  # a port nothing listens on
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    cfg_file = write_config(tmp_path / "ds.yaml", tmp_path / "ds")
    for address in (f"127.0.0.1:{port}", f"ray://127.0.0.1:{port}"):
        assert main(["dataset", str(cfg_file), "--backend", "ray", "--address", address]) == 1
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith(f"ifg-warp: error: cannot connect to the Ray cluster at "
                                                   f"'{address}'"), err
    assert not (tmp_path / "ds" / "manifest.json").exists()
