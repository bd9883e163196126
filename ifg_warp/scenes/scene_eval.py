"""Simulated evaluation of grasps in tabletop scenes: Newton with every object present. The target is the simulated
free object (Lift, Pick & Shake as :func:`ifg_warp.evaluate`), the neighbours are free bodies with their convex
pieces, the table the static plane of its top; a hand that starts in a neighbour or below the table fails
(``scene_collision``), and how far each neighbour was moved is reported.

Untouched neighbours stay where they are (within 0.15 mm in the hand-free control trials of 24 random scenes, where
knives and screwdrivers moved 1-7 cm before), for three reasons: the table is a plane, whose MuJoCo contacts hold a
thin convex piece still where a box's top rocks it and can throw it; the scene settling
(:func:`~ifg_warp.scenes.settle_scene`) rests every object on these same convex pieces, not on its hull, on which a
drill or a knife rests in poses that tip over on its pieces; and every trial starts with a rest
(:data:`SCENE_REST_TIME`, ``SimCfg.protocol.rest_time``) in which the hand holds its pregrasp pose while the bodies
come to rest in this model, which differs a little from the settling's (contact settings, body frames): a knife on a
rounded handle still rocks a few degrees in its first 0.3 s. The neighbours' displacement is counted from the end of
the rest.

Frame of the simulation: the target's object frame turned about z only (gravity stays -z): for a target standing
upright (a yaw) that is its object frame, where the grasps already are; a tilted target's mesh and grasps are turned
into the world's orientation, about the target's origin.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from ..hand import GraspSet
from ..sim import EvalResult, SimCfg, Surroundings, evaluate, object_pieces_for

from .meshes import build_scene_mesh
from .scene import TableScene

#: [m] a neighbour moved farther than this (any bounding-box corner) counts as disturbed
DISTURB_THRESHOLD = 0.01
#: [m] a neighbour moved farther than this counts as touched (a brush that moves it less goes unseen)
TOUCH_THRESHOLD = 0.005
#: [s] ``SimCfg.protocol.rest_time`` of a scene's trials: the hand holds its pregrasp pose while every object comes to
#: rest on its convex pieces and the table, before the close; the neighbours' displacement is counted from then
SCENE_REST_TIME = 0.3


@dataclass
class SceneEvalResult:
    """Simulated outcome of B grasps of one scene object, with the neighbours present.

    Attributes:
        eval: the target's :class:`~ifg_warp.sim.EvalResult` (reasons include ``scene_collision``; its
            ``neighbour_displacement`` and ``scene_start_penetration`` are the arrays below).
        target: the grasped object's id; neighbours: the other objects' ids, in scene order.
        displacement: (B, T, 1+d, M) the largest displacement [m] of each neighbour's bounding-box corners during
            each trial.
        start_penetration: (B, M + 1) the hand's deepest start overlap [m] with each neighbour, then below the table.
        disturb_threshold, touch_threshold: [m] the thresholds of ``disturbed`` / ``touched``.
    """

    eval: EvalResult
    target: str
    neighbours: list
    displacement: np.ndarray
    start_penetration: np.ndarray
    disturb_threshold: float = DISTURB_THRESHOLD
    touch_threshold: float = TOUCH_THRESHOLD

    @property
    def disturbed(self) -> np.ndarray:
        """(B, T, 1+d, M) bool: the neighbour moved more than ``disturb_threshold``."""
        return self.displacement > self.disturb_threshold

    @property
    def touched(self) -> np.ndarray:
        """(B, T, 1+d, M) bool: the neighbour moved more than ``touch_threshold`` or the hand started in it. Read
        from motion: a touch that moves a neighbour less than the threshold goes unseen."""
        start = self.start_penetration[:, None, None, :-1] > 0.0
        return (self.displacement > self.touch_threshold) | start

    def summary(self, task: str = "lift") -> dict:
        """Shares over the grasps' own trials (trial 0) of ``task``: success, a disturbed neighbour, a touched
        neighbour, scene collisions; the largest displacement of each neighbour [m]."""
        t = self.eval.task_index(task)
        reason = self.eval.reason[:, t, 0]
        dist = self.displacement[:, t, 0]
        return {"task": task, "n_grasps": int(len(reason)), "success": float(self.eval.success[:, t, 0].mean()),
                "any_neighbour_disturbed": float(self.disturbed[:, t, 0].any(-1).mean()) if dist.size else 0.0,
                "any_neighbour_touched": float(self.touched[:, t, 0].any(-1).mean()) if dist.size else 0.0,
                "scene_collision": float(np.mean(reason == "scene_collision")),
                "max_displacement_m": {n: float(dist[:, j].max(initial=0.0)) for j, n in enumerate(self.neighbours)},
                "disturb_threshold_m": self.disturb_threshold, "touch_threshold_m": self.touch_threshold}


def _transform(tm: trimesh.Trimesh, T: np.ndarray) -> trimesh.Trimesh:
    v = np.asarray(tm.vertices, np.float64) @ T[:3, :3].T + T[:3, 3]
    return trimesh.Trimesh(v, np.asarray(tm.faces), process=False)


def rest_on_table(pieces: list, top: float) -> list:
    """A neighbour's convex pieces (simulation frame) lifted until none reaches below the table top ``top`` [m]:
    convex decompositions bulge out of the mesh by a millimetre or two, and pieces that start inside the table are
    thrown out of it by the contact solver. Pieces above the table are left where they are."""
    low = min(float(np.asarray(p.vertices)[:, 2].min()) for p in pieces)
    if low >= top:
        return pieces
    T = np.eye(4)
    T[2, 3] = top - low
    return [_transform(p, T) for p in pieces]


def simulation_frame(scene: TableScene, target: str) -> np.ndarray:
    """(4, 4) the simulation frame -> world: at the target's origin, turned like the target about z when the target
    stands upright (its z axis within 1e-6 of the world's), else like the world."""
    T = np.asarray(scene.object(target).pose, np.float64)
    F = np.eye(4)
    F[:3, 3] = T[:3, 3]
    R = T[:3, :3]
    if abs(R[2, 2] - 1.0) < 1e-6:
        F[:3, :3] = R
    return F


def evaluate_scene(grasps: GraspSet, scene: TableScene, target: str, *, tasks=("lift",), perturbations: int = 0,
                   cfg: SimCfg | None = None, device=None, disturb_threshold: float = DISTURB_THRESHOLD,
                   touch_threshold: float = TOUCH_THRESHOLD, rest_time: float = SCENE_REST_TIME) -> SceneEvalResult:
    """Simulate ``grasps`` of ``target`` (wrist poses in the target's object frame, e.g. :func:`optimize_scene`'s)
    in ``scene`` with every other object present as a free body and the scene's table.

    Args:
        tasks, perturbations, device: as :func:`ifg_warp.evaluate`.
        cfg: a :class:`~ifg_warp.sim.SimCfg`; its ``object.table_height``, ``object.gravity_during_close`` and
            ``protocol.rest_time`` are set for the scene (the table top; gravity on from the start, the objects rest
            on the table; ``rest_time``).
        disturb_threshold, touch_threshold: [m] (:class:`SceneEvalResult`).
        rest_time: [s] the objects rest this long, the hand still at its pregrasp pose, before the close
            (:data:`SCENE_REST_TIME`): a pose at rest for the scene settling's model may still move a little on the
            evaluation's (a thin knife rocks onto its blade tip); the neighbours' displacement is counted from then.
    """

    if not isinstance(scene, TableScene):
        raise ValueError(f"scene must be a TableScene, got {type(scene).__name__}")
    i = scene.index(target)
    for name, v in (("disturb_threshold", disturb_threshold), ("touch_threshold", touch_threshold),
                    ("rest_time", rest_time)):
        if not (isinstance(v, (int, float)) and np.isfinite(v) and v >= 0):
            raise ValueError(f"{name} must be a finite number >= 0 [{'s' if name == 'rest_time' else 'm'}], got {v!r}")
    cfg = SimCfg() if cfg is None else cfg
    sm = build_scene_mesh(scene, table=False, device=device)
    F = simulation_frame(scene, target)
    F_inv = np.linalg.inv(F)
    to_sim = F_inv @ sm.poses[i]  # target object frame -> simulation frame (a turn only)
    mesh = _transform(sm.objects[i].trimesh, to_sim)
    o = cfg.object
    # decomposed in the object's own frame (disk-cached across scenes), then turned with the mesh
    own = [_transform(p, to_sim) for p in object_pieces_for(sm.objects[i], o, scale=grasps.object_scale)]
    neighbours, names = [], []
    for j, om in enumerate(sm.objects):
        if j == i:
            continue
        pieces = object_pieces_for(om, o)
        neighbours.append([_transform(p, F_inv @ sm.poses[j]) for p in pieces])
        names.append(sm.ids[j])
    tb = scene.table
    top = float(tb.height - F[2, 3])
    neighbours = [rest_on_table(pieces, top) for pieces in neighbours]
    centre = F_inv[:3, :3] @ (np.array([tb.center[0], tb.center[1], tb.height]) - F[:3, 3])
    half = 0.5 * np.asarray(tb.size, np.float64)
    if abs(F[0, 1]) > 1e-9:  # turned about z: a square holding the turned top
        half = np.full(2, np.linalg.norm(half))
    surroundings = Surroundings(neighbours, table_center=tuple(centre), table_half=tuple(half), names=names)
    cfg = cfg.override({"object.table_height": top, "object.gravity_during_close": True,
                        "protocol.rest_time": float(rest_time)})
    g = grasps.transformed(to_sim)
    res = evaluate(g, mesh, tasks=tasks, perturbations=perturbations, cfg=cfg, device=device,
                   surroundings=surroundings, pieces=own)
    return SceneEvalResult(res, target, names, res.neighbour_displacement, res.scene_start_penetration,
                           float(disturb_threshold), float(touch_threshold))
