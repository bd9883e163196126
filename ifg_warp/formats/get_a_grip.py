"""Converters between :class:`~ifg_warp.hand.GraspSet` and Get a Grip's grasp config dict files.

Get a Grip (github.com/tylerlum/get_a_grip, MIT) stores, per object and scale, one ``.npy`` file written with
``np.save`` of a Python dict (a *pickled* .npy, read with ``np.load(path, allow_pickle=True).item()``). The file is
named ``<object_code>_<scale>.npy`` with the scale written with exactly 4 decimals and ``.`` replaced by ``_``
(``core-mug-5c48..._0_0622.npy`` = scale 0.0622, see :func:`get_a_grip_filename`). Its keys, for N grasps:

* ``trans``: (N, 3) hand root position in the object frame [m] (the object mesh scaled by the file's scale and
  placed at the origin);
* ``rot``: (N, 3, 3) hand root rotation in the object frame, ``p_object = rot @ p_root + trans``;
* ``joint_angles``: (N, 16) joint angles at the grasp [rad], in ``GET_A_GRIP_LEAP_JOINT_ORDER`` for the LEAP hand;
* ``grasp_orientations``: (N, F, 3, 3) per finger (F = 4 on the LEAP and Allegro hands) a rotation whose
  columns are [x, y, z] in the object frame, z the direction the fingertip moves to close (towards the
  object), y along the finger; their evaluation derives the closing joint targets from it;
* labels of evaluated files: ``y_pick`` (N,) fraction of noisy pick trials that held the object, ``y_coll`` (N,)
  1 where the hand did not collide with the object or the table, ``y_PGS = y_pick * y_coll``, all in [0, 1];
  hand config files also hold ``trans_start`` / ``rot_start`` / ``joint_angles_start`` and energies, evaluated
  files ``object_states_before_grasp``; they are not read.

Hand root frame: Get a Grip's LEAP model (``assets/leap_hand_simplified/leap_hand_right.urdf``) has the root link
``palm_link``, whose joint origins equal those of the ``palm_lower`` frame of ifg_warp's URDF (to 1e-4 m and
1e-5 rad, the rounding of the files), so ``trans`` / ``rot`` are written as our wrist pose unchanged
(``root_to_palm`` = identity). Pass ``root_to_palm`` (the 4x4 pose of palm_lower in another model's root frame)
for a different hand model.

Joint order: Get a Grip's LEAP joint list is the official hardware names in kinematic-chain order, the same as
ifg_warp's URDF order (``GET_A_GRIP_LEAP_JOINT_ORDER``); grasps are reordered by joint name, and names the order
lacks raise ``ValueError``.

Keys Get a Grip does not have, written so that a file read back gives the same GraspSet exactly (Get a Grip ignores
them): ``joint_names`` (the joint order of ``joint_angles``), ``object_scale`` (the scale unrounded),
``object_code``, ``hand``, ``pregrasp_joint_angles`` / ``squeeze_joint_angles`` (N, J) [rad] and ``meta`` (the
GraspSet metadata as JSON). A Get a Grip file without them gives ``pregrasp_q = squeeze_q = grasp_q``.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Mapping

import numpy as np

from ..hand import GraspSet
from .npy_dict import load_npy_dict, save_npy_dict
from ..hand.grasp_set import meta_json
from ..runtime.args import check_float
from .dexgraspbench import check_joint_order, check_transform

#: Get a Grip's LEAP joint order (``LEAP_HAND_JOINT_NAMES``), official hardware names; equals ifg_warp's URDF order
GET_A_GRIP_LEAP_JOINT_ORDER = [str(i) for i in (1, 0, 2, 3, 5, 4, 6, 7, 9, 8, 10, 11, 12, 13, 14, 15)]

#: label keys of an evaluated Get a Grip file, each (N,) in [0, 1]
LABEL_KEYS = ("y_pick", "y_coll", "y_PGS")

#: keys every Get a Grip grasp file holds
REQUIRED_KEYS = ("trans", "rot", "joint_angles")

#: largest deviation from a rotation accepted in ``rot`` and ``grasp_orientations`` (max |R^T R - I|, |det R - 1|)
ROT_TOL = 1e-4

_SCALE_IN_NAME = re.compile(r"^(?P<code>.+)_(?P<scale>\d_\d{4})$")


def get_a_grip_filename(object_code: str, object_scale: float) -> str:
    """Get a Grip's file name for an object and scale: ``<object_code>_<scale, 4 decimals, "." -> "_">.npy``."""
    if not isinstance(object_code, str) or not object_code:
        raise ValueError(f"object_code must be a non-empty string, got {object_code!r}")
    s = check_float(object_scale, "object_scale", positive=True)
    if s >= 10:
        raise ValueError(f"Get a Grip file names hold scales below 10, got {s}")
    return f"{object_code}_{s:.4f}".replace(".", "_") + ".npy"


