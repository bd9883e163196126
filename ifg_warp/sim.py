"""Simulation evaluation of grasps in Newton: Lift and Pick & Shake, smooth labels, filtering.

Protocol (per trial; times and sizes in :class:`SimCfg`):

1. The hand (the project's LEAP URDF, box colliders) is placed at the grasp's wrist pose with the fingers
   at ``pregrasp_q``; the object is a free rigid body at rest in its mesh frame (z up, gravity -z). A
   geometric check flags trials whose hand boxes already penetrate the object more than
   ``start_penetration_tol`` ("start_collision": the trial is still simulated but counts as failed).
2. Close: finger PD targets move linearly pregrasp -> grasp (``close_time``), then grasp -> squeeze
   (``squeeze_time``). Unless ``gravity_during_close``, the object's weight is cancelled by an external
   force during closing (it floats, as if on a support that adapts to any approach direction; Get a Grip
   uses a table instead: set ``table_height`` and ``gravity_during_close=True`` for that).
3. Gravity on, ``settle_time``; the object pose in the palm frame at the start of this phase is the reference.
4. Task motion of the wrist (world frame):
   * ``lift``: raise ``lift_height`` in ``lift_time`` (smooth-step), hold ``hold_time``;
   * ``pick_shake``: ``shake_cycles`` sine cycles of amplitude ``shake_amplitude`` at ``shake_frequency`` along
     each of ``shake_axes`` in turn, then hold ``hold_time``, after a lift. With ``protocol="sequential"`` (the
     default, Get a Grip's order: lift, then the optional shake) that lift is the Lift task itself: one run per
     trial gives both verdicts, Lift at the end of its hold (the same steps as a Lift-only run, so the same
     outcome) and Pick & Shake at the end. ``protocol="separate"`` runs Pick & Shake on its own, raising only
     ``shake_lift_height`` in ``shake_lift_time`` before the shakes.
5. Success: from the reference on, the object's centre-of-mass position in the palm frame never moves more
   than ``max_pos_change`` and its orientation relative to the palm never turns more than ``max_rot_change``,
   no NaN, and no start collision. Failure reasons (:class:`Failure`): ``start_collision``, ``nan``,
   ``dropped`` (final position change > ``drop_distance``), ``slipped_pos``, ``slipped_rot``.

Smooth label (IFG / Get a Grip): the mean success over the grasp itself and ``perturbations`` copies whose
grasp and squeeze joint targets get seeded Gaussian noise (``joint_noise_std``), clipped to the joint limits.

Backends: CPU -> MuJoCo C (``SolverMuJoCo(use_mujoco_cpu=True)``), trials packed into one world in batches
of ``cpu_batch_size``; CUDA -> MuJoCo Warp, one Newton world per trial (batches of ``gpu_batch_size``).
The step loop is device-resident on both: the schedule is uploaded once, Warp kernels
(``ifg_warp.kernels.sim``) write the PD targets of step k from a device step counter and track the object
pose in the palm frame on the device, results come back once per batch. On CUDA the steps are replayed from
a captured CUDA graph (``SimCfg.cuda_graph``, ``graph_steps``); ``gpu_iterations`` / ``gpu_ls_iterations``
set MuJoCo Warp's solver effort independently of the CPU defaults.
"""

from __future__ import annotations

import time
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from enum import Enum

import numpy as np

from .grasps import GraspSet

TASKS = ("lift", "pick_shake")


class Failure(str, Enum):
    """Per-trial outcome (``str`` values are stored in :class:`EvalResult.reason`)."""

    SUCCESS = "success"
    START_COLLISION = "start_collision"
    NAN = "nan"
    DROPPED = "dropped"
    SLIPPED_POS = "slipped_pos"
    SLIPPED_ROT = "slipped_rot"


