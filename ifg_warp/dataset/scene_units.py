"""Scene units of a dataset (``DatasetCfg.scenes``): (scene file, prompt, seed) -> shard, by the tabletop-scene
pipeline (:mod:`ifg_warp.scenes`): the prompt names the target and its part, the region comes from dome cameras
among the neighbours, the grasps are optimised with the table and the neighbours as obstacles and simulated with
every object present. The shard is the one of an object unit (same fields, the target's **object frame**) plus the
scene's records: ``scene``, ``scene_sha256``, ``target``, ``target_pose`` (target frame -> world, 4 x 4),
``neighbours`` and, when simulated, ``eval/neighbour_displacement`` (K, T, 1+d, M) [m] per kept grasp, trial and
neighbour.
"""

from __future__ import annotations

import time

import numpy as np

from .unit_parts import eval_arrays, grasp_arrays, kept_and_timed, stage_error
from .units import SCENE, Unit

#: the last scene read: (key, (scene, scene mesh, target id))
_scene_cache: dict = {}


def is_scene_unit(unit: Unit) -> bool:
    """Whether the unit comes from ``DatasetCfg.scenes``."""
    return unit.mesh.source.startswith(SCENE)


def load_unit_scene(unit: Unit, device):
    """(scene, its merged mesh with the table, the target's id) of a scene unit; the target is the object the
    unit's prompt names."""
    from ..scenes import build_scene_mesh, load_scene, parse_scene_prompt

    key = (unit.mesh.source, unit.mesh.file_sha256, unit.prompt, str(device))
    if _scene_cache.get("key") == key:
        return _scene_cache["value"]
    scene = load_scene(unit.mesh.source[len(SCENE):])
    target, _ = parse_scene_prompt(scene, unit.prompt)
    value = (scene, build_scene_mesh(scene, table=True, device=device), target)
    _scene_cache.clear()
    _scene_cache.update(key=key, value=value)
    return value


def compute_scene_unit(cfg, unit: Unit, dev) -> tuple:
    """What the shard of a scene unit is assembled from (module docstring; ``work.assemble_shard``'s arguments after
    the device); a stage that fails raises a :class:`~ifg_warp.dataset.unit_parts.UnitError` naming the stage."""
    from ..scenes import SceneRegionCfg, evaluate_scene, optimize_scene, scene_region

    t = {}
    t0 = time.perf_counter()
    try:
        scene, sm, target = load_unit_scene(unit, dev)
    except Exception as e:
        raise stage_error("load", e) from e
    t["load_s"] = time.perf_counter() - t0
    whole = cfg.region == "whole"  # unguided: seeded on the whole target, every face its region
    try:
        if whole:
            label = "whole"
            faces = np.arange(len(sm.objects[sm.index(target)].trimesh.faces), dtype=np.int64)
        elif cfg.segmenter == "geometric":
            raise ValueError("scene units find their part through the target's part labels (segmenter auto or "
                             "labels)")
        else:
            rcfg = SceneRegionCfg(n_views=cfg.n_views, regions=cfg.regions.override(
                {"elevation_deg": SceneRegionCfg().regions.elevation_deg}))
            reg = scene_region(scene, unit.prompt, target=target, cfg=rcfg, device=dev, scene_mesh=sm)
            label, faces = reg.label, np.asarray(reg.faces, np.int64)
    except Exception as e:
        raise stage_error("region", e) from e
    t["region_s"] = time.perf_counter() - t0 - sum(t.values())
    try:
        res = optimize_scene(scene, target, None if whole else faces, n_grasps=cfg.n_grasps,
                             cfg=cfg.optimize.override(progress=False), device=dev, seed=unit.seed)
    except Exception as e:
        raise stage_error("optimize", e) from e
    t["optimize_s"] = time.perf_counter() - t0 - sum(t.values())
    valid = np.asarray(res.valid, bool)
    idx = np.arange(len(valid)) if cfg.keep_invalid else np.flatnonzero(valid)
    sev = ev = None
    if cfg.evaluate and len(idx):
        try:
            sev = evaluate_scene(res.grasps.subset(idx), scene, target, tasks=tuple(cfg.tasks),
                                 perturbations=cfg.perturbations, cfg=cfg.sim, device=dev)
            ev = sev.eval
        except Exception as e:
            raise stage_error("simulate", e) from e
    keep = kept_and_timed(cfg, ev, len(idx), t, t0)
    arrays = grasp_arrays(res, idx, keep)
    arrays["scene_penetration"] = np.asarray(res.scene_penetration, np.float64)[idx[keep]]
    neighbours = [i for i in sm.ids if i != target]
    if cfg.evaluate:
        arrays.update(eval_arrays(cfg, ev, keep, len(res.grasps.joint_names)))
        T, D = len(cfg.tasks), 1 + cfg.perturbations
        arrays["eval/neighbour_displacement"] = (np.zeros((0, T, D, len(neighbours))) if sev is None
                                                 else np.asarray(sev.displacement, np.float64)[keep])
    arrays["region_faces"] = faces
    extra = {"scene": unit.mesh.source[len(SCENE):], "scene_sha256": unit.mesh.file_sha256, "target": target,
             "target_pose": np.asarray(sm.poses[sm.index(target)], np.float64).tolist(), "neighbours": neighbours}
    return res, valid, idx, keep, ev, arrays, t, t0, label, "none" if whole else "labels (scene)", extra
