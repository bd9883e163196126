"""Known-answer physics tests of the Newton/MuJoCo grasp evaluation (CPU: MuJoCo C, packed copies)."""

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from ifg_warp.hand import GraspSet
from ifg_warp.sim import EvalResult, Failure, SimCfg, box_cage_grasp, evaluate, filter_grasps, schedule, trial_verdicts
from ifg_warp.sim import object_pieces

OVERLAP = 0.010  # [m] how far the "penetrating" case pushes the box into the palm
#: a short lift and hold (SimCfg.override paths) for the MuJoCo Warp code-path tests on the CPU
QUICK_LIFT = {"protocol.lift_height": 0.05, "protocol.lift_time": 0.2, "protocol.hold_time": 0.1}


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
    np.testing.assert_allclose(res.palm_rise[:3, 0], cfg.protocol.lift_height, atol=0.01)  # the wrist really lifted
    # sequential protocol: Pick & Shake shakes at the lifted height and ends there
    np.testing.assert_allclose(res.palm_rise[:3, 1], cfg.protocol.lift_height, atol=0.01)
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
    assert res.settings["backend"]["name"] == "mujoco_c" and res.settings["object_mass"] == pytest.approx(500 * 0.05 * 0.09 * 0.05)
    # the settings hold the SimCfg as run (the backend that ran in place of "auto"): its groups rebuild it
    groups = {k: res.settings[k] for k in SimCfg().to_dict()}
    assert SimCfg.from_dict(groups) == cfg.override({"backend.name": "mujoco_c"})


def test_known_cases_at_the_finer_time_step(cases):
    """The calibration holds at the finer dt 2 ms as at the default 4 ms: the same verdicts for the cage, the open and
    the far hand and the interpenetrating start."""
    box, gs, res = cases
    assert SimCfg().physics.dt == pytest.approx(0.004)
    fine = evaluate(gs, box, tasks=("lift", "pick_shake"), perturbations=1, cfg=SimCfg(physics={"dt": 0.002}))
    np.testing.assert_array_equal(fine.reason, res.reason)
    assert np.all(fine.pos_change[0] < 0.03) and np.all(fine.rot_change[0] < 25.0)


def test_trial_verdicts_take_the_first_failure_that_applies():
    """``trial_verdicts`` (vectorised) against the rule written out per trial, on every combination of the five
    failure conditions just above / below their thresholds."""
    from itertools import product

    cfg = SimCfg()
    eps = 1e-4
    combos = np.array(list(product([0, 1], repeat=5)), bool)  # start collision, nan, dropped, slipped pos, slipped rot
    ok = cfg.success
    pen = np.where(combos[:, 0], ok.start_penetration_tol + eps, ok.start_penetration_tol - eps)
    res = dict(nan=combos[:, 1], last_dp=np.where(combos[:, 2], ok.drop_distance + eps, 0.0),
               max_dp=np.where(combos[:, 3] | combos[:, 2], ok.max_pos_change + eps, ok.max_pos_change - eps),
               max_dr=np.where(combos[:, 4], ok.max_rot_change + eps, ok.max_rot_change - eps))
    got = trial_verdicts(pen, res, cfg)
    names = [Failure.START_COLLISION, Failure.NAN, Failure.DROPPED, Failure.SLIPPED_POS, Failure.SLIPPED_ROT]
    for c, g in zip(combos, got):
        want = next((n.value for n, on in zip(names, c) if on), Failure.SUCCESS.value)
        assert g == want, (c, g, want)
    assert set(got) == {n.value for n in names} | {Failure.SUCCESS.value}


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


def _same_outcomes(a, b):
    for k in ("success", "reason", "pos_change", "rot_change", "palm_rise", "start_penetration", "label"):
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k), err_msg=k)


def test_a_kept_scene_gives_the_outcomes_of_a_fresh_one(cases):
    """The next call on the same mesh and settings reuses the last call's pieces and template (``scene_reused``),
    even after other grasps: the outcomes of a fresh scene, bit for bit; other settings or another mesh build their
    own scene."""
    from ifg_warp.sim import clear_scene_cache

    box, gs, _ = cases
    a, b = gs.subset([1, 2]), gs.subset([0, 3])
    clear_scene_cache()
    fresh = evaluate(b, box, tasks=("lift",), perturbations=1)
    other = evaluate(a, box, tasks=("lift",), perturbations=1)
    kept = evaluate(b, box, tasks=("lift",), perturbations=1)
    assert not fresh.settings["scene_reused"] and other.settings["scene_reused"] and kept.settings["scene_reused"]
    assert kept.settings["timings"]["template_s"] < fresh.settings["timings"]["template_s"]
    _same_outcomes(fresh, kept)
    assert not evaluate(b, box, tasks=("lift",), perturbations=0,
                        cfg=SimCfg(contact={"object_friction": 0.9})).settings["scene_reused"]
    moved = trimesh.Trimesh(box.vertices + [0.0, 0.0, 1e-4], box.faces, process=False)
    assert not evaluate(b, moved, tasks=("lift",), perturbations=0).settings["scene_reused"]


def test_the_cpu_mirror_capacity_leaves_the_outcomes_alone(cases, monkeypatch):
    """MuJoCo C: Newton's MuJoCo Warp mirror sized by ``cpu_mirror_capacity`` (the default) gives the outcomes of
    the mirror sized by MuJoCo Warp's own loop over the geom pairs; a capacity below the start state's Jacobian
    falls back to that sizing."""
    import ifg_warp.sim.batch as batch
    import ifg_warp.sim.solver as solver
    from ifg_warp.sim import HandObjectTemplate

    box, gs, res = cases
    sub = gs.subset([0, 1])  # two copies: 56 dofs, a sparse Jacobian (the mirror's capacity counts)
    t = HandObjectTemplate(object_pieces(box), SimCfg(), list(sub.joint_names))
    trials = (sub.wrist_pos, sub.wrist_rot, sub.pregrasp_q, sub.grasp_q, sub.squeeze_q)
    run = batch.TrialBatch(t, *trials, SimCfg(), "cpu", True)
    nv = run.model.joint_dof_count
    assert bool(run.solver.mjw_model.is_sparse) and run.solver.mjw_data.njmax_nnz == solver.CPU_MIRROR_ROWS * nv
    monkeypatch.setattr(solver, "CPU_MIRROR_ROWS", 0)  # below any Jacobian: Newton refuses it, the default sizes it
    assert 0 < batch.TrialBatch(t, *trials, SimCfg(), "cpu", True).solver.mjw_data.njmax_nnz != solver.CPU_MIRROR_ROWS
    own = solver.solver_options
    monkeypatch.setattr(batch, "solver_options",
                        lambda cfg, n, *, use_cpu, n_dofs=None, **kw: own(cfg, n, use_cpu=use_cpu, **kw))
    _same_outcomes(evaluate(gs, box, tasks=("lift", "pick_shake"), perturbations=1), res)


def test_cpu_worker_processes_give_the_same_results(cases):
    """backend.cpu_workers=2 splits the grasps over two spawned processes: same trials, same outcomes."""
    import dataclasses

    box, gs, res = cases
    base = SimCfg()
    cfg = dataclasses.replace(base, backend=dataclasses.replace(base.backend, cpu_workers=2))
    par = evaluate(gs, box, tasks=("lift", "pick_shake"), perturbations=1, cfg=cfg)
    assert par.settings["backend"]["cpu_workers"] == 2 and par.settings["n_trials"] == res.success.size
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
    assert res.palm_rise[0, 0, 0] == pytest.approx(SimCfg().protocol.lift_height, abs=0.01)  # world-z lift, palm turned


