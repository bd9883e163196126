"""``ifg-warp train DATASET``: train the learned sampler on a dataset folder (resumes from ``last.pt``);
``ifg-warp sample CHECKPOINT (--mesh MESH | --cloud FILE | --scene SCENE --prompt TEXT)``: grasps from a trained
sampler (docs/sampler.md)."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import numpy as np
import tyro

from ..config_io import parse_overrides


@dataclass
class TrainCommand:
    """Train the BPS-conditioned diffusion sampler on the grasps of DATASET (a folder `ifg-warp dataset` built):
    depth views of each unit's object, BPS features, DDPM training; checkpoints in --out, a rerun resumes."""

    dataset: Annotated[str, tyro.conf.arg(metavar="DATASET"), tyro.conf.Positional] = ""
    """the dataset folder (manifest.json, shards/)"""
    out: Annotated[str | None, tyro.conf.arg(metavar="DIR")] = None
    """training folder: checkpoints (last.pt, final.pt), config.yaml, the prepared data (default: the config's)"""
    steps: Annotated[int | None, tyro.conf.arg(metavar="N")] = None
    """optimiser steps (default: the config's)"""
    device: Annotated[str | None, tyro.conf.arg(metavar="DEVICE")] = None
    """torch device: cpu, cuda, cuda:1 (default: the config's)"""
    config: Annotated[str | None, tyro.conf.arg(metavar="YAML")] = None
    """start from this TrainCfg file (as --print-config or the training folder's config.yaml writes it)"""
    set: Annotated[tuple[str, ...], tyro.conf.arg(metavar="KEY=VALUE")] = ()
    """changes of the settings, key.path=value (e.g. batch_size=64 model.layers=2 observation.n_views=2)"""
    progress: bool = True
    """progress bars (on stderr)"""
    print_config: tyro.conf.FlagCreatePairsOff[bool] = False
    """print the settings this run would use (YAML) and exit"""
    debug: tyro.conf.FlagCreatePairsOff[bool] = False
    """on an error, show the full traceback instead of one line"""

    command = "train"


@dataclass
class SampleCommand:
    """Sample grasps from a trained sampler for an object seen as a point cloud (--cloud) or rendered from a mesh
    (--mesh, observed as in training); writes a GraspSet file (--out)."""

    checkpoint: Annotated[str, tyro.conf.arg(metavar="CHECKPOINT"), tyro.conf.Positional] = ""
    """the checkpoint (final.pt of ifg-warp train)"""
    mesh: Annotated[str | None, tyro.conf.arg(metavar="MESH")] = None
    """a mesh file (OBJ, STL, PLY, GLB, OFF) to observe with the checkpoint's depth cameras"""
    cloud: Annotated[str | None, tyro.conf.arg(metavar="FILE")] = None
    """a point cloud in the object frame [m]: .npy (P, 3), .npz ('points'), .ply, .xyz, ..."""
    scene: Annotated[str | None, tyro.conf.arg(metavar="SCENE")] = None
    """a tabletop scene file: the object --prompt names ("the handle of the mug") seen among its neighbours; the
    grasps are written in the world frame (and beside them, <out>_object.npz, in the target's frame)"""
    n: Annotated[int, tyro.conf.arg(metavar="N")] = 64
    """grasps to sample"""
    out: Annotated[str, tyro.conf.arg(metavar="FILE")] = "grasps.npz"
    """the GraspSet file to write (.npz)"""
    units: Annotated[str, tyro.conf.arg(metavar="{m,cm,mm,in}")] = "m"
    """--mesh: unit of the mesh file's coordinates"""
    up_axis: Annotated[str, tyro.conf.arg(metavar="{+x,-x,+y,-y,+z,-z}")] = "+z"
    """--mesh: the mesh file's axis that points up (it becomes +z)"""
    scale: Annotated[float, tyro.conf.arg(metavar="FACTOR")] = 1.0
    """--mesh: factor applied to the mesh coordinates, after --units [-]"""
    device: Annotated[str, tyro.conf.arg(metavar="DEVICE")] = "cpu"
    """torch device: cpu, cuda"""
    seed: int = 0
    """seed of the sampler's noise and of the mesh's views"""
    prompt: Annotated[str | None, tyro.conf.arg(metavar="TEXT")] = None
    """the part to hold, for a checkpoint trained with prompts (train --set prompt=true); with --scene the object
    and its part"""
    refine_steps: Annotated[int, tyro.conf.arg(metavar="N")] = 0
    """optimiser steps on every sampled grasp against --mesh, then the grasps ranked (0: no refinement)"""
    rank: tyro.conf.FlagCreatePairsOff[bool] = False
    """score the grasps on --mesh (validity, energy) and write them valid first, by energy (on with --refine-steps)"""
    region: Annotated[str | None, tyro.conf.arg(metavar="REGION_JSON")] = None
    """--refine-steps / --rank: region.json of `ifg-warp regions` on --mesh, the part the energy pulls contacts to"""
    debug: tyro.conf.FlagCreatePairsOff[bool] = False
    """on an error, show the full traceback instead of one line"""

    command = "sample"


