"""``ifg-warp optimize MESH --prompt handle --n-grasps 1024 --device cuda:0``: the region, then grasps seeded on it;
writes ``grasps.npz`` (a GraspSet), ``region.json``, ``grasps.png``, ``summary.json`` and ``config.yaml``."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Annotated

import numpy as np
import tyro

from ..synthesis import OptimizeCfg
from .base import check_device, check_mesh_options, check_out, finish, load_mesh, mesh_fingerprint, mesh_record, \
    stage, write_json
from .regions import RegionsCommand, check_region_options, propose, read_region, region_document


@dataclass
class OptimizeCommand(RegionsCommand):
    """Synthesise grasps of the LEAP hand seeded on the useful region of a mesh file; writes grasps.npz (GraspSet:
    palm poses in the object frame [m], joints [rad]), region.json, grasps.png, summary.json and config.yaml."""

    region: Annotated[str | None, tyro.conf.arg(metavar="REGION_JSON")] = None
    """region.json of `ifg-warp regions` on the same mesh (and options): use it instead of proposing the region"""
    n_grasps: int = 64
    """grasps to optimise"""
    iters: Annotated[int | None, tyro.conf.arg(metavar="N")] = None
    """optimisation steps (default: optimize.n_iters, 300)"""
    seed: int = 0
    """random seed (the same seed gives the same grasps on the same device)"""
    optimize: tyro.conf.Suppress[OptimizeCfg] = field(default_factory=OptimizeCfg)
    """grasp synthesis settings (OptimizeCfg; in a --config file or through --set optimize.KEY=VALUE)"""

    command = "optimize"


def check_optimize_options(cfg: OptimizeCommand) -> OptimizeCfg:
    """The region and optimiser options (``ValueError`` naming the option); the OptimizeCfg to run."""
    from ..runtime.args import check_int, check_seed
    from ..synthesis.run import MAX_GRASPS

    if cfg.region is None:
        check_region_options(cfg)
    check_int(cfg.n_grasps, "--n-grasps", minimum=1, maximum=MAX_GRASPS)
    check_seed(cfg.seed, "--seed")
    opt = cfg.optimize
    if cfg.iters is not None:
        opt = opt.override(n_iters=check_int(cfg.iters, "--iters", minimum=0))
    return opt.override(progress=bool(cfg.progress))


def region_and_grasps(cfg: OptimizeCommand, obj, dev, n_stages: int):
    """The region (proposed, or read from ``--region``) and the optimised grasps: (region document, GraspResult)."""
    from ..synthesis import optimize

    opt = check_optimize_options(cfg)
    if cfg.region is not None:
        label, faces = read_region(cfg.region, obj)
        stage(cfg, f"[2/{n_stages}] region '{label}' from {cfg.region} ({len(faces)} faces)")
        doc = {"format": "ifg_warp region 1", "prompt": cfg.prompt, "label": label, "segmenter": "file",
               "parts": [], "n_faces": int(len(faces)), "mesh": mesh_fingerprint(obj), "faces": faces.tolist(),
               "source": cfg.region}
        if faces.size and (faces.min() < 0 or faces.max() >= len(obj.trimesh.faces)):
            raise ValueError(f"--region {cfg.region!r}: face indices out of range for {obj.name!r}")
    else:
        stage(cfg, f"[2/{n_stages}] region for '{cfg.prompt}' on {obj.name} ({len(obj.trimesh.faces)} faces, "
                   f"{cfg.n_views} views)")
        regions, label, faces = propose(cfg, obj, dev)
        doc = region_document(cfg, obj, regions, label, faces)
    stage(cfg, f"[3/{n_stages}] {cfg.n_grasps} grasps x {opt.n_iters} steps on {dev} ...")
    res = optimize(obj, faces, n_grasps=cfg.n_grasps, cfg=opt, device=dev, seed=cfg.seed)
    res.grasps.meta.update({"prompt": cfg.prompt, "label": label, "mesh": mesh_fingerprint(obj),
                            "mesh_file": cfg.mesh, "units": cfg.units, "scale": float(cfg.scale),
                            "up_axis": cfg.up_axis})
    return doc, res


def render_grasps_picture(obj, res, faces, idx, path, title: str, *, evaluation=None, evaluated=None,
                          device=None) -> None:
    """A shaded picture of the grasps ``idx`` of the GraspResult ``res`` (the first 4) on the object, region orange,
    contacts red, captioned with energy, validity and, given the ``EvalResult`` ``evaluation`` of the grasps
    ``evaluated``, the simulation verdicts; written to ``path`` atomically."""
    from ..viz import grasp_captions, save_grasps_picture

    idx = np.asarray(idx, dtype=np.int64)[:4]
    save_grasps_picture(path, obj, res.grasps, region_faces=faces, contact_points=res.contact_points, order=idx,
                        captions=grasp_captions(idx, res, evaluation, evaluated), title=title, device=device)

def best_order(res) -> np.ndarray:
    """Grasp indices, valid grasps first, then by energy (:meth:`GraspResult.best_first`)."""
    return res.best_first()


def run_optimize(cfg: OptimizeCommand) -> dict:
    """Run ``ifg-warp optimize``: load the mesh, find the region, optimise, write the files; returns the summary."""
    from .base import resolved

    cfg = resolved(cfg)
    check_mesh_options(cfg)
    check_optimize_options(cfg)
    dev = check_device(cfg.device)
    out = check_out(cfg)
    t0 = time.perf_counter()
    stage(cfg, f"[1/3] loading {cfg.mesh} ...")
    obj = load_mesh(cfg)
    doc, res = region_and_grasps(cfg, obj, dev, 3)
    faces = np.asarray(doc["faces"], dtype=np.int64)
    write_json(out / "region.json", doc)
    res.grasps.to_npz(out / "grasps.npz")
    render_grasps_picture(obj, res, faces, best_order(res), out / "grasps.png",
                          f"{obj.name} / '{doc['label']}': best grasps, region (orange), contacts (red)", device=dev)
    summary = {"command": cfg.command, "mesh": mesh_record(cfg, obj), "prompt": cfg.prompt, "device": str(dev),
               "region": {k: v for k, v in doc.items() if k not in ("faces", "mesh", "format")},
               "optimize": res.summary(),
               "outputs": {"grasps": str(out / "grasps.npz"), "region": str(out / "region.json"),
                           "picture": str(out / "grasps.png")},
               "seconds_total": time.perf_counter() - t0}
    return finish(cfg, out, summary)
