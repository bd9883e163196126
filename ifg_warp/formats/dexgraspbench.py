"""Converters between :class:`~ifg_warp.hand.GraspSet` and the DexGraspBench (BODex) grasp input format.

DexGraspBench reads, per object, a dict with:

* ``pregrasp_qpos``, ``grasp_qpos``, ``squeeze_qpos``: (B, 7 + J) or (7 + J,) arrays, each row
  ``[x, y, z, qw, qx, qy, qz, q_1 .. q_J]`` = the hand root pose in the **world** frame (position [m] and a
  unit quaternion in **w, x, y, z** order, MuJoCo convention) followed by the joint angles [rad] in the
  hand model's qpos order;
* ``obj_scale``: float, the scale applied to the object mesh;
* ``obj_pose``: (7,) object pose in the world, ``[x, y, z, qw, qx, qy, qz]``;
* ``obj_path``: path of the object mesh (or its folder).

Joint order: DexGraspBench uses the MuJoCo Menagerie LEAP model, whose qpos order is the kinematic-chain
order; in the official hardware joint names that is ``MENAGERIE_JOINT_ORDER``
(= the order of the project's URDF). Pass ``joint_order`` for another model.

Hand root: ``root_to_palm`` (4x4) is the pose of the ``palm_lower`` frame of ifg_warp's URDF in the other model's
hand root frame. The default (identity) assumes the other model's root frame is ``palm_lower``; this is NOT
checked against DexGraspBench's own LEAP asset, so measure that offset once and pass it when it differs.

Per grasp, DexGraspBench's wrist pose is the same for pregrasp/grasp/squeeze in a GraspSet (it has one wrist
pose per grasp); the import takes the grasp row's pose and raises ``ValueError`` if the pregrasp
or squeeze rows' poses differ by more than ``pose_tol`` (pass ``pose_tol=None`` to accept and ignore them).
"""

from __future__ import annotations

import os
from collections.abc import Mapping

import numpy as np

from ..hand import GraspSet
from .npy_dict import load_npy_dict, save_npy_dict
from ..hand.rotations import matrix_to_quat_wxyz, quat_wxyz_to_matrix
from ..runtime.args import check_float

#: Menagerie / DexGraspBench LEAP qpos order, in the official joint names ("0".."15" hardware indices)
MENAGERIE_JOINT_ORDER = [str(i) for i in (1, 0, 2, 3, 5, 4, 6, 7, 9, 8, 10, 11, 12, 13, 14, 15)]

_KEYS = ("pregrasp_qpos", "grasp_qpos", "squeeze_qpos")


#: largest deviation of a quaternion's norm from 1 accepted (it is normalised; more means a wrong layout)
QUAT_NORM_TOL = 1e-3


def check_joint_order(joint_order) -> list[str]:
    """``joint_order`` as a list of distinct non-empty joint names (None = ``MENAGERIE_JOINT_ORDER``)."""
    if joint_order is None:
        return list(MENAGERIE_JOINT_ORDER)
    if isinstance(joint_order, str) or not hasattr(joint_order, "__iter__"):
        raise ValueError(f"joint_order must be a list of joint names, got {type(joint_order).__name__}")
    order = list(joint_order)
    if not order or not all(isinstance(n, str) and n for n in order) or len(set(order)) != len(order):
        raise ValueError(f"joint_order must be distinct non-empty joint names, got {order!r}")
    return order


def _check_quat(q: np.ndarray, name: str) -> None:
    """``q`` (..., 4) must hold finite unit quaternions (w, x, y, z) within ``QUAT_NORM_TOL``."""
    n = np.linalg.norm(q, axis=-1).reshape(-1)
    bad = np.nonzero(~np.isfinite(n) | (np.abs(n - 1.0) > QUAT_NORM_TOL))[0]
    if bad.size:
        raise ValueError(f"{name} must hold unit quaternions (qw, qx, qy, qz in columns 3:7); rows {bad[:5].tolist()} "
                         f"have norms {n[bad[:5]].round(6).tolist()}")


