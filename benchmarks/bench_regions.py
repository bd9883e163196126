"""Benchmark of the region proposal without a neural segmenter: render + segment (part labels) + deproject + vote.

64 views at 512x512 of a ~100k-face labelled mesh (a subdivided torus "handle" + icosphere "body"), on the
given Warp device. Cold = first call in the process (includes the kernel JIT/cache load and BVH build);
warm = mean of the following ``--repeats`` calls. Writes a JSON with device name, timings per stage.

    python benchmarks/bench_regions.py --device cpu --out bench_regions_cpu.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import numpy as np
import trimesh


def make_mesh(target_faces: int = 100_000) -> trimesh.Trimesh:
    from ifg_warp.segment import labelled_mesh

    body = trimesh.creation.icosphere(subdivisions=6, radius=0.05)
    n_rest = max(target_faces - len(body.faces), 1000)
    sections = int(np.sqrt(n_rest / 2 / 2))  # torus: 2 * major * minor faces
    handle = trimesh.creation.torus(major_radius=0.035, minor_radius=0.008, major_sections=2 * sections,
                                    minor_sections=sections)
    handle.apply_translation([0.07, 0.0, 0.0])
    handle.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    return labelled_mesh({"body": body, "handle": handle})


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default=None, help="Warp device (cpu, cuda:0); default ifg_warp's default")
    ap.add_argument("--views", type=int, default=64)
    ap.add_argument("--res", type=int, default=512)
    ap.add_argument("--faces", type=int, default=100_000)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--out", default="bench_regions.json")
    args = ap.parse_args()

    from ifg_warp import _wp
    from ifg_warp.regions import RegionCfg, propose_regions
    from ifg_warp.render import render, sphere_cameras
    from ifg_warp.segment import PartLabelSegmenter

    dev = _wp.device(args.device)
    mesh = make_mesh(args.faces)
    seg = PartLabelSegmenter(mesh)
    cfg = RegionCfg(width=args.res, height=args.res)
    cams = sphere_cameras(mesh, args.views, width=args.res, height=args.res)
    truth = seg.face_mask("handle")

    runs = []
    for i in range(1 + args.repeats):
        t0 = time.perf_counter()
        views = render(mesh, cams, device=dev, cfg=cfg.render)
        t_render = time.perf_counter() - t0
        res = propose_regions(mesh, "handle", segmenter=seg, cfg=cfg, views=views)
        t_total = time.perf_counter() - t0
        sel = res.face_mask("handle")
        a = mesh.area_faces
        runs.append({
            "kind": "cold" if i == 0 else "warm",
            "render_s": t_render,
            "segment_s": res.timings["segment"],
            "clean_s": res.timings["clean"],
            "deproject_vote_s": res.timings["vote"],
            "total_s": t_total,
            "area_iou": float(a[sel & truth].sum() / a[sel | truth].sum()),
        })
        print(json.dumps(runs[-1]))
    warm = [r for r in runs if r["kind"] == "warm"]
    out = {
        "device": str(dev),
        "device_name": getattr(dev, "name", str(dev)),
        "host": platform.processor() or platform.machine(),
        "views": args.views, "width": args.res, "height": args.res,
        "faces": int(len(mesh.faces)), "rays": int(args.views * args.res * args.res),
        "cold": runs[0],
        "warm_mean": {k: float(np.mean([r[k] for r in warm])) for k in runs[0] if k != "kind"} if warm else None,
        "runs": runs,
    }
    tmp = args.out + ".tmp"
    with open(tmp, "w") as f:
        json.dump(out, f, indent=2)
    os.replace(tmp, args.out)
    print(json.dumps({"device": out["device"], "warm_total_s": out["warm_mean"] and out["warm_mean"]["total_s"]}))


if __name__ == "__main__":
    main()
