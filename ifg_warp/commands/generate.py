"""``ifg-warp generate MESH --prompt handle``: region -> grasps -> Newton simulation -> the grasps that held, in one
command; writes ``grasps.npz`` (the grasps that passed), ``grasps_all.npz`` (every optimised grasp),
``evaluation.npz``, ``region.json``, ``grasps.png``, ``summary.json`` and ``config.yaml``."""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Annotated

import numpy as np
import tyro

from .base import check_device, check_mesh_options, check_out, finish, load_mesh, mesh_record, stage, write_json
from .evaluate import SimOptions, check_sim_options, sim_cfg, simulate
from .optimize import OptimizeCommand, best_order, check_optimize_options, region_and_grasps, render_grasps_picture


@dataclass
class GenerateCommand(OptimizeCommand, SimOptions):
    """Functional grasps for a mesh file in one go: the region of --prompt, grasps seeded on it, the Newton simulation
    check (Lift, Pick & Shake), and the grasps that held; writes grasps.npz (those that passed), grasps_all.npz,
    evaluation.npz, region.json, grasps.png, summary.json and config.yaml."""

    sim_grasps: Annotated[int | None, tyro.conf.arg(metavar="N")] = None
    """grasps simulated: the best ones (valid first, then by energy); default all"""
    min_success: float = 0.5
    """a grasp passes when at least this share of its trials succeeds in every task [0-1]"""

    command = "generate"


def check_generate_options(cfg: GenerateCommand) -> None:
    """``--sim-grasps`` and ``--min-success`` (``ValueError`` naming the option)."""
    from ..runtime.args import check_float, check_int

    if cfg.sim_grasps is not None:
        check_int(cfg.sim_grasps, "--sim-grasps", minimum=1)
    check_float(cfg.min_success, "--min-success", minimum=0.0, maximum=1.0)


def passed(ev, min_success: float) -> np.ndarray:
    """(B,) whether each simulated grasp succeeded in at least ``min_success`` of its trials of every task."""
    return np.all(np.asarray(ev.label) >= float(min_success) - 1e-9, axis=1)


def run_generate(cfg: GenerateCommand) -> dict:
    """Run ``ifg-warp generate``: load, region, optimise, simulate, keep the grasps that held, write the files;
    returns the summary."""
    from .base import resolved

    cfg = resolved(cfg)
    check_mesh_options(cfg)
    check_optimize_options(cfg)
    check_sim_options(cfg)
    check_generate_options(cfg)
    dev = check_device(cfg.device)
    out = check_out(cfg)
    t0 = time.perf_counter()
    stage(cfg, f"[1/4] loading {cfg.mesh} ...")
    obj = load_mesh(cfg)
    sim = sim_cfg(cfg, obj)
    doc, res = region_and_grasps(cfg, obj, dev, 4)
    faces = np.asarray(doc["faces"], dtype=np.int64)
    order = best_order(res)
    chosen = order[: cfg.sim_grasps] if cfg.sim_grasps is not None else order
    stage(cfg, f"[4/4] Newton simulation ({', '.join(cfg.tasks)}) of {len(chosen)} grasps x "
               f"{1 + cfg.perturbations} trials on {dev} ...")
    ev, entry = simulate(cfg, res.grasps.subset(chosen), obj, dev, sim)
    ok = passed(ev, cfg.min_success)
    kept = chosen[ok]
    write_json(out / "region.json", doc)
    res.grasps.to_npz(out / "grasps_all.npz")
    good = res.grasps.subset(kept)
    good.meta.update({"filter": f"simulation: >= {cfg.min_success:g} of the trials of {', '.join(cfg.tasks)}",
                      "indices_in_grasps_all": kept.tolist()})
    good.to_npz(out / "grasps.npz")
    ev.to_npz(out / "evaluation.npz")
    shown = kept if len(kept) else chosen
    what = "grasps that passed the simulation" if len(kept) else "no grasp passed the simulation; the best grasps"
    render_grasps_picture(obj, res, faces, shown, out / "grasps.png", f"{obj.name} / '{doc['label']}': {what}",
                          evaluation=ev, evaluated=chosen, device=dev)
    entry.update(grasp_indices=chosen.tolist(), min_success=float(cfg.min_success), n_passed=int(len(kept)))
    summary = {"command": cfg.command, "mesh": mesh_record(cfg, obj), "prompt": cfg.prompt, "device": str(dev),
               "region": {k: v for k, v in doc.items() if k not in ("faces", "mesh", "format")},
               "optimize": res.summary(), "simulate": entry,
               "outputs": {"grasps": str(out / "grasps.npz"), "grasps_all": str(out / "grasps_all.npz"),
                           "evaluation": str(out / "evaluation.npz"), "region": str(out / "region.json"),
                           "picture": str(out / "grasps.png")},
               "seconds_total": time.perf_counter() - t0}
    return finish(cfg, out, summary)
