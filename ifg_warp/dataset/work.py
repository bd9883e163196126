"""One unit of work: (config, unit) -> shard, a pure function of its inputs (:func:`compute_unit`).

The stages run in order: load the mesh, propose the region of the prompt (the whole object with ``region:
whole``), optimise ``n_grasps`` grasps with the
unit's seed, keep the valid ones (all with ``keep_invalid``), simulate them (Lift and Pick & Shake, d
perturbations; unless ``evaluate`` is False) and keep those whose smooth labels reach ``min_label``. A stage that
fails raises :class:`UnitError` naming the stage. Nothing here writes the manifest: a Ray worker
(:mod:`~ifg_warp.dataset.ray_backend`) runs the same function and hands the shard back.
"""

from __future__ import annotations

import platform
import sys
import time

import numpy as np
import yaml

from .config import UNITS, DatasetCfg, settings_digest
from .shards import SHARD_FORMAT, Shard
from .units import BUILTIN, Unit

#: packages whose versions each shard records
VERSIONED = ("ifg-warp", "warp-lang", "newton", "mujoco", "mujoco-warp", "numpy", "scipy", "trimesh", "h5py")
#: the frames and units every shard states (attribute ``frames``)
FRAMES = ("object frame: the mesh as loaded, in metres (file units x objects scale x the unit's scale), its up "
          "axis turned to +z (against gravity), origin and orientation of the file otherwise; wrist_pos / wrist_rot: "
          "the palm frame (palm_lower link) in the object frame [m], rotation columns = palm axes; joints [rad] in "
          "the order of joint_names")

#: the last loaded object and region, reused by the next unit of the same object, scale and device (and prompt and
#: settings, for the region)
_cache: dict = {}
#: the stages of a shard's ``timings`` attribute, in the order they run; they sum to the wall time of
#: :func:`compute_unit` (``timings["evaluate"]`` adds ``evaluate``'s own split, ``EvalResult.settings["timings"]``)
STAGES = ("load_s", "region_s", "optimize_s", "scene_build_s", "simulate_s", "assemble_s")


def clear_cache() -> None:
    """Forget what is kept for the next unit: the loaded object, its region and the simulator's scene
    (``ifg_warp.sim.clear_scene_cache``); the next unit loads, proposes and builds afresh."""
    from ..sim import clear_scene_cache

    _cache.clear()
    clear_scene_cache()


class UnitError(RuntimeError):
    """A unit that failed; ``stage`` is load, region, optimize, simulate or write, the message says why."""

    def __init__(self, stage: str, message: str):
        super().__init__(f"{stage}: {message}")
        self.stage = stage


def error_line(e: BaseException) -> str:
    """An exception as one line (the stage prefix of a unit error kept; whitespace runs collapsed): the ``error``
    of a failed unit in the manifest."""
    msg = " ".join(str(e).split())
    if isinstance(e, UnitError):
        return msg
    return f"{type(e).__name__}: {msg}" if msg else type(e).__name__


def package_versions() -> dict:
    """Installed versions of :data:`VERSIONED` and Python (None for a package that is not installed)."""
    from importlib import metadata

    out = {"python": platform.python_version()}
    for name in VERSIONED:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def device_record(dev) -> dict:
    """The Warp device and what it is: its name, and the CPU or GPU model."""
    import warp as wp

    name = str(dev)
    model = wp.get_device(dev).name if dev.is_cuda else (platform.processor() or platform.machine())
    return {"device": name, "device_name": model, "platform": sys.platform}


def load_unit_object(unit: Unit, device):
    """The ObjectMesh of the unit (its source read with its mesh options and the unit's scale)."""
    from ..objects import builtin_object, load_object

    m = unit.mesh
    key = ("mesh", m, unit.scale, str(device))
    if _cache.get("mesh_key") == key:
        return _cache["mesh"]
    src = builtin_object(m.source[len(BUILTIN):]) if m.source.startswith(BUILTIN) else m.source
    obj = load_object(src, name=m.object_id, scale=m.scale * unit.scale, units=m.units, up_axis=m.up_axis,
                      simplify_to=m.simplify_to, device=device)
    _cache.clear()
    _cache.update(mesh_key=key, mesh=obj)
    return obj


def unit_region(cfg: DatasetCfg, unit: Unit, obj, dev):
    """(label, segmenter name, face indices) of the unit's prompt on ``obj``."""
    from ..regions import GeometricSegmenter, PartLabelSegmenter, RegionError, propose_regions

    # the config is part of the key: a process (a Ray worker, a Python program) may compute units of several configs
    key = ("region", unit.mesh, unit.scale, unit.prompt, str(dev), settings_digest(cfg))
    if _cache.get("region_key") == key:
        return _cache["region"]
    seg = {"labels": lambda: PartLabelSegmenter(obj), "geometric": lambda: GeometricSegmenter(obj, device=dev),
           "auto": lambda: None}[cfg.segmenter]()
    res = propose_regions(obj, unit.prompt, segmenter=seg, n_views=cfg.n_views, cfg=cfg.regions, device=dev)
    label = res.labels[0]
    faces = np.asarray(res.region_faces[label], dtype=np.int64)
    if faces.size == 0:
        raise RegionError(f"the region proposal for prompt {unit.prompt!r} selected no faces on {obj.name!r}")
    _cache.update(region_key=key, region=(label, res.segmenter, faces))
    return _cache["region"]


