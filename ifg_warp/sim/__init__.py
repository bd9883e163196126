"""Simulation evaluation of grasps in Newton: Lift and Pick & Shake, smooth labels, filtering.

Protocol (per trial; times and sizes in :class:`SimCfg`, by group: ``protocol``, ``object``, ``success``, ...):

1. The hand (the project's LEAP URDF, box colliders) is placed at the grasp's wrist pose with the fingers
   at ``pregrasp_q``; the object is a free rigid body at rest in its mesh frame (z up, gravity -z). A
   geometric check flags trials whose hand boxes already penetrate the object more than
   ``success.start_penetration_tol`` ("start_collision": the trial is still simulated but counts as failed).
   With ``protocol.rest_time`` > 0 the hand then holds that pose while the free bodies rest under gravity.
2. Close: finger PD targets move linearly pregrasp -> grasp (``protocol.close_time``), then grasp -> squeeze
   (``squeeze_time``). Unless ``object.gravity_during_close``, the object's weight is cancelled by an external
   force during closing (it floats, as if on a support that adapts to any approach direction; Get a Grip
   uses a table instead: set ``object.table_height`` and ``object.gravity_during_close=True`` for that).
3. Gravity on, ``settle_time``; the object pose in the palm frame at the start of this phase is the reference.
4. Task motion of the wrist (world frame):
   * ``lift``: raise ``lift_height`` in ``lift_time`` (smooth-step), hold ``hold_time``;
   * ``pick_shake``: ``shake_cycles`` sine cycles of amplitude ``shake_amplitude`` at ``shake_frequency`` along
     each of ``shake_axes`` in turn, then hold ``hold_time``, after a lift. With ``protocol.order="sequential"`` (the
     default, Get a Grip's order: lift, then the optional shake) that lift is the Lift task itself: one run per
     trial gives both verdicts, Lift at the end of its hold (the same steps as a Lift-only run, so the same
     outcome) and Pick & Shake at the end. ``protocol.order="separate"`` runs Pick & Shake on its own, raising only
     ``shake_lift_height`` in ``shake_lift_time`` before the shakes.
5. Success: from the reference on, the object's centre-of-mass position in the palm frame never moves more
   than ``success.max_pos_change`` and its orientation relative to the palm never turns more than ``max_rot_change``,
   no NaN, and no start collision. Failure reasons (:class:`Failure`): ``start_collision``, ``nan``,
   ``dropped`` (final position change > ``drop_distance``), ``slipped_pos``, ``slipped_rot``.

Smooth label (IFG / Get a Grip): the mean success over the grasp itself and ``perturbations`` copies whose
grasp and squeeze joint targets get seeded Gaussian noise (``joint_noise_std``), clipped to the joint limits.

Backends: CPU -> MuJoCo C (``SolverMuJoCo(use_mujoco_cpu=True)``), trials packed into one world in batches
of ``backend.cpu_batch_size``; CUDA -> MuJoCo Warp, one Newton world per trial (batches of ``gpu_batch_size``).
The step loop is device-resident on both: the schedule is uploaded once, Warp kernels
(``ifg_warp.kernels.sim_schedule``) write the PD targets of step k from a device step counter and track the object
pose in the palm frame on the device, results come back once per batch. On CUDA the steps are replayed from
a captured CUDA graph (``SimCfg.backend.cuda_graph``, ``graph_steps``); ``gpu_iterations`` / ``gpu_ls_iterations``
set MuJoCo Warp's solver effort independently of the CPU defaults.
"""

# the stage
from ..enums import Failure
from .config import BackendCfg, ContactCfg, DriveCfg, ObjectCfg, PhysicsCfg, ProtocolCfg, SimCfg, SuccessCfg
from .evaluation import evaluate, filter_grasps
from .result import EvalResult

# its parts
from .collision import object_pieces, object_pieces_for
from .known_cases import box_cage_grasp
from .scene import HandObjectTemplate, SceneLayout, Surroundings
from .scene_cache import clear_scene_cache
from .timeline import TASKS, schedule, task_runs
from .verdicts import trial_verdicts

__all__ = [
    "SimCfg", "PhysicsCfg", "ContactCfg", "ObjectCfg", "DriveCfg", "ProtocolCfg", "SuccessCfg", "BackendCfg",
    "evaluate", "filter_grasps", "EvalResult", "Failure",
    "object_pieces", "object_pieces_for", "box_cage_grasp", "HandObjectTemplate", "SceneLayout", "Surroundings",
    "clear_scene_cache",
    "TASKS", "schedule", "task_runs", "trial_verdicts",
]
