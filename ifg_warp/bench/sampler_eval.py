"""The learned sampler evaluated in simulation: grasps sampled from held-out depth views, simulated in Newton, against
the optimiser's own grasps, for a model trained on task-part grasps and one trained on whole-object grasps::

    ifg-warp bench sampler-eval --out docs/bench/sampler_eval_cpu.json        # CPU: tiny scale, ~30 min
    ifg-warp bench sampler-eval --device cuda:0 --seeds 8 --grasps 1024       # GPU: the TrainCfg defaults

1. **Data.** Two datasets of the built-in ``objects`` (:func:`~ifg_warp.dataset.build_dataset`, units of seeds
   0 .. ``seeds - 1``, the DatasetCfg defaults otherwise, ``--set`` overrides): ``part``, each object's task part
   (:data:`TASK_PARTS`) as the prompt, and ``whole``, the same objects optimised whole (``region: whole``:
   unguided grasps). With ``--work`` the folders are kept and a rerun reuses what they hold.
2. **Training.** One model on each (:func:`~ifg_warp.sampler.train`, the same TrainCfg; on the CPU a smaller model
   and run unless ``--full-size``).
3. **Sampling.** For each model and each of the ``objects`` and ``unseen`` objects (never trained on), ``views``
   held-out depth views (views ``views_per_unit``, ``views_per_unit + 1``, ... of the object's seed-0 ``part``
   unit, seeded as training seeds its views 0 .. ``views_per_unit - 1``: no training view is among them; the same
   clouds for both models), ``n`` grasps from each (:func:`~ifg_warp.sampler.sample_grasps`, timed after one
   warm-up call; ``--sample-set`` passes keyword arguments that ``sample_grasps`` accepts); with
   ``--refine-steps N`` the same samples also refined by N optimiser steps on the object (on the task part for the
   ``part`` model) and ranked (:func:`~ifg_warp.sampler.refine_grasps`; rows of model ``<model>+refined``, whose
   grasps per second include the refinement).
4. **Evaluation.** The sampled grasps through :func:`~ifg_warp.sim.evaluate` with the dataset's tasks,
   perturbations and SimCfg: Lift and Pick & Shake success of trial 0 (the grasp itself) and the smooth labels;
   where the hand touches (hand surface samples within ``touch_distance`` of the object or inside it): the share of
   touching samples on the task part (``touch_on_part``) and the **functional hit rate**, the share of grasps with
   at least half their touching samples on the part (a grasp touching nothing is a miss), measured against the part
   for both models; ``functional``: trial-0 Lift success and a hit; the deepest hand sample inside the object and
   the share within the optimiser's ``validity.max_penetration``.

``data`` rows give the optimiser's side per model and training object: trial-0 Lift of every simulated grasp of the
dataset and of the grasps the model trained on (those passing ``TrainCfg.min_label``), their hit rate, and the
optimiser's grasps per second (``n_optimised / optimize_s`` per unit, from the shards' timings: measured in this run
unless ``--work`` held them already; ``mean`` uses the median over units, so the first unit's kernel compiles do
not count). ``mean`` per model: the figures over the training and unseen objects, ``lift_ratio`` = sampled trial-0
Lift / training-data trial-0 Lift on the training objects (goal >= 0.9), and sampled against optimised grasps per
second.
"""

from __future__ import annotations

import ast
import dataclasses
import inspect
import shutil
import tempfile
import time
from pathlib import Path

from .common import TASK_PARTS, BenchConfigError, Recorder, apply_overrides, check_objects, hand_touch, load_builtin
from .common import check_positive, task_region

#: the two models: the dataset's ``region`` each is trained on
MODELS = {"part": "prompt", "whole": "whole"}
#: TrainCfg overrides of the CPU run (a small model, a short run) unless ``full_size``; the EMA's horizon (~100
#: steps) short against the run: at the default 0.999 a 1,500-step run's EMA still holds 0.999^1500 = 22 % of the
#: initial weights, and its samples land metres from the object
CPU_TRAIN = {"steps": 1500, "batch_size": 64, "warmup_steps": 100, "lr": 5e-4, "ema_decay": 0.99, "views_per_unit": 8,
             "model.d_model": 64, "model.heads": 4, "model.layers": 2, "bps.n_points": 1024}


