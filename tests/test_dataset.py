"""The dataset engine in-process on tiny configs: the units and their ids, the shard format, resuming, failure
isolation (a mesh that does not load, a full disk, a unit that raises), --retry-failed, --status, the one-line
errors, the torch Dataset with DataLoader workers, and one full chain with the Newton simulation."""

from __future__ import annotations

import errno
import json

import numpy as np
import pytest
import yaml

from dataset_helpers import assert_same_dataset, tiny_cfg, write_config
from ifg_warp.cli import main
from ifg_warp.dataset import (FIELDS, DatasetCfg, DatasetCfgError, DatasetError, RayCfg, build_dataset,
                              dataset_status, plan_units, read_shard)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """The tiny dataset (12 units, no simulation), built once."""
    out = tmp_path_factory.mktemp("tiny") / "ds"
    summary = build_dataset(tiny_cfg(out))
    return out, summary


def test_units_are_the_grid_with_stable_ids(tmp_path):
    cfg = tiny_cfg(tmp_path / "ds")
    units = plan_units(cfg)
    assert len(units) == 12 and len({u.unit_id for u in units}) == 12
    assert [(u.prompt, u.scale, u.seed) for u in units[:4]] == [("handle", 1.0, 0), ("handle", 1.0, 1),
                                                               ("handle", 1.0, 2), ("handle", 0.9, 0)]
    # the ids depend on the content and the unit, not on the folder or the order of the grid
    again = plan_units(tiny_cfg(tmp_path / "elsewhere", seeds=[2, 1, 0]))
    assert {u.unit_id for u in again} == {u.unit_id for u in units}
    assert units[0].mesh.object_id == "mug" and len(units[0].mesh.file_sha256) == 64


def test_a_tiny_dataset_holds_every_documented_field(tiny):
    out, summary = tiny
    assert summary["done"] == 12 and summary["failed"] == 0 and summary["grasps"] == 48
    man = json.loads((out / "manifest.json").read_text())
    assert all(r["state"] == "done" and r["n_grasps"] == 4 for r in man["units"].values())
    assert DatasetCfg.from_yaml(out / "config.yaml").n_grasps == 4
    uid, rec = next(iter(man["units"].items()))
    s = read_shard(out / rec["shard"], uid)
    documented = {k.split("/<")[0] for k in FIELDS if not k.startswith("eval/")}
    assert documented <= {k.split("/")[0] if k.startswith("energy_terms/") else k for k in s.arrays}
    assert s.arrays["wrist_rot"].shape == (4, 3, 3) and s.arrays["grasp_q"].shape == (4, 16)
    assert sorted(s.arrays["joint_names"], key=int) == [str(i) for i in range(16)]
    assert s.attrs["object_id"] == "mug" and s.attrs["prompt"] == "handle" and s.attrs["seed"] == 0
    assert s.attrs["versions"]["ifg-warp"] and s.attrs["device"] == "cpu" and "out" not in yaml.safe_load(s.attrs["config"])
    assert s.arrays["region_faces"].dtype == np.int64 and len(s.arrays["region_faces"]) > 0


def test_a_rerun_skips_finished_units_and_the_settings_are_pinned(tiny):
    out, _ = tiny
    again = build_dataset(tiny_cfg(out))
    assert again["ran"] == 0 and again["done"] == 12
    with pytest.raises(DatasetError, match="other settings"):
        build_dataset(tiny_cfg(out, n_grasps=5))


def test_a_deleted_shard_is_recomputed_identically(tiny, tmp_path):
    import shutil

    out, _ = tiny
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    victim = sorted((copy / "shards").iterdir())[3]
    victim.unlink()
    (copy / "shards" / "stray.h5.tmp").write_bytes(b"half a shard")
    again = build_dataset(tiny_cfg(copy))
    assert again["ran"] == 1 and victim.is_file()
    assert_same_dataset(out, copy)


