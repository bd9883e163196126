"""What the viewer shows, independent of the browser: one :class:`ViewUnit` per (object, prompt, scale, seed) with
its grasps, region, contacts and simulation outcomes, the grasp filters, the hand's collision boxes as triangles,
and the text of a grasp's labels and failure reasons.

Frames and units as everywhere in ifg_warp: the object frame of the mesh as loaded, metres, radians.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

#: the hand poses a grasp carries (``GraspSet`` joint arrays), in the order the hand goes through them
POSES = ("pregrasp", "grasp", "squeeze")
#: display names of the simulated tasks
TASK_NAMES = {"lift": "Lift", "pick_shake": "Pick & Shake"}
#: the least smooth label [0-1] a grasp needs to pass a task filter unless told otherwise (``generate``'s default)
DEFAULT_MIN_LABEL = 0.5
#: hand contact candidates this close to the surface [m] are drawn as contacts when a file stores none
NEAR_SURFACE_M = 0.005
#: the quads of a box, as corner indices (corner k has signs (-1)**(bits of k): x = bit 2, y = bit 1, z = bit 0)
_QUAD_TRIANGLES = np.array([[0, 1, 2], [0, 2, 3]])


class ViewerError(ValueError):
    """A path, file or option the viewer cannot show; the message names it."""


@dataclass
class ViewUnit:
    """One object-prompt-scale-seed of a dataset, or the grasps of one grasp file, ready to draw.

    Attributes:
        title: the unit's name in the unit selector ("mug / handle / x1 / seed 0 (4 grasps)").
        info: facts shown above the grasp (object, prompt, region label, unit id, source, ...), strings.
        grasps: the :class:`~ifg_warp.hand.GraspSet` (N grasps; palm pose in the object frame [m], joints [rad]).
        load_object: returns the unit's :class:`~ifg_warp.objects.ObjectMesh` (called once, when first shown).
        region_faces: (F,) face indices of the region in the loaded mesh, or None; region_source: where they came
            from (the shard, region.json, the mesh's part labels).
        contact_points: (N, n, 3) the optimiser's contact points [m], or None (then the hand's contact candidates
            within :data:`NEAR_SURFACE_M` of the surface are drawn).
        tasks: the T simulated tasks (empty when not simulated).
        label: (N, T) smooth labels [0-1], NaN for a grasp that was not simulated; success, reason: (N, T, D)
            per-trial outcome and its :class:`~ifg_warp.enums.Failure` value ("" where not simulated).
        valid: (N,) the optimiser's validity, or None; energy: (N,) its energy, or None; grasp_index: (N,) the
            grasp's index among the grasps optimised for the unit, or None.
        notes: what the viewer could not find (shown in the panel).
    """

    title: str
    info: dict
    grasps: object
    load_object: Callable[[], object]
    region_faces: np.ndarray | None = None
    region_source: str = ""
    contact_points: np.ndarray | None = None
    tasks: tuple = ()
    label: np.ndarray | None = None
    success: np.ndarray | None = None
    reason: np.ndarray | None = None
    valid: np.ndarray | None = None
    energy: np.ndarray | None = None
    grasp_index: np.ndarray | None = None
    notes: list = field(default_factory=list)
    _object: object = field(default=None, repr=False)
    _object_error: str | None = field(default=None, repr=False)

    def __len__(self) -> int:
        return len(self.grasps)

    def object(self):
        """The unit's ObjectMesh (loaded on first call), or None when it cannot be loaded (see :attr:`object_error`)."""
        if self._object is None and self._object_error is None:
            try:
                self._object = self.load_object()
            except (ValueError, OSError) as e:
                self._object_error = " ".join(str(e).split()) or type(e).__name__
        return self._object

    @property
    def object_error(self) -> str | None:
        """Why :meth:`object` returned None (after it was called)."""
        return self._object_error

    @property
    def evaluated(self) -> np.ndarray:
        """(N,) whether each grasp was simulated."""
        if self.label is None or not self.tasks:
            return np.zeros(len(self), bool)
        return np.all(np.isfinite(self.label), axis=1)


