"""Known-answer physics tests of the Newton/MuJoCo grasp evaluation (CPU: MuJoCo C, packed copies)."""

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from ifg_warp.grasps import GraspSet
from ifg_warp.sim import EvalResult, Failure, SimCfg, box_cage_grasp, evaluate, filter_grasps, schedule
from ifg_warp.sim_scene import object_pieces

OVERLAP = 0.010  # [m] how far the "penetrating" case pushes the box into the palm


def _stack(*sets):
    g0 = sets[0]
    cat = lambda k: np.concatenate([getattr(s, k) for s in sets])  # noqa: E731
    return GraspSet(g0.hand, g0.joint_names, cat("wrist_pos"), cat("wrist_rot"), cat("grasp_q"), cat("pregrasp_q"),
                    cat("squeeze_q"))


@pytest.fixture(scope="module")
def cases():
    """0 cage (holds), 1 open hand at the cage pose, 2 closing hand 15 cm away, 3 palm 1 cm inside the box."""
    box, cage = box_cage_grasp()
    open_ = GraspSet(cage.hand, cage.joint_names, cage.wrist_pos, cage.wrist_rot, cage.pregrasp_q, cage.pregrasp_q,
                     cage.pregrasp_q)
    far = GraspSet(cage.hand, cage.joint_names, cage.wrist_pos + [0.0, 0.0, 0.15], cage.wrist_rot, cage.grasp_q,
                   cage.pregrasp_q, cage.squeeze_q)
    # the box top is 4 mm below the palm face: lowering the hand by 4 mm + OVERLAP puts the palm OVERLAP deep
    pen = GraspSet(cage.hand, cage.joint_names, cage.wrist_pos - [0.0, 0.0, 0.004 + OVERLAP], cage.wrist_rot,
                   cage.grasp_q, cage.pregrasp_q, cage.squeeze_q)
    gs = _stack(cage, open_, far, pen)
    res = evaluate(gs, box, tasks=("lift", "pick_shake"), perturbations=1)
    return box, gs, res


def test_known_cases(cases):
    box, gs, res = cases
    assert isinstance(res, EvalResult) and res.tasks == ("lift", "pick_shake")
    assert res.success.shape == (4, 2, 2) and res.reason.shape == (4, 2, 2) and res.label.shape == (4, 2)
    # caged box: holds in Lift and Pick & Shake, for the grasp and its perturbation
    assert res.reason[0].tolist() == [["success"] * 2] * 2, res.reason[0]
    assert np.all(res.pos_change[0] < 0.03) and np.all(res.rot_change[0] < 25.0)
    cfg = SimCfg()
    np.testing.assert_allclose(res.palm_rise[:3, 0], cfg.lift_height, atol=0.01)  # the wrist really lifted
    np.testing.assert_allclose(res.palm_rise[:3, 1], cfg.shake_lift_height, atol=0.01)
    # open hand and a hand far from the object: the box falls
    assert np.all(res.reason[1] == Failure.DROPPED.value), res.reason[1]
    assert np.all(res.reason[2] == Failure.DROPPED.value), res.reason[2]
    assert np.all(res.pos_change[1:3] > 0.5)  # fell far in ~1 s
    # interpenetrating start flagged; depth = the imposed overlap (palm face fully over the box top)
    assert np.all(res.reason[3] == Failure.START_COLLISION.value)
    assert res.start_penetration[3] == pytest.approx(OVERLAP, abs=1e-4)
    assert np.all(res.start_penetration[:3] == 0.0)
    np.testing.assert_allclose(res.label, res.success.mean(-1))
    np.testing.assert_array_equal(res.label[:, 0], [1.0, 0.0, 0.0, 0.0])
    assert res.settings["backend"] == "mujoco_c" and res.settings["object_mass"] == pytest.approx(500 * 0.05 * 0.09 * 0.05)


def test_determinism_and_copies_do_not_interact(cases):
    box, gs, res = cases
    sub = gs.subset([0, 1])
    a = evaluate(sub, box, tasks=("lift",), perturbations=1)
    b = evaluate(sub, box, tasks=("lift",), perturbations=1)
    np.testing.assert_array_equal(a.success, b.success)
    np.testing.assert_array_equal(a.pos_change, b.pos_change)  # bit-identical reruns (MuJoCo C)
    np.testing.assert_array_equal(a.rot_change, b.rot_change)
    # same trials packed with different neighbours (8 copies above vs 4 here): same outcome
    np.testing.assert_array_equal(a.reason, res.reason[:2, :1])
    np.testing.assert_allclose(a.pos_change[0], res.pos_change[0, :1], atol=2e-3)