@dataclass
class SimCfg:
    """All constants of the evaluation (SI units). Defaults are compared with Get a Grip (Isaac Gym,
    60 Hz x 2 substeps, object density 500, LEAP friction raised to 5, close over 15 steps = 0.25 s, lift
    0.2 m, shake +-3 cm along x/y/z, success: pose change vs palm < 0.1 m and < 45 deg, 5 noisy trials)
    and DexGraspBench (MuJoCo 250 Hz, elliptic cones, impratio 10, mu 0.6, object 0.1 kg, < 5 cm / < 15 deg).
    """

    # --- integration / contact (MuJoCo) ---
    #: time step [s] (250 Hz as DexGraspBench; Get a Grip 120 Hz effective). 2 ms (500 Hz) was the default until
    #: session 9: on CPU (9 objects x 48 raw grasps) 4 ms keeps Lift at 79 % and 98 % of the Lift / 96 % of the
    #: P&S verdicts, P&S 69-70 % instead of 73-74 % (docs/bench/sim_success_cpu_dt4_s8.json), and every
    #: calibration case of the tests holds at both; a trial costs half the steps (GPU trials/s x 1.8)
    dt: float = 0.004
    cone: str = "elliptic"  #: friction cone ("elliptic" avoids pyramidal friction creep, MuJoCo #3328)
    impratio: float = 10.0  #: frictional/normal impedance ratio (DexGraspBench: 10)
    iterations: int = 50  #: MuJoCo solver iterations
    ls_iterations: int = 20  #: MuJoCo line-search iterations
    solver: str = "newton"  #: MuJoCo constraint solver
    integrator: str = "implicitfast"  #: implicit in the PD damping -> stable stiff servos
    condim: int | None = 4  #: MuJoCo contact dimensionality (3 = sliding, 4 = + torsional friction)
    ccd_iterations: int | None = None  #: MuJoCo convex-collision (GJK/EPA) iterations; None = MuJoCo's 35
    #: MuJoCo constraint-solver tolerance (relative cost improvement that stops the iterations); None = MuJoCo's 1e-8
    #: (MuJoCo Warp, float32, raises it to 1e-6 itself). On MuJoCo Warp every world iterates until the slowest converges.
    tolerance: float | None = None
    #: [m] contact detection distance of every shape (Newton's ``rigid_gap``; Newton's default 0.1 m). MuJoCo generates
    #: contacts for pairs closer than this and keeps only the touching ones in the solver: at 0.1 m MuJoCo C computed
    #: ~540 contacts per mug trial per step, 2-8 of them active; 5 mm is 5x the motion of a step here and makes a CPU
    #: step 1.5-3.4x faster. With MuJoCo's soft default contacts (0.02 s) the gap changed outcomes (box-cage P&S 100 %
    #: at 0.1 m, 66-81 % at 2-50 mm); with ``contact_timeconst`` 0.01 s the cage holds at both and the mesh objects'
    #: success is the same at 5 mm and 0.1 m (docs/bench/sim_agreement_solref*_cpu.json, sim_agreement_gap*_cpu.json).
    contact_gap: float = 0.005
    #: [s] MuJoCo contact time constant (every geom's solref, damping ratio 1); None = MuJoCo's 0.02 s (10 steps), under
    #: which caged boxes sank 10-48 mm into the fingers during the shakes. 0.01 s = 5 steps (MuJoCo's floor is 2).
    contact_timeconst: float | None = 0.01
    hand_friction: float = 1.0  #: Coulomb mu of the hand boxes (MuJoCo takes the max of the pair)
    object_friction: float = 1.0  #: Coulomb mu of the object (DexGraspBench 0.6; Get a Grip 5 on LEAP)
    # --- object ---
    object_density: float = 500.0  #: [kg/m^3] (Get a Grip: 500)
    object_mass: float | None = None  #: [kg] overrides the density when set (DexGraspBench: 0.1)
    decompose: str = "auto"  #: convex decomposition: "auto" (when concave), "always", "never"
    #: coacd concavity threshold: 0.05 gave the knife ONE hull of 1.44x its volume (raw-grasp Lift 44 -> 62 %
    #: at 0.02 on 16 grasps, CPU); 0.02 keeps hull volume within ~0-18 % on the built-in objects
    decompose_threshold: float = 0.02
    decompose_max_hulls: int = 32  #: coacd max convex hulls
    #: vertices MuJoCo keeps of each convex piece's hull (its ``maxhullvert``; None = Newton's 64); convex collision
    #: (GJK/EPA over the hull vertices) is most of a real object's MuJoCo Warp step
    hull_max_vertices: int | None = None
    table_height: float | None = None  #: z of a static table top in the object frame [m]; None = no table
    gravity_during_close: bool = False  #: if False, the object's weight is cancelled while the hand closes
    # --- hand drives (LEAP: Dynamixel XC330, 0.95 N*m) ---
    finger_ke: float = 3.0  #: finger position gain [N*m/rad] (LEAP sim/hardware use ~3 for Kp in these units)
    finger_kd: float = 0.1  #: finger velocity gain [N*m*s/rad]
    finger_effort: float = 0.95  #: finger torque limit [N*m] (URDF effort)
    finger_armature: float = 0.001  #: rotor inertia [kg*m^2] (stabilises the light links)
    finger_damping: float = 0.01  #: passive joint damping [N*m*s/rad] (URDF value overridden)
    finger_friction: float = 0.0  #: joint dry friction [N*m] (URDF value overridden)
    wrist_ke_lin: float = 5000.0  #: wrist D6 translational gain [N/m]
    wrist_kd_lin: float = 300.0  #: [N*s/m]
    wrist_ke_ang: float = 500.0  #: wrist D6 rotational gain [N*m/rad]
    wrist_kd_ang: float = 20.0  #: [N*m*s/rad]
    wrist_armature: float = 0.01  #: wrist D6 armature [kg or kg*m^2]
    hand_gravcomp: bool = True  #: MuJoCo gravity compensation on the hand links (the arm carries the hand)
    # --- schedule [s] ---
    #: "sequential" (Get a Grip's order): one run per trial; Lift is judged at the end of its hold, Pick & Shake
    #: continues from there with the shakes (lifted ``lift_height``). "separate": one run per task, Pick & Shake
    #: lifting only ``shake_lift_height`` before shaking. Sequential simulates the shared close/squeeze/lift
    #: once: the Lift outcomes are identical to separate runs (tested), P&S is judged over lift + shake.
    protocol: str = "sequential"
    close_time: float = 0.25  #: pregrasp -> grasp (Get a Grip: 15 steps at 60 Hz)
    squeeze_time: float = 0.15  #: grasp -> squeeze
    settle_time: float = 0.15  #: gravity on, wrist still
    lift_height: float = 0.20  #: [m] (Get a Grip, DexGraspNet 2.0: 0.2 m)
    lift_time: float = 0.5
    hold_time: float = 0.3
    shake_lift_height: float = 0.05  #: [m] "lift a little" before shaking (``protocol="separate"`` only)
    shake_lift_time: float = 0.25  #: (``protocol="separate"`` only)
    shake_amplitude: float = 0.03  #: [m] (Get a Grip: +-3 cm)
    shake_frequency: float = 2.5  #: [Hz] (peak acceleration 7.4 m/s^2 at 3 cm)
    shake_cycles: int = 1  #: cycles per axis
    shake_axes: tuple = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))  #: world axes shaken in turn
    # --- success thresholds ---
    max_pos_change: float = 0.05  #: [m] COM displacement in the palm frame (DexGraspBench 5 cm; Get a Grip 10 cm)
    max_rot_change: float = 30.0  #: [deg] rotation relative to the palm (DexGraspBench 15; Get a Grip 45)
    drop_distance: float = 0.10  #: [m] final displacement classed as "dropped" (Get a Grip's 10 cm limit)
    start_penetration_tol: float = 0.003  #: [m] deeper hand-object overlap at placement = start_collision
    #: [m] spacing of the object-surface samples of the start-collision check (besides the pieces' vertices;
    #: ``sim_scene.piece_check_points``); None = vertices only (missed thin parts inside finger boxes)
    start_check_spacing: float | None = 0.002
    # --- smooth label ---
    joint_noise_std: float = 0.05  #: [rad] noise on grasp and squeeze joint targets of perturbed trials
    seed: int = 0
    # --- backend / batching ---
    backend: str = "auto"  #: "auto" (MuJoCo C on CPU, MuJoCo Warp on CUDA), "mujoco_c", "mujoco_warp"
    #: MuJoCo Warp contacts per world (pooled over the worlds; broadphase pairs count against it too). None =
    #: 64 + 16 per convex piece of the object (:func:`gpu_capacity`): Newton's estimate (48) overflowed the
    #: broadphase on every mug (32 pieces) and spoon trial (H100, session 7).
    nconmax: int | None = None
    #: MuJoCo Warp constraint rows per world. None = 512 (:func:`gpu_capacity`): Newton's estimate (64) overflowed
    #: on the mug and spoon (elliptic cones: 3 rows per contact, plus joint-limit rows).
    njmax: int | None = None
    cpu_batch_size: int = 32  #: trials packed into one MuJoCo C world
    cpu_workers: int = 1  #: CPU processes (MuJoCo C is single-threaded: one per core scales ~linearly)
    gpu_batch_size: int = 4096  #: Newton worlds per MuJoCo Warp batch
    copy_spacing: float = 2.0  #: [m] grid spacing of packed CPU copies (> hand + object + motion)
    record_every: int = 5  #: steps between pose checks
    # --- MuJoCo Warp (GPU) speed knobs; the MuJoCo C backend ignores them ---
    gpu_iterations: int | None = None  #: MuJoCo Warp solver iterations (None = ``iterations``)
    gpu_ls_iterations: int | None = None  #: MuJoCo Warp line-search iterations (None = ``ls_iterations``)
    #: MuJoCo Warp constraint-Jacobian layout: "sparse", "dense" or "auto" (MuJoCo's rule: sparse above 32 DoFs; hand
    #: + wrist + object have 28, so dense). The same equations in another layout (another kernel set), a pure speed
    #: knob: on an H200 the sparse box-cage step is 10.0 ms against dense 16.6 ms at 12,288 worlds (the dense cone
    #: Hessian's atomics were 42 % of a step), docs/bench/sim_seq2ms_*_h200.json.
    gpu_jacobian: str = "sparse"
    cuda_graph: bool = True  #: on CUDA, capture ``graph_steps`` steps into one CUDA graph and replay it
    graph_steps: int = 10  #: steps per captured graph (even: the two state buffers swap back)
    gpu_iteration_warnings: bool = False  #: let MuJoCo Warp printf "solver/linesearch iterations limit reached"
    #: (per world and step; a flood with reduced iterations; the limits are an accuracy knob, not an error)

    def __post_init__(self) -> None:
        for name in ("dt", "close_time", "lift_time", "shake_frequency", "max_pos_change", "max_rot_change",
                     "drop_distance", "copy_spacing", "finger_effort", "contact_gap"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"SimCfg.{name} must be positive, got {v}")
        for name in ("squeeze_time", "settle_time", "hold_time", "shake_lift_time", "joint_noise_std",
                     "start_penetration_tol", "lift_height", "shake_lift_height", "shake_amplitude"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"SimCfg.{name} must be >= 0, got {v}")
        for name, what in (("contact_timeconst", "time [s]"), ("tolerance", "number"),
                           ("start_check_spacing", "spacing [m]")):
            v = getattr(self, name)
            if v is not None and not (np.isfinite(v) and v > 0):
                raise ValueError(f"SimCfg.{name} must be None or a positive {what}, got {v}")
        if self.protocol not in ("sequential", "separate"):
            raise ValueError(f"SimCfg.protocol must be 'sequential' or 'separate', got {self.protocol!r}")
        if self.cone not in ("elliptic", "pyramidal"):
            raise ValueError(f"SimCfg.cone must be 'elliptic' or 'pyramidal', got {self.cone!r}")
        if self.gpu_jacobian not in ("auto", "dense", "sparse"):
            raise ValueError(f"SimCfg.gpu_jacobian must be 'auto', 'dense' or 'sparse', got {self.gpu_jacobian!r}")
        if self.backend not in ("auto", "mujoco_c", "mujoco_warp"):
            raise ValueError(f"SimCfg.backend must be 'auto', 'mujoco_c' or 'mujoco_warp', got {self.backend!r}")
        if self.cpu_batch_size < 1 or self.gpu_batch_size < 1 or self.record_every < 1 or self.cpu_workers < 1:
            raise ValueError("SimCfg batch sizes and record_every must be >= 1")
        for name in ("gpu_iterations", "gpu_ls_iterations", "nconmax", "njmax", "ccd_iterations"):
            v = getattr(self, name)
            if v is not None and (int(v) != v or v < 1):
                raise ValueError(f"SimCfg.{name} must be None or a positive integer, got {v}")
        if self.hull_max_vertices is not None and (int(self.hull_max_vertices) != self.hull_max_vertices
                                                   or self.hull_max_vertices < 4):
            raise ValueError(f"SimCfg.hull_max_vertices must be None or an integer >= 4, got {self.hull_max_vertices}")
        if int(self.graph_steps) != self.graph_steps or self.graph_steps < 2 or self.graph_steps % 2:
            raise ValueError(f"SimCfg.graph_steps must be an even integer >= 2, got {self.graph_steps}")
        self.shake_axes = tuple(tuple(float(x) for x in a) for a in self.shake_axes)


