"""Building a dataset (:func:`build_dataset`) and reporting its progress (:func:`dataset_status`).

The driver plans the units of the config, reconciles the manifest with the shards on disk, has every pending unit
computed (:func:`~ifg_warp.dataset.work.compute_unit`: in this process, or as Ray tasks by
:mod:`~ifg_warp.dataset.ray_backend`), writes each shard it gets back (:func:`~ifg_warp.dataset.shards.write_shard`)
and rewrites the manifest after each. A unit that raises is recorded as failed with its error and the run goes on; a
rerun skips the finished units (``retry_failed`` reruns the failed ones), so an interrupted run resumed gives the
same dataset as an uninterrupted one.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import sys
import tempfile
import time
from pathlib import Path

from ..enums import DatasetBackend
from .config import DatasetCfg, DatasetError, settings_digest
from .manifest import DONE, FAILED, PENDING, Manifest
from .shards import TMP_SUFFIX, ShardError, read_shard, shard_path, write_shard
from .units import Unit, plan_units
from .work import device_record, error_line

#: manifest record fields copied from a shard's attributes
COUNTS = ("n_optimised", "n_valid", "n_simulated")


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


def build_dataset(cfg: DatasetCfg, *, retry_failed: bool = False, progress: bool = False,
                  backend: str = "local", ray=None) -> dict:
    """Build (or resume) the dataset of ``cfg`` in ``cfg.out``; returns the run's summary (units per state, units
    run / adopted / failed now, grasps stored, where they ran, seconds). Finished units are skipped, failed ones too
    unless ``retry_failed``.

    ``backend``: ``local`` runs the units in this process, one after the other; ``ray`` runs each as a Ray task
    (:mod:`~ifg_warp.dataset.ray_backend`), where ``ray`` (a :class:`~ifg_warp.dataset.ray_backend.RayCfg`, default
    ``RayCfg()``: a local Ray instance) says where and with what resources. Either way only this process writes the
    shards and the manifest, and the same config gives the same shards."""
    from .ray_backend import RayCfg

    backend = DatasetBackend.parse(backend, "build_dataset backend", DatasetError)
    if ray is not None and not isinstance(ray, RayCfg):
        raise DatasetError(f"build_dataset ray must be a RayCfg, got {ray!r}")
    if backend is DatasetBackend.LOCAL and ray is not None and ray != RayCfg():
        raise DatasetError(f"Ray settings ({ray}) need backend 'ray', not 'local'")
    t0 = time.perf_counter()
    folder = prepare_folder(cfg.out)
    with contextlib.ExitStack() as stack:
        stack.callback(lock_folder(folder).close)
        units = plan_units(cfg)
        man = merged_manifest(folder, cfg, units)
        runner = None
        if backend is DatasetBackend.RAY:  # connected before the folder is written: an unreachable cluster stops here
            from .ray_backend import RayRunner

            # Ray prints its notes (a worker that died, ...) on stdout: they go to stderr, stdout stays the caller's
            stack.enter_context(contextlib.redirect_stdout(sys.stderr))
            runner = RayRunner(cfg, ray or RayCfg())
            stack.callback(runner.close)
        return run_units(cfg, folder, man, units, retry_failed, progress, runner, t0)


def run_units(cfg: DatasetCfg, folder: Path, man: Manifest, units: list[Unit], retry_failed: bool, progress: bool,
              runner, t0: float) -> dict:
    """The driver of :func:`build_dataset` on its locked folder: the manifest reconciled and saved, the pending
    units run (in this process, or by ``runner``, a :class:`~ifg_warp.dataset.ray_backend.RayRunner`), each outcome
    written as it comes; the summary."""
    from tqdm.auto import tqdm

    from ..runtime import resolve_device

    dev = resolve_device(cfg.device) if runner is None else None
    adopted = reconcile(man, units)
    tmp = folder / "config.yaml.tmp"
    tmp.write_text(cfg.to_yaml())
    os.replace(tmp, folder / "config.yaml")
    man.save()
    todo = [u for u in units if man.units[u.unit_id]["state"] == PENDING
            or (retry_failed and man.units[u.unit_id]["state"] == FAILED)]
    failed_now = [0]
    bar = tqdm(total=len(todo), desc="ifg-warp dataset", unit="unit", disable=not progress, dynamic_ncols=True)

    def finish(u: Unit, shard, error: str | None) -> None:
        """Record one unit's outcome: its shard written, or its error; then the manifest."""
        rec = man.units[u.unit_id]
        rec["attempts"] = int(rec.get("attempts", 0)) + 1
        if shard is not None:
            try:
                save_shard(folder, u, shard)
                mark_done(rec, shard)
            except Exception as e:  # the unit fails, the run goes on
                error = error_line(e)
        if error is not None:
            rec.update(state=FAILED, error=error)
            failed_now[0] += 1
        man.save()
        bar.set_postfix_str(unit_note(u), refresh=False)
        bar.update()

    try:
        if runner is None:
            run_local(cfg, todo, dev, finish, bar)
            where = {"backend": "local", **device_record(dev)}
        else:
            where = runner.run(todo, finish)
    finally:
        bar.close()
    planned = [u.unit_id for u in units]
    states = man.states(planned)
    return {"folder": str(folder), "units": len(units), **states, "ran": len(todo), "adopted": adopted,
            "failed_now": failed_now[0], "grasps": sum(int(man.units[u].get("n_grasps", 0)) for u in planned
                                                      if man.units[u]["state"] == DONE),
            **where, "seconds": time.perf_counter() - t0}


def unit_note(u: Unit) -> str:
    """A unit in a few words (the progress bar's note)."""
    return f"{u.mesh.object_id} / {u.prompt} / x{u.scale:g} / seed {u.seed}"


def run_local(cfg: DatasetCfg, units: list[Unit], dev, finish, bar) -> None:
    """The local backend: each unit computed in this process, in plan order, and handed to ``finish``."""
    from . import work

    for u in units:
        bar.set_postfix_str(unit_note(u), refresh=False)
        try:
            shard = work.compute_unit(cfg, u, dev)
        except Exception as e:  # the unit fails, the run goes on
            finish(u, None, error_line(e))
            continue
        finish(u, shard, None)


def save_shard(folder: Path, unit: Unit, shard) -> None:
    """Write the unit's shard into ``folder`` (atomically); an OSError becomes a unit error of stage ``write``."""
    from .work import UnitError

    try:
        write_shard(shard_path(folder, unit.unit_id), shard)
    except OSError as e:
        raise UnitError("write", f"{type(e).__name__}: {e.strerror or e}") from e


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
