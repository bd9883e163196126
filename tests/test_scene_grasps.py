"""Grasps in tabletop scenes: the scene energy (neighbours and the table as per-object penetration terms) against
the float64 reference and finite differences, scene-aware seeding and optimisation, batches of scenes, and the
Newton evaluation with the neighbours present (known answers on a caged box)."""

import numpy as np
import pytest
import trimesh
import warp as wp
from scipy.spatial.transform import Rotation

from ifg_warp.hand import load_hand
from ifg_warp.hand.rotations import matrix_to_rot6d
from ifg_warp.objects import load_object
from ifg_warp.scenes import SceneError, SceneObject, Table, TableScene, build_scene_mesh
from ifg_warp.scenes.grasping import (grasps_to_world, hand_obstacle_depth, optimize_scene, optimize_scenes,
                                      scene_obstacles)
from ifg_warp.scenes.scene_eval import evaluate_scene
from ifg_warp.sim import box_cage_grasp
from ifg_warp.synthesis import EnergyCfg, GraspEnergy, InitCfg, Obstacles, OptimizeCfg, initial_grasps, optimize

FAST = OptimizeCfg(n_iters=150)


def _inputs(wpos, r6, q, ci):
    return (wp.array(wpos.astype(np.float32), dtype=wp.vec3, requires_grad=True),
            wp.array(r6.astype(np.float32), dtype=float, requires_grad=True),
            wp.array(q.astype(np.float32), dtype=float, requires_grad=True),
            wp.array(ci.astype(np.int32), dtype=int))


def test_scene_energy_per_object_matches_reference_and_finite_differences():
    """Obstacles act on their own object's grasps only: E_scene / E_table and their gradients equal the float64
    torch reference, the energy's finite differences follow the gradient, and the deepest depth is tracked."""
    torch = pytest.importorskip("torch")
    from ifg_warp.reference import TorchGraspEnergy

    hand = load_hand("leap")
    rng = np.random.default_rng(3)
    a, b = (load_object(trimesh.creation.box((0.05, 0.05, 0.05)), name=n) for n in ("a", "b"))
    B = 6
    grasp_obj = np.array([0, 0, 0, 1, 1, 1])
    R = Rotation.random(B, random_state=5).as_matrix()
    wpos = rng.normal(size=(B, 3)) * 0.03 + [0.0, 0.0, 0.08]
    q = np.tile(hand.canonical_q, (B, 1))
    r6 = matrix_to_rot6d(R)
    wpos, r6 = (x.astype(np.float32).astype(np.float64) for x in (wpos, r6))
    lp, lr = hand.fk_numpy(wpos, R, q)
    hs, _ = hand.points_numpy(lp, lr, hand.surface_samples(0.015))
    box = trimesh.creation.box((0.05, 0.05, 0.05))
    box.apply_translation(hs[0].mean(0))  # around grasp 0's hand: penetrated by object 0's grasps
    obs_a = Obstacles([load_object(box, name="nb")])
    obs_b = Obstacles(table=((0.0, 0.0, 1.0), 0.09))  # a plane through the hands of object 1's grasps
    cfg = EnergyCfg(n_object_samples=128)
    ge = GraspEnergy(hand, [a, b], grasp_obj, cfg, obstacles=[obs_a, obs_b], device="cpu")
    ci = np.stack([ge.pools.pool[ge.pools.start + rng.integers(0, ge.pools.count)] for _ in range(B)])
    wi = _inputs(wpos, r6, q, ci)
    ge.value_and_grad(*wi)
    terms = ge.terms_numpy()
    assert terms["scene"][0] > 1e-3 and np.all(terms["scene"][3:] == 0.0)  # the box acts on object 0 only
    assert np.all(terms["table"][:3] == 0.0) and (terms["table"][3:] > 1e-3).all()  # the plane on object 1 only
    te = TorchGraspEnergy.from_grasp_energy(ge)
    tp, tr, tq = (torch.tensor(x, requires_grad=True) for x in (wpos, r6, q.astype(np.float32).astype(np.float64)))
    e, t = te.forward(tp, tr, tq, ci, object_normals=torch.tensor(ge.obj_normal.numpy(), dtype=torch.float64))
    for name in ("scene", "table"):
        k = list(terms).index(name)
        np.testing.assert_allclose(terms[name], t[:, k].detach().numpy(), rtol=2e-3, atol=2e-5)
    # gradient of the two terms alone: Warp against the reference's autograd
    w = cfg.weights()
    kk = [list(terms).index("scene"), list(terms).index("table")]
    (t[:, kk] @ torch.tensor(w[kk], dtype=torch.float64)).sum().backward()
    cfg0 = EnergyCfg(n_object_samples=128, w_fc=0, w_dis=0, w_pen=0, w_spen=0, w_joints=0, w_region=0, w_align=0)
    g0 = GraspEnergy(hand, [a, b], grasp_obj, cfg0, obstacles=[obs_a, obs_b], device="cpu")
    wi0 = _inputs(wpos, r6, q, ci)
    e0 = g0.value_and_grad(*wi0).numpy().copy()
    gw = wi0[0].grad.numpy()
    np.testing.assert_allclose(gw, tp.grad.numpy(), rtol=2e-3, atol=1e-5 * np.abs(gw).max())  # float32 sums
    # finite differences of the Warp energy along the wrist translation
    h = 2e-5  # small: the depth field has kinks where a sample's closest face changes
    for axis in range(3):
        d = np.zeros(3)
        d[axis] = h
        ep = g0.forward(*_inputs(wpos + d, r6, q, ci)[:3], wi0[3]).numpy().copy()
        em = g0.forward(*_inputs(wpos - d, r6, q, ci)[:3], wi0[3]).numpy().copy()
        fd = (ep - em) / (2 * h)
        active = e0 > 0
        np.testing.assert_allclose(fd[active], gw[active, axis], rtol=0.05, atol=0.02 * np.abs(gw).max())
    depth = g0.max_scene_penetration()
    assert depth[0] > 0 and np.all(depth[3:] > 0) and np.isfinite(depth).all()