@dataclass
class EvalResult:
    """Outcome of :func:`evaluate` for B grasps, T tasks and 1 + d trials each (trial 0 = the grasp itself).

    Attributes:
        tasks: the T task names.
        success: (B, T, 1+d) bool.
        reason: (B, T, 1+d) str, a :class:`Failure` value.
        label: (B, T) float in [0, 1], the smooth label (mean of ``success`` over trials).
        pos_change: (B, T, 1+d) max COM displacement in the palm frame after the reference [m].
        rot_change: (B, T, 1+d) max rotation relative to the palm after the reference [deg].
        start_penetration: (B,) deepest hand-object overlap at placement [m].
        palm_rise: (B, T, 1+d) world-z rise of the palm from placement to the end of the trial [m]
            (checks that the wrist really moved: ~``lift_height``; ~``shake_lift_height`` for Pick & Shake with
            ``protocol="separate"``). For a sequential run's Lift verdict: the rise at the end of the lift hold.
        trial_grasp_q / trial_squeeze_q: (B, 1+d, J) joint targets used per trial [rad].
        joint_names: order of the J joints.
        settings: SimCfg as a dict plus backend/device/timing info; on MuJoCo Warp also ``capacity_overflow_runs``
            (trial runs in which MuJoCo Warp dropped contacts or constraint rows: their verdicts are unreliable and
            ``evaluate`` warns; raise ``SimCfg.nconmax`` / ``njmax``), ``overflow_bits`` (``mujoco_warp.OverflowType``
            flags OR-ed over every step and trial, iteration limits included) and the ``naconmax`` / ``njmax`` used.
    """

    tasks: tuple
    success: np.ndarray
    reason: np.ndarray
    label: np.ndarray
    pos_change: np.ndarray
    rot_change: np.ndarray
    start_penetration: np.ndarray
    palm_rise: np.ndarray
    trial_grasp_q: np.ndarray
    trial_squeeze_q: np.ndarray
    joint_names: list
    settings: dict = field(default_factory=dict)

    def task_index(self, task: str) -> int:
        if task not in self.tasks:
            raise ValueError(f"task {task!r} was not evaluated; tasks are {self.tasks}")
        return self.tasks.index(task)

    def labels(self, task: str) -> np.ndarray:
        """(B,) smooth label of ``task``."""
        return self.label[:, self.task_index(task)]

    def to_npz(self, path) -> None:
        import json
        import os

        tmp = f"{path}.tmp.npz"
        np.savez(tmp, tasks=np.array(self.tasks), success=self.success, reason=self.reason.astype(str),
                 label=self.label, pos_change=self.pos_change, rot_change=self.rot_change,
                 start_penetration=self.start_penetration, palm_rise=self.palm_rise, trial_grasp_q=self.trial_grasp_q,
                 trial_squeeze_q=self.trial_squeeze_q, joint_names=np.array(self.joint_names),
                 settings=np.array(json.dumps(self.settings, default=str)))
        os.replace(tmp, path)


# ----------------------------------------------------------------------------------------------
# schedule
# ----------------------------------------------------------------------------------------------

def _smoothstep(x):
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3 - 2 * x)


def _smoothstep_d(x):
    inside = (x > 0) & (x < 1)
    return np.where(inside, 6 * x * (1 - x), 0.0)


def schedule(task: str, cfg: SimCfg) -> dict:
    """Per-step schedule of one simulated run: finger blend, wrist displacement (world) and velocity, flags.

    ``task="lift"``: close, squeeze, settle, lift, hold. ``task="pick_shake"``: the same up to the lift
    (``protocol="sequential"``: the full lift and its hold; ``"separate"``: ``shake_lift_height`` in
    ``shake_lift_time``), then one shake per axis and a hold.

    Returns dict with ``n_steps``, ``s_close`` (T,) in [0,1] pregrasp->grasp, ``s_squeeze`` (T,) grasp->squeeze,
    ``disp`` (T,3) [m], ``vel`` (T,3) [m/s], ``gravity`` (T,) bool (object weight acts), ``ref_step`` (the
    reference pose is taken after it), ``lift_end_step`` (last step of the lift + hold phase: the Lift verdict
    of a sequential run; -1 when the run has no full lift) and ``t`` (T,) [s].
    """
    if task not in TASKS:
        raise ValueError(f"unknown task {task!r}; choose from {TASKS}")
    dt = cfg.dt
    t_close = cfg.close_time + cfg.squeeze_time
    t_ref = t_close  # the reference pose is taken when gravity switches on (end of closing)
    full_lift = task == "lift" or cfg.protocol == "sequential"
    if full_lift:
        lift_h, lift_T, t_lifted = cfg.lift_height, cfg.lift_time, cfg.lift_time + cfg.hold_time
    else:
        lift_h, lift_T = cfg.shake_lift_height, max(cfg.shake_lift_time, 1e-9)
        t_lifted = cfg.shake_lift_time
    per_axis = cfg.shake_cycles / cfg.shake_frequency
    t_move0 = t_close + cfg.settle_time
    n_lift = int(np.ceil((t_move0 + t_lifted) / dt))  # the steps of a Lift-only run
    if full_lift:  # the shakes start after the Lift run's last step, so that its steps are replayed exactly
        t_lifted = n_lift * dt - t_move0
    t_motion = t_lifted if task == "lift" else t_lifted + per_axis * len(cfg.shake_axes) + cfg.hold_time
    n = n_lift if task == "lift" else int(np.ceil((t_move0 + t_motion) / dt - 1e-9))
    t = (np.arange(n) + 1) * dt  # time at the end of each step
    s_close = np.clip(t / cfg.close_time, 0, 1)
    s_squeeze = np.clip((t - cfg.close_time) / cfg.squeeze_time, 0, 1) if cfg.squeeze_time > 0 else (t >= cfg.close_time).astype(float)
    tm = t - t_move0  # motion time
    disp = np.zeros((n, 3))
    vel = np.zeros((n, 3))
    x = tm / lift_T
    disp[:, 2] = lift_h * _smoothstep(x)
    vel[:, 2] = lift_h * _smoothstep_d(x) / lift_T
    if task == "pick_shake":
        w = 2 * np.pi * cfg.shake_frequency
        for k, ax in enumerate(cfg.shake_axes):
            ax = np.asarray(ax, float)
            ax = ax / max(np.linalg.norm(ax), 1e-12)
            ts = tm - t_lifted - k * per_axis
            on = (ts > 0) & (ts < per_axis)
            disp += (on * cfg.shake_amplitude * np.sin(w * np.where(on, ts, 0)))[:, None] * ax
            vel += (on * cfg.shake_amplitude * w * np.cos(w * np.where(on, ts, 0)))[:, None] * ax
    gravity = np.ones(n, bool) if cfg.gravity_during_close else (t > t_close)
    ref_step = int(np.searchsorted(t, t_ref - 1e-12))
    # the last step of a Lift-only run: a sequential run's Lift verdict is taken there
    lift_end_step = n_lift - 1 if full_lift else -1
    return dict(n_steps=n, s_close=s_close, s_squeeze=s_squeeze, disp=disp, vel=vel, gravity=gravity,
                ref_step=ref_step, lift_end_step=lift_end_step, t=t)


def task_runs(tasks, cfg: SimCfg) -> list:
    """The simulated runs per trial for ``tasks``: [(schedule task, [(task index, verdict)])], verdict
    ``"final"`` (end of the run) or ``"lift_end"`` (the Lift verdict inside a sequential Pick & Shake run)."""
    tasks = tuple(tasks)
    if cfg.protocol == "sequential" and "pick_shake" in tasks:
        verdicts = [(tasks.index("pick_shake"), "final")]
        if "lift" in tasks:
            verdicts.insert(0, (tasks.index("lift"), "lift_end"))
        return [("pick_shake", verdicts)]
    return [(t, [(i, "final")]) for i, t in enumerate(tasks)]


# ----------------------------------------------------------------------------------------------
# evaluation
# ----------------------------------------------------------------------------------------------

def _rot_angle_deg(Ra: np.ndarray, Rb: np.ndarray) -> np.ndarray:
    """Angle of Ra^T Rb per row [deg]."""
    tr = np.einsum("nij,nij->n", Ra, Rb)
    return np.degrees(np.arccos(np.clip((tr - 1) / 2, -1.0, 1.0)))