@dataclasses.dataclass
class SamplerEvalBench:
    """Grasps of the learned sampler from held-out views, simulated, against the optimiser and an unguided model."""

    device: str = "cpu"
    """Warp device of the datasets, the observations and the simulation (cpu, cuda:0); torch uses the same"""
    objects: tuple[str, ...] = ("mug", "bottle", "hammer", "pan", "spray_bottle", "drill")
    """built-in objects of the training data, each with its task part as the prompt"""
    unseen: tuple[str, ...] = ("screwdriver", "knife")
    """built-in objects never trained on, sampled and evaluated on their task part"""
    seeds: int | None = None
    """units per object and dataset (seeds 0 ..; None: 2 on the CPU, 8 on CUDA)"""
    grasps: int | None = None
    """grasps optimised per unit, DatasetCfg.n_grasps (None: 32 on the CPU, 1024 on CUDA)"""
    set: tuple[str, ...] = ()
    """DatasetCfg overrides KEY=VALUE of both datasets (perturbations=2 optimize.n_iters=200)"""
    full_size: bool = False
    """train with the TrainCfg defaults on the CPU too (else the small CPU model and run, CPU_TRAIN)"""
    steps: int | None = None
    """training steps (None: the CPU run's 1,500, the TrainCfg default on CUDA)"""
    train_set: tuple[str, ...] = ()
    """TrainCfg overrides KEY=VALUE of both models (batch_size=128 model.layers=2)"""
    n: int = 32
    """grasps sampled per held-out view"""
    views: int = 2
    """held-out depth views per object"""
    sample_set: tuple[str, ...] = ()
    """extra sample_grasps keyword arguments KEY=VALUE, refused unless sample_grasps takes them"""
    refine_steps: int = 0
    """also simulate the samples refined by this many optimiser steps on the object and ranked (sampler.refine_grasps;
    rows of model '<model>+refined'; 0: raw samples only)"""
    touch_distance: float = 0.002
    """hand surface samples closer to the object than this [m] (or inside it) touch it"""
    touch_spacing: float = 0.004
    """hand surface sample spacing [m]"""
    work: Path | None = None
    """keep the datasets and models here, reused by a rerun (None: a temporary folder, removed at the end)"""
    out: Path = Path("outputs/bench/sampler_eval.json")
    """JSON output [path]"""


# ---------------------------------------------------------------------------------------------------------------------
# configs


def sample_kwargs(items) -> dict:
    """``--sample-set`` as keyword arguments of :func:`sample_grasps`; a :class:`BenchConfigError` for one it does
    not take."""
    from ifg_warp.sampler import sample_grasps

    takes = set(inspect.signature(sample_grasps).parameters) - {"checkpoint", "source", "n", "device", "seed"}
    out = {}
    for kv in items:
        k, sep, v = kv.partition("=")
        k = k.strip()
        if not sep or not k:
            raise BenchConfigError(f"--sample-set {kv!r}: expected KEY=VALUE")
        if k not in takes:
            raise BenchConfigError(f"--sample-set {k!r}: sample_grasps takes none; it takes {sorted(takes)}")
        try:
            out[k] = ast.literal_eval(v.strip())
        except (ValueError, SyntaxError):
            out[k] = v.strip()
    return out