def train_cfg(cmd: TrainCommand):
    """The TrainCfg of the command: --config, its --set changes, then DATASET, --out, --steps and --device."""
    from ..sampler.training import TrainCfg

    if cmd.config is not None and not Path(cmd.config).is_file():
        raise ValueError(f"--config {cmd.config!r}: no such file")
    cfg = TrainCfg.from_yaml(Path(cmd.config)) if cmd.config else TrainCfg()
    if cmd.set:
        cfg = cfg.override(parse_overrides(cmd.set))
    fields = {k: v for k, v in (("dataset", cmd.dataset or None), ("out", cmd.out), ("steps", cmd.steps),
                                ("device", cmd.device)) if v is not None}
    return cfg.override(fields) if fields else cfg


def run_train(cmd: TrainCommand) -> dict:
    """Run ``ifg-warp train``: ``--print-config`` or the training; prints the summary (JSON) and returns it."""
    from ..sampler.training import train

    cfg = train_cfg(cmd)
    if cmd.print_config:
        text = cfg.to_yaml()
        print(text, end="")
        return {"config": text}
    if not cfg.dataset:
        raise ValueError("give the DATASET folder (one `ifg-warp dataset` built)")
    summary = train(cfg, progress=cmd.progress).summary()
    print(json.dumps(summary, indent=2))
    return summary


