"""``ifg-warp evaluate GRASPS MESH``: the Newton simulation check (Lift, Pick & Shake) of a grasp file on the mesh it
was made for; writes ``evaluation.npz`` (EvalResult), ``summary.json`` and ``config.yaml``."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Annotated

import numpy as np
import tyro

from ..sim import SimCfg
from .base import CommandCfg, GraspsArg, MeshArg, check_device, check_mesh_options, check_out, finish, load_mesh, \
    mesh_fingerprint, mesh_record, stage

#: the simulated tasks
TASKS = ("lift", "pick_shake")
#: farthest a palm may lie from the object's bounding box before a grasp file is taken for another object's [m]
MAX_PALM_DISTANCE_M = 0.25


@dataclass
class SimOptions(CommandCfg):
    """The simulation check's options (``evaluate`` and ``generate``)."""

    tasks: Annotated[tuple[str, ...], tyro.conf.arg(metavar="TASK")] = TASKS
    """simulated tasks: lift, pick_shake (both run in one simulation, in that order)"""
    perturbations: int = 0
    """noisy copies of each grasp (joint noise) simulated besides the grasp itself"""
    mass: Annotated[float | None, tyro.conf.arg(metavar="KG")] = None
    """the simulated object's mass [kg] (default: its volume x sim.object.density, 500 kg/m^3)"""
    table: tyro.conf.FlagCreatePairsOff[bool] = False
    """a static table under the object (at its lowest point along the up axis)"""
    sim: tyro.conf.Suppress[SimCfg] = field(default_factory=SimCfg)
    """simulation settings (SimCfg; in a --config file or through --set sim.KEY=VALUE)"""


@dataclass
class EvaluateCommand(SimOptions):
    """Simulate the grasps of a grasp file (from `ifg-warp optimize` or `generate`) on their mesh: Lift, then Pick &
    Shake; writes evaluation.npz (per grasp, task and trial: success, reason, pose change), summary.json and
    config.yaml."""

    grasps: GraspsArg = ""
    """grasp file (grasps.npz of `ifg-warp optimize` / `generate`)"""
    mesh: MeshArg = ""
    """the mesh file the grasps were made for (OBJ, STL, PLY, GLB or OFF), read with the same --units, --scale and
    --up-axis"""

    command = "evaluate"


def check_sim_options(cfg: SimOptions) -> None:
    """Tasks, perturbations and mass (``ValueError`` naming the option)."""
    from ..runtime.args import check_int
    from ..sim.evaluation import MAX_PERTURBATIONS

    tasks = tuple(cfg.tasks)
    if not tasks or any(t not in TASKS for t in tasks) or len(set(tasks)) != len(tasks):
        given = " ".join(map(str, tasks)) or "(none)"
        raise ValueError(f"--tasks {given}: choose distinct tasks of {', '.join(TASKS)}")
    check_int(cfg.perturbations, "--perturbations", minimum=0, maximum=MAX_PERTURBATIONS)
    m = cfg.mass
    if m is not None and not (isinstance(m, (int, float)) and not isinstance(m, bool) and np.isfinite(m) and m > 0):
        raise ValueError(f"--mass must be the object's mass in kg, a finite number > 0, got {m!r}")


def sim_cfg(cfg: SimOptions, obj) -> SimCfg:
    """The SimCfg of the run: ``cfg.sim`` with ``--mass`` and ``--table`` applied."""
    sim = cfg.sim
    if cfg.mass is not None:
        sim = sim.override({"object.mass": float(cfg.mass)})
    if cfg.table:
        sim = sim.override({"object.table_height": float(np.asarray(obj.bounds)[0, 2])})
    return sim


