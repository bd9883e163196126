"""Scenes as units of the dataset engine (``DatasetCfg.scenes``): a mug beside a cube, its handle's grasps optimised
with the obstacles and simulated with the cube present; the shard's scene records; a rerun adds nothing; the
sampler's training data sees the target's world-frame clouds and the grasps in the world frame. (CPU, tiny.)"""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from ifg_warp.dataset import DatasetCfg, Manifest, Unit, build_dataset, plan_units, read_shard
from ifg_warp.dataset.config import DatasetCfgError
from ifg_warp.scenes import SceneObject, Table, TableScene, save_scene
from ifg_warp.scenes.scene import yaw_quaternion


@pytest.fixture(scope="module")
def scene_dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("scene_ds")
    trimesh.creation.box((0.06, 0.06, 0.06)).export(root / "cube.stl")
    scene = TableScene(Table(), [
        SceneObject(id="mug", builtin="mug", position=(0.02, -0.03, 0.0), quaternion=yaw_quaternion(0.4)),
        SceneObject(id="cube", file="cube.stl", position=(-0.02, 0.16, 0.0))], base_dir=str(root))
    save_scene(scene, root / "table.yaml")
    cfg = DatasetCfg(out=str(root / "ds"), scenes=({"source": str(root / "table.yaml"),
                                                    "prompts": ["the handle of the mug"]},),
                     seeds=(0,), n_views=8, n_grasps=8, tasks=("lift",), perturbations=0,
                     optimize={"n_iters": 200}, regions={"width": 64, "height": 64})
    summary = build_dataset(cfg)
    return {"root": root, "cfg": cfg, "scene": scene, "summary": summary}


def test_a_scene_unit_writes_its_shard_with_the_scene_records(scene_dataset):
    cfg, scene = scene_dataset["cfg"], scene_dataset["scene"]
    units = plan_units(cfg)
    assert len(units) == 1 and units[0].mesh.source.startswith("scene:") and units[0].scale == 1.0
    man = Manifest.load(cfg.out)
    (uid, rec), = man.units.items()
    assert rec["state"] == "done", rec
    sh = read_shard(f"{cfg.out}/{rec['shard']}", uid)
    a, at = sh.arrays, sh.attrs
    assert at["target"] == "mug" and at["neighbours"] == ["cube"] and at["label"] == "handle"
    np.testing.assert_allclose(np.asarray(at["target_pose"]), scene.object("mug").pose, atol=1e-12)
    n = len(sh)
    assert n == at["n_kept"] and at["n_valid"] >= n > 0  # valid grasps only (keep_invalid false)
    assert at["sim_overflow_runs"] == 0  # MuJoCo C: no fixed contact buffer to run out of
    assert a["scene_penetration"].shape == (n,) and np.all(a["scene_penetration"] < 0.003)
    assert a["eval/neighbour_displacement"].shape == (n, 1, 1, 1)
    assert a["eval/success"].shape == (n, 1, 1)
    from ifg_warp.dataset.shards import FIELDS, SCENE_FIELDS

    documented = {k.split("/<")[0] for k in (*FIELDS, *SCENE_FIELDS)}
    assert documented <= {k.split("/")[0] if k.startswith("energy_terms/") else k for k in a}
    # the region lies on the mug's handle (faces of the mug's own mesh)
    from ifg_warp.dataset.work import load_unit_object

    mug = load_unit_object(Unit.from_dict(rec["unit"]), "cpu")
    assert mug.face_mask("handle")[a["region_faces"]].mean() > 0.9
    # the viewer reads the unit: the target's mesh, its grasps and region
    from ifg_warp.viewer.sources import load_view_units

    (vu,) = load_view_units(cfg.out)
    assert len(vu.grasps) == n and len(vu.load_object().trimesh.faces) == len(mug.trimesh.faces)
    # a rerun computes nothing and keeps the shard
    again = build_dataset(cfg)
    assert json.loads(json.dumps(again))["grasps"] == scene_dataset["summary"]["grasps"]
    assert Manifest.load(cfg.out).units[uid]["shard"] == rec["shard"]


def test_training_data_of_a_scene_unit_is_in_the_world_frame(scene_dataset, tmp_path):
    pytest.importorskip("torch")
    from ifg_warp.sampler import Bps
    from ifg_warp.sampler.data import prepare_data
    from ifg_warp.sampler.training import TrainCfg

    cfg = scene_dataset["cfg"]
    tc = TrainCfg(dataset=cfg.out, out=str(tmp_path / "t"), min_label={}, views_per_unit=2,
                  observation={"width": 96, "height": 72, "noise": None}, bps={"n_points": 64})
    data = prepare_data(tc, Bps(tc.bps))
    (uid, rec), = Manifest.load(cfg.out).units.items()
    sh = read_shard(f"{cfg.out}/{rec['shard']}", uid)
    T = np.asarray(sh.attrs["target_pose"])
    np.testing.assert_allclose(data.raw[:, :3], sh.arrays["wrist_pos"] @ T[:3, :3].T + T[:3, 3], atol=1e-9)
    np.testing.assert_allclose(data.raw[:, 3:6], (T[:3, :3] @ sh.arrays["wrist_rot"])[:, :, 0], atol=1e-9)
    # the views' clouds are the mug's, in the world frame: their centres lie near the mug's pose
    assert np.all(np.linalg.norm(data.centres[0, :data.n_views[0], :2] - T[:2, 3], axis=1) < 0.08)


def test_scene_entries_are_checked(tmp_path):
    with pytest.raises(DatasetCfgError, match=r"scenes\[0\] has unknown keys \['prompt'\]"):
        DatasetCfg(scenes=({"source": "a.yaml", "prompt": "x"},))
    with pytest.raises(DatasetCfgError, match=r"scenes\[0\].prompts must be distinct"):
        DatasetCfg(scenes=({"source": "a.yaml", "prompts": []},))
    with pytest.raises(DatasetCfgError, match=r"scenes\[0\] 'nowhere.yaml': no such file"):
        plan_units(DatasetCfg(scenes=("nowhere.yaml",)))
    (tmp_path / "s.txt").write_text("x")
    with pytest.raises(DatasetCfgError, match="a scene file is .yaml"):
        plan_units(DatasetCfg(scenes=(str(tmp_path / "s.txt"),)))