def _check_pose7(p, name: str) -> np.ndarray:
    p = np.asarray(p, np.float64).reshape(-1)
    if p.shape != (7,) or not np.all(np.isfinite(p)):
        raise ValueError(f"{name} must be 7 finite numbers [x, y, z, qw, qx, qy, qz], got {p.tolist()}")
    _check_quat(p[3:7], name)
    return p


def _pose7_to_T(p: np.ndarray) -> np.ndarray:
    p = np.asarray(p, np.float64)
    T = np.zeros(p.shape[:-1] + (4, 4))
    T[..., :3, :3] = quat_wxyz_to_matrix(p[..., 3:7])
    T[..., :3, 3] = p[..., :3]
    T[..., 3, 3] = 1.0
    return T


def _T_to_pose7(T: np.ndarray) -> np.ndarray:
    return np.concatenate([T[..., :3, 3], matrix_to_quat_wxyz(T[..., :3, :3])], -1)


def check_transform(T, name: str) -> np.ndarray:
    """``T`` as a rigid 4x4 float64 transform (None = identity); ``ValueError`` naming ``name`` otherwise."""
    T = np.eye(4) if T is None else np.asarray(T, np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise ValueError(f"{name} must be a finite 4x4 transform")
    if not np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-6) or not np.allclose(T[3], [0, 0, 0, 1]):
        raise ValueError(f"{name} must be a rigid transform (orthonormal rotation, last row 0 0 0 1)")
    return T


def to_dexgraspbench(grasps: GraspSet, obj_path: str, *, joint_order: list[str] | None = None,
                     obj_pose=None, root_to_palm=None) -> dict:
    """GraspSet -> DexGraspBench input dict (B rows per qpos key).

    Args:
        grasps: poses are palm_lower in the (scaled) object frame.
        obj_path: written as ``obj_path``.
        joint_order: the qpos joint order of the target model (default ``MENAGERIE_JOINT_ORDER``).
        obj_pose: (7,) ``[x, y, z, qw, qx, qy, qz]`` object pose in the world (default identity).
        root_to_palm: 4x4 pose of palm_lower in the target model's hand root frame (default identity).
    """
    if not isinstance(grasps, GraspSet):
        raise ValueError(f"grasps must be a GraspSet, got {type(grasps).__name__}")
    if not isinstance(obj_path, (str, os.PathLike)):
        raise ValueError(f"obj_path must be a path (str), got {type(obj_path).__name__}")
    order = check_joint_order(joint_order)
    g = grasps.reorder_joints(order)
    T_wo = _pose7_to_T(_check_pose7(obj_pose if obj_pose is not None else [0, 0, 0, 1, 0, 0, 0], "obj_pose"))
    T_rp = check_transform(root_to_palm, "root_to_palm")
    T_op = np.zeros((len(g), 4, 4))
    T_op[:, :3, :3], T_op[:, :3, 3], T_op[:, 3, 3] = g.wrist_rot, g.wrist_pos, 1.0
    T_wr = T_wo[None] @ T_op @ np.linalg.inv(T_rp)[None]  # root in world
    root = _T_to_pose7(T_wr)
    out = {k: np.concatenate([root, q], 1) for k, q in zip(_KEYS, (g.pregrasp_q, g.grasp_q, g.squeeze_q))}
    out.update(obj_scale=float(g.object_scale), obj_pose=_T_to_pose7(T_wo), obj_path=str(obj_path),
               joint_names=list(order))
    return out