def stage_error(stage: str, e: Exception) -> UnitError:
    msg = " ".join(str(e).split()) or type(e).__name__
    return UnitError(stage, f"{type(e).__name__}: {msg}")


def compute_unit(cfg: DatasetCfg, unit: Unit, device=None) -> Shard:
    """The shard of ``unit``: its kept grasps, their energies, validity and (with ``cfg.evaluate``) simulation
    outcomes, the region, and the records (object, file hash, config, versions, device). The same config, unit
    and device give the same arrays; a failure is a :class:`UnitError`."""
    from ..runtime import resolve_device
    from .faults import unit_start

    unit_start(unit.unit_id)
    dev = resolve_device(cfg.device if device is None else device)
    t = {}
    t0 = time.perf_counter()
    try:
        obj = load_unit_object(unit, dev)
    except Exception as e:
        raise stage_error("load", e) from e
    t["load_s"] = time.perf_counter() - t0
    try:
        if cfg.region == "whole":  # unguided: every face, the optimiser seeded on the whole object
            label, segmenter, faces = "whole", "none", np.arange(len(obj.trimesh.faces), dtype=np.int64)
        else:
            label, segmenter, faces = unit_region(cfg, unit, obj, dev)
    except Exception as e:
        raise stage_error("region", e) from e
    t["region_s"] = time.perf_counter() - t0 - sum(t.values())
    try:
        from ..synthesis import optimize

        res = optimize(obj, None if cfg.region == "whole" else faces, n_grasps=cfg.n_grasps, cfg=cfg.optimize.override(progress=False), device=dev,
                       seed=unit.seed)
    except Exception as e:
        raise stage_error("optimize", e) from e
    t["optimize_s"] = time.perf_counter() - t0 - sum(t.values())
    valid = np.asarray(res.valid, bool)
    idx = np.arange(len(valid)) if cfg.keep_invalid else np.flatnonzero(valid)
    ev = None
    if cfg.evaluate and len(idx):
        try:
            from ..sim import evaluate

            sim = cfg.sim if unit.mesh.mass is None else cfg.sim.override({"object.mass": unit.mesh.mass})
            ev = evaluate(res.grasps.subset(idx), obj, tasks=tuple(cfg.tasks), perturbations=cfg.perturbations,
                          cfg=sim, device=dev)
        except Exception as e:
            raise stage_error("simulate", e) from e
        keep = np.all(np.asarray(ev.label) >= cfg.min_label - 1e-12, axis=1)
    else:
        keep = np.ones(len(idx), bool)
    sim_s = time.perf_counter() - t0 - sum(t.values())
    t["scene_build_s"] = 0.0 if ev is None else min(float(ev.settings["timings"]["scene_build_s"]), sim_s)
    t["simulate_s"] = sim_s - t["scene_build_s"]
    arrays = grasp_arrays(res, idx, keep)
    if cfg.evaluate:
        arrays.update(eval_arrays(cfg, ev, keep, len(res.grasps.joint_names)))
    arrays["region_faces"] = faces
    m = unit.mesh
    plain = {k: v for k, v in cfg.to_dict().items() if k != "out"}
    attrs = {"format": SHARD_FORMAT, "unit_id": unit.unit_id, "settings_digest": settings_digest(cfg),
             "object_id": m.object_id, "source": m.source, "file_sha256": m.file_sha256, "units": m.units,
             "up_axis": m.up_axis, "object_scale": float(m.scale), "scale": float(unit.scale),
             "metres_per_unit": float(np.float64(m.scale) * unit.scale * UNITS[m.units]),
             "mass_kg": float(ev.settings.get("object_mass", np.nan)) if ev is not None else
             (np.nan if m.mass is None else float(m.mass)),
             "prompt": unit.prompt, "label": label, "segmenter": segmenter, "seed": int(unit.seed),
             "hand": res.grasps.hand, "frames": FRAMES, "evaluated": bool(cfg.evaluate),
             "n_optimised": int(len(valid)), "n_valid": int(valid.sum()), "n_simulated": 0 if ev is None else len(idx),
             "n_kept": int(keep.sum()), "config": yaml.safe_dump(plain, sort_keys=False),
             "versions": package_versions(), **device_record(dev), "timings": t}
    if cfg.evaluate:
        attrs.update(tasks=list(cfg.tasks), perturbations=int(cfg.perturbations),
                     sim_settings={} if ev is None else {k: ev.settings[k] for k in
                                                         ("physics", "contact", "object", "drives", "protocol",
                                                          "success", "backend")})
    t["assemble_s"] = time.perf_counter() - t0 - sum(t.values())
    if ev is not None:
        t["evaluate"] = dict(ev.settings["timings"])
    return Shard(attrs=attrs, arrays=arrays)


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