def test_perturbations_seeded_and_within_limits(cases):
    _, gs, res = cases
    np.testing.assert_array_equal(res.trial_grasp_q[:, 0], gs.grasp_q)
    np.testing.assert_array_equal(res.trial_squeeze_q[:, 0], gs.squeeze_q)
    d = res.trial_grasp_q[:, 1] - gs.grasp_q
    assert np.abs(d).max() > 1e-3
    # the same noise on grasp and squeeze (unless clipped at a limit)
    dq = res.trial_squeeze_q[:, 1] - gs.squeeze_q
    from ifg_warp.sim import HandObjectTemplate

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
    p, dt0 = cfg.protocol, cfg.physics.dt
    s = schedule("lift", cfg)
    total = p.close_time + p.squeeze_time + p.settle_time + p.lift_time + p.hold_time
    assert s["n_steps"] == int(np.ceil(total / dt0))
    assert s["disp"][-1, 2] == pytest.approx(p.lift_height) and np.allclose(s["disp"][:, :2], 0)
    np.testing.assert_allclose(np.diff(s["disp"][:, 2]) / dt0, s["vel"][1:, 2], atol=0.02)  # vel = d disp/dt
    assert not s["gravity"][0] and s["gravity"][-1]
    assert s["s_close"][-1] == 1.0 and s["s_squeeze"][-1] == 1.0
    # a rest before the close: the same schedule, later by rest_time; the fingers and the wrist hold still meanwhile
    r = schedule("lift", SimCfg(protocol={"rest_time": 0.1}))
    k = int(round(0.1 / dt0))
    assert r["n_steps"] == s["n_steps"] + k and r["ref_step"] == s["ref_step"] + k
    assert not r["s_close"][:k].any() and not r["disp"][:k].any()
    for key in ("s_close", "s_squeeze", "disp", "vel", "gravity"):
        np.testing.assert_allclose(r[key][k:], s[key], atol=1e-9)
    # separate protocol: Pick & Shake lifts a little, then shakes
    sep = SimCfg(protocol={"order": "separate"})
    sh = schedule("pick_shake", sep)
    assert np.abs(sh["disp"][:, 0]).max() == pytest.approx(p.shake_amplitude, rel=1e-3)
    assert sh["disp"][:, 2].max() == pytest.approx(p.shake_lift_height + p.shake_amplitude, rel=1e-3)
    assert sh["disp"][-1, 2] == pytest.approx(p.shake_lift_height, abs=1e-9)
    assert sh["lift_end_step"] == -1 and schedule("lift", sep)["lift_end_step"] == s["n_steps"] - 1
    per_axis = p.shake_cycles / p.shake_frequency
    # sequential (default): the Lift run's steps exactly, then the shakes at the lifted height and a hold
    for dt in (0.002, 0.004, 0.003):
        c = SimCfg(physics={"dt": dt})
        lift, seq = schedule("lift", c), schedule("pick_shake", c)
        c = c.protocol
        n = lift["n_steps"]
        assert seq["lift_end_step"] == n - 1
        for k in ("s_close", "s_squeeze", "disp", "vel", "gravity"):
            np.testing.assert_array_equal(seq[k][:n], lift[k], err_msg=k)
        assert seq["n_steps"] == pytest.approx(n + (per_axis * len(c.shake_axes) + c.hold_time) / dt, abs=1)
        assert np.abs(seq["disp"][n:, 0]).max() == pytest.approx(c.shake_amplitude, rel=1e-2)
        assert seq["disp"][:, 2].max() == pytest.approx(c.lift_height + c.shake_amplitude, rel=1e-2)
        assert seq["disp"][-1, 2] == pytest.approx(c.lift_height, abs=1e-9)
    with pytest.raises(ValueError, match="ProtocolCfg.order"):
        SimCfg(protocol={"order": "together"})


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
    with pytest.raises(ValueError, match="PhysicsCfg.dt"):
        SimCfg(physics={"dt": 0.0})
    with pytest.raises(ValueError, match="ContactCfg.cone"):
        SimCfg(contact={"cone": "square"})
    with pytest.raises(ValueError, match="trimesh"):
        evaluate(gs, np.zeros((3, 3)), tasks=("lift",))


def test_optimiser_grasp_holds_on_repeated_runs():
    """A grasp from ``ifg_warp.optimize`` that holds in Lift holds again when re-simulated."""
    from ifg_warp.synthesis import optimize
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
    cfg = SimCfg().override({"backend.name": "mujoco_warp", **QUICK_LIFT})
    res = evaluate(gs.subset([0, 1]), box, tasks=("lift",), perturbations=0, cfg=cfg)
    assert res.settings["backend"]["name"] == "mujoco_warp"
    assert res.reason[:, 0, 0].tolist() == ["success", "dropped"], (res.pos_change, res.rot_change)
    assert res.settings["capacity_overflow_runs"] == 0 and res.settings["naconmax"] > 0, res.settings
    with pytest.raises(ValueError, match="BackendCfg.name"):
        SimCfg(backend={"name": "physx"})


def test_sparse_and_dense_jacobian_give_the_same_trials(cases):
    """``SimCfg.backend.gpu_jacobian`` only changes MuJoCo Warp's matrix layout (and kernels): the same trials give the same
    verdicts and, to float32 round-off, the same pose changes (Warp CPU device, a holding and a dropping trial).
    At 2 ms the held box's pose change agrees within 0.2 mm / 0.2 deg; at the default 4 ms the coarser step amplifies
    float32 round-off (another summation order) to 0.26 mm of a 4.0 mm pose change and 0.36 deg of 2.3 deg (measured;
    1-2 % of the 5 cm / 30 deg success thresholds), hence the looser bounds there."""
    box, gs, _ = cases
    for dt, atol, rot_atol in ((0.002, 2e-4, 0.2), (SimCfg().physics.dt, 1e-3, 1.0)):
        res = {}
        for jac in ("dense", "sparse"):
            cfg = SimCfg().override({"backend.name": "mujoco_warp", **QUICK_LIFT, "backend.gpu_jacobian": jac,
                                     "physics.dt": dt})
            res[jac] = evaluate(gs.subset([0, 1]), box, tasks=("lift",), perturbations=0, cfg=cfg)
            assert res[jac].settings["backend"]["gpu_jacobian"] == jac and res[jac].settings["capacity_overflow_runs"] == 0
        dense, sparse = res["dense"], res["sparse"]
        assert dense.reason[:, 0, 0].tolist() == ["success", "dropped"]
        np.testing.assert_array_equal(sparse.reason, dense.reason)
        held = dense.success[:, 0, 0]
        np.testing.assert_allclose(sparse.pos_change[held], dense.pos_change[held], rtol=0, atol=atol)
        np.testing.assert_allclose(sparse.rot_change[held], dense.rot_change[held], rtol=0, atol=rot_atol)
    with pytest.raises(ValueError, match="BackendCfg.gpu_jacobian"):
        SimCfg(backend={"gpu_jacobian": "csr"})
    with pytest.raises(ValueError, match="PhysicsCfg.ccd_iterations"):
        SimCfg(physics={"ccd_iterations": 0})


def test_mujoco_warp_buffer_overflow_is_reported(cases):
    """Too small a MuJoCo Warp contact buffer drops contacts: evaluate warns and records it in the settings.
    The hand closes on the box (several finger links touch it: 4 contacts per world cannot hold them), then
    re-opens (squeeze target = pregrasp) and drops it, so the last steps have no contacts: the overflow of the
    middle of the run must still be counted (Newton clears MuJoCo Warp's flags before every step)."""
    box, gs, _ = cases
    cage = gs.subset([0])
    release = GraspSet(cage.hand, cage.joint_names, cage.wrist_pos, cage.wrist_rot, cage.grasp_q, cage.pregrasp_q,
                       cage.pregrasp_q)
    cfg = SimCfg().override({"backend.name": "mujoco_warp", **QUICK_LIFT, "backend.nconmax": 4})
    with pytest.warns(RuntimeWarning, match="nconmax"):
        res = evaluate(release, box, tasks=("lift",), perturbations=0, cfg=cfg)
    assert res.reason[0, 0, 0] == "dropped"
    assert res.settings["capacity_overflow_runs"] == 1, res.settings
    assert res.settings["overflow_bits"] != 0


