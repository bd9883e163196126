"""The grasp container shared by the optimiser, the simulator, the dataset writer and converters.

Frames and units: every pose is the **palm frame** (`palm_lower` link of the hand's URDF) expressed in
the **object mesh frame** (the coordinates of the mesh as given to ``load_object``), in metres.
Joint arrays are in the order of ``joint_names`` (for LEAP: the URDF's kinematic-chain order), radians,
model convention (LEAP real motor angle = model angle + pi).
"""

from __future__ import annotations

import json
import numbers
from dataclasses import dataclass, field

import numpy as np

from .files import GraspFileError, read_json_entry, read_npz, scalar_entry, write_npz_atomic

#: largest deviation of ``wrist_rot`` from a rotation accepted: max |R^T R - I| and |det R - 1|
ROTATION_TOL = 1e-4

_JOINT_ARRAYS = ("grasp_q", "pregrasp_q", "squeeze_q")
_ARRAYS = ("wrist_pos", "wrist_rot") + _JOINT_ARRAYS


class GraspSetError(ValueError):
    """A :class:`GraspSet` field that does not hold what a grasp set needs; the message names the field."""


def _json_default(x):
    """NumPy scalars and arrays as JSON numbers and lists (anything else is not JSON data)."""
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    raise TypeError(f"{type(x).__name__} is not JSON-serialisable")


def meta_json(meta: dict) -> str:
    """``meta`` as a JSON string (NumPy scalars and arrays become numbers and lists)."""
    try:
        return json.dumps(meta, default=_json_default, allow_nan=True)
    except (TypeError, ValueError) as e:
        raise GraspSetError(f"GraspSet.meta must be JSON-serialisable (numbers, strings, lists, dicts): {e}") from e


def _numeric(value, name: str) -> np.ndarray:
    try:
        a = np.asarray(value)
    except ValueError as e:  # ragged nested lists
        raise GraspSetError(f"GraspSet.{name} must be a rectangular array of numbers: {e}") from e
    if a.dtype.kind not in "iuf":
        raise GraspSetError(f"GraspSet.{name} must hold real numbers, got dtype {a.dtype}")
    return a.astype(np.float64)


