"""Dataset throughput end to end: sim-validated grasps per second of wall time for whole units of the dataset engine.

Per built-in object, one unit (its task part as the prompt, scale 1, seed 0) at the dataset defaults otherwise
(:class:`~ifg_warp.dataset.DatasetCfg`): :func:`~ifg_warp.dataset.compute_unit` (load, region, optimise, scene
build, simulate, assemble) and :func:`~ifg_warp.dataset.write_shard`, timed per stage. *Validated* grasps are the
shard's trial-0 Lift successes (the grasp itself held in the Lift task); per row their count per second of the
unit's wall time, and over the objects the mean rate, the mean seconds of each stage and its share of the wall
time. The simulate stage's scene build (convex pieces, template, models and solvers) is its own stage. With
``--units-per-object`` above 1 the later units of an object (seeds 1, 2, ...) reuse its loaded mesh, region and
simulator scene, as a dataset's units of one object do (``mean_by_unit``: the means of the first, second, ... units).

The warm-up (not timed, reported under ``warmup``) runs a whole unit of the first object (kernel JIT, module
loads) and fills the convex-decomposition cache of every object (decomposed once per object and scale in a
dataset, its disk cache read by every later unit)::

    ifg-warp bench throughput --batch 16 --objects mug hammer       # CPU, 64 grasps per unit by default
    ifg-warp bench throughput --device cuda:0 --batch 1024
"""

from __future__ import annotations

import dataclasses
import tempfile
import time
from pathlib import Path

from .common import TASK_PARTS, BenchConfigError, Recorder, apply_overrides, check_objects, check_positive

#: the stages of a row, in the order they run; they sum to the unit's wall time (``write_s`` = assembling the
#: shard's arrays and attributes + writing the file)
STAGES = ("load_s", "region_s", "optimize_s", "scene_build_s", "simulate_s", "write_s")


@dataclasses.dataclass
class ThroughputBench:
    """Sim-validated grasps per second of whole dataset units on the built-in objects, per object and stage."""

    device: str = "cpu"
    """Warp device (cpu: MuJoCo C; cuda:0: MuJoCo Warp)"""
    batch: int | None = None
    """grasps optimised per unit, DatasetCfg.n_grasps (None: 64 on the CPU, 1024 on CUDA)"""
    perturbations: int = 5
    """d, perturbed copies of each grasp simulated besides the grasp itself (DatasetCfg.perturbations)"""
    objects: tuple[str, ...] = tuple(TASK_PARTS)
    """built-in objects, each with its task part as the prompt"""
    units_per_object: int = 1
    """units per object (seeds 0, 1, ...): the first loads the object, proposes its region and builds its scene, the
    later ones reuse them as a dataset's next units of an object do"""
    warmup: bool = True
    """run one unit of the first object first and fill every object's decomposition cache (not timed)"""
    set: tuple[str, ...] = ()
    """DatasetCfg overrides KEY=VALUE, dotted into nested configs (optimize.n_iters=200 sim.backend.cpu_workers=2)"""
    shards: Path | None = None
    """keep the shards in this folder (None: a temporary folder, removed at the end)"""
    out: Path = Path("outputs/bench/throughput.json")
    """JSON output [path]"""


def unit_config(cfg: ThroughputBench, name: str, n_grasps: int, folder: Path):
    """The DatasetCfg of object ``name``'s unit: the built-in object, its task part, the benchmark's grasps,
    perturbations, device and overrides."""
    from ifg_warp.dataset import DatasetCfg

    base = DatasetCfg(out=str(folder), objects=(f"builtin:{name}",), prompts=(TASK_PARTS[name],), n_grasps=n_grasps,
                      seeds=tuple(range(cfg.units_per_object)), perturbations=cfg.perturbations, device=cfg.device)
    return apply_overrides(base, cfg.set)


def validated(shard) -> int:
    """Trial-0 Lift successes of a shard (0 when it was not simulated or holds no Lift task)."""
    import numpy as np

    tasks = list(shard.attrs.get("tasks") or [])
    if not shard.attrs.get("evaluated") or "lift" not in tasks:
        return 0
    return int(np.count_nonzero(np.asarray(shard.arrays["eval/success"])[:, tasks.index("lift"), 0]))


def run_unit_timed(dcfg, unit, folder: Path, dev) -> tuple[dict, object]:
    """One unit as the dataset engine runs it (compute, then write), timed. Returns (row, shard): wall time, the
    stages of :data:`STAGES`, the counts and the simulation's own split."""
    from ifg_warp.dataset import compute_unit, shard_path, write_shard

    t0 = time.perf_counter()
    shard = compute_unit(dcfg, unit, dev)
    t1 = time.perf_counter()
    write_shard(shard_path(folder, unit.unit_id), shard)
    t2 = time.perf_counter()
    tm, a = shard.attrs["timings"], shard.attrs
    row = {"object": a["object_id"], "part": a["prompt"], "seed": a["seed"], "label": a["label"],
           "grasps": a["n_optimised"], "valid": a["n_valid"], "simulated": a["n_simulated"], "kept": a["n_kept"],
           "validated": validated(shard),
           "trials": a["n_simulated"] * (1 + dcfg.perturbations) * len(dcfg.tasks), "wall_s": t2 - t0,
           "compute_s": t1 - t0, **{k: float(tm[k]) for k in STAGES[:-1]},
           "write_s": float(tm["assemble_s"]) + (t2 - t1), "assemble_s": float(tm["assemble_s"]),
           "write_file_s": t2 - t1, "simulation": dict(tm.get("evaluate") or {}), "unit_id": unit.unit_id,
           "overflow_runs": int(a.get("sim_overflow_runs", 0))}
    row["validated_per_s"] = row["validated"] / row["wall_s"]
    row["stage_sum_s"] = float(sum(row[k] for k in STAGES))
    return row, shard


