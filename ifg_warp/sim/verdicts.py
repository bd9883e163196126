"""Trial verdicts, perturbed joint targets of the smooth label, and the host reference of the palm-frame pose
tracking."""

from __future__ import annotations

import numpy as np

from ..hand import GraspSet
from ..hand.rotations import quat_xyzw_to_matrix
from .config import SimCfg
from ..enums import Failure


def rotation_angle_deg(Ra: np.ndarray, Rb: np.ndarray) -> np.ndarray:
    """Angle of Ra^T Rb per row [deg]."""
    tr = np.einsum("nij,nij->n", Ra, Rb)
    return np.degrees(np.arccos(np.clip((tr - 1) / 2, -1.0, 1.0)))


def relative_pose(body_q: np.ndarray, palm: np.ndarray, obj: np.ndarray, com: np.ndarray):
    """Object COM position (n,3) and rotation (n,3,3) in the palm frame."""
    pp, Rp = body_q[palm, :3], quat_xyzw_to_matrix(body_q[palm, 3:])
    po, Ro = body_q[obj, :3], quat_xyzw_to_matrix(body_q[obj, 3:])
    c = po + np.einsum("nij,nj->ni", Ro, com)
    p_rel = np.einsum("nji,nj->ni", Rp, c - pp)
    R_rel = np.einsum("nji,njk->nik", Rp, Ro)
    return p_rel, R_rel



def trial_verdicts(start_penetration: np.ndarray, res: dict, cfg: SimCfg, scene_start_penetration=None) -> np.ndarray:
    """Failure reason (``Failure`` values) per trial from its start penetration [m] and tracked results
    (``max_dp`` / ``last_dp`` [m], ``max_dr`` [deg], ``nan``): the first that applies of start collision, scene
    collision (``scene_start_penetration`` [m], the hand's start depth in a neighbour or below the table; None = no
    surroundings), NaN, dropped, slipped (position), slipped (rotation), else success."""
    ok = cfg.success
    scene = np.zeros(len(np.asarray(start_penetration))) if scene_start_penetration is None else \
        np.asarray(scene_start_penetration)
    return np.select([np.asarray(start_penetration) > ok.start_penetration_tol, scene > ok.start_penetration_tol,
                      np.asarray(res["nan"]).astype(bool),
                      np.asarray(res["last_dp"]) > ok.drop_distance, np.asarray(res["max_dp"]) > ok.max_pos_change,
                      np.asarray(res["max_dr"]) > ok.max_rot_change],
                     [Failure.START_COLLISION.value, Failure.SCENE_COLLISION.value, Failure.NAN.value,
                      Failure.DROPPED.value,
                      Failure.SLIPPED_POS.value, Failure.SLIPPED_ROT.value], Failure.SUCCESS.value).astype(object)


def perturbed_targets(grasps: GraspSet, d: int, std: float, lower, upper, seed: int, squeeze_scale: float = 1.0):
    """(B, 1+d, J) grasp and squeeze joint targets of every trial [rad]: trial 0 the grasps' own, the others with
    seeded normal noise of ``std``, clipped to [lower, upper]; the squeeze targets' closing beyond the grasp scaled
    by ``squeeze_scale`` (:meth:`~ifg_warp.sim.config.ProtocolCfg.squeeze_scale`) before the noise."""
    rng = np.random.default_rng(seed)
    B, J = grasps.grasp_q.shape
    noise = rng.normal(0.0, std, size=(B, d + 1, J))
    noise[:, 0] = 0.0
    gq = np.clip(grasps.grasp_q[:, None] + noise, lower, upper)
    squeeze = grasps.squeeze_q if squeeze_scale == 1.0 else \
        grasps.grasp_q + squeeze_scale * (np.asarray(grasps.squeeze_q) - np.asarray(grasps.grasp_q))
    sq = np.clip(squeeze[:, None] + noise, lower, upper)
    return gq, sq