def _rel_pose(body_q: np.ndarray, palm: np.ndarray, obj: np.ndarray, com: np.ndarray):
    """Object COM position (n,3) and rotation (n,3,3) in the palm frame."""
    from .sim_scene import _quat_to_mat

    pp, Rp = body_q[palm, :3], _quat_to_mat(body_q[palm, 3:])
    po, Ro = body_q[obj, :3], _quat_to_mat(body_q[obj, 3:])
    c = po + np.einsum("nij,nj->ni", Ro, com)
    p_rel = np.einsum("nji,nj->ni", Rp, c - pp)
    R_rel = np.einsum("nji,njk->nik", Rp, Ro)
    return p_rel, R_rel


def _resolve_device(device):
    from . import _wp

    return _wp.device(device)


def _iteration_limit_bits() -> int | None:
    """MuJoCo Warp's overflow bits for reaching the solver / line-search iteration limits (an accuracy knob, not
    dropped data), or None when this mujoco_warp has another layout."""
    try:
        import mujoco_warp

        ot = mujoco_warp.OverflowType
        return int(ot.ITERATIONS | ot.LS_ITERATIONS)
    except Exception:
        return None


def _quiet_iteration_warnings(solver) -> None:
    """Clear MuJoCo Warp's printf warnings for reaching the solver / line-search iteration limits (the
    overflow bits are still recorded); capacity overflows (contacts, constraint rows) keep warning."""
    mjw_model = getattr(solver, "mjw_model", None)
    bits = _iteration_limit_bits()
    if mjw_model is None or bits is None:  # another mujoco_warp layout: keep its warnings
        return
    try:
        mjw_model.opt.warn_overflow = int(mjw_model.opt.warn_overflow) & ~bits
    except Exception:  # no such option in this layout: keep its warnings
        pass


# Fields that put_data allocates with wp.empty (no defined values): their shapes are grown, their values not compared.
_PUT_DATA_UNDEFINED = frozenset({"contact.geomcollisionid"})
# Fields whose values count worlds: put_data's formula for n worlds with k start contacts and `size` rows, checked
# against the one- and two-world Data before it is used for nworld.
_PUT_DATA_WORLD_INDEXED = {
    "contact.worldid": lambda n, k, size: np.pad(np.repeat(np.arange(n), k), (0, size - n * k)),
    "nacon": lambda n, k, size: np.full(size, n * k),
}


class _NotTiled(Exception):
    """put_data's layout for two worlds is not the one-world layout repeated: this Data is not grown."""


def _grow_worlds(one, two, nworld: int, ncon: int, grown: dict, prefix: str = "") -> None:
    """Grow ``one`` (a MuJoCo Warp dataclass from ``put_data(nworld=1)``) in place to ``nworld`` worlds, using ``two``
    (the same call with ``nworld=2``) to tell per-world content from shared: an array that is the same in both is
    kept; one whose leading size doubles is repeated ``nworld`` times on its device, as a whole (per-world arrays) or
    as its first ``ncon`` rows then the rest (the contact arrays: the start state's contacts of every world, then
    the free rows); an int that doubles is scaled (``nworld``, ``naconmax``...). The two-world Data must be exactly
    that repetition of the one-world Data, else :class:`_NotTiled`. ``grown`` maps ids of grown arrays (aliases
    stay aliases)."""
    import dataclasses

    import warp as wp

    for f in dataclasses.fields(one):
        u, v = getattr(one, f.name), getattr(two, f.name)
        name = prefix + f.name
        if isinstance(u, wp.array):
            if not isinstance(v, wp.array):
                raise _NotTiled(name)
            if id(u) not in grown:
                grown[id(u)] = _grow_array(u, v, nworld, ncon, name)
            setattr(one, f.name, grown[id(u)])
        elif dataclasses.is_dataclass(u) and not isinstance(u, type):
            _grow_worlds(u, v, nworld, ncon, grown, name + ".")
        elif isinstance(u, (int, np.integer)) and not isinstance(u, (bool, np.bool_)):
            if v == 2 * u != 0:
                setattr(one, f.name, type(u)(u * nworld))
            elif v != u:
                raise _NotTiled(name)
        elif u is None or v is None or isinstance(u, (bool, float, str, tuple, np.generic)):
            if type(u) is not type(v) or u != v:
                raise _NotTiled(name)
        else:  # no other kind of field in MuJoCo Warp 3.17's Data: unknown layout
            raise _NotTiled(name)


def _grow_array(u, v, nworld: int, ncon: int, name: str):
    """``u`` (one world) grown to ``nworld`` worlds on its device, or ``u`` itself when it is shared (see
    :func:`_grow_worlds`)."""
    import warp as wp

    same = u.shape == v.shape
    doubled = len(u.shape) >= 1 and u.shape[1:] == v.shape[1:] and v.shape[0] == 2 * u.shape[0] > 0
    if u.dtype != v.dtype or not (same or doubled) or not (u.is_contiguous and v.is_contiguous):
        raise _NotTiled(name)
    rows = u.shape[0] * (1 if same else nworld)
    if name in _PUT_DATA_WORLD_INDEXED:
        rule = _PUT_DATA_WORLD_INDEXED[name]
        for n, w in ((1, u), (2, v)):
            if not np.array_equal(rule(n, ncon, w.shape[0]), w.numpy()):
                raise _NotTiled(name)
        return wp.array(rule(nworld, ncon, rows), dtype=u.dtype, device=u.device)
    a = u.numpy()
    k = ncon if name.startswith("contact.") and not same else 0  # rows repeated per world before the rest
    if name not in _PUT_DATA_UNDEFINED:
        ref = a if same else np.concatenate([a[:k], a[:k], a[k:], a[k:]])
        if ref.tobytes() != np.ascontiguousarray(v.numpy()).tobytes():
            raise _NotTiled(name)
    if same:
        return u
    out = wp.empty((rows,) + tuple(u.shape[1:]), dtype=u.dtype, device=u.device)
    row = u.size // u.shape[0]
    _repeat_into(out, u, 0, 0, k * row, nworld)
    _repeat_into(out, u, nworld * k * row, k * row, u.size - k * row, nworld)
    if hasattr(u, "_is_batched"):
        out._is_batched = u._is_batched
    return out


def _repeat_into(out, src, dst_off: int, src_off: int, count: int, reps: int) -> None:
    """``out[dst_off : dst_off + reps * count] = src[src_off : src_off + count]`` repeated, flat elements, on the
    device: one copy, then log2(reps) doubling copies within ``out``."""
    import warp as wp

    if count <= 0:
        return
    wp.copy(out, src, dest_offset=dst_off, src_offset=src_off, count=count)
    done, total = count, count * reps
    while done < total:
        k = min(done, total - done)
        wp.copy(out, out, dest_offset=dst_off + done, src_offset=dst_off, count=k)
        done += k


@contextmanager
def _lean_put_data():
    """While active, ``mujoco_warp.put_data`` (which ``SolverMuJoCo`` calls once, for all worlds) builds the Data
    of one world and of two on the host and grows the one-world Data to ``nworld`` worlds on the device, instead of
    tiling every per-world array on the host and copying it over (1.6 GB at 12,288 box-cage worlds: the sparse
    Jacobian alone 2 x 0.4 GB; ``benchmarks/bench_scene_build.py --solver``; H100 host at 12,288 worlds: solver
    construction 1.48 -> 0.47 s). The two-world Data decides what is per world (:func:`_grow_worlds`); where it is not
    a repetition of the one-world Data that this knows, ``put_data`` runs as it is. The result is the same Data,
    array for array (``tests/test_sim.py``). Yields a dict counting the calls grown (``"grown"``) and run as they
    are (``"as_is"``)."""
    import mujoco_warp

    orig = mujoco_warp.put_data
    info = {"grown": 0, "as_is": 0}

    def put_data(mjm, mjd, nworld=1, *args, **kw):
        if not args and nworld > 2:  # positional sizes are not Newton's call
            one = orig(mjm, mjd, 1, **kw)
            try:
                _grow_worlds(one, orig(mjm, mjd, 2, **kw), int(nworld), int(mjd.ncon), {})
                info["grown"] += 1
                return one
            except _NotTiled:
                pass
        info["as_is"] += 1
        return orig(mjm, mjd, nworld, *args, **kw)

    mujoco_warp.put_data = put_data
    try:
        yield info
    finally:
        mujoco_warp.put_data = orig


def _capacity_overflow_mask() -> int:
    """MuJoCo Warp overflow bits that mean dropped contacts / constraint rows: every bit but the iteration limits
    (every bit when the layout is unknown)."""
    bits = _iteration_limit_bits()
    return ~0 if bits is None else ~bits