def summary(rows: list[dict]) -> dict:
    """Over the rows (units): their count and objects, the mean validated grasps per second (of the per-unit rates,
    and pooled: all validated over all wall time), the mean seconds of each stage and each stage's share of the mean
    wall time."""
    import numpy as np

    if not rows:
        return {}
    wall = float(np.mean([r["wall_s"] for r in rows]))
    stages = {k: float(np.mean([r[k] for r in rows])) for k in STAGES}
    sim_keys = sorted({k for r in rows for k in r["simulation"]})
    return {"units": len(rows), "objects": len({r["object"] for r in rows}),
            "validated_per_s": float(np.mean([r["validated_per_s"] for r in rows])),
            "validated_per_s_pooled": float(sum(r["validated"] for r in rows) / sum(r["wall_s"] for r in rows)),
            "validated": float(np.mean([r["validated"] for r in rows])), "wall_s": wall, "stages_s": stages,
            "share": {k: v / wall for k, v in stages.items()},
            "simulation_s": {k: float(np.mean([r["simulation"].get(k, 0.0) for r in rows])) for k in sim_keys}}


def summaries(rows: list[dict]) -> dict:
    """``mean``: the :func:`summary` of every row; with several units per object also ``mean_by_unit``: one per
    unit index (the first units, the second units, ...)."""
    seeds = sorted({r["seed"] for r in rows})
    out = {"mean": summary(rows)}
    if len(seeds) > 1:
        out["mean_by_unit"] = [summary([r for r in rows if r["seed"] == k]) for k in seeds]
    return out


def run(cfg: ThroughputBench) -> dict:
    """Run the benchmark; writes ``cfg.out`` after every object and returns the JSON document."""
    from ifg_warp.dataset import DatasetCfgError, compute_unit, plan_units
    from ifg_warp.dataset.work import clear_cache, load_unit_object
    from ifg_warp.runtime import resolve_device
    from ifg_warp.sim import object_pieces_for

    check_objects(cfg.objects)
    if not cfg.objects:
        raise BenchConfigError("--objects: name at least one built-in object")
    check_positive(units_per_object=cfg.units_per_object, **({} if cfg.batch is None else {"batch": cfg.batch}))
    dev = resolve_device(cfg.device)
    n_grasps = cfg.batch if cfg.batch is not None else (1024 if dev.is_cuda else 64)
    tmp = None
    folder = Path(cfg.shards) if cfg.shards is not None else Path(tmp := tempfile.mkdtemp(prefix="ifg_warp_bench_"))
    try:
        try:
            dcfgs = {name: unit_config(cfg, name, n_grasps, folder) for name in cfg.objects}  # all checked first
        except DatasetCfgError as e:
            raise BenchConfigError(f"--set: {e}") from e
        (folder / "shards").mkdir(parents=True, exist_ok=True)
        first = dcfgs[cfg.objects[0]]
        rec = Recorder("throughput", cfg, dev, grasps=n_grasps, perturbations=first.perturbations,
                       tasks=list(first.tasks), objects=list(cfg.objects), overrides=list(cfg.set))
        rec.config("dataset", {k: v for k, v in first.to_dict().items() if k not in ("out", "objects", "prompts")})
        units = {name: plan_units(d) for name, d in dcfgs.items()}
        rec.write()  # the header before the warm-up (on a fresh machine: kernel compiles, convex decompositions)
        if cfg.warmup:
            t = time.perf_counter()
            name = cfg.objects[0]
            tm = compute_unit(dcfgs[name], units[name][0], dev).attrs["timings"]
            warm = {"unit_s": time.perf_counter() - t, "unit_object": name, "decompose_s": {},
                    "stages_s": {k: float(tm[k]) for k in STAGES[:-1]}, "simulation": dict(tm.get("evaluate") or {})}
            for name, d in dcfgs.items():
                clear_cache()
                obj = load_unit_object(units[name][0], dev)
                t = time.perf_counter()
                object_pieces_for(obj, d.sim.object)
                warm["decompose_s"][name] = time.perf_counter() - t
                rec.write(warmup=warm)
        for name in cfg.objects:
            clear_cache()  # the object's first unit loads it, proposes its region and builds its scene
            for unit in units[name]:
                row, _ = run_unit_timed(dcfgs[name], unit, folder, dev)
                rec.add(row, **summaries(rec.rows))
                print({k: (round(v, 3) if isinstance(v, float) else v) for k, v in row.items() if k != "simulation"},
                      flush=True)
        out = rec.write(**summaries(rec.rows))
        m = out["mean"]
        print(f"validated grasps/s, mean over {m['units']} units of {m['objects']} objects: "
              f"{m['validated_per_s']:.2f}; share of the wall time: "
              + ", ".join(f"{k[:-2]} {v:.0%}" for k, v in m["share"].items()), flush=True)
        return out
    finally:
        clear_cache()
        if tmp is not None:
            import shutil

            shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    import tyro

    run(tyro.cli(ThroughputBench))
