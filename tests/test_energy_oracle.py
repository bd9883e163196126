"""The plain-torch energy (ifg_warp.reference) as an oracle for the Warp energy kernels.

Set-up: a decimated mug (800 faces, so the brute-force torch queries stay cheap), a table plane that
cuts the hands, a box obstacle (scene) around one hand, the mug handle as the useful region, and 8
LEAP-hand configurations near the mug (random wrist poses, joint noise that leaves the limits, one
curled self-colliding pose); the test asserts that every energy term is non-zero for some grasp.

Tolerances (Warp computes in float32, the oracle in float64 from the same float32-rounded geometry):
* values: rtol 1e-4, atol 1e-5 in the term's own units (m, rad, or dimensionless): float32 round-off of
  sums of up to ~10^3 penetration depths of ~1e-2 m stays below 1e-6 absolute;
* gradients: per grasp and per input (wrist_pos, wrist_rot6, q), relative norm error < 2e-3 and cosine
  similarity > 0.9999: the energy is piecewise smooth with kinks (max(0, .), |.|, box edges), and a sample
  lying within float32 round-off of a kink may switch sides; observed errors are ~1e-5.
* E_fc / E_align use the normal of the closest face; at edges/vertices several faces are tied and Warp's
  choice depends on its BVH traversal, so those two terms are compared with Warp's normals injected
  (``object_normals``), and a separate test checks that Warp's normal is the normal of a tied face.
"""

import dataclasses
import numpy as np
import pytest

torch = pytest.importorskip("torch", reason="the torch reference energy needs the 'torch' extra (or 'dev')")

import trimesh  # noqa: E402
import warp as wp  # noqa: E402

from ifg_warp.objects import builtin_object  # noqa: E402
from ifg_warp.synthesis import TERM_NAMES, EnergyCfg, GraspEnergy
from ifg_warp.reference import TorchGraspEnergy, TorchMesh, mesh_query, rot6d_to_matrix_torch, winding_number
from ifg_warp.hand import load_hand
from ifg_warp.hand.rotations import matrix_to_rot6d, rot6d_to_matrix
from ifg_warp.objects import load_object

B = 8
RTOL, ATOL = 1e-4, 1e-5


def small_mug(n_faces: int = 800):
    """The built-in mug decimated with fast-simplification (float32 input: see the report on float64)."""
    import fast_simplification

    m = builtin_object("mug")
    m.merge_vertices()
    v, f = fast_simplification.simplify(np.asarray(m.vertices, np.float32), np.asarray(m.faces), target_count=n_faces)
    return load_object(trimesh.Trimesh(np.asarray(v, np.float64), f, process=False), name="mug_small")