def test_gpu_capacity_defaults_grow_with_the_pieces():
    """MuJoCo Warp buffers: Newton's estimate (48 contacts, 64 rows per world) overflows on the mug (32 convex
    pieces) and the spoon; the defaults grow with the pieces, and explicit SimCfg values win."""
    from ifg_warp.sim.solver import gpu_capacity

    one, many = gpu_capacity(SimCfg(), 1), gpu_capacity(SimCfg(), 32)
    assert one["nconmax"] > 48 and one["njmax"] > 64
    assert many["nconmax"] >= 16 * 32 > one["nconmax"]
    assert gpu_capacity(SimCfg(backend={"nconmax": 7, "njmax": 9}), 32) == {"nconmax": 7, "njmax": 9}
    for bad in (0, -3, 2.5):
        with pytest.raises(ValueError, match="BackendCfg.nconmax"):
            SimCfg(backend={"nconmax": bad})


@pytest.mark.cuda
def test_cuda_known_cases(cases):
    box, gs, res_cpu = cases
    res = evaluate(gs, box, tasks=("lift", "pick_shake"), perturbations=1, device="cuda:0")
    assert res.settings["backend"]["name"] == "mujoco_warp"
    np.testing.assert_array_equal(res.reason, res_cpu.reason)


# ----------------------------------------------------------------------------------------------
# device-side step loop (ifg_warp.kernels.sim_schedule): schedule targets, pose tracking, graph capture
# ----------------------------------------------------------------------------------------------

def _unit_quats(rng, n):
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def test_device_tracking_matches_numpy_reference():
    """``launch_track`` (float64 on the device) against a NumPy loop over the steps with the host reference
    (``relative_pose`` / ``rotation_angle_deg``): record steps, the reference at ``ref_step``, max / last
    displacement, max angle, NaN flags."""
    import warp as wp

    from ifg_warp import runtime
    from ifg_warp.kernels import sim_schedule as K
    from ifg_warp.sim.verdicts import relative_pose, rotation_angle_deg

    dev = runtime.resolve_device("cpu")
    rng = np.random.default_rng(3)
    n, nb, T, ref_step, every = 4, 3, 23, 4, 5  # last step 22 is off the record grid: recorded as the last
    snap = 17  # off the grid too: recorded, and the running values are copied out (a sequential Lift verdict)
    palm, obj = np.arange(n) * nb, np.arange(n) * nb + 2
    com = rng.normal(scale=0.02, size=(n, 3))
    base = np.concatenate([rng.normal(scale=0.3, size=(n * nb, 3)), _unit_quats(rng, n * nb)], 1)
    traj = []
    for k in range(T):  # smooth-ish random motion so that angles span small and large values
        bq = base.copy()
        bq[:, :3] += 0.01 * k * rng.normal(size=(n * nb, 3))
        bq[:, 3:] = base[:, 3:] + 0.05 * k * rng.normal(size=(n * nb, 4))
        bq[:, 3:] /= np.linalg.norm(bq[:, 3:], axis=1, keepdims=True)
        traj.append(bq.astype(np.float32))
    traj[2][1 * nb + 1, 0] = np.nan  # before the reference: not a record step, no flag
    traj[14][3 * nb + 1, 5] = np.nan  # a non-palm/object body of trial 3 on a record step (14 = 4 + 2*5)
    traj[16][2 * nb + 0, 1] = np.inf  # trial 2's palm, off the record grid: no flag
    # NumPy reference: the host functions, step by step
    max_dp, max_dr, last_dp, nan = np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n, bool)
    p_ref = R_ref = None
    for k in range(T):
        if k >= ref_step and ((k - ref_step) % every == 0 or k == T - 1 or k == snap):
            bq = traj[k].astype(np.float64)
            p, R = relative_pose(bq, palm, obj, com)
            nan |= ~np.isfinite(bq.reshape(n, -1)).all(1) | ~np.isfinite(p).all(1)
            p, R = np.nan_to_num(p), np.nan_to_num(R)
            if p_ref is None:
                p_ref, R_ref = p, R
            last_dp = np.linalg.norm(p - p_ref, axis=1)
            max_dp = np.maximum(max_dp, last_dp)
            max_dr = np.maximum(max_dr, rotation_angle_deg(R_ref, R))
            if k == snap:
                snap_ref = np.stack([max_dp, max_dr, last_dp, nan, bq[palm, 2]], 1)
    # device
    step = wp.zeros(1, dtype=wp.int32, device=dev)
    i32 = lambda a: wp.array(np.asarray(a, np.int32), dtype=wp.int32, device=dev)  # noqa: E731
    out = dict(p_ref=wp.zeros(n, dtype=wp.vec3d, device=dev), R_ref=wp.zeros(n, dtype=wp.mat33d, device=dev),
               max_dp=wp.zeros(n, dtype=wp.float64, device=dev), max_dr=wp.zeros(n, dtype=wp.float64, device=dev),
               last_dp=wp.zeros(n, dtype=wp.float64, device=dev), nan=wp.zeros(n, dtype=wp.int32, device=dev),
               snap=wp.zeros((n, 5), dtype=wp.float64, device=dev))
    body_q = wp.zeros(n * nb, dtype=wp.transform, device=dev)
    com_d = wp.array(com, dtype=wp.vec3d, device=dev)
    for k in range(T):
        body_q.assign(traj[k])
        K.launch_track(step, T, ref_step, snap, every, body_q, nb, i32(palm), i32(obj), com_d,
                       out["p_ref"], out["R_ref"], out["max_dp"], out["max_dr"], out["last_dp"], out["nan"], out["snap"],
                       device=dev)
        K.launch_advance(step, device=dev)
    assert int(step.numpy()[0]) == T
    np.testing.assert_array_equal(out["nan"].numpy() != 0, nan)
    assert nan.tolist() == [False, False, False, True]
    ok = ~nan  # the NaN trial's numbers are not compared (numpy propagates NaN through maxima)
    np.testing.assert_allclose(out["max_dp"].numpy()[ok], max_dp[ok], rtol=0, atol=1e-12)  # [m]
    np.testing.assert_allclose(out["last_dp"].numpy()[ok], last_dp[ok], rtol=0, atol=1e-12)
    np.testing.assert_allclose(out["max_dr"].numpy()[ok], max_dr[ok], rtol=0, atol=1e-6)  # [deg] (acos near 1)
    assert max_dr[ok].min() > 1.0 and max_dp[ok].min() > 0.01  # the test moved things
    sn = out["snap"].numpy()
    np.testing.assert_allclose(sn[ok][:, [0, 2, 4]], snap_ref[ok][:, [0, 2, 4]], rtol=0, atol=1e-12)
    np.testing.assert_allclose(sn[ok][:, 1], snap_ref[ok][:, 1], rtol=0, atol=1e-6)
    np.testing.assert_array_equal(sn[:, 3] != 0, snap_ref[:, 3] != 0)  # trial 3's NaN came at step 14 < snap
    assert (sn[ok][:, 0] < out["max_dp"].numpy()[ok]).any()  # the snapshot is not just the final value
    np.testing.assert_allclose(out["p_ref"].numpy()[ok], relative_pose(traj[ref_step].astype(np.float64), palm, obj,
                                                                   com)[0][ok], rtol=0, atol=1e-12)