# Warp graphs: capture CUDA steps by default; CPU graphs (Warp APIC replay, MuJoCo Warp only) are a test
# hook of the capture code path on machines without a GPU.
_CPU_GRAPH_CAPTURE = False


def solver_options(cfg: SimCfg, n_pieces: int, *, use_cpu: bool) -> dict:
    """Keyword arguments of ``newton.solvers.SolverMuJoCo`` besides the iteration counts, for one backend:
    contact model and integrator from ``cfg``; on MuJoCo Warp also the buffer sizes (:func:`gpu_capacity`) and
    the Jacobian layout (``gpu_jacobian``)."""
    kw = dict(use_mujoco_cpu=use_cpu, separate_worlds=not use_cpu, solver=cfg.solver, integrator=cfg.integrator,
              cone=cfg.cone, impratio=cfg.impratio, use_mujoco_contacts=True)
    if cfg.ccd_iterations is not None:
        kw["ccd_iterations"] = int(cfg.ccd_iterations)
    if cfg.tolerance is not None:
        kw["tolerance"] = float(cfg.tolerance)
    if not use_cpu:
        kw.update(gpu_capacity(cfg, n_pieces))
        kw["jacobian"] = cfg.gpu_jacobian
    return kw


def gpu_capacity(cfg: SimCfg, n_pieces: int) -> dict:
    """MuJoCo Warp buffer sizes per world: ``SimCfg.nconmax`` / ``njmax`` where set, else sized by the object's
    convex pieces (every piece is a broadphase candidate against every finger box near it)."""
    ncon = int(cfg.nconmax) if cfg.nconmax is not None else 64 + 16 * int(n_pieces)
    nj = int(cfg.njmax) if cfg.njmax is not None else 512
    return {"nconmax": ncon, "njmax": nj}


