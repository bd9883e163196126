"""Grasping in clutter: random tabletop scenes of the built-in objects, a prompt "the <part> of the <object>" per
scene, and the whole scene chain (region among the neighbours, obstacle-aware optimisation, Lift in Newton with
every object present)::

    ifg-warp bench clutter --scenes 12 --grasps 16 --out docs/bench/clutter_cpu.json       # CPU, about 25 min
    ifg-warp bench clutter --device cuda:0 --scenes 35 --grasps 256 --simulate 256 --resume   # again to go on

Per scene (seed ``seed + k``: :func:`ifg_warp.scenes.random_scene` with 3-4 built-in objects, settled), the target
is one of its objects chosen by the seed (``k``-th of them, cyclically) and the prompt names its task part
(:data:`TASK_PARTS`). Three runs of ``--grasps`` grasps each:

* ``prompted``: :func:`~ifg_warp.scenes.optimize_scene` on the region :func:`~ifg_warp.scenes.scene_region` found for
  the prompt (the method);
* ``unprompted``: the same on the whole target (``region_faces=None``), the neighbours still obstacles;
* ``unaware`` (``--unaware``): plain :func:`ifg_warp.optimize` on the prompted region, no obstacles: what the scene
  energy buys.

Per run: the valid share; where the contacts land (within ``contact_tol`` of the target, and on its labelled part,
measured the same way for every run: the closest face of the target's mesh); the hand's depth in the neighbours and
below the table; then the ``--simulate`` raw grasps of lowest energy (validity ignored, as the paper's Lift) lifted
in Newton with the neighbours as free bodies: Lift success over them and over the valid ones among them, the share
that disturbed a neighbour (moved > 1 cm), touched one, started in one (``scene_collision``), and
``overflow_runs``: MuJoCo Warp trial runs that ran out of contact buffer (their verdicts unreliable). A neighbour
may drift on its own in the simulator; each scene also runs one control trial with the hand 0.5 m above the table, and
``disturbed_beyond_drift`` (``touched_beyond_drift``) counts a neighbour only when it moved 1 cm (5 mm) more than it
drifted alone (or, touched, the hand started in it).
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

from .common import TASK_PARTS, BenchConfigError, Recorder, apply_overrides, check_objects, check_positive, lookup

#: the runs of a scene, in order
RUNS = ("prompted", "unprompted", "unaware")
#: per-run figures averaged over the scenes (``mean``), top level and in ``sim``
RUN_KEYS = ("valid_fraction", "contacts_on_target", "contacts_on_part", "valid_contacts_on_part",
            "scene_penetration_mm_median", "optimize_s")
SIM_KEYS = ("lift", "lift_valid", "disturbed", "disturbed_beyond_drift", "touched", "touched_beyond_drift",
            "scene_collision", "simulate_s")


@dataclasses.dataclass
class ClutterBench:
    """Lift success on the prompted object in random clutter, grasps on the intended part (prompted vs unprompted),
    neighbour disturbance."""

    device: str = "cpu"
    """Warp device (cpu, cuda:0)"""
    scenes: int = 4
    """random scenes (seeds seed .. seed + scenes - 1)"""
    grasps: int = 16
    """grasps per run (CPU: 16; a GPU: 256)"""
    simulate: int = 16
    """raw grasps of lowest energy simulated per run (validity ignored); 0 = no simulation"""
    unaware: bool = True
    """also run the plain optimiser (no obstacles) on the prompted region"""
    unprompted: bool = True
    """also run the whole target (region_faces=None) with the obstacles"""
    objects: tuple[str, ...] = ()
    """the scenes' object pool: built-in names (default: every built-in object)"""
    n_objects: tuple[int, int] = (3, 4)
    """(min, max) objects per scene"""
    seed: int = 0
    """first scene seed (also the optimiser's seed of that scene)"""
    n_views: int = 16
    """dome cameras of the region stage"""
    size: int = 128
    """render width and height of each view [px]"""
    contact_tol: float = 0.005
    """a contact within this distance [m] of the target's surface lands on the target"""
    warmup: bool = True
    """compile the kernels first (a 2-step optimisation and one simulated grasp), not timed"""
    resume: bool = False
    """continue ``out`` when it holds a run of the same options (``--seed`` and ``--scenes`` aside): its scenes are
    kept, the seeds it lacks are run, the rows are ordered by seed"""
    set: tuple[str, ...] = ()
    """OptimizeCfg overrides KEY=VALUE, dotted into nested configs (n_iters=200 energy.w_scene=200)"""
    sim_set: tuple[str, ...] = ()
    """SimCfg overrides KEY=VALUE, dotted into nested configs"""
    out: Path = Path("outputs/bench/clutter.json")
    """JSON output [path]"""