def test_device_targets_match_host_formula():
    """``launch_targets``: fingers = pre + s_close (grasp - pre) + s_squeeze (squeeze - grasp), wrist R^T disp and
    R^T vel, weight compensation while gravity is off; float32 targets equal to the float64 host formula."""
    import warp as wp

    from ifg_warp import runtime
    from ifg_warp.kernels import sim_schedule as K

    dev = runtime.resolve_device("cpu")
    rng = np.random.default_rng(5)
    n, J, nc, nd = 3, 16, 30, 28
    sc = schedule("pick_shake", SimCfg())
    fc = np.stack([rng.permutation(np.arange(i * nc + 6, i * nc + 6 + J)) for i in range(n)])
    wc = np.arange(n)[:, None] * nc + np.arange(3)[None]
    wd = np.arange(n)[:, None] * nd + np.arange(3)[None]
    obj_body = np.arange(n) * 5 + 4
    weight = rng.uniform(0.1, 2.0, n).astype(np.float32)
    R = Rotation.random(n, random_state=1).as_matrix()
    pre, grasp, squeeze = (rng.uniform(-0.5, 1.5, (n, J)) for _ in range(3))
    f64 = lambda a: wp.array(np.asarray(a, np.float64), dtype=wp.float64, device=dev)  # noqa: E731
    i32 = lambda a: wp.array(np.asarray(a, np.int32), dtype=wp.int32, device=dev)  # noqa: E731
    tq = wp.zeros(n * nc, dtype=wp.float32, device=dev)
    tqd = wp.zeros(n * nd, dtype=wp.float32, device=dev)
    fa = wp.zeros(n * 5, dtype=wp.spatial_vector, device=dev)
    fb = wp.zeros(n * 5, dtype=wp.spatial_vector, device=dev)
    step = wp.zeros(1, dtype=wp.int32, device=dev)
    ks = [0, 50, sc["ref_step"] - 1, sc["ref_step"], 400, 640, sc["n_steps"] - 1]
    for k in ks:
        step.assign(np.array([k], np.int32))
        K.launch_targets(step, sc["n_steps"], f64(sc["s_close"]), f64(sc["s_squeeze"]),
                         wp.array(sc["disp"], dtype=wp.vec3d, device=dev), wp.array(sc["vel"], dtype=wp.vec3d, device=dev),
                         i32(sc["gravity"]), f64(pre), f64(grasp - pre), f64(squeeze - grasp), i32(fc),
                         wp.array(R.transpose(0, 2, 1).copy(), dtype=wp.mat33d, device=dev), i32(wc), i32(wd),
                         i32(obj_body), wp.array(weight, dtype=wp.float32, device=dev), tq, tqd, fa, fb, device=dev)
        fingers = (pre.reshape(-1) + sc["s_close"][k] * (grasp - pre).reshape(-1)
                   + sc["s_squeeze"][k] * (squeeze - grasp).reshape(-1)).astype(np.float32)
        np.testing.assert_allclose(tq.numpy()[fc.reshape(-1)], fingers, rtol=1e-7, atol=1e-7)
        np.testing.assert_allclose(tq.numpy()[wc.reshape(-1)], (R.transpose(0, 2, 1) @ sc["disp"][k]).reshape(-1),
                                   rtol=0, atol=1e-7)
        np.testing.assert_allclose(tqd.numpy()[wd.reshape(-1)], (R.transpose(0, 2, 1) @ sc["vel"][k]).reshape(-1),
                                   rtol=0, atol=1e-6)
        for f in (fa.numpy(), fb.numpy()):
            expect = np.zeros((n * 5, 6), np.float32)
            expect[obj_body, 2] = 0.0 if sc["gravity"][k] else weight
            np.testing.assert_array_equal(f, expect)
    assert np.abs(sc["disp"][ks]).max() > 0.01 and not sc["gravity"][0] and sc["gravity"][-1]


def test_graph_capture_path_on_cpu_matches_eager(cases, monkeypatch):
    """The CUDA-graph code path (capture ``graph_steps`` steps once, replay) exercised with Warp's CPU graphs
    and MuJoCo Warp on the CPU: same trials, bit-identical to eager stepping."""
    from ifg_warp.sim.batch import TrialBatch

    box, gs, _ = cases
    cfg = SimCfg().override({"backend.name": "mujoco_warp", **QUICK_LIFT, "backend.graph_steps": 6})
    eager = evaluate(gs.subset([0, 1]), box, tasks=("lift",), perturbations=0, cfg=cfg)
    assert eager.settings["graph_used"] is False  # no CPU capture by default
    monkeypatch.setattr(TrialBatch, "cpu_graph_capture", True)
    graph = evaluate(gs.subset([0, 1]), box, tasks=("lift",), perturbations=0, cfg=cfg)
    assert graph.settings["graph_used"] is True and not graph.settings["graph_errors"]
    assert (schedule("lift", cfg)["n_steps"] - 1) % cfg.backend.graph_steps != 0  # 1 eager step, graphs, eager tail
    np.testing.assert_array_equal(graph.reason, eager.reason)
    assert graph.reason[:, 0, 0].tolist() == ["success", "dropped"]
    np.testing.assert_allclose(graph.pos_change, eager.pos_change, rtol=0, atol=1e-9)
    np.testing.assert_allclose(graph.rot_change, eager.rot_change, rtol=0, atol=1e-6)
    np.testing.assert_allclose(graph.palm_rise, eager.palm_rise, rtol=0, atol=1e-9)


def test_gpu_knobs_validated_and_cpu_defaults_kept():
    cfg = SimCfg()
    b = cfg.backend
    assert b.gpu_iterations is None and b.gpu_ls_iterations is None and b.cuda_graph is True
    assert (cfg.physics.iterations, cfg.physics.ls_iterations, cfg.physics.dt) == (50, 20, 0.004)
    with pytest.raises(ValueError, match="BackendCfg.graph_steps"):
        SimCfg(backend={"graph_steps": 5})
    with pytest.raises(ValueError, match="BackendCfg.gpu_iterations"):
        SimCfg(backend={"gpu_iterations": 0})


def test_contact_gap_sets_the_detection_distance(cases):
    """``SimCfg.contact.gap`` is every shape's detection distance: MuJoCo C generates the contacts of pairs closer
    than it (the separated ones excluded from the solver), so a smaller gap gives fewer contacts, the same
    active ones at the start pose."""
    import newton

    from ifg_warp.sim import HandObjectTemplate

    box, gs, _ = cases
    pieces = object_pieces(box, scale=gs.object_scale)
    sub = gs.subset([0])
    ncon = {}
    for gap in (0.1, 0.005):
        cfg = SimCfg(contact={"gap": gap})
        model, _ = HandObjectTemplate(pieces, cfg, list(sub.joint_names)).build(
            sub.wrist_pos, sub.wrist_rot, sub.grasp_q, separate_worlds=False, device="cpu")
        assert np.allclose(model.shape_gap.numpy(), gap)
        solver = newton.solvers.SolverMuJoCo(model, use_mujoco_cpu=True)
        s0, s1 = model.state(), model.state()
        solver.step(s0, s1, model.control(), None, cfg.physics.dt)
        d = solver.mj_data
        excl = np.array([d.contact[i].exclude for i in range(d.ncon)])
        ncon[gap] = (d.ncon, int((excl == 0).sum()))
    assert ncon[0.005][0] < ncon[0.1][0] and ncon[0.005][1] == ncon[0.1][1] > 0, ncon
    with pytest.raises(ValueError, match="ContactCfg.gap"):
        SimCfg(contact={"gap": 0.0})


def test_contact_timeconst_reaches_both_mujoco_models(cases):
    """``SimCfg.contact.timeconst`` becomes every geom's solref (time constant, damping ratio 1) in the MuJoCo C
    model and its MuJoCo Warp mirror; None keeps MuJoCo's default 0.02 s."""
    import newton

    from ifg_warp.sim import HandObjectTemplate

    box, gs, _ = cases
    pieces = object_pieces(box, scale=gs.object_scale)
    sub = gs.subset([0])
    for tc, want in ((0.008, 0.008), (None, 0.02)):
        cfg = SimCfg(contact={"timeconst": tc})
        model, _ = HandObjectTemplate(pieces, cfg, list(sub.joint_names)).build(
            sub.wrist_pos, sub.wrist_rot, sub.grasp_q, separate_worlds=False, device="cpu")
        solver = newton.solvers.SolverMuJoCo(model, use_mujoco_cpu=True)
        np.testing.assert_allclose(solver.mj_model.geom_solref, [[want, 1.0]] * solver.mj_model.ngeom, rtol=1e-6)
        np.testing.assert_allclose(solver.mjw_model.geom_solref.numpy().reshape(-1, 2)[:, 0], want, rtol=1e-6)
    with pytest.raises(ValueError, match="ContactCfg.timeconst"):
        SimCfg(contact={"timeconst": -0.01})


