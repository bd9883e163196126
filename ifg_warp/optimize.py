"""Grasp synthesis: region-seeded initialisation + energy minimisation on a Warp device.

``optimize(mesh, region_faces)`` is the IFG grasp-synthesis stage: hands are placed on the inflated
convex hull of the useful region (farthest-point sampling + noise), then the energy of
:mod:`ifg_warp.energy` is minimised. Two optimisers share the same kernels and buffers:

* ``"adam"`` (default): Adam on the packed parameters with contact resampling under a Metropolis test
  every ``resample_every`` steps; best-so-far state is kept per grasp.
* ``"anneal"``: the DexGraspNet schedule (RMSProp-scaled gradient proposals, every contact resampled
  with probability 0.5, Metropolis acceptance, s_k = 0.005*0.95^(k/50), T_k = 18*0.95^(k/30)) as the
  like-for-like baseline.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import warp as wp

from . import _wp
from .energy import TERM_NAMES, EnergyCfg, GraspEnergy
from .grasps import GraspSet
from .hand import HandModel, load_hand, matrix_to_rot6d, rot6d_to_matrix


@dataclass
class InitCfg:
    """Initial hand placement on the inflated convex hull of the region.

    Attributes:
        inflate: hull inflation along its outward normals [m].
        distance: (min, max) extra palm-to-hull gap, uniform [m].
        tilt_deg: maximum angle between the approach axis and the hull's inward normal [deg].
        roll: "auto": for elongated regions (principal-axis ratio >= ``elongation``) the fingers are
            rolled to wrap around the region's long axis (power grasp of a handle) within
            +-``roll_noise_deg``, otherwise uniform; "uniform"; or a (min, max) range in radians.
            ``elongation`` 1.2 (was 1.8) also wraps short parts (bottle neck 1.3, drill grip 1.75): CPU, B=32,
            drill grip contacts on the grip 26 -> 37 %, bottle neck 29 -> 34 % and valid 72 -> 78 %; the other
            built-in parts are above 1.8 and their whole hulls unchanged except the drill's.
        joint_noise: std of the joint noise as a fraction of each joint's range (truncated at 2 sigma).
        n_hull_samples: dense hull samples before farthest-point sampling.
        n_candidates: initial poses drawn per grasp (the same farthest-point hull samples shuffled over the
            grasps, each with its own noise); per grasp the one with the least collision energy at the start
            (E_pen: hand points in the object + object samples in the hand boxes, plus E_table / E_scene when set)
            is kept, ties to the first (1 = off: plain IFG seeding). With the fingers open in front of the palm, a
            palm on the region's hull often starts with fingers through the rest of the object (the mug's cup
            behind its handle, the drill housing above its grip), where the optimiser can stay stuck, thin walls
            especially. K=4, CPU, region rows, B=256: valid mug handle 21 -> 38 % (median penetration 1.75 -> 1.22
            mm), pan 75 -> 88, drill 75 -> 79, spray neck 68 -> 74 %, on-region share equal or higher; B=64, all 9
            objects: valid +5 to +22 points on 5, within -4 on the others; the mug at 1.4x scale: median
            penetration 6.0 -> 3.7 mm. Costs K-1 energy evaluations of the batch (no gradient) and host-side noise.
        approach_clearance: hull samples are kept only where the approach ray from the hull point outwards
            (points every 2 mm, thin walls included, up to ``inflate + approach_clearance`` [m]) stays outside the object. The hull of a
            part joined to a body (drill grip, bottle neck, mug handle) has faces *inside* the object where the
            part meets the rest; palms seeded there start buried in the body (median init penetration 28 mm on
            the drill grip). 0 = off; when fewer than ``n`` samples pass, the least-blocked ones fill up.
    """

    inflate: float = 0.01
    distance: tuple = (0.0, 0.02)
    tilt_deg: float = 20.0
    roll: object = "auto"
    elongation: float = 1.2
    roll_noise_deg: float = 25.0
    joint_noise: float = 0.08
    n_hull_samples: int = 4096
    approach_clearance: float = 0.02
    n_candidates: int = 4


def _approach_clearance(obj, p: np.ndarray, nrm: np.ndarray, length: float, step: float = 0.002) -> np.ndarray:
    """Smallest signed object distance [m] along the rays ``p + t * nrm``, t in (0, length] every ``step``."""
    t = np.arange(step, length + 1e-9, step)
    pts = (p[:, None, :] + t[None, :, None] * nrm[:, None, :]).reshape(-1, 3)
    d = obj.sdf(pts, max_dist=1.0).distance.reshape(len(p), len(t))
    return d.min(axis=1)


@dataclass
class ValidityCfg:
    """Thresholds that make a grasp *valid* (documented defaults; see README)."""

    max_penetration: float = 0.003  # [m] deepest hand/object interpenetration (dense check, see below)
    # The penetration of the result is measured with denser samples than the optimiser uses (its 1-1.5 cm hand
    # grid and 1-2k object samples miss box edges/corners between samples: up to 2-4x deeper found densely).
    check_hand_spacing: float = 0.004  # [m] hand-surface sample spacing of the final check
    check_object_samples: int = 16384  # area-uniform object samples of the final check
    max_contact_distance: float = 0.005  # [m] mean |signed distance| of the grasp's contacts
    max_fc: float = 0.6  # force-closure residual |sum n|^2 + |sum (x-c) x n / s|^2 (DexGraspNet logs < 0.3 for 4 contacts)
    max_spen: float = 0.002  # [m] summed self-penetration
    max_joint_violation: float = 0.01  # [rad] summed limit violation


@dataclass
class OptimizeCfg:
    """Grasp synthesis settings.

    Attributes:
        method: "adam" (default) or "anneal" (DexGraspNet baseline).
        n_iters: optimisation steps.
        lr_pos, lr_rot, lr_joint: Adam step sizes for translation [m], 6-D rotation, joints [rad].
        lr_final: the step sizes decay exponentially to ``lr * lr_final`` at the last step.
        joint_margin: Adam projects the joints onto [lower - margin, upper + margin] after every step
            (projected gradient) [rad]; 0 keeps them within the limits, so E_joints stays 0 and the
            returned joints need no clipping (0.05 let E_joints fail 15-30 % of grasps, CPU B=64).
        resample_every: steps between contact-resampling proposals (adam).
        resample_prob: probability that each contact slot is redrawn in a proposal.
        temperature: (T0, decay, period) Metropolis temperature schedule, T_k = T0 * decay^(k // period).
        anneal_step: (s0, decay, period) DexGraspNet step schedule (anneal).
        pregrasp_open: pregrasp = grasp opened by this angle along each joint's closing direction [rad]; per
            grasp the largest of (1, 2/3, 1/3, 0) x this opening whose dense penetration check passes
            ``validity.max_penetration`` is used (opening can swing fingers into the object, e.g. into a pan
            body under its handle, and a simulator then starts in collision).
        squeeze: squeeze = grasp closed by this angle [rad] (the fingers press when driven there).
        energy: EnergyCfg; init: InitCfg; validity: ValidityCfg.
        refine_iters: extra Adam steps after the optimisation with dense penetration samples (0 = off), on the
            grasps selected by ``refine_min_penetration``, keeping the better state (``refine_keep_better``).
            Default 20: CPU, B=256, dense-check median penetration mug handle 2.10 -> 1.75 mm (the < 2 mm target),
            pan 1.81 -> 1.00, drill 1.16 -> 0.84, spray neck 1.28 -> 0.93 mm, valid share within +-3 points, about
            the same time; B=64, all 9 objects: +2-30 % time in two runs (refining every grasp: +15-100 %).
        refine_keep_better: keep a grasp's refined state only where it is better than the unrefined one (valid
            where that was not, or equally valid with a smaller dense-check penetration): alone, the refinement
            turned some valid grasps invalid (it lifts contacts off the surface; CPU B=64 mug 17 -> 11 %, spoon
            58 -> 50 % valid). Costs one more dense check.
        refine_min_penetration: only grasps that are invalid or whose dense-check penetration exceeds this [m] are
            refined (they are gathered into a smaller batch); 0 refines every grasp. Valid grasps that are already
            shallow gain little from the refinement, and on parts where most grasps are valid this cuts its cost.
        refine_lr_scale: step-size factor of the refinement; refine_hand_spacing [m] / refine_object_samples:
            its sample density (drawn with another seed than the final check's samples).
        small_part_iters_scale: ``n_iters`` factor for the objects optimised with the small-part contact scheme
            (``EnergyCfg.small_part_extent``): its contacts are pulled to the region only (no E_dis), which takes
            longer to close in. 300 -> 500 steps (the default 5/3), CPU B=64: mug handle valid 31 -> 52 %, contact
            distance 3.7 -> 1.7 mm, 86 -> 91 % on the handle; bottle neck 75 -> 80 % valid, 84 -> 89 % on the neck;
            48 raw mug grasps simulated: Lift 40 -> 50 %. Those objects' optimisation takes 5/3 the time.
        progress: show a progress bar.
        cuda_graph: on CUDA devices, capture ``resample_every`` steps as a CUDA graph and replay it.
    """

    method: str = "adam"
    n_iters: int = 300
    lr_pos: float = 0.003
    lr_rot: float = 0.03
    lr_joint: float = 0.03
    lr_final: float = 0.05
    beta1: float = 0.9
    beta2: float = 0.99
    joint_margin: float = 0.0
    resample_every: int = 2
    resample_prob: float = 0.25
    temperature: tuple = (1.0, 0.8, 25)
    anneal_step: tuple = (0.005, 0.95, 50)
    anneal_temperature: tuple = (18.0, 0.95, 30)
    pregrasp_open: float = 0.3
    squeeze: float = 0.2
    energy: EnergyCfg = field(default_factory=EnergyCfg)
    init: InitCfg = field(default_factory=InitCfg)
    validity: ValidityCfg = field(default_factory=ValidityCfg)
    refine_iters: int = 20
    refine_keep_better: bool = True
    refine_min_penetration: float = 0.001
    refine_lr_scale: float = 0.3
    refine_hand_spacing: float = 0.005
    refine_object_samples: int = 8192
    small_part_iters_scale: float = 5.0 / 3.0
    progress: bool = False
    cuda_graph: bool = True

    def validate(self) -> None:
        if self.method not in ("adam", "anneal"):
            raise ValueError(f"OptimizeCfg.method must be 'adam' or 'anneal', got {self.method!r}")
        if int(self.n_iters) < 0:
            raise ValueError(f"OptimizeCfg.n_iters must be >= 0, got {self.n_iters}")
        if self.resample_every < 1:
            raise ValueError("OptimizeCfg.resample_every must be >= 1")
        if not (np.isfinite(self.small_part_iters_scale) and self.small_part_iters_scale > 0):
            raise ValueError(f"OptimizeCfg.small_part_iters_scale must be > 0, got {self.small_part_iters_scale}")
        if int(self.refine_iters) < 0 or not (self.refine_lr_scale > 0 and self.refine_hand_spacing > 0
                                                and int(self.refine_object_samples) >= 1
                                                and self.refine_min_penetration >= 0):
            raise ValueError("OptimizeCfg.refine_iters must be >= 0, refine_lr_scale and refine_hand_spacing > 0, "
                             "refine_object_samples >= 1, refine_min_penetration >= 0")
        k = self.init.n_candidates
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 1:
            raise ValueError(f"InitCfg.n_candidates must be an integer >= 1, got {self.init.n_candidates!r}")
        if not (self.validity.check_hand_spacing > 0 and int(self.validity.check_object_samples) >= 1):
            raise ValueError("ValidityCfg.check_hand_spacing must be > 0 and check_object_samples >= 1")
        self.energy.validate()


@dataclass
class GraspResult:
    """Optimised grasps (B of them) with everything needed downstream.

    Attributes:
        grasps: :class:`GraspSet` (wrist pose in the object frame, grasp/pregrasp/squeeze joints + names).
        energy: (B,) total energy; terms: {name: (B,)} weighted-free per-term energies.
        contact_points, contact_normals: (B, n, 3) contact positions on the hand and the object's outward
            normals at their closest points (object frame).
        contact_distance: (B, n) signed distances of the contacts [m].
        contact_on_region: (B, n) whether the closest object face of each contact is in ``region_faces``.
        max_penetration: (B,) deepest interpenetration [m], measured with the dense samples of ``validity``
            (``check_hand_spacing``, ``check_object_samples``), not the optimiser's sparser ones.
        valid: (B,) bool against ``validity`` thresholds; validity: the thresholds used.
        region_faces: the region used (None = whole object).
        timings: seconds spent in init / optimisation / evaluation; history: (n_iters//10+1,) mean energy.
    """

    grasps: GraspSet
    energy: np.ndarray
    terms: dict
    contact_points: np.ndarray
    contact_normals: np.ndarray
    contact_distance: np.ndarray
    contact_on_region: np.ndarray
    max_penetration: np.ndarray
    valid: np.ndarray
    validity: ValidityCfg
    region_faces: np.ndarray | None
    timings: dict
    history: np.ndarray
    contact_idx: np.ndarray

    def __len__(self) -> int:
        return len(self.energy)

    def summary(self) -> dict:
        v = self.valid
        on = self.contact_on_region[v].mean() if v.any() else float("nan")
        return {
            "n_grasps": int(len(v)), "n_valid": int(v.sum()),
            "median_max_penetration_mm": float(np.median(self.max_penetration) * 1e3),
            "median_contact_distance_mm": float(np.median(np.abs(self.contact_distance)) * 1e3),
            "valid_contacts_on_region": float(on),
            "median_fc": float(np.median(self.terms["fc"])),
            "seconds": dict(self.timings),
        }


# --------------------------------------------------------------------------------- input checking
def check_region_faces(region_faces, n_faces: int) -> np.ndarray | None:
    """Validate ``region_faces`` (None, or a 1-D integer array of distinct face indices)."""
    if region_faces is None:
        return None
    arr = np.asarray(region_faces)
    if arr.dtype == bool:
        if arr.shape != (n_faces,):
            raise ValueError(f"region_faces as a boolean mask must have shape ({n_faces},), got {arr.shape}")
        arr = np.where(arr)[0]
    if arr.ndim != 1:
        raise ValueError(f"region_faces must be a 1-D array of face indices, got shape {arr.shape}")
    if arr.size == 0:
        raise ValueError("region_faces is empty: pass None to use the whole object, or at least one face index")
    if not np.issubdtype(arr.dtype, np.integer):
        if np.issubdtype(arr.dtype, np.floating) and np.all(np.isfinite(arr)) and np.all(arr == np.round(arr)):
            raise ValueError(f"region_faces must be integer face indices, got dtype {arr.dtype} (cast with .astype(int))")
        raise ValueError(f"region_faces must be integer face indices, got dtype {arr.dtype}")
    if arr.min() < 0 or arr.max() >= n_faces:
        bad = arr[(arr < 0) | (arr >= n_faces)][:5]
        raise ValueError(f"region_faces contains indices out of range [0, {n_faces}): {bad.tolist()}")
    if len(np.unique(arr)) != len(arr):
        raise ValueError("region_faces contains duplicate face indices (use np.unique)")
    return arr.astype(np.int64)


def _as_object(mesh):
    from .objects import ObjectMesh, load_object

    return mesh if isinstance(mesh, ObjectMesh) else load_object(mesh)


# --------------------------------------------------------------------------------- initialisation
def _random_rotations_about(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    axis = axis / np.linalg.norm(axis, axis=-1, keepdims=True)
    K = np.zeros(axis.shape[:-1] + (3, 3))
    K[..., 0, 1], K[..., 0, 2], K[..., 1, 2] = -axis[..., 2], axis[..., 1], -axis[..., 0]
    K = K - np.swapaxes(K, -1, -2)
    s, c = np.sin(angle)[..., None, None], np.cos(angle)[..., None, None]
    return np.eye(3) + s * K + (1 - c) * (K @ K)


def initial_grasps(hand: HandModel, obj, region_faces, n: int, cfg: InitCfg, seed: int = 0, candidates: int = 1):
    """Wrist poses (n,3), (n,3,3) and joints (n,J) on the inflated convex hull of the region's faces.

    With ``candidates`` = K > 1: K sets stacked set after set, (K*n, ...), the first one the K = 1 result; the
    others place the hands on the same farthest-point hull samples, shuffled over the grasps, with other noise."""
    import trimesh

    from .objects import farthest_point_sampling

    rng = np.random.default_rng(seed)
    tm = obj.trimesh
    faces = np.arange(len(tm.faces)) if region_faces is None else np.asarray(region_faces)
    pts = tm.vertices[np.unique(tm.faces[faces].reshape(-1))]
    try:
        hull = trimesh.convex.convex_hull(pts)
        if hull.volume < 1e-12:
            raise ValueError
    except Exception:  # flat or tiny region: hull of the region grown by 3 mm in every direction
        jitter = (rng.normal(size=(64, 3)) * 0.003)[None]
        hull = trimesh.convex.convex_hull((pts[:, None, :] + jitter).reshape(-1, 3))
    dense, fid = trimesh.sample.sample_surface(hull, cfg.n_hull_samples, seed=rng)
    dense = np.asarray(dense)
    dnrm = np.asarray(hull.face_normals)[fid]
    if cfg.approach_clearance > 0:  # drop hull points whose approach is blocked by the object (see InitCfg)
        clear = _approach_clearance(obj, dense, dnrm, cfg.inflate + cfg.approach_clearance)
        keep = clear > 0.0
        if keep.sum() < n:
            keep = np.zeros(len(dense), bool)
            keep[np.argsort(-clear)[: min(len(dense), max(n, 1))]] = True
        dense, dnrm = dense[keep], dnrm[keep]
    sel = farthest_point_sampling(dense, n, start=int(rng.integers(len(dense))))
    if len(sel) < n:  # more grasps than samples: reuse with replacement
        sel = np.concatenate([sel, rng.choice(sel, n - len(sel))])
    sets = [_place_on_hull(hand, pts, dense[sel], dnrm[sel], cfg, rng)]
    for k in range(1, int(candidates)):
        # the other candidate sets: the same farthest-point samples in another order, other noise (one FPS only:
        # the host-side FPS is the costly part of the initialisation at GPU batch sizes)
        rk = np.random.default_rng([int(seed), k])
        perm = rk.permutation(n)
        sets.append(_place_on_hull(hand, pts, dense[sel[perm]], dnrm[sel[perm]], cfg, rk))
    return tuple(np.concatenate([st[i] for st in sets]) for i in range(3))


def _place_on_hull(hand: HandModel, pts: np.ndarray, p: np.ndarray, nrm: np.ndarray, cfg: InitCfg, rng):
    """Hand poses facing the hull points ``p`` (outward normals ``nrm``) of the region points ``pts``."""
    n = len(p)
    # tilt the inward direction within a cone
    tilt = np.radians(cfg.tilt_deg) * np.sqrt(rng.uniform(size=n))
    perp = np.cross(nrm, rng.normal(size=(n, 3)))
    perp /= np.linalg.norm(perp, axis=1, keepdims=True) + 1e-12
    inward = np.einsum("bij,bj->bi", _random_rotations_about(perp, tilt), -nrm)
    # rotation taking the palm approach axis onto `inward`, then a roll about it
    a = hand.approach_axis / np.linalg.norm(hand.approach_axis)
    v = np.cross(a[None], inward)
    s = np.linalg.norm(v, axis=1)
    c = inward @ a
    ang = np.arctan2(s, c)
    axis = np.where(s[:, None] > 1e-8, v / np.maximum(s[:, None], 1e-12), np.cross(a, [1.0, 0, 0]) + np.cross(a, [0, 1.0, 0]))
    R_align = _random_rotations_about(axis, ang)
    if cfg.roll in ("uniform", "auto"):
        roll = rng.uniform(0, 2 * np.pi, n)
    else:
        roll = rng.uniform(cfg.roll[0], cfg.roll[1], n)
    R = _random_rotations_about(inward, roll) @ R_align
    if cfg.roll == "auto":
        c = pts - pts.mean(0)
        w, V = np.linalg.eigh(c.T @ c / max(len(c), 1))
        if w[-1] > (cfg.elongation ** 2) * max(w[-2], 1e-12):
            u = V[:, -1]
            # wanted finger direction: perpendicular to the long axis and to the approach direction
            f = np.cross(inward, u)
            ok = np.linalg.norm(f, axis=1) > 1e-6
            f[ok] /= np.linalg.norm(f[ok], axis=1, keepdims=True)
            f *= np.where(rng.uniform(size=n) < 0.5, -1.0, 1.0)[:, None]
            cur = np.einsum("bij,j->bi", R, hand.finger_axis / np.linalg.norm(hand.finger_axis))
            # signed angle about `inward` from cur to f, plus noise
            ang = np.arctan2(np.einsum("bi,bi->b", inward, np.cross(cur, f)), np.einsum("bi,bi->b", cur, f))
            ang += np.radians(cfg.roll_noise_deg) * rng.uniform(-1, 1, n)
            ang[~ok] = 0.0
            R = _random_rotations_about(inward, ang) @ R
    gap = cfg.inflate + rng.uniform(cfg.distance[0], cfg.distance[1], n)
    palm_world = p - inward * gap[:, None]
    wrist_pos = palm_world - np.einsum("bij,j->bi", R, hand.palm_center)
    rngq = hand.upper - hand.lower
    noise = np.clip(rng.normal(size=(n, hand.n_joints)), -2, 2) * cfg.joint_noise * rngq
    q = np.clip(hand.canonical_q + noise, hand.lower, hand.upper)
    return wrist_pos, R, q


# --------------------------------------------------------------------------------- optimiser
class GraspOptimizer:
    """Device-resident optimiser for one fixed batch (reused across calls of the same shape)."""

    def __init__(self, energy: GraspEnergy, cfg: OptimizeCfg, seed: int = 0):
        self.E, self.cfg, self.seed = energy, cfg, int(seed)
        dev, B, J = energy.device, energy.B, energy.hand.n_joints
        self.P = P = 9 + J
        self.device = dev
        z2 = lambda shape, dt=float, g=False: wp.zeros(shape, dtype=dt, device=dev, requires_grad=g)  # noqa: E731
        self.x = z2((B, P))
        self.x_new = z2((B, P))
        self.pos = wp.zeros(B, dtype=wp.vec3, device=dev)
        self.rot6 = z2((B, 6))
        self.q = z2((B, J))
        self.m, self.v = z2((B, P)), z2((B, P))
        self.grad = z2((B, P))
        self.idx = wp.zeros((B, energy.pools.n), dtype=int, device=dev)
        self.idx_new = wp.zeros_like(self.idx)
        self.e_cur, self.e_new = z2(B), z2(B)
        self.accept = wp.zeros(B, dtype=int, device=dev)
        self.step = wp.zeros(1, dtype=int, device=dev)
        self.best_e = z2(B)
        self.best_x = z2((B, P))
        self.best_idx = wp.zeros_like(self.idx)
        self.temperature = z2(1)
        self.step_size = z2(1)
        self.ema = z2(P)
        self.sq = z2(P)
        lr = np.concatenate([np.full(3, cfg.lr_pos), np.full(6, cfg.lr_rot), np.full(J, cfg.lr_joint)]).astype(np.float32)
        self.lr = wp.array(lr, dtype=float, device=dev)
        p = energy.pools
        self.pool = (wp.array(p.start, dtype=int, device=dev), wp.array(p.count, dtype=int, device=dev),
                     wp.array(p.pool, dtype=int, device=dev))

    def set_state(self, wrist_pos, wrist_rot, q, contact_idx):
        x = np.concatenate([wrist_pos, matrix_to_rot6d(wrist_rot), q], axis=1).astype(np.float32)
        self.x.assign(x)
        self.idx.assign(np.asarray(contact_idx, np.int32))
        for a in (self.m, self.v, self.ema, self.step):
            a.zero_()
        self.best_e.fill_(np.inf)

    def _evaluate(self, x: wp.array, idx: wp.array, grad: bool, e_out: wp.array):
        from .kernels import optim as ko

        E, dev, B = self.E, self.device, self.E.B
        wp.launch(ko._unpack_kernel, dim=(B, self.P), inputs=[x], outputs=[self.pos, self.rot6, self.q], device=dev)
        if grad:
            E.value_and_grad(self.pos, self.rot6, self.q, idx)
            wp.launch(ko._pack_grad_kernel, dim=(B, self.P), inputs=[E.grad_pos, E.grad_rot6, E.grad_q, E.energy],
                      outputs=[self.grad], device=dev)
        else:
            E.forward(self.pos, self.rot6, self.q, idx)
        wp.copy(e_out, E.energy)

    def _adam_iteration(self, k: int):
        from .kernels import optim as ko

        cfg, dev, B, P = self.cfg, self.device, self.E.B, self.P
        self._evaluate(self.x, self.idx, True, self.e_cur)
        wp.launch(ko._track_best_kernel, dim=B, inputs=[self.e_cur, self.x, self.idx], outputs=[self.best_e, self.best_x, self.best_idx], device=dev)
        if (k + 1) % cfg.resample_every == 0:
            # contact proposal at the same x: only the contact terms are re-evaluated; the step below uses
            # the gradient of the old contacts (one step stale when accepted)
            t0, decay, period = cfg.temperature
            wp.launch(ko._temperature_kernel, dim=1, inputs=[self.step, float(t0), float(decay), int(period)],
                      outputs=[self.temperature], device=dev)
            wp.launch(ko._resample_contacts_kernel, dim=self.idx.shape, inputs=[self.idx, *self.pool, cfg.resample_prob, self.seed, self.step],
                      outputs=[self.idx_new], device=dev)
            self.E.forward_contacts(self.idx_new)  # same x: only the contact terms change
            wp.copy(self.e_new, self.E.energy)
            wp.launch(ko._metropolis_kernel, dim=B, inputs=[self.e_cur, self.e_new, self.temperature, self.seed, self.step], outputs=[self.accept], device=dev)
            wp.launch(ko._select_rows_int_kernel, dim=self.idx.shape, inputs=[self.accept, self.idx_new], outputs=[self.idx], device=dev)
        wp.launch(ko._adam_kernel, dim=(B, P), inputs=[self.grad, self.lr, self.step, int(cfg.n_iters), float(cfg.lr_final), cfg.beta1, cfg.beta2, 1e-8],
                  outputs=[self.x, self.m, self.v], device=dev)
        wp.launch(ko._clamp_joints_kernel, dim=(B, self.E.hand.n_joints), inputs=[self.E.lower, self.E.upper, float(cfg.joint_margin)], outputs=[self.x], device=dev)
        wp.launch(ko._increment_kernel, dim=1, outputs=[self.step], device=dev)

    def _anneal_iteration(self, k: int):
        from .kernels import optim as ko

        cfg, dev, B, P = self.cfg, self.device, self.E.B, self.P
        s0, sd, sp = cfg.anneal_step
        t0, td, tp = cfg.anneal_temperature
        wp.launch(ko._anneal_schedule_kernel, dim=1, inputs=[self.step, s0, sd, int(sp), t0, td, int(tp)],
                  outputs=[self.step_size, self.temperature], device=dev)
        self.sq.zero_()
        wp.launch(ko._grad_sq_mean_kernel, dim=(B, P), inputs=[self._cur_grad, 1.0 / B], outputs=[self.sq], device=dev)
        wp.launch(ko._ema_update_kernel, dim=P, inputs=[self.sq, 0.98], outputs=[self.ema], device=dev)
        wp.launch(ko._anneal_propose_kernel, dim=(B, P), inputs=[self.x, self._cur_grad, self.ema, self.step_size], outputs=[self.x_new], device=dev)
        wp.launch(ko._resample_contacts_kernel, dim=self.idx.shape, inputs=[self.idx, *self.pool, 0.5, self.seed, self.step],
                  outputs=[self.idx_new], device=dev)
        self._evaluate(self.x_new, self.idx_new, True, self.e_new)
        wp.launch(ko._metropolis_kernel, dim=B, inputs=[self.e_cur, self.e_new, self.temperature, self.seed, self.step], outputs=[self.accept], device=dev)
        wp.launch(ko._select_rows_float_kernel, dim=(B, P), inputs=[self.accept, self.x_new], outputs=[self.x], device=dev)
        wp.launch(ko._select_rows_float_kernel, dim=(B, P), inputs=[self.accept, self.grad], outputs=[self._cur_grad], device=dev)
        wp.launch(ko._select_rows_int_kernel, dim=self.idx.shape, inputs=[self.accept, self.idx_new], outputs=[self.idx], device=dev)
        wp.launch(ko._select_float_kernel, dim=B, inputs=[self.accept, self.e_new], outputs=[self.e_cur], device=dev)
        wp.launch(ko._track_best_kernel, dim=B, inputs=[self.e_cur, self.x, self.idx], outputs=[self.best_e, self.best_x, self.best_idx], device=dev)
        wp.launch(ko._increment_kernel, dim=1, outputs=[self.step], device=dev)

    def run(self, n_iters: int, progress: bool = False) -> np.ndarray:
        """Run ``n_iters`` steps. On CUDA (``cfg.cuda_graph``) one block of ``resample_every`` steps is
        captured as a CUDA graph and replayed; elsewhere (or if capture fails) steps launch eagerly."""
        from .kernels import optim as ko

        n_iters = int(n_iters)
        step = self._adam_iteration if self.cfg.method == "adam" else self._anneal_iteration
        if self.cfg.method == "anneal":
            self._evaluate(self.x, self.idx, True, self.e_cur)
            self._cur_grad = wp.clone(self.grad)
        block = self.cfg.resample_every if self.cfg.method == "adam" else 1
        history = []
        bar = None
        if progress:
            from tqdm.auto import tqdm

            bar = tqdm(total=n_iters, desc=f"optimising {self.E.B} grasps ({self.cfg.method})", unit="it")
        graph = None
        if self.device.is_cuda and self.cfg.cuda_graph and n_iters >= block:
            try:
                with wp.ScopedCapture(device=self.device) as cap:
                    for k in range(block):
                        step(k)
                graph = cap.graph
                done = block  # the capture itself does not execute: replay it now
                wp.capture_launch(graph)
            except Exception as e:  # pragma: no cover - depends on the driver
                import warnings

                warnings.warn(f"CUDA graph capture failed ({e}); running eagerly")
                graph, done = None, 0
        else:
            done = 0
        k = done
        while k < n_iters:
            if graph is not None and k + block <= n_iters:
                wp.capture_launch(graph)
                k += block
            else:
                step(k)
                k += 1
            if bar is not None:
                bar.update(k - bar.n)
                if len(history) < k // 10 + 1:
                    e = self.e_cur.numpy()
                    history.append(float(np.mean(e[np.isfinite(e)])) if np.isfinite(e).any() else float("nan"))
        if bar is not None:
            bar.close()
        # the final state counts too
        self._evaluate(self.x, self.idx, False, self.e_cur)
        wp.launch(ko._track_best_kernel, dim=self.E.B, inputs=[self.e_cur, self.x, self.idx],
                  outputs=[self.best_e, self.best_x, self.best_idx], device=self.device)
        return np.array(history)


def _least_colliding(opt: GraspOptimizer, wpos: np.ndarray, R: np.ndarray, q: np.ndarray, idx: np.ndarray):
    """Per grasp, the candidate k of (K, B, ...) poses with the least weighted E_pen + E_table + E_scene at the
    start (the optimiser's own energy and buffers, no gradient); ties go to the lowest k."""
    E = opt.E
    w = E.cfg.weights()
    cols = [TERM_NAMES.index(t) for t in ("pen", "table", "scene")]
    cost = np.empty((len(wpos), E.B))
    for k in range(len(wpos)):
        opt.set_state(wpos[k], R[k], q[k], idx)
        opt._evaluate(opt.x, opt.idx, False, opt.e_cur)
        t = E.terms.numpy()
        cost[k] = t[:, cols] @ w[cols]
    best = np.argmin(cost, axis=0)  # first minimum: candidate 0 unless another collides less
    b = np.arange(E.B)
    return wpos[best, b], R[best, b], q[best, b]


def _dense_energy(hand, objs, grasp_obj, rfs, cfg: OptimizeCfg, spacing: float, n_samples: int, device, seed: int,
                  **energy_overrides) -> GraspEnergy:
    """The optimiser's energy with dense penetration samples: hand-surface grid of ``spacing`` [m] and
    ``n_samples`` area-uniform object samples (no region bias), drawn with ``seed``."""
    import dataclasses

    ecfg = dataclasses.replace(cfg.energy, hand_sample_spacing=spacing, n_object_samples=n_samples,
                               object_sample_method="uniform", region_sample_fraction=0.0, **energy_overrides)
    return GraspEnergy(hand, objs, grasp_obj, ecfg, region_faces=rfs, device=device, seed=seed)


def _dense_penetration(hand, objs, grasp_obj, rfs, cfg: OptimizeCfg, opt: GraspOptimizer, device,
                       seed: int) -> tuple[np.ndarray, GraspEnergy]:
    """(B,) deepest penetration [m] of the best states, with the dense samples of ``cfg.validity`` (hand-surface
    grid of ``check_hand_spacing``, ``check_object_samples`` area-uniform object samples): the same kernels as
    the optimiser's E_pen, another sample set. Also returns that dense energy (reused for the pregrasp)."""
    vc = cfg.validity
    Ev = _dense_energy(hand, objs, grasp_obj, rfs, cfg, vc.check_hand_spacing, vc.check_object_samples, device,
                       seed + 7, table=None)
    Ev.forward(opt.pos, opt.rot6, opt.q, opt.best_idx)  # opt.pos/rot6/q hold the unpacked best state
    return Ev.max_penetration(), Ev


def _final_metrics(hand, objs, grasp_obj, rfs, cfg: OptimizeCfg, opt: GraspOptimizer, E: GraspEnergy, device, seed: int,
                   Ev: GraspEnergy | None = None, max_pen: np.ndarray | None = None) -> dict:
    """Energy, terms, contacts, dense-check penetration and validity (``cfg.validity``) of every grasp's best state
    (``opt.best_x`` / ``opt.best_idx``); ``Ev``: the dense check energy of an earlier call, reused (same samples);
    ``max_pen``: the dense-check result when already known for these states (skips the check)."""
    opt._evaluate(opt.best_x, opt.best_idx, False, opt.e_cur)  # also unpacks the best state into opt.pos/rot6/q
    energy = opt.e_cur.numpy().copy()
    terms = E.terms_numpy()
    cdist = E.contact_dist.numpy().copy()
    if max_pen is None and Ev is None:
        max_pen, Ev = _dense_penetration(hand, objs, grasp_obj, rfs, cfg, opt, device, seed)
    elif max_pen is None:
        Ev.forward(opt.pos, opt.rot6, opt.q, opt.best_idx)
        max_pen = Ev.max_penetration()
    vc = cfg.validity
    valid = ((max_pen <= vc.max_penetration) & (np.abs(cdist).mean(1) <= vc.max_contact_distance)
             & (terms["fc"] <= vc.max_fc) & (terms["spen"] <= vc.max_spen) & (terms["joints"] <= vc.max_joint_violation)
             & np.isfinite(energy))
    return dict(energy=energy, terms=terms, cpos=E.contact_pos.numpy().copy(), cdist=cdist,
                cnrm=E.obj_normal.numpy().copy(), max_pen=max_pen, Ev=Ev, valid=valid)


def _refine_dense(hand, objs, grasp_obj, rfs, cfg: OptimizeCfg, opt: GraspOptimizer, device, seed: int,
                  select: np.ndarray | None = None) -> None:
    """``cfg.refine_iters`` extra Adam steps from the best state of the grasps in ``select`` ((B,) bool; None = all)
    with dense penetration samples (``refine_hand_spacing``, ``refine_object_samples`` area-uniform, drawn with
    another seed than the final check's), contacts fixed, step sizes scaled by ``refine_lr_scale``; the selected
    grasps run as one smaller batch and their refined best states replace theirs in ``opt.best_x`` / ``opt.best_idx``."""
    import dataclasses

    sel = np.arange(len(grasp_obj)) if select is None else np.flatnonzero(select)
    if len(sel) == 0:
        return
    Er = _dense_energy(hand, objs, np.asarray(grasp_obj)[sel], rfs, cfg, cfg.refine_hand_spacing,
                       cfg.refine_object_samples, device, seed + 11)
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


def _pregrasp_openings(hand, E_dense: GraspEnergy, opt: GraspOptimizer, q: np.ndarray, idx, cfg: OptimizeCfg) -> np.ndarray:
    """(B,) opening angle per grasp: the largest of (1, 2/3, 1/3) x ``cfg.pregrasp_open`` whose opened hand
    passes the dense penetration check (``validity.max_penetration``), else 0 (pregrasp = grasp)."""
    B = len(q)
    chosen = np.zeros(B)
    todo = np.ones(B, bool)
    if cfg.pregrasp_open <= 0:
        return chosen
    d = hand.closing_direction
    for f in (1.0, 2.0 / 3.0, 1.0 / 3.0):
        o = cfg.pregrasp_open * f
        opt.q.assign(np.clip(q - o * d, hand.lower, hand.upper).astype(np.float32))
        E_dense.forward(opt.pos, opt.rot6, opt.q, idx)
        ok = todo & (E_dense.max_penetration() <= cfg.validity.max_penetration)
        chosen[ok] = o
        todo &= ~ok
        if not todo.any():
            break
    return chosen


def optimize(mesh, region_faces=None, *, hand="leap", n_grasps: int = 64, cfg: OptimizeCfg | None = None,
             device=None, seed: int = 0) -> GraspResult:
    """Synthesise ``n_grasps`` grasps of ``hand`` on ``mesh``, seeded on the region ``region_faces``.

    Args:
        mesh: ObjectMesh, trimesh.Trimesh or a mesh path (validated by :func:`ifg_warp.load_object`).
        region_faces: face indices (or a boolean face mask) of the useful region; None = whole object.
        hand: built-in hand name, config path or HandModel.
        n_grasps: batch size B.
        cfg: OptimizeCfg (method, iterations, energy weights, init noise, validity thresholds).
        device: Warp device ("cpu", "cuda:0"; default cpu or $IFG_WARP_DEVICE).
        seed: RNG seed; the same seed gives the same grasps on the same device.
    """
    return optimize_batch([mesh], [region_faces], hand=hand, n_grasps=n_grasps, cfg=cfg, device=device, seed=seed)[0]


def optimize_batch(meshes, region_faces=None, *, hand="leap", n_grasps: int | list = 64, cfg: OptimizeCfg | None = None,
                   device=None, seed: int = 0, _extents=None) -> list[GraspResult]:
    """Several objects (or prompts/scales of one object) in ONE device batch: every kernel launch covers
    all of them (grasp b acts on object ``grasp_obj[b]``), which is how the dataset engine fills a GPU.

    Args:
        meshes: list of ObjectMesh / trimesh / paths (the same object may repeat with other regions).
        region_faces: list (one per mesh) of face indices or None; None = whole objects.
        n_grasps: grasps per mesh (int, or a list with one count per mesh).
    Returns one :class:`GraspResult` per mesh, in order (same seed -> same grasps).
    """
    cfg = cfg or OptimizeCfg()
    cfg.validate()
    objs = [_as_object(m) for m in meshes]
    if not objs:
        raise ValueError("optimize_batch needs at least one mesh")
    if region_faces is None:
        region_faces = [None] * len(objs)
    if len(region_faces) != len(objs):
        raise ValueError(f"region_faces has {len(region_faces)} entries for {len(objs)} meshes")
    counts = [int(n_grasps)] * len(objs) if np.isscalar(n_grasps) else [int(c) for c in n_grasps]
    if len(counts) != len(objs) or min(counts) < 1:
        raise ValueError(f"n_grasps must be >= 1 per mesh, got {n_grasps}")
    t0 = time.perf_counter()
    rfs = [check_region_faces(rf, len(o.trimesh.faces)) for o, rf in zip(objs, region_faces)]
    # region lengths (the small-part trigger, kept in the metadata); ``_extents``: measured by the caller (_optimize_split)
    extents = _extents if _extents is not None else [None if rf is None else region_extent(o, rf) for o, rf in zip(objs, rfs)]
    if cfg.energy.small_part_extent > 0:  # regions shorter than the finger row: the small-part contact scheme
        schemes = [_contact_scheme(cfg.energy, e) for e in extents]
        if any(sc != "default" for sc in schemes):
            return _optimize_split(objs, rfs, extents, schemes, hand, counts, cfg, device, seed)
    h = load_hand(hand)
    dev = _wp.device(device)
    grasp_obj = np.concatenate([np.full(c, k, np.int32) for k, c in enumerate(counts)])
    B = len(grasp_obj)
    E = GraspEnergy(h, objs, grasp_obj, cfg.energy, region_faces=rfs, device=dev, seed=seed)
    K = int(cfg.init.n_candidates)
    inits = [initial_grasps(h, o, rf, c, cfg.init, seed=seed + 1000 * k, candidates=K)
             for k, (o, rf, c) in enumerate(zip(objs, rfs, counts))]
    # (K, B, ...): candidate set k of every grasp, grasps in batch order
    wpos, R, q = (np.concatenate([it[i].reshape(K, c, *it[i].shape[1:]) for it, c in zip(inits, counts)], axis=1)
                  for i in range(3))
    rng = np.random.default_rng(seed + 1)
    p = E.pools
    idx = p.pool[p.start[None, :] + (rng.random((B, p.n)) * p.count[None, :]).astype(np.int64)]
    opt = GraspOptimizer(E, cfg, seed=seed)
    if K > 1:  # keep each grasp's least-colliding candidate (InitCfg.n_candidates)
        wpos, R, q = _least_colliding(opt, wpos, R, q, idx)
    else:
        wpos, R, q = wpos[0], R[0], q[0]
    opt.set_state(wpos, R, q, idx)
    t1 = time.perf_counter()
    history = opt.run(cfg.n_iters, progress=cfg.progress)
    Ev = merged_pen = None
    if cfg.refine_iters > 0:
        select = None
        if cfg.refine_keep_better or cfg.refine_min_penetration > 0:
            # dense check of the unrefined states; its energy (same samples) serves every later check
            pre = _final_metrics(h, objs, grasp_obj, rfs, cfg, opt, E, dev, seed)
            Ev = pre["Ev"]
            if cfg.refine_min_penetration > 0:
                select = ~pre["valid"] | (pre["max_pen"] > cfg.refine_min_penetration)
        if cfg.refine_keep_better:
            x0, idx0 = opt.best_x.numpy().copy(), opt.best_idx.numpy().copy()
        _refine_dense(h, objs, grasp_obj, rfs, cfg, opt, dev, seed, select)
        if cfg.refine_keep_better:  # per grasp: the refined state only where it is better (see OptimizeCfg)
            post = _final_metrics(h, objs, grasp_obj, rfs, cfg, opt, E, dev, seed, Ev=Ev)
            take = (post["valid"] & ~pre["valid"]) | ((post["valid"] == pre["valid"]) & (post["max_pen"] < pre["max_pen"]))
            opt.best_x.assign(np.where(take[:, None], opt.best_x.numpy(), x0))
            opt.best_idx.assign(np.where(take[:, None], opt.best_idx.numpy(), idx0))
            merged_pen = np.where(take, post["max_pen"], pre["max_pen"])
    wp.synchronize_device(dev)
    t2 = time.perf_counter()
    # final evaluation at the best state of every grasp
    x = opt.best_x.numpy().copy()
    m = _final_metrics(h, objs, grasp_obj, rfs, cfg, opt, E, dev, seed, Ev=Ev, max_pen=merged_pen)
    energy, terms, cpos, cdist, cnrm, max_pen, Ev, valid = (m[k] for k in ("energy", "terms", "cpos", "cdist", "cnrm",
                                                                             "max_pen", "Ev", "valid"))
    idx = opt.best_idx.numpy().copy()
    wrist_pos, rot6, qf = x[:, :3].astype(np.float64), x[:, 3:9].astype(np.float64), x[:, 9:].astype(np.float64)
    Rf = rot6d_to_matrix(rot6)
    qf = np.clip(qf, h.lower, h.upper)
    opening = _pregrasp_openings(h, Ev, opt, qf, opt.best_idx, cfg)
    vc = cfg.validity
    d = h.closing_direction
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
                          grasp_q=qk, pregrasp_q=np.clip(qk - opening[sel, None] * d, h.lower, h.upper),
                          squeeze_q=np.clip(qk + cfg.squeeze * d, h.lower, h.upper),
                          meta={"object": obj.name, "seed": int(seed), "method": cfg.method, "n_iters": int(cfg.n_iters),
                                "region": "whole" if rf is None else f"{len(rf)} faces", "device": str(dev),
                                "batch_index": int(k), "batch_objects": len(objs), "contact_scheme": "default",
                                "region_extent_m": None if extents[k] is None else float(extents[k])})
        results.append(GraspResult(
            grasps=grasps, energy=energy[sel], terms={n: v[sel] for n, v in terms.items()}, contact_points=cpos[sel],
            contact_normals=cnrm[sel], contact_distance=cdist[sel], contact_on_region=on_region,
            max_penetration=max_pen[sel], valid=valid[sel], validity=vc, region_faces=rf,
            timings={"init": t1 - t0, "optimize": t2 - t1, "finalize": time.perf_counter() - t2},
            history=history, contact_idx=idx[sel]))
    return results


def region_extent(obj, region_faces) -> float:
    """Longest side [m] of the oriented bounding box of the region's vertices (``EnergyCfg.small_part_extent``)."""
    import trimesh

    tm = obj.trimesh
    pts = tm.vertices[np.unique(tm.faces[np.asarray(region_faces)].reshape(-1))]
    if len(pts) < 4:
        return float(np.ptp(pts, axis=0).max()) if len(pts) else 0.0
    try:
        return float(np.max(trimesh.bounds.oriented_bounds(pts)[1]))
    except Exception:  # degenerate (flat) region: principal-axis extent
        c = pts - pts.mean(0)
        return float(np.ptp(c @ np.linalg.svd(c, full_matrices=False)[2].T, axis=0).max())


def _contact_scheme(e, extent) -> str:
    """"default", "small_part" or "small_part_palm" for a region ``extent`` [m] long (None = no region)."""
    if extent is None or extent >= e.small_part_extent:
        return "default"
    return "small_part_palm" if extent >= e.small_part_palm_extent else "small_part"


def _optimize_split(objs, rfs, extents, schemes, hand, counts, cfg: OptimizeCfg, device, seed) -> list[GraspResult]:
    """``optimize_batch`` with one device batch per contact scheme (contact pools and weights are per batch):
    ``cfg.energy.small_part_scheme(extent)`` and ``small_part_iters_scale`` x the steps for the small-part objects,
    ``cfg.energy`` for the others; results in input order (``meta["batch_index"]`` / ``["batch_objects"]`` then refer
    to the scheme's batch)."""
    import dataclasses

    out = [None] * len(objs)
    for scheme in ("default", "small_part", "small_part_palm"):
        ks = [k for k, s in enumerate(schemes) if s == scheme]
        if not ks:
            continue
        if scheme == "default":
            sub_cfg = dataclasses.replace(cfg, energy=dataclasses.replace(cfg.energy, small_part_extent=0.0))
        else:  # the scheme's cfg depends on the extent only via the palm
            sub_cfg = dataclasses.replace(cfg, energy=cfg.energy.small_part_scheme(extents[ks[0]]),
                                          n_iters=int(round(cfg.n_iters * cfg.small_part_iters_scale)))
        sub = optimize_batch([objs[k] for k in ks], [rfs[k] for k in ks], hand=hand, n_grasps=[counts[k] for k in ks],
                             cfg=sub_cfg, device=device, seed=seed, _extents=[extents[k] for k in ks])
        for k, r in zip(ks, sub):
            r.grasps.meta["contact_scheme"] = scheme
            out[k] = r
    return out