def test_cpu_worker_processes_give_the_same_results(cases):
    """cpu_workers=2 splits the grasps over two spawned processes: same trials, same outcomes."""
    import dataclasses

    box, gs, res = cases
    cfg = dataclasses.replace(SimCfg(), cpu_workers=2)
    par = evaluate(gs, box, tasks=("lift", "pick_shake"), perturbations=1, cfg=cfg)
    assert par.settings["cpu_workers"] == 2 and par.settings["n_trials"] == res.success.size
    np.testing.assert_array_equal(par.reason, res.reason)
    np.testing.assert_array_equal(par.trial_grasp_q, res.trial_grasp_q)  # perturbations drawn once, by the parent
    # other copy neighbours, same physics (grasp 3 starts interpenetrating: flagged, its motion is chaotic)
    np.testing.assert_allclose(par.pos_change[:3], res.pos_change[:3], atol=2e-3)
    np.testing.assert_array_equal(par.start_penetration, res.start_penetration)


def test_sideways_palm_cage_holds():
    R = Rotation.from_euler("x", 90, degrees=True).as_matrix()  # palm faces +y: gravity along the finger row
    box, g = box_cage_grasp(wrist_rot=R)
    res = evaluate(g, box, tasks=("lift",), perturbations=0)
    assert res.reason[0, 0, 0] == "success", (res.pos_change, res.rot_change)
    assert res.palm_rise[0, 0, 0] == pytest.approx(SimCfg().lift_height, abs=0.01)  # world-z lift, palm turned


def test_perturbations_seeded_and_within_limits(cases):
    _, gs, res = cases
    np.testing.assert_array_equal(res.trial_grasp_q[:, 0], gs.grasp_q)
    np.testing.assert_array_equal(res.trial_squeeze_q[:, 0], gs.squeeze_q)
    d = res.trial_grasp_q[:, 1] - gs.grasp_q
    assert np.abs(d).max() > 1e-3
    # the same noise on grasp and squeeze (unless clipped at a limit)
    dq = res.trial_squeeze_q[:, 1] - gs.squeeze_q
    from ifg_warp.sim_scene import HandObjectTemplate

    t = HandObjectTemplate(object_pieces(trimesh.creation.box(extents=(0.05, 0.05, 0.05))), SimCfg(), gs.joint_names)
    inside = (res.trial_squeeze_q[:, 1] > t.lower + 1e-9) & (res.trial_squeeze_q[:, 1] < t.upper - 1e-9) & \
             (res.trial_grasp_q[:, 1] > t.lower + 1e-9) & (res.trial_grasp_q[:, 1] < t.upper - 1e-9)
    np.testing.assert_allclose(d[inside], dq[inside], atol=1e-12)
    assert np.all(res.trial_grasp_q >= t.lower - 1e-12) and np.all(res.trial_grasp_q <= t.upper + 1e-12)


def test_filter_grasps(cases):
    _, gs, res = cases
    kept = filter_grasps(gs, res, task="lift", threshold=0.9)
    assert len(kept) == 1
    np.testing.assert_array_equal(kept.wrist_pos, gs.wrist_pos[:1])
    assert kept.meta["sim_label_lift"] == [1.0]
    assert len(filter_grasps(gs, res, task="pick_shake", threshold=0.0)) == 4
    with pytest.raises(ValueError, match="threshold"):
        filter_grasps(gs, res, threshold=1.5)
    with pytest.raises(ValueError, match="grasps"):
        filter_grasps(gs.subset([0]), res)


def test_schedule_known_values():
    cfg = SimCfg()
    s = schedule("lift", cfg)
    total = cfg.close_time + cfg.squeeze_time + cfg.settle_time + cfg.lift_time + cfg.hold_time
    assert s["n_steps"] == int(np.ceil(total / cfg.dt))
    assert s["disp"][-1, 2] == pytest.approx(cfg.lift_height) and np.allclose(s["disp"][:, :2], 0)
    np.testing.assert_allclose(np.diff(s["disp"][:, 2]) / cfg.dt, s["vel"][1:, 2], atol=0.02)  # vel = d disp/dt
    assert not s["gravity"][0] and s["gravity"][-1]
    assert s["s_close"][-1] == 1.0 and s["s_squeeze"][-1] == 1.0
    sh = schedule("pick_shake", cfg)
    assert np.abs(sh["disp"][:, 0]).max() == pytest.approx(cfg.shake_amplitude, rel=1e-3)
    assert sh["disp"][:, 2].max() == pytest.approx(cfg.shake_lift_height + cfg.shake_amplitude, rel=1e-3)
    assert sh["disp"][-1, 2] == pytest.approx(cfg.shake_lift_height, abs=1e-9)