def parse_get_a_grip_filename(path) -> tuple[str, float] | None:
    """(object_code, object_scale) from a Get a Grip file name, or None when the name does not follow it."""
    m = _SCALE_IN_NAME.match(os.path.splitext(os.path.basename(os.fspath(path)))[0])
    return (m["code"], float(m["scale"].replace("_", "."))) if m else None


def _labels_from(labels, b: int, task: str) -> dict:
    """Label dict {y_pick, y_coll, y_PGS} (each (B,) float in [0, 1]) from a mapping or an EvalResult."""
    if labels is None:
        return {}
    if hasattr(labels, "labels") and hasattr(labels, "tasks"):  # an EvalResult: its smooth label of ``task``
        out = {"y_pick": np.asarray(labels.labels(task), np.float64)}
    elif isinstance(labels, Mapping):
        unknown = sorted(set(labels) - set(LABEL_KEYS))
        if unknown:
            raise ValueError(f"labels keys must be among {list(LABEL_KEYS)}, got {unknown}")
        out = {}
        for k, v in labels.items():
            try:
                out[k] = np.asarray(v, np.float64)
            except (TypeError, ValueError) as e:
                raise ValueError(f"labels[{k!r}] must be numbers: {e}") from e
    else:
        raise ValueError(f"labels must be a dict of {list(LABEL_KEYS)} or an EvalResult, got {type(labels).__name__}")
    for k, v in out.items():
        _check_label(v, k, b)
    if "y_pick" in out and "y_coll" in out and "y_PGS" not in out:
        out["y_PGS"] = out["y_pick"] * out["y_coll"]  # Get a Grip's definition
    return out


def _check_label(v: np.ndarray, key: str, b: int) -> None:
    if v.shape != (b,):
        raise ValueError(f"{key} must have shape ({b},) (one label per grasp), got {v.shape}")
    if not np.all(np.isfinite(v)) or v.min(initial=0) < 0 or v.max(initial=0) > 1:
        raise ValueError(f"{key} must hold labels in [0, 1]")


def _check_rotations(R: np.ndarray, key: str) -> None:
    flat = R.reshape(-1, 3, 3)
    if not flat.shape[0]:
        return
    ortho = np.abs(np.swapaxes(flat, 1, 2) @ flat - np.eye(3)).max(axis=(1, 2))
    det = np.abs(np.linalg.det(flat) - 1.0)
    bad = np.nonzero((ortho > ROT_TOL) | (det > ROT_TOL))[0]
    if bad.size:
        raise ValueError(f"{key} must hold rotation matrices (orthonormal, det +1, within {ROT_TOL}); "
                         f"entries {bad[:5].tolist()} are not")


def _array(data: Mapping, key: str, shape: tuple, what: str) -> np.ndarray:
    """``data[key]`` as a finite float64 array of ``shape`` (None = any size); ``what`` names the axes."""
    try:
        a = np.asarray(data[key], np.float64)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{key} must be an array of numbers of shape {what}: {e}") from e
    if a.ndim != len(shape) or any(s is not None and s != g for s, g in zip(shape, a.shape)):
        raise ValueError(f"{key} must have shape {what}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{key} contains NaN or inf")
    return a