class _Batch:
    """One batch of trials: model, solver, per-step control, pose tracking; reusable for further tasks and,
    with :meth:`load`, for further batches of trials of the same size (MuJoCo Warp and MuJoCo C).

    Everything per step runs on the model's device (``ifg_warp.kernels.sim``): the schedule is uploaded once,
    a 1-element step counter selects the step, ``sim_targets`` writes the PD targets and the weight
    compensation, ``sim_track`` updates per-trial pose-change maxima (and the sequential Lift snapshot),
    ``sim_advance`` increments the counter. With MuJoCo Warp on CUDA (``SimCfg.cuda_graph``), ``graph_steps``
    such steps are captured into a CUDA graph and replayed; the graphs are kept (every buffer they touch is
    reused in place), so later tasks and batches replay them without a new capture. The step results come
    back to the host once, at the end of :meth:`run`.
    """

    def __init__(self, template, wrist_pos, wrist_rot, pre_q, grasp_q, squeeze_q, cfg, device, use_cpu):
        import newton
        import warp as wp

        self.cfg = cfg
        self.use_cpu = use_cpu
        self.template = template
        self.model, self.layout = template.build(wrist_pos, wrist_rot, pre_q, separate_worlds=not use_cpu,
                                                 device=device)
        m, L = self.model, self.layout
        if use_cpu:
            iters, ls_iters = cfg.iterations, cfg.ls_iterations
        else:
            iters = cfg.iterations if cfg.gpu_iterations is None else cfg.gpu_iterations
            ls_iters = cfg.ls_iterations if cfg.gpu_ls_iterations is None else cfg.gpu_ls_iterations
        self.iterations, self.ls_iterations = int(iters), int(ls_iters)
        with _lean_put_data():
            self.solver = newton.solvers.SolverMuJoCo(
                m, iterations=self.iterations, ls_iterations=self.ls_iterations,
                **solver_options(cfg, len(template.pieces), use_cpu=use_cpu))
        if not use_cpu and not cfg.gpu_iteration_warnings:
            _quiet_iteration_warnings(self.solver)
        self.ctl = m.control()
        self.s0, self.s1 = m.state(), m.state()
        self._s_start = self.s0  # every run starts on this buffer: one captured graph per task for any step parity
        n = L.n
        dev = m.device
        # wrist dofs == wrist coords (D6: one coord per dof); finger dof index == coord index - copy shift
        self.wrist_dofs = (np.arange(n)[:, None] * L.dofs_per_copy + (L.wrist_coords[0] - 0)[None]).reshape(-1)
        body_mass = m.body_mass.numpy()
        self.com = m.body_com.numpy()[L.object_body].astype(np.float64)
        i32 = lambda a: wp.array(np.ascontiguousarray(a, dtype=np.int32), dtype=wp.int32, device=dev)  # noqa: E731
        self.d_finger_coords = i32(L.finger_coords)
        self.d_wrist_coords = i32(L.wrist_coords[:, :3])
        self.d_wrist_dofs = i32(self.wrist_dofs.reshape(n, 6)[:, :3])
        self.d_object_body = i32(L.object_body)
        self.d_palm_body = i32(L.palm_body)
        self.d_weight = wp.array((body_mass[L.object_body] * 9.81).astype(np.float32), dtype=wp.float32, device=dev)
        self.d_com = wp.array(self.com, dtype=wp.vec3d, device=dev)
        # per-trial drive data (assigned in place by later loads)
        J = L.finger_coords.shape[1]
        self.d_pre, self.d_dpg, self.d_dgs = (wp.zeros((n, J), dtype=wp.float64, device=dev) for _ in range(3))
        self.d_rot_t = wp.zeros(n, dtype=wp.mat33d, device=dev)
        # tracking state (zeroed per run)
        self.d_step = wp.zeros(1, dtype=wp.int32, device=dev)
        self.d_p_ref = wp.zeros(n, dtype=wp.vec3d, device=dev)
        self.d_R_ref = wp.zeros(n, dtype=wp.mat33d, device=dev)
        self.d_max_dp, self.d_max_dr, self.d_last_dp = (wp.zeros(n, dtype=wp.float64, device=dev) for _ in range(3))
        self.d_nan = wp.zeros(n, dtype=wp.int32, device=dev)
        self.d_snap = wp.zeros((n, 5), dtype=wp.float64, device=dev)
        # MuJoCo Warp's per-world overflow bits (mujoco_warp.OverflowType): Newton clears them before every step,
        # so ``sim_overflow`` ORs each step's into a per-run total (None on MuJoCo C)
        ovf = None if use_cpu else getattr(getattr(self.solver, "mjw_data", None), "overflow", None)
        ok = ovf is not None and ovf.ndim == 1 and ovf.shape[0] == n and ovf.dtype == wp.int32
        self.d_overflow_step = ovf if ok else None  # another layout: no check rather than a failing launch
        self.d_overflow = None if self.d_overflow_step is None else wp.zeros(n, dtype=wp.int32, device=dev)
        self.overflow = None
        self._scheds = {}  # task -> (schedule dict, device arrays)
        self._graphs = {}  # (task, id(s0)) -> captured graph
        self.stepped = False
        self.capture_s = 0.0
        self._set_trials(wrist_pos, wrist_rot, pre_q, grasp_q, squeeze_q)

    def _set_trials(self, wrist_pos, wrist_rot, pre_q, grasp_q, squeeze_q):
        m, L = self.model, self.layout
        self.R = np.asarray(wrist_rot)
        # constant parts of the targets: initial coords, wrist D6 offsets 0 (angles stay 0), velocities 0
        self._tgt_q0 = m.joint_q.numpy().astype(np.float32).copy()
        self._tgt_q0[L.wrist_coords.reshape(-1)] = 0.0
        pre64 = np.asarray(pre_q, np.float64)
        self.d_pre.assign(pre64)
        self.d_dpg.assign(np.asarray(grasp_q, np.float64) - pre64)
        self.d_dgs.assign(np.asarray(squeeze_q, np.float64) - np.asarray(grasp_q, np.float64))
        self.d_rot_t.assign(np.ascontiguousarray(self.R.transpose(0, 2, 1), np.float64))

    def load(self, wrist_pos, wrist_rot, pre_q, grasp_q, squeeze_q):
        """Replace the batch's trials (same count) without rebuilding the model or the solver: new wrist
        frames and start coordinates in the model, the solver notified; the next :meth:`set_task` resets."""
        import newton

        self.template.place(self.model, self.layout, wrist_pos, wrist_rot, pre_q)
        self.solver.notify_model_changed(newton.ModelFlags.JOINT_PROPERTIES)
        if self.use_cpu:
            # MuJoCo C: Newton 1.8 writes the new joint frames into its MuJoCo Warp mirror only; the native model
            # (one world of packed copies) takes them from there (the body and joint frames, nothing else moves)
            mj, mjw = self.solver.mj_model, self.solver.mjw_model
            for name in ("body_pos", "body_quat", "jnt_pos", "jnt_axis"):
                getattr(mj, name)[:] = getattr(mjw, name).numpy()[0]
        self._set_trials(wrist_pos, wrist_rot, pre_q, grasp_q, squeeze_q)

    def set_task(self, task: str):
        """Prepare a run of ``task``'s schedule: states at the start pose, MuJoCo's solver buffers cleared
        (``SolverMuJoCo.reset``: warm-start, applied forces), schedule on the device, tracking zeroed."""
        import newton
        import warp as wp

        m, cfg = self.model, self.cfg
        dev = m.device
        self.task = task
        if self.s0 is not self._s_start:  # an odd number of steps swapped the buffers: start on the same one again
            self.s0, self.s1 = self.s1, self.s0
        if self.stepped:  # clear what the solver kept from the previous run (warm-start, applied forces)
            self.solver.reset(self.s0)
        newton.eval_fk(m, m.joint_q, m.joint_qd, self.s0)
        for s in (self.s0, self.s1):
            if s.body_f is not None:
                s.body_f.zero_()
        self.ctl.joint_target_q.assign(self._tgt_q0)
        self.ctl.joint_target_qd.zero_()
        self.body_q0 = self.s0.body_q.numpy().copy()
        if task not in self._scheds:  # uploaded once per task and kept: captured graphs read these buffers
            sc = schedule(task, cfg)
            f64 = lambda a: wp.array(np.ascontiguousarray(a, dtype=np.float64), dtype=wp.float64, device=dev)  # noqa: E731
            arrays = dict(
                s_close=f64(sc["s_close"]), s_squeeze=f64(sc["s_squeeze"]),
                disp=wp.array(np.asarray(sc["disp"], np.float64), dtype=wp.vec3d, device=dev),
                vel=wp.array(np.asarray(sc["vel"], np.float64), dtype=wp.vec3d, device=dev),
                gravity=wp.array(np.asarray(sc["gravity"], bool).astype(np.int32), dtype=wp.int32, device=dev))
            self._scheds[task] = (sc, arrays)
        self.sched, self.d_sched = self._scheds[task]
        for a in (self.d_step, self.d_p_ref, self.d_R_ref, self.d_max_dp, self.d_max_dr, self.d_last_dp, self.d_nan,
                  self.d_snap):
            a.zero_()
        self.graph_used = False
        self.graph_error = None
        self.capture_s = 0.0
        self.step_s = 0.0
        if self.d_overflow is not None:
            self.d_overflow.zero_()

    # -- one simulation step, no host data: targets(k) -> solver -> track(k) -> k += 1 ----------------------
    def _step(self):
        import warp as wp

        from .kernels import sim as K

        cfg, sc, L, dev, a = self.cfg, self.sched, self.layout, self.model.device, self.d_sched
        n = L.n
        nst = int(sc["n_steps"])
        fa = self.s0.body_f if self.s0.body_f is not None else self.s1.body_f
        fb = self.s1.body_f if self.s1.body_f is not None else fa
        wp.launch(K.sim_targets, dim=n, device=dev,
                  inputs=[self.d_step, nst, a["s_close"], a["s_squeeze"], a["disp"], a["vel"], a["gravity"],
                          self.d_pre, self.d_dpg, self.d_dgs, self.d_finger_coords, self.d_rot_t, self.d_wrist_coords,
                          self.d_wrist_dofs, self.d_object_body, self.d_weight],
                  outputs=[self.ctl.joint_target_q, self.ctl.joint_target_qd, fa, fb])
        self.solver.step(self.s0, self.s1, self.ctl, None, cfg.dt)
        self.s0, self.s1 = self.s1, self.s0
        wp.launch(K.sim_track, dim=n, device=dev,
                  inputs=[self.d_step, nst, int(sc["ref_step"]), int(sc["lift_end_step"]), int(cfg.record_every),
                          self.s0.body_q, int(L.bodies_per_copy), self.d_palm_body, self.d_object_body, self.d_com],
                  outputs=[self.d_p_ref, self.d_R_ref, self.d_max_dp, self.d_max_dr, self.d_last_dp, self.d_nan,
                           self.d_snap])
        if self.d_overflow is not None:
            wp.launch(K.sim_overflow, dim=n, device=dev, inputs=[self.d_overflow_step], outputs=[self.d_overflow])
        wp.launch(K.sim_advance, dim=1, device=dev, inputs=[self.d_step])
        self.stepped = True

    def _capture(self, n_steps: int):
        """Record ``n_steps`` (even: the s0/s1 swap returns to the same buffers) steps into a Warp graph.
        Returns the graph, or None (with ``graph_error`` set) when capture fails; nothing runs during capture."""
        import warp as wp

        s0, s1 = self.s0, self.s1
        t0 = time.perf_counter()
        try:
            with wp.ScopedCapture(device=self.model.device) as cap:
                for _ in range(n_steps):
                    self._step()
            graph = cap.graph
        except Exception as e:  # capture unsupported here: fall back to uncaptured steps
            self.s0, self.s1 = s0, s1
            self.graph_error = f"{type(e).__name__}: {e}"
            import warnings

            warnings.warn(f"ifg_warp.evaluate: graph capture failed, stepping without it ({self.graph_error})",
                          RuntimeWarning, stacklevel=3)
            return None
        assert self.s0 is s0 and self.s1 is s1
        self.capture_s = time.perf_counter() - t0
        return graph

    def _use_graph(self) -> bool:
        dev = self.model.device
        if self.use_cpu or not self.cfg.cuda_graph:
            return False
        return bool(dev.is_cuda or _CPU_GRAPH_CAPTURE)

    def run(self) -> dict:
        """Run the schedule prepared by :meth:`set_task`; per-trial results as numpy arrays: ``final``
        (max_dp, max_dr, last_dp, nan, palm_rise at the end) and ``lift_end`` (the same at the schedule's
        ``lift_end_step``, when it has one)."""
        import warp as wp

        sc, L = self.sched, self.layout
        nst = int(sc["n_steps"])
        chunk = int(self.cfg.graph_steps)
        t0 = time.perf_counter()
        k = 0
        if self._use_graph() and nst > chunk:
            # the first step runs eagerly (kernel loading, solver lazy set-up, state sync after a reset), then
            # whole captured chunks; the graph of (task, current state buffer) is captured once and replayed
            self._step()
            k = 1
            n_chunks = (nst - k) // chunk
            key = (self.task, id(self.s0))
            graph = self._graphs.get(key)
            if graph is None and n_chunks > 0:
                graph = self._capture(chunk)
                if graph is not None:
                    self._graphs[key] = graph
            if graph is not None:
                self.graph_used = True
                for _ in range(n_chunks):
                    wp.capture_launch(graph)
                k += n_chunks * chunk
        for _ in range(k, nst):
            self._step()
        wp.synchronize_device(self.model.device)
        self.step_s = time.perf_counter() - t0 - self.capture_s
        bq = self.s0.body_q.numpy()
        z0 = self.body_q0[L.palm_body, 2]
        self.overflow = None if self.d_overflow is None else self.d_overflow.numpy().astype(np.int64)
        out = {"final": dict(max_dp=self.d_max_dp.numpy().copy(), max_dr=self.d_max_dr.numpy().copy(),
                             last_dp=self.d_last_dp.numpy().copy(), nan=self.d_nan.numpy() != 0,
                             palm_rise=np.nan_to_num(bq[L.palm_body, 2] - z0))}
        if sc["lift_end_step"] >= 0:
            sn = self.d_snap.numpy()
            out["lift_end"] = dict(max_dp=sn[:, 0].copy(), max_dr=sn[:, 1].copy(), last_dp=sn[:, 2].copy(),
                                   nan=sn[:, 3] != 0, palm_rise=np.nan_to_num(sn[:, 4] - z0))
        return out


def trial_verdicts(start_penetration: np.ndarray, res: dict, cfg: SimCfg) -> np.ndarray:
    """Failure reason (``Failure`` values) per trial from its start penetration [m] and tracked results
    (``max_dp`` / ``last_dp`` [m], ``max_dr`` [deg], ``nan``): the first that applies of start collision, NaN,
    dropped, slipped (position), slipped (rotation), else success."""
    return np.select([np.asarray(start_penetration) > cfg.start_penetration_tol, np.asarray(res["nan"]).astype(bool),
                      np.asarray(res["last_dp"]) > cfg.drop_distance, np.asarray(res["max_dp"]) > cfg.max_pos_change,
                      np.asarray(res["max_dr"]) > cfg.max_rot_change],
                     [Failure.START_COLLISION.value, Failure.NAN.value, Failure.DROPPED.value,
                      Failure.SLIPPED_POS.value, Failure.SLIPPED_ROT.value], Failure.SUCCESS.value).astype(object)


