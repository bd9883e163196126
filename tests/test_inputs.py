"""Inputs at the public boundaries: every class of bad input is refused with a ValueError-family error that names
the argument or field (and, for files, the file), before any expensive work; the same calls with good inputs work."""

import os
import subprocess
import sys
import time

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from ifg_warp import (GraspFileError, GraspSet, GraspSetError, HandConfigError, ObjectMeshError, RegionCfg,
                      RegionError, builtin_object, generate, load_object)
from ifg_warp.cli import main
from ifg_warp.formats import from_dexgraspbench, load_dexgraspbench, save_dexgraspbench, to_dexgraspbench
from ifg_warp.hand.grasp_set import ROTATION_TOL
from ifg_warp.regions import propose_regions
from ifg_warp.regions.propose import make_cameras
from ifg_warp.rendering import render
from ifg_warp.runtime import resolve_device
from ifg_warp.sim import EvalResult, SimCfg, box_cage_grasp, evaluate, filter_grasps
from ifg_warp.synthesis import OptimizeCfg, optimize, optimize_batch

J = 16
NAMES = [str(i) for i in range(J)]


def _arrays(b=3, seed=0):
    rng = np.random.default_rng(seed)
    q = rng.uniform(-0.3, 1.5, (3, b, J))
    return dict(hand="leap_hand_right", joint_names=list(NAMES), wrist_pos=rng.normal(0, 0.1, (b, 3)),
                wrist_rot=Rotation.random(b, random_state=seed).as_matrix(), grasp_q=q[0], pregrasp_q=q[1],
                squeeze_q=q[2], object_scale=1.0, meta={"object": "box"})


def _grasps(b=3, **override):
    return GraspSet(**{**_arrays(b), **override})


@pytest.fixture(scope="module")
def cage():
    return box_cage_grasp()


@pytest.fixture(scope="module")
def box_obj():
    return load_object(trimesh.creation.box(extents=(0.05, 0.09, 0.05)), name="box")


@pytest.fixture(scope="module")
def mug():
    return builtin_object("mug")


# --------------------------------------------------------------------------------------------------- GraspSet
_A = _arrays()
GRASPSET_BAD = [
    ("wrist_pos", _arrays(2)["wrist_pos"].T, r"wrist_pos must have shape \(B, 3\), got \(3, 2\)"),  # transposed
    ("wrist_pos", _A["wrist_pos"][:, :2], r"wrist_pos must have shape \(B, 3\)"),
    ("wrist_pos", _A["wrist_pos"].reshape(-1), r"wrist_pos must have shape \(B, 3\), got \(9,\)"),  # flattened
    ("wrist_pos", _A["wrist_pos"][0], r"wrist_pos\[None\]"),  # one grasp without its batch axis
    ("wrist_rot", _A["wrist_rot"].reshape(3, 9), r"wrist_rot must have shape \(3, 3, 3\)"),
    ("wrist_rot", _A["wrist_rot"][:2], r"wrist_rot must have shape \(3, 3, 3\).*got \(2, 3, 3\)"),
    ("grasp_q", _A["grasp_q"].T, r"grasp_q must have shape \(3, 16\).*got \(16, 3\)"),  # transposed joints
    ("pregrasp_q", _A["pregrasp_q"][:, :15], r"pregrasp_q must have shape \(3, 16\)"),
    ("squeeze_q", _A["squeeze_q"].reshape(-1), r"squeeze_q must have shape \(3, 16\)"),
    ("wrist_pos", np.where(np.eye(3, dtype=bool), np.nan, 0.0), r"wrist_pos contains NaN or inf \(grasps \[0, 1, 2\]"),
    ("grasp_q", np.full((3, J), np.inf), "grasp_q contains NaN or inf"),
    ("wrist_rot", _A["wrist_rot"] * 1.01, "wrist_rot must hold rotation matrices"),  # scaled
    ("wrist_rot", _A["wrist_rot"] * np.array([1, 1, -1]), "wrist_rot must hold rotation matrices"),  # reflection
    ("wrist_rot", np.zeros((3, 3, 3)), "wrist_rot must hold rotation matrices"),
    ("wrist_pos", np.full((3, 3), "x"), "wrist_pos must hold real numbers"),
    ("grasp_q", np.ones((3, J), bool), "grasp_q must hold real numbers"),
    ("wrist_pos", [[0.0, 0.0, 0.0], [0.0, 0.0]], "wrist_pos must be a rectangular array"),
    ("hand", "", "hand must be a non-empty hand name"),
    ("hand", 5, "hand must be a non-empty hand name"),
    ("joint_names", NAMES[:-1] + ["0"], r"joint_names must be distinct, \['0'\] repeat"),
    ("joint_names", list(range(J)), "joint_names must be strings"),
    ("joint_names", "0123456789abcdef", "joint_names must be a list"),
    ("joint_names", [], r"grasp_q must have shape \(3, 0\)|joint_names must be a non-empty"),
    ("object_scale", 0.0, "object_scale must be a finite number > 0"),
    ("object_scale", -1.0, "object_scale must be a finite number > 0"),
    ("object_scale", float("nan"), "object_scale must be a finite number > 0"),
    ("object_scale", True, "object_scale must be a number"),
    ("object_scale", "1", "object_scale must be a number"),
    ("meta", [1, 2], "meta must be a dict"),
    ("meta", {"f": object()}, "meta must be JSON-serialisable"),
]