def test_hull_max_vertices_limits_the_collision_hull(cases):
    """``SimCfg.object.hull_max_vertices`` becomes MuJoCo's ``maxhullvert`` of the object's pieces: the collision hull of a
    642-vertex sphere keeps that many vertices (MuJoCo's mesh graph), Newton's 64 when None; < 4 is refused."""
    import newton

    from ifg_warp.sim import HandObjectTemplate

    _, gs, _ = cases
    sub = gs.subset([0])
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.03)
    for hv, want in ((16, 16), (None, 64)):
        cfg = SimCfg(object={"hull_max_vertices": hv})
        model, _ = HandObjectTemplate([sphere], cfg, list(sub.joint_names)).build(
            sub.wrist_pos, sub.wrist_rot, sub.grasp_q, separate_worlds=False, device="cpu")
        mj = newton.solvers.SolverMuJoCo(model, use_mujoco_cpu=True).mj_model
        hull = [int(mj.mesh_graph[a]) for a, n in zip(mj.mesh_graphadr, mj.mesh_vertnum) if a >= 0 and n == 642]
        assert hull == [want], hull
    with pytest.raises(ValueError, match="ObjectCfg.hull_max_vertices"):
        SimCfg(object={"hull_max_vertices": 3})


def test_solver_options_reach_both_mujoco_models(cases):
    """``solver_options``: the solver tolerance and convex-collision iterations reach MuJoCo C and MuJoCo Warp, the
    Jacobian layout and the buffer sizes only MuJoCo Warp; None keeps MuJoCo's defaults (1e-8, 35 iterations;
    MuJoCo Warp solves to 1e-6 at most)."""
    import newton

    from ifg_warp.sim.solver import solver_options
    from ifg_warp.sim import HandObjectTemplate

    box, gs, _ = cases
    pieces = object_pieces(box, scale=gs.object_scale)
    sub = gs.subset([0])
    tuned = SimCfg(physics={"tolerance": 1e-5, "ccd_iterations": 12}, backend={"gpu_jacobian": "sparse"})
    for cfg, tol, ccd in ((tuned, 1e-5, 12), (SimCfg(), 1e-8, 35)):
        for use_cpu in (True, False):
            model, _ = HandObjectTemplate(pieces, cfg, list(sub.joint_names)).build(
                sub.wrist_pos, sub.wrist_rot, sub.grasp_q, separate_worlds=not use_cpu, device="cpu")
            kw = solver_options(cfg, len(pieces), use_cpu=use_cpu)
            assert ("jacobian" in kw) == ("nconmax" in kw) == (not use_cpu)
            solver = newton.solvers.SolverMuJoCo(model, **kw)
            opt = solver.mj_model.opt
            assert opt.tolerance == pytest.approx(tol) and opt.ccd_iterations == ccd
            if not use_cpu:  # MuJoCo Warp (float32) raises the tolerance to at least 1e-6 itself
                assert float(solver.mjw_model.opt.tolerance.numpy().reshape(-1)[0]) == pytest.approx(max(tol, 1e-6))
                assert bool(solver.mjw_model.is_sparse) == (cfg.backend.gpu_jacobian == "sparse")
    with pytest.raises(ValueError, match="PhysicsCfg.tolerance"):
        SimCfg(physics={"tolerance": 0.0})


# ----------------------------------------------------------------------------------------------
# start-collision check: Warp kernels (ifg_warp.kernels.sim_start_check) vs the float64 NumPy loop
# ----------------------------------------------------------------------------------------------

PEN_ATOL = 1e-5  # [m] float32 kernels vs the float64 NumPy reference


def _start_scene(pieces, gs, wrist_pos=None, wrist_rot=None):
    """Build the packed CPU scene as ``evaluate`` does; return (model, layout, body_q at placement)."""
    import newton

    from ifg_warp.sim import HandObjectTemplate

    t = HandObjectTemplate(pieces, SimCfg(), list(gs.joint_names))
    wp_ = gs.wrist_pos if wrist_pos is None else wrist_pos
    wr = gs.wrist_rot if wrist_rot is None else wrist_rot
    pre = gs.pregrasp_q if len(wp_) == len(gs) else np.repeat(gs.pregrasp_q[:1], len(wp_), 0)
    model, layout = t.build(wp_, wr, pre, separate_worlds=False, device="cpu")
    s = model.state()
    newton.eval_fk(model, model.joint_q, model.joint_qd, s)
    return model, layout, s.body_q.numpy().copy()


def _pen_both(model, layout, body_q, pieces, **kw):
    from ifg_warp.sim.start_check import hull_planes, start_penetration

    planes = hull_planes(pieces)
    args = (body_q, model.shape_body.numpy(), model.shape_transform.numpy(), model.shape_scale.numpy(), layout,
            pieces, planes)
    ref = start_penetration(*args, use_warp=False, **kw)  # the float64 NumPy reference
    auto = start_penetration(*args, device="cpu", **kw)  # default: the Warp kernels
    warp_ = start_penetration(*args, device="cpu", use_warp=True, **kw)
    np.testing.assert_array_equal(auto, warp_)
    return ref, warp_


def test_start_penetration_warp_matches_numpy_known_cases(cases):
    box, gs, res = cases
    pieces = object_pieces(box, scale=gs.object_scale)
    model, layout, body_q = _start_scene(pieces, gs)
    from ifg_warp.sim.start_check import piece_check_points

    pts = piece_check_points(pieces, SimCfg().success.start_check_spacing)  # what evaluate checks
    ref, got = _pen_both(model, layout, body_q, pieces, object_points=pts)
    assert ref.shape == got.shape == (4,)
    np.testing.assert_allclose(got, ref, rtol=0, atol=PEN_ATOL)
    np.testing.assert_allclose(got, res.start_penetration, rtol=0, atol=1e-9)  # what evaluate reported
    assert got[3] == pytest.approx(OVERLAP, abs=1e-4) and np.all(got[:3] == 0.0)
    # a subset of copies, in any order
    ref_s, got_s = _pen_both(model, layout, body_q, pieces, copies=[3, 0])
    np.testing.assert_allclose(got_s, ref_s, rtol=0, atol=PEN_ATOL)
    np.testing.assert_allclose(got_s, got[[3, 0]], rtol=0, atol=1e-7)
    assert _pen_both(model, layout, body_q, pieces, copies=[])[1].shape == (0,)


def test_start_penetration_warp_matches_numpy_concave_random_poses():
    """A U-shaped object of three convex pieces, hands at random poses around it, objects moved/turned."""
    _, cage = box_cage_grasp()
    T = trimesh.transformations.translation_matrix
    pieces = [trimesh.creation.box(extents=e, transform=T(c))
              for e, c in (((0.1, 0.02, 0.02), (0, 0, 0)), ((0.02, 0.02, 0.08), (-0.04, 0, 0.05)),
                           ((0.02, 0.02, 0.08), (0.04, 0, 0.05)))]
    rng = np.random.default_rng(7)
    n = 16
    wrist_pos = cage.wrist_pos[0] + rng.uniform(-0.07, 0.07, (n, 3))
    wrist_rot = Rotation.random(n, random_state=11).as_matrix()
    model, layout, body_q = _start_scene(pieces, cage, wrist_pos, wrist_rot)
    # move and turn each copy's object a little about its frame (the hand stays): exercises the object pose
    ob = layout.object_body
    q = Rotation.from_rotvec(rng.normal(scale=0.3, size=(n, 3))).as_quat()  # x, y, z, w
    body_q[ob, :3] += rng.uniform(-0.02, 0.02, (n, 3))
    body_q[ob, 3:] = q
    ref, got = _pen_both(model, layout, body_q, pieces)
    np.testing.assert_allclose(got, ref, rtol=0, atol=PEN_ATOL)
    assert (ref > 1e-3).sum() >= 3 and (ref == 0.0).sum() >= 2, ref  # some overlap, some do not
    sel = [9, 1, 14, 4]
    ref_s, got_s = _pen_both(model, layout, body_q, pieces, copies=sel, grid=3)
    np.testing.assert_allclose(got_s, ref_s, rtol=0, atol=PEN_ATOL)