# ---------------------------------------------------------------------------------------------------------------------
# metrics


def _nanmean(vals) -> float:
    import numpy as np

    v = [float(x) for x in vals if x is not None and x == x]
    return float(np.mean(v)) if v else float("nan")


def contact_figures(res, obj, part_faces, tol: float, device=None) -> dict:
    """Where the contacts of ``res`` land on ``obj`` (the target, in the grasps' frame): ``contacts_on_target`` =
    share of all contacts within ``tol`` [m] of its surface, ``contacts_on_part`` = of all contacts, within ``tol``
    and with the closest face in ``part_faces``, ``valid_contacts_on_part`` = of the valid grasps' contacts, the
    closest face in ``part_faces`` (NaN with no valid grasp), ``grasps_mostly_on_part`` = share of the grasps with
    at least half their contacts on the part (within ``tol``)."""
    import numpy as np

    q = obj.sdf(res.contact_points.reshape(-1, 3), device=device, max_dist=max(1.0, obj.size))
    shape = res.contact_distance.shape
    near = (np.abs(q.distance) <= tol).reshape(shape)
    part = np.isin(q.face, part_faces).reshape(shape)
    v = res.valid
    return {"contacts_on_target": float(near.mean()), "contacts_on_part": float((near & part).mean()),
            "valid_contacts_on_part": float(part[v].mean()) if v.any() else float("nan"),
            "grasps_mostly_on_part": float(((near & part).mean(1) >= 0.5).mean())}


def lifted_above(grasps, scene, target, height: float = 0.5):
    """``grasps`` (the target's object frame) with the wrist moved ``height`` [m] up in the world: a hand that
    touches nothing, for the neighbours' drift alone."""
    import numpy as np

    from ifg_warp.scenes import target_pose

    up = target_pose(scene, target)[:3, :3].T @ np.array([0.0, 0.0, 1.0])
    g = grasps.subset(np.arange(len(grasps)))
    g.wrist_pos = np.asarray(grasps.wrist_pos, np.float64) + height * up
    return g


def sim_figures(ev, valid, drift, seconds: float) -> dict:
    """Lift figures of a :class:`~ifg_warp.scenes.SceneEvalResult` over its grasps' own trials (``valid``: which of
    them are valid; ``drift``: (M,) each neighbour's displacement [m] in the control trial, or None)."""
    import numpy as np

    t = ev.eval.task_index("lift")
    ok = ev.eval.success[:, t, 0]
    reason = ev.eval.reason[:, t, 0]
    disp = ev.displacement[:, t, 0]  # (K, M)
    out = {"simulated": int(len(ok)), "valid_among": float(np.mean(valid)), "lift": float(ok.mean()),
           "lift_valid": float(ok[valid].mean()) if valid.any() else float("nan"),
           "disturbed": float(ev.disturbed[:, t, 0].any(-1).mean()) if disp.size else 0.0,
           "touched": float(ev.touched[:, t, 0].any(-1).mean()) if disp.size else 0.0,
           "scene_collision": float(np.mean(reason == "scene_collision")), "simulate_s": seconds,
           "overflow_runs": int(ev.eval.settings.get("capacity_overflow_runs", 0))}
    if drift is not None and disp.size:
        start = ev.start_penetration[:, :-1] > 0.0
        out["disturbed_beyond_drift"] = float((disp > drift[None] + ev.disturb_threshold).any(-1).mean())
        out["touched_beyond_drift"] = float(((disp > drift[None] + ev.touch_threshold) | start).any(-1).mean())
    else:
        out["disturbed_beyond_drift"], out["touched_beyond_drift"] = out["disturbed"], out["touched"]
    reasons, counts = np.unique(reason, return_counts=True)
    out["reasons"] = {str(r): int(c) for r, c in zip(reasons, counts)}
    out["max_displacement_m"] = {n: float(disp[:, j].max(initial=0.0)) for j, n in enumerate(ev.neighbours)}
    return out


# ---------------------------------------------------------------------------------------------------------------------
# the run


def pick_target(scene, k: int) -> tuple[str, str]:
    """The ``k``-th (cyclically) object of ``scene`` that has a task part, and that part."""
    cands = [o for o in scene.objects if o.builtin in TASK_PARTS]
    if not cands:
        raise BenchConfigError(f"scene {scene.name} has no object with a task part ({list(TASK_PARTS)})")
    o = cands[k % len(cands)]
    return o.id, TASK_PARTS[o.builtin]