def _perturbed_targets(grasps: GraspSet, d: int, std: float, lower, upper, seed: int):
    rng = np.random.default_rng(seed)
    B, J = grasps.grasp_q.shape
    noise = rng.normal(0.0, std, size=(B, d + 1, J))
    noise[:, 0] = 0.0
    gq = np.clip(grasps.grasp_q[:, None] + noise, lower, upper)
    sq = np.clip(grasps.squeeze_q[:, None] + noise, lower, upper)
    return gq, sq


def _evaluate_chunk(args):
    """Worker of the multi-process CPU path (top level so that it pickles)."""
    grasps, mesh, tasks, perturbations, cfg, targets = args
    return evaluate(grasps, mesh, tasks=tasks, perturbations=perturbations, cfg=cfg, device="cpu", _targets=targets)


def _evaluate_parallel(grasps, mesh, tasks, perturbations, cfg, gq, sq) -> EvalResult:
    """Split the grasps over ``cfg.cpu_workers`` processes (spawned: no fork of Warp/MuJoCo state), merge."""
    import concurrent.futures as cf
    import dataclasses
    import multiprocessing as mp

    t0 = time.perf_counter()
    B = len(grasps)
    n = min(int(cfg.cpu_workers), B)
    cuts = np.linspace(0, B, n + 1).round().astype(int)
    sub_cfg = dataclasses.replace(cfg, cpu_workers=1)
    mesh_arg = getattr(mesh, "trimesh", mesh)
    jobs = [(grasps.subset(np.arange(a, b)), mesh_arg, tasks, perturbations, sub_cfg, (gq[a:b], sq[a:b]))
            for a, b in zip(cuts[:-1], cuts[1:]) if b > a]
    try:
        with cf.ProcessPoolExecutor(len(jobs), mp_context=mp.get_context("spawn")) as ex:
            parts = list(ex.map(_evaluate_chunk, jobs))
    except cf.process.BrokenProcessPool as e:
        raise RuntimeError(
            "SimCfg.cpu_workers > 1: a worker process died. Spawned workers re-import the calling script, so a "
            "script must guard its entry point with `if __name__ == \"__main__\":` (see the multiprocessing "
            "docs); otherwise use cpu_workers=1") from e
    cat = lambda name: np.concatenate([getattr(p, name) for p in parts])  # noqa: E731
    wall = time.perf_counter() - t0
    settings = dict(parts[0].settings, cpu_workers=len(jobs), n_trials=int(sum(p.settings["n_trials"] for p in parts)),
                    sim_s=float(sum(p.settings["sim_s"] for p in parts)), wall_s=wall)
    settings["trials_per_s"] = settings["n_trials"] / max(wall, 1e-9)
    return EvalResult(parts[0].tasks, cat("success"), cat("reason"), cat("label"), cat("pos_change"), cat("rot_change"),
                      cat("start_penetration"), cat("palm_rise"), cat("trial_grasp_q"), cat("trial_squeeze_q"),
                      list(parts[0].joint_names), settings)


def evaluate(grasps: GraspSet, mesh, *, tasks=TASKS, perturbations: int = 5, cfg: SimCfg | None = None,
             device=None, progress: bool = False, _targets=None) -> EvalResult:
    """Simulate every grasp (and ``perturbations`` noisy copies) on ``mesh`` for each task.

    Args:
        grasps: a :class:`GraspSet` for the LEAP hand; wrist poses are the palm frame (``palm_lower``) in the
            object mesh frame after scaling by ``grasps.object_scale``; joint arrays follow
            ``grasps.joint_names`` (any permutation of the URDF's joints "0".."15").
        mesh: ``trimesh.Trimesh`` or ``ObjectMesh`` (mesh frame, metres, z up = against gravity).
        tasks: subset of ``("lift", "pick_shake")``.
        perturbations: d >= 0 noisy trials per grasp and task (smooth label = mean over 1 + d trials).
        cfg: :class:`SimCfg`.
        device: Warp device; CPU runs MuJoCo C (copies packed into one world), CUDA runs MuJoCo Warp.
        progress: show a progress bar (tqdm) over the simulated trials, with build / step seconds.
    Returns:
        :class:`EvalResult`.
    """
    from .sim_scene import HandObjectTemplate, hull_planes, object_pieces, piece_check_points, start_penetration

    cfg = cfg or SimCfg()
    if not isinstance(grasps, GraspSet):
        raise ValueError(f"grasps must be a GraspSet, got {type(grasps).__name__}")
    tasks = tuple(tasks)
    if not tasks or any(t not in TASKS for t in tasks) or len(set(tasks)) != len(tasks):
        raise ValueError(f"tasks must be distinct names from {TASKS}, got {tasks}")
    if int(perturbations) != perturbations or perturbations < 0:
        raise ValueError(f"perturbations must be a non-negative integer, got {perturbations}")
    perturbations = int(perturbations)
    B, J = grasps.grasp_q.shape
    dev = _resolve_device(device)
    if cfg.backend == "mujoco_c" and dev.is_cuda:
        raise ValueError("SimCfg.backend='mujoco_c' runs on the CPU; pass device='cpu'")
    use_cpu = (not dev.is_cuda) if cfg.backend == "auto" else cfg.backend == "mujoco_c"
    if use_cpu and int(cfg.cpu_workers) > 1 and B > 1 and _targets is None:
        # split before any scene work: each worker decomposes and builds its own scene anyway
        from .hand import load_hand

        hand = load_hand(grasps.hand)
        order = [hand.joint_names.index(n) for n in grasps.joint_names]
        gq, sq = _perturbed_targets(grasps, perturbations, cfg.joint_noise_std, hand.lower[order], hand.upper[order],
                                    cfg.seed)
        return _evaluate_parallel(grasps, mesh, tasks, perturbations, cfg, gq, sq)
    t0 = time.perf_counter()
    pieces = object_pieces(mesh, scale=grasps.object_scale, decompose=cfg.decompose,
                           threshold=cfg.decompose_threshold, max_convex_hull=cfg.decompose_max_hulls)
    planes = hull_planes(pieces)
    check_points = piece_check_points(pieces, cfg.start_check_spacing)
    template = HandObjectTemplate(pieces, cfg, list(grasps.joint_names))
    if _targets is None:
        gq, sq = _perturbed_targets(grasps, perturbations, cfg.joint_noise_std, template.lower, template.upper, cfg.seed)
    else:  # a worker of the multi-process path: the parent drew the perturbations for all grasps
        gq, sq = _targets
    D = perturbations + 1
    T = len(tasks)
    success = np.zeros((B, T, D), bool)
    reason = np.full((B, T, D), Failure.SUCCESS.value, dtype=object)
    pos_change = np.zeros((B, T, D))
    rot_change = np.zeros((B, T, D))
    start_pen = np.zeros(B)
    palm_rise = np.zeros((B, T, D))
    t_build = time.perf_counter() - t0
    batch = cfg.cpu_batch_size if use_cpu else cfg.gpu_batch_size
    # flat trial list: (grasp b, trial k); every trial runs the schedules of ``runs`` (one per trial when
    # sequential), each giving the verdicts of one or two tasks
    bb, kk = np.meshgrid(np.arange(B), np.arange(D), indexing="ij")
    bb, kk = bb.reshape(-1), kk.reshape(-1)
    runs = task_runs(tasks, cfg)
    N = len(bb)
    # One model + solver (and its captured graphs) for all batches, so the batches have one size: ceil(N / batch)
    # equal batches, the last padded with copies of its last trial (results discarded). A build costs 3-5 s at
    # 4k MuJoCo Warp worlds and ~5 s per 32 packed MuJoCo C copies of a 32-piece mug.
    n_batches = int(np.ceil(N / batch))
    size = int(np.ceil(N / n_batches))
    steps_world = 0  # simulated world-steps (trials x steps, padding included)
    t_step = t_capture = t_batch_build = t_pen = 0.0
    batch_steps = 0  # sum over batches of steps (one step advances every trial of a batch)
    padded = 0
    n_captures = 0
    graph_used, graph_errors, solver_iters = [], [], None
    overflow_bits, capacity_overflows = 0, 0  # MuJoCo Warp's overflow flags over all real trials and runs
    capacity_mask = _capacity_overflow_mask()
    pen_done = np.zeros(B, bool)
    run = None
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=N * len(runs), desc=f"simulating {N} trials ({'+'.join(r for r, _ in runs)}, {cfg.protocol})",
                   unit="trial")
    t_loop = time.perf_counter()  # sim_s: builds, start checks, steps and result copies of every batch
    for s in range(0, N, size):
        idx = np.arange(s, min(s + size, N))
        n_real = len(idx)
        if n_real < size:
            idx = np.concatenate([idx, np.full(size - n_real, idx[-1])])
            padded += size - n_real
        b_idx, k_idx = bb[idx], kk[idx]
        trials = (grasps.wrist_pos[b_idx], grasps.wrist_rot[b_idx], grasps.pregrasp_q[b_idx], gq[b_idx, k_idx],
                  sq[b_idx, k_idx])
        ts = time.perf_counter()
        if run is None:
            run = _Batch(template, *trials, cfg, dev, use_cpu)
        else:
            run.load(*trials)
        run.set_task(runs[0][0])
        t_batch_build += time.perf_counter() - ts
        tp = time.perf_counter()
        # start collision (pregrasp placement is the same for all trials of a grasp): first copy per grasp
        todo = [i for i in range(n_real) if not pen_done[b_idx[i]] and (i == 0 or b_idx[i - 1] != b_idx[i])]
        if todo:
            m = run.model
            pen = start_penetration(run.body_q0, m.shape_body.numpy(), m.shape_transform.numpy(),
                                    m.shape_scale.numpy(), run.layout, pieces, planes, copies=todo,
                                    device=m.device, object_points=check_points)  # Warp kernels, model's device
            for i, p in zip(todo, pen):
                start_pen[b_idx[i]] = p
                pen_done[b_idx[i]] = True
        t_pen += time.perf_counter() - tp
        for ri, (rtask, verdicts) in enumerate(runs):
            ts = time.perf_counter()
            if ri > 0:
                run.set_task(rtask)
                t_batch_build += time.perf_counter() - ts
            out = run.run()
            steps_world += run.sched["n_steps"] * run.layout.n
            batch_steps += run.sched["n_steps"]
            t_step += run.step_s
            t_capture += run.capture_s
            n_captures += int(run.capture_s > 0)
            graph_used.append(run.graph_used)
            if run.graph_error:
                graph_errors.append(run.graph_error)
            solver_iters = (run.iterations, run.ls_iterations)
            if run.overflow is not None:
                ob = run.overflow[:n_real]
                overflow_bits |= int(np.bitwise_or.reduce(ob))
                capacity_overflows += int(np.count_nonzero(ob & capacity_mask))
            b, k = b_idx[:n_real], k_idx[:n_real]
            for ti, which in verdicts:
                r_ = {key: np.asarray(v)[:n_real] for key, v in out[which].items()}
                pos_change[b, ti, k], rot_change[b, ti, k] = r_["max_dp"], r_["max_dr"]
                palm_rise[b, ti, k] = r_["palm_rise"]
                r = trial_verdicts(start_pen[b], r_, cfg)
                reason[b, ti, k] = r
                success[b, ti, k] = r == Failure.SUCCESS.value
            if bar is not None:
                bar.update(n_real)
                bar.set_postfix(run=rtask, build_s=f"{t_batch_build:.1f}", steps_s=f"{t_step:.1f}")
    t_sim = time.perf_counter() - t_loop
    if bar is not None:
        bar.close()
    label = success.mean(-1)
    n_trials = B * T * D
    capacity = {}
    if run is not None and not use_cpu:
        d = run.solver.mjw_data
        capacity = dict(naconmax=int(getattr(d, "naconmax", -1)), njmax=int(getattr(d, "njmax", -1)))
    if capacity_overflows:
        import warnings

        warnings.warn(f"ifg_warp.evaluate: MuJoCo Warp ran out of buffer space in {capacity_overflows} trial runs "
                      f"(overflow bits {overflow_bits:#x}, buffers {capacity}); contacts or constraint rows were "
                      "dropped and those verdicts are unreliable: raise SimCfg.nconmax / SimCfg.njmax",
                      RuntimeWarning, stacklevel=2)
    settings = dict(asdict(cfg), backend="mujoco_c" if use_cpu else "mujoco_warp", device=str(dev),
                    n_trials=n_trials, object_pieces=len(pieces), object_mass=float(template.object_mass),
                    setup_s=t_build, sim_s=t_sim, trials_per_s=n_trials / max(t_sim, 1e-9),
                    build_s=t_batch_build, start_check_s=t_pen, step_s=t_step, capture_s=t_capture,
                    batch_steps=batch_steps, protocol_runs=[r for r, _ in runs], batches=n_batches,
                    worlds_per_batch=int(size), padded_trials=padded,
                    sim_world_steps=int(steps_world),
                    step_ms=1e3 * t_step / max(batch_steps, 1), graph_used=bool(graph_used) and all(graph_used),
                    graph_captures=n_captures,
                    graph_errors=graph_errors, solver_iterations=solver_iters[0] if solver_iters else None,
                    solver_ls_iterations=solver_iters[1] if solver_iters else None,
                    overflow_bits=overflow_bits, capacity_overflow_runs=capacity_overflows, **capacity)
    return EvalResult(tasks, success, reason.astype(str), label, pos_change, rot_change, start_pen, palm_rise, gq, sq,
                      list(grasps.joint_names), settings)


