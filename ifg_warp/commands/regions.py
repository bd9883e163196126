"""``ifg-warp regions MESH --prompt handle``: the useful region of the user's mesh, written as ``region.json`` (its
faces) and ``region.png`` (a picture), with ``summary.json`` and ``config.yaml``."""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
import tyro

from ..regions import RegionCfg
from .base import (CommandCfg, MeshArg, check_device, check_mesh_options, check_out, finish, load_mesh,
                   mesh_fingerprint, mesh_record, stage, write_json)
from .segmenter_args import check_segmenter_args, make_segmenter

#: format tag of ``region.json``
REGION_FORMAT = "ifg_warp region 1"


@dataclass
class RegionsCommand(CommandCfg):
    """Find the useful region (the faces of the part a prompt names) on a mesh file; writes region.json (face
    indices), region.png, summary.json and config.yaml to --out."""

    mesh: MeshArg = ""
    """mesh file: OBJ, STL, PLY, GLB or OFF"""
    prompt: str = "handle"
    """the part to hold: a part name or label (handle, body, head, ...)"""
    segmenter: Literal["auto", "labels", "geometric", "transformers"] = "auto"
    """who finds the part: auto (the part labels when the mesh has them, else geometric), labels, geometric (a part
    decomposition named by shape rules), transformers (OWLv2 + SAM from --detector-dir and --sam-dir)"""
    detector_dir: Annotated[str | None, tyro.conf.arg(metavar="DIR")] = None
    """--segmenter transformers: local folder of the OWLv2 detector (docs/pipeline.md)"""
    sam_dir: Annotated[str | None, tyro.conf.arg(metavar="DIR")] = None
    """--segmenter transformers: local folder of SAM (docs/pipeline.md)"""
    n_views: int = 32
    """rendered views the region votes over"""
    regions: tyro.conf.Suppress[RegionCfg] = field(default_factory=RegionCfg)
    """region proposal settings (RegionCfg; in a --config file or through --set regions.KEY=VALUE)"""

    command = "regions"


def check_region_options(cfg: RegionsCommand) -> None:
    """The prompt, the segmenter and the view count (``ValueError`` naming the option)."""
    from ..regions.propose import check_prompt
    from ..runtime.args import check_int

    try:
        check_prompt(cfg.prompt)
    except ValueError as e:
        raise ValueError(f"--prompt: {e}") from e
    check_segmenter_args(cfg)
    check_int(cfg.n_views, "--n-views", minimum=1)


def propose(cfg: RegionsCommand, obj, dev):
    """Propose the region of ``cfg.prompt`` on ``obj``: (RegionResult, label, face indices); a ``RegionError`` when
    the prompt names no part found there or the region is empty."""
    from ..regions import RegionError, propose_regions

    regions = propose_regions(obj, cfg.prompt, segmenter=make_segmenter(cfg, obj, dev), n_views=cfg.n_views,
                              cfg=cfg.regions, device=dev)
    label = regions.labels[0]
    faces = np.asarray(regions.region_faces[label], dtype=np.int64)
    if faces.size == 0:
        raise RegionError(f"the region proposal for --prompt {cfg.prompt!r} selected no faces on {obj.name!r}")
    return regions, label, faces


def region_document(cfg: RegionsCommand, obj, regions, label: str, faces: np.ndarray) -> dict:
    """What ``region.json`` holds: the format tag, prompt, label, segmenter, parts, face indices into the loaded
    mesh, and the mesh's fingerprint."""
    area = obj.trimesh.area_faces
    return {"format": REGION_FORMAT, "prompt": cfg.prompt, "label": label, "segmenter": regions.segmenter,
            "parts": list(regions.parts.get(label, [])), "n_faces": int(len(faces)),
            "area_fraction": float(area[faces].sum() / area.sum()), "mesh": mesh_fingerprint(obj),
            "faces": faces.tolist()}


def read_region(path, obj) -> tuple[str, np.ndarray]:
    """(label, face indices) of a ``region.json`` written for ``obj``; a ``ValueError`` when the file is not one or
    was written for another mesh (or the same one read with other --units / --scale / --up-axis)."""
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"--region {str(p)!r}: no such file")
    try:
        doc = json.loads(p.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ValueError(f"--region {str(p)!r} is not a region file (not JSON: {e})") from e
    if not isinstance(doc, dict) or doc.get("format") != REGION_FORMAT or not isinstance(doc.get("faces"), list):
        raise ValueError(f"--region {str(p)!r} is not a region file of `ifg-warp regions`")
    mine = mesh_fingerprint(obj)
    theirs = doc.get("mesh", {})
    if theirs.get("sha1") != mine["sha1"]:
        raise ValueError(f"--region {str(p)!r} was made for mesh {theirs.get('name')!r} ({theirs.get('faces')} faces), "
                         f"not for {obj.name!r} as loaded ({mine['faces']} faces); pass the same mesh, --units, "
                         "--scale and --up-axis")
    faces = np.asarray(doc["faces"], dtype=np.int64)
    return str(doc.get("label", "region")), faces


def run_regions(cfg: RegionsCommand) -> dict:
    """Run ``ifg-warp regions``: load the mesh, propose the region, write the files; returns the summary."""
    from .base import resolved

    cfg = resolved(cfg)
    check_mesh_options(cfg)
    check_region_options(cfg)
    dev = check_device(cfg.device)
    out = check_out(cfg)
    t0 = time.perf_counter()
    stage(cfg, f"[1/2] loading {cfg.mesh} ...")
    obj = load_mesh(cfg)
    stage(cfg, f"[2/2] region for '{cfg.prompt}' on {obj.name} ({len(obj.trimesh.faces)} faces, {cfg.n_views} views)")
    regions, label, faces = propose(cfg, obj, dev)
    doc = region_document(cfg, obj, regions, label, faces)
    write_json(out / "region.json", doc)
    render_region_picture(obj, faces, label, out / "region.png", device=dev)
    summary = {"command": cfg.command, "mesh": mesh_record(cfg, obj), "prompt": cfg.prompt, "device": str(dev),
               "region": {k: v for k, v in doc.items() if k not in ("faces", "mesh", "format")},
               "outputs": {"region": str(out / "region.json"), "picture": str(out / "region.png")},
               "seconds_total": time.perf_counter() - t0}
    return finish(cfg, out, summary)


def render_region_picture(obj, faces, label: str, path, device=None) -> None:
    """The region (orange) on the object from three views, shaded; written to ``path`` atomically."""
    from ..viz import render_region

    render_region(obj, path, region_faces=faces, title=f"{obj.name} / '{label}': region (orange), +z up",
                  device=device)
