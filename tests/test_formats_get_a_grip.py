import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import ifg_warp
from ifg_warp.formats import (GET_A_GRIP_LEAP_JOINT_ORDER, from_get_a_grip, get_a_grip_filename, load_get_a_grip,
                              parse_get_a_grip_filename, save_get_a_grip, to_get_a_grip)
from ifg_warp.hand import GraspFileError, GraspSet, load_hand


def _grasps(rng, b=5, names=None):
    names = names or [str(i) for i in range(16)]  # hardware order, deliberately not Get a Grip's order
    R = Rotation.random(b, random_state=2).as_matrix()
    q = rng.uniform(-0.3, 1.5, (3, b, len(names)))
    return GraspSet("leap_hand_right", names, rng.normal(0, 0.1, (b, 3)), R, q[0], q[1], q[2], 0.0622,
                    {"object": "core-mug-5c48", "seed": 3})


def test_joint_order_is_ours_and_exported():
    assert GET_A_GRIP_LEAP_JOINT_ORDER == load_hand("leap").joint_names
    assert ifg_warp.to_get_a_grip is to_get_a_grip and ifg_warp.from_get_a_grip is from_get_a_grip


def test_file_round_trip_exact(tmp_path, rng):
    g = _grasps(rng)
    labels = {"y_pick": rng.uniform(0, 1, 5), "y_coll": (rng.uniform(0, 1, 5) > 0.3).astype(float)}
    go = Rotation.random(20, random_state=4).as_matrix().reshape(5, 4, 3, 3)
    d = to_get_a_grip(g, tmp_path, labels=labels, grasp_orientations=go)
    f = tmp_path / "core-mug-5c48_0_0622.npy"
    assert f.is_file() and get_a_grip_filename("core-mug-5c48", 0.0622) == f.name
    assert parse_get_a_grip_filename(f) == ("core-mug-5c48", 0.0622)
    raw = np.load(f, allow_pickle=True).item()  # what Get a Grip's scripts do
    assert raw["trans"].shape == (5, 3) and raw["rot"].shape == (5, 3, 3) and raw["joint_angles"].shape == (5, 16)
    assert raw["grasp_orientations"].shape == (5, 4, 3, 3)
    np.testing.assert_array_equal(raw["y_PGS"], labels["y_pick"] * labels["y_coll"])
    # joints written in Get a Grip's order: column 0 is joint "1", column 1 joint "0"
    np.testing.assert_array_equal(raw["joint_angles"][:, 0], g.grasp_q[:, 1])
    np.testing.assert_array_equal(raw["joint_angles"][:, 1], g.grasp_q[:, 0])
    np.testing.assert_array_equal(d["trans"], g.wrist_pos)
    back = from_get_a_grip(f)
    assert back.joint_names == GET_A_GRIP_LEAP_JOINT_ORDER and back.hand == g.hand
    back = back.reorder_joints(g.joint_names)
    for k in ("wrist_pos", "wrist_rot", "grasp_q", "pregrasp_q", "squeeze_q"):
        np.testing.assert_array_equal(getattr(back, k), getattr(g, k))
    assert back.object_scale == g.object_scale
    assert back.meta["source"] == "get_a_grip" and back.meta["object"] == "core-mug-5c48" and back.meta["seed"] == 3
    assert back.meta["labels"]["y_pick"] == labels["y_pick"].tolist()
    assert back.meta["labels"]["y_coll"] == labels["y_coll"].tolist()
    np.testing.assert_array_equal(np.array(back.meta["grasp_orientations"]), go)
    # labels and orientations kept in meta are written again without being passed
    again = to_get_a_grip(back)
    np.testing.assert_array_equal(again["y_pick"], labels["y_pick"])
    np.testing.assert_array_equal(again["grasp_orientations"], go)
    assert "labels" not in again["meta"]


def test_reads_a_file_in_their_layout(tmp_path, rng):
    n = 3
    rot = Rotation.random(n, random_state=5).as_matrix()
    trans = rng.normal(0, 0.1, (n, 3))
    q = rng.uniform(0, 1, (n, 16))
    y_pick, y_coll = np.array([1.0, 0.4, 0.0]), np.array([1.0, 1.0, 0.0])
    d = {"trans": trans, "rot": rot, "joint_angles": q, "trans_start": trans, "rot_start": rot,
         "joint_angles_start": q, "grasp_orientations": np.tile(np.eye(3), (n, 4, 1, 1)),
         "y_pick": y_pick, "y_coll": y_coll, "y_PGS": y_pick * y_coll,
         "object_states_before_grasp": np.zeros((n, 11, 13)), "Total Energy": np.zeros(n)}
    f = tmp_path / "sem-Mug-10f6e09036350e92b3f21f1137c3c347_0_0750.npy"
    np.save(f, d, allow_pickle=True)
    g = from_get_a_grip(f)
    assert g.joint_names == GET_A_GRIP_LEAP_JOINT_ORDER and g.hand == "leap_hand_right"
    np.testing.assert_array_equal(g.wrist_pos, trans)
    np.testing.assert_array_equal(g.wrist_rot, rot)
    np.testing.assert_array_equal(g.grasp_q, q)
    np.testing.assert_array_equal(g.pregrasp_q, q)  # the file has no pregrasp: the grasp itself
    assert g.object_scale == 0.075 and g.meta["object"] == "sem-Mug-10f6e09036350e92b3f21f1137c3c347"
    assert g.meta["labels"]["y_PGS"] == [1.0, 0.4, 0.0]
    assert from_get_a_grip(d, object_scale=2.0).object_scale == 2.0
    assert from_get_a_grip(d).object_scale == 1.0  # a dict has no file name