def check_grasps_match(grasps, obj, path: str) -> str:
    """Refuse a grasp file made for another object (``ValueError``): its mesh fingerprint differs, or (a file
    without one) its palms lie far from the object. Returns how the match was checked."""
    theirs = grasps.meta.get("mesh")
    if isinstance(theirs, dict) and "sha1" in theirs:
        mine = mesh_fingerprint(obj)
        if theirs["sha1"] != mine["sha1"]:
            how = ("the same faces, other coordinates: other --units, --scale or --up-axis?"
                   if theirs.get("faces") == mine["faces"]
                   else f"the file's mesh has {theirs.get('faces')} faces, this one {mine['faces']}")
            raise ValueError(f"GRASPS {path!r} was made for mesh {theirs.get('name')!r}, not for {obj.name!r} as "
                             f"loaded ({how})")
        return "mesh fingerprint"
    lo, hi = np.asarray(obj.bounds)
    d = np.linalg.norm(np.maximum(0.0, np.maximum(lo - grasps.wrist_pos, grasps.wrist_pos - hi)), axis=1)
    if len(d) and float(np.median(d)) > MAX_PALM_DISTANCE_M:
        raise ValueError(f"GRASPS {path!r} does not fit {obj.name!r}: its palms lie a median {np.median(d):.3g} m "
                         f"from the object (another object, or other --units / --scale?)")
    return "palm distance (the file carries no mesh fingerprint)"


def simulate(cfg: SimOptions, grasps, obj, dev, sim: SimCfg):
    """The EvalResult of ``grasps`` on ``obj``, and its summary entry (success rate and outcomes per task)."""
    from ..sim import evaluate

    ev = evaluate(grasps, obj, tasks=tuple(cfg.tasks), perturbations=cfg.perturbations, cfg=sim, device=dev,
                  progress=cfg.progress)
    s = ev.settings
    entry = {"n_grasps": int(len(grasps)), "tasks": list(ev.tasks), "perturbations": int(cfg.perturbations),
             "object_mass_kg": float(s.get("object_mass", float("nan"))),
             "table_height_m": sim.object.table_height, "backend": s["backend"]["name"],
             "trials_per_s": float(s.get("trials_per_s", 0.0))}
    for ti, task in enumerate(ev.tasks):
        r, c = np.unique(np.asarray(ev.reason[:, ti]).astype(str), return_counts=True)
        entry[task] = {"success_rate": float(np.mean(ev.labels(task))) if len(grasps) else 0.0,
                       "outcomes": dict(zip(r.tolist(), map(int, c)))}
    return ev, entry


def run_evaluate(cfg: EvaluateCommand) -> dict:
    """Run ``ifg-warp evaluate``: read the grasps and the mesh, check they belong together, simulate, write the
    files; returns the summary."""
    from ..hand import GraspSet
    from .base import resolved

    cfg = resolved(cfg)
    if not cfg.grasps:
        raise ValueError("give the GRASPS file (grasps.npz of `ifg-warp optimize` or `generate`) and the MESH")
    check_mesh_options(cfg)
    check_sim_options(cfg)
    dev = check_device(cfg.device)
    out = check_out(cfg)
    t0 = time.perf_counter()
    grasps = GraspSet.from_npz(cfg.grasps)
    if len(grasps) == 0:
        raise ValueError(f"GRASPS {cfg.grasps!r} holds no grasps")
    stage(cfg, f"[1/2] loading {cfg.mesh} ...")
    obj = load_mesh(cfg)
    checked = check_grasps_match(grasps, obj, cfg.grasps)
    sim = sim_cfg(cfg, obj)
    stage(cfg, f"[2/2] Newton simulation ({', '.join(cfg.tasks)}) of {len(grasps)} grasps x "
               f"{1 + cfg.perturbations} trials on {dev} ...")
    ev, entry = simulate(cfg, grasps, obj, dev, sim)
    ev.to_npz(out / "evaluation.npz")
    summary = {"command": cfg.command, "grasps": cfg.grasps, "mesh": mesh_record(cfg, obj), "device": str(dev),
               "match_checked_by": checked, "simulate": entry,
               "outputs": {"evaluation": str(out / "evaluation.npz")}, "seconds_total": time.perf_counter() - t0}
    return finish(cfg, out, summary)