@pytest.mark.parametrize("field,value,match", GRASPSET_BAD,
                         ids=[f"{f}-{i}" for i, (f, _, _) in enumerate(GRASPSET_BAD)])
def test_graspset_refuses_bad_fields(field, value, match):
    with pytest.raises(GraspSetError, match=match):
        _grasps(**{field: value})


def test_graspset_good_inputs():
    g = _grasps()
    assert len(g) == 3 and g.wrist_pos.dtype == np.float64
    empty = _grasps(0, wrist_rot=np.zeros((0, 3, 3)))  # B = 0 is a valid empty set
    assert len(empty) == 0 and empty.grasp_q.shape == (0, J)
    near = _arrays()["wrist_rot"] + 0.2 * ROTATION_TOL  # rotations within the stated tolerance
    assert np.allclose(_grasps(wrist_rot=near).wrist_rot, near)
    # NumPy strings, lists, integers and NumPy scalars in meta are accepted
    g2 = _grasps(hand=np.str_("leap"), joint_names=np.array(NAMES), wrist_pos=_A["wrist_pos"].tolist(),
                 object_scale=np.float32(2.0), meta={"e": np.float32(1.5), "k": np.arange(2)})
    assert g2.hand == "leap" and g2.joint_names == NAMES and g2.object_scale == 2.0


def test_graspset_validate_catches_arrays_edited_in_place():
    g = _grasps()
    g.wrist_pos[1, 0] = np.nan
    with pytest.raises(GraspSetError, match=r"wrist_pos contains NaN or inf \(grasps \[1\]\)"):
        g.validate()
    g = _grasps()
    g.wrist_rot[2] *= 2.0
    with pytest.raises(GraspSetError, match=r"wrist_rot .* grasps \[2\]"):
        g.validate()


@pytest.mark.parametrize("idx,match", [
    ([0, 3], r"indices \[3\] out of range \[0, 3\)"),
    ([-1], r"indices \[-1\] out of range"),
    ([0.0, 1.0], "integer grasp indices or a boolean mask"),
    (np.ones(2, bool), r"boolean mask must have shape \(3,\)"),
    (np.zeros((1, 2), int), "1-D array"),
])
def test_subset_refuses_bad_indices(idx, match):
    with pytest.raises(GraspSetError, match=match):
        _grasps().subset(idx)


def test_subset_and_reorder_good_inputs():
    g = _grasps()
    assert len(g.subset([2, 0])) == 2 and np.array_equal(g.subset([2, 0]).wrist_pos, g.wrist_pos[[2, 0]])
    assert len(g.subset(np.array([True, False, True]))) == 2 and len(g.subset([])) == 0 and len(g.subset(1)) == 1
    r = g.reorder_joints(NAMES[::-1])
    assert np.array_equal(r.grasp_q, g.grasp_q[:, ::-1])
    for bad in (NAMES[:-1], NAMES[:-1] + ["0"], NAMES[:-1] + ["x"]):
        with pytest.raises(GraspSetError, match="not a permutation"):
            g.reorder_joints(bad)


def test_transformed_moves_the_wrists_as_the_transform_moves_points():
    g = _grasps()
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = Rotation.from_euler("zyx", [0.7, -0.2, 0.4]).as_matrix(), [0.1, -0.3, 0.75]
    m = g.transformed(T)
    np.testing.assert_allclose(m.wrist_pos, g.wrist_pos @ T[:3, :3].T + T[:3, 3], atol=1e-12)
    np.testing.assert_allclose(m.wrist_rot, T[:3, :3] @ g.wrist_rot, atol=1e-12)
    np.testing.assert_array_equal(m.grasp_q, g.grasp_q)
    back = m.transformed(np.linalg.inv(T))
    np.testing.assert_allclose(back.wrist_pos, g.wrist_pos, atol=1e-12)
    np.testing.assert_allclose(back.wrist_rot, g.wrist_rot, atol=1e-12)
    with pytest.raises(GraspSetError, match="4 x 4"):
        g.transformed(np.eye(3))


# ----------------------------------------------------------------------------------------------- grasp files
def _rewrite(src, dst, **changes):
    with np.load(src) as z:
        d = dict(z)
    for k, v in changes.items():
        if v is None:
            d.pop(k)
        else:
            d[k] = v
    np.savez(dst, **d)


