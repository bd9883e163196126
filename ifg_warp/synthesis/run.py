"""``optimize`` / ``optimize_batch``: initial placement, optimisation, dense refinement and final checks of one
device batch, split by contact scheme."""
from __future__ import annotations

import numpy as np
import time

import warp as wp

from ..enums import ContactScheme
from ..hand import GraspSet, load_hand
from ..hand.rotations import rot6d_to_matrix
from ..runtime import resolve_device
from ..runtime.args import check_cfg, check_int, check_seed
from .config import OptimizeCfg
from .energy import GraspEnergy
from .optimizer import GraspOptimizer, least_colliding, nearest_contacts
from .result import GraspResult
from .schemes import contact_scheme, region_extent
from .object_set import check_region_faces
from .obstacles import check_obstacles
from .seeding import initial_grasps
from .validity import final_metrics, pregrasp_openings, refine_dense


# --------------------------------------------------------------------------------- input checking
#: most grasps one call optimises (all meshes together)
MAX_GRASPS = 2**20


def check_optimize_args(n_grasps, seed, cfg, meshes, cfg_name: str = "cfg") -> tuple[OptimizeCfg, list[int], int]:
    """The argument checks of :func:`optimize_batch` that need no mesh; returns ``(cfg, counts, seed)``.

    Refuses (``ValueError`` naming the argument): ``meshes`` that is not a non-empty list; ``n_grasps`` that is
    not an integer >= 1 (or a list of them, one per mesh) or totals more than ``MAX_GRASPS``; ``seed`` outside
    [0, ``MAX_SEED``]; ``cfg`` that is not an :class:`OptimizeCfg` or fails its checks.
    """
    cfg = check_cfg(cfg, OptimizeCfg, cfg_name)
    cfg.validate()
    if isinstance(meshes, (str, bytes)) or not isinstance(meshes, (list, tuple)):
        raise ValueError(f"meshes must be a list of meshes (ObjectMesh, trimesh.Trimesh or paths), got "
                         f"{type(meshes).__name__}; use optimize() for one mesh")
    if not meshes:
        raise ValueError("optimize_batch needs at least one mesh")
    if isinstance(n_grasps, (list, tuple, np.ndarray)):
        if len(n_grasps) != len(meshes):
            raise ValueError(f"n_grasps has {len(n_grasps)} counts for {len(meshes)} meshes")
        counts = [check_int(c, f"n_grasps[{k}]", minimum=1) for k, c in enumerate(n_grasps)]
    else:
        counts = [check_int(n_grasps, "n_grasps", minimum=1)] * len(meshes)
    if sum(counts) > MAX_GRASPS:
        raise ValueError(f"n_grasps asks for {sum(counts)} grasps in one call; at most {MAX_GRASPS} (split the work)")
    return cfg, counts, check_seed(seed)


def _as_object(mesh):
    from ..objects import ObjectMesh, load_object

    return mesh if isinstance(mesh, ObjectMesh) else load_object(mesh)



def check_init(init, n_meshes: int, hand) -> list:
    """The starting grasps of :func:`optimize_batch`: ``init`` (None, one :class:`GraspSet`, or a list with one
    GraspSet or None per mesh) as a list of ``n_meshes`` entries, each GraspSet with ``hand``'s joints in its order.

    Refuses (``ValueError`` naming the problem): a list of the wrong length, an entry that is not a GraspSet, a set of
    another hand or other joints, an empty set, non-finite poses or joints (the set's own checks).
    """
    if init is None:
        return [None] * n_meshes
    if isinstance(init, GraspSet):
        init = [init]
    if not isinstance(init, (list, tuple)):
        raise ValueError(f"init must be a GraspSet or a list with one GraspSet (or None) per mesh, got "
                         f"{type(init).__name__}")
    if len(init) != n_meshes:
        raise ValueError(f"init has {len(init)} entries for {n_meshes} meshes")
    out = []
    for k, g in enumerate(init):
        if g is None:
            out.append(None)
            continue
        if not isinstance(g, GraspSet):
            raise ValueError(f"init[{k}] must be a GraspSet or None, got {type(g).__name__}")
        g.validate()
        if len(g) == 0:
            raise ValueError(f"init[{k}] holds no grasp")
        if sorted(g.joint_names) != sorted(hand.joint_names):
            raise ValueError(f"init[{k}] has the joints {list(g.joint_names)}; the hand {hand.name!r} has "
                             f"{list(hand.joint_names)}")
        out.append(g.reorder_joints(list(hand.joint_names)))
    return out


