"""Pieces of a unit's shard shared by the object and scene units: :class:`UnitError`, the arrays of the kept
grasps and of their simulation outcomes."""

from __future__ import annotations

import numpy as np


class UnitError(RuntimeError):
    """A unit that failed; ``stage`` is load, region, optimize, simulate or write, the message says why."""

    def __init__(self, stage: str, message: str):
        super().__init__(f"{stage}: {message}")
        self.stage = stage


def stage_error(stage: str, e: Exception) -> UnitError:
    """``e`` as the :class:`UnitError` of ``stage`` (its type and message on one line)."""
    msg = " ".join(str(e).split()) or type(e).__name__
    return UnitError(stage, f"{type(e).__name__}: {msg}")


def kept_and_timed(cfg, ev, n: int, t: dict, t0: float) -> np.ndarray:
    """(n,) bool: the simulated grasps whose smooth labels reach ``cfg.min_label`` in every task (all of them
    without ``ev``); records the simulation's ``scene_build_s`` and ``simulate_s`` in ``t`` (seconds since ``t0``
    not yet in ``t``)."""
    import time

    keep = np.all(np.asarray(ev.label) >= cfg.min_label - 1e-12, axis=1) if ev is not None else np.ones(n, bool)
    sim_s = time.perf_counter() - t0 - sum(t.values())
    t["scene_build_s"] = 0.0 if ev is None else min(float(ev.settings["timings"]["scene_build_s"]), sim_s)
    t["simulate_s"] = sim_s - t["scene_build_s"]
    return keep


def grasp_arrays(res, idx: np.ndarray, keep: np.ndarray) -> dict:
    """The kept grasps' arrays (see :data:`~ifg_warp.dataset.shards.FIELDS`)."""
    sel = idx[keep]
    g = res.grasps
    out = {"grasp_index": sel.astype(np.int64), "wrist_pos": g.wrist_pos[sel], "wrist_rot": g.wrist_rot[sel],
           "grasp_q": g.grasp_q[sel], "pregrasp_q": g.pregrasp_q[sel], "squeeze_q": g.squeeze_q[sel],
           "joint_names": np.array(g.joint_names, dtype=object), "energy": np.asarray(res.energy, np.float64)[sel],
           "valid": np.asarray(res.valid, bool)[sel],
           "max_penetration": np.asarray(res.max_penetration, np.float64)[sel],
           "contact_points": np.asarray(res.contact_points, np.float64)[sel],
           "contact_on_region": np.asarray(res.contact_on_region, bool)[sel]}
    for name in sorted(res.terms):
        out[f"energy_terms/{name}"] = np.asarray(res.terms[name], np.float64)[sel]
    return out


def eval_arrays(cfg: DatasetCfg, ev, keep: np.ndarray, n_joints: int) -> dict:
    """The kept grasps' simulation outcomes (``eval/...``); empty arrays of the right shapes when nothing was
    simulated."""
    T, D = len(cfg.tasks), 1 + cfg.perturbations
    if ev is None:
        return {"eval/label": np.zeros((0, T)), "eval/success": np.zeros((0, T, D), bool),
                "eval/reason": np.zeros((0, T, D), dtype=object), "eval/pos_change": np.zeros((0, T, D)),
                "eval/rot_change": np.zeros((0, T, D)), "eval/palm_rise": np.zeros((0, T, D)),
                "eval/start_penetration": np.zeros(0), "eval/trial_grasp_q": np.zeros((0, D, n_joints)),
                "eval/trial_squeeze_q": np.zeros((0, D, n_joints))}
    out = {f"eval/{k}": np.asarray(getattr(ev, k))[keep] for k in
           ("label", "success", "pos_change", "rot_change", "palm_rise", "start_penetration", "trial_grasp_q",
            "trial_squeeze_q")}
    out["eval/reason"] = np.asarray(ev.reason).astype(str)[keep].astype(object)
    return out