@dataclass
class GraspSet:
    """A batch of B grasps for one hand on one object (B = 0 is an empty set).

    Every field is checked at construction (:meth:`validate` checks again, e.g. after arrays were edited in
    place); arrays must have their exact shapes (nothing is reshaped), be finite, and ``wrist_rot`` must hold
    rotations: orthonormal with determinant +1 within ``ROTATION_TOL`` (1e-4, max-abs of ``R^T R - I`` and
    ``det R - 1``). A failed check raises :class:`GraspSetError` naming the field.

    Attributes:
        hand: hand name (e.g. ``"leap_hand_right"``), a non-empty string.
        joint_names: names of the J >= 1 joints, distinct strings, order of the joint arrays.
        wrist_pos: (B, 3) palm-frame origin in the object frame [m].
        wrist_rot: (B, 3, 3) palm-frame rotation in the object frame (columns = palm axes).
        grasp_q: (B, J) joint angles at the grasp [rad] (what the optimiser converged to).
        pregrasp_q: (B, J) opened configuration the hand is placed at before closing [rad].
        squeeze_q: (B, J) joint targets past the grasp that make the fingers press [rad].
        object_scale: scale applied to the mesh (1.0 = as loaded), finite and > 0.
        meta: free-form metadata (object name, prompt, seed, energies ...), a JSON-serialisable dict.
    """

    hand: str
    joint_names: list[str]
    wrist_pos: np.ndarray
    wrist_rot: np.ndarray
    grasp_q: np.ndarray
    pregrasp_q: np.ndarray
    squeeze_q: np.ndarray
    object_scale: float = 1.0
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if isinstance(self.hand, np.str_):
            self.hand = str(self.hand)
        names = self.joint_names
        if isinstance(names, str) or not hasattr(names, "__iter__"):
            raise GraspSetError(f"GraspSet.joint_names must be a list of joint names, got {type(names).__name__}")
        names = list(names)
        bad = [n for n in names if not isinstance(n, str)]
        if bad:
            raise GraspSetError(f"GraspSet.joint_names must be strings, got {bad[:3]!r}")
        self.joint_names = [str(n) for n in names]
        for name in _ARRAYS:
            setattr(self, name, _numeric(getattr(self, name), name))
        s = self.object_scale
        if isinstance(s, (bool, np.bool_)) or not isinstance(s, numbers.Real):
            raise GraspSetError(f"GraspSet.object_scale must be a number, got {s!r}")
        self.object_scale = float(s)
        self.validate()

    def validate(self) -> None:
        """Check every field (see the class docstring); raises :class:`GraspSetError` naming the first bad one."""
        if not isinstance(self.hand, str) or not self.hand.strip():
            raise GraspSetError(f"GraspSet.hand must be a non-empty hand name, got {self.hand!r}")
        names = self.joint_names
        if not isinstance(names, list) or not names or not all(isinstance(n, str) and n for n in names):
            raise GraspSetError(f"GraspSet.joint_names must be a non-empty list of non-empty strings, got {names!r}")
        if len(set(names)) != len(names):
            dup = sorted({n for n in names if names.count(n) > 1})
            raise GraspSetError(f"GraspSet.joint_names must be distinct, {dup} repeat")
        for name in _ARRAYS:
            if not isinstance(getattr(self, name), np.ndarray):
                raise GraspSetError(f"GraspSet.{name} must be a NumPy array, got {type(getattr(self, name)).__name__}")
        if self.wrist_pos.ndim != 2 or self.wrist_pos.shape[1] != 3:
            hint = " (one grasp: wrist_pos[None])" if self.wrist_pos.shape == (3,) else ""
            raise GraspSetError(f"GraspSet.wrist_pos must have shape (B, 3), got {self.wrist_pos.shape}{hint}")
        b, j = self.wrist_pos.shape[0], len(names)
        expected = {"wrist_rot": (b, 3, 3), **{n: (b, j) for n in _JOINT_ARRAYS}}
        for name, shape in expected.items():
            got = getattr(self, name).shape
            if got != shape:
                what = "B grasps x 3 x 3" if name == "wrist_rot" else f"B grasps x {j} joint_names"
                raise GraspSetError(f"GraspSet.{name} must have shape {shape} ({what}, B from wrist_pos), got {got}")
        for name in _ARRAYS:
            a = getattr(self, name)
            if not np.all(np.isfinite(a)):
                rows = np.unique(np.nonzero(~np.isfinite(a))[0])[:5].tolist()
                raise GraspSetError(f"GraspSet.{name} contains NaN or inf (grasps {rows})")
        if b:
            R = self.wrist_rot
            ortho = np.abs(np.swapaxes(R, 1, 2) @ R - np.eye(3)).max(axis=(1, 2))
            det = np.abs(np.linalg.det(R) - 1.0)
            bad = np.nonzero((ortho > ROTATION_TOL) | (det > ROTATION_TOL))[0]
            if bad.size:
                k = int(bad[0])
                raise GraspSetError(
                    f"GraspSet.wrist_rot must hold rotation matrices (orthonormal, det +1, within {ROTATION_TOL}); "
                    f"grasps {bad[:5].tolist()} are not (grasp {k}: max |R^T R - I| = {ortho[k]:.3g}, "
                    f"det = {np.linalg.det(R[k]):.6g})")
        s = self.object_scale
        if isinstance(s, bool) or not isinstance(s, numbers.Real) or not np.isfinite(s) or s <= 0:
            raise GraspSetError(f"GraspSet.object_scale must be a finite number > 0, got {s!r}")
        if not isinstance(self.meta, dict):
            raise GraspSetError(f"GraspSet.meta must be a dict, got {type(self.meta).__name__}")
        meta_json(self.meta)

    def __len__(self) -> int:
        return self.wrist_pos.shape[0]

    def subset(self, idx) -> "GraspSet":
        """The grasps ``idx`` (integer indices in ``[0, B)``, or a (B,) boolean mask), in that order."""
        a = np.asarray(idx)
        b = len(self)
        if a.dtype == bool:
            if a.shape != (b,):
                raise GraspSetError(f"subset: a boolean mask must have shape ({b},), got {a.shape}")
            a = np.nonzero(a)[0]
        elif a.size == 0:
            a = a.reshape(0).astype(np.int64)
        elif a.dtype.kind not in "iu":
            raise GraspSetError(f"subset: idx must be integer grasp indices or a boolean mask, got dtype {a.dtype}")
        a = a.reshape(-1) if a.ndim == 0 else a
        if a.ndim != 1:
            raise GraspSetError(f"subset: idx must be a 1-D array of grasp indices, got shape {a.shape}")
        if a.size and (a.min() < 0 or a.max() >= b):
            bad = a[(a < 0) | (a >= b)][:5].tolist()
            raise GraspSetError(f"subset: indices {bad} out of range [0, {b}) for a set of {b} grasps")
        return GraspSet(self.hand, list(self.joint_names), self.wrist_pos[a], self.wrist_rot[a],
                        self.grasp_q[a], self.pregrasp_q[a], self.squeeze_q[a], self.object_scale,
                        dict(self.meta))

    def transformed(self, T) -> "GraspSet":
        """A copy with the wrist poses moved into another frame by the rigid transform ``T`` (4 x 4, this set's
        frame -> the new one): positions ``R p + t`` [m], rotations ``R W``; joints and meta unchanged."""
        T = np.asarray(T, np.float64)
        if T.shape != (4, 4):
            raise GraspSetError(f"transformed: T must be a 4 x 4 rigid transform, got shape {T.shape}")
        R, t = T[:3, :3], T[:3, 3]
        return GraspSet(self.hand, list(self.joint_names), np.asarray(self.wrist_pos, np.float64) @ R.T + t,
                        np.einsum("ij,bjk->bik", R, np.asarray(self.wrist_rot, np.float64)), self.grasp_q.copy(),
                        self.pregrasp_q.copy(), self.squeeze_q.copy(), self.object_scale, dict(self.meta))

    def reorder_joints(self, names: list[str]) -> "GraspSet":
        """Return a copy whose joint arrays follow ``names`` (must be a permutation of ``joint_names``)."""
        if isinstance(names, str) or not hasattr(names, "__iter__"):
            raise GraspSetError(f"joint names must be a list of names, got {type(names).__name__}")
        names = list(names)
        if sorted(map(str, names)) != sorted(self.joint_names) or len(set(map(str, names))) != len(names):
            raise GraspSetError(f"joint names {names} are not a permutation of {self.joint_names}")
        names = [str(n) for n in names]
        perm = [self.joint_names.index(n) for n in names]
        return GraspSet(self.hand, names, self.wrist_pos, self.wrist_rot, self.grasp_q[:, perm],
                        self.pregrasp_q[:, perm], self.squeeze_q[:, perm], self.object_scale, dict(self.meta))

    def to_npz(self, path) -> None:
        """Write without pickle (atomic: tmp file + rename); :meth:`from_npz` reads it back."""
        self.validate()
        write_npz_atomic(path, hand=np.array(self.hand), joint_names=np.array(self.joint_names),
                         wrist_pos=self.wrist_pos, wrist_rot=self.wrist_rot, grasp_q=self.grasp_q,
                         pregrasp_q=self.pregrasp_q, squeeze_q=self.squeeze_q, object_scale=np.array(self.object_scale),
                         meta=np.array(meta_json(self.meta)), frame=np.array("palm_lower in object frame"),
                         units=np.array("m, rad"))

    @classmethod
    def from_npz(cls, path) -> "GraspSet":
        """Read a file written by :meth:`to_npz`; any problem (missing, not an .npz, truncated, missing entries,
        wrong dtypes, damaged meta JSON, pickled entries, contents a GraspSet refuses) raises
        :class:`~ifg_warp.hand.files.GraspFileError` naming the file."""
        entries = {"hand": "str", "joint_names": "str", "object_scale": "float", "meta": "str",
                   **{n: "float" for n in _ARRAYS}}
        z = read_npz(path, "grasp", entries)
        if z["hand"].shape != ():
            raise GraspFileError(f"grasp file {path}: entry 'hand' must be one string, got shape {z['hand'].shape}")
        if z["joint_names"].ndim != 1:
            raise GraspFileError(f"grasp file {path}: entry 'joint_names' must be 1-D, got shape "
                                 f"{z['joint_names'].shape}")
        meta = read_json_entry(z, "meta", path, "grasp")
        scale = scalar_entry(z, "object_scale", path, "grasp")
        try:
            return cls(str(z["hand"]), [str(s) for s in z["joint_names"]], *(z[n] for n in _ARRAYS), scale, meta)
        except GraspSetError as e:
            raise GraspFileError(f"grasp file {path}: {e}") from e