def dataset_cfgs(cfg: SamplerEvalBench, folder: Path, cuda: bool) -> dict:
    """model -> [DatasetCfg, ...]: the ``part`` dataset as one config per task part (units of several prompts in
    one folder), the ``whole`` dataset as one config."""
    from ifg_warp.dataset import DatasetCfg, DatasetCfgError

    seeds = cfg.seeds if cfg.seeds is not None else (8 if cuda else 2)
    grasps = cfg.grasps if cfg.grasps is not None else (1024 if cuda else 32)
    check_positive(seeds=seeds, grasps=grasps)
    base = DatasetCfg(out=str(folder / "data_part"), objects=("builtin:mug",), n_grasps=grasps,
                      seeds=tuple(range(seeds)), device=cfg.device)
    try:
        base = apply_overrides(base, cfg.set)
    except DatasetCfgError as e:
        raise BenchConfigError(f"--set: {e}") from e
    if base.region != "prompt":
        raise BenchConfigError("--set region: the benchmark builds one dataset of each region itself")
    parts = {}
    for name in cfg.objects:
        parts.setdefault(TASK_PARTS[name], []).append(f"builtin:{name}")
    return {"part": [base.override(objects=tuple(objs), prompts=(p,)) for p, objs in parts.items()],
            "whole": [base.override(out=str(folder / "data_whole"), region="whole", prompts=("whole",),
                                    objects=tuple(f"builtin:{n}" for n in cfg.objects))]}


def train_cfg(cfg: SamplerEvalBench, cuda: bool):
    """The TrainCfg of both models (dataset and out filled in per model)."""
    from ifg_warp.sampler import TrainCfg

    base = TrainCfg(dataset="-", device="cuda" if cuda else "cpu")
    if not cuda and not cfg.full_size:
        base = base.override(CPU_TRAIN)
    if cfg.steps is not None:
        check_positive(steps=cfg.steps)
        base = base.override(steps=cfg.steps)
    return apply_overrides(base, cfg.train_set)


def torch_device(dev) -> str:
    """The torch device of a Warp device (``cuda:0`` -> ``cuda:0``, ``cpu`` -> ``cpu``)."""
    return str(dev) if dev.is_cuda else "cpu"


# ---------------------------------------------------------------------------------------------------------------------
# metrics


def mean(xs) -> float:
    import numpy as np

    xs = [x for x in xs if x is not None and x == x]
    return float(np.mean(xs)) if xs else float("nan")


def grasp_metrics(g, obj, part_faces, cfg: SamplerEvalBench, dev, ev=None, max_pen: float | None = None) -> dict:
    """Touch, hit rate, penetration of the grasps ``g`` and, with ``ev`` (their EvalResult), the simulated
    success."""
    import numpy as np

    t = hand_touch(g, obj, part_faces, touch_distance=cfg.touch_distance, spacing=cfg.touch_spacing, device=dev)
    touching, on = t["touching"], t["on_part"]
    hit = (touching > 0) & (on >= 0.5 * np.maximum(touching, 1))
    out = {"grasps": int(len(g)), "touching": float(np.mean(touching > 0)) if len(g) else float("nan"),
           "touch_on_part": float(on.sum() / touching.sum()) if touching.sum() else float("nan"),
           "hit_rate": float(hit.mean()) if len(g) else float("nan"),
           "median_penetration_mm": float(np.median(t["penetration"]) * 1e3) if len(g) else float("nan")}
    if max_pen is not None and len(g):
        out["within_max_penetration"] = float(np.mean(t["penetration"] <= max_pen))
    if ev is not None:
        for task in ev.tasks:
            k = ev.task_index(task)
            out[task] = float(np.mean(ev.success[:, k, 0]))
            out[f"{task}_label"] = float(np.mean(ev.label[:, k]))
        lift = ev.task_index("lift") if "lift" in ev.tasks else 0
        out["functional"] = float(np.mean(ev.success[:, lift, 0] & hit))
        reasons, counts = np.unique(np.asarray(ev.reason)[:, lift, 0].astype(str), return_counts=True)
        out["lift_reasons"] = {str(r): int(c) for r, c in zip(reasons, counts)}
        out["start_collision"] = float(np.mean(np.asarray(ev.reason)[:, :, 0].astype(str) == "start_collision"))
    return out