def filter_grasps(grasps: GraspSet, result: EvalResult, task: str = "lift", threshold: float = 0.5) -> GraspSet:
    """Grasps whose smooth label for ``task`` is >= ``threshold`` (metadata gains the kept labels)."""
    if len(grasps) != result.label.shape[0]:
        raise ValueError(f"result has {result.label.shape[0]} grasps but the GraspSet has {len(grasps)}")
    if not (0.0 <= threshold <= 1.0):
        raise ValueError(f"threshold must be in [0, 1], got {threshold}")
    lab = result.labels(task)
    keep = np.nonzero(lab >= threshold - 1e-12)[0]
    out = grasps.subset(keep)
    out.meta = dict(out.meta)
    out.meta[f"sim_label_{task}"] = lab[keep].tolist()
    return out


def box_cage_grasp(extents=(0.05, 0.09, 0.05), wrist_rot=None, *, gap: float = 0.004):
    """A known holding case for the LEAP hand: a box under the palm, caged by curled fingers and the thumb.

    The box (``extents`` [m], centred at the origin of its mesh frame) sits ``gap`` below the palm's
    grasping face, centred at palm (-0.02, -0.035) in x/y; pregrasp = fingers straight, thumb swung under the
    palm (joint 12 = 1.6 rad) so nothing touches; grasp = fingers curled (MCP 1.6, PIP 1.6, DIP 1.2) and the
    thumb curled under the box (14 = 1.4, 15 = 1.0); squeeze = grasp + 0.25 rad on the curling joints.
    With ``wrist_rot`` None the palm faces down (gravity pulls the box out of the hand); otherwise the hand
    and the box (whose axes follow the palm's) are both turned by ``wrist_rot`` about the box centre.

    Returns ``(trimesh.Trimesh box, GraspSet with one grasp)``.
    """
    import trimesh

    names = [str(i) for i in (1, 0, 2, 3, 5, 4, 6, 7, 9, 8, 10, 11, 12, 13, 14, 15)]
    ext = np.asarray(extents, np.float64)
    if ext.shape != (3,) or np.any(ext <= 0):
        raise ValueError(f"extents must be 3 positive lengths, got {extents}")
    R = np.eye(3) if wrist_rot is None else np.asarray(wrist_rot, np.float64)
    T = np.eye(4)
    T[:3, :3] = R
    box = trimesh.creation.box(extents=ext, transform=T)  # box axes follow the palm axes
    c_palm = np.array([-0.02, -0.035, -0.036 - ext[2] / 2 - gap])  # box centre in the palm frame
    wrist_pos = -R @ c_palm

    def q(d):
        v = np.zeros(16)
        for k, x in d.items():
            v[names.index(k)] = x
        return v

    curl = {**{f: 1.6 for f in ("1", "5", "9")}, **{f: 1.6 for f in ("2", "6", "10")},
            **{f: 1.2 for f in ("3", "7", "11")}, "12": 1.6, "14": 1.4, "15": 1.0}
    grasp = q(curl)
    pre = q({"12": 1.6})
    squeeze = grasp + 0.25 * np.isin(names, [k for k in curl if k != "12"])
    gs = GraspSet("leap_hand_right", names, wrist_pos[None], R[None], grasp[None], pre[None], squeeze[None],
                  meta={"object": "box_cage", "extents": ext.tolist()})
    return box, gs
