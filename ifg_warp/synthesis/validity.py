"""Final checks of the grasp-synthesis stage: the dense penetration check, the dense refinement, the per-grasp
metrics and validity, and the pregrasp opening."""

from __future__ import annotations

import numpy as np
import dataclasses

import warp as wp

from ..enums import SampleMethod
from ..hand.rotations import rot6d_to_matrix
from .config import OptimizeCfg
from .energy import GraspEnergy
from .optimizer import GraspOptimizer


def dense_energy(hand, objs, grasp_obj, rfs, cfg: OptimizeCfg, spacing: float, n_samples: int, device, seed: int,
                  obstacles=None, **energy_overrides) -> GraspEnergy:
    """The optimiser's energy with dense penetration samples: hand-surface grid of ``spacing`` [m] and
    ``n_samples`` area-uniform object samples (no region bias), drawn with ``seed``; ``obstacles``: one
    :class:`~ifg_warp.synthesis.Obstacles` (or None) per object, as the optimiser's."""

    ecfg = dataclasses.replace(cfg.energy, hand_sample_spacing=spacing, n_object_samples=n_samples,
                               object_sample_method=SampleMethod.UNIFORM, region_sample_fraction=0.0, **energy_overrides)
    return GraspEnergy(hand, objs, grasp_obj, ecfg, region_faces=rfs, obstacles=obstacles, device=device, seed=seed)


def dense_penetration(hand, objs, grasp_obj, rfs, cfg: OptimizeCfg, opt: GraspOptimizer, device,
                       seed: int, obstacles=None) -> tuple[np.ndarray, GraspEnergy]:
    """(B,) deepest penetration [m] of the best states, with the dense samples of ``cfg.validity`` (hand-surface
    grid of ``check_hand_spacing``, ``check_object_samples`` area-uniform object samples): the same kernels as
    the optimiser's E_pen, another sample set. Also returns that dense energy (reused for the pregrasp), which
    with ``obstacles`` also measures the hand's depth in them (:meth:`GraspEnergy.max_scene_penetration`)."""
    vc = cfg.validity
    Ev = dense_energy(hand, objs, grasp_obj, rfs, cfg, vc.check_hand_spacing, vc.check_object_samples, device,
                       seed + 7, obstacles=obstacles, table=None)
    Ev.forward(opt.pos, opt.rot6, opt.q, opt.best_idx)  # opt.pos/rot6/q hold the unpacked best state
    return Ev.max_penetration(), Ev


def final_metrics(hand, objs, grasp_obj, rfs, cfg: OptimizeCfg, opt: GraspOptimizer, E: GraspEnergy, device, seed: int,
                   Ev: GraspEnergy | None = None, max_pen: np.ndarray | None = None, obstacles=None) -> dict:
    """Energy, terms, contacts, dense-check penetration and validity (``cfg.validity``) of every grasp's best state
    (``opt.best_x`` / ``opt.best_idx``); ``Ev``: the dense check energy of an earlier call, reused (same samples);
    ``max_pen``: the dense-check result when already known for these states (skips the check, unless the check
    also measures obstacles). With ``obstacles`` (one per object, as the optimiser's) the dense check also gives
    ``scene_pen``, the hand's deepest depth in the obstacles and below their tables [m], which must stay within
    ``validity.max_penetration`` as well (0 without obstacles)."""
    opt.evaluate(opt.best_x, opt.best_idx, False, opt.e_cur)  # also unpacks the best state into opt.pos/rot6/q
    energy = opt.e_cur.numpy().copy()
    terms = E.terms_numpy()
    cdist = E.contact_dist.numpy().copy()
    scene_pen = np.zeros(len(energy))
    if Ev is None:
        pen, Ev = dense_penetration(hand, objs, grasp_obj, rfs, cfg, opt, device, seed, obstacles=obstacles)
        max_pen = pen if max_pen is None else max_pen
        scene_pen = Ev.max_scene_penetration()
    elif max_pen is None or Ev.scene is not None or Ev.group_tables is not None:
        Ev.forward(opt.pos, opt.rot6, opt.q, opt.best_idx)
        max_pen = Ev.max_penetration() if max_pen is None else max_pen
        scene_pen = Ev.max_scene_penetration()
    vc = cfg.validity
    valid = ((max_pen <= vc.max_penetration) & (scene_pen <= vc.max_penetration)
             & (np.abs(cdist).mean(1) <= vc.max_contact_distance)
             & (terms["fc"] <= vc.max_fc) & (terms["spen"] <= vc.max_spen) & (terms["joints"] <= vc.max_joint_violation)
             & np.isfinite(energy))
    return dict(energy=energy, terms=terms, cpos=E.contact_pos.numpy().copy(), cdist=cdist,
                cnrm=E.obj_normal.numpy().copy(), max_pen=max_pen, scene_pen=scene_pen, Ev=Ev, valid=valid)


