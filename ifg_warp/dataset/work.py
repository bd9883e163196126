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
from .unit_parts import UnitError, eval_arrays, grasp_arrays, kept_and_timed, stage_error  # noqa: F401 (UnitError)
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

    from .scene_units import is_scene_unit, load_unit_scene

    if is_scene_unit(unit):  # the target of the scene, in its object frame
        _, sm, target = load_unit_scene(unit, device)
        return sm.objects[sm.index(target)]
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


def compute_unit(cfg: DatasetCfg, unit: Unit, device=None) -> Shard:
    """The shard of ``unit``: its kept grasps, their energies, validity and (with ``cfg.evaluate``) simulation
    outcomes, the region, and the records (object, file hash, config, versions, device). The same config, unit
    and device give the same arrays; a failure is a :class:`UnitError`."""
    from ..runtime import resolve_device
    from .faults import unit_start

    unit_start(unit.unit_id)
    dev = resolve_device(cfg.device if device is None else device)
    from .scene_units import compute_scene_unit, is_scene_unit

    if is_scene_unit(unit):
        return assemble_shard(cfg, unit, dev, *compute_scene_unit(cfg, unit, dev))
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

        res = optimize(obj, None if cfg.region == "whole" else faces, n_grasps=cfg.n_grasps,
                       cfg=cfg.optimize.override(progress=False), device=dev, seed=unit.seed)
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
    keep = kept_and_timed(cfg, ev, len(idx), t, t0)
    arrays = grasp_arrays(res, idx, keep)
    if cfg.evaluate:
        arrays.update(eval_arrays(cfg, ev, keep, len(res.grasps.joint_names)))
    arrays["region_faces"] = faces
    return assemble_shard(cfg, unit, dev, res, valid, idx, keep, ev, arrays, t, t0, label, segmenter)


def assemble_shard(cfg: DatasetCfg, unit: Unit, dev, res, valid, idx, keep, ev, arrays: dict, t: dict, t0: float,
                   label: str, segmenter: str, extra: dict | None = None) -> Shard:
    """The shard of a computed unit: ``arrays`` with the attributes (records of the unit, the config, the versions,
    the device, the counts, ``timings`` ``t`` since ``t0``) and ``extra`` attributes."""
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
             "versions": package_versions(), **device_record(dev), "timings": t, **(extra or {})}
    if cfg.evaluate:
        attrs.update(tasks=list(cfg.tasks), perturbations=int(cfg.perturbations),
                     sim_overflow_runs=0 if ev is None else int(ev.settings.get("capacity_overflow_runs", 0)),
                     sim_settings={} if ev is None else {k: ev.settings[k] for k in
                                                         ("physics", "contact", "object", "drives", "protocol",
                                                          "success", "backend")})
    t["assemble_s"] = time.perf_counter() - t0 - sum(t.values())
    if ev is not None:
        t["evaluate"] = dict(ev.settings["timings"])
    return Shard(attrs=attrs, arrays=arrays)