def test_joint_reordering_and_unknown_names(rng):
    order = list(reversed(GET_A_GRIP_LEAP_JOINT_ORDER))
    g = _grasps(rng, names=order)
    d = to_get_a_grip(g)
    np.testing.assert_array_equal(d["joint_angles"], g.reorder_joints(GET_A_GRIP_LEAP_JOINT_ORDER).grasp_q)
    # a file without joint_names is read in Get a Grip's order
    bare = {k: d[k] for k in ("trans", "rot", "joint_angles")}
    np.testing.assert_array_equal(from_get_a_grip(bare).reorder_joints(order).grasp_q, g.grasp_q)
    bad = _grasps(rng, names=[f"j{i}" for i in range(16)])
    with pytest.raises(ValueError, match=r"unknown names \['j0'"):
        to_get_a_grip(bad)
    with pytest.raises(ValueError, match="missing"):
        to_get_a_grip(_grasps(rng, names=[str(i) for i in range(15)]))


def test_labels_from_an_eval_result(rng):
    g = _grasps(rng, b=2)

    class _Eval:  # the part of EvalResult used: tasks and labels(task)
        tasks = ("lift", "pick_shake")

        def labels(self, task):
            return np.array([0.25, 1.0]) if task == "pick_shake" else np.array([1.0, 1.0])

    d = to_get_a_grip(g, labels=_Eval())
    np.testing.assert_array_equal(d["y_pick"], [0.25, 1.0])
    assert "y_coll" not in d and "y_PGS" not in d
    with pytest.raises(ValueError, match=r"y_pick must have shape \(2,\)"):
        to_get_a_grip(g, labels={"y_pick": [0.5]})
    with pytest.raises(ValueError, match=r"in \[0, 1\]"):
        to_get_a_grip(g, labels={"y_pick": [0.5, 2.0]})
    with pytest.raises(ValueError, match="labels keys"):
        to_get_a_grip(g, labels={"success": [0.5, 1.0]})


def test_malformed_data(tmp_path, rng):
    d = to_get_a_grip(_grasps(rng))
    with pytest.raises(ValueError, match=r"lacks \['rot'\].*rot \(N, 3, 3\)"):
        from_get_a_grip({k: v for k, v in d.items() if k != "rot"})
    with pytest.raises(ValueError, match=r"joint_angles must have shape \(5, 16\)"):
        from_get_a_grip({**d, "joint_angles": d["joint_angles"][:, :15]})
    with pytest.raises(ValueError, match=r"rot must have shape \(5, 3, 3\)"):
        from_get_a_grip({**d, "rot": d["rot"][:4]})
    with pytest.raises(ValueError, match=r"trans must have shape \(N, 3\)"):
        from_get_a_grip({**d, "trans": d["trans"][:, :2]})
    with pytest.raises(ValueError, match="rotation matrices"):
        from_get_a_grip({**d, "rot": d["rot"] * 2})
    with pytest.raises(ValueError, match=r"grasp_orientations must have shape \(5, F fingers, 3, 3\)"):
        from_get_a_grip({**d, "grasp_orientations": np.zeros((5, 4, 3))})
    with pytest.raises(ValueError, match="trans contains NaN"):
        from_get_a_grip({**d, "trans": np.full((5, 3), np.nan)})
    with pytest.raises(ValueError, match="must be a Get a Grip dict"):
        from_get_a_grip([1, 2, 3])
    arr = tmp_path / "array.npy"
    np.save(arr, np.zeros((5, 3)))
    with pytest.raises(GraspFileError, match="not a Get a Grip dict"):
        from_get_a_grip(arr)
    lst = tmp_path / "list.npy"
    np.save(lst, np.array([1, 2], dtype=object), allow_pickle=True)
    with pytest.raises(GraspFileError, match="not a Get a Grip dict"):
        load_get_a_grip(lst)
    good = tmp_path / "good.npy"
    save_get_a_grip(good, d)
    cut = tmp_path / "cut.npy"
    cut.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    with pytest.raises(GraspFileError, match="cannot be read"):
        from_get_a_grip(cut)
    with pytest.raises(GraspFileError, match="does not exist"):
        from_get_a_grip(tmp_path / "none.npy")
    with pytest.raises(ValueError, match="object_code"):
        to_get_a_grip(GraspSet(**{**_grasps(rng).__dict__, "meta": {}}), tmp_path)


def test_root_offset_round_trip(rng):
    g = _grasps(rng)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = Rotation.from_euler("z", 0.4).as_matrix(), [0.01, -0.02, 0.03]
    d = to_get_a_grip(g, root_to_palm=T)
    # root pose = palm pose * inv(root_to_palm), checked for grasp 0
    T_op = np.eye(4)
    T_op[:3, :3], T_op[:3, 3] = g.wrist_rot[0], g.wrist_pos[0]
    np.testing.assert_allclose(d["trans"][0], (T_op @ np.linalg.inv(T))[:3, 3], atol=1e-12)
    back = from_get_a_grip(d, root_to_palm=T)
    np.testing.assert_allclose(back.wrist_pos, g.wrist_pos, atol=1e-12)
    np.testing.assert_allclose(back.wrist_rot, g.wrist_rot, atol=1e-12)