def test_start_check_finds_a_thin_piece_through_a_box(cases):
    """A 6 mm bar through the middle of the palm box, its 8 vertices outside: the vertices alone (plus the box
    lattice, which sees only the bar's 3 mm half-width) under-report it; the surface samples of
    ``piece_check_points`` find the analytic depth (NumPy reference and Warp kernels agree)."""
    from ifg_warp.sim.start_check import boxes_in_object_frames, piece_check_points

    box, gs, _ = cases
    pieces = object_pieces(box, scale=gs.object_scale)
    model, layout, body_q = _start_scene(pieces, gs)
    R, c, h = boxes_in_object_frames(body_q, model.shape_body.numpy(), model.shape_transform.numpy(),
                                      model.shape_scale.numpy(), layout, np.array([0]))
    s = int(np.argmax(np.prod(h[0], axis=1)))  # the palm: the largest hand box
    Rb, cb, hb = R[0, s], c[0, s], h[0, s]
    a = int(np.argmin(hb))  # the bar runs along the box's thinnest axis, through its centre
    w = 0.003
    ext = np.full(3, 2 * w)
    ext[a] = 6 * hb.max()
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = Rb, cb
    bar = trimesh.creation.box(extents=ext, transform=T)
    b_, c_ = [k for k in range(3) if k != a]
    expected = min(hb[a], max(min(hb[b_] - w, hb[c_]), min(hb[b_], hb[c_] - w)))
    assert expected > w + 0.003
    sparse, sparse_w = _pen_both(model, layout, body_q, [bar], copies=[0])
    dense, dense_w = _pen_both(model, layout, body_q, [bar], copies=[0],
                               object_points=piece_check_points([bar], SimCfg().success.start_check_spacing))
    np.testing.assert_allclose(sparse_w, sparse, rtol=0, atol=PEN_ATOL)
    np.testing.assert_allclose(dense_w, dense, rtol=0, atol=PEN_ATOL)
    assert sparse[0] <= w + 1e-6, sparse
    assert expected - 0.0015 <= dense[0] <= expected + 1e-6, (dense, expected)


@pytest.mark.parametrize("backend,protocol", [("mujoco_c", "sequential"), ("mujoco_c", "separate"),
                                              ("mujoco_warp", "separate")])
def test_tasks_share_one_model_and_match_separate_runs(cases, backend, protocol):
    """Each task's outcome equals that of an evaluation of that task alone (fresh model). "separate": one
    model + solver per batch, reset between the tasks (SolverMuJoCo.reset). "sequential": one run per trial
    whose Lift verdict (a snapshot at the end of the lift hold) is that of a Lift-only run, step for step."""
    box, gs, _ = cases
    cfg = SimCfg().override({"backend.name": backend, **QUICK_LIFT, "protocol.shake_cycles": 1,
                             "protocol.shake_axes": ((1.0, 0.0, 0.0),), "protocol.order": protocol})
    sub = gs.subset([0, 1])
    both = evaluate(sub, box, tasks=("lift", "pick_shake"), perturbations=0, cfg=cfg)
    for ti, task in enumerate(("lift", "pick_shake")):
        alone = evaluate(sub, box, tasks=(task,), perturbations=0, cfg=cfg)
        np.testing.assert_array_equal(both.reason[:, ti], alone.reason[:, 0])
        np.testing.assert_allclose(both.pos_change[:, ti], alone.pos_change[:, 0], atol=1e-9)
        np.testing.assert_allclose(both.rot_change[:, ti], alone.rot_change[:, 0], atol=1e-6)
        np.testing.assert_allclose(both.palm_rise[:, ti], alone.palm_rise[:, 0], atol=1e-9)
    assert both.reason[:, :, 0].tolist() == [["success", "success"], ["dropped", "dropped"]]


@pytest.mark.parametrize("backend", ["mujoco_warp", "mujoco_c"])
def test_batches_reuse_one_model_and_graph(cases, monkeypatch, backend):
    """Every batch after the first re-poses the same model (``HandObjectTemplate.place`` +
    ``notify_model_changed``; MuJoCo C: the native model's joint frames too) and, on MuJoCo Warp, replays the
    graphs captured for the first; a padded last batch. Same verdicts and numbers as one batch holding every
    trial."""
    from ifg_warp.sim.batch import TrialBatch

    box, gs, _ = cases
    monkeypatch.setattr(TrialBatch, "cpu_graph_capture", True)
    # dense Jacobian: MuJoCo Warp's sparse kernels group their reductions by the number of worlds, so a batch of 2
    # and one of 3 differ by float32 round-off (0.26 mm of pose change here, same verdicts); dense ones do not
    cfg = SimCfg().override({"backend.name": backend, **QUICK_LIFT, "backend.graph_steps": 6,
                             "backend.gpu_jacobian": "dense"})
    sub = gs.subset([1, 0, 2])  # open hand first: the second batch re-poses a model that ran another grasp
    one = evaluate(sub, box, tasks=("lift",), perturbations=0,
                   cfg=cfg.override({"backend.gpu_batch_size": 3, "backend.cpu_batch_size": 3}))
    two = evaluate(sub, box, tasks=("lift",), perturbations=0,
                   cfg=cfg.override({"backend.gpu_batch_size": 2, "backend.cpu_batch_size": 2}))
    assert one.settings["batches"] == 1 and two.settings["batches"] == 2
    assert two.settings["worlds_per_batch"] == 2 and two.settings["padded_trials"] == 1
    if backend == "mujoco_warp":
        assert two.settings["graph_used"] and two.settings["graph_captures"] == 1  # captured once, replayed after
        # one step more flips the parity of the steps per run: every run still starts on the same state buffer
        odd = cfg.override({"protocol.hold_time": cfg.protocol.hold_time + cfg.physics.dt})
        assert schedule("lift", odd)["n_steps"] % 2 != schedule("lift", cfg)["n_steps"] % 2
        three = evaluate(sub, box, tasks=("lift",), perturbations=0, cfg=odd.override({"backend.gpu_batch_size": 2}))
        assert three.settings["batches"] == 2 and three.settings["graph_captures"] == 1
    assert one.reason[:, 0, 0].tolist() == ["dropped", "success", "dropped"]
    np.testing.assert_array_equal(two.reason, one.reason)
    np.testing.assert_allclose(two.pos_change, one.pos_change, rtol=0, atol=1e-6)
    np.testing.assert_allclose(two.rot_change, one.rot_change, rtol=0, atol=1e-4)
    np.testing.assert_allclose(two.palm_rise, one.palm_rise, rtol=0, atol=1e-6)
    np.testing.assert_array_equal(two.start_penetration, one.start_penetration)


