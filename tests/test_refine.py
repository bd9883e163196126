"""Starting the optimiser from given grasps (``optimize(..., init=)``) and the sampler's refinement and ranking
(:func:`ifg_warp.sampler.refine_grasps`), on the hammer's handle (CPU, small batches)."""

import dataclasses

import numpy as np
import pytest

from ifg_warp import builtin_object, load_object
from ifg_warp.hand import load_hand
from ifg_warp.hand.rotations import rot6d_to_matrix, matrix_to_rot6d
from ifg_warp.sampler import refine_grasps
from ifg_warp.synthesis import OptimizeCfg, optimize, optimize_batch

SCORE = OptimizeCfg(n_iters=0, refine_iters=0)


@pytest.fixture(scope="module")
def hammer():
    obj = load_object(builtin_object("hammer"), name="hammer")
    rf = np.where(obj.face_mask("handle"))[0]
    res = optimize(obj, rf, n_grasps=12, cfg=OptimizeCfg(n_iters=150), seed=0)
    return obj, rf, res


def shaken(grasps, seed, shift=0.006, turn=0.08, dq=0.15):
    """The grasps with their wrists moved by ``shift`` [m] and turned by up to ``turn`` [rad], joints by ``dq``."""
    rng = np.random.default_rng(seed)
    g = grasps.subset(np.arange(len(grasps)))
    g.wrist_pos = g.wrist_pos + rng.normal(0, shift, g.wrist_pos.shape)
    g.wrist_rot = rot6d_to_matrix(matrix_to_rot6d(g.wrist_rot) + rng.normal(0, turn, (len(g), 6)))
    h = load_hand("leap")
    g.grasp_q = np.clip(g.grasp_q + rng.normal(0, dq, g.grasp_q.shape), h.lower, h.upper)
    return g


def test_scoring_given_grasps_reproduces_their_checks(hammer):
    """n_iters = 0 from the optimiser's own grasps: the same poses and joints, penetration and validity."""
    obj, rf, res = hammer
    again = optimize(obj, rf, cfg=SCORE, init=res.grasps, seed=0)
    assert len(again) == len(res)
    np.testing.assert_allclose(again.grasps.wrist_pos, res.grasps.wrist_pos, atol=1e-6)
    np.testing.assert_allclose(again.grasps.wrist_rot, res.grasps.wrist_rot, atol=1e-5)
    np.testing.assert_allclose(again.grasps.grasp_q, res.grasps.grasp_q, atol=1e-6)
    np.testing.assert_allclose(again.max_penetration, res.max_penetration, atol=2e-5)
    # the contacts: per slot the candidate nearest the surface, no farther than the optimiser's own selection
    near, own = np.abs(again.contact_distance).mean(1), np.abs(res.contact_distance).mean(1)
    assert np.all(near <= own + 1e-4), (near, own)
    assert (again.valid == res.valid).mean() >= 0.75 and again.valid.any()
    # the joints' order of the set does not matter: they are matched by name
    names = list(reversed(res.grasps.joint_names))
    rev = optimize(obj, rf, cfg=SCORE, init=res.grasps.reorder_joints(names), seed=0)
    np.testing.assert_allclose(rev.grasps.grasp_q, again.grasps.grasp_q, atol=1e-6)


def test_refinement_repairs_shaken_grasps_and_ranks_them(hammer):
    """Grasps shaken off the surface: a few steps lower the energy and the penetration of most of them, and the
    result comes valid first, by energy, each row traced to its input grasp."""
    obj, rf, res = hammer
    start = shaken(res.grasps, 1)
    raw = refine_grasps(start, obj, rf, steps=0, rank=False, seed=2)
    np.testing.assert_array_equal(raw.grasps.meta["refine"]["sampled_index"], np.arange(len(start)))
    ref = refine_grasps(start, obj, rf, steps=60, seed=2)
    back = np.argsort(ref.grasps.meta["refine"]["sampled_index"])  # the refined grasps in input order
    e_raw, e_ref = raw.energy, ref.energy[back]
    assert np.median(e_ref) < 0.7 * np.median(e_raw), (e_raw, e_ref)
    assert (e_ref < e_raw).mean() >= 0.75
    assert np.median(ref.max_penetration) < np.median(raw.max_penetration)
    assert ref.valid.sum() > raw.valid.sum()
    # ranked: valid first, each group by increasing energy
    v = ref.valid
    assert not np.any(~v[:-1] & v[1:])
    for grp in (ref.energy[v], ref.energy[~v]):
        assert np.all(np.diff(grp) >= 0)
    assert ref.grasps.meta["refine"]["n_valid"] == int(v.sum()) and ref.grasps.meta["refine"]["steps"] == 60
    # steps = 0, ranked: the input grasps, reordered
    ranked = refine_grasps(start, obj, rf, steps=0, seed=2)
    idx = np.asarray(ranked.grasps.meta["refine"]["sampled_index"])
    np.testing.assert_allclose(ranked.grasps.wrist_pos, start.wrist_pos[idx], atol=1e-6)


def test_refusals(hammer):
    obj, rf, res = hammer
    g = res.grasps
    with pytest.raises(ValueError, match="init\\[0\\] holds 12 grasps"):
        optimize(obj, rf, n_grasps=5, cfg=SCORE, init=g)
    with pytest.raises(ValueError, match="init must be a GraspSet"):
        optimize(obj, rf, cfg=SCORE, init="grasps.npz")
    other = dataclasses.replace(g.subset([0, 1]), joint_names=[f"j{k}" for k in range(16)])
    with pytest.raises(ValueError, match="has the joints"):
        optimize(obj, rf, cfg=SCORE, init=other)
    with pytest.raises(ValueError, match="init has 1 entries for 2 meshes"):
        optimize_batch([obj, obj], [rf, rf], cfg=SCORE, init=[g])
    with pytest.raises(ValueError, match="steps must be >= 0"):
        refine_grasps(g, obj, rf, steps=-1)
    # one mesh from given grasps, one seeded, in one batch
    a, b = optimize_batch([obj, obj], [rf, rf], cfg=SCORE, init=[g.subset([0, 1, 2]), None], n_grasps=[3, 4])
    assert len(a) == 3 and len(b) == 4
    np.testing.assert_allclose(a.grasps.wrist_pos, g.wrist_pos[:3], atol=1e-6)