def test_failures_are_isolated_recorded_and_retried(tmp_path, monkeypatch, capsys):
    import ifg_warp.dataset.shards as shards
    import ifg_warp.dataset.work as work

    (tmp_path / "broken.obj").write_text("v 0 0 0\nthis is no mesh\n")
    cfg_file = write_config(tmp_path / "ds.yaml", tmp_path / "ds", objects=["builtin:mug", str(tmp_path / "broken.obj")],
                            prompts=["handle"], scales=[1.0], seeds=[0, 1, 2])
    units = plan_units(DatasetCfg.from_yaml(cfg_file))
    real_compute, real_step = work.compute_unit, shards.write_step

    def compute(cfg, unit, device=None):  # the second mug unit raises once
        if unit.unit_id == units[1].unit_id and not (tmp_path / "raised").exists():
            (tmp_path / "raised").touch()
            raise RuntimeError("a unit that raises")
        return real_compute(cfg, unit, device)

    def step(name):  # the third mug unit meets a full disk once, halfway through its shard
        if name == "shard-partial" and not (tmp_path / "full").exists() and (tmp_path / "raised").exists():
            (tmp_path / "full").touch()
            raise OSError(errno.ENOSPC, "No space left on device")
        real_step(name)

    monkeypatch.setattr(work, "compute_unit", compute)
    monkeypatch.setattr(shards, "write_step", step)
    assert main(["dataset", str(cfg_file), "--no-progress"]) == 1
    cap = capsys.readouterr()
    err = cap.err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("ifg-warp: error: 5 of 6 units failed") and "--retry-failed" in err[0]
    man = json.loads((tmp_path / "ds" / "manifest.json").read_text())
    recs = [man["units"][u.unit_id] for u in units]
    assert [r["state"] for r in recs] == ["done", "failed", "failed", "failed", "failed", "failed"]
    assert recs[1]["error"] == "RuntimeError: a unit that raises"
    assert recs[2]["error"].startswith("write: OSError: No space left on device")
    assert all(r["error"].startswith("load: ObjectMeshError") for r in recs[3:])
    assert sorted(p.name for p in (tmp_path / "ds" / "shards").iterdir()) == [f"{units[0].unit_id}.h5"]

    assert main(["dataset", str(cfg_file), "--status"]) == 0
    out = capsys.readouterr().out
    assert "1/6 units done, 5 failed, 0 pending" in out and "RuntimeError: a unit that raises" in out
    assert out.count("failed ") == 5

    # a plain rerun leaves failed units alone; --retry-failed reruns them (the mesh still does not load)
    assert main(["dataset", str(cfg_file), "--no-progress"]) == 1
    assert json.loads(capsys.readouterr().out)["ran"] == 0
    assert main(["dataset", str(cfg_file), "--no-progress", "--retry-failed"]) == 1
    s = dataset_status(DatasetCfg.from_yaml(cfg_file))
    assert s["done"] == 3 and s["failed"] == 3 and all(f["object"] == "broken" for f in s["failed_units"])
    assert all(f["attempts"] == 2 for f in s["failed_units"])
    # the retried units equal those of a clean run
    capsys.readouterr()
    clean = tmp_path / "clean"
    monkeypatch.undo()
    build_dataset(DatasetCfg.from_yaml(cfg_file).override(out=str(clean), objects=["builtin:mug"]))
    for u in units[:3]:
        a, b = read_shard(tmp_path / "ds" / "shards" / f"{u.unit_id}.h5"), read_shard(clean / "shards" / f"{u.unit_id}.h5")
        assert all(a.arrays[k].tobytes() == b.arrays[k].tobytes() for k in a.arrays)


def one_error_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("ifg-warp: error: "), err
    return err[0]


def test_one_line_errors(tmp_path, capsys):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    cfg_file = write_config(tmp_path / "ds.yaml", blocker / "ds")
    assert main(["dataset", str(cfg_file), "--no-progress"]) == 1
    assert "is not a writable folder" in one_error_line(capsys)
    assert main(["dataset", str(tmp_path / "missing.yaml")]) == 1
    assert "no such file" in one_error_line(capsys)
    assert main(["dataset", str(cfg_file), "--set", "n_grasps=0"]) == 1
    assert "DatasetCfg.n_grasps" in one_error_line(capsys)
    assert main(["dataset", str(write_config(tmp_path / "b.yaml", tmp_path / "x", objects=["builtin:nope"]))]) == 1
    assert "no built-in object 'nope'" in one_error_line(capsys)
    assert main(["dataset", str(write_config(tmp_path / "c.yaml", tmp_path / "x", objects=[str(tmp_path / "no")]))]) == 1
    assert "no such file or folder" in one_error_line(capsys)
    with pytest.raises(DatasetCfgError, match="scales"):
        tiny_cfg(tmp_path, scales=[1.0, -1.0])