def to_get_a_grip(grasps: GraspSet, path=None, *, object_code: str | None = None, labels=None,
                  task: str = "pick_shake", grasp_orientations=None, joint_order: list[str] | None = None,
                  root_to_palm=None) -> dict:
    """GraspSet -> Get a Grip grasp config dict (see the module docstring); written to ``path`` when given.

    Args:
        grasps: poses are palm_lower in the (scaled) object frame [m], joints [rad].
        path: a ``.npy`` file to write (atomically), or a directory to write ``get_a_grip_filename(object_code,
            scale)`` into (needs ``object_code``); None writes nothing.
        object_code: the object's name (default ``grasps.meta["object"]`` when it is a string), stored as
            ``object_code``.
        labels: ``{"y_pick": (B,), "y_coll": (B,), "y_PGS": (B,)}`` in [0, 1] (any subset; ``y_PGS`` is
            ``y_pick * y_coll`` when both are given), or an :class:`~ifg_warp.sim.EvalResult`, whose smooth label of
            ``task`` is written as ``y_pick`` (our trials have no collision verdict: ``y_coll`` / ``y_PGS`` are not
            written). Default: ``grasps.meta["labels"]`` when present.
        task: the EvalResult task written as ``y_pick`` (``"lift"`` or ``"pick_shake"``).
        grasp_orientations: (B, F, 3, 3) per-finger closing frames in the object frame (see the module
            docstring); default ``grasps.meta["grasp_orientations"]`` when present, else not written (Get a Grip's
            evaluation needs it; ifg_warp does not compute it).
        joint_order: the joint order of ``joint_angles`` (default ``GET_A_GRIP_LEAP_JOINT_ORDER``).
        root_to_palm: 4x4 pose of palm_lower in the target model's hand root frame (default identity, exact for
            Get a Grip's LEAP model).
    """
    if not isinstance(grasps, GraspSet):
        raise ValueError(f"grasps must be a GraspSet, got {type(grasps).__name__}")
    order = check_joint_order(joint_order if joint_order is not None else GET_A_GRIP_LEAP_JOINT_ORDER)
    unknown = [n for n in grasps.joint_names if n not in order]
    missing = [n for n in order if n not in grasps.joint_names]
    if unknown or missing:
        raise ValueError(f"the grasps' joints {grasps.joint_names} do not match the Get a Grip joint order {order}: "
                         f"unknown names {unknown}, missing {missing}")
    g = grasps.reorder_joints(order)
    b = len(g)
    meta = dict(g.meta)
    if labels is None and "labels" in meta:
        labels = meta["labels"]
    lab = _labels_from(labels, b, task)
    if grasp_orientations is None:
        grasp_orientations = meta.get("grasp_orientations")
    if object_code is None and isinstance(meta.get("object"), str):
        object_code = meta["object"]
    if object_code is not None and (not isinstance(object_code, str) or not object_code):
        raise ValueError(f"object_code must be a non-empty string, got {object_code!r}")
    meta.pop("labels", None)
    meta.pop("grasp_orientations", None)
    T_rp = check_transform(root_to_palm, "root_to_palm")
    T_op = np.zeros((b, 4, 4))
    T_op[:, :3, :3], T_op[:, :3, 3], T_op[:, 3, 3] = g.wrist_rot, g.wrist_pos, 1.0
    T_or = T_op @ np.linalg.inv(T_rp)[None] if root_to_palm is not None else T_op  # hand root in the object frame
    out = {"trans": T_or[:, :3, 3].copy(), "rot": T_or[:, :3, :3].copy(), "joint_angles": g.grasp_q.copy()}
    if grasp_orientations is not None:
        go = _array({"grasp_orientations": grasp_orientations}, "grasp_orientations", (b, None, 3, 3),
                    f"({b}, F fingers, 3, 3)")
        _check_rotations(go, "grasp_orientations")
        out["grasp_orientations"] = go
    out.update(lab)
    out.update(joint_names=np.array(order), object_scale=float(g.object_scale), hand=g.hand,
               pregrasp_joint_angles=g.pregrasp_q.copy(), squeeze_joint_angles=g.squeeze_q.copy(),
               meta=meta_json(meta))
    if object_code is not None:
        out["object_code"] = object_code
    if path is not None:
        path = os.fspath(path)
        if os.path.isdir(path):
            if object_code is None:
                raise ValueError("writing into a directory needs object_code (the file is named after it)")
            path = os.path.join(path, get_a_grip_filename(object_code, g.object_scale))
        save_get_a_grip(path, out)
    return out


