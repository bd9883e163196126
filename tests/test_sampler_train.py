"""Training and sampling the learned sampler on a tiny real dataset (the built-in mug, 4 grasps, no simulation):
the training data, a run killed (SIGKILL) and resumed ends with the weights of an uninterrupted run, the refusals
(no manifest, nothing after the filter, a folder of other settings), a tiny model overfit through ``train()``
samples grasps back near its training grasps in the object frame, and the ``ifg-warp train`` / ``sample``
commands, and a 2-process torchrun (gloo) that follows the steps of one process. (Tiny sizes, CPU.)"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("diffusers")

from ifg_warp.cli import main  # noqa: E402
from ifg_warp.dataset import DatasetCfg, Unit, build_dataset, read_shard  # noqa: E402
from ifg_warp.dataset.work import load_unit_object  # noqa: E402
from ifg_warp.hand import GraspSet, load_hand  # noqa: E402
from ifg_warp.sampler import observe  # noqa: E402
from ifg_warp.sampler.data import TrainError, view_seed  # noqa: E402
from ifg_warp.sampler.sample import SampleError, sample_grasps  # noqa: E402
from ifg_warp.sampler.training import TrainCfg, train  # noqa: E402

#: a tiny sampler: small views, 64 basis points, a one-block transformer
TINY = {"valid_only": False, "views_per_unit": 2, "observation": {"width": 64, "height": 48, "max_points": 400},
        "bps": {"n_points": 64}, "model": {"d_model": 32, "heads": 2, "layers": 1, "query_tokens": 2,
                                           "cond_tokens": 2},
        "batch_size": 16, "lr": 3e-3, "warmup_steps": 5, "ema_decay": 0.9}
SET = ["valid_only=False", "views_per_unit=2", "observation.width=64", "observation.height=48",
       "observation.max_points=400", "bps.n_points=64", "model.d_model=32", "model.heads=2", "model.layers=1",
       "model.query_tokens=2", "model.cond_tokens=2", "batch_size=16"]


def tiny(dataset, out, **changes) -> TrainCfg:
    return TrainCfg.from_dict({**TINY, "dataset": str(dataset), "out": str(out), **changes})


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    """One unit of the mug's handle: 4 optimised grasps (5 steps), kept without simulation."""
    torch.set_num_threads(1)
    out = tmp_path_factory.mktemp("ds") / "mug"
    cfg = DatasetCfg(out=str(out), objects=("builtin:mug",), prompts=("handle",), n_views=2, n_grasps=4,
                     evaluate=False, keep_invalid=True, optimize={"n_iters": 5, "refine_iters": 0})
    assert build_dataset(cfg)["grasps"] == 4
    uid, rec = next(iter(json.loads((out / "manifest.json").read_text())["units"].items()))
    shard = read_shard(out / rec["shard"], uid)
    return {"folder": out, "uid": uid, "unit": Unit.from_dict(rec["unit"]), "shard": shard}


@pytest.fixture(scope="module")
def overfit(dataset, tmp_path_factory):
    """The tiny model trained through ``train()`` until it reproduces its 4 grasps."""
    out = tmp_path_factory.mktemp("overfit")
    res = train(tiny(dataset["folder"], out, steps=1500, checkpoint_every=500, batch_size=32, diffusion={"sampler": "dpm"},
                     model={**TINY["model"], "d_model": 64}), progress=False)
    return res


def weights(path):
    st = torch.load(path, weights_only=False)
    return st["model"], st["ema"], st


def test_training_data_views_and_frames(dataset, tmp_path):
    """The prepared data: the filtered grasps in the object frame, per view the cloud's centre and its BPS."""
    from ifg_warp.sampler import Bps, centre_cloud
    from ifg_warp.sampler.data import prepare_data

    cfg = tiny(dataset["folder"], tmp_path)
    data = prepare_data(cfg, Bps(cfg.bps))
    a = dataset["shard"].arrays
    assert data.hand == "leap_hand_right" and data.joint_names == [str(x) for x in a["joint_names"]]
    np.testing.assert_allclose(data.raw[:, :3], a["wrist_pos"])
    np.testing.assert_allclose(data.raw[:, 9:], a["grasp_q"])
    assert data.n_views.tolist() == [2] and data.feats.shape == (1, 2, 64)
    obj = load_unit_object(dataset["unit"], "cpu")
    obs = observe(obj, cfg.observation, seed=view_seed(dataset["uid"], 1))
    pts, c = centre_cloud(obs.points)
    np.testing.assert_allclose(data.centres[0, 1], c)
    np.testing.assert_allclose(data.feats[0, 1], Bps(cfg.bps).encode(pts).dist[0], atol=1e-6)
    # the two views differ (another camera), and the cache gives back the same arrays
    assert np.abs(data.feats[0, 0] - data.feats[0, 1]).max() > 1e-3
    cached = list(tmp_path.glob("data-*.npz"))
    assert len(cached) == 1 and not list(tmp_path.glob("*.tmp"))
    again = prepare_data(cfg, Bps(cfg.bps))
    np.testing.assert_array_equal(again.feats, data.feats)
    np.testing.assert_array_equal(again.raw, data.raw)


