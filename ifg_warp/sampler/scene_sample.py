"""Grasps from a trained sampler for one object of a tabletop scene: :func:`sample_scene_grasps`.

The prompt names the target and its part ("the handle of the mug"); the target's depth cloud is cut out of the
scene's views (:func:`~ifg_warp.sampler.observations.observe_scene`, the neighbours and the table occluding, in the
world frame), the checkpoint samples grasps from it (with the part as its prompt when it was trained with prompts),
and with ``refine_steps`` they are refined on the target's mesh with the table and the neighbours as obstacles
(:func:`~ifg_warp.sampler.refine.refine_grasps`, in the target's object frame) and ranked. A sampler for scene
clouds is trained with ``TrainCfg.yaw_augmentation`` (world-frame clouds at any yaw), on scene units or objects.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class SceneSampleResult:
    """Sampled grasps of a scene's target.

    Attributes:
        grasps: the grasps in the **world frame** (ranked when refined), ``meta["scene"]`` naming the target.
        object_grasps: the same grasps in the target's object frame.
        target, part: the target's id and the part the prompt named.
        target_pose: (4, 4) the target's object frame -> world.
        refined: the :class:`~ifg_warp.synthesis.GraspResult` of the refinement (object frame), or None.
        cloud_points: points of the target the views saw.
    """

    grasps: object
    object_grasps: object
    target: str
    part: str
    target_pose: np.ndarray
    refined: object
    cloud_points: int


def sample_scene_grasps(checkpoint, scene, prompt: str, n: int = 64, *, refine_steps: int = 0, rank: bool = False,
                        device="cpu", seed: int = 0) -> SceneSampleResult:
    """``n`` grasps of the object ``prompt`` names in ``scene`` (a :class:`~ifg_warp.scenes.TableScene`; see the
    module docstring). ``refine_steps`` > 0 (or ``rank``) refines (scores) them on the target with the obstacles;
    ``device`` is the torch device (the views, BPS and refinement run on the matching Warp device)."""
    from ..scenes import build_scene_mesh, grasps_to_world, parse_scene_prompt, scene_obstacles
    from .checkpoint import load_checkpoint
    from .observations import observe_scene
    from .refine import refine_grasps
    from .sample import SampleError, sample_grasps
    from .training import warp_device

    ck = checkpoint if isinstance(checkpoint, dict) else load_checkpoint(checkpoint)
    if ck.get("observation_cfg") is None:
        raise SampleError("this checkpoint holds no observation settings: it cannot observe a scene")
    target, part = parse_scene_prompt(scene, prompt)
    wdev = warp_device(device)
    sm = build_scene_mesh(scene, table=True, device=wdev)
    obs = observe_scene(sm, target, ck["observation_cfg"], seed=seed, device=wdev)
    if len(obs.points) == 0:
        raise SampleError(f"the cameras saw nothing of {target!r}: its neighbours hide it from every view")
    conditioned = ck["model"].prompt_proj is not None
    world = sample_grasps(ck, obs, n, device=device, seed=seed, prompt=part if conditioned else None)
    T = np.asarray(sm.poses[sm.index(target)], np.float64)
    obj_g = world.transformed(np.linalg.inv(T))
    refined = None
    if refine_steps or rank:
        tgt = sm.objects[sm.index(target)]
        try:  # the part's faces by the target's labels (none: the whole target)
            faces = np.flatnonzero(tgt.face_mask(part))
        except (ValueError, KeyError):
            faces = np.zeros(0, np.int64)
        refined = refine_grasps(obj_g, tgt, faces if len(faces) else None, steps=refine_steps,
                                device=wdev, seed=seed, obstacles=scene_obstacles(scene, target, scene_mesh=sm))
        obj_g = refined.grasps
        world = grasps_to_world(obj_g, scene, target)
    meta = {"scene": scene.name, "target": target, "part": part, "prompt": prompt, "target_pose": T.tolist()}
    world.meta = dict(world.meta, scene=meta, frame="world")
    obj_g.meta = dict(obj_g.meta, scene=meta, frame="target object frame")
    return SceneSampleResult(grasps=world, object_grasps=obj_g, target=target, part=part, target_pose=T,
                             refined=refined, cloud_points=int(len(obs.points)))