def refine_dense(hand, objs, grasp_obj, rfs, cfg: OptimizeCfg, opt: GraspOptimizer, device, seed: int,
                  select: np.ndarray | None = None, obstacles=None) -> None:
    """``cfg.refine_iters`` extra Adam steps from the best state of the grasps in ``select`` ((B,) bool; None = all)
    with dense penetration samples (``refine_hand_spacing``, ``refine_object_samples`` area-uniform, drawn with
    another seed than the final check's; ``obstacles`` as the optimiser's), contacts fixed, step sizes scaled by ``refine_lr_scale``; the selected
    grasps run as one smaller batch and their refined best states replace theirs in ``opt.best_x`` / ``opt.best_idx``."""

    sel = np.arange(len(grasp_obj)) if select is None else np.flatnonzero(select)
    if len(sel) == 0:
        return
    Er = dense_energy(hand, objs, np.asarray(grasp_obj)[sel], rfs, cfg, cfg.refine_hand_spacing,
                       cfg.refine_object_samples, device, seed + 11, obstacles=obstacles)
    f = float(cfg.refine_lr_scale)
    rcfg = dataclasses.replace(cfg, n_iters=cfg.refine_iters, resample_every=cfg.refine_iters + 1, refine_iters=0,
                               lr_pos=cfg.lr_pos * f, lr_rot=cfg.lr_rot * f, lr_joint=cfg.lr_joint * f, progress=False)
    ro = GraspOptimizer(Er, rcfg, seed=seed)
    xb, ib = opt.best_x.numpy(), opt.best_idx.numpy()
    ro.set_state(xb[sel, :3], rot6d_to_matrix(xb[sel, 3:9].astype(np.float64)), xb[sel, 9:], ib[sel])
    ro.run(cfg.refine_iters)
    if len(sel) == len(grasp_obj):
        wp.copy(opt.best_x, ro.best_x)
        wp.copy(opt.best_idx, ro.best_idx)
    else:
        xb[sel], ib[sel] = ro.best_x.numpy(), ro.best_idx.numpy()
        opt.best_x.assign(xb)
        opt.best_idx.assign(ib)


def pregrasp_openings(hand, E_dense: GraspEnergy, opt: GraspOptimizer, q: np.ndarray, idx, cfg: OptimizeCfg) -> np.ndarray:
    """(B,) opening angle per grasp: the largest of (1, 2/3, 1/3) x ``cfg.pregrasp_open`` whose opened hand
    passes the dense penetration check (``validity.max_penetration``; with obstacles in ``E_dense``, into them as
    well), else 0 (pregrasp = grasp)."""
    B = len(q)
    chosen = np.zeros(B)
    todo = np.ones(B, bool)
    if cfg.pregrasp_open <= 0:
        return chosen
    for f in (1.0, 2.0 / 3.0, 1.0 / 3.0):
        o = cfg.pregrasp_open * f
        opt.q.assign(hand.open_q(q, o).astype(np.float32))
        E_dense.forward(opt.pos, opt.rot6, opt.q, idx)
        tol = cfg.validity.max_penetration
        ok = todo & (E_dense.max_penetration() <= tol) & (E_dense.max_scene_penetration() <= tol)
        chosen[ok] = o
        todo &= ~ok
        if not todo.any():
            break
    return chosen