def optimize(mesh, region_faces=None, *, hand="leap", n_grasps: int | None = None, cfg: OptimizeCfg | None = None,
             device=None, seed: int = 0, init: GraspSet | None = None) -> GraspResult:
    """Synthesise ``n_grasps`` grasps of ``hand`` on ``mesh``, seeded on the region ``region_faces``.

    Args:
        mesh: ObjectMesh, trimesh.Trimesh or a mesh path (validated by :func:`ifg_warp.load_object`).
        region_faces: face indices (or a boolean face mask) of the useful region; None = whole object.
        hand: built-in hand name, config path or HandModel.
        n_grasps: batch size B, an integer in [1, ``MAX_GRASPS``]; default 64, or ``len(init)``.
        cfg: OptimizeCfg (method, iterations, energy weights, init noise, validity thresholds); None: the defaults.
        device: Warp device ("cpu", "cuda:0"; default cpu or $IFG_WARP_DEVICE).
        seed: RNG seed, an integer in [0, ``MAX_SEED``]; the same seed gives the same grasps on the same device.
        init: starting grasps (a :class:`GraspSet` of ``hand`` in the object frame, e.g. a learned sampler's) instead
            of the seeding on the region's hull: the optimiser starts from each grasp's wrist pose and grasp joints
            (clipped to the joint limits) and runs ``cfg.n_iters`` steps (0: only the final checks and energies).

    Every argument is checked before any work (:func:`check_optimize_args`, :func:`check_region_faces`, the hand,
    the device, :func:`ifg_warp.load_object`); a refusal is a ``ValueError`` naming the argument.
    """
    if init is not None and not isinstance(init, GraspSet):
        raise ValueError(f"init must be a GraspSet of starting grasps (GraspSet.from_npz reads a file), got "
                         f"{type(init).__name__}")
    return optimize_batch([mesh], [region_faces], hand=hand, n_grasps=n_grasps, cfg=cfg, device=device, seed=seed,
                          init=None if init is None else [init])[0]