def run_sample(cmd: SampleCommand) -> dict:
    """Run ``ifg-warp sample``: the grasps to ``--out`` (a GraspSet .npz, atomically); prints the summary."""
    from ..objects import load_object
    from ..sampler import load_point_cloud
    from ..sampler.checkpoint import load_checkpoint
    from ..sampler.sample import sample_grasps
    from .base import MESH_SUFFIXES, UNITS, UP_AXES, mesh_fingerprint

    if not cmd.checkpoint:
        raise ValueError("give the CHECKPOINT (final.pt of ifg-warp train)")
    if sum(x is not None for x in (cmd.mesh, cmd.cloud, cmd.scene)) != 1:
        raise ValueError("give exactly one of --mesh MESH, --cloud FILE and --scene SCENE")
    if isinstance(cmd.refine_steps, bool) or not isinstance(cmd.refine_steps, int) or cmd.refine_steps < 0:
        raise ValueError(f"--refine-steps must be an integer >= 0, got {cmd.refine_steps!r}")
    scoring = cmd.refine_steps > 0 or cmd.rank
    if scoring and cmd.cloud is not None:
        raise ValueError("--refine-steps / --rank score the grasps on the object's mesh: give --mesh MESH")
    if cmd.scene is not None and cmd.region is not None:
        raise ValueError("--region is for --mesh; with --scene the prompt's part is the region")
    if cmd.region is not None and not scoring:
        raise ValueError("--region is the part the refinement pulls contacts to: give --refine-steps N or --rank")
    if not str(cmd.out).endswith(".npz"):
        raise ValueError(f"--out {cmd.out!r}: the grasps are written as a .npz file")
    ck = load_checkpoint(cmd.checkpoint)
    if cmd.scene is not None:
        return sample_scene(cmd, ck)
    if cmd.cloud is not None:
        source = load_point_cloud(cmd.cloud)
    else:
        p = Path(cmd.mesh)
        if not p.is_file():
            raise ValueError(f"--mesh {cmd.mesh!r}: no such file")
        if p.suffix.lower() not in MESH_SUFFIXES:
            raise ValueError(f"--mesh {cmd.mesh!r}: unsupported format {p.suffix or '(no suffix)'!r}")
        if cmd.units not in UNITS or cmd.up_axis not in UP_AXES:
            raise ValueError(f"--units must be one of {list(UNITS)} and --up-axis one of {list(UP_AXES)}")
        source = load_object(p, scale=float(cmd.scale), units=cmd.units, up_axis=cmd.up_axis)
    faces = None
    if cmd.region is not None:
        from .regions import read_region

        faces = read_region(cmd.region, source)[1]
    grasps = sample_grasps(ck, source, cmd.n, device=cmd.device, seed=cmd.seed, prompt=cmd.prompt)
    refined = None
    if scoring:
        from ..sampler.refine import refine_grasps
        from ..sampler.training import warp_device

        refined = refine_grasps(grasps, source, faces, steps=cmd.refine_steps, device=warp_device(cmd.device),
                                seed=cmd.seed)
        grasps = refined.grasps
    out = Path(cmd.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    grasps.meta["sampler"]["checkpoint"] = str(Path(cmd.checkpoint).resolve())
    if cmd.mesh is not None:  # ifg-warp evaluate checks the grasps against this mesh
        grasps.meta["mesh"] = mesh_fingerprint(source)
    grasps.to_npz(out)
    summary = {"grasps": str(out), "n": len(grasps), "hand": grasps.hand, **grasps.meta["sampler"]}
    if refined is not None:
        summary["refine"] = {"steps": int(cmd.refine_steps), "n_valid": int(refined.valid.sum()),
                             "median_energy": float(np.median(refined.energy)),
                             "median_max_penetration_mm": float(np.median(refined.max_penetration) * 1e3),
                             "seconds": float(sum(refined.timings.values()))}
    print(json.dumps(summary, indent=2))
    return summary


def sample_scene(cmd: SampleCommand, ck) -> dict:
    """``ifg-warp sample --scene``: the target's grasps in the world frame to ``--out``, in its object frame to
    ``<out>_object.npz``; prints the summary."""
    from ..sampler.scene_sample import sample_scene_grasps
    from ..scenes import load_scene

    if not cmd.prompt:
        raise ValueError("--scene needs --prompt naming the object and its part ('the handle of the mug')")
    scene = load_scene(cmd.scene)
    res = sample_scene_grasps(ck, scene, cmd.prompt, cmd.n, refine_steps=cmd.refine_steps, rank=cmd.rank,
                              device=cmd.device, seed=cmd.seed)
    out = Path(cmd.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    obj_out = out.with_name(out.stem + "_object.npz")
    for g in (res.grasps, res.object_grasps):
        g.meta.setdefault("sampler", {})["checkpoint"] = str(Path(cmd.checkpoint).resolve())
    res.grasps.to_npz(out)
    res.object_grasps.to_npz(obj_out)
    summary = {"grasps": str(out), "object_grasps": str(obj_out), "n": len(res.grasps), "target": res.target,
               "part": res.part, "cloud_points": res.cloud_points, **res.grasps.meta.get("sampler", {})}
    if res.refined is not None:
        r = res.refined
        summary["refine"] = {"steps": int(cmd.refine_steps), "n_valid": int(r.valid.sum()),
                             "median_energy": float(np.median(r.energy)),
                             "median_scene_penetration_mm": float(np.median(r.scene_penetration) * 1e3)}
    print(json.dumps(summary, indent=2))
    return summary