def optimise_run(kind, scene, target, obj, region, part_faces, cfg: ClutterBench, ocfg, dev, seed):
    """One run's grasps and their figures before simulation: (figures, GraspResult)."""
    import numpy as np

    from ifg_warp.scenes import hand_obstacle_depth, optimize_scene, scene_obstacles
    from ifg_warp.synthesis import optimize

    t = time.perf_counter()
    if kind == "unaware":
        res = optimize(obj, region, n_grasps=cfg.grasps, cfg=ocfg, device=dev, seed=seed)
        opt_s = time.perf_counter() - t
        depth = hand_obstacle_depth(res.grasps, scene_obstacles(scene, target, device=dev))
    else:
        res = optimize_scene(scene, target, region if kind == "prompted" else None, n_grasps=cfg.grasps, cfg=ocfg,
                             device=dev, seed=seed)
        opt_s = time.perf_counter() - t
        depth = res.scene_penetration
    out = {"grasps": int(len(res.valid)), "valid_fraction": float(res.valid.mean()), "optimize_s": opt_s,
           **contact_figures(res, obj, part_faces, cfg.contact_tol, dev),
           "scene_penetration_mm_median": float(np.median(depth) * 1e3),
           "scene_penetration_mm_max": float(np.max(depth) * 1e3)}
    return out, res


def simulate_run(res, scene, target, n: int, scfg, drift, dev) -> dict:
    """Lift of the ``n`` raw grasps of lowest energy of ``res`` with the neighbours present (:func:`sim_figures`)."""
    import numpy as np

    from ifg_warp.scenes import evaluate_scene

    idx = np.argsort(res.energy, kind="stable")[:n]
    t = time.perf_counter()
    ev = evaluate_scene(res.grasps.subset(idx), scene, target, cfg=scfg, device=dev)
    return sim_figures(ev, res.valid[idx], drift, time.perf_counter() - t)


def neighbour_drift(grasps, scene, target, scfg, dev) -> tuple[dict, object, dict]:
    """The control trial: one grasp of ``grasps`` lifted 0.5 m (:func:`lifted_above`), touching nothing; returns
    (each neighbour's displacement [m] by id, the (M,) array, the simulation's split of its seconds: the scene's
    first ``evaluate``, so its convex pieces and models are built here)."""
    from ifg_warp.scenes import evaluate_scene

    ev = evaluate_scene(lifted_above(grasps.subset([0]), scene, target), scene, target, cfg=scfg, device=dev)
    d = ev.displacement[0, ev.eval.task_index("lift"), 0]
    return {n: float(d[j]) for j, n in enumerate(ev.neighbours)}, d, dict(ev.eval.settings.get("timings") or {})


def still(row: dict, threshold: float = 0.01) -> bool:
    """Whether every neighbour of the scene ``row`` stayed within ``threshold`` [m] in the control trial (no hand):
    a scene where the simulator's own drift cannot pass for a disturbance."""
    return bool(row.get("drift_m")) and max(row["drift_m"].values()) <= threshold


def summarise(rows: list[dict]) -> dict:
    """Per run kind: the mean over the scenes of each figure (NaN rows left out), the Lift pooled over every
    simulated grasp, and ``still_scenes``: the disturbed / touched shares over the scenes whose neighbours stay
    within 1 cm alone (:func:`still`)."""
    calm = [r for r in rows if still(r)]
    out = {"scenes": len(rows), "region_iou": _nanmean(r.get("region_iou") for r in rows),
           "still_scenes": {"scenes": len(calm), "seeds": [r["seed"] for r in calm]}}
    for kind in RUNS:
        runs = [r["runs"][kind] for r in rows if kind in r.get("runs", {})]
        if not runs:
            continue
        m = {k: _nanmean(q.get(k) for q in runs) for k in RUN_KEYS}
        sims = [q["sim"] for q in runs if q.get("sim")]
        if sims:
            m["sim"] = {k: _nanmean(s.get(k) for s in sims) for k in SIM_KEYS}
            n = sum(s["simulated"] for s in sims)
            m["sim"]["lift_pooled"] = sum(s["lift"] * s["simulated"] for s in sims) / n if n else float("nan")
            m["sim"]["simulated"] = n
            for k in ("disturbed", "touched"):
                out["still_scenes"][f"{kind}_{k}"] = _nanmean(r["runs"][kind]["sim"][k] for r in calm
                                                              if (r["runs"].get(kind) or {}).get("sim"))
        out[kind] = m
    return out


