"""Sampled grasps refined by a few optimiser steps and ranked: :func:`refine_grasps`.

A learned sampler's grasps are close to the training grasps but not on the observed object's surface to the
millimetre: fingers a few mm inside or off the surface. ``refine_grasps`` starts the optimiser of
:func:`ifg_warp.optimize` from each sampled grasp (``init``) for ``steps`` Adam steps on the object's mesh, then its
final checks (dense penetration, validity, energy terms) and ranks the grasps: valid ones first, each group by
increasing energy. With ``steps = 0`` it only scores and ranks the samples. It needs the object's mesh; a grasp
sampled from a depth cloud alone can be ranked once a mesh of the object exists (a scan, a CAD model).
"""

from __future__ import annotations

import dataclasses

import numpy as np


def refine_grasps(grasps, mesh, region_faces=None, *, steps: int = 20, cfg=None, device=None, seed: int = 0,
                  rank: bool = True, obstacles=None):
    """``grasps`` (a :class:`~ifg_warp.hand.grasp_set.GraspSet` in the object frame) refined on ``mesh``; returns
    a :class:`~ifg_warp.synthesis.result.GraspResult` (best first when ``rank``).

    Args:
        grasps: the starting grasps (e.g. :func:`~ifg_warp.sampler.sample.sample_grasps`' output).
        mesh: the object (ObjectMesh, trimesh.Trimesh or a mesh path), in the grasps' frame [m].
        region_faces: the useful region's face indices (None: whole object): the region terms of the energy.
        steps: optimiser steps (>= 0), followed by ``cfg.refine_iters`` steps of the dense refinement; 0 = score
            only (neither). The small-part contact scheme scales them by ``OptimizeCfg.small_part_iters_scale``, as
            it scales ``n_iters``.
        cfg: :class:`~ifg_warp.synthesis.config.OptimizeCfg` of the energy, validity and dense refinement
            (default: the defaults); its ``n_iters`` is replaced by ``steps``.
        device: Warp device (default: cpu or $IFG_WARP_DEVICE).
        seed: seed of the contact proposals.
        rank: order the result valid first, then by energy; ``grasps.meta["refine"]["sampled_index"]`` maps each
            row back to its input grasp.
        obstacles: an :class:`~ifg_warp.synthesis.Obstacles` in the grasps' frame (a scene's neighbours and table,
            :func:`ifg_warp.scenes.scene_obstacles`): penetration terms of the energy and part of the validity.
    """
    from ..runtime.args import check_int
    from ..synthesis import OptimizeCfg, optimize_batch

    steps = check_int(steps, "steps", minimum=0)
    cfg = dataclasses.replace(cfg or OptimizeCfg(), n_iters=steps, progress=False)
    if steps == 0:  # score only: no dense refinement either
        cfg = dataclasses.replace(cfg, refine_iters=0)
    if not hasattr(grasps, "wrist_pos"):
        raise ValueError(f"grasps must be a GraspSet, got {type(grasps).__name__}")
    res = optimize_batch([mesh], [region_faces], hand=grasps.hand, cfg=cfg, device=device, seed=seed, init=[grasps],
                         obstacles=None if obstacles is None else [obstacles])[0]
    order = res.best_first() if rank else np.arange(len(res))
    res = res.subset(order)
    meta = res.grasps.meta
    if "sampler" in grasps.meta:
        meta["sampler"] = grasps.meta["sampler"]
    meta["refine"] = {"steps": int(steps), "ranked": bool(rank), "sampled_index": order.tolist(),
                      "n_valid": int(res.valid.sum())}
    return res