def test_place_rejects_wrong_shapes_and_counts():
    """``HandObjectTemplate.place`` (re-posing a built model for the next batch) refuses another trial count or
    malformed arrays with a clear error instead of writing past the model's joints."""
    from ifg_warp.sim import HandObjectTemplate

    box, g = box_cage_grasp()
    t = HandObjectTemplate(object_pieces(box), SimCfg(), g.joint_names)
    model, layout = t.build(np.repeat(g.wrist_pos, 2, 0), np.repeat(g.wrist_rot, 2, 0), np.repeat(g.pregrasp_q, 2, 0),
                            separate_worlds=True, device="cpu")
    with pytest.raises(ValueError, match="3 trials for a model of 2"):
        t.place(model, layout, np.repeat(g.wrist_pos, 3, 0), np.repeat(g.wrist_rot, 3, 0), np.repeat(g.pregrasp_q, 3, 0))
    with pytest.raises(ValueError, match="wrist_rot"):
        t.place(model, layout, np.repeat(g.wrist_pos, 2, 0), np.repeat(g.wrist_rot, 2, 0)[:, :2], np.repeat(g.pregrasp_q, 2, 0))
    # a valid re-pose moves the wrist frames and the finger start coordinates
    R2 = Rotation.from_euler("z", 30, degrees=True).as_matrix() @ g.wrist_rot[0]
    t.place(model, layout, np.stack([g.wrist_pos[0], g.wrist_pos[0] + 0.01]), np.stack([g.wrist_rot[0], R2]),
            np.stack([g.pregrasp_q[0], g.grasp_q[0]]))
    X = model.joint_X_p.numpy()[layout.wrist_joint]
    np.testing.assert_allclose(X[1, :3] - X[0, :3], 0.01, atol=1e-6)
    np.testing.assert_allclose(Rotation.from_quat(X[1, 3:]).as_matrix(), R2, atol=1e-6)
    np.testing.assert_allclose(model.joint_q.numpy()[layout.finger_coords[1]], g.grasp_q[0], atol=1e-6)


@pytest.mark.parametrize("separate_worlds", [True, False])
def test_detached_custom_values_equal_newtons_per_copy_remapping(separate_worlds):
    """The template's MuJoCo custom values (condim, solref, gravcomp, ...) are written into the finalized model as
    whole arrays instead of being remapped per copy by ``ModelBuilder.replicate``: every ``model.mujoco`` array
    equals Newton's own result, with a table (a static shape in every copy) and without."""
    from ifg_warp.sim import HandObjectTemplate

    box, g = box_cage_grasp()
    n = 3
    args = (np.repeat(g.wrist_pos, n, 0), np.repeat(g.wrist_rot, n, 0), np.repeat(g.pregrasp_q, n, 0))
    for table in (None, -0.05):
        cfg = SimCfg(object={"table_height": table}, contact={"condim": 6})
        ours = HandObjectTemplate(object_pieces(box), cfg, g.joint_names)
        assert {"mujoco:condim", "mujoco:solref", "mujoco:gravcomp"} <= set(ours._custom_values)
        ref = HandObjectTemplate(object_pieces(box), cfg, g.joint_names)
        ref._attach_custom_values()  # back on the builder: Newton remaps them per copy
        m_ours, _ = ours.build(*args, separate_worlds=separate_worlds, device="cpu")
        m_ref, _ = ref.build(*args, separate_worlds=separate_worlds, device="cpu")
        names = [k for k, v in vars(m_ref.mujoco).items() if hasattr(v, "numpy")]
        assert "condim" in names and "gravcomp" in names
        for k in names:
            np.testing.assert_array_equal(getattr(m_ours.mujoco, k).numpy(), getattr(m_ref.mujoco, k).numpy(), err_msg=k)
        assert (m_ours.mujoco.condim.numpy() == 6).sum() == n * ours.builder.shape_count


def test_grow_worlds_repeats_per_world_content_and_refuses_other_layouts():
    """``grow_worlds`` on a small dataclass against the layout written out by hand (5 worlds): per-world arrays
    repeated, shared arrays kept (the same object), contact rows (2 start contacts) per world then the free rows,
    world counts scaled, the world index rule; a two-world Data that is not the repetition is refused."""
    import dataclasses

    import warp as wp

    from ifg_warp.sim.put_data import NotTiled, grow_worlds

    @dataclasses.dataclass
    class Contact:
        dist: wp.array
        worldid: wp.array

    @dataclasses.dataclass
    class Data:
        nworld: int
        njmax: int
        qpos: wp.array
        body_mass: wp.array
        contact: Contact

    rng = np.random.default_rng(0)
    q, mass, c, free = rng.normal(size=(1, 3)), rng.normal(size=4), rng.normal(size=2), rng.normal(size=(1,))
    rows = lambda n: np.concatenate([np.tile(c, n), np.repeat(free, 2 * n)])  # noqa: E731  3 rows per world (2 start contacts)

    def data(n, qn=None):
        w = np.pad(np.repeat(np.arange(n), 2), (0, n))
        return Data(n, 7, wp.array(np.tile(q, (n, 1)) if qn is None else qn, dtype=float, device="cpu"),
                    wp.array(mass, dtype=float, device="cpu"),
                    Contact(wp.array(rows(n), dtype=float, device="cpu"), wp.array(w, dtype=int, device="cpu")))

    one, two = data(1), data(2)
    shared = one.body_mass
    grow_worlds(one, two, 5, 2, {})
    assert (one.nworld, one.njmax) == (5, 7) and one.body_mass is shared
    np.testing.assert_array_equal(one.qpos.numpy(), np.tile(q, (5, 1)).astype(np.float32))
    np.testing.assert_array_equal(one.contact.dist.numpy(), rows(5).astype(np.float32))
    np.testing.assert_array_equal(one.contact.worldid.numpy(), np.pad(np.repeat(np.arange(5), 2), (0, 5)))
    with pytest.raises(NotTiled, match="qpos"):  # world 2 differs from world 1: not put_data's repetition
        grow_worlds(data(1), data(2, qn=rng.normal(size=(2, 3))), 5, 2, {})


@pytest.mark.parametrize("limits_active", [False, True])
def test_lean_put_data_gives_mujoco_warps_own_data(limits_active):
    """``lean_put_data`` (put_data for one world and two on the host, the one-world Data grown to every world on the
    device) gives the same MuJoCo Warp Data as ``put_data`` itself, array for array and batch flag for batch flag:
    from a start with contacts but no constraint rows and from one with active joint limits (rows in every world)."""
    _checklean_put_data("cpu", 3, limits_active)


@pytest.mark.cuda
def test_cuda_lean_put_data_gives_mujoco_warps_own_data():
    """The same on CUDA at 64 worlds. There MuJoCo Warp recomputes the sparse actuator-moment layout
    (``moment_rowadr`` / ``moment_colind``) on the device while the solver is constructed, in an order that varies
    from one construction to the next (the device layout can differ from put_data's host values, and between two
    constructions in some of the worlds); those two are compared as what they encode, the columns of every
    actuator."""
    _checklean_put_data("cuda:0", 64, False)