def _warmup(scene, cfg: ClutterBench, ocfg, scfg, dev) -> float:
    from ifg_warp.scenes import evaluate_scene, optimize_scene

    t = time.perf_counter()
    target, _ = pick_target(scene, 0)
    res = optimize_scene(scene, target, None, n_grasps=2, cfg=apply_overrides(ocfg, {"n_iters": 2}), device=dev)
    if cfg.simulate:
        evaluate_scene(res.grasps.subset([0]), scene, target, cfg=scfg, device=dev)
    return time.perf_counter() - t


def run(cfg: ClutterBench) -> dict:
    """Run the benchmark; writes ``cfg.out`` after every scene and returns the JSON document."""
    import numpy as np

    from ifg_warp.regions import RegionCfg
    from ifg_warp.runtime import resolve_device
    from ifg_warp.scenes import SceneGenCfg, SceneRegionCfg, random_scene, scene_region
    from ifg_warp.sim import SimCfg
    from ifg_warp.synthesis import OptimizeCfg

    check_positive(scenes=cfg.scenes, grasps=cfg.grasps, n_views=cfg.n_views, size=cfg.size)
    if cfg.simulate < 0:
        raise BenchConfigError(f"--simulate must be >= 0, got {cfg.simulate}")
    if not cfg.contact_tol > 0:
        raise BenchConfigError(f"--contact-tol must be > 0 [m], got {cfg.contact_tol}")
    check_objects(cfg.objects)
    ocfg = apply_overrides(OptimizeCfg(), cfg.set)  # fails before any work on a bad override
    scfg = apply_overrides(SimCfg(), cfg.sim_set)
    try:
        gcfg = SceneGenCfg(n_objects=tuple(cfg.n_objects), objects=tuple(cfg.objects))
    except ValueError as e:
        raise BenchConfigError(f"--n-objects / --objects: {e}") from e
    rcfg = SceneRegionCfg(n_views=cfg.n_views,
                          regions=RegionCfg(width=cfg.size, height=cfg.size, elevation_deg=(25.0, 75.0)))
    dev = resolve_device(cfg.device)
    kinds = [k for k, on in zip(RUNS, (True, cfg.unprompted, cfg.unaware)) if on]
    rec = Recorder("clutter", cfg, dev, overrides=list(cfg.set), sim_overrides=list(cfg.sim_set),
                   iters=int(lookup(ocfg, "n_iters")), runs=kinds, goal={"lift_prompted": 0.40},
                   paper={"lift_ifg": 0.3223, "lift_dexgraspnet2": 0.3671})
    rec.config("optimize", ocfg)
    rec.config("sim", scfg)
    rec.config("scene_gen", gcfg)
    rec.config("scene_region", rcfg)
    old = rec.resume(ignore=("out", "resume", "seed", "scenes")) if cfg.resume else {}
    offset, done, warm = float(old.get("elapsed_s") or 0.0), {r["seed"] for r in rec.rows}, not cfg.warmup
    if old:
        ob = old["config"]["benchmark"]
        lo, hi = min(ob["seed"], cfg.seed), max(ob["seed"] + ob["scenes"], cfg.seed + cfg.scenes)
        rec.doc["config"]["benchmark"].update(seed=lo, scenes=hi - lo)  # the seeds both runs asked for
        rec.doc.update({k: old[k] for k in ("date", "warmup_s") if k in old})
    t_run = time.perf_counter()
    for k in range(cfg.scenes):
        seed = cfg.seed + k
        if seed in done:
            continue
        t = time.perf_counter()
        scene = random_scene(gcfg, seed)
        scene_s = time.perf_counter() - t
        if not warm:
            rec.doc.setdefault("warmup_s", _warmup(scene, cfg, ocfg, scfg, dev))
            warm = True
        target, part = pick_target(scene, seed)
        prompt = f"the {part} of the {target}"
        row = {"seed": seed, "objects": [o.builtin for o in scene.objects], "target": target, "part": part,
               "prompt": prompt, "scene_s": scene_s}
        t = time.perf_counter()
        reg = scene_region(scene, prompt, cfg=rcfg, device=dev)
        row["region_s"] = time.perf_counter() - t
        obj = reg.scene_mesh.objects[reg.target_index]
        truth = np.flatnonzero(obj.face_mask(part))
        inter = len(np.intersect1d(reg.faces, truth))
        row.update(prompt_target=reg.target, part_faces=int(len(truth)), region_faces=int(len(reg.faces)),
                   region_iou=inter / max(len(np.union1d(reg.faces, truth)), 1),
                   region_precision=inter / len(reg.faces) if len(reg.faces) else float("nan"))
        row["runs"], results = {}, {}
        region = reg.faces if len(reg.faces) else None
        for kind in kinds:
            row["runs"][kind], results[kind] = optimise_run(kind, scene, reg.target, obj, region, truth, cfg, ocfg,
                                                           dev, seed)
        if cfg.simulate:
            t = time.perf_counter()
            row["drift_m"], drift, row["control_timings"] = neighbour_drift(results["prompted"].grasps, scene,
                                                                            reg.target, scfg, dev)
            row["control_s"] = time.perf_counter() - t
            for kind in kinds:
                row["runs"][kind]["sim"] = simulate_run(results[kind], scene, reg.target, cfg.simulate, scfg, drift,
                                                        dev)
        rec.rows = sorted(rec.rows + [row], key=lambda r: r["seed"])
        rec.write(mean=summarise(rec.rows), elapsed_s=offset + time.perf_counter() - t_run)
        _print(row)
    return rec.write(mean=summarise(rec.rows), elapsed_s=offset + time.perf_counter() - t_run)