def data_rows(model: str, folder: Path, tcfg, cfg: SamplerEvalBench, dev) -> list[dict]:
    """Per training object: the dataset's grasps (every simulated one and those the model trained on), their
    trial-0 Lift and hit rate, and the optimiser's grasps per second."""
    import numpy as np

    from ifg_warp.dataset import Manifest, read_shard
    from ifg_warp.hand import GraspSet
    from ifg_warp.sampler.data import grasp_filter

    man = Manifest.load(folder)
    rows = []
    for name in cfg.objects:
        recs = [(u, r) for u, r in man.units.items() if r["state"] == "done"
                and r["unit"]["mesh"]["source"] == f"builtin:{name}"]
        shards = [read_shard(folder / r["shard"], u) for u, r in recs]
        obj = load_builtin(name)
        per_unit = [s.attrs["n_optimised"] / s.attrs["timings"]["optimize_s"] for s in shards
                    if s.attrs["timings"].get("optimize_s")]
        row = {"kind": "data", "model": model, "object": name, "part": TASK_PARTS[name], "units": len(shards),
               "failed_units": sum(r["state"] == "failed" for r in man.units.values()
                                   if r["unit"]["mesh"]["source"] == f"builtin:{name}"),
               "optimised": sum(s.attrs["n_optimised"] for s in shards),
               "valid": sum(s.attrs["n_valid"] for s in shards),
               "optimize_s": float(sum(s.attrs["timings"]["optimize_s"] for s in shards)),
               "optimiser_grasps_per_s": float(np.median(per_unit)) if per_unit else float("nan"),
               "shard_device": sorted({str(s.attrs.get("device")) for s in shards})}
        for tag, pick in (("simulated", lambda s: np.ones(len(s), bool)),
                          ("training", lambda s: grasp_filter(s, tcfg, "shard"))):
            sel = [(s, pick(s)) for s in shards]
            sel = [(s, m) for s, m in sel if m.any()]
            if not sel:
                row[tag] = {"grasps": 0}
                continue
            a = {k: np.concatenate([s.arrays[k][m] for s, m in sel]) for k in
                 ("wrist_pos", "wrist_rot", "grasp_q", "pregrasp_q", "squeeze_q")}
            g = GraspSet(str(sel[0][0].attrs["hand"]), [str(x) for x in sel[0][0].arrays["joint_names"]], **a)
            q = grasp_metrics(g, obj, task_region(obj, name), cfg, dev)
            tasks = list(sel[0][0].attrs["tasks"])
            succ = np.concatenate([s.arrays["eval/success"][m] for s, m in sel])
            label = np.concatenate([s.arrays["eval/label"][m] for s, m in sel])
            for k, task in enumerate(tasks):
                q[task] = float(np.mean(succ[:, k, 0]))
                q[f"{task}_label"] = float(np.mean(label[:, k]))
            row[tag] = q
        rows.append(row)
    return rows


# ---------------------------------------------------------------------------------------------------------------------
# the summary


def summary(rows: list[dict]) -> dict:
    """Per model: the sampled figures over the training and unseen objects, the training data's, their ratio and the
    grasps per second of sampler and optimiser."""
    out = {}
    keys = ("lift", "lift_label", "pick_shake", "pick_shake_label", "hit_rate", "touch_on_part", "functional",
            "median_penetration_mm", "within_max_penetration", "start_collision")
    for model in dict.fromkeys([*MODELS, *(r["model"] for r in rows)]):
        data = [r for r in rows if r["kind"] == "data" and r["model"] == model.split("+")[0]]
        smp = [r for r in rows if r["kind"] == "sample" and r["model"] == model]
        if not smp and not data:
            continue
        m = {}
        for split in ("train", "unseen"):
            sel = [r for r in smp if r["split"] == split]
            if sel:
                m[split] = {k: mean([r.get(k) for r in sel]) for k in keys} | {"objects": len(sel)}
        for tag in ("simulated", "training"):
            m[f"data_{tag}"] = {k: mean([r[tag].get(k) for r in data]) for k in ("lift", "pick_shake", "hit_rate",
                                                                                   "touch_on_part")}
        if "train" in m:
            lt = m["data_training"]["lift"]
            m["lift_ratio"] = m["train"]["lift"] / lt if lt else float("nan")
            ls = m["data_simulated"]["lift"]
            m["lift_ratio_simulated"] = m["train"]["lift"] / ls if ls else float("nan")
            m["goal_lift_ratio"] = 0.9
            m["goal_met"] = bool(m["lift_ratio"] >= 0.9)
        n, s = sum(r["grasps"] for r in smp), sum(r["sample_s"] for r in smp)
        m["sampler_grasps_per_s"] = n / s if s else float("nan")
        m["optimiser_grasps_per_s"] = mean([r["optimiser_grasps_per_s"] for r in data])
        m["speedup"] = m["sampler_grasps_per_s"] / m["optimiser_grasps_per_s"] if data else float("nan")
        out[model] = m
    return out


