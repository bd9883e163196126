"""The per-step schedule of a simulated trial (close, squeeze, settle, lift, shakes, hold) and the runs a set of
tasks needs."""

from __future__ import annotations

import numpy as np

from ..enums import Protocol, Task
from .config import SimCfg

TASKS = tuple(t.value for t in Task)  #: the simulated tasks, in verdict order


def smoothstep(x):
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3 - 2 * x)


def smoothstep_derivative(x):
    inside = (x > 0) & (x < 1)
    return np.where(inside, 6 * x * (1 - x), 0.0)


def schedule(task: str, cfg: SimCfg) -> dict:
    """Per-step schedule of one simulated run: finger blend, wrist displacement (world) and velocity, flags.

    ``task="lift"``: rest (``protocol.rest_time``), close, squeeze, settle, lift, hold. ``task="pick_shake"``: the same up to the lift
    (``protocol.order="sequential"``: the full lift and its hold; ``"separate"``: ``shake_lift_height`` in
    ``shake_lift_time``), then one shake per axis and a hold.

    Returns dict with ``n_steps``, ``s_close`` (T,) in [0,1] pregrasp->grasp, ``s_squeeze`` (T,) grasp->squeeze,
    ``disp`` (T,3) [m], ``vel`` (T,3) [m/s], ``gravity`` (T,) bool (object weight acts), ``ref_step`` (the
    reference pose is taken after it), ``lift_end_step`` (last step of the lift + hold phase: the Lift verdict
    of a sequential run; -1 when the run has no full lift) and ``t`` (T,) [s].
    """
    if task not in TASKS:
        raise ValueError(f"unknown task {task!r}; choose from {TASKS}")
    dt, p = cfg.physics.dt, cfg.protocol
    t0 = p.rest_time  # the close starts after the rest
    t_close = t0 + p.close_time + p.squeeze_time
    t_ref = t_close  # the reference pose is taken when gravity switches on (end of closing)
    full_lift = task == Task.LIFT or p.order == Protocol.SEQUENTIAL
    if full_lift:
        lift_h, lift_T, t_lifted = p.lift_height, p.lift_time, p.lift_time + p.hold_time
    else:
        lift_h, lift_T = p.shake_lift_height, max(p.shake_lift_time, 1e-9)
        t_lifted = p.shake_lift_time
    per_axis = p.shake_cycles / p.shake_frequency
    t_move0 = t_close + p.settle_time
    n_lift = int(np.ceil((t_move0 + t_lifted) / dt))  # the steps of a Lift-only run
    if full_lift:  # the shakes start after the Lift run's last step, so that its steps are replayed exactly
        t_lifted = n_lift * dt - t_move0
    t_motion = t_lifted if task == Task.LIFT else t_lifted + per_axis * len(p.shake_axes) + p.hold_time
    n = n_lift if task == Task.LIFT else int(np.ceil((t_move0 + t_motion) / dt - 1e-9))
    t = (np.arange(n) + 1) * dt  # time at the end of each step
    s_close = np.clip((t - t0) / p.close_time, 0, 1)
    t_sq = t0 + p.close_time
    s_squeeze = np.clip((t - t_sq) / p.squeeze_time, 0, 1) if p.squeeze_time > 0 else (t >= t_sq).astype(float)
    tm = t - t_move0  # motion time
    disp = np.zeros((n, 3))
    vel = np.zeros((n, 3))
    x = tm / lift_T
    disp[:, 2] = lift_h * smoothstep(x)
    vel[:, 2] = lift_h * smoothstep_derivative(x) / lift_T
    if task == Task.PICK_SHAKE:
        w = 2 * np.pi * p.shake_frequency
        for k, ax in enumerate(p.shake_axes):
            ax = np.asarray(ax, float)
            ax = ax / max(np.linalg.norm(ax), 1e-12)
            ts = tm - t_lifted - k * per_axis
            on = (ts > 0) & (ts < per_axis)
            disp += (on * p.shake_amplitude * np.sin(w * np.where(on, ts, 0)))[:, None] * ax
            vel += (on * p.shake_amplitude * w * np.cos(w * np.where(on, ts, 0)))[:, None] * ax
    gravity = np.ones(n, bool) if cfg.object.gravity_during_close else (t > t_close)
    ref_step = int(np.searchsorted(t, t_ref - 1e-12))
    # the last step of a Lift-only run: a sequential run's Lift verdict is taken there
    lift_end_step = n_lift - 1 if full_lift else -1
    return dict(n_steps=n, s_close=s_close, s_squeeze=s_squeeze, disp=disp, vel=vel, gravity=gravity,
                ref_step=ref_step, lift_end_step=lift_end_step, t=t)


def task_runs(tasks, cfg: SimCfg) -> list:
    """The simulated runs per trial for ``tasks``: [(schedule task, [(task index, verdict)])], verdict
    ``"final"`` (end of the run) or ``"lift_end"`` (the Lift verdict inside a sequential Pick & Shake run)."""
    tasks = tuple(tasks)
    if cfg.protocol.order == Protocol.SEQUENTIAL and Task.PICK_SHAKE in tasks:
        verdicts = [(tasks.index(Task.PICK_SHAKE), "final")]
        if Task.LIFT in tasks:
            verdicts.insert(0, (tasks.index(Task.LIFT), "lift_end"))
        return [(Task.PICK_SHAKE.value, verdicts)]
    return [(t, [(i, "final")]) for i, t in enumerate(tasks)]


# ----------------------------------------------------------------------------------------------
# evaluation
