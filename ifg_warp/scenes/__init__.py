"""Tabletop scenes (the paper's clutter setting): 3-4 objects on a table, prompts that name an object and its part,
regions found among the neighbours.

* :class:`TableScene` (a :class:`Table` and :class:`SceneObject` s, each with an id, a mesh source, a scale and a
  pose) and its file format (:func:`load_scene` / :func:`save_scene`, YAML or JSON; docs/scenes.md);
* :func:`build_scene_mesh`: the objects (and the table) as one mesh in the world frame, with the object and the
  part of every face (:class:`SceneMesh`);
* :func:`random_scene`: random scenes of built-in and real-set objects on resting poses, apart on the table,
  settled in Newton (:func:`settle_scene`; :func:`rest_report` measures how they sit);
* :func:`scene_region`: the useful region of "the handle of the mug" from dome cameras above the table, the
  neighbours occluding, the votes only on the target's faces;
* :func:`optimize_scene` / :func:`optimize_scenes`: grasps of the target with the table and every neighbour as
  penetration terms (the scene energy), several scenes in one device batch;
* :func:`evaluate_scene`: Newton with every object present: the target's Lift, how far each neighbour was moved, a
  hand that starts in a neighbour or below the table failing as ``scene_collision``.
"""

# the scene and its file
from .scene import SceneCfgError, SceneError, SceneObject, Table, TableScene, pose_to_position_quaternion, yaw_quaternion
from .files import SCENE_FORMAT, dump_scene, load_scene, save_scene, scene_from_dict, scene_to_dict

# meshes
from .meshes import TABLE_INDEX, SceneMesh, build_scene_mesh, load_scene_object, object_frame_shift, table_mesh

# generating and settling
from .placement import footprint, footprints_apart, separation
from .settle import RestReport, SettleCfg, SettleResult, rest_report, settle_scene
from .generate import SceneGenCfg, pool_entry, random_scene, rest_rotation

# regions in scenes
from .scene_regions import (OBJECT_SYNONYMS, SceneRegionCfg, SceneRegionResult, TargetSegmenter, parse_scene_prompt,
                            scene_cameras, scene_region)

# grasps in scenes
from .grasping import (grasps_to_world, hand_obstacle_depth, optimize_scene, optimize_scenes, scene_obstacles,
                       target_pose)
from .scene_eval import DISTURB_THRESHOLD, TOUCH_THRESHOLD, SceneEvalResult, evaluate_scene, simulation_frame

# pictures
from .pictures import scene_picture

__all__ = [
    "SceneCfgError", "SceneError", "SceneObject", "Table", "TableScene", "pose_to_position_quaternion",
    "yaw_quaternion",
    "SCENE_FORMAT", "dump_scene", "load_scene", "save_scene", "scene_from_dict", "scene_to_dict",
    "TABLE_INDEX", "SceneMesh", "build_scene_mesh", "load_scene_object", "object_frame_shift", "table_mesh",
    "footprint", "footprints_apart", "separation",
    "RestReport", "SettleCfg", "SettleResult", "rest_report", "settle_scene",
    "SceneGenCfg", "pool_entry", "random_scene", "rest_rotation",
    "OBJECT_SYNONYMS", "SceneRegionCfg", "SceneRegionResult", "TargetSegmenter", "parse_scene_prompt",
    "scene_cameras", "scene_region",
    "grasps_to_world", "hand_obstacle_depth", "optimize_scene", "optimize_scenes", "scene_obstacles", "target_pose",
    "DISTURB_THRESHOLD", "TOUCH_THRESHOLD", "SceneEvalResult", "evaluate_scene", "simulation_frame",
    "scene_picture",
]