def from_dexgraspbench(data: dict, *, joint_order: list[str] | None = None, hand: str = "leap_hand_right",
                       root_to_palm=None, pose_tol: float | None = 1e-6) -> GraspSet:
    """DexGraspBench input dict -> GraspSet (joint arrays keep ``joint_order``'s names and order).

    ``data`` may hold single grasps ((7+J,) rows) or batches ((B, 7+J)). ``obj_pose`` defaults to identity,
    ``obj_scale`` to 1. ``meta`` keeps ``obj_path``. Bad data (missing keys, wrong shapes, NaN, quaternions that
    are not unit within ``QUAT_NORM_TOL``, a scale that is not > 0) raises ``ValueError`` naming the key.
    """
    if not isinstance(data, Mapping):
        raise ValueError(f"data must be a DexGraspBench dict, got {type(data).__name__}")
    order = check_joint_order(joint_order)
    if not isinstance(hand, str) or not hand:
        raise ValueError(f"hand must be a non-empty hand name, got {hand!r}")
    if pose_tol is not None:
        pose_tol = check_float(pose_tol, "pose_tol", minimum=0.0)
    missing = [k for k in _KEYS if k not in data]
    if missing:
        raise ValueError(f"DexGraspBench data lacks {missing}")
    J = len(order)
    rows = {}
    for k in _KEYS:
        try:
            a = np.asarray(data[k], np.float64)
        except (TypeError, ValueError) as e:
            raise ValueError(f"{k} must be an array of numbers: {e}") from e
        a = a[None] if a.ndim == 1 else a
        if a.ndim != 2 or a.shape[1] != 7 + J:
            raise ValueError(f"{k} must have shape (B, {7 + J}) = 3 pos + 4 quat (wxyz) + {J} joints, got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{k} contains NaN or inf")
        _check_quat(a[:, 3:7], k)
        rows[k] = a
    B = rows["grasp_qpos"].shape[0]
    if any(rows[k].shape[0] != B for k in _KEYS):
        raise ValueError("pregrasp_qpos, grasp_qpos and squeeze_qpos must have the same number of rows")
    if pose_tol is not None:
        for k in ("pregrasp_qpos", "squeeze_qpos"):
            Tg, Tk = _pose7_to_T(rows["grasp_qpos"][:, :7]), _pose7_to_T(rows[k][:, :7])
            if np.abs(Tg - Tk).max() > pose_tol:
                raise ValueError(f"{k} has a different hand root pose than grasp_qpos; a GraspSet keeps one wrist "
                                 f"pose per grasp (pass pose_tol=None to use the grasp pose)")
    obj_pose = _check_pose7(data.get("obj_pose", [0, 0, 0, 1, 0, 0, 0]), "obj_pose")
    T_wo = _pose7_to_T(obj_pose)
    T_rp = check_transform(root_to_palm, "root_to_palm")
    T_wr = _pose7_to_T(rows["grasp_qpos"][:, :7])
    T_op = np.linalg.inv(T_wo)[None] @ T_wr @ T_rp[None]
    scale = np.asarray(data.get("obj_scale", 1.0))
    if scale.size != 1 or scale.dtype.kind not in "iuf":
        raise ValueError(f"obj_scale must be one number, got {data.get('obj_scale')!r}")
    scale = check_float(scale.reshape(()).item(), "obj_scale", positive=True)
    meta = {"source": "dexgraspbench", "obj_path": str(data.get("obj_path", ""))}
    return GraspSet(hand, order, T_op[:, :3, 3], T_op[:, :3, :3], rows["grasp_qpos"][:, 7:],
                    rows["pregrasp_qpos"][:, 7:], rows["squeeze_qpos"][:, 7:], scale, meta)


def save_dexgraspbench(path, data: dict) -> None:
    """Write ``data`` as DexGraspBench does (``np.save`` of a dict: a *pickled* .npy), atomically."""
    save_npy_dict(path, data)


def load_dexgraspbench(path) -> dict:
    """Read a DexGraspBench .npy dict. It is a pickle: load only files you trust.

    A file that cannot be read (missing, truncated, not a .npy, not a dict) raises
    :class:`~ifg_warp.hand.GraspFileError` naming the file."""
    return load_npy_dict(path, "DexGraspBench", "")