def test_killed_run_resumes_to_the_uninterrupted_weights(dataset, tmp_path):
    """SIGKILL after step 25 (last.pt holds step 20), resume: the same final weights, EMA and losses as one run."""
    ref = train(tiny(dataset["folder"], tmp_path / "a", steps=30, checkpoint_every=10), progress=False)
    assert ref.step == 30 and ref.resumed_from == 0 and len(ref.losses) == 30
    b = tmp_path / "b"
    script = ("import sys, torch; torch.set_num_threads(1); from ifg_warp.sampler.training import TrainCfg, train; "
              "train(TrainCfg.from_yaml(sys.argv[1]), progress=False)")
    cfg = tiny(dataset["folder"], b, steps=30, checkpoint_every=10)
    b.mkdir()
    cfg.to_yaml(b / "cfg.yaml")
    env = {**os.environ, "IFG_WARP_TRAIN_KILL_AT": "25"}
    p = subprocess.run([sys.executable, "-c", script, str(b / "cfg.yaml")], env=env, capture_output=True, text=True,
                       timeout=300)
    assert p.returncode == -signal.SIGKILL, p.stderr[-2000:]
    assert torch.load(b / "last.pt", weights_only=False)["step"] == 20 and not (b / "final.pt").exists()
    data_file = next(b.glob("data-*.npz"))
    mtime = data_file.stat().st_mtime_ns
    res = train(cfg, progress=False)
    assert res.resumed_from == 20 and res.step == 30
    assert data_file.stat().st_mtime_ns == mtime  # the prepared data came from the cache
    np.testing.assert_allclose(res.losses, ref.losses, rtol=1e-6, atol=1e-7)
    for name in ("final.pt", "last.pt"):
        (ma, ea, sa), (mb, eb, sb) = weights(tmp_path / "a" / name), weights(b / name)
        assert sa["step"] == sb["step"] == 30
        for k in ma:
            torch.testing.assert_close(mb[k], ma[k], rtol=1e-6, atol=1e-7)
        for k in ea:
            torch.testing.assert_close(eb[k], ea[k], rtol=1e-6, atol=1e-7)
    # the EMA differs from the raw weights (it averages), and a finished run run again changes nothing
    assert any(not torch.equal(ma[k], ea["module." + k]) for k in ma)
    again = train(cfg, progress=False)
    assert again.resumed_from == 30 and len(again.losses) == 30
    # a folder of other settings is refused, naming the setting
    with pytest.raises(TrainError, match="lr"):
        train(cfg.override(lr=1e-3), progress=False)


DDP_SCRIPT = """
import json, sys, torch, torch.distributed as dist
torch.set_num_threads(1)
dist.init_process_group("gloo")
import ifg_warp.sampler.training as T
seen, batch = [], T.Trainer.batch
def record(self, idx, r):  # the grasp indices this rank trains on, step by step
    seen.append(idx.tolist())
    return batch(self, idx, r)
T.Trainer.batch = record
T.train(T.TrainCfg.from_yaml(sys.argv[1]), progress=False)
open(sys.argv[2] + f"/rank{dist.get_rank()}.json", "w").write(json.dumps(seen))
dist.barrier()
dist.destroy_process_group()
"""


