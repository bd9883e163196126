"""Simulation throughput: trials per second of :func:`ifg_warp.evaluate` on one device.

Workload: the analytic box-cage grasp (``ifg_warp.sim.box_cage_grasp``) with seeded wrist jitter, so the
trials differ; ``--grasps`` grasps x ``--perturbations`` + 1 trials x tasks. Writes JSON with the device,
trials/s, steps per trial, the success rate and the SimCfg used.

    python benchmarks/bench_sim.py --device cpu --grasps 16 --out bench_sim_cpu.json
    python benchmarks/bench_sim.py --device cuda:0 --grasps 1024 --out bench_sim_h100.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import numpy as np


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default=None, help="Warp device (default cpu / $IFG_WARP_DEVICE)")
    ap.add_argument("--grasps", type=int, default=16)
    ap.add_argument("--perturbations", type=int, default=1)
    ap.add_argument("--tasks", default="lift,pick_shake")
    ap.add_argument("--batch", type=int, default=None, help="trials per batch (cpu_batch_size / gpu_batch_size)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=1, help="CPU worker processes (SimCfg.cpu_workers)")
    ap.add_argument("--out", default="bench_sim.json")
    a = ap.parse_args(argv)

    from ifg_warp import _wp
    from ifg_warp.grasps import GraspSet
    from ifg_warp.sim import SimCfg, box_cage_grasp, evaluate, schedule

    dev = _wp.device(a.device)
    cfg = SimCfg()
    if a.batch:
        cfg.cpu_batch_size = cfg.gpu_batch_size = a.batch
    cfg.cpu_workers = a.workers
    box, g = box_cage_grasp()
    rng = np.random.default_rng(a.seed)
    n = a.grasps
    gs = GraspSet(g.hand, g.joint_names, g.wrist_pos + rng.uniform(-0.003, 0.003, (n, 3)),
                  np.repeat(g.wrist_rot, n, 0), np.repeat(g.grasp_q, n, 0), np.repeat(g.pregrasp_q, n, 0),
                  np.repeat(g.squeeze_q, n, 0))
    tasks = tuple(t for t in a.tasks.split(",") if t)
    t0 = time.perf_counter()
    res = evaluate(gs, box, tasks=tasks, perturbations=a.perturbations, cfg=cfg, device=dev)
    wall = time.perf_counter() - t0
    n_trials = int(res.success.size)
    steps = {t: schedule(t, cfg)["n_steps"] for t in tasks}
    out = {
        "device": str(dev), "device_name": getattr(dev, "name", str(dev)), "host": platform.node(),
        "cpu_count": os.cpu_count(), "backend": res.settings["backend"], "n_trials": n_trials,
        "trials_per_s": n_trials / res.settings["sim_s"], "trials_per_s_wall": n_trials / wall,
        "wall_s": wall, "sim_s": res.settings["sim_s"], "setup_s": res.settings["setup_s"],
        "steps_per_trial": steps, "dt": cfg.dt,
        "copy_steps_per_s": sum(steps[t] for t in tasks) * n_trials / len(tasks) / res.settings["sim_s"],
        "success_rate": {t: float(res.success[:, i].mean()) for i, t in enumerate(tasks)},
        "settings": res.settings,
    }
    tmp = a.out + ".tmp"
    with open(tmp, "w") as f:
        json.dump(out, f, indent=2, default=str)
    os.replace(tmp, a.out)
    print(json.dumps({k: out[k] for k in ("device", "backend", "n_trials", "trials_per_s", "trials_per_s_wall",
                                          "steps_per_trial", "success_rate")}, indent=1))
    return out


if __name__ == "__main__":
    main()