def brute_force_distance(mesh: trimesh.Trimesh, pts: np.ndarray) -> np.ndarray:
    """Exact unsigned distance by trimesh's per-triangle closest point over every (point, face) pair
    (independent of ifg_warp; ``trimesh.proximity.closest_point`` only tries candidate faces)."""
    tri = mesh.triangles
    out = []
    for p in np.array_split(pts, max(1, len(pts) // 100)):
        t = np.tile(tri, (len(p), 1, 1))
        pp = np.repeat(p, len(tri), axis=0)
        c = trimesh.triangles.closest_point(t, pp)
        out.append(np.linalg.norm(c - pp, axis=1).reshape(len(p), len(tri)).min(1))
    return np.concatenate(out)


def random_rotations(n, rng):
    from scipy.spatial.transform import Rotation

    return Rotation.random(n, random_state=int(rng.integers(1 << 31))).as_matrix()


def _wp_inputs(wpos, r6, q, ci):
    return (wp.array(wpos.astype(np.float32), dtype=wp.vec3, requires_grad=True),
            wp.array(r6.astype(np.float32), dtype=float, requires_grad=True),
            wp.array(q.astype(np.float32), dtype=float, requires_grad=True),
            wp.array(ci.astype(np.int32), dtype=int))


def _draw_contacts(pools, n, rng):
    return np.stack([pools.pool[pools.start + rng.integers(0, pools.count)] for _ in range(n)]).astype(np.int64)


@pytest.fixture(scope="module")
def setup():
    rng = np.random.default_rng(7)
    hand = load_hand("leap")
    mug = small_mug()
    com = mug.center_of_mass
    R = random_rotations(B, rng)
    wpos = com + rng.normal(size=(B, 3)) * 0.05
    q = hand.canonical_q + rng.normal(size=(B, hand.n_joints)) * 0.5  # some beyond the limits
    q[B - 1] = hand.upper - 0.05  # curled fist: fingers touch each other / the palm (self-penetration)
    r6 = matrix_to_rot6d(R)
    # floats the Warp side will see, so both sides evaluate the very same configuration
    wpos, r6, q = (np.asarray(a, np.float32).astype(np.float64) for a in (wpos, r6, q))
    # scene obstacle: a 4 cm box around the hand of grasp 0
    lp, lr = hand.fk_numpy(wpos[:1], rot6d_to_matrix(r6[:1]), q[:1])
    hs, _ = hand.points_numpy(lp, lr, hand.surface_samples(0.015))
    box = trimesh.creation.box((0.04, 0.04, 0.04))
    box.apply_translation(hs[0].mean(0))
    obstacle = load_object(box, name="obstacle")
    region = np.where(np.abs(mug.trimesh.triangles_center[:, 0]) > 0.045)[0]  # the handle
    assert 0 < len(region) < len(mug.trimesh.faces)
    cfg = EnergyCfg(n_object_samples=256, table=((0.0, 0.0, 1.0), 0.02))
    ge = GraspEnergy(hand, [mug], np.zeros(B, int), cfg, region_faces=[region], scene=[obstacle], device="cpu")
    ci = _draw_contacts(ge.pools, B, rng)
    wi = _wp_inputs(wpos, r6, q, ci)
    ge.value_and_grad(*wi)
    warp = dict(energy=ge.energy.numpy().copy(), terms=ge.terms.numpy().copy(), normals=ge.obj_normal.numpy().copy(),
                dist=ge.contact_dist.numpy().copy(), g_pos=wi[0].grad.numpy().copy(), g_r6=wi[1].grad.numpy().copy(),
                g_q=wi[2].grad.numpy().copy())
    te = TorchGraspEnergy.from_grasp_energy(ge)
    return dict(hand=hand, mug=mug, obstacle=obstacle, region=region, cfg=cfg, ge=ge, te=te, wpos=wpos, r6=r6, q=q,
                ci=ci, warp=warp)


def _torch_eval(te, s, normals=None):
    tp, tr, tq = (torch.tensor(s[k], requires_grad=True) for k in ("wpos", "r6", "q"))
    e, t = te.forward(tp, tr, tq, s["ci"], object_normals=None if normals is None else torch.tensor(normals, dtype=torch.float64))
    e.sum().backward()
    return e.detach().numpy(), t.detach().numpy(), tp.grad.numpy(), tr.grad.numpy(), tq.grad.numpy()


def test_fk_and_rot6d_match_numpy(setup):
    s, hand, te = setup, setup["hand"], setup["te"]
    R = rot6d_to_matrix_torch(torch.tensor(s["r6"])).numpy()
    np.testing.assert_allclose(R, rot6d_to_matrix(s["r6"]), atol=1e-12)
    lp, lr = te.fk(*(torch.tensor(s[k]) for k in ("wpos", "r6", "q")))
    # te.steps are the float32-rounded chain arrays the Warp kernel uses: round-off only (a wrong chain is mm off)
    lp_np, lr_np = hand.fk_numpy(s["wpos"], R, s["q"])
    np.testing.assert_allclose(lp.numpy(), lp_np, atol=1e-6)
    np.testing.assert_allclose(lr.numpy(), lr_np, atol=1e-6)
    assert np.abs(lp.numpy() - s["wpos"][:, None]).max() > 0.05  # the chain really moves the links


def test_terms_match_warp(setup):
    s, w = setup, setup["warp"]
    e, t, *_ = _torch_eval(s["te"], s, normals=w["normals"])
    # every term is exercised by some grasp, on both sides
    for k, name in enumerate(TERM_NAMES):
        assert (w["terms"][:, k] > 1e-4).any(), f"Warp term {name} is zero for every grasp: set-up does not exercise it"
        assert (t[:, k] > 1e-4).any(), name
    # E_region has two code paths (closest mesh face in the region: no second BVH query; else the region's own
    # query): both must be exercised by these contacts
    face = s["mug"].sdf(s["ge"].contact_pos.numpy().reshape(-1, 3), max_dist=1.0).face
    in_region = np.isin(face, s["region"])
    assert 0 < in_region.sum() < len(in_region), in_region.mean()
    # E_fc's force magnitudes come from an inner minimisation (float32 in Warp, float64 in torch) whose
    # discrete pivot choices may differ at the last digits: rtol 2e-3 there, RTOL everywhere else
    fc = TERM_NAMES.index("fc")
    rest = [k for k in range(len(TERM_NAMES)) if k != fc]
    np.testing.assert_allclose(t[:, rest], w["terms"][:, rest], rtol=RTOL, atol=ATOL)
    np.testing.assert_allclose(t[:, fc], w["terms"][:, fc], rtol=2e-3, atol=ATOL)
    np.testing.assert_allclose(e, w["energy"], rtol=2e-3, atol=100 * ATOL)  # weights up to 100


def test_contact_queries_match_warp(setup):
    """Without injected normals: distances agree, and Warp's normal is the normal of a tied closest face."""
    s, w, te = setup, setup["warp"], setup["te"]
    lp, lr = te.fk(*(torch.tensor(s[k]) for k in ("wpos", "r6", "q")))
    x, _, qs = te.contact_queries(lp, lr, s["ci"])
    (idx, q), = qs
    d = (q.sign * q.dist).numpy().reshape(B, -1)
    np.testing.assert_allclose(d, w["dist"], atol=1e-6)
    # brute-force closest distance agrees with trimesh's (independent) closest point
    dtm = brute_force_distance(s["mug"].trimesh, x.numpy().reshape(-1, 3))
    np.testing.assert_allclose(q.dist.numpy(), dtm, atol=1e-6)
    fn = te.meshes[0].normal.numpy()
    ties = q.ties.numpy()
    wn = w["normals"].reshape(-1, 3)
    for i in range(len(wn)):
        tied = ties[i][ties[i] >= 0]
        assert np.min(np.linalg.norm(fn[tied] - wn[i], axis=1)) < 1e-5, f"contact {i}: Warp normal is no tied face's"
    unique = (ties >= 0).sum(1) == 1
    np.testing.assert_allclose(q.normal.numpy()[unique], wn[unique], atol=1e-5)
    # terms that do not depend on the face choice agree without injection
    _, t, *_ = _torch_eval(te, s)
    for k, name in enumerate(TERM_NAMES):
        if name not in ("fc", "align"):
            np.testing.assert_allclose(t[:, k], w["terms"][:, k], rtol=RTOL, atol=ATOL, err_msg=name)


def _cos_rel(a, b):
    cos = (a * b).sum(1) / (np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1) + 1e-30)
    rel = np.linalg.norm(a - b, axis=1) / (np.linalg.norm(b, axis=1) + 1e-30)
    return cos, rel


def test_gradients_match_warp(setup):
    s, w = setup, setup["warp"]
    _, _, gp, gr, gq = _torch_eval(s["te"], s, normals=w["normals"])
    for name, gt, gw in (("wrist_pos", gp, w["g_pos"]), ("wrist_rot6", gr, w["g_r6"]), ("q", gq, w["g_q"])):
        assert np.isfinite(gw).all(), name
        cos, rel = _cos_rel(gw, gt)
        assert (np.linalg.norm(gt, axis=1) > 0).all(), name
        assert (cos > 0.9999).all() and (rel < 2e-3).all(), f"{name}: cos {cos}, rel {rel}"


def test_shell_object_terms_and_gradients_match_warp(setup):
    """An open bowl is a shell (a 3 mm wall): the energy kernels' shell distance (contacts, penetration on both
    sides of the wall, the region term) equals the torch oracle's, terms and gradients."""
    rng = np.random.default_rng(11)
    hand = setup["hand"]
    sph = trimesh.creation.icosphere(2, radius=0.05)
    bowl = load_object(trimesh.Trimesh(sph.vertices, sph.faces[sph.triangles_center[:, 2] < 0.035]), name="bowl")
    assert bowl.sign_mode == "shell"
    R = random_rotations(B, rng)
    wpos = bowl.center_of_mass + rng.normal(size=(B, 3)) * 0.04
    q = hand.canonical_q + rng.normal(size=(B, hand.n_joints)) * 0.5
    r6 = matrix_to_rot6d(R)
    wpos, r6, q = (np.asarray(a, np.float32).astype(np.float64) for a in (wpos, r6, q))
    region = np.where(bowl.trimesh.triangles_center[:, 0] > 0.01)[0]
    cfg = EnergyCfg(n_object_samples=256)
    ge = GraspEnergy(hand, [bowl], np.zeros(B, int), cfg, region_faces=[region], device="cpu")
    ci = _draw_contacts(ge.pools, B, rng)
    wi = _wp_inputs(wpos, r6, q, ci)
    ge.value_and_grad(*wi)
    terms, normals = ge.terms.numpy().copy(), ge.obj_normal.numpy().copy()
    pen = TERM_NAMES.index("pen")
    assert (terms[:, pen] > 1e-4).sum() >= 2  # hands through the wall
    d = ge.contact_dist.numpy()
    assert (d < 0).any() and (d > 0).any()  # contacts inside the wall and outside it
    te = TorchGraspEnergy.from_grasp_energy(ge)
    st = dict(wpos=wpos, r6=r6, q=q, ci=ci)
    e, t, gp, gr, gq = _torch_eval(te, st, normals=normals)
    fc = TERM_NAMES.index("fc")
    rest = [k for k in range(len(TERM_NAMES)) if k != fc]
    np.testing.assert_allclose(t[:, rest], terms[:, rest], rtol=RTOL, atol=ATOL)
    for name, gt, gw in (("wrist_pos", gp, wi[0].grad.numpy()), ("wrist_rot6", gr, wi[1].grad.numpy()),
                         ("q", gq, wi[2].grad.numpy())):
        cos, rel = _cos_rel(gw, gt)
        assert (cos > 0.9999).all() and (rel < 2e-3).all(), f"{name}: cos {cos}, rel {rel}"


def test_torch_oracle_gradcheck(setup):
    """Finite differences of the oracle itself (float64): full Jacobian for one grasp, random directions for
    three. Object normals are held fixed (they are piecewise constant: the energy jumps where the closest
    face changes, which no gradient describes)."""
    s = setup
    sel = [0, 3, B - 1]
    # fixed unit force magnitudes: with fc_min_force < 1 the magnitudes are an inner minimisation whose
    # gradient is only the envelope one (checked separately in test_fc_force_weights)
    cfg = dataclasses.replace(s["cfg"], fc_min_force=1.0)
    te = TorchGraspEnergy(s["hand"], [s["mug"]], np.zeros(len(sel), int), cfg, region_faces=[s["region"]],
                          scene=[s["obstacle"]], object_samples=s["ge"].objects.samples_np)
    ci = s["ci"][sel]
    nrm = torch.tensor(s["warp"]["normals"][sel], dtype=torch.float64)
    args = tuple(torch.tensor(s[k][sel], requires_grad=True) for k in ("wpos", "r6", "q"))
    f = lambda p, r, q: te.forward(p, r, q, ci, object_normals=nrm)[0]  # noqa: E731
    assert torch.autograd.gradcheck(f, args, eps=1e-7, atol=1e-4, rtol=1e-4, fast_mode=True)
    te1 = TorchGraspEnergy(s["hand"], [s["mug"]], np.zeros(1, int), cfg, region_faces=[s["region"]],
                           scene=[s["obstacle"]], object_samples=s["ge"].objects.samples_np)
    f1 = lambda p, r, q: te1.forward(p, r, q, ci[:1], object_normals=nrm[:1])[1]  # all 9 terms  # noqa: E731
    assert torch.autograd.gradcheck(f1, tuple(a[:1].detach().requires_grad_() for a in args), eps=1e-7, atol=1e-4,
                                    rtol=1e-4)


def test_fc_force_weights(setup):
    """Force magnitudes of E_fc: Warp's Frank-Wolfe equals the torch twin, respects the bounds, never
    does worse than equal unit forces, and its energy gradient is the envelope gradient."""
    from ifg_warp.reference import fc_force_weights

    s = setup
    ge = s["ge"]
    w = ge.fc_weights.numpy()
    n = w.shape[1]
    wmin = s["cfg"].fc_min_force
    assert np.all(w >= wmin - 1e-5) and np.allclose(w.sum(1), n, atol=1e-4)
    nrm = torch.tensor(ge.obj_normal.numpy(), dtype=torch.float64)
    tau = torch.tensor(ge.torque.numpy(), dtype=torch.float64)
    wt = fc_force_weights(nrm, tau, wmin, s["cfg"].fc_iters)

    def resid(wts):
        f = (wts[..., None] * nrm).sum(1)
        t = (wts[..., None] * tau).sum(1)
        return ((f * f).sum(-1) + (t * t).sum(-1)).numpy()

    # the minimiser may be non-unique; the minimum is not: Warp (float32) and torch reach the same residual
    np.testing.assert_allclose(resid(torch.tensor(w, dtype=torch.float64)), resid(wt), rtol=2e-3, atol=1e-5)

    assert np.all(resid(torch.tensor(w, dtype=torch.float64)) <= resid(torch.ones_like(nrm[..., 0])) + 1e-6)
    # near-optimal: within 2 % (+1e-4) of an exact solution of the same small QP (SLSQP, float64)
    from scipy.optimize import minimize

    A = torch.cat([nrm, tau], -1).numpy()  # (B, n, 6)
    r_w = resid(torch.tensor(w, dtype=torch.float64))
    for b_ in range(A.shape[0]):
        Ab = A[b_].T
        sol = minimize(lambda x: float(np.sum((Ab @ x) ** 2)), np.ones(n), jac=lambda x: 2 * Ab.T @ (Ab @ x),
                       bounds=[(wmin, None)] * n, constraints=[{"type": "eq", "fun": lambda x: x.sum() - n}],
                       method="SLSQP", options={"ftol": 1e-14, "maxiter": 500})
        assert abs(sol.x.sum() - n) < 1e-6 and sol.x.min() >= wmin - 1e-6, sol
        assert r_w[b_] <= sol.fun * 1.02 + 1e-4, (b_, sol.x, w[b_])


def test_float32_oracle_close_to_float64(setup):
    s, w = setup, setup["warp"]
    te32 = TorchGraspEnergy.from_grasp_energy(s["ge"], dtype=torch.float32)
    tp, tr, tq = (torch.tensor(s[k], dtype=torch.float32) for k in ("wpos", "r6", "q"))
    _, t = te32.forward(tp, tr, tq, s["ci"], object_normals=torch.tensor(w["normals"]))
    np.testing.assert_allclose(t.numpy(), w["terms"], rtol=1e-3, atol=1e-4)


@pytest.mark.parametrize("kind", ["normal", "winding", "shell"])
def test_mesh_query_signed_distance(kind):
    """Brute-force signed distance vs Warp's ObjectMesh.sdf and trimesh's closest point, in every sign mode: a mug
    (normal), a sphere with a hole of 4 % of its area (winding), a bowl (shell: a 3 mm wall)."""
    if kind == "normal":
        obj = small_mug()
    elif kind == "winding":
        sph = trimesh.creation.icosphere(3, radius=0.05)
        obj = load_object(trimesh.Trimesh(sph.vertices, sph.faces[sph.triangles_center[:, 2] < 0.046]), name="holed")
    else:
        sph = trimesh.creation.icosphere(2, radius=0.05)
        obj = load_object(trimesh.Trimesh(sph.vertices, sph.faces[sph.triangles_center[:, 2] < 0.035]), name="bowl")
    assert obj.sign_mode == kind
    rng = np.random.default_rng(3)
    lo, hi = obj.bounds
    pts = rng.uniform(lo - 0.02, hi + 0.02, size=(1500, 3))
    ref = obj.sdf(pts)
    dtm = brute_force_distance(obj.trimesh, pts)
    tm = TorchMesh.from_object(obj, torch.float64, "cpu")
    q = mesh_query(torch.tensor(pts), tm, 10.0, chunk_elems=1 << 16)
    d = (q.sign * q.dist).numpy()
    np.testing.assert_allclose(q.dist.numpy(), np.abs(dtm - obj.half_thickness), atol=1e-6)
    np.testing.assert_allclose(d, ref.distance, atol=2e-6)
    if kind == "shell":  # inside = within half the wall thickness of the surface, on either side
        np.testing.assert_array_equal(q.sign.numpy() < 0, dtm < obj.half_thickness)
        assert obj.half_thickness == pytest.approx(0.0015)
    assert (q.sign.numpy() < 0).sum() > 15  # some points inside (cup of the bowl / mug wall)
    if kind == "normal":  # closed mesh: the pseudo-normal sign must equal the exact winding-number test
        wn = winding_number(torch.tensor(pts), tm).numpy()
        np.testing.assert_array_equal(q.sign.numpy() < 0, wn > 0.5)


def test_warp_energy_degenerate_inputs_finite(setup):
    """Warp path: same candidate for every contact, near-parallel / parallel rot6d columns, wrists 10 m away."""
    s = setup
    ge = s["ge"]
    wpos, r6, q, ci = s["wpos"].copy(), s["r6"].copy(), s["q"].copy(), s["ci"].copy()
    ci[:] = ge.pools.pool[0]  # every contact is the same candidate
    r6[1, 3:] = r6[1, :3] + 1e-4 * np.array([0.0, 1.0, 0.0])  # nearly parallel columns
    r6[2, 3:] = r6[2, :3]  # exactly parallel
    r6[3] = [1e-8, 0, 0, 0, 1e-8, 0]  # tiny but orthogonal
    wpos[4:6] += 10.0  # far from everything
    wi = _wp_inputs(wpos, r6, q, ci)
    e = ge.value_and_grad(*wi).numpy()
    assert np.isfinite(e).all() and np.isfinite(ge.terms.numpy()).all()
    for a in wi[:3]:
        assert np.isfinite(a.grad.numpy()).all()
    # far wrists: contacts clamp to max_contact_query, no penetration; torch agrees
    t = ge.terms.numpy()
    assert np.allclose(t[4:6, TERM_NAMES.index("dis")], ci.shape[1] * s["cfg"].max_contact_query)
    assert np.all(t[4:6, TERM_NAMES.index("pen")] == 0)
    te = s["te"]
    ok = [0, 4, 5]  # configurations the torch oracle can evaluate (non-degenerate rotation)
    _, tt = te.forward(torch.tensor(wpos), torch.tensor(r6), torch.tensor(q), ci,
                       object_normals=torch.tensor(ge.obj_normal.numpy(), dtype=torch.float64))
    np.testing.assert_allclose(tt.detach().numpy()[ok], t[ok], rtol=RTOL, atol=ATOL)


def test_bad_inputs_raise(setup):
    s, te = setup, setup["te"]
    args = [torch.tensor(s[k]) for k in ("wpos", "r6", "q")]
    with pytest.raises(ValueError, match="wrist_pos"):
        te.forward(args[0][:3], args[1], args[2], s["ci"])
    with pytest.raises(ValueError, match="contact_idx"):
        te.forward(*args, s["ci"] + 10_000)
    with pytest.raises(ValueError, match="dtype|float"):
        te.forward(args[0].float(), args[1], args[2], s["ci"])
    with pytest.raises(ValueError, match="grasp_obj"):
        TorchGraspEnergy(s["hand"], [s["mug"]], [1], s["cfg"])
    with pytest.raises(ValueError, match="dtype"):
        TorchGraspEnergy(s["hand"], [s["mug"]], [0], s["cfg"], dtype=torch.float16)


def test_coarse_grid_cull_is_exact(setup):
    """Hand samples culled by the coarse SDF grid (ObjectMesh.coarse_sdf) would have contributed nothing:
    the energy, its gradient and the max penetration are unchanged when the grid is disabled (every node
    set to -inf, so nothing is culled), at hand poses that touch and penetrate the mug."""
    s = setup
    hand, mug = s["hand"], s["mug"]
    rng = np.random.default_rng(3)
    n = 32
    R = random_rotations(n, rng)
    # palms 2-6 cm from the centre: fingers straddle the surface (inside, near and far samples)
    wpos = mug.center_of_mass + rng.normal(size=(n, 3)) * 0.04
    q = np.clip(hand.canonical_q + rng.normal(size=(n, hand.n_joints)) * 0.3, hand.lower, hand.upper)
    cfg = EnergyCfg(n_object_samples=64)
    out = []
    for disable in (False, True):
        ge = GraspEnergy(hand, [mug], np.zeros(n, int), cfg, device="cpu")
        if disable:
            ge.obj_struct.grid.fill_(-np.inf)
        ci = _draw_contacts(ge.pools, n, np.random.default_rng(0))
        wi = _wp_inputs(wpos, matrix_to_rot6d(R), q, ci)
        ge.value_and_grad(*wi)
        out.append((ge.terms.numpy().copy(), ge.max_penetration(), wi[0].grad.numpy().copy(), wi[2].grad.numpy().copy()))
    pen = TERM_NAMES.index("pen")
    assert (out[1][0][:, pen] > 1e-3).sum() >= 4  # the poses really penetrate
    for a, b in zip(out[0], out[1]):
        np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-7)


def test_forward_contacts_equals_full_forward(setup):
    """A contact-resampling proposal re-evaluates only the contact terms; it must equal a full forward
    pass with the new contacts at the same configuration (terms and total)."""
    s = setup
    ge = s["ge"]
    wi = _wp_inputs(s["wpos"], s["r6"], s["q"], s["ci"])
    ge.value_and_grad(*wi)
    ci2 = _draw_contacts(ge.pools, B, np.random.default_rng(11))
    assert (ci2 != s["ci"]).any()
    idx2 = wp.array(ci2.astype(np.int32), dtype=int)
    e_fast = ge.forward_contacts(idx2).numpy().copy()
    t_fast = ge.terms.numpy().copy()
    e_full = ge.forward(wi[0], wi[1], wi[2], idx2).numpy().copy()
    np.testing.assert_allclose(ge.terms.numpy(), t_fast, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(e_full, e_fast, rtol=1e-6, atol=1e-6)
    assert not np.allclose(e_fast, s["warp"]["energy"])  # the new contacts really change the energy