def _mug_and_bottle(gap=0.015):
    """A mug (handle along +x) and a bottle (radius 3.5 cm) standing ``gap`` beyond the handle's end."""
    return TableScene(Table(), [SceneObject(id="mug", builtin="mug"),
                                SceneObject(id="bottle", builtin="bottle", position=(0.058 + gap + 0.035, 0.0, 0.0))])


@pytest.fixture(scope="module")
def mug_scene():
    s = _mug_and_bottle()
    sm = build_scene_mesh(s, table=False)
    mug = sm.objects[0]
    handle = np.nonzero(mug.face_mask("handle"))[0]
    return s, mug, handle


def test_seeds_buried_in_or_approached_through_a_neighbour_are_dropped(mug_scene):
    s, mug, handle = mug_scene
    hand = load_hand("leap")
    obs = scene_obstacles(s, "mug")
    assert [m.name for m in obs.meshes] == ["bottle"] and np.allclose(obs.table[0], [0, 0, 1])
    cfg = InitCfg()
    palm = lambda w, R: w + np.einsum("bij,j->bi", R, hand.palm_center)  # noqa: E731
    w0, R0, _ = initial_grasps(hand, mug, handle, 32, cfg, seed=0)
    w1, R1, _ = initial_grasps(hand, mug, handle, 32, cfg, seed=0, obstacles=obs)
    d0, d1 = obs.distance(palm(w0, R0)), obs.distance(palm(w1, R1))
    assert (d0 < 0.01).sum() >= 2 and d0.min() < 0.0  # without the obstacles, palms start in / at the bottle
    assert d1.min() > 0.005, d1  # with them, every palm starts clear of the bottle and the table
    with pytest.raises(ValueError, match="Obstacles.table"):
        Obstacles(table=((0, 0, 0), 0.0))
    with pytest.raises(ValueError, match="ObjectMesh"):
        Obstacles(meshes=[trimesh.creation.box()])


