"""Building a dataset (:func:`build_dataset`) and reporting its progress (:func:`dataset_status`).

The driver plans the units of the config, reconciles the manifest with the shards on disk, runs every pending unit
(:func:`~ifg_warp.dataset.work.compute_unit`, then :func:`~ifg_warp.dataset.shards.write_shard`) and rewrites the
manifest after each. A unit that raises is recorded as failed with its error and the run goes on; a rerun skips the
finished units (``retry_failed`` reruns the failed ones), so an interrupted run resumed gives the same dataset as an
uninterrupted one.
"""

from __future__ import annotations

import fcntl
import os
import tempfile
import time
from pathlib import Path

from .config import DatasetCfg, settings_digest
from .manifest import DONE, FAILED, PENDING, Manifest
from .shards import TMP_SUFFIX, ShardError, read_shard, shard_path, write_shard
from .units import Unit, plan_units

#: manifest record fields copied from a shard's attributes
COUNTS = ("n_optimised", "n_valid", "n_simulated")


class DatasetError(ValueError):
    """A dataset run that cannot start: an unwritable folder, a folder of other settings, a second run on it."""


def error_line(e: BaseException) -> str:
    """An exception as one line (the stage prefix of a unit error kept; whitespace runs collapsed)."""
    from .work import UnitError

    msg = " ".join(str(e).split())
    if isinstance(e, UnitError):
        return msg
    return f"{type(e).__name__}: {msg}" if msg else type(e).__name__


def prepare_folder(out: str) -> Path:
    """The dataset folder and its ``shards/``, created; a :class:`DatasetError` when it cannot be written."""
    folder = Path(out).expanduser().resolve()
    try:
        (folder / "shards").mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=folder / "shards"):
            pass
    except OSError as e:
        raise DatasetError(f"out {str(folder)!r} is not a writable folder: {e.strerror or e}") from e
    return folder


def lock_folder(folder: Path):
    """An exclusive lock on the folder (``.lock``, released when the process ends, even by SIGKILL)."""
    fh = open(folder / ".lock", "w")
    try:
        fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as e:
        fh.close()
        raise DatasetError(f"another `ifg-warp dataset` run is writing {str(folder)!r}") from e
    return fh


def merged_manifest(folder: Path, cfg: DatasetCfg, units: list[Unit]) -> Manifest:
    """The folder's manifest (a new one without) with every planned unit in plan order (units of an earlier plan
    kept after them); a :class:`DatasetError` when its shards were made with other settings."""
    digest = settings_digest(cfg)
    man = Manifest.load(folder)
    if man is None:
        man = Manifest(folder, digest)
    elif man.settings_digest != digest:
        raise DatasetError(f"{str(folder)!r} holds a dataset made with other settings (only objects, prompts, "
                           "scales, seeds and device may change between runs); choose another out folder")
    merged = {}
    for u in units:
        rec = dict(man.units.get(u.unit_id) or {"state": PENDING, "attempts": 0})
        rec.update(shard=f"shards/{u.unit_id}.h5", unit=u.to_dict())
        merged[u.unit_id] = rec
    for uid, rec in man.units.items():
        merged.setdefault(uid, rec)
    man.units = merged
    return man


def mark_done(rec: dict, shard) -> None:
    rec.update(state=DONE, n_grasps=int(shard.attrs["n_kept"]), **{k: int(shard.attrs[k]) for k in COUNTS})
    rec.pop("error", None)


def reconcile(man: Manifest, units: list[Unit]) -> int:
    """Make the manifest agree with the shards on disk: stray temporary files removed, a finished unit whose shard
    is gone set pending, a pending unit whose complete shard is in place (the run stopped between the rename and
    the manifest) set done, an unreadable shard removed. Returns the units adopted."""
    shards = man.folder / "shards"
    for p in shards.glob(f"*{TMP_SUFFIX}"):
        p.unlink()
    adopted = 0
    for u in units:
        rec, p = man.units[u.unit_id], shard_path(man.folder, u.unit_id)
        if rec["state"] == DONE and not p.is_file():
            rec["state"] = PENDING
        elif rec["state"] != DONE and p.is_file():
            try:
                mark_done(rec, read_shard(p, u.unit_id))
                adopted += 1
            except ShardError:
                p.unlink()
    return adopted


