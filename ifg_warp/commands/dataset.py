"""``ifg-warp dataset CONFIG``: build (or resume) the dataset a config file describes; ``--status`` reports its
progress, ``--retry-failed`` reruns the failed units, ``--backend ray [--address ADDR]`` runs the units as Ray tasks
(docs/dataset.md)."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Literal

import tyro

from ..config_io import parse_overrides


@dataclass
class DatasetCommand:
    """Build a grasp dataset: every object x prompt x scale x seed of CONFIG -> region -> grasps -> Newton
    simulation (Lift, Pick & Shake) -> filter -> one HDF5 shard per unit, with manifest.json; a rerun resumes."""

    config: Annotated[str, tyro.conf.arg(metavar="CONFIG"), tyro.conf.Positional] = ""
    """the dataset config (YAML; docs/dataset.md)"""
    out: Annotated[str | None, tyro.conf.arg(metavar="DIR")] = None
    """dataset folder (default: the config's out)"""
    device: Annotated[str | None, tyro.conf.arg(metavar="DEVICE")] = None
    """Warp device: cpu or cuda:0 (default: the config's device, else $IFG_WARP_DEVICE, else cpu)"""
    set: Annotated[tuple[str, ...], tyro.conf.arg(metavar="KEY=VALUE")] = ()
    """changes of the config, key.path=value (e.g. n_grasps=16 optimize.n_iters=100 evaluate=False)"""
    status: tyro.conf.FlagCreatePairsOff[bool] = False
    """report the dataset's progress (units done / failed / pending, their errors) and exit"""
    retry_failed: tyro.conf.FlagCreatePairsOff[bool] = False
    """rerun the units that failed before (they are skipped otherwise)"""
    backend: Literal["local", "ray"] = "local"
    """where the units run: local (this process, one after the other) or ray (Ray tasks; pip install "ifg-warp[ray]")"""
    address: Annotated[str | None, tyro.conf.arg(metavar="ADDR")] = None
    """--backend ray: the Ray cluster (auto, HOST:6379 of `ray start --head`, ray://HOST:10001; None: a local Ray
    instance for this run)"""
    num_cpus: Annotated[int | None, tyro.conf.arg(metavar="N")] = None
    """--backend ray without --address: CPUs of the local Ray instance (None: all of the machine's)"""
    cpus_per_task: Annotated[float, tyro.conf.arg(metavar="N")] = 1.0
    """--backend ray: CPUs each unit's task holds"""
    gpus_per_task: Annotated[float | None, tyro.conf.arg(metavar="N")] = None
    """--backend ray: GPUs each unit's task holds (None: 1 where the cluster has GPUs and the device is not cpu,
    else 0; a fraction shares a GPU)"""
    progress: bool = True
    """a progress bar over the units (on stderr)"""
    print_config: tyro.conf.FlagCreatePairsOff[bool] = False
    """print the settings this run would use (YAML) and exit"""
    debug: tyro.conf.FlagCreatePairsOff[bool] = False
    """on an error, show the full traceback instead of one line"""

    command = "dataset"


def dataset_cfg(cmd: DatasetCommand):
    """The DatasetCfg of the command: CONFIG, its ``--set`` changes, then ``--out`` and ``--device``."""
    from ..dataset import DatasetCfg

    if not cmd.config:
        raise ValueError("give the dataset CONFIG file (YAML; docs/dataset.md)")
    if not Path(cmd.config).is_file():
        raise ValueError(f"CONFIG {cmd.config!r}: no such file")
    cfg = DatasetCfg.from_yaml(Path(cmd.config))
    if cmd.set:
        cfg = cfg.override(parse_overrides(cmd.set))
    if cmd.out is not None:
        cfg = cfg.override(out=cmd.out)
    if cmd.device is not None:
        cfg = cfg.override(device=cmd.device)
    return cfg


def ray_cfg(cmd: DatasetCommand):
    """The RayCfg of the command's Ray options (None for the local backend); a ValueError for Ray options given
    with ``--backend local``."""
    from ..dataset import RayCfg

    given = {k: getattr(cmd, k) for k in ("address", "num_cpus", "cpus_per_task", "gpus_per_task")
             if getattr(cmd, k) != getattr(DatasetCommand, k)}
    if cmd.backend == "local":
        if given:
            names = ", ".join("--" + k.replace("_", "-") for k in given)
            raise ValueError(f"{names} needs --backend ray (the units run in this process with --backend local)")
        return None
    return RayCfg(**given)


def status_lines(s: dict) -> list[str]:
    """The ``--status`` report of :func:`~ifg_warp.dataset.dataset_status` as text lines."""
    lines = [f"dataset {s['folder']}: {s['done']}/{s['units']} units done, {s['failed']} failed, {s['pending']} "
             f"pending; {s['grasps']} grasps"]
    if not s["manifest"]:
        lines.append("  not started (no manifest.json)")
    if s["other_settings"]:
        lines.append("  the folder's shards were made with other settings than this config")
    if s["not_in_config"]:
        lines.append(f"  {s['not_in_config']} units of the manifest are not in this config")
    for f in s["failed_units"]:
        lines.append(f"  failed {f['unit_id']} ({f['object']} / {f['prompt']} / x{f['scale']:g} / seed {f['seed']}, "
                     f"{f['attempts']} attempts): {f['error']}")
    return lines


def run_dataset(cmd: DatasetCommand) -> dict:
    """Run ``ifg-warp dataset``: ``--print-config``, ``--status`` or the build (on ``--backend``); prints the summary
    (JSON; with the failed units and their errors) and returns it. Failed units end the command with a
    ``ValueError`` after the others ran."""
    from ..dataset import build_dataset, dataset_status

    cfg = dataset_cfg(cmd)
    rcfg = ray_cfg(cmd)
    if cmd.print_config:
        text = cfg.to_yaml()
        print(text, end="")
        return {"config": text}
    if cmd.status:
        s = dataset_status(cfg)
        print("\n".join(status_lines(s)))
        return s
    summary = build_dataset(cfg, retry_failed=cmd.retry_failed, progress=cmd.progress, backend=cmd.backend, ray=rcfg)
    if summary["failed"]:
        summary["failed_units"] = dataset_status(cfg)["failed_units"]
    print(json.dumps(summary, indent=2))
    if summary["failed"]:
        raise ValueError(f"{summary['failed']} of {summary['units']} units failed (their errors are in "
                         f"{summary['folder']}/manifest.json and in `--status`); `--retry-failed` reruns them")
    return summary