def test_scene_aware_grasps_keep_out_of_the_neighbour_and_the_table(mug_scene):
    s, mug, handle = mug_scene
    obs = scene_obstacles(s, "mug")
    plain = optimize(mug, handle, n_grasps=8, cfg=FAST, seed=0)
    scene = optimize_scene(s, "mug", handle, n_grasps=8, cfg=FAST, seed=0)
    d_plain, d_scene = hand_obstacle_depth(plain.grasps, obs), hand_obstacle_depth(scene.grasps, obs)
    assert np.median(d_plain) > 0.01, d_plain  # the plain optimiser knows neither the bottle nor the table
    assert np.median(d_scene) < 0.2 * np.median(d_plain) and np.median(d_scene) < 0.004, (d_scene, d_plain)
    # the optimiser's own dense check measures the same depth (float32 kernels vs the float64 host check)
    np.testing.assert_allclose(scene.scene_penetration, d_scene, atol=1e-3)
    assert plain.scene_penetration is None
    assert np.isfinite(scene.energy).all() and np.isfinite(scene.grasps.wrist_pos).all()
    assert not scene.valid[scene.scene_penetration > scene.validity.max_penetration].any()
    # world frame: the mug stands at the origin unturned, so the wrists stay; a moved mug moves them
    w = grasps_to_world(scene.grasps, s, "mug")
    np.testing.assert_allclose(w.wrist_pos, scene.grasps.wrist_pos, atol=1e-12)
    s2 = s.with_objects([s.objects[0].with_pose(position=(0.1, 0.0, 0.0)), s.objects[1]])
    np.testing.assert_allclose(grasps_to_world(scene.grasps, s2, "mug").wrist_pos - scene.grasps.wrist_pos,
                               np.tile([0.1, 0.0, 0.0], (8, 1)), atol=1e-12)
    # a batch of two scenes (the bottle at 1.5 cm and at 5 cm): each task keeps out of its own scene's obstacles
    # (the batch draws its random numbers for all grasps together, so a task's grasps are not those it gets alone)
    other = _mug_and_bottle(gap=0.05)
    both = optimize_scenes([(s, "mug", handle), (other, "mug", handle)], n_grasps=8, cfg=FAST, seed=0)
    for res, sc in zip(both, (s, other)):
        depth = hand_obstacle_depth(res.grasps, scene_obstacles(sc, "mug"))
        assert np.isfinite(res.energy).all() and np.median(depth) < 0.004, depth
        np.testing.assert_allclose(res.scene_penetration, depth, atol=1e-3)
    assert both[1].grasps.meta["target"] == "mug" and both[1].grasps.meta["scene"] == "scene"
    # obstacles stay with their own task: the second task's grasps, optimised around the far bottle, reach deeper
    # into the near bottle of the first scene than the first task's grasps
    assert hand_obstacle_depth(both[1].grasps, obs).mean() > hand_obstacle_depth(both[0].grasps, obs).mean()
    with pytest.raises(SceneError, match="no object 'cup'"):
        optimize_scene(s, "cup", n_grasps=2, cfg=FAST)
    with pytest.raises(ValueError, match="obstacles has 2 entries for 1 meshes"):
        from ifg_warp.synthesis import optimize_batch
        optimize_batch([mug], n_grasps=2, cfg=FAST, obstacles=[obs, obs])


@pytest.fixture(scope="module")
def cage(tmp_path_factory):
    """The sideways box cage (a known holding grasp) standing on the table, and a 4 cm cube file."""
    d = tmp_path_factory.mktemp("cage")
    R = Rotation.from_euler("x", 90, degrees=True).as_matrix()  # palm faces +y
    box, g = box_cage_grasp(extents=(0.05, 0.14, 0.05), wrist_rot=R)  # 14 cm tall: the hand clears the table
    box.export(d / "box.stl")
    trimesh.creation.box((0.04, 0.04, 0.04)).export(d / "cube.stl")
    g.wrist_pos = g.wrist_pos + [0.0, 0.0, -box.bounds[0, 2]]  # object frame: the box's bottom on z = 0
    return d, g


def _cage_scene(d, cube_position):
    return TableScene(Table(), [SceneObject(id="box", file=str(d / "box.stl")),
                                SceneObject(id="cube", file=str(d / "cube.stl"), position=cube_position)])