def optimize_batch(meshes, region_faces=None, *, hand="leap", n_grasps: int | list | None = None,
                   cfg: OptimizeCfg | None = None, device=None, seed: int = 0, init=None, obstacles=None,
                   _extents=None) -> list[GraspResult]:
    """Several objects (or prompts/scales of one object) in ONE device batch: every kernel launch covers
    all of them (grasp b acts on object ``grasp_obj[b]``), which is how the dataset engine fills a GPU.

    Args:
        meshes: list of ObjectMesh / trimesh / paths (the same object may repeat with other regions).
        region_faces: list (one per mesh) of face indices or None; None = whole objects.
        n_grasps: grasps per mesh (int, or a list with one count per mesh); default 64, or the size of the mesh's
            ``init`` set.
        init: None, or a list with one entry per mesh: a :class:`GraspSet` of starting grasps (see :func:`optimize`)
            or None (seeded on the region's hull).
        obstacles: None, or a list with one :class:`~ifg_warp.synthesis.Obstacles` (or None) per mesh: meshes and a
            table plane around that object, in its frame (a scene's neighbours and table). They are penetration terms
            of that object's grasps only (E_scene, E_table, weights ``w_scene`` / ``w_table``), the seeding drops hull
            points they bury or block (``InitCfg.obstacle_clearance``), the dense refinement sees them, and the final
            check measures the hand's depth in them (``GraspResult.scene_penetration``, within
            ``validity.max_penetration`` for a valid grasp; the pregrasp opening too).
    Returns one :class:`GraspResult` per mesh, in order (same seed -> same grasps).
    """
    h = load_hand(hand)  # before any work: an unknown hand name is refused with the list of built-in hands
    if isinstance(meshes, (list, tuple)):
        inits = check_init(init, len(meshes), h)
        if n_grasps is None:
            n_grasps = [64 if g is None else len(g) for g in inits]
        counts_given = n_grasps if isinstance(n_grasps, (list, tuple, np.ndarray)) else [n_grasps] * len(meshes)
        for k, (g, c) in enumerate(zip(inits, counts_given)):
            if g is not None and c != len(g):
                raise ValueError(f"n_grasps[{k}] = {c} but init[{k}] holds {len(g)} grasps; leave n_grasps out "
                                 f"to optimise every starting grasp")
    cfg, counts, seed = check_optimize_args(64 if n_grasps is None else n_grasps, seed, cfg, meshes)
    obs = check_obstacles(obstacles, len(meshes))
    if not any(o is not None for o in obs):
        obs = None
    dev = resolve_device(device)
    objs = [_as_object(m) for m in meshes]
    if region_faces is None:
        region_faces = [None] * len(objs)
    if not isinstance(region_faces, (list, tuple)):
        raise ValueError(f"region_faces must be a list with one entry (face indices or None) per mesh, got "
                         f"{type(region_faces).__name__}")
    if len(region_faces) != len(objs):
        raise ValueError(f"region_faces has {len(region_faces)} entries for {len(objs)} meshes")
    t0 = time.perf_counter()
    rfs = [check_region_faces(rf, len(o.trimesh.faces)) for o, rf in zip(objs, region_faces)]
    # region lengths (the small-part trigger, kept in the metadata); ``_extents``: measured by the caller (_optimize_split)
    extents = _extents if _extents is not None else [None if rf is None else region_extent(o, rf) for o, rf in zip(objs, rfs)]
    if cfg.energy.small_part_extent > 0:  # regions shorter than the finger row: the small-part contact scheme
        schemes = [contact_scheme(cfg.energy, e) for e in extents]
        if any(sc != ContactScheme.DEFAULT for sc in schemes):
            return _optimize_split(objs, rfs, extents, schemes, hand, counts, cfg, device, seed, inits, obs)
    grasp_obj = np.concatenate([np.full(c, k, np.int32) for k, c in enumerate(counts)])
    B = len(grasp_obj)
    E = GraspEnergy(h, objs, grasp_obj, cfg.energy, region_faces=rfs, obstacles=obs, device=dev, seed=seed)
    K = int(cfg.init.n_candidates)
    starts = [initial_grasps(h, o, rf, c, cfg.init, seed=seed + 1000 * k, candidates=K,
                             obstacles=None if obs is None else obs[k]) if g is None
              else starting_candidates(h, g, K) for k, (o, rf, c, g) in enumerate(zip(objs, rfs, counts, inits))]
    # (K, B, ...): candidate set k of every grasp, grasps in batch order
    wpos, R, q = (np.concatenate([it[i].reshape(K, c, *it[i].shape[1:]) for it, c in zip(starts, counts)], axis=1)
                  for i in range(3))
    rng = np.random.default_rng(seed + 1)
    p = E.pools
    idx = p.pool[p.start[None, :] + (rng.random((B, p.n)) * p.count[None, :]).astype(np.int64)]
    opt = GraspOptimizer(E, cfg, seed=seed)
    if K > 1:  # keep each grasp's least-colliding candidate (InitCfg.n_candidates)
        wpos, R, q = least_colliding(opt, wpos, R, q, idx)
    else:
        wpos, R, q = wpos[0], R[0], q[0]
    given = np.concatenate([np.full(c, g is not None) for g, c in zip(inits, counts)])
    if given.any():  # starting grasps come without contacts: each slot's candidate nearest the surface
        idx = np.where(given[:, None], nearest_contacts(opt, wpos, R, q), idx)
    opt.set_state(wpos, R, q, idx)
    t1 = time.perf_counter()
    history = opt.run(cfg.n_iters, progress=cfg.progress)
    Ev = merged_pen = None
    if cfg.refine_iters > 0:
        select = None
        if cfg.refine_keep_better or cfg.refine_min_penetration > 0:
            # dense check of the unrefined states; its energy (same samples) serves every later check
            pre = final_metrics(h, objs, grasp_obj, rfs, cfg, opt, E, dev, seed, obstacles=obs)
            Ev = pre["Ev"]
            if cfg.refine_min_penetration > 0:
                select = ~pre["valid"] | (pre["max_pen"] > cfg.refine_min_penetration)
        if cfg.refine_keep_better:
            x0, idx0 = opt.best_x.numpy().copy(), opt.best_idx.numpy().copy()
        refine_dense(h, objs, grasp_obj, rfs, cfg, opt, dev, seed, select, obstacles=obs)
        if cfg.refine_keep_better:  # per grasp: the refined state only where it is better (see OptimizeCfg)
            post = final_metrics(h, objs, grasp_obj, rfs, cfg, opt, E, dev, seed, Ev=Ev, obstacles=obs)
            take = (post["valid"] & ~pre["valid"]) | ((post["valid"] == pre["valid"]) & (post["max_pen"] < pre["max_pen"]))
            opt.best_x.assign(np.where(take[:, None], opt.best_x.numpy(), x0))
            opt.best_idx.assign(np.where(take[:, None], opt.best_idx.numpy(), idx0))
            merged_pen = np.where(take, post["max_pen"], pre["max_pen"])
    wp.synchronize_device(dev)
    t2 = time.perf_counter()
    # final evaluation at the best state of every grasp
    x = opt.best_x.numpy().copy()
    m = final_metrics(h, objs, grasp_obj, rfs, cfg, opt, E, dev, seed, Ev=Ev, max_pen=merged_pen, obstacles=obs)
    energy, terms, cpos, cdist, cnrm, max_pen, Ev, valid = (m[k] for k in ("energy", "terms", "cpos", "cdist", "cnrm",
                                                                             "max_pen", "Ev", "valid"))
    scene_pen = m["scene_pen"]
    idx = opt.best_idx.numpy().copy()
    wrist_pos, rot6, qf = x[:, :3].astype(np.float64), x[:, 3:9].astype(np.float64), x[:, 9:].astype(np.float64)
    Rf = rot6d_to_matrix(rot6)
    qf = np.clip(qf, h.lower, h.upper)
    opening = pregrasp_openings(h, Ev, opt, qf, opt.best_idx, cfg)
    vc = cfg.validity
    results = []
    for k, (obj, rf) in enumerate(zip(objs, rfs)):
        sel = np.where(grasp_obj == k)[0]
        # which contacts lie on the region: closest face of each contact point
        if rf is None:
            on_region = np.ones(cdist[sel].shape, bool)
        else:
            res = obj.sdf(cpos[sel].reshape(-1, 3), device=dev, max_dist=max(1.0, obj.size))
            on_region = np.isin(res.face, rf).reshape(cdist[sel].shape)
        qk = qf[sel]
        grasps = GraspSet(hand=h.name, joint_names=list(h.joint_names), wrist_pos=wrist_pos[sel], wrist_rot=Rf[sel],
                          grasp_q=qk, pregrasp_q=h.open_q(qk, opening[sel]), squeeze_q=h.squeeze_q(qk, cfg.squeeze),
                          meta={"object": obj.name, "seed": int(seed), "method": cfg.method.value, "n_iters": int(cfg.n_iters),
                                "region": "whole" if rf is None else f"{len(rf)} faces", "device": str(dev),
                                "batch_index": int(k), "batch_objects": len(objs), "contact_scheme": ContactScheme.DEFAULT.value,
                                "region_extent_m": None if extents[k] is None else float(extents[k])})
        results.append(GraspResult(
            grasps=grasps, energy=energy[sel], terms={n: v[sel] for n, v in terms.items()}, contact_points=cpos[sel],
            contact_normals=cnrm[sel], contact_distance=cdist[sel], contact_on_region=on_region,
            max_penetration=max_pen[sel], valid=valid[sel], validity=vc, region_faces=rf,
            timings={"init": t1 - t0, "optimize": t2 - t1, "finalize": time.perf_counter() - t2},
            history=history, contact_idx=idx[sel],
            scene_penetration=None if obs is None or obs[k] is None else scene_pen[sel]))
    return results