def test_object_pieces_convex_and_concave(tmp_path):
    assert len(object_pieces(trimesh.creation.box(extents=(0.1, 0.1, 0.1)))) == 1
    # a U shape (concave): decomposed into several convex parts covering its volume
    parts = [trimesh.creation.box(extents=e, transform=trimesh.transformations.translation_matrix(c))
             for e, c in (((0.1, 0.02, 0.02), (0, 0, 0)), ((0.02, 0.02, 0.08), (-0.04, 0, 0.05)),
                          ((0.02, 0.02, 0.08), (0.04, 0, 0.05)))]
    u = trimesh.boolean.union(parts) if trimesh.boolean.engines_available else trimesh.util.concatenate(parts)
    pieces = object_pieces(u, cache_dir=str(tmp_path))
    assert len(pieces) >= 3
    vol = sum(p.volume for p in pieces)
    assert vol == pytest.approx(0.1 * 0.02 * 0.02 + 2 * 0.02 * 0.02 * 0.08, rel=0.35)
    assert all(p.is_convex for p in pieces)


def test_bad_input(cases):
    box, gs, _ = cases
    with pytest.raises(ValueError, match="tasks"):
        evaluate(gs, box, tasks=("juggle",))
    with pytest.raises(ValueError, match="perturbations"):
        evaluate(gs, box, perturbations=-1)
    with pytest.raises(ValueError, match="GraspSet"):
        evaluate({"wrist_pos": 0}, box)
    bad = GraspSet(gs.hand, [f"j{i}" for i in range(16)], gs.wrist_pos, gs.wrist_rot, gs.grasp_q, gs.pregrasp_q,
                   gs.squeeze_q)
    with pytest.raises(ValueError, match="joint_names"):
        evaluate(bad, box, tasks=("lift",), perturbations=0)
    with pytest.raises(ValueError, match="dt"):
        SimCfg(dt=0.0)
    with pytest.raises(ValueError, match="cone"):
        SimCfg(cone="square")
    with pytest.raises(ValueError, match="trimesh"):
        evaluate(gs, np.zeros((3, 3)), tasks=("lift",))


def test_optimiser_grasp_holds_on_repeated_runs():
    """A grasp from ``ifg_warp.optimize`` that holds in Lift holds again when re-simulated."""
    from ifg_warp.optimize import optimize
    box = trimesh.creation.box(extents=(0.06, 0.06, 0.06))
    out = optimize(box, n_grasps=16, seed=0)
    gs = out.grasps.subset(np.nonzero(out.valid)[0]) if out.valid.any() else out.grasps
    first = evaluate(gs, box, tasks=("lift",), perturbations=0)
    held = np.nonzero(first.success[:, 0, 0])[0]
    assert len(held) >= 1, f"no optimiser grasp held: {first.reason[:, 0, 0]}"
    again = evaluate(gs.subset(held), box, tasks=("lift",), perturbations=0)
    assert again.success.all(), again.reason


def test_gpu_code_path_mujoco_warp_separate_worlds_on_cpu(cases):
    """The GPU path (MuJoCo Warp, one Newton world per trial) run on the Warp CPU device: same verdicts."""
    box, gs, _ = cases
    cfg = SimCfg(backend="mujoco_warp", lift_height=0.05, lift_time=0.2, hold_time=0.1)
    res = evaluate(gs.subset([0, 1]), box, tasks=("lift",), perturbations=0, cfg=cfg)
    assert res.settings["backend"] == "mujoco_warp"
    assert res.reason[:, 0, 0].tolist() == ["success", "dropped"], (res.pos_change, res.rot_change)
    with pytest.raises(ValueError, match="backend"):
        SimCfg(backend="physx")


@pytest.mark.cuda
def test_cuda_known_cases(cases):
    box, gs, res_cpu = cases
    res = evaluate(gs, box, tasks=("lift", "pick_shake"), perturbations=1, device="cuda:0")
    assert res.settings["backend"] == "mujoco_warp"
    np.testing.assert_array_equal(res.reason, res_cpu.reason)