def from_get_a_grip(path_or_dict, *, object_scale: float | None = None, joint_order: list[str] | None = None,
                    hand: str | None = None, root_to_palm=None) -> GraspSet:
    """Get a Grip grasp config dict or ``.npy`` file -> GraspSet (joints in the file's order).

    ``hand`` defaults to the file's ``hand`` key, else ``"leap_hand_right"``. The scale is, first found: ``object_scale``, the file's ``object_scale`` key, the scale in the file name
    (4 decimals), 1.0. ``meta`` gets ``source="get_a_grip"``, ``object`` (the ``object_code`` key or the file
    name's), ``labels`` (``y_pick`` / ``y_coll`` / ``y_PGS`` as lists, when present) and ``grasp_orientations``
    (as nested lists, when present). Bad data (missing key, wrong shape, NaN, ``rot`` not rotations, labels out
    of [0, 1]) raises ``ValueError`` naming the key and the shape expected; an unreadable file
    :class:`~ifg_warp.hand.GraspFileError`.
    """
    name_info = None
    if isinstance(path_or_dict, (str, os.PathLike)):
        name_info = parse_get_a_grip_filename(path_or_dict)
        data = load_get_a_grip(path_or_dict)
    elif isinstance(path_or_dict, Mapping):
        data = path_or_dict
    else:
        raise ValueError(f"path_or_dict must be a Get a Grip dict or a path to its .npy file, got "
                         f"{type(path_or_dict).__name__}")
    if hand is None:
        hand = str(np.asarray(data["hand"]).reshape(()).item()) if "hand" in data else "leap_hand_right"
    if not isinstance(hand, str) or not hand:
        raise ValueError(f"hand must be a non-empty hand name, got {hand!r}")
    missing = [k for k in REQUIRED_KEYS if k not in data]
    if missing:
        raise ValueError(f"Get a Grip data lacks {missing} (needs trans (N, 3), rot (N, 3, 3), joint_angles (N, J))")
    if "joint_names" in data:
        names = np.asarray(data["joint_names"])
        if names.ndim != 1 or names.dtype.kind not in "UO":
            raise ValueError(f"joint_names must be a 1-D list of names, got {names!r}")
        order = check_joint_order([str(n) for n in names])
    else:
        order = check_joint_order(joint_order if joint_order is not None else GET_A_GRIP_LEAP_JOINT_ORDER)
    J = len(order)
    trans = _array(data, "trans", (None, 3), "(N, 3) [m]")
    n = trans.shape[0]
    rot = _array(data, "rot", (n, 3, 3), f"({n}, 3, 3)")
    _check_rotations(rot, "rot")
    q = _array(data, "joint_angles", (n, J), f"({n}, {J}) [rad] in the order {order}")
    pre = _array(data, "pregrasp_joint_angles", (n, J), f"({n}, {J})") if "pregrasp_joint_angles" in data else q
    sq = _array(data, "squeeze_joint_angles", (n, J), f"({n}, {J})") if "squeeze_joint_angles" in data else q
    meta = {}
    if "meta" in data:
        try:
            meta = json.loads(str(np.asarray(data["meta"]).reshape(()).item()))
        except (TypeError, ValueError) as e:
            raise ValueError(f"meta must be a JSON object string: {e}") from e
        if not isinstance(meta, dict):
            raise ValueError(f"meta must be a JSON object, got {type(meta).__name__}")
    meta["source"] = "get_a_grip"
    code = data.get("object_code", name_info[0] if name_info else None)
    if code is not None:
        meta["object"] = str(np.asarray(code).reshape(()).item())
    lab = {}
    for k in LABEL_KEYS:
        if k in data:
            lab[k] = _array(data, k, (n,), f"({n},) in [0, 1]")
            _check_label(lab[k], k, n)
    if lab:
        meta["labels"] = {k: v.tolist() for k, v in lab.items()}
    if "grasp_orientations" in data:
        go = _array(data, "grasp_orientations", (n, None, 3, 3), f"({n}, F fingers, 3, 3)")
        _check_rotations(go, "grasp_orientations")
        meta["grasp_orientations"] = go.tolist()
    if object_scale is None:
        if "object_scale" in data:
            s = np.asarray(data["object_scale"])
            if s.size != 1 or s.dtype.kind not in "iuf":
                raise ValueError(f"object_scale must be one number, got {data['object_scale']!r}")
            object_scale = s.reshape(()).item()
        else:
            object_scale = name_info[1] if name_info else 1.0
    object_scale = check_float(object_scale, "object_scale", positive=True)
    T_or = np.zeros((n, 4, 4))
    T_or[:, :3, :3], T_or[:, :3, 3], T_or[:, 3, 3] = rot, trans, 1.0
    if root_to_palm is not None:
        T_or = T_or @ check_transform(root_to_palm, "root_to_palm")[None]
    return GraspSet(hand, order, T_or[:, :3, 3].copy(), T_or[:, :3, :3].copy(), q.copy(), np.array(pre),
                    np.array(sq), object_scale, meta)


def save_get_a_grip(path, data: dict) -> None:
    """Write ``data`` as Get a Grip does (``np.save`` of a dict: a *pickled* .npy), atomically."""
    save_npy_dict(path, data)


def load_get_a_grip(path) -> dict:
    """Read a Get a Grip .npy dict. It is a pickle: load only files you trust.

    A file that cannot be read (missing, truncated, not a .npy, not a dict) raises
    :class:`~ifg_warp.hand.GraspFileError` naming the file."""
    return load_npy_dict(path, "Get a Grip", "trans, rot, joint_angles")