def test_backend_errors_are_one_line_before_anything_is_written(tmp_path, capsys, monkeypatch):
    import sys

    cfg_file = write_config(tmp_path / "ds.yaml", tmp_path / "ds")
    assert main(["dataset", str(cfg_file), "--address", "auto"]) == 1
    assert one_error_line(capsys) == ("ifg-warp: error: --address needs --backend ray (the units run in this "
                                      "process with --backend local)")
    assert main(["dataset", str(cfg_file), "--num-cpus", "2", "--gpus-per-task", "0"]) == 1
    assert "--num-cpus, --gpus-per-task needs --backend ray" in one_error_line(capsys)
    with pytest.raises(DatasetError, match=r"build_dataset backend must be one of \['local', 'ray'\], got 'spark'"):
        build_dataset(tiny_cfg(tmp_path / "ds"), backend="spark")
    with pytest.raises(DatasetError, match="need backend 'ray'"):
        build_dataset(tiny_cfg(tmp_path / "ds"), ray=RayCfg(address="auto"))
    with pytest.raises(DatasetCfgError, match=r"RayCfg\.num_cpus must be None with an address"):
        RayCfg(address="auto", num_cpus=2)
    monkeypatch.setitem(sys.modules, "ray", None)  # Ray not installed
    assert main(["dataset", str(cfg_file), "--backend", "ray"]) == 1
    assert one_error_line(capsys) == 'ifg-warp: error: the ray backend needs Ray: pip install "ifg-warp[ray]"'
    assert not (tmp_path / "ds" / "manifest.json").exists()


def test_status_before_any_run_and_print_config(tmp_path, capsys):
    cfg_file = write_config(tmp_path / "ds.yaml", tmp_path / "ds")
    assert main(["dataset", str(cfg_file), "--status"]) == 0
    out = capsys.readouterr().out
    assert "0/12 units done, 0 failed, 12 pending" in out and "not started" in out
    assert not (tmp_path / "ds").exists()
    assert main(["dataset", str(cfg_file), "--print-config", "--set", "optimize.n_iters=7"]) == 0
    assert DatasetCfg.from_yaml(capsys.readouterr().out).optimize.n_iters == 7


def test_torch_dataset_with_dataloader_workers(tiny):
    torch = pytest.importorskip("torch")
    from ifg_warp.dataset.torch_dataset import GraspDataset

    out, _ = tiny
    ds = GraspDataset(out)
    assert len(ds) == 48
    item = ds[5]
    assert item["wrist_pos"].shape == (3,) and item["grasp_q"].shape == (16,) and item["index"] == 1
    loader = torch.utils.data.DataLoader(ds, batch_size=7, num_workers=2, shuffle=True,
                                         generator=torch.Generator().manual_seed(0))
    seen, pos = [], {}
    for batch in loader:
        assert batch["wrist_rot"].shape[1:] == (3, 3) and batch["wrist_pos"].dtype == torch.float64
        for uid, i, p in zip(batch["unit_id"], batch["index"].tolist(), batch["wrist_pos"]):
            seen.append((uid, i))
            pos[(uid, i)] = p.numpy()
    assert len(seen) == 48 and len(set(seen)) == 48
    uid, i = seen[0]
    assert np.array_equal(pos[(uid, i)], read_shard(out / "shards" / f"{uid}.h5").arrays["wrist_pos"][i])


def test_the_full_chain_with_simulation(tmp_path):
    cfg = tiny_cfg(tmp_path / "ds", prompts=["handle"], scales=[1.0], seeds=[0], n_grasps=3, evaluate=True,
                   perturbations=1, mass=0.3, sim={"object": {"decompose": "never"}})
    summary = build_dataset(cfg)
    assert summary["done"] == 1 and summary["grasps"] == 3
    (uid,) = [u.unit_id for u in plan_units(cfg)]
    s = read_shard(tmp_path / "ds" / "shards" / f"{uid}.h5", uid)
    a = s.arrays
    assert a["eval/label"].shape == (3, 2) and a["eval/success"].shape == (3, 2, 2) and a["eval/reason"].shape == (3, 2, 2)
    assert np.all((a["eval/label"] >= 0) & (a["eval/label"] <= 1))
    assert np.array_equal(a["eval/label"], a["eval/success"].mean(axis=2))
    assert set(a["eval/reason"].ravel()) <= {"success", "start_collision", "nan", "dropped", "slipped_pos",
                                             "slipped_rot"}
    assert s.attrs["evaluated"] and s.attrs["tasks"] == ["lift", "pick_shake"] and s.attrs["perturbations"] == 1
    assert s.attrs["mass_kg"] == pytest.approx(0.3) and s.attrs["n_simulated"] == 3
    assert s.attrs["sim_settings"]["object"]["decompose"] == "never"


