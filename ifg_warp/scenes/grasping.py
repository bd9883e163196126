"""Grasp optimisation in tabletop scenes: the target object is the grasped object, the table and every other object
are obstacles of the energy (the scene energy).

Frames: the optimiser works in the **target's object frame** (the frame of ``SceneMesh.objects[i]``, where the
region's faces live): the neighbours are moved into it (``T_target^-1 T_neighbour``) and the table top
``z_world = table.height`` becomes the plane ``(R_t^T e_z) . x >= table.height - t_z`` of it. The grasps come back
in that frame, like :func:`ifg_warp.optimize`'s; :func:`grasps_to_world` moves them to the world frame.
"""

from __future__ import annotations

import numpy as np
import trimesh

from ..hand import GraspSet, load_hand
from ..objects import load_object
from ..synthesis import GraspResult, Obstacles, OptimizeCfg, optimize_batch
from .meshes import SceneMesh, build_scene_mesh
from .scene import SceneError, TableScene

def target_pose(scene: TableScene, target: str) -> np.ndarray:
    """(4, 4) the target's object frame -> world (its pose); a :class:`SceneError` naming the scene's ids when the
    scene has no object ``target``."""
    return np.asarray(scene.object(target).pose, np.float64)

def scene_obstacles(scene: TableScene, target: str, *, scene_mesh: SceneMesh | None = None,
                    device=None) -> Obstacles:
    """The obstacles of grasping ``target`` in ``scene``, in the target's object frame: every other object's mesh
    (an ``ObjectMesh`` each) and the table's top plane. ``scene_mesh``: the scene's :class:`SceneMesh` when already
    built (its objects are reused, not reloaded)."""
    i = scene.index(target)
    sm = scene_mesh if scene_mesh is not None else build_scene_mesh(scene, table=False, device=device)
    if list(sm.ids) != scene.ids:
        raise SceneError(f"scene_mesh holds the objects {list(sm.ids)}, the scene {scene.ids}")
    T_inv = np.linalg.inv(sm.poses[i])
    meshes = []
    for j, om in enumerate(sm.objects):
        if j == i:
            continue
        T = T_inv @ sm.poses[j]
        v = np.asarray(om.trimesh.vertices, np.float64) @ T[:3, :3].T + T[:3, 3]

        meshes.append(load_object(trimesh.Trimesh(v, np.asarray(om.trimesh.faces), process=False),
                                  name=sm.ids[j], device=device))
    R, t = sm.poses[i][:3, :3], sm.poses[i][:3, 3]
    normal = R.T @ np.array([0.0, 0.0, 1.0])
    return Obstacles(meshes=meshes, table=(normal, float(scene.table.height - t[2])),
                     name=f"{scene.name}: around {target}")

def optimize_scenes(tasks, *, hand="leap", n_grasps: int | list = 64, cfg: OptimizeCfg | None = None, device=None,
                    seed: int = 0) -> list[GraspResult]:
    """Grasps of several (scene, target) pairs in ONE device batch (:func:`ifg_warp.optimize_batch` with
    ``obstacles``): each target is grasped with its own scene's neighbours and table as penetration terms.

    Args:
        tasks: a list of ``(scene, target)`` or ``(scene, target, region_faces)``: a :class:`TableScene`, the id of
            the object to grasp, and the faces of the region in the target's own mesh
            (``SceneRegionResult.faces``; None = the whole object).
        hand, cfg, device, seed: as :func:`ifg_warp.optimize`; n_grasps: per task (an int or one per task).
    Returns one :class:`GraspResult` per task, in the target's object frame, with ``scene_penetration`` (the hand's
    deepest depth in the neighbours and below the table, dense check). The grasps of a task are those it gets
    alone with the same seed only up to the batch's shared contact resampling draws (see docs/scenes.md).
    """
    if isinstance(tasks, tuple) or not isinstance(tasks, list) or not tasks:
        raise ValueError("tasks must be a non-empty list of (scene, target) or (scene, target, region_faces)")
    meshes, regions, obstacles = [], [], []
    for k, task in enumerate(tasks):
        if not isinstance(task, (tuple, list)) or len(task) not in (2, 3):
            raise ValueError(f"tasks[{k}] must be (scene, target) or (scene, target, region_faces), got {task!r}")
        scene, target = task[0], task[1]
        if not isinstance(scene, TableScene):
            raise ValueError(f"tasks[{k}][0] must be a TableScene, got {type(scene).__name__}")
        if not isinstance(target, str):
            raise ValueError(f"tasks[{k}][1] must be the target's id (a string), got {target!r}")
        i = scene.index(target)
        sm = build_scene_mesh(scene, table=False, device=device)
        meshes.append(sm.objects[i])
        regions.append(task[2] if len(task) == 3 else None)
        obstacles.append(scene_obstacles(scene, target, scene_mesh=sm, device=device))
    results = optimize_batch(meshes, regions, hand=hand, n_grasps=n_grasps, cfg=cfg, device=device, seed=seed,
                             obstacles=obstacles)
    for task, r in zip(tasks, results):
        r.grasps.meta.update(scene=task[0].name, target=task[1], frame="target object frame")
    return results

def optimize_scene(scene: TableScene, target: str, region_faces=None, *, hand="leap", n_grasps: int = 64,
                   cfg: OptimizeCfg | None = None, device=None, seed: int = 0) -> GraspResult:
    """Grasps of the object ``target`` of ``scene`` on its region ``region_faces`` (faces of the target's own mesh,
    e.g. ``scene_region(scene, prompt).faces``; None = the whole object), with the table and every other object as
    penetration terms (:func:`optimize_scenes` with one task). The grasps are in the target's object frame."""
    return optimize_scenes([(scene, target, region_faces)], hand=hand, n_grasps=n_grasps, cfg=cfg, device=device,
                           seed=seed)[0]

def grasps_to_world(grasps: GraspSet, scene: TableScene, target: str) -> GraspSet:
    """``grasps`` of ``target`` (wrist poses in its object frame) with their wrist poses in the world frame."""
    out = grasps.transformed(target_pose(scene, target))
    out.meta = dict(out.meta, frame="world")
    return out

def hand_obstacle_depth(grasps: GraspSet, obstacles: Obstacles, *, joints: str = "grasp",
                        spacing: float = 0.004) -> np.ndarray:
    """(B,) deepest depth [m] of the hand's collision-box surface (samples every ``spacing`` [m]) in ``obstacles``
    (its meshes and below its table; 0 = clear), with the ``joints`` ("grasp", "pregrasp" or "squeeze") of each
    grasp; grasps and obstacles in the same frame. A float64 host check, independent of the optimiser's samples."""
    if joints not in ("grasp", "pregrasp", "squeeze"):
        raise ValueError(f"joints must be 'grasp', 'pregrasp' or 'squeeze', got {joints!r}")
    h = load_hand(grasps.hand)
    order = [list(grasps.joint_names).index(n) for n in h.joint_names]
    q = np.asarray(getattr(grasps, f"{joints}_q"), np.float64)[:, order]
    lp, lr = h.fk_numpy(grasps.wrist_pos, grasps.wrist_rot, q)
    pts, _ = h.points_numpy(lp, lr, h.surface_samples(spacing))
    B, P = pts.shape[:2]
    d = obstacles.distance(pts.reshape(-1, 3)).reshape(B, P)
    return np.maximum(0.0, -d.min(axis=1))