def _print(row: dict) -> None:
    short = {}
    for kind, q in row["runs"].items():
        s = {k: round(q[k], 3) for k in ("valid_fraction", "contacts_on_part", "optimize_s")}
        if q.get("sim"):
            s.update({k: round(q["sim"][k], 3) for k in ("lift", "disturbed_beyond_drift", "scene_collision")})
        short[kind] = s
    print({"seed": row["seed"], "prompt": row["prompt"], "iou": round(row["region_iou"], 2), **short}, flush=True)


# ---------------------------------------------------------------------------------------------------------------------
# docs/benchmarks.md


def _pct(v) -> str:
    return "-" if v is None or v != v else f"{v:.0%}"


def _num(v, fmt: str = ".1f") -> str:
    return "-" if v is None or v != v else format(v, fmt)


def _table(head: list[str], rows: list[list]) -> str:
    return "\n".join(["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
                     + ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]) + "\n"


def clutter_command(d: dict, name: str) -> str:
    """The ``bench clutter`` command that reruns the file ``name``, from the options it recorded."""
    import shlex

    c = d["config"]["benchmark"]
    cmd = "ifg-warp bench clutter" + ("" if c["device"] == "cpu" else f" --device {c['device']}")
    cmd += f" --scenes {c['scenes']} --grasps {c['grasps']} --simulate {c['simulate']}"
    cmd += "" if c["seed"] == 0 else f" --seed {c['seed']}"
    for k in ("set", "sim_set", "objects"):
        if c.get(k):
            cmd += f" --{k.replace('_', '-')} " + " ".join(shlex.quote(str(v)) for v in c[k])
    return cmd + f" --out docs/bench/{name}"


def clutter_tables(d: dict) -> str:
    """The mean of each run over the scenes, then every scene."""
    rows = d["rows"]
    m = summarise(rows)
    runs = [k for k in RUNS if k in m]
    mean_rows = []
    for k in runs:
        q, s = m[k], m[k].get("sim") or {}
        mean_rows.append([k, _pct(q["valid_fraction"]), _pct(q["contacts_on_target"]), _pct(q["contacts_on_part"]),
                          _num(q["scene_penetration_mm_median"]), f"**{_pct(s.get('lift'))}**",
                          _pct(s.get("lift_valid")), _pct(s.get("disturbed_beyond_drift")),
                          _pct(s.get("touched_beyond_drift")), _pct(m["still_scenes"].get(f"{k}_disturbed")),
                          _pct(s.get("scene_collision")), _num(q["optimize_s"])])
    out = _table(["run", "valid", "contacts on target", "contacts on part", "hand in obstacles, median [mm]",
                  "Lift", "Lift of the valid", "disturbed a neighbour",
                  "touched a neighbour", f"disturbed, {m['still_scenes']['scenes']} still scenes", "scene collision",
                  "optimise [s]"], mean_rows)
    per = []
    for r in rows:
        q = r["runs"]
        lift = " / ".join(_pct((q[k].get("sim") or {}).get("lift")) if k in q else "-" for k in runs)
        part = " / ".join(_pct(q[k]["contacts_on_part"]) if k in q else "-" for k in runs)
        drift = max(r.get("drift_m", {}).values(), default=float("nan"))
        per.append([r["seed"], ", ".join(r["objects"]), f"{r['part']} of the {r['target']}", _num(r["region_iou"], ".2f"),
                    lift, part, _pct((q["prompted"].get("sim") or {}).get("disturbed_beyond_drift")),
                    _num(drift * 1e3, ".0f")])
    out += "\nEvery scene (" + " / ".join(runs) + "):\n\n" + _table(
        ["seed", "objects", "prompt", "region IoU", "Lift", "contacts on part", "prompted: disturbed",
         "largest drift alone [mm]"], per)
    return out