def test_scene_evaluation_known_answers(cage):
    d, g = cage
    # a neighbour far away: the caged box lifts, the neighbour is not disturbed
    far = evaluate_scene(g, _cage_scene(d, (0.0, 0.25, 0.0)), "box")
    assert far.eval.reason[0, 0, 0] == "success", far.eval.reason
    assert far.neighbours == ["cube"] and not far.disturbed.any() and far.displacement.max() < 0.005
    np.testing.assert_array_equal(far.start_penetration, 0.0)
    # the same cube placed 4 mm into the table is lifted onto it: it rests as the one on the table does
    sunk = evaluate_scene(g, _cage_scene(d, (0.0, 0.25, -0.004)), "box")
    np.testing.assert_allclose(sunk.displacement, far.displacement, atol=1e-4)
    from ifg_warp.scenes.scene_eval import rest_on_table

    cube = trimesh.creation.box((0.04, 0.04, 0.04))
    (up,) = rest_on_table([cube], 0.03)
    assert up.vertices[:, 2].min() == pytest.approx(0.03) and rest_on_table([up], 0.0)[0] is up
    # a neighbour where the hand starts (behind the palm's side): placement fails with the scene collision
    hit = evaluate_scene(g, _cage_scene(d, (0.0, -0.045, 0.0)), "box")
    assert hit.eval.reason[0, 0, 0] == "scene_collision" and hit.start_penetration[0, 0] > 0.01
    assert hit.touched[0, 0, 0, 0]
    # a neighbour in the fingers' path, 1.5 cm beyond the box: the closing fingers move it, which is reported
    pushed = evaluate_scene(g, _cage_scene(d, (0.0, 0.06, 0.0)), "box")
    assert pushed.start_penetration.max() == 0.0
    assert pushed.disturbed[0, 0, 0, 0] and pushed.displacement[0, 0, 0, 0] > 0.05
    summ = pushed.summary()
    assert summ["any_neighbour_disturbed"] == 1.0 and summ["max_displacement_m"]["cube"] > 0.05
    with pytest.raises(SceneError, match="no object"):
        evaluate_scene(g, _cage_scene(d, (0.0, 0.25, 0.0)), "mug")
    with pytest.raises(ValueError, match="disturb_threshold"):
        evaluate_scene(g, _cage_scene(d, (0.0, 0.25, 0.0)), "box", disturb_threshold=-1.0)