def _checklean_put_data(device: str, n: int, limits_active: bool) -> None:
    import dataclasses

    import newton
    import warp as wp

    from ifg_warp.sim.put_data import lean_put_data
    from ifg_warp.sim.solver import solver_options
    from ifg_warp.sim import HandObjectTemplate

    box, g = box_cage_grasp()
    cfg = SimCfg()
    tpl = HandObjectTemplate(object_pieces(box), cfg, g.joint_names)
    model, layout = tpl.build(np.repeat(g.wrist_pos, n, 0), np.repeat(g.wrist_rot, n, 0),
                              np.repeat(g.pregrasp_q, n, 0), separate_worlds=True, device=device)
    if limits_active:  # every finger past its lower limit: limit rows in the start state
        q = model.joint_q.numpy()
        q[layout.finger_coords.reshape(-1)] = tpl.lower.min() - 0.5
        model.joint_q.assign(q)
    opts = solver_options(cfg, 1, use_cpu=False)
    assert opts["jacobian"] == "sparse"
    ref = newton.solvers.SolverMuJoCo(model, iterations=5, ls_iterations=5, **opts)
    with lean_put_data() as info:
        ours = newton.solvers.SolverMuJoCo(model, iterations=5, ls_iterations=5, **opts)
    assert info == {"grown": 1, "as_is": 0}  # grown on the device, not put_data's own host tiling
    import mujoco_warp

    assert mujoco_warp.put_data.__module__.startswith("mujoco_warp")  # restored on exit
    assert (ref.mj_data.nefc > 0) == limits_active
    assert ref.mj_data.ncon > 0  # the contact arrays' layout: every world's start contacts, then the free rows
    assert ours.mjw_data.njmax_nnz == ref.mjw_data.njmax_nnz > ref.mj_data.nefc * 16
    compared = []

    def walk(a, b, prefix):
        for f in dataclasses.fields(a):
            u, v = getattr(a, f.name), getattr(b, f.name)
            name = prefix + f.name
            if isinstance(u, wp.array):
                if name == "contact.geomcollisionid":  # wp.empty in put_data itself: no defined values
                    assert u.shape == v.shape
                    continue
                assert (u.shape, u.dtype) == (v.shape, v.dtype), name
                assert getattr(u, "_is_batched", False) == getattr(v, "_is_batched", False), name
                if name in moment_layout and device != "cpu":
                    continue  # compared below, as the columns of every actuator
                np.testing.assert_array_equal(u.numpy(), v.numpy(), err_msg=name)
                compared.append(name)
            elif dataclasses.is_dataclass(u):
                walk(u, v, name + ".")
            elif isinstance(u, (int, float, bool, np.integer, np.floating)):
                assert u == v, name

    moment_layout = ("moment_rowadr", "moment_colind")
    walk(ref.mjw_data, ours.mjw_data, "")
    assert {"efc.J", "efc.J_colind", "qpos", "contact.dist"} <= set(compared)

    def actuator_columns(d):
        adr, col, nnz = d.moment_rowadr.numpy(), d.moment_colind.numpy(), d.moment_rownnz.numpy()
        return [[col[w, adr[w, a]:adr[w, a] + nnz[w, a]].tolist() for a in range(adr.shape[1])] for w in range(n)]

    assert actuator_columns(ours.mjw_data) == actuator_columns(ref.mjw_data)
    if limits_active:
        assert np.count_nonzero(ours.mjw_data.efc.J.numpy()) >= n * ref.mj_data.nefc


def test_gpu_buffers_count_the_neighbours_pieces(cases, monkeypatch):
    """A clutter trial's MuJoCo Warp contact buffer is sized by every convex piece in it: the object's and each
    neighbour's (sized by the object's alone, a scene with a many-piece neighbour overflowed and dropped contacts)."""
    import trimesh

    import ifg_warp.sim.batch as batch
    from ifg_warp.sim import HandObjectTemplate
    from ifg_warp.sim.scene import Surroundings
    from ifg_warp.sim.solver import gpu_capacity

    box, gs, _ = cases
    sub = gs.subset([0])
    far = [trimesh.creation.box((0.02, 0.02, 0.02)).apply_translation((0.4 + 0.05 * k, 0.4, 0.0)) for k in range(3)]
    pieces = object_pieces(box)
    alone = HandObjectTemplate(pieces, SimCfg(), list(sub.joint_names))
    t = HandObjectTemplate(pieces, SimCfg(), list(sub.joint_names), Surroundings([far[:1], far[1:]]))
    assert alone.n_collision_pieces == len(pieces) and t.n_collision_pieces == len(pieces) + 3
    assert gpu_capacity(SimCfg(), t.n_collision_pieces)["nconmax"] > gpu_capacity(SimCfg(), len(pieces))["nconmax"]
    # constraint rows too: 48 more per neighbour piece (a hand started in a neighbour overflowed 512 rows)
    assert alone.n_neighbour_pieces == 0 and t.n_neighbour_pieces == 3
    assert gpu_capacity(SimCfg(), t.n_collision_pieces, t.n_neighbour_pieces)["njmax"] == 512 + 3 * 48
    assert gpu_capacity(SimCfg(), len(pieces))["njmax"] == 512
    seen = []
    own = batch.solver_options
    monkeypatch.setattr(batch, "solver_options",
                        lambda cfg, n, **kw: seen.append((n, kw.get("n_neighbour_pieces"))) or own(cfg, n, **kw))
    batch.TrialBatch(t, sub.wrist_pos, sub.wrist_rot, sub.pregrasp_q, sub.grasp_q, sub.squeeze_q, SimCfg(), "cpu", True)
    assert seen == [(len(pieces) + 3, 3)]


def test_a_hollow_box_is_held_and_weighs_its_walls(cases):
    """The cage box printed hollow (2 mm walls, a 1 mm vent): the loader makes its cavity solid, the simulator
    collides the full box but weighs the walls alone (density x wall volume, a fifth of the solid box), and the cage
    still holds it."""
    import hostile_meshes as H
    from ifg_warp.objects import load_object

    box, gs, _ = cases
    hollow = load_object(H.vented_hollow_box(box.extents, 0.002, vent_radius=0.001))
    walls = np.prod(box.extents) - np.prod(np.asarray(box.extents) - 0.004)
    res = evaluate(gs.subset([0]), hollow, tasks=("lift",), perturbations=0, cfg=SimCfg().override(QUICK_LIFT))
    assert res.settings["object_mass"] == pytest.approx(SimCfg().object.density * walls, rel=0.01)
    assert res.reason[0, 0, 0] == "success", res.reason


def test_a_heavier_object_is_squeezed_harder(cases):
    """``ProtocolCfg.squeeze_load_mass``: above it the squeeze targets' closing beyond the grasp grows in proportion
    to the object's mass, up to ``squeeze_load_max`` times; at or below it, and with None, the grasps' own targets
    (the perturbed trials get the same noise on top)."""
    from ifg_warp.hand import load_hand

    box, gs, _ = cases
    g = gs.subset([0])
    hand = load_hand(g.hand)
    order = [hand.joint_names.index(n) for n in g.joint_names]
    lo, hi = hand.lower[order], hand.upper[order]
    delta = np.asarray(g.squeeze_q, np.float64) - np.asarray(g.grasp_q, np.float64)
    assert np.abs(delta).max() > 0.1  # the grasp has a squeeze to scale
    quick = SimCfg().override(QUICK_LIFT)
    runs = {}
    for mass, load, scale in ((0.3, 0.4, 1.0), (0.5, 0.4, 1.25), (2.0, 0.4, 1.5), (2.0, None, 1.0)):
        res = evaluate(g, box, tasks=("lift",), perturbations=1,
                       cfg=quick.override({"object.mass": mass, "protocol.squeeze_load_mass": load}))
        assert res.settings["squeeze_scale"] == pytest.approx(scale) and res.settings["object_mass"] == pytest.approx(mass)
        np.testing.assert_allclose(res.trial_squeeze_q[:, 0], np.clip(g.grasp_q + scale * delta, lo, hi), atol=1e-12)
        np.testing.assert_array_equal(res.trial_grasp_q[:, 0], np.clip(g.grasp_q, lo, hi))
        runs[(mass, load)] = res
    heavy = runs[(0.5, 0.4)]
    noise = heavy.trial_grasp_q[:, 1] - g.grasp_q  # the perturbed trial's draw, where no limit clipped it

    def inside(q):
        return (q > lo + 1e-9) & (q < hi - 1e-9)

    free = inside(heavy.trial_grasp_q[:, 1]) & inside(heavy.trial_squeeze_q[:, 1]) & inside(heavy.trial_squeeze_q[:, 0])
    assert free.sum() >= 8
    np.testing.assert_allclose((heavy.trial_squeeze_q[:, 1] - heavy.trial_squeeze_q[:, 0])[free], noise[free], atol=1e-9)
    assert SimCfg().protocol.squeeze_scale(5.0) == 1.0  # off by default
    for bad in ({"squeeze_load_max": 0.5}, {"squeeze_load_max": float("inf")}, {"squeeze_load_mass": 0.0}):
        with pytest.raises(ValueError, match="ProtocolCfg.squeeze_load"):
            SimCfg(protocol=bad)