def report_section(d: dict, name: str) -> str:
    """The docs/benchmarks.md section of one ``sampler-eval`` file: the means per model and split, then every
    object's row."""
    from .tables import card, num, pct, rerun, table

    c = d["config"]
    tc, dc = c["train"], c["dataset"]
    intro = (f"### {card(d)}: {'tiny' if 'tiny' in d.get('scale', '') else 'full'} scale\n\n{', '.join(d['objects'])} ({d['seeds']} units each of "
             f"{d['grasps']} grasps, d = {d['perturbations']}; unseen: {', '.join(d['unseen']) or 'none'}); "
             f"{tc['steps']:,} training steps of batch {tc['batch_size']}, d_model {tc['model']['d_model']} x "
             f"{tc['model']['layers']} blocks, {tc['bps']['n_points']:,} basis points, {tc['views_per_unit']} views "
             f"per unit; {c['benchmark']['n']} grasps from each of {c['benchmark']['views']} held-out views per "
             f"object, raw samples{' with ' + str(d['sample_kwargs']) if d.get('sample_kwargs') else ''}; optimiser "
             f"{dc['optimize']['n_iters']} steps. Date {str(d['date'])[:10]}.")
    built = [r for r in d["rows"] if r["kind"] == "dataset"]
    if built and not any(r["ran"] for r in built):
        intro += (" The datasets, and with them the optimiser's timings, come from the shards an earlier run of the "
                  f"same command left in its `--work` folder ({', '.join(sorted({x for r in d['rows'] if r['kind'] == 'data' for x in r['shard_device']}))}).")
    intro += "\n\n"
    rows = []
    for model, m in d.get("mean", {}).items():
        for split in ("train", "unseen"):
            if split not in m:
                continue
            s, train = m[split], split == "train"
            rows.append([model, f"{split} ({s['objects']})", pct(s["lift"]),
                         pct(m["data_training"]["lift"]) if train else "-",
                         f"**{num(m['lift_ratio'])}**" if train else "-", pct(s["pick_shake"]), pct(s["hit_rate"]),
                         pct(m["data_training"]["hit_rate"]) if train else "-", pct(s["functional"]),
                         num(s["median_penetration_mm"], ".1f"), f"{m['sampler_grasps_per_s']:,.0f}",
                         num(m["optimiser_grasps_per_s"], ".1f")])
    head = ["model", "objects", "Lift", "data Lift", "ratio (goal 0.9)", "P&S", "hit rate", "data hit rate",
            "functional", "pen. mm", "sampled grasps/s", "optimised grasps/s"]
    per = [[r["model"], f"{r['object']} ({r['split']})", pct(r.get("lift")), pct(r.get("pick_shake")),
            pct(r["touching"]), pct(r["hit_rate"]), pct(r["touch_on_part"]), pct(r["functional"]), pct(r.get("start_collision"))]
           for r in d["rows"] if r["kind"] == "sample"]
    return (intro + table(head, rows) + "\nPer object:\n\n"
            + table(["model", "object", "Lift", "P&S", "touching", "hit rate", "touch on part", "functional", "start collision"],
                    per) + "\n" + rerun(f"ifg-warp bench sampler-eval --out docs/bench/{name}"))


# ---------------------------------------------------------------------------------------------------------------------
# the run