def test_two_processes_follow_the_steps_of_one(dataset, tmp_path):
    """torchrun, 2 CPU processes (gloo), each on half of the same global batch: the losses and weights of one
    process on the whole batch."""
    one = train(tiny(dataset["folder"], tmp_path / "one", steps=4, checkpoint_every=4), progress=False)
    cfg = tiny(dataset["folder"], tmp_path / "two", steps=4, checkpoint_every=4)
    (tmp_path / "two").mkdir()
    cfg.to_yaml(tmp_path / "two" / "cfg.yaml")
    (tmp_path / "ddp.py").write_text(DDP_SCRIPT)
    p = subprocess.run([sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node=2",
                        str(tmp_path / "ddp.py"), str(tmp_path / "two" / "cfg.yaml"), str(tmp_path)],
                       capture_output=True, text=True,
                       timeout=300, env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert p.returncode == 0, p.stderr[-3000:]
    (ma, ea, sa), (mb, eb, sb) = weights(one.final), weights(tmp_path / "two" / "final.pt")
    np.testing.assert_allclose(sb["extra"]["losses"], one.losses, rtol=1e-5)
    for k in ma:
        torch.testing.assert_close(mb[k], ma[k], rtol=1e-4, atol=1e-5)
    # each rank trained on its half of the step's global batch: together, the batch of the one process
    r0, r1 = (json.loads((tmp_path / f"rank{r}.json").read_text()) for r in (0, 1))
    assert len(r0) == len(r1) == 4 and all(len(a) == len(b) == 8 for a, b in zip(r0, r1))
    g = torch.Generator().manual_seed(cfg.seed)
    for a, b in zip(r0, r1):
        full = torch.randint(0, 4, (16,), generator=g)
        torch.rand(16, generator=g, dtype=torch.float64), torch.randint(0, 1000, (16,), generator=g)
        torch.randn((16, 25), generator=g)
        assert a + b == full.tolist()


def test_refusals(dataset, tmp_path):
    with pytest.raises(TrainError, match="no manifest.json"):
        train(tiny(tmp_path / "nothing", tmp_path / "o1", steps=2), progress=False)
    # every grasp invalid and valid_only: nothing to train on
    ds = tmp_path / "invalid"
    shutil.copytree(dataset["folder"], ds)
    import h5py

    with h5py.File(next((ds / "shards").glob("*.h5")), "r+") as f:
        f["valid"][...] = False
    with pytest.raises(TrainError, match="no grasp to train on"):
        train(tiny(ds, tmp_path / "o2", steps=2, valid_only=True), progress=False)
    with pytest.raises(ValueError, match="min_label"):
        TrainCfg(min_label={"fly": 0.5})
    with pytest.raises(ValueError, match="ema_decay"):
        TrainCfg(ema_decay=1.0)
    with pytest.raises(TrainError, match="device"):
        train(tiny(dataset["folder"], tmp_path / "o3", steps=2, device="nodevice"), progress=False)


def test_overfit_model_samples_its_grasps_in_the_object_frame(dataset, overfit):
    res = overfit
    assert np.mean(res.losses[-100:]) < 0.3 * np.mean(res.losses[:20])
    a = dataset["shard"].arrays
    obj = load_unit_object(dataset["unit"], "cpu")
    ck = res.final
    from ifg_warp.sampler.checkpoint import load_checkpoint

    loaded = load_checkpoint(ck)
    obs = observe(obj, loaded["observation_cfg"], seed=view_seed(dataset["uid"], 0))  # a training view
    g = sample_grasps(loaded, obs, 32, seed=3)
    h = load_hand("leap")
    assert isinstance(g, GraspSet) and len(g) == 32
    assert g.hand == "leap_hand_right" and g.joint_names == list(h.joint_names)
    d = np.linalg.norm(g.wrist_pos[:, None] - a["wrist_pos"][None], axis=2)
    near = d.argmin(1)
    # the wrists land on the training grasps (which lie 2-12 cm apart, 5 cm off the cloud's centre) ...
    centre = np.asarray(g.meta["sampler"]["cloud_centre"])
    assert np.linalg.norm(centre) > 0.03
    close = d.min(1) < 0.02
    assert np.median(d.min(1)) < 0.02 and close.mean() >= 0.4, np.sort(d.min(1))
    dq = np.abs(g.grasp_q - a["grasp_q"][near]).max(1)[close]
    assert np.median(dq) < np.deg2rad(15), np.degrees(np.sort(dq))
    # ... with the optimiser's pregrasp and squeeze rule on the sampled grasp
    np.testing.assert_allclose(g.pregrasp_q, np.clip(g.grasp_q - 0.3 * h.closing_direction, h.lower, h.upper))
    np.testing.assert_allclose(g.squeeze_q, np.clip(g.grasp_q + 0.2 * h.closing_direction, h.lower, h.upper))
    # the same cloud moved by an offset: the same grasps moved by it (the model sees the centred cloud)
    off = np.array([0.4, -0.2, 0.1])
    g2 = sample_grasps(loaded, obs.points + off, 32, seed=3)
    np.testing.assert_allclose(g2.wrist_pos, g.wrist_pos + off, atol=1e-5)
    np.testing.assert_allclose(g2.grasp_q, g.grasp_q, atol=1e-5)
    # a mesh is observed with the checkpoint's cameras; the same seed, the same grasps
    gm = sample_grasps(ck, obj, 8, seed=1)
    np.testing.assert_array_equal(gm.wrist_pos, sample_grasps(ck, obj, 8, seed=1).wrist_pos)
    with pytest.raises(SampleError, match="shape"):
        sample_grasps(loaded, np.zeros((5, 2)), 4)
    with pytest.raises(SampleError, match="NaN"):
        sample_grasps(loaded, np.full((5, 3), np.nan), 4)
    with pytest.raises(SampleError, match="n must be"):
        sample_grasps(loaded, obs, 0)


def test_train_and_sample_commands(dataset, overfit, tmp_path, capsys):
    out = tmp_path / "run"
    args = ["train", str(dataset["folder"]), "--out", str(out), "--steps", "3", "--no-progress", "--set", *SET]
    assert main([*args, "--print-config"]) == 0
    cfg = TrainCfg.from_yaml(capsys.readouterr().out)
    assert cfg.steps == 3 and cfg.out == str(out) and cfg.bps.n_points == 64 and not (out / "final.pt").exists()
    assert main(args) == 0
    assert json.loads(capsys.readouterr().out)["step"] == 3 and (out / "final.pt").is_file()
    assert main(["train", str(tmp_path / "none"), "--out", str(tmp_path / "x")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("ifg-warp: error:") and "manifest.json" in err[-1]
    # sampling from a cloud file and from a mesh file
    obj = load_unit_object(dataset["unit"], "cpu")
    np.save(tmp_path / "cloud.npy", observe(obj, overfit_cfg(overfit), seed=5).points)
    assert main(["sample", str(overfit.final), "--cloud", str(tmp_path / "cloud.npy"), "--n", "6",
                 "--out", str(tmp_path / "g.npz")]) == 0
    g = GraspSet.from_npz(tmp_path / "g.npz")
    assert len(g) == 6 and g.meta["sampler"]["checkpoint"] == str(overfit.final.resolve())
    obj.trimesh.export(tmp_path / "mug.obj")
    assert main(["sample", str(overfit.final), "--mesh", str(tmp_path / "mug.obj"), "--n", "4",
                 "--out", str(tmp_path / "m.npz")]) == 0
    assert len(GraspSet.from_npz(tmp_path / "m.npz")) == 4
    capsys.readouterr()
    # refined on the mesh and ranked: valid first, by energy, traced to the sampled grasps
    assert main(["sample", str(overfit.final), "--mesh", str(tmp_path / "mug.obj"), "--n", "4", "--refine-steps", "3",
                 "--out", str(tmp_path / "r.npz")]) == 0
    summary = json.loads(capsys.readouterr().out)
    r = GraspSet.from_npz(tmp_path / "r.npz")
    assert len(r) == 4 and summary["refine"]["steps"] == 3 and r.meta["refine"]["n_valid"] == summary["refine"]["n_valid"]
    assert sorted(r.meta["refine"]["sampled_index"]) == [0, 1, 2, 3] and r.meta["sampler"]["pregrasp"] == "opened"
    for bad, what in ((["--n", "4"], "exactly one of --mesh"),
                      (["--cloud", str(tmp_path / "missing.npy")], "does not exist"),
                      (["--cloud", str(tmp_path / "cloud.npy"), "--rank"], "give --mesh MESH"),
                      (["--mesh", str(tmp_path / "mug.obj"), "--refine-steps", "-2"], "--refine-steps must be"),
                      (["--mesh", str(tmp_path / "mug.obj"), "--region", "r.json"], "give --refine-steps")):
        assert main(["sample", str(overfit.final), *bad, "--out", str(tmp_path / "z.npz")]) == 1
        assert what in capsys.readouterr().err
    assert main(["sample", str(tmp_path / "cloud.npy"), "--cloud", str(tmp_path / "cloud.npy")]) == 1
    assert "not a torch file" in capsys.readouterr().err


def overfit_cfg(res):
    from ifg_warp.sampler.checkpoint import load_checkpoint

    return load_checkpoint(res.final)["observation_cfg"]


def test_yaw_augmented_views_turn_their_grasps(dataset, tmp_path):
    """With yaw_augmentation each training view shows the mug turned by its own yaw: a model overfit on it samples,
    from a turned view's cloud, the training grasps turned by that yaw (not the unturned ones)."""
    from ifg_warp.sampler.checkpoint import load_checkpoint
    from ifg_warp.sampler.data import turn_raw, view_yaw, yaw_matrix

    res = train(tiny(dataset["folder"], tmp_path / "yaw", steps=3000, checkpoint_every=3000, batch_size=32,
                     yaw_augmentation=True, diffusion={"sampler": "dpm"}, model={**TINY["model"], "d_model": 64}),
                progress=False)
    a, uid = dataset["shard"].arrays, dataset["uid"]
    yaws = [view_yaw(uid, v) for v in range(2)]
    v = int(np.argmax([abs(np.sin(y / 2)) for y in yaws]))  # the view turned the most
    R = yaw_matrix(yaws[v])
    turned = a["wrist_pos"] @ R.T
    assert np.linalg.norm(turned - a["wrist_pos"], axis=1).min() > 0.03  # turning moves every grasp
    # turn_raw turns positions and rotations as the matrix does
    from ifg_warp.sampler.model import GraspCodec

    codec = GraspCodec(list(a["joint_names"].astype(str)))
    raw = codec.raw(a["wrist_pos"], a["wrist_rot"], a["grasp_q"])
    np.testing.assert_allclose(turn_raw(raw, yaws[v]), codec.raw(turned, R @ a["wrist_rot"], a["grasp_q"]), atol=1e-12)
    ck = load_checkpoint(res.final)
    obj = load_unit_object(dataset["unit"], "cpu")
    cloud = observe(obj, ck["observation_cfg"], seed=view_seed(uid, v)).points @ R.T
    g = sample_grasps(ck, cloud, 32, seed=3)
    d_turned = np.linalg.norm(g.wrist_pos[:, None] - turned[None], axis=2).min(1)
    d_plain = np.linalg.norm(g.wrist_pos[:, None] - a["wrist_pos"][None], axis=2).min(1)
    assert np.median(d_turned) < 0.02 and (d_turned < d_plain).mean() >= 0.75, (d_turned, d_plain)


def test_sampling_the_target_of_a_scene(overfit, tmp_path, capsys):
    """sample_scene_grasps / ifg-warp sample --scene: the mug's cloud cut out of a scene beside a cube, grasps in
    the world frame and (the same ones) in the mug's frame; refined with the cube and the table as obstacles."""
    import trimesh

    from ifg_warp.sampler import sample_scene_grasps
    from ifg_warp.scenes import SceneObject, Table, TableScene, save_scene
    from ifg_warp.scenes.scene import yaw_quaternion

    trimesh.creation.box((0.06, 0.06, 0.06)).export(tmp_path / "cube.stl")
    scene = TableScene(Table(), [
        SceneObject(id="mug", builtin="mug", position=(0.02, -0.03, 0.0), quaternion=yaw_quaternion(0.4)),
        SceneObject(id="cube", file="cube.stl", position=(-0.02, 0.16, 0.0))], base_dir=str(tmp_path))
    res = sample_scene_grasps(overfit.final, scene, "the handle of the mug", 6, refine_steps=3, seed=1)
    assert res.target == "mug" and res.part == "handle" and res.cloud_points > 50
    T = np.asarray(scene.object("mug").pose)
    np.testing.assert_allclose(res.grasps.wrist_pos, res.object_grasps.wrist_pos @ T[:3, :3].T + T[:3, 3], atol=1e-9)
    assert len(res.grasps) == 6 and res.refined is not None and res.refined.scene_penetration is not None
    assert res.grasps.meta["frame"] == "world" and res.object_grasps.meta["scene"]["target"] == "mug"
    save_scene(scene, tmp_path / "s.yaml")
    capsys.readouterr()
    assert main(["sample", str(overfit.final), "--scene", str(tmp_path / "s.yaml"), "--prompt",
                 "the handle of the mug", "--n", "4", "--out", str(tmp_path / "w.npz")]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["target"] == "mug" and len(GraspSet.from_npz(tmp_path / "w_object.npz")) == 4
    assert main(["sample", str(overfit.final), "--scene", str(tmp_path / "s.yaml"), "--out",
                 str(tmp_path / "x.npz")]) == 1
    assert "--scene needs --prompt" in capsys.readouterr().err