def run_unit(cfg: DatasetCfg, unit: Unit, folder: Path, device) -> object:
    """Compute the unit's shard and write it into ``folder`` (the worker's part); returns the shard."""
    from .work import UnitError, compute_unit

    shard = compute_unit(cfg, unit, device)
    try:
        write_shard(shard_path(folder, unit.unit_id), shard)
    except OSError as e:
        raise UnitError("write", f"{type(e).__name__}: {e.strerror or e}") from e
    return shard


def build_dataset(cfg: DatasetCfg, *, retry_failed: bool = False, progress: bool = False) -> dict:
    """Build (or resume) the dataset of ``cfg`` in ``cfg.out``; returns the run's summary (units per state, units
    run / adopted / failed now, grasps stored, seconds). Finished units are skipped, failed ones too unless
    ``retry_failed``."""
    from tqdm.auto import tqdm

    from ..runtime import resolve_device
    from .work import device_record

    t0 = time.perf_counter()
    folder = prepare_folder(cfg.out)
    lock = lock_folder(folder)
    try:
        units = plan_units(cfg)
        dev = resolve_device(cfg.device)
        man = merged_manifest(folder, cfg, units)
        adopted = reconcile(man, units)
        tmp = folder / "config.yaml.tmp"
        tmp.write_text(cfg.to_yaml())
        os.replace(tmp, folder / "config.yaml")
        man.save()
        todo = [u for u in units if man.units[u.unit_id]["state"] == PENDING
                or (retry_failed and man.units[u.unit_id]["state"] == FAILED)]
        failed_now = 0
        bar = tqdm(todo, desc="ifg-warp dataset", unit="unit", disable=not progress, dynamic_ncols=True)
        for u in bar:
            bar.set_postfix_str(f"{u.mesh.object_id} / {u.prompt} / x{u.scale:g} / seed {u.seed}", refresh=False)
            rec = man.units[u.unit_id]
            rec["attempts"] = int(rec.get("attempts", 0)) + 1
            try:
                mark_done(rec, run_unit(cfg, u, folder, dev))
            except Exception as e:  # the unit fails, the run goes on
                rec.update(state=FAILED, error=error_line(e))
                failed_now += 1
            man.save()
        planned = [u.unit_id for u in units]
        states = man.states(planned)
        return {"folder": str(folder), "units": len(units), **states, "ran": len(todo), "adopted": adopted,
                "failed_now": failed_now, "grasps": sum(int(man.units[u].get("n_grasps", 0)) for u in planned
                                                       if man.units[u]["state"] == DONE),
                **device_record(dev), "seconds": time.perf_counter() - t0}
    finally:
        lock.close()


def dataset_status(cfg: DatasetCfg) -> dict:
    """The progress of the dataset of ``cfg`` without running anything: units per state, grasps stored, the failed
    units with their errors, and the units of the manifest the config no longer plans."""
    folder = Path(cfg.out).expanduser().resolve()
    units = plan_units(cfg)
    man = Manifest.load(folder) if folder.is_dir() else None
    recs = {} if man is None else man.units
    planned = {u.unit_id for u in units}
    states = {DONE: 0, FAILED: 0, PENDING: 0}
    failed, grasps = [], 0
    for u in units:
        rec = recs.get(u.unit_id, {"state": PENDING})
        states[rec["state"]] += 1
        grasps += int(rec.get("n_grasps", 0)) if rec["state"] == DONE else 0
        if rec["state"] == FAILED:
            failed.append({"unit_id": u.unit_id, "object": u.mesh.object_id, "prompt": u.prompt, "scale": u.scale,
                           "seed": u.seed, "attempts": rec.get("attempts", 0), "error": rec.get("error", "")})
    return {"folder": str(folder), "manifest": man is not None, "units": len(units), **states, "grasps": grasps,
            "other_settings": bool(man is not None and man.settings_digest != settings_digest(cfg)),
            "not_in_config": sum(1 for u in recs if u not in planned), "failed_units": failed}