def held_out_views(cfg: SamplerEvalBench, dcfg, names, views_per_unit: int, obs_cfg, dev) -> dict:
    """object -> [(seed, cloud), ...]: the held-out views of every object (see the module docstring)."""
    from ifg_warp.dataset import plan_units
    from ifg_warp.sampler import observe
    from ifg_warp.sampler.data import view_seed

    out = {}
    for name in names:
        unit = plan_units(dcfg.override(objects=(f"builtin:{name}",), prompts=(TASK_PARTS[name],), seeds=(0,)))[0]
        obj = load_builtin(name)
        out[name] = []
        for k in range(cfg.views):
            seed = view_seed(unit.unit_id, views_per_unit + k)
            t = time.perf_counter()
            cloud = observe(obj, obs_cfg, seed=seed, device=dev).points
            out[name].append((seed, cloud, time.perf_counter() - t))
    return out


def sample_row(model: str, name: str, split: str, ck, views, dcfg, tcfg, cfg: SamplerEvalBench, dev, tdev,
               kwargs, refine: int = 0) -> dict:
    """Sample from every held-out view of ``name`` (with ``refine`` > 0: then refined by that many optimiser steps on
    the object, on the task part for the ``part`` model, ranked), simulate, measure."""
    import numpy as np

    from ifg_warp.hand import GraspSet
    from ifg_warp.sampler import sample_grasps
    from ifg_warp.sim import evaluate

    obj = load_builtin(name)
    sets, secs = [], 0.0
    for k, (_, cloud, _) in enumerate(views):
        t = time.perf_counter()
        sets.append(sample_grasps(ck, cloud, cfg.n, device=tdev, seed=k, **kwargs))
        secs += time.perf_counter() - t
    g0 = sets[0]
    g = GraspSet(g0.hand, g0.joint_names, *(np.concatenate([getattr(s, f) for s in sets]) for f in
                                            ("wrist_pos", "wrist_rot", "grasp_q", "pregrasp_q", "squeeze_q")))
    if refine:
        from ifg_warp.sampler import refine_grasps

        t = time.perf_counter()
        region = task_region(obj, name) if model == "part" else None
        g = refine_grasps(g, obj, region, steps=refine, cfg=dcfg.optimize, device=dev, seed=0).grasps
        secs += time.perf_counter() - t
        model = f"{model}+refined"
    t = time.perf_counter()
    ev = evaluate(g, obj, tasks=tuple(dcfg.tasks), perturbations=dcfg.perturbations, cfg=dcfg.sim, device=dev)
    sim_s = time.perf_counter() - t
    row = {"kind": "sample", "model": model, "object": name, "part": TASK_PARTS[name], "split": split,
           "views": [int(s) for s, _, _ in views], "cloud_points": [int(len(c)) for _, c, _ in views],
           "observe_s": float(sum(s for _, _, s in views)), "sample_s": secs, "grasps_per_s": len(g) / secs,
           "simulate_s": sim_s}
    row.update(grasp_metrics(g, obj, task_region(obj, name), cfg, dev, ev, dcfg.optimize.validity.max_penetration))
    return row


