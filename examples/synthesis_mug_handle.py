"""Grasp synthesis on a part: LEAP Hand grasps optimised on the built-in mug's handle, with a picture.

    python examples/synthesis_mug_handle.py                  # CPU
    python examples/synthesis_mug_handle.py --device cuda:0  # a GPU (try --grasps 1024)

The region is the handle's faces as the mesh labels them (stage 1, ``propose_regions``, finds them from a
prompt; see ``pipeline_on_a_mesh_file.py``). ``optimize`` seeds the hands around the region and minimises the
force-closure energy; the handle is shorter than the finger row, so the default config optimises it with the
small-part contact scheme (``res.grasps.meta["contact_scheme"]``). Writes a picture of the best grasps
(valid first, then by energy) to ``--out`` and the grasps next to it (``.npz``, no pickle).

Asserts its own outcome: some grasps are valid, and at least ``--min-on-region`` (default 80 %) of their
contacts lie on the handle.
"""

import argparse
from pathlib import Path

import numpy as np

import ifg_warp as ifg

ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
ap.add_argument("--device", default="cpu", help="Warp device: cpu (default) or cuda:0")
ap.add_argument("--grasps", type=int, default=32, help="grasps to optimise")
ap.add_argument("--iters", type=int, default=300, help="optimisation steps")
ap.add_argument("--seed", type=int, default=0)
ap.add_argument("--min-on-region", type=float, default=0.8, help="share of valid grasps' contacts on the handle")
ap.add_argument("--out", type=Path, default=Path("outputs/synthesis_mug_handle.png"), help="picture path")
args = ap.parse_args()

mug = ifg.load_object(ifg.builtin_object("mug"), name="mug")
handle = np.where(mug.face_mask("handle"))[0]
res = ifg.optimize(mug, handle, n_grasps=args.grasps, cfg=ifg.OptimizeCfg(n_iters=args.iters, progress=True),
                   device=args.device, seed=args.seed)
print(res.summary())
order = np.lexsort((res.energy, ~res.valid))  # valid first, then by energy
args.out.parent.mkdir(parents=True, exist_ok=True)
picture = ifg.viz.save_grasps_picture(args.out, mug, res.grasps, region_faces=handle,
                                      contact_points=res.contact_points, order=order, device=args.device,
                                      captions=ifg.viz.grasp_captions(order[:4], res),
                                      title="mug handle: best grasps (orange = handle, red = contacts)")
res.grasps.to_npz(args.out.with_suffix(".npz"))
print(f"wrote {picture} and {args.out.with_suffix('.npz')}")

assert res.valid.any(), "no valid grasp on the mug handle"
on_handle = res.contact_on_region[res.valid].mean()
assert on_handle >= args.min_on_region, f"only {on_handle:.0%} of the valid grasps' contacts are on the handle"
assert picture.is_file() and picture.stat().st_size > 0
print(f"{res.valid.sum()} of {len(res)} grasps valid, {on_handle:.0%} of their contacts on the handle "
      f"(contact scheme: {res.grasps.meta['contact_scheme']})")
print("synthesis: OK")