def test_the_format_is_documented_field_by_field():
    from pathlib import Path

    from ifg_warp.dataset import ATTRS

    doc = (Path(__file__).resolve().parents[1] / "docs" / "dataset.md").read_text()
    missing = [k for k in FIELDS if f"`{k}`" not in doc]
    missing += [a.strip() for k in ATTRS for a in k.split(",") if f"`{a.strip()}`" not in doc]
    assert not missing, f"docs/dataset.md does not describe {missing}"


def test_ray_tasks_take_a_gpu_where_the_cluster_has_them():
    from ifg_warp.dataset.ray_backend import RayBackendError, task_gpus

    auto, cpu_tasks, half = RayCfg(), RayCfg(gpus_per_task=0), RayCfg(gpus_per_task=0.5)
    assert task_gpus(auto, None, 0) == 0 and task_gpus(auto, None, 4) == 1  # where the cluster has GPUs
    assert task_gpus(auto, "cuda:3", 2) == 1 and task_gpus(auto, "cpu", 2) == 0  # the device decides
    assert task_gpus(half, None, 1) == 0.5 and task_gpus(cpu_tasks, None, 8) == 0
    for rcfg, device, gpus, match in [(auto, "cuda:0", 0, "the Ray cluster has no GPUs"),
                                      (cpu_tasks, "cuda:0", 2, "gpus_per_task is 0"),
                                      (half, "cpu", 2, "give one or the other"),
                                      (RayCfg(gpus_per_task=2), None, 1, "has 1 GPUs")]:
        with pytest.raises(RayBackendError, match=match):
            task_gpus(rcfg, device, gpus)


def test_a_process_computing_units_of_two_configs_keeps_them_apart(tmp_path):
    """A Ray worker (or a Python program) computes units of several configs in one process: the object and region
    it keeps from the last unit are reused only for the same settings."""
    from ifg_warp.dataset import compute_unit

    a, b = tiny_cfg(tmp_path, n_views=4), tiny_cfg(tmp_path, n_views=8)
    (handle, body) = (next(u for u in plan_units(b) if u.prompt == p and u.scale == 1.0 and u.seed == 0)
                      for p in ("handle", "body"))
    compute_unit(a, handle)
    after_a = compute_unit(b, handle)  # the same unit, the last region made with n_views=4
    compute_unit(b, body)
    fresh = compute_unit(b, handle)
    assert len(after_a.arrays["region_faces"]) > 0
    assert all(np.array_equal(after_a.arrays[k], fresh.arrays[k]) for k in ("region_faces", "wrist_pos", "grasp_q"))


#: settings_digest(DatasetCfg()) of the shard format's first release, before the ADDED_FIELDS existed; a change of a
#: default that changes what a unit computes changes it on purpose (then update it and say so in CHANGELOG.md)
FIRST_DEFAULT_DIGEST = "d68208966ba7063e7666a15137ad50f0ba9fa151859e166e4e3487c6f789e31e"


def test_fields_added_later_keep_the_digests_of_earlier_folders():
    from ifg_warp.dataset.config import ADDED_FIELDS, settings_digest

    assert settings_digest(DatasetCfg()) == FIRST_DEFAULT_DIGEST
    assert settings_digest(DatasetCfg(objects=("builtin:mug",), scenes=("a.yaml",), seeds=(3,))) == FIRST_DEFAULT_DIGEST
    assert settings_digest(DatasetCfg(region="whole")) != FIRST_DEFAULT_DIGEST
    assert settings_digest(DatasetCfg(optimize={"init": {"obstacle_reach": 0.05}})) != FIRST_DEFAULT_DIGEST
    d = DatasetCfg().to_dict()
    for path, default in ADDED_FIELDS.items():  # each default is the config's own
        node = d
        for p in path.split("."):
            node = node[p]
        assert node == default, path