def select_grasps(unit: ViewUnit, require=(), min_label: float = DEFAULT_MIN_LABEL, only_valid: bool = False
                  ) -> np.ndarray:
    """Indices of the grasps of ``unit`` that pass every task of ``require`` (smooth label >= ``min_label``; a
    grasp that was not simulated passes none) and, with ``only_valid``, the optimiser's validity check."""
    keep = np.ones(len(unit), bool)
    for task in require:
        if task not in unit.tasks:
            raise ViewerError(f"task {task!r} was not simulated for {unit.title!r}; its tasks are {list(unit.tasks)}")
        lab = unit.label[:, unit.tasks.index(task)]
        keep &= np.isfinite(lab) & (lab >= float(min_label) - 1e-9)
    if only_valid and unit.valid is not None:
        keep &= np.asarray(unit.valid, bool)
    return np.nonzero(keep)[0]


def hand_triangles(hand, wrist_pos, wrist_rot, q) -> tuple[np.ndarray, np.ndarray]:
    """The collision boxes of ``hand`` at one pose (wrist (3,) [m], (3, 3); joints (J,) [rad]) as a triangle
    mesh in the object frame: vertices (24 K, 3) [m] (4 per box face, faces not shared) and faces (12 K, 3)."""
    from ..viz import hand_box_polys

    pos, rot = hand.fk_numpy(np.asarray(wrist_pos)[None], np.asarray(wrist_rot)[None], np.asarray(q)[None])
    quads = np.asarray(hand_box_polys(hand, pos[0], rot[0]))  # (6 K, 4, 3), corners in cyclic order
    faces = (np.arange(len(quads))[:, None, None] * 4 + _QUAD_TRIANGLES[None]).reshape(-1, 3)
    return quads.reshape(-1, 3), faces


def near_surface_contacts(hand, obj, wrist_pos, wrist_rot, q, max_dist: float = NEAR_SURFACE_M) -> np.ndarray:
    """The hand's power contact candidates at one pose that lie within ``max_dist`` [m] of the object's surface
    (signed distance in [-max_dist, max_dist]), (k, 3) in the object frame [m]."""
    pos, rot = hand.fk_numpy(np.asarray(wrist_pos)[None], np.asarray(wrist_rot)[None], np.asarray(q)[None])
    pts, _ = hand.points_numpy(pos, rot, hand.contacts["power"])
    pts = pts[0]
    d = np.asarray(obj.sdf(pts.astype(np.float32), max_dist=max(1.0, 4 * max_dist)).distance, np.float64)
    return pts[np.abs(d) <= max_dist]


def pose_q(grasps, i: int, pose: str) -> np.ndarray:
    """The joint angles (J,) [rad] of grasp ``i`` at ``pose`` (one of :data:`POSES`)."""
    if pose not in POSES:
        raise ViewerError(f"pose {pose!r}: choose one of {', '.join(POSES)}")
    return np.asarray(getattr(grasps, f"{pose}_q")[i])


def grasp_lines(unit: ViewUnit, i: int) -> list[str]:
    """What the panel says about grasp ``i``: its index, the optimiser's verdict and, per simulated task, the
    smooth label and the outcome of every trial (Markdown lines)."""
    head = f"**grasp {i}**" + (f" (optimised grasp {int(unit.grasp_index[i])})" if unit.grasp_index is not None else "")
    lines = [head]
    opt = []
    if unit.valid is not None:
        opt.append("valid" if bool(unit.valid[i]) else "not valid")
    if unit.energy is not None:
        opt.append(f"energy {float(unit.energy[i]):.3g}")
    if opt:
        lines.append("optimiser: " + ", ".join(opt))
    if not unit.tasks:
        lines.append("not simulated")
        return lines
    if not unit.evaluated[i]:
        lines.append("not simulated (" + ", ".join(TASK_NAMES.get(t, t) for t in unit.tasks) + " were run on others)")
        return lines
    for t, task in enumerate(unit.tasks):
        reasons = Counter(str(r) for r in np.asarray(unit.reason[i, t]).reshape(-1))
        verdict = "passed" if bool(np.asarray(unit.success[i, t]).reshape(-1)[0]) else "failed"
        outcomes = ", ".join(f"{r} x{c}" if c > 1 else r for r, c in sorted(reasons.items()))
        lines.append(f"{TASK_NAMES.get(task, task)}: label {float(unit.label[i, t]):.2f}, the grasp itself {verdict}; "
                     f"trials: {outcomes}")
    return lines
