"""``ifg-warp scene-generate``: a random tabletop scene written as ``scene.yaml`` with a shaded ``scene.png``;
``ifg-warp scene-regions SCENE --prompt "the handle of the mug"``: the useful region of a named object's part in a
scene file, written as ``region.json`` and ``region.png`` (docs/scenes.md)."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Literal

import tyro

from .base import json_default, write_json

#: format tag of the ``region.json`` of ``ifg-warp scene-regions``
SCENE_REGION_FORMAT = "ifg_warp scene region 1"


def scene_stage(cfg, text: str) -> None:
    """One progress line of a scene command (on stderr, with ``cfg.progress``)."""
    if cfg.progress:
        import sys

        print(f"ifg-warp {cfg.command}: {text}", file=sys.stderr, flush=True)


def scene_out(folder: str) -> Path:
    """The output folder, created and checked writable."""
    from types import SimpleNamespace

    from .base import check_out

    return check_out(SimpleNamespace(out=folder))


@dataclass
class SceneGenerateCommand:
    """Generate a random tabletop scene (3-4 built-in objects, optionally real-set ones, apart on the table, settled
    in Newton); writes scene.yaml (the scene file), scene.png (a shaded picture) and summary.json to --out."""

    seed: int = 0
    """random seed: the same seed and options give the same scene"""
    n_objects: Annotated[tuple[int, int], tyro.conf.arg(metavar="MIN MAX")] = (3, 4)
    """objects per scene, (min, max)"""
    objects: Annotated[tuple[str, ...], tyro.conf.arg(metavar="NAME")] = ()
    """the pool: built-in names or real:<name> (default: every built-in object)"""
    real: bool = False
    """also draw from the real-set objects whose packages are installed"""
    settle: bool = True
    """drop the objects and let them settle on the table in Newton (CPU, a few seconds)"""
    rest: Literal["natural", "stable"] = "natural"
    """resting poses: natural (upright, random yaw) or stable (trimesh's stable poses, random yaw)"""
    out: Annotated[str | None, tyro.conf.arg(metavar="DIR")] = None
    """output folder (default: outputs/scene-generate/scene_<seed>)"""
    picture: bool = True
    """write scene.png"""
    device: Annotated[str | None, tyro.conf.arg(metavar="DEVICE")] = None
    """Warp device of the picture: cpu or cuda:0 (default: $IFG_WARP_DEVICE, else cpu)"""
    progress: bool = True
    """one line per stage (on stderr)"""
    debug: tyro.conf.FlagCreatePairsOff[bool] = False
    """on an error, show the full traceback instead of one line"""

    command = "scene-generate"


def run_scene_generate(cfg: SceneGenerateCommand) -> dict:
    """Run ``ifg-warp scene-generate``; returns the summary."""
    import json

    from ..runtime.args import check_seed
    from ..scenes import SceneGenCfg, build_scene_mesh, random_scene, save_scene, scene_picture
    from .base import check_device

    seed = check_seed(cfg.seed, "--seed")
    gen = SceneGenCfg(n_objects=cfg.n_objects, objects=cfg.objects, real=cfg.real, settle=cfg.settle, rest=cfg.rest)
    dev = check_device(cfg.device)
    out = scene_out(cfg.out or str(Path("outputs") / cfg.command / f"scene_{seed}"))
    t0 = time.perf_counter()
    scene_stage(cfg, f"[1/2] drawing scene {seed} ({'settling in Newton' if cfg.settle else 'no settling'}) ...")
    scene = random_scene(gen, seed)
    path = save_scene(scene, out / "scene.yaml")
    outputs = {"scene": str(path)}
    if cfg.picture:
        scene_stage(cfg, "[2/2] picture ...")
        sm = build_scene_mesh(scene, table=False, device=dev)
        outputs["picture"] = str(scene_picture(sm, out / "scene.png", title=f"{scene.name}: {', '.join(scene.ids)}",
                                               device=dev))
    summary = {"command": cfg.command, "seed": seed, "objects": [{"id": o.id, "source": o.source, "name": o.name,
                                                                  "position_m": list(o.position)}
                                                                 for o in scene.objects],
               "generator": gen.to_dict(), "outputs": {**outputs, "summary": str(out / "summary.json")},
               "seconds_total": time.perf_counter() - t0}
    write_json(out / "summary.json", summary)
    print(json.dumps(summary, indent=2, default=json_default))
    return summary


@dataclass
class SceneRegionsCommand:
    """Find the useful region of a named object's part in a scene file (the part a prompt like "the handle of the
    mug" names, seen from dome cameras above the table among the other objects); writes region.json (face indices
    of the object's mesh and of the scene mesh), region.png and summary.json to --out."""

    scene: Annotated[str, tyro.conf.arg(metavar="SCENE"), tyro.conf.Positional] = ""
    """scene file (.yaml, .yml or .json; docs/scenes.md)"""
    prompt: str = "the handle of the mug"
    """the object and its part: "the handle of the mug", "kettle handle"; with --target only the part"""
    target: Annotated[str | None, tyro.conf.arg(metavar="ID")] = None
    """the object's id (default: the object the prompt names)"""
    n_views: int = 24
    """dome cameras above the table"""
    size: Annotated[int, tyro.conf.arg(metavar="PX")] = 128
    """render width and height of each view [px]"""
    aim: Literal["target", "scene"] = "target"
    """where the cameras look: at the target, zoomed (more of its pixels), or at the centre of all objects"""
    out: Annotated[str | None, tyro.conf.arg(metavar="DIR")] = None
    """output folder (default: outputs/<command>/<scene file stem>)"""
    device: Annotated[str | None, tyro.conf.arg(metavar="DEVICE")] = None
    """Warp device: cpu or cuda:0 (default: $IFG_WARP_DEVICE, else cpu)"""
    progress: bool = True
    """one line per stage (on stderr)"""
    debug: tyro.conf.FlagCreatePairsOff[bool] = False
    """on an error, show the full traceback instead of one line"""

    command = "scene-regions"


def check_scene_region_options(cfg: SceneRegionsCommand) -> None:
    """The SCENE file and the view options of a scene command (``ValueError`` naming the option)."""
    from ..runtime.args import check_int

    if not cfg.scene:
        raise ValueError("give the SCENE file (.yaml, .yml or .json; docs/scenes.md)")
    check_int(cfg.n_views, "--n-views", minimum=1, maximum=1024)
    check_int(cfg.size, "--size", minimum=8, maximum=4096)


def scene_region_document(cfg: SceneRegionsCommand, scene, dev) -> tuple:
    """(the scene mesh with the table, the :class:`~ifg_warp.scenes.SceneRegionResult`, the ``region.json``
    document) of the command's prompt in ``scene``."""
    from ..regions import RegionCfg
    from ..scenes import SceneRegionCfg, build_scene_mesh, scene_region

    rcfg = SceneRegionCfg(n_views=cfg.n_views, aim=cfg.aim,
                          regions=RegionCfg(width=cfg.size, height=cfg.size, elevation_deg=(25.0, 75.0)))
    sm = build_scene_mesh(scene, table=rcfg.table, device=dev)
    res = scene_region(scene, cfg.prompt, target=cfg.target, cfg=rcfg, device=dev, scene_mesh=sm)
    own = sm.objects[res.target_index].trimesh
    doc = {"format": SCENE_REGION_FORMAT, "scene": str(Path(cfg.scene).resolve()), "prompt": cfg.prompt,
           "target": res.target, "label": res.label, "parts": res.parts, "n_faces": int(len(res.faces)),
           "area_fraction": float(own.area_faces[res.faces].sum() / own.area_faces.sum()),
           "kept_views": res.regions.kept_views[res.label].tolist(), "target_pixels": res.target_pixels.tolist(),
           "faces": res.faces.tolist(), "scene_faces": res.scene_faces.tolist()}
    return sm, res, doc


def run_scene_regions(cfg: SceneRegionsCommand) -> dict:
    """Run ``ifg-warp scene-regions``; returns the summary."""
    import json

    from ..scenes import load_scene, scene_picture
    from .base import check_device

    check_scene_region_options(cfg)
    dev = check_device(cfg.device)
    scene = load_scene(cfg.scene)
    out = scene_out(cfg.out or str(Path("outputs") / cfg.command / Path(cfg.scene).stem))
    t0 = time.perf_counter()
    scene_stage(cfg, f"[1/2] scene {scene.name}: {', '.join(scene.ids)}; region for {cfg.prompt!r} "
                     f"({cfg.n_views} views)")
    sm, res, doc = scene_region_document(cfg, scene, dev)
    write_json(out / "region.json", doc)
    scene_stage(cfg, "[2/2] picture ...")
    pic = scene_picture(sm, out / "region.png", region_faces=res.scene_faces, device=dev,
                        title=f"{scene.name}: '{res.label}' of {res.target} (orange)")
    summary = {"command": cfg.command, "scene": doc["scene"], "prompt": cfg.prompt, "device": str(dev),
               "region": {k: v for k, v in doc.items() if k not in ("faces", "scene_faces", "format", "scene")},
               "outputs": {"region": str(out / "region.json"), "picture": str(pic),
                           "summary": str(out / "summary.json")},
               "seconds_total": time.perf_counter() - t0}
    write_json(out / "summary.json", summary)
    print(json.dumps(summary, indent=2, default=json_default))
    return summary