def starting_candidates(hand, grasps: GraspSet, k: int):
    """``grasps`` (joints in ``hand``'s order) as ``k`` identical candidate sets of ``(wrist_pos, wrist_rot, q)``,
    flattened candidate-major like :func:`~ifg_warp.synthesis.seeding.initial_grasps`; joints clipped to the
    limits."""
    q = np.clip(np.asarray(grasps.grasp_q, np.float64), hand.lower, hand.upper)
    return (np.tile(np.asarray(grasps.wrist_pos, np.float64), (k, 1)),
            np.tile(np.asarray(grasps.wrist_rot, np.float64), (k, 1, 1)), np.tile(q, (k, 1)))


def _optimize_split(objs, rfs, extents, schemes, hand, counts, cfg: OptimizeCfg, device, seed,
                    inits, obs=None) -> list[GraspResult]:
    """``optimize_batch`` with one device batch per contact scheme (contact pools and weights are per batch):
    ``cfg.energy.small_part_scheme(extent)`` and ``small_part_iters_scale`` x the steps for the small-part objects,
    ``cfg.energy`` for the others; results in input order (``meta["batch_index"]`` / ``["batch_objects"]`` then refer
    to the scheme's batch)."""
    import dataclasses

    out = [None] * len(objs)
    for scheme in ContactScheme:
        ks = [k for k, s in enumerate(schemes) if s == scheme]
        if not ks:
            continue
        if scheme == ContactScheme.DEFAULT:
            sub_cfg = dataclasses.replace(cfg, energy=dataclasses.replace(cfg.energy, small_part_extent=0.0))
        else:  # the scheme's cfg depends on the extent only via the palm
            sub_cfg = dataclasses.replace(cfg, energy=cfg.energy.small_part_scheme(extents[ks[0]]),
                                          n_iters=int(round(cfg.n_iters * cfg.small_part_iters_scale)))
        sub = optimize_batch([objs[k] for k in ks], [rfs[k] for k in ks], hand=hand, n_grasps=[counts[k] for k in ks],
                             cfg=sub_cfg, device=device, seed=seed, init=[inits[k] for k in ks],
                             obstacles=None if obs is None else [obs[k] for k in ks],
                             _extents=[extents[k] for k in ks])
        for k, r in zip(ks, sub):
            r.grasps.meta["contact_scheme"] = scheme.value
            out[k] = r
    return out
