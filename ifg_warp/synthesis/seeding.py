"""Initial hand placement of the grasp-synthesis stage: hands on the inflated convex hull of the useful region
(farthest-point hull samples, approach-ray clearance, tilt, roll about elongated parts, joint noise)."""

from __future__ import annotations

import numpy as np

from ..hand import HandModel
from ..objects.sampling import farthest_point_sampling
from ..hand.rotations import rotations_about
from ..enums import RollMode
from .config import InitCfg


def approach_clearance(obj, p: np.ndarray, nrm: np.ndarray, length: float, step: float = 0.002) -> np.ndarray:
    """Smallest signed object distance [m] along the rays ``p + t * nrm``, t in (0, length] every ``step``."""
    t = np.arange(step, length + 1e-9, step)
    pts = (p[:, None, :] + t[None, :, None] * nrm[:, None, :]).reshape(-1, 3)
    d = obj.sdf(pts, max_dist=1.0).distance.reshape(len(p), len(t))
    return d.min(axis=1)



def obstacle_clearance(obstacles, p: np.ndarray, nrm: np.ndarray, length: float, step: float = 0.002) -> np.ndarray:
    """Smallest signed distance [m] to ``obstacles`` (:class:`~ifg_warp.synthesis.Obstacles`, the table plane
    included) of the points ``p + t * nrm``, t in [0, length] every ``step``: the hull point and its approach ray."""
    t = np.arange(0.0, length + 1e-9, step)
    pts = (p[:, None, :] + t[None, :, None] * nrm[:, None, :]).reshape(-1, 3)
    return obstacles.distance(pts).reshape(len(p), len(t)).min(axis=1)


def initial_grasps(hand: HandModel, obj, region_faces, n: int, cfg: InitCfg, seed: int = 0, candidates: int = 1,
                   obstacles=None):
    """Wrist poses (n,3), (n,3,3) and joints (n,J) on the inflated convex hull of the region's faces.

    ``obstacles``: an :class:`~ifg_warp.synthesis.Obstacles` in the object's frame (or None): hull samples whose
    point or approach ray comes closer than ``cfg.obstacle_clearance`` to it are dropped (``InitCfg``).

    With ``candidates`` = K > 1: K sets stacked set after set, (K*n, ...), the first one the K = 1 result; the
    others place the hands on the same farthest-point hull samples, shuffled over the grasps, with other noise."""
    import trimesh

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
        clear = approach_clearance(obj, dense, dnrm, cfg.inflate + cfg.approach_clearance)
        keep = clear > 0.0
        if keep.sum() < n:
            keep = np.zeros(len(dense), bool)
            keep[np.argsort(-clear)[: min(len(dense), max(n, 1))]] = True
        dense, dnrm = dense[keep], dnrm[keep]
    if obstacles:  # drop hull points buried in a neighbour, below the table, or approached through one (InitCfg)
        clear = obstacle_clearance(obstacles, dense, dnrm, cfg.inflate + cfg.distance[1] + cfg.obstacle_reach)
        keep = clear >= cfg.obstacle_clearance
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
    inward = np.einsum("bij,bj->bi", rotations_about(perp, tilt), -nrm)
    # rotation taking the palm approach axis onto `inward`, then a roll about it
    a = hand.approach_axis / np.linalg.norm(hand.approach_axis)
    v = np.cross(a[None], inward)
    s = np.linalg.norm(v, axis=1)
    c = inward @ a
    ang = np.arctan2(s, c)
    axis = np.where(s[:, None] > 1e-8, v / np.maximum(s[:, None], 1e-12), np.cross(a, [1.0, 0, 0]) + np.cross(a, [0, 1.0, 0]))
    R_align = rotations_about(axis, ang)
    if isinstance(cfg.roll, str):  # a RollMode; "auto" starts from a uniform roll
        roll = rng.uniform(0, 2 * np.pi, n)
    else:
        roll = rng.uniform(cfg.roll[0], cfg.roll[1], n)
    R = rotations_about(inward, roll) @ R_align
    if cfg.roll == RollMode.AUTO:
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
            R = rotations_about(inward, ang) @ R
    gap = cfg.inflate + rng.uniform(cfg.distance[0], cfg.distance[1], n)
    palm_world = p - inward * gap[:, None]
    wrist_pos = palm_world - np.einsum("bij,j->bi", R, hand.palm_center)
    rngq = hand.upper - hand.lower
    noise = np.clip(rng.normal(size=(n, hand.n_joints)), -2, 2) * cfg.joint_noise * rngq
    q = np.clip(hand.canonical_q + noise, hand.lower, hand.upper)
    return wrist_pos, R, q


