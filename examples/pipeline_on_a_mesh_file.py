"""The whole pipeline on a mesh file: load it, find the handle, optimise grasps on it, check them in Newton.

    python examples/pipeline_on_a_mesh_file.py                  # CPU
    python examples/pipeline_on_a_mesh_file.py --device cuda:0  # a GPU (any Warp device name)

The mesh file is written first: the built-in mug as a GLB whose geometries are named after the mug's parts
("body", "handle"), the way a CAD or DCC tool exports a part-labelled object. ``load_object`` reads the part
names back from the geometry names; the default segmenter finds a prompt's part through them. For a file of
your own, pass ``--mesh path.glb --prompt <part name>`` (any format trimesh reads; parts are named
geometries). Then:

1. ``propose_regions(obj, prompt)``: renders views, segments the part in each, votes the masks onto faces;
2. ``optimize(obj, region)``: region-seeded grasp synthesis (LEAP Hand);
3. ``evaluate(best, obj)``: the best few grasps (valid first, then by energy) in Newton, Lift then Pick & Shake
   (MuJoCo C on the CPU, MuJoCo Warp on a GPU);
4. a picture of the best grasps (``--out``/grasps.png) and the grasps (``grasps.npz``).

Asserts its own outcome: the proposed region overlaps the true part (area IoU >= ``--min-iou``), some grasps
are valid and most of their contacts (>= ``--min-on-region``) lie on the region, and the simulation ran every
trial of every task with a known outcome.
"""

import argparse
from pathlib import Path

import numpy as np
import trimesh

import ifg_warp as ifg

ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
ap.add_argument("--device", default="cpu", help="Warp device: cpu (default) or cuda:0")
ap.add_argument("--mesh", type=Path, default=None, help="a part-labelled mesh file (default: write the mug's GLB)")
ap.add_argument("--prompt", default="handle", help="the part to grasp")
ap.add_argument("--grasps", type=int, default=32, help="grasps to optimise")
ap.add_argument("--iters", type=int, default=300, help="optimisation steps")
ap.add_argument("--views", type=int, default=32, help="rendered views for the region proposal")
ap.add_argument("--sim-grasps", type=int, default=4, help="best grasps checked in simulation")
ap.add_argument("--perturbations", type=int, default=1, help="perturbed copies per simulated grasp")
ap.add_argument("--min-iou", type=float, default=0.8, help="area IoU the region must reach with the true part")
ap.add_argument("--min-on-region", type=float, default=0.8, help="share of valid grasps' contacts on the region")
ap.add_argument("--out", type=Path, default=Path("outputs/pipeline_on_a_mesh_file"), help="output folder")
args = ap.parse_args()
args.out.mkdir(parents=True, exist_ok=True)

# --- a mesh file whose parts are named geometries -------------------------------------------------------------
path = args.mesh
if path is None:
    mug = ifg.builtin_object("mug")
    labels, names = mug.metadata["face_labels"], mug.metadata["part_names"]
    scene = trimesh.Scene()
    for i, name in enumerate(names):
        scene.add_geometry(mug.submesh([np.where(labels == i)[0]], append=True), geom_name=name)
    path = args.out / "mug.glb"
    scene.export(path)
    print(f"wrote {path} (parts: {', '.join(names)})")

# --- load: validated, repaired, SDF-ready; the part names come back from the geometry names -----------------
obj = ifg.load_object(path)
print(f"loaded {path}: {len(obj.trimesh.faces)} faces, parts {obj.part_names}")
assert args.prompt in obj.part_names, f"{path} has no part named {args.prompt!r} (parts: {obj.part_names})"

# --- stage 1: the useful region ------------------------------------------------------------------------------
reg = ifg.propose_regions(obj, args.prompt, n_views=args.views, device=args.device)
region = np.asarray(reg.region_faces[args.prompt])
truth = obj.face_mask(args.prompt)
area = obj.trimesh.area_faces
iou = area[reg.face_mask(args.prompt) & truth].sum() / area[reg.face_mask(args.prompt) | truth].sum()
print(f"region '{args.prompt}': {len(region)} faces, area IoU with the true part {iou:.3f}")

# --- stage 2: grasp synthesis on the region ------------------------------------------------------------------
res = ifg.optimize(obj, region, n_grasps=args.grasps, cfg=ifg.OptimizeCfg(n_iters=args.iters, progress=True),
                   device=args.device, seed=0)
s = res.summary()
print(f"{s['n_valid']} of {s['n_grasps']} grasps valid, {s['valid_contacts_on_region']:.0%} of their contacts on "
      f"the region, median penetration {s['median_max_penetration_mm']:.2f} mm")
res.grasps.to_npz(args.out / "grasps.npz")

# --- stage 3: the best grasps in simulation -------------------------------------------------------------------
order = np.lexsort((res.energy, ~res.valid))  # valid first, then by energy
best = order[:min(args.sim_grasps, len(res))]
ev = ifg.evaluate(res.grasps.subset(best), obj, tasks=("lift", "pick_shake"), perturbations=args.perturbations,
                  device=args.device)
for task in ev.tasks:
    outcomes, counts = np.unique(ev.reason[:, ev.task_index(task)], return_counts=True)
    print(f"{task}: mean smooth label {ev.labels(task).mean():.2f}, trial outcomes "
          f"{dict(zip(outcomes.tolist(), counts.tolist()))}")

# --- a picture ------------------------------------------------------------------------------------------------
picture = ifg.viz.save_grasps_picture(args.out / "grasps.png", obj, res.grasps, region_faces=region,
                                      contact_points=res.contact_points, order=order, device=args.device,
                                      captions=ifg.viz.grasp_captions(order[:4], res, ev, best),
                                      title=f"{path.name} / '{args.prompt}': region (orange), best grasps, "
                                            "contacts (red)")
print(f"wrote {picture} and {args.out / 'grasps.npz'}")

# --- the outcome ----------------------------------------------------------------------------------------------
assert iou >= args.min_iou, f"the region overlaps the true {args.prompt} by area IoU {iou:.3f} < {args.min_iou}"
assert res.valid.any(), f"no valid grasp on the {args.prompt}"
on_region = res.contact_on_region[res.valid].mean()
assert on_region >= args.min_on_region, f"only {on_region:.0%} of the valid grasps' contacts are on the region"
known = {f.value for f in ifg.Failure}
assert ev.reason.shape == (len(best), 2, 1 + args.perturbations), ev.reason.shape
assert set(np.unique(ev.reason).tolist()) <= known, f"unknown trial outcomes: {set(np.unique(ev.reason)) - known}"
assert np.array_equal(ev.success, ev.reason == ifg.Failure.SUCCESS.value), "success flags disagree with outcomes"
assert picture.is_file() and picture.stat().st_size > 0
print("pipeline on a mesh file: OK")
