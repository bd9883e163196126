"""What the simulation stage returns: per-trial outcomes, smooth labels, the settings used."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..enums import Failure  # noqa: F401  (the values of ``EvalResult.reason``)
from ..hand.files import GraspFileError, read_json_entry, read_npz, write_npz_atomic
from .timeline import TASKS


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
            ``protocol.order="separate"``). For a sequential run's Lift verdict: the rise at the end of the lift hold.
        trial_grasp_q / trial_squeeze_q: (B, 1+d, J) joint targets used per trial [rad].
        joint_names: order of the J joints.
        settings: the SimCfg as run (``SimCfg.to_dict()``: one dict per group, ``settings["backend"]["name"]`` the
            backend that ran, "mujoco_c" or "mujoco_warp"; ``SimCfg.from_dict`` of the groups rebuilds it) plus the
            run's facts at the top level: device, trial counts, object pieces and mass, ``squeeze_scale`` (the factor
            on the squeeze targets' closing, ``ProtocolCfg.squeeze_load_mass``), timings; on MuJoCo Warp also
            ``capacity_overflow_runs`` (trial runs in which MuJoCo Warp dropped contacts or constraint rows: their
            verdicts are unreliable and ``evaluate`` warns; raise ``SimCfg.backend.nconmax`` / ``njmax``),
            ``overflow_bits`` (``mujoco_warp.OverflowType`` flags OR-ed over every step and trial, iteration limits
            included) and the ``naconmax`` / ``njmax`` used. ``settings["timings"]``: seconds of the call per
            stage, summing to ``total_s`` (``ifg_warp.sim.evaluation.TIMING_STAGES``): ``decompose_s`` (the
            object's convex pieces: CoACD, or its disk cache), ``template_s`` (the per-trial hand + object
            builder and the start-check geometry), ``model_s`` (every batch's model and solver, or the reload of
            the first one's, and the task resets), ``start_check_s``, ``step_s`` (the simulation steps),
            ``capture_s`` (CUDA graph captures) and ``results_s`` (verdicts, copies and the rest of the call);
            ``scene_build_s`` = decompose + template + model, ``simulate_s`` = ``total_s - scene_build_s``. With
            ``backend.cpu_workers > 1`` each stage is the workers' mean and ``results_s`` includes starting them.
            ``settings["scene_reused"]``: the object's pieces and template came from the previous call on the same
            mesh and settings (``ifg_warp.sim.scene_cache``; the same outcomes as a fresh scene).
        neighbour_displacement: with ``evaluate(surroundings=)``: (B, T, 1+d, M) the largest displacement [m] of
            each of the M neighbours' bounding-box corners during the trial's run (for a sequential run's Lift
            verdict: up to the end of the lift hold); None otherwise. Not written by :meth:`to_npz`.
        scene_start_penetration: with surroundings: (B, M + 1) the hand's deepest start overlap [m] with each
            neighbour, then below the table; None otherwise. Not written by :meth:`to_npz`.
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
    neighbour_displacement: np.ndarray | None = None
    scene_start_penetration: np.ndarray | None = None

    def task_index(self, task: str) -> int:
        if task not in self.tasks:
            raise ValueError(f"task {task!r} was not evaluated; tasks are {self.tasks}")
        return self.tasks.index(task)

    def labels(self, task: str) -> np.ndarray:
        """(B,) smooth label of ``task``."""
        return self.label[:, self.task_index(task)]

    def __post_init__(self) -> None:
        self.tasks = tuple(str(t) for t in self.tasks) if not isinstance(self.tasks, str) else self.tasks
        self.joint_names = [str(n) for n in self.joint_names] if not isinstance(self.joint_names, str) \
            else self.joint_names
        self.validate()

    def validate(self) -> None:
        """Check that the arrays agree on B grasps, T tasks, 1 + d trials and J joints; raises ``ValueError``
        naming the field."""
        if isinstance(self.tasks, str) or not self.tasks or any(t not in TASKS for t in self.tasks) \
                or len(set(self.tasks)) != len(self.tasks):
            raise ValueError(f"EvalResult.tasks must be distinct names from {TASKS}, got {self.tasks!r}")
        if isinstance(self.joint_names, str) or not self.joint_names:
            raise ValueError(f"EvalResult.joint_names must be a non-empty list of joint names, got "
                             f"{self.joint_names!r}")
        if not isinstance(self.settings, dict):
            raise ValueError(f"EvalResult.settings must be a dict, got {type(self.settings).__name__}")
        success = np.asarray(self.success)
        if success.ndim != 3:
            raise ValueError(f"EvalResult.success must have shape (B, T, 1 + d), got {success.shape}")
        B, T, D = success.shape
        J = len(self.joint_names)
        if T != len(self.tasks):
            raise ValueError(f"EvalResult.success has {T} tasks but tasks names {len(self.tasks)}")
        if success.dtype != bool:
            raise ValueError(f"EvalResult.success must be boolean, got dtype {success.dtype}")
        shapes = {"reason": (B, T, D), "label": (B, T), "pos_change": (B, T, D), "rot_change": (B, T, D),
                  "start_penetration": (B,), "palm_rise": (B, T, D), "trial_grasp_q": (B, D, J),
                  "trial_squeeze_q": (B, D, J)}
        for name, shape in shapes.items():
            a = np.asarray(getattr(self, name))
            if a.shape != shape:
                raise ValueError(f"EvalResult.{name} must have shape {shape} (B, T, 1 + d and J from success and "
                                 f"joint_names), got {a.shape}")
            if name != "reason" and a.dtype.kind not in "iuf":
                raise ValueError(f"EvalResult.{name} must hold numbers, got dtype {a.dtype}")
        unknown = set(np.unique(np.asarray(self.reason).astype(str)).tolist()) - {f.value for f in Failure}
        if unknown:
            raise ValueError(f"EvalResult.reason holds {sorted(unknown)}, not Failure values "
                             f"{[f.value for f in Failure]}")
        label = np.asarray(self.label, np.float64)
        if label.size and not (np.all(np.isfinite(label)) and label.min() >= 0.0 and label.max() <= 1.0):
            raise ValueError("EvalResult.label must hold smooth labels in [0, 1]")

    def to_npz(self, path) -> None:
        """Write without pickle (atomic: tmp file + rename); :meth:`from_npz` reads it back."""
        import json

        write_npz_atomic(path, tasks=np.array(self.tasks), success=self.success, reason=self.reason.astype(str),
                         label=self.label, pos_change=self.pos_change, rot_change=self.rot_change,
                         start_penetration=self.start_penetration, palm_rise=self.palm_rise,
                         trial_grasp_q=self.trial_grasp_q, trial_squeeze_q=self.trial_squeeze_q,
                         joint_names=np.array(self.joint_names),
                         settings=np.array(json.dumps(self.settings, default=str)))

    @classmethod
    def from_npz(cls, path) -> "EvalResult":
        """Read a file written by :meth:`to_npz`; any problem (missing, not an .npz, truncated, missing entries,
        wrong dtypes, damaged settings JSON, pickled entries, arrays that disagree) raises
        :class:`~ifg_warp.hand.GraspFileError` naming the file."""
        floats = ("label", "pos_change", "rot_change", "start_penetration", "palm_rise", "trial_grasp_q",
                  "trial_squeeze_q")
        entries = {"tasks": "str", "success": "bool", "reason": "str", "joint_names": "str", "settings": "str",
                   **{n: "float" for n in floats}}
        z = read_npz(path, "evaluation", entries)
        for key in ("tasks", "joint_names"):
            if z[key].ndim != 1:
                raise GraspFileError(f"evaluation file {path}: entry {key!r} must be 1-D, got shape {z[key].shape}")
        settings = read_json_entry(z, "settings", path, "evaluation")
        try:
            return cls(tuple(str(t) for t in z["tasks"]), z["success"], z["reason"], *(z[n] for n in floats),
                       [str(n) for n in z["joint_names"]], settings)
        except ValueError as e:
            raise GraspFileError(f"evaluation file {path}: {e}") from e