def test_scene_grasps_command_writes_region_grasps_and_lift(tmp_path, capsys):
    """ifg-warp scene-grasps: the mug's handle beside a cube -> region, obstacle-aware grasps in the
    mug's frame and the world, Lift of the valid ones with the neighbours present; a prompt naming a missing part
    exits 1 with one line."""
    import json

    from ifg_warp.cli import main
    from ifg_warp.hand import GraspSet
    from ifg_warp.scenes import save_scene
    from ifg_warp.scenes.scene import yaw_quaternion

    trimesh.creation.box((0.06, 0.06, 0.06)).export(tmp_path / "cube.stl")  # one convex piece: no decomposition
    scene = TableScene(Table(), [
        SceneObject(id="mug", builtin="mug", position=(0.02, -0.03, 0.0), quaternion=yaw_quaternion(0.4)),
        SceneObject(id="cube", file="cube.stl", position=(-0.02, 0.16, 0.0))], base_dir=str(tmp_path))
    save_scene(scene, tmp_path / "s.yaml")
    out = tmp_path / "g"
    assert main(["scene-grasps", str(tmp_path / "s.yaml"), "--prompt", "the handle of the mug", "--n-grasps", "8",
                 "--iters", "200", "--n-views", "8", "--size", "64", "--out", str(out), "--no-progress"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["target"] == "mug" and summary["part"] == "handle"
    g, gw = GraspSet.from_npz(out / "grasps.npz"), GraspSet.from_npz(out / "grasps_world.npz")
    assert len(g) == 8
    T = np.asarray(scene.object("mug").pose)
    np.testing.assert_allclose(gw.wrist_pos, g.wrist_pos @ T[:3, :3].T + T[:3, 3], atol=1e-9)
    region = json.loads((out / "region.json").read_text())
    assert region["target"] == "mug" and len(region["faces"]) > 0 and (out / "region.png").is_file()
    sim = summary["simulation"]
    valid = json.loads((out / "summary.json").read_text())["optimize"]["n_valid"]
    assert len(sim["grasp_indices"]) == valid > 0 and sorted(sim["grasp_indices"]) == sim["grasp_indices"]
    from ifg_warp.sim import EvalResult

    ev = EvalResult.from_npz(out / "evaluation.npz")
    assert len(ev.success) == valid and sim["success"] == float(ev.success[:, 0, 0].mean())
    assert set(sim["max_displacement_m"]) == {"cube"}
    assert main(["scene-grasps", str(tmp_path / "s.yaml"), "--prompt", "the blade of the mug", "--out",
                 str(tmp_path / "bad"), "--no-progress"]) == 1
    assert "matches no part" in capsys.readouterr().err


def test_untouched_neighbours_stay_at_rest_in_the_hand_free_control():
    """A settled random scene of a bottle (the target), a thin knife and a round screwdriver, with the hand 0.5 m
    above everything (the clutter benchmark's control trial): no neighbour moves more than 2 mm. Settled as convex
    hulls and evaluated on a box table, this knife rocked 13 mm and the screwdriver 16 mm."""
    from ifg_warp.bench.clutter import lifted_above
    from ifg_warp.scenes import SceneGenCfg, random_scene

    scene = random_scene(SceneGenCfg(objects=("knife", "screwdriver", "bottle"), n_objects=(3, 3)), 3)
    _, g = box_cage_grasp()
    # two trials: on the CPU they are packed into one MuJoCo C world, which once stacked a table plane per copy
    # under every body (the knife then moved 27 mm in every trial but a lone one)
    ev = evaluate_scene(lifted_above(g.subset([0, 0]), scene, "bottle"), scene, "bottle")
    assert sorted(ev.neighbours) == ["knife", "screwdriver"] and ev.displacement.shape[0] == 2
    assert ev.start_penetration.max() == 0.0 and ev.displacement.max() < 0.002, ev.summary()["max_displacement_m"]


def test_the_target_is_decomposed_in_its_own_frame_whatever_its_pose(cage, monkeypatch):
    """The target's convex pieces come from its mesh in the object frame (one disk-cache entry for every pose of
    it), turned into the simulation frame with the mesh: decomposed in the simulation frame, a target lying on its
    side was new geometry to the cache in every scene (CoACD for 7-25 s per scene on a fresh machine)."""
    import ifg_warp.sim.collision as collision
    from ifg_warp.sim import SimCfg

    d, g = cage
    seen = []
    real = collision.convex_decomposition
    monkeypatch.setattr(collision, "convex_decomposition",
                        lambda tm, **kw: seen.append(np.asarray(tm.vertices).copy()) or real(tm, **kw))
    monkeypatch.setenv("IFG_WARP_CACHE", str(d / "cache"))
    cfg = SimCfg(object={"decompose": "always"})
    lying = Rotation.from_euler("x", 90, degrees=True).as_quat()[[3, 0, 1, 2]]
    cube = SceneObject(id="cube", file=str(d / "cube.stl"), position=(0.0, 0.25, 0.0))
    box = load_object(d / "box.stl").trimesh
    for pose in ({}, {"quaternion": tuple(lying), "position": (0.0, 0.0, 0.0)}):
        scene = TableScene(Table(), [SceneObject(id="box", file=str(d / "box.stl"), **pose), cube])
        ev = evaluate_scene(g, scene, "box", cfg=cfg)
        assert ev.eval.settings["object_pieces"] >= 1
    boxes = [v for v in seen if np.ptp(v, axis=0).max() > 0.1]  # the 14 cm box, not the 4 cm cube
    assert len(boxes) == 2  # once per scene (the second from the disk cache), both in the box's own frame
    np.testing.assert_array_equal(boxes[0], boxes[1])
    np.testing.assert_allclose(np.ptp(boxes[1], axis=0), np.ptp(box.vertices, axis=0), atol=1e-9)  # 14 cm along z


def test_evaluate_takes_the_objects_pieces_and_refuses_bad_ones(cage):
    """``evaluate(..., pieces=...)`` simulates the pieces given: the known holding grasp lifts the caged box with
    its own pieces and drops nothing; pieces that are not convex trimesh hulls are refused by name."""
    from ifg_warp.sim import evaluate, object_pieces

    d, g = cage
    box = load_object(d / "box.stl")
    ev = evaluate(g, box, tasks=("lift",), perturbations=0, pieces=object_pieces(box))
    assert ev.reason[0, 0, 0] == "success", ev.reason
    for bad, match in (([], "non-empty list"), (box.trimesh, "non-empty list"), ([np.zeros((4, 3))], r"pieces\[0\]"),
                       ([trimesh.Trimesh(np.zeros((3, 3)), [[0, 1, 2]])], r"pieces\[0\] has 1 faces")):
        with pytest.raises(ValueError, match=match):
            evaluate(g, box, tasks=("lift",), perturbations=0, pieces=bad)
