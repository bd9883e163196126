"""``ifg-warp scene-grasps SCENE --prompt "the handle of the mug"``: the named part's region in a scene file, grasps
optimised with the table and the neighbours as obstacles, and (``--simulate``) Lift in Newton with every object
present; writes ``region.json``, ``grasps.npz`` (target's object frame), ``grasps_world.npz``, ``evaluation.npz``,
``region.png`` and ``summary.json`` (docs/scenes.md)."""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import numpy as np
import tyro

from .base import json_default, write_json
from .scenes import SceneRegionsCommand, check_scene_region_options, scene_out, scene_region_document, scene_stage


@dataclass
class SceneGraspsCommand(SceneRegionsCommand):
    """Grasps of a named object's part in a scene file: the region from dome cameras among the neighbours, grasps
    optimised with the table and every other object as penetration terms, then (--simulate) Lift in Newton with
    the neighbours as free bodies (disturbed neighbours and scene collisions reported); writes region.json,
    grasps.npz (the target's object frame), grasps_world.npz, evaluation.npz, region.png and summary.json."""

    n_grasps: int = 32
    """grasps to optimise"""
    iters: Annotated[int, tyro.conf.arg(metavar="N")] = 300
    """optimisation steps"""
    seed: int = 0
    """random seed (the same seed gives the same grasps on the same device)"""
    simulate: bool = True
    """simulate Lift of every valid grasp with the neighbours present"""
    perturbations: int = 0
    """perturbed copies of each simulated grasp (the smooth label's d)"""

    command = "scene-grasps"


def run_scene_grasps(cfg: SceneGraspsCommand) -> dict:
    """Run ``ifg-warp scene-grasps``; returns the summary."""
    from ..runtime.args import check_int, check_seed
    from ..scenes import evaluate_scene, grasps_to_world, load_scene, optimize_scene, scene_picture
    from ..synthesis import OptimizeCfg
    from .base import check_device

    check_scene_region_options(cfg)
    check_int(cfg.n_grasps, "--n-grasps", minimum=1)
    check_int(cfg.iters, "--iters", minimum=0)
    check_int(cfg.perturbations, "--perturbations", minimum=0, maximum=64)
    seed = check_seed(cfg.seed, "--seed")
    dev = check_device(cfg.device)
    scene = load_scene(cfg.scene)
    out = scene_out(cfg.out or str(Path("outputs") / cfg.command / Path(cfg.scene).stem))
    t0 = time.perf_counter()
    n = 3 if cfg.simulate else 2
    scene_stage(cfg, f"[1/{n}] scene {scene.name}: {', '.join(scene.ids)}; region for {cfg.prompt!r}")
    sm, reg, doc = scene_region_document(cfg, scene, dev)
    write_json(out / "region.json", doc)
    scene_stage(cfg, f"[2/{n}] {cfg.n_grasps} grasps of {reg.target}'s {reg.label} ({cfg.iters} steps, the table "
                     "and the neighbours as obstacles) ...")
    res = optimize_scene(scene, reg.target, reg.faces, n_grasps=cfg.n_grasps, cfg=OptimizeCfg(n_iters=cfg.iters),
                         device=dev, seed=seed)
    res.grasps.to_npz(out / "grasps.npz")
    grasps_to_world(res.grasps, scene, reg.target).to_npz(out / "grasps_world.npz")
    outputs = {"region": str(out / "region.json"), "grasps": str(out / "grasps.npz"),
               "grasps_world": str(out / "grasps_world.npz")}
    sim = None
    if cfg.simulate:
        idx = np.nonzero(res.valid)[0]
        scene_stage(cfg, f"[3/{n}] Lift of the {len(idx)} valid grasps in Newton, the neighbours present ...")
        if len(idx):
            ev = evaluate_scene(res.grasps.subset(idx), scene, reg.target, perturbations=cfg.perturbations,
                                device=dev)
            ev.eval.to_npz(out / "evaluation.npz")
            outputs["evaluation"] = str(out / "evaluation.npz")
            sim = {"grasp_indices": idx.tolist(), **ev.summary()}
        else:
            sim = {"grasp_indices": [], "note": "no valid grasp to simulate"}
    pic = scene_picture(sm, out / "region.png", region_faces=reg.scene_faces, device=dev,
                        title=f"{scene.name}: '{reg.label}' of {reg.target} (orange)")
    outputs.update(picture=str(pic), summary=str(out / "summary.json"))
    summary = {"command": cfg.command, "scene": str(Path(cfg.scene).resolve()), "prompt": cfg.prompt,
               "target": reg.target, "part": reg.label, "device": str(dev), "optimize": res.summary(),
               "scene_penetration_mm_median": float(np.median(res.scene_penetration) * 1e3),
               "simulation": sim, "outputs": outputs, "seconds_total": time.perf_counter() - t0}
    write_json(out / "summary.json", summary)
    print(json.dumps(summary, indent=2, default=json_default))
    return summary