def _broken_grasp_files(tmp_path):
    ok = tmp_path / "ok.npz"
    _grasps().to_npz(ok)
    raw = ok.read_bytes()
    files = {}

    def put(name, data):
        (tmp_path / name).write_bytes(data)
        files[name] = tmp_path / name

    put("truncated.npz", raw[: len(raw) // 2])
    put("text.npz", b"not a grasp file\n")
    put("empty.npz", b"")
    bad = bytearray(raw)
    bad[len(bad) // 3] ^= 0xFF  # one damaged byte inside an entry: its CRC fails
    put("damaged.npz", bytes(bad))
    np.save(tmp_path / "array.npy", np.zeros(3))
    files["array.npy"] = tmp_path / "array.npy"
    changes = {"no_grasp_q.npz": dict(grasp_q=None), "meta_json.npz": dict(meta=np.array("{bad")),
               "meta_list.npz": dict(meta=np.array("[1, 2]")), "pos_str.npz": dict(wrist_pos=np.full((3, 3), "a")),
               "hand_num.npz": dict(hand=np.array(3.0)), "pickled.npz": dict(meta=np.array({"a": 1}, dtype=object)),
               "rot.npz": dict(wrist_rot=np.ones((3, 3, 3))), "pos_t.npz": dict(wrist_pos=np.zeros((3, 2))),
               "scale.npz": dict(object_scale=np.zeros(2))}
    for name, ch in changes.items():
        _rewrite(ok, tmp_path / name, **ch)
        files[name] = tmp_path / name
    return ok, files


GRASP_FILE_BAD = {
    "missing.npz": "does not exist", "truncated.npz": "damaged or truncated", "text.npz": "not an .npz archive",
    "empty.npz": "empty or truncated", "damaged.npz": "entry '.*' is damaged or truncated",
    "array.npy": "single .npy array", "no_grasp_q.npz": r"lacks the entries \['grasp_q'\]",
    "meta_json.npz": "entry 'meta' is not valid JSON", "meta_list.npz": "'meta' must be a JSON object",
    "pos_str.npz": "entry 'wrist_pos' must hold numbers", "hand_num.npz": "entry 'hand' must hold a string",
    "pickled.npz": "entry 'meta' is a pickled object array", "rot.npz": "wrist_rot must hold rotation matrices",
    "pos_t.npz": r"wrist_pos must have shape \(B, 3\)", "scale.npz": "'object_scale' must be a single value",
}


def test_grasp_file_reader_refuses_broken_files(tmp_path):
    ok, files = _broken_grasp_files(tmp_path)
    files["missing.npz"] = tmp_path / "missing.npz"
    for name, match in GRASP_FILE_BAD.items():
        with pytest.raises(GraspFileError, match=match) as e:
            GraspSet.from_npz(files[name])
        assert name in str(e.value), (name, str(e.value))  # the message names the file
    with pytest.raises(GraspFileError, match="not a regular file"):
        GraspSet.from_npz(tmp_path)
    with pytest.raises(GraspFileError, match="path must be a str"):
        GraspSet.from_npz(5)
    back = GraspSet.from_npz(ok)  # the good file reads back exactly
    g = _grasps()
    assert back.hand == g.hand and back.joint_names == g.joint_names and back.meta == g.meta
    assert np.array_equal(back.wrist_rot, g.wrist_rot) and np.array_equal(back.squeeze_q, g.squeeze_q)


def test_grasp_file_write_is_atomic(tmp_path):
    g = _grasps()
    path = tmp_path / "g.npz"
    g.to_npz(path)
    before = path.read_bytes()
    g.meta["bad"] = object()  # edited after construction: refused before anything is written
    with pytest.raises(GraspSetError, match="meta must be JSON-serialisable"):
        g.to_npz(path)
    assert path.read_bytes() == before
    with pytest.raises(OSError):
        _grasps().to_npz(tmp_path / "no_such_dir" / "g.npz")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["g.npz"]  # no temporary file left behind
    e = _grasps(0, wrist_rot=np.zeros((0, 3, 3)))
    e.to_npz(tmp_path / "empty_set.npz")
    assert len(GraspSet.from_npz(tmp_path / "empty_set.npz")) == 0


def _eval_result(b=3, t=1, d=2):
    rng = np.random.default_rng(1)
    success = rng.random((b, t, d)) > 0.5
    return EvalResult(("lift",) * t if t == 1 else ("lift", "pick_shake"), success,
                      np.where(success, "success", "dropped"), success.mean(-1), rng.random((b, t, d)),
                      rng.random((b, t, d)), rng.random(b), rng.random((b, t, d)), rng.random((b, d, J)),
                      rng.random((b, d, J)), list(NAMES), {"backend": "mujoco_c"})


def test_eval_result_file_round_trip_and_refusals(tmp_path):
    r = _eval_result()
    r.to_npz(tmp_path / "ev.npz")
    back = EvalResult.from_npz(tmp_path / "ev.npz")
    assert back.tasks == r.tasks and back.joint_names == NAMES and back.settings == r.settings
    assert np.array_equal(back.success, r.success) and np.array_equal(back.label, r.label)
    for name, change, match in [
        ("no_label.npz", dict(label=None), r"lacks the entries \['label'\]"),
        ("label_shape.npz", dict(label=np.zeros((2, 1))), r"EvalResult.label must have shape \(3, 1\)"),
        ("reason.npz", dict(reason=np.full((3, 1, 2), "exploded")), r"reason holds \['exploded'\]"),
        ("task.npz", dict(tasks=np.array(["juggle"])), "EvalResult.tasks must be distinct names"),
        ("success.npz", dict(success=np.zeros((3, 1, 2))), "entry 'success' must hold booleans"),
        ("settings.npz", dict(settings=np.array("{")), "entry 'settings' is not valid JSON"),
        ("q.npz", dict(trial_grasp_q=np.zeros((3, 2, 15))), r"trial_grasp_q must have shape \(3, 2, 16\)"),
    ]:
        _rewrite(tmp_path / "ev.npz", tmp_path / name, **change)
        with pytest.raises(GraspFileError, match=match) as e:
            EvalResult.from_npz(tmp_path / name)
        assert name in str(e.value)
    (tmp_path / "cut.npz").write_bytes((tmp_path / "ev.npz").read_bytes()[:100])
    with pytest.raises(GraspFileError, match="cut.npz is damaged or truncated"):
        EvalResult.from_npz(tmp_path / "cut.npz")
    with pytest.raises(GraspFileError, match="does not exist"):
        EvalResult.from_npz(tmp_path / "none.npz")


# ------------------------------------------------------------------------------------------------ DexGraspBench
def test_dexgraspbench_reader_refuses_bad_files(tmp_path):
    d = to_dexgraspbench(_grasps(), "obj.obj")
    save_dexgraspbench(tmp_path / "ok.npy", d)
    assert set(load_dexgraspbench(tmp_path / "ok.npy")) == set(d)
    raw = (tmp_path / "ok.npy").read_bytes()
    (tmp_path / "cut.npy").write_bytes(raw[: len(raw) // 2])
    (tmp_path / "text.npy").write_bytes(b"hello")
    np.save(tmp_path / "array.npy", np.zeros(3))
    np.save(tmp_path / "list.npy", np.array([1, 2], dtype=object), allow_pickle=True)
    np.savez(tmp_path / "arch.npz", a=np.zeros(2))
    for name, match in [("none.npy", "does not exist"), ("cut.npy", "cannot be read"), ("text.npy", "cannot be read"),
                        ("array.npy", "not a DexGraspBench dict"), ("list.npy", "not a DexGraspBench dict"),
                        ("arch.npz", "not a DexGraspBench dict")]:
        with pytest.raises(GraspFileError, match=match) as e:
            load_dexgraspbench(tmp_path / name)
        assert name in str(e.value)


def _dex_data():
    return to_dexgraspbench(_grasps(), "obj.obj")


def _with(key, fn):
    d = _dex_data()
    d[key] = fn(np.array(d[key], dtype=np.float64))
    return d


@pytest.mark.parametrize("data,kw,match", [
    ([1, 2], {}, "data must be a DexGraspBench dict"),
    ({k: v for k, v in _dex_data().items() if k != "grasp_qpos"}, {}, r"lacks \['grasp_qpos'\]"),
    (_with("grasp_qpos", lambda a: a[:, :-1]), {}, r"grasp_qpos must have shape \(B, 23\)"),
    (_with("grasp_qpos", lambda a: a.T), {}, r"grasp_qpos must have shape \(B, 23\)"),
    (_with("squeeze_qpos", lambda a: np.where(np.arange(23) == 3, np.nan, a)), {}, "squeeze_qpos contains NaN"),
    (_with("grasp_qpos", lambda a: np.where((np.arange(23) >= 3) & (np.arange(23) < 7), 0.0, a)), {},
     r"grasp_qpos must hold unit quaternions .* rows \[0, 1, 2\]"),
    (_with("pregrasp_qpos", lambda a: a * np.r_[np.ones(3), 2 * np.ones(4), np.ones(16)]), {},
     "pregrasp_qpos must hold unit quaternions"),
    (_with("grasp_qpos", lambda a: a[:2]), {}, "same number of rows"),
    (_with("obj_scale", lambda a: 0.0), {}, "obj_scale must be > 0"),
    (_with("obj_scale", lambda a: float("nan")), {}, "obj_scale must be finite"),
    (_with("obj_scale", lambda a: "big"), {}, "obj_scale must be one number"),
    (_with("obj_pose", lambda a: a[:6]), {}, r"obj_pose must be 7 finite numbers"),
    (_with("obj_pose", lambda a: np.r_[0, 0, 0, 0, 0, 0, 0.0]), {}, "obj_pose must hold unit quaternions"),
    (_with("grasp_qpos", lambda a: [[1.0, 2.0], [3.0]]), {}, "grasp_qpos must be an array of numbers"),
    (_dex_data(), {"joint_order": ["0"] * 16}, "joint_order must be distinct"),
    (_dex_data(), {"joint_order": "0123"}, "joint_order must be a list"),
    (_dex_data(), {"hand": ""}, "hand must be a non-empty hand name"),
    (_dex_data(), {"pose_tol": -1.0}, "pose_tol must be >= 0"),
])
def test_from_dexgraspbench_refuses_bad_data(data, kw, match):
    with pytest.raises(ValueError, match=match):
        from_dexgraspbench(data, **kw)


def test_dexgraspbench_good_and_bad_export():
    g = _grasps()
    back = from_dexgraspbench(_dex_data(), joint_order=None).reorder_joints(NAMES)
    np.testing.assert_allclose(back.wrist_pos, g.wrist_pos, atol=1e-9)
    np.testing.assert_allclose(back.grasp_q, g.grasp_q, atol=1e-12)
    with pytest.raises(ValueError, match="grasps must be a GraspSet"):
        to_dexgraspbench({"wrist_pos": 0}, "obj.obj")
    with pytest.raises(ValueError, match="obj_path must be a path"):
        to_dexgraspbench(g, 5)
    with pytest.raises(ValueError, match="obj_pose must hold unit quaternions"):
        to_dexgraspbench(g, "obj.obj", obj_pose=[0, 0, 0, 0, 0, 0, 0])
    with pytest.raises(ValueError, match="not a permutation"):
        to_dexgraspbench(g, "obj.obj", joint_order=NAMES[:8])


# --------------------------------------------------------------------------------------------------- optimize
OPT_BAD = [
    (dict(n_grasps=True), "n_grasps must be an integer"),
    (dict(n_grasps=2.5), "n_grasps must be an integer"),
    (dict(n_grasps=2.0), "n_grasps must be an integer"),
    (dict(n_grasps="4"), "n_grasps must be an integer"),
    (dict(n_grasps=0), "n_grasps must be >= 1"),
    (dict(n_grasps=-3), "n_grasps must be >= 1"),
    (dict(n_grasps=10**9), "at most 1048576"),
    (dict(seed=-1), "seed must be >= 0"),
    (dict(seed=1.5), "seed must be an integer"),
    (dict(seed=True), "seed must be an integer"),
    (dict(seed=2**40), "seed must be <= "),
    (dict(hand="shadow"), r"unknown built-in hand 'shadow'; available: \['leap', 'leap_hand_right'\]"),
    (dict(hand="/nowhere/hand.json"), "hand config /nowhere/hand.json does not exist"),
    (dict(device="cuda:9"), r"unknown Warp device 'cuda:9'; this machine has \["),
    (dict(device="tpu"), "unknown Warp device 'tpu'"),
    (dict(cfg={"n_iters": 5}), "cfg must be an OptimizeCfg"),
    (dict(cfg=SimCfg()), "cfg must be an OptimizeCfg"),
]


@pytest.mark.parametrize("kw,match", OPT_BAD, ids=[f"{next(iter(k))}-{i}" for i, (k, _) in enumerate(OPT_BAD)])
def test_optimize_refuses_bad_arguments(box_obj, monkeypatch, kw, match):
    import ifg_warp.synthesis.run as run

    # refusals come before any energy or kernel work
    monkeypatch.setattr(run, "GraspEnergy", lambda *a, **k: pytest.fail("GraspEnergy built for a bad input"))
    with pytest.raises(ValueError, match=match):
        optimize(box_obj, **{"n_grasps": 2, **kw})


def test_optimize_refuses_bad_meshes_and_batches(box_obj):
    with pytest.raises(ObjectMeshError, match="expected a mesh file path or a trimesh.Trimesh, got int"):
        optimize(5, n_grasps=2)
    with pytest.raises(ObjectMeshError, match="not found"):
        optimize("/nowhere/mesh.obj", n_grasps=2)
    with pytest.raises(ValueError, match="meshes must be a list of meshes"):
        optimize_batch(box_obj, n_grasps=2)
    with pytest.raises(ValueError, match="optimize_batch needs at least one mesh"):
        optimize_batch([], n_grasps=2)
    with pytest.raises(ValueError, match="n_grasps has 1 counts for 2 meshes"):
        optimize_batch([box_obj, box_obj], n_grasps=[2])
    with pytest.raises(ValueError, match=r"n_grasps\[1\] must be >= 1"):
        optimize_batch([box_obj, box_obj], n_grasps=[2, 0])
    with pytest.raises(ValueError, match="region_faces must be a list"):
        optimize_batch([box_obj], np.array([0, 1]), n_grasps=2)
    with pytest.raises(HandConfigError):  # the hand layer's error is a ValueError too
        optimize(box_obj, n_grasps=2, hand=None)


def test_optimize_good_arguments(box_obj):
    res = optimize(box_obj, np.arange(4), n_grasps=np.int64(2), cfg=OptimizeCfg(n_iters=2, refine_iters=0),
                   seed=np.int32(3))
    assert len(res.grasps) == 2 and res.grasps.meta["seed"] == 3 and np.all(np.isfinite(res.energy))


def test_resolve_device_lists_the_devices():
    assert str(resolve_device("cpu")) == "cpu"
    with pytest.raises(ValueError, match=r"unknown Warp device 'gpu:1'; this machine has \[.*'cpu'"):
        resolve_device("gpu:1")


# --------------------------------------------------------------------------------------------------- evaluate
@pytest.fixture
def no_scene(monkeypatch):
    """Any scene work fails the test: evaluate's refusals must come first."""
    import ifg_warp.sim.scene_cache as sc

    def fail(*a, **k):
        pytest.fail("evaluate started building a scene for a bad input")

    monkeypatch.setattr(sc, "scene_key", fail)  # the first step of every scene, kept or built
    monkeypatch.setattr(sc, "object_pieces_for", fail)
    monkeypatch.setattr(sc, "HandObjectTemplate", fail)


def _cage_with(cage, **override):
    _, g = cage
    d = dict(hand=g.hand, joint_names=g.joint_names, wrist_pos=g.wrist_pos, wrist_rot=g.wrist_rot, grasp_q=g.grasp_q,
             pregrasp_q=g.pregrasp_q, squeeze_q=g.squeeze_q)
    return GraspSet(**{**d, **override})


def test_evaluate_refuses_zero_grasps_quickly(cage, no_scene):
    box, g = cage
    t = time.perf_counter()
    with pytest.raises(ValueError, match=r"grasps is empty \(0 grasps\)"):
        evaluate(g.subset([]), box)
    assert time.perf_counter() - t < 2.0


def test_evaluate_refuses_bad_grasps(cage, no_scene):
    box, g = cage
    with pytest.raises(ValueError, match="grasps must be a GraspSet, got dict"):
        evaluate({"wrist_pos": 0}, box)
    with pytest.raises(ValueError, match=r"grasps.hand is 'shadow_hand', but the simulator has the hand "
                                         r"'leap_hand_right' only"):
        evaluate(_cage_with(cage, hand="shadow_hand"), box)
    with pytest.raises(ValueError, match="grasps.joint_names .* are not a permutation of the leap_hand_right joints"):
        evaluate(_cage_with(cage, joint_names=[f"j{i}" for i in range(16)]), box)
    short = _cage_with(cage, joint_names=g.joint_names[:15], grasp_q=g.grasp_q[:, :15], pregrasp_q=g.pregrasp_q[:, :15],
                       squeeze_q=g.squeeze_q[:, :15])
    with pytest.raises(ValueError, match="not a permutation"):
        evaluate(short, box)
    nan = _cage_with(cage)
    nan.wrist_pos[0, 2] = np.nan  # edited after construction
    with pytest.raises(GraspSetError, match="wrist_pos contains NaN"):
        evaluate(nan, box)
    skew = _cage_with(cage)
    skew.wrist_rot[0, 0, 1] += 0.1
    with pytest.raises(GraspSetError, match="wrist_rot must hold rotation matrices"):
        evaluate(skew, box)
    shape = _cage_with(cage)
    shape.grasp_q = shape.grasp_q.T
    with pytest.raises(GraspSetError, match=r"grasp_q must have shape \(1, 16\)"):
        evaluate(shape, box)


@pytest.mark.parametrize("kw,match", [
    (dict(tasks="lift"), r"tasks must be a sequence of task names such as \('lift',\)"),
    (dict(tasks=("juggle",)), "tasks must be distinct names from"),
    (dict(tasks=()), "tasks must be distinct names from"),
    (dict(tasks=("lift", "lift")), "tasks must be distinct names from"),
    (dict(tasks=5), "tasks must be a sequence"),
    (dict(perturbations=True), "perturbations must be an integer"),
    (dict(perturbations=1.5), "perturbations must be an integer"),
    (dict(perturbations=2.0), "perturbations must be an integer"),
    (dict(perturbations=-1), "perturbations must be >= 0"),
    (dict(perturbations=10**7), "perturbations must be <= 1000"),
    (dict(cfg={"dt": 0.01}), "cfg must be a SimCfg"),
    (dict(cfg=OptimizeCfg()), "cfg must be a SimCfg"),
    (dict(device="cuda:9"), "unknown Warp device 'cuda:9'"),
])
def test_evaluate_refuses_bad_arguments(cage, no_scene, kw, match):
    box, g = cage
    with pytest.raises(ValueError, match=match):
        evaluate(g, box, **kw)


@pytest.mark.parametrize("mesh", [np.zeros((3, 3)), "box.obj", None, trimesh.Trimesh()],
                         ids=["array", "path", "none", "empty"])
def test_evaluate_refuses_non_meshes(cage, no_scene, mesh):
    with pytest.raises(ValueError, match="mesh must be a trimesh.Trimesh or an ObjectMesh|mesh is empty"):
        evaluate(cage[1], mesh)


def test_evaluate_good_arguments(cage):
    box, g = cage
    res = evaluate(g, box, tasks=["lift"], perturbations=np.int64(0), cfg=SimCfg())
    assert res.tasks == ("lift",) and res.success.shape == (1, 1, 1) and res.success[0, 0, 0]


def test_filter_grasps_checks(cage):
    g = _grasps(3)
    r = _eval_result(3)
    kept = filter_grasps(g, r, "lift", 0.5)
    assert len(kept) == int((r.labels("lift") >= 0.5).sum())
    for args, match in [((g.subset([0, 1]), r), "result has 3 grasps but the GraspSet has 2"),
                        ((g, r, "pick_shake"), "task 'pick_shake' was not evaluated"),
                        ((g, r, 5), "task must be a task name"),
                        ((g, r, "lift", 1.5), "threshold must be <= 1.0"),
                        ((g, r, "lift", float("nan")), "threshold must be finite"),
                        ((g, r, "lift", "0.5"), "threshold must be a number"),
                        ((g, {"label": 0}), "result must be an EvalResult"),
                        (([1], r), "grasps must be a GraspSet"),
                        ((g.reorder_joints(NAMES[::-1]).subset([0, 1, 2]), r), None)]:
        if match is None:  # the same joints in another order are the same grasps
            assert len(filter_grasps(*args)) == len(kept)
            continue
        with pytest.raises(ValueError, match=match):
            filter_grasps(*args)
    other = _eval_result(3)
    other.joint_names = [f"j{i}" for i in range(J)]
    with pytest.raises(ValueError, match="result was simulated with joints"):
        filter_grasps(g, other)


# ------------------------------------------------------------------------------------------- propose_regions
@pytest.fixture
def no_render(monkeypatch):
    """Any rendering fails the test: propose_regions' refusals must come first."""
    import ifg_warp.regions.propose as pr

    monkeypatch.setattr(pr, "render", lambda *a, **k: pytest.fail("rendered for a bad input"))


REGION_BAD = [
    (dict(prompt=""), "prompt must be a non-empty label"),
    (dict(prompt="   "), "prompt must be a non-empty label"),
    (dict(prompt=5), "prompt must be a label \\(str\\) or a list of labels, got int"),
    (dict(prompt=None), "prompt must be a label"),
    (dict(prompt=[]), "got an empty list"),
    (dict(prompt=["handle", ""]), "list of non-empty labels"),
    (dict(prompt="the part"), "prompt 'the part' names no part: it holds only stop words"),
    (dict(prompt="grasp the"), "holds only stop words"),
    (dict(prompt="", labeler=lambda *a: ["handle"]), "non-empty task string when a labeler is given"),
    (dict(labeler=5), "labeler must be callable"),
    (dict(n_views=0), "n_views must be >= 1"),
    (dict(n_views=-4), "n_views must be >= 1"),
    (dict(n_views=2.5), "n_views must be an integer"),
    (dict(n_views=True), "n_views must be an integer"),
    (dict(n_views=None), "n_views must be an integer"),
    (dict(n_views=10**6), "n_views must be <= 1024"),
    (dict(cameras="orbit"), "cameras must be 'sphere', 'dome' or a Cameras instance, got 'orbit'"),
    (dict(cameras=5), "cameras must be 'sphere', 'dome' or a Cameras instance"),
    (dict(segmenter=5), "segmenter must be callable"),
    (dict(cfg={"width": 32}), "cfg must be a RegionCfg"),
    (dict(views=np.zeros((1, 4, 4), np.int32)), "views must be a RenderResult"),
    (dict(device="cuda:9"), "device: unknown Warp device 'cuda:9'"),
]


@pytest.mark.parametrize("kw,match", REGION_BAD, ids=[f"{next(iter(k))}-{i}" for i, (k, _) in enumerate(REGION_BAD)])
def test_propose_regions_refuses_bad_arguments(mug, no_render, kw, match):
    kw = {"prompt": "handle", "n_views": 4, **kw}
    with pytest.raises(RegionError, match=match):
        propose_regions(mug, kw.pop("prompt"), **kw)


def test_propose_regions_refuses_bad_meshes_and_foreign_views(mug, no_render):
    with pytest.raises(RegionError, match="mesh must be a trimesh.Trimesh or an ObjectMesh, got str"):
        propose_regions("mug.obj", "handle")
    with pytest.raises(RegionError, match="mesh is empty"):
        propose_regions(trimesh.Trimesh(), "handle")


def test_propose_regions_views_must_show_this_mesh(mug):
    cfg = RegionCfg(width=32, height=32)
    views = render(mug, make_cameras(mug, "sphere", 4, cfg), cfg=cfg.render)
    hammer = builtin_object("hammer")
    with pytest.raises(RegionError, match=r"views were rendered from a mesh of \d+ faces, not this mesh"):
        propose_regions(hammer, "handle", views=views, cfg=cfg)
    moved = mug.copy()
    moved.apply_translation([0.5, 0.0, 0.0])
    with pytest.raises(RegionError, match="views were rendered from another mesh"):
        propose_regions(moved, "handle", views=views, cfg=cfg)
    # views built from arrays (no record of their mesh): face ids beyond this mesh's faces are refused
    fid = np.full((1, 8, 8), len(mug.faces) + 5, np.int32)
    with pytest.raises(RegionError, match="out of range for this mesh"):
        propose_regions(mug, "handle", views=views.__class__(face_ids=fid), cfg=cfg)
    # the good calls: the same views on their own mesh, and a fresh render
    a = propose_regions(mug, "handle", views=views, cfg=cfg)
    b = propose_regions(mug, ["handle"], n_views=np.int64(4), cfg=cfg)
    assert len(a.region_faces["handle"]) > 0 and np.array_equal(a.region_faces["handle"], b.region_faces["handle"])


@pytest.mark.parametrize("kw,err,match", [
    (dict(prompt="the"), RegionError, "holds only stop words"),
    (dict(prompt=3), RegionError, "prompt must be a label"),
    (dict(n_grasps=0), ValueError, "n_grasps must be >= 1"),
    (dict(seed=-2), ValueError, "seed must be >= 0"),
    (dict(optimize_cfg=RegionCfg()), ValueError, "optimize_cfg must be an OptimizeCfg"),
    (dict(region_cfg=OptimizeCfg()), RegionError, "region_cfg must be a RegionCfg"),
    (dict(hand="allegro"), HandConfigError, "unknown built-in hand 'allegro'"),
    (dict(device="cuda:9"), ValueError, "unknown Warp device"),
    (dict(n_views=0), RegionError, "n_views must be >= 1"),
])
def test_generate_checks_everything_before_rendering(mug, no_render, kw, err, match):
    kw = {"prompt": "handle", "n_grasps": 2, **kw}
    with pytest.raises(err, match=match):
        generate(mug, kw.pop("prompt"), **kw)


# -------------------------------------------------------------------------------------------------------- CLI
@pytest.mark.parametrize("args,match", [
    (["--object", "teapot"], r"--object 'teapot' is not a built-in object; choose one of \['mug'"),
    (["--n-grasps", "-3"], "--n-grasps must be >= 1, got -3"),
    (["--iters", "-1"], "--iters must be >= 0"),
    (["--sim-trials", "0"], "--sim-trials must be >= 1"),
    (["--seed", "-1"], "--seed must be >= 0"),
    (["--device", "cuda:9"], "--device: unknown Warp device 'cuda:9'"),
    (["--prompt", "the part"], "--prompt: .*holds only stop words"),
    (["--prompt", ""], "--prompt: prompt must be a non-empty label"),
])
def test_cli_user_mistakes_print_one_line(tmp_path, capsys, monkeypatch, args, match):
    import re

    monkeypatch.delenv("IFG_WARP_DEBUG", raising=False)
    rc = main(["demo", "--out", str(tmp_path / "out"), *args])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 1 and len(err) == 1 and err[0].startswith("ifg-warp: error: "), err
    assert re.search(match, err[0]), err[0]


def test_cli_unwritable_out_and_debug(tmp_path, capsys, monkeypatch):
    monkeypatch.delenv("IFG_WARP_DEBUG", raising=False)
    (tmp_path / "afile").write_text("x")
    assert main(["demo", "--out", str(tmp_path / "afile" / "sub")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--out" in err[0] and "is not a writable folder" in err[0], err
    with pytest.raises(ValueError, match="--object 'teapot'"):  # --debug: the exception itself, with its traceback
        main(["demo", "--object", "teapot", "--debug"])
    monkeypatch.setenv("IFG_WARP_DEBUG", "1")
    with pytest.raises(ValueError, match="--n-grasps"):
        main(["demo", "--n-grasps", "0"])
    with pytest.raises(SystemExit) as e:  # argument syntax: tyro's own error, exit status 2
        main(["demo", "--n-grasps", "many"])
    assert e.value.code == 2


def test_cli_console_script_exit_status(tmp_path):
    env = dict(os.environ)
    env.pop("IFG_WARP_DEBUG", None)
    p = subprocess.run([sys.executable, "-m", "ifg_warp.cli", "demo", "--object", "teapot", "--out", str(tmp_path)],
                       capture_output=True, text=True, env=env, timeout=120)
    lines = [ln for ln in p.stderr.splitlines() if not ln.startswith("Warp CUDA warning")]  # Warp's own start-up note
    assert p.returncode == 1 and lines == [lines[0]] and lines[0].startswith("ifg-warp: error: --object 'teapot'"), \
        p.stderr
    assert "Traceback" not in p.stderr


@pytest.mark.parametrize("faces, what", [(np.zeros(0, np.int64), "empty"), (np.array([[0, 1]]), "1-D"),
                                         (np.array([-1]), "out of range"), (np.array([0.5]), "integer")])
def test_grasp_energy_refuses_bad_region_faces(faces, what):
    """The energy's own constructor checks ``region_faces`` like ``optimize`` does (before any device work)."""
    from ifg_warp import load_hand, load_object
    from ifg_warp.synthesis import GraspEnergy

    import trimesh

    obj = load_object(trimesh.creation.box(extents=(0.05, 0.05, 0.05)), name="box")
    with pytest.raises(ValueError, match="region_faces") as e:
        GraspEnergy(load_hand("leap"), [obj], np.zeros(2, int), region_faces=[faces], device="cpu")
    assert what in str(e.value)
    with pytest.raises(ValueError, match="region_faces has 2 entries for 1 objects"):
        GraspEnergy(load_hand("leap"), [obj], np.zeros(2, int), region_faces=[None, None], device="cpu")