def run(cfg: SamplerEvalBench) -> dict:
    """Run the benchmark; writes ``cfg.out`` after every row and returns the JSON document."""
    from ifg_warp.dataset import build_dataset
    from ifg_warp.runtime import resolve_device
    from ifg_warp.sampler import train
    from ifg_warp.sampler.checkpoint import load_checkpoint
    from ifg_warp.synthesis import optimize

    check_objects(cfg.objects)
    check_objects(cfg.unseen)
    if not cfg.objects:
        raise BenchConfigError("--objects: name at least one built-in object to train on")
    if set(cfg.objects) & set(cfg.unseen):
        raise BenchConfigError(f"--unseen: {sorted(set(cfg.objects) & set(cfg.unseen))} are training objects")
    check_positive(n=cfg.n, views=cfg.views)
    if isinstance(cfg.refine_steps, bool) or not isinstance(cfg.refine_steps, int) or cfg.refine_steps < 0:
        raise BenchConfigError(f"--refine-steps must be an integer >= 0, got {cfg.refine_steps!r}")
    if not cfg.touch_distance > 0 or not cfg.touch_spacing > 0:
        raise BenchConfigError("--touch-distance and --touch-spacing must be > 0 [m]")
    kwargs = sample_kwargs(cfg.sample_set)
    dev = resolve_device(cfg.device)
    tmp = None
    folder = Path(cfg.work) if cfg.work is not None else Path(tmp := tempfile.mkdtemp(prefix="ifg_warp_eval_"))
    try:
        dcfgs = dataset_cfgs(cfg, folder, dev.is_cuda)
        tcfg = train_cfg(cfg, dev.is_cuda)
        tdev = torch_device(dev)
        first = dcfgs["part"][0]
        rec = Recorder("sampler_eval", cfg, dev, torch=True, objects=list(cfg.objects), unseen=list(cfg.unseen),
                       grasps=first.n_grasps, seeds=len(first.seeds), perturbations=first.perturbations,
                       tasks=list(first.tasks), scale="CPU, tiny" if not dev.is_cuda and not cfg.full_size else "full",
                       sample_kwargs=kwargs)
        rec.config("dataset", {k: v for k, v in first.to_dict().items() if k not in ("out", "objects", "prompts")})
        rec.config("train", {k: v for k, v in tcfg.to_dict().items() if k not in ("dataset", "out")})
        rec.write()
        t = time.perf_counter()  # kernel compiles, not part of the optimiser's timed units
        obj = load_builtin(cfg.objects[0])
        optimize(obj, task_region(obj, cfg.objects[0]), n_grasps=min(first.n_grasps, 4), device=dev,
                 cfg=first.optimize.override(n_iters=2, refine_iters=0, progress=False))
        rec.write(warmup_s=time.perf_counter() - t)
        cks = {}
        for model, cfgs in dcfgs.items():
            t = time.perf_counter()
            built = [build_dataset(d) for d in cfgs]
            rec.add({"kind": "dataset", "model": model, "seconds": time.perf_counter() - t,
                     "units": sum(b["units"] for b in built), "ran": sum(b["ran"] for b in built),
                     "failed": sum(b["failed"] for b in built), "grasps": sum(b["grasps"] for b in built)})
            print(rec.rows[-1], flush=True)
            for row in data_rows(model, Path(cfgs[0].out), tcfg, cfg, dev):
                rec.add(row, mean=summary(rec.rows))
                print({k: row[k] for k in ("model", "object", "optimised", "valid")},
                      {t: {k: row[t].get(k) for k in ("grasps", "lift", "hit_rate")} for t in ("simulated", "training")},
                      flush=True)
            t = time.perf_counter()
            res = train(tcfg.override(dataset=cfgs[0].out, out=str(folder / f"model_{model}")), progress=False)
            rec.add({"kind": "train", "model": model, "seconds": time.perf_counter() - t, **res.summary()})
            print(rec.rows[-1], flush=True)
            cks[model] = load_checkpoint(res.final)
        names = [(n, "train") for n in cfg.objects] + [(n, "unseen") for n in cfg.unseen]
        views = held_out_views(cfg, first, [n for n, _ in names], tcfg.views_per_unit, tcfg.observation, dev)
        for model, ck in cks.items():
            from ifg_warp.sampler import sample_grasps

            sample_grasps(ck, views[names[0][0]][0][1], cfg.n, device=tdev, **kwargs)  # warm-up: BPS JIT, allocator
            for name, split in names:
                for steps in (0, cfg.refine_steps) if cfg.refine_steps else (0,):
                    row = sample_row(model, name, split, ck, views[name], first, tcfg, cfg, dev, tdev, kwargs, steps)
                    rec.add(row, mean=summary(rec.rows))
                    print({k: (round(v, 3) if isinstance(v, float) else v) for k, v in row.items()
                           if k in ("model", "object", "split", "lift", "hit_rate", "functional", "grasps_per_s")},
                          flush=True)
        out = rec.write(mean=summary(rec.rows))
        for model, m in out["mean"].items():
            print(model, {k: v for k, v in m.items() if not isinstance(v, dict)}, flush=True)
        return out
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    import tyro

    run(tyro.cli(SamplerEvalBench))
