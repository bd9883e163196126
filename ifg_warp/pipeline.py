"""``generate(mesh, prompt)``: useful region -> region-seeded grasp synthesis, in one call."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np


@dataclass
class GenerateResult:
    """What :func:`generate` produced.

    Attributes:
        object: the validated ObjectMesh; label: the region label used; region_faces: its face indices;
        regions: the full RegionResult (votes, masks, kept views); result: the GraspResult.
    """

    object: object
    label: str
    region_faces: np.ndarray
    regions: object
    result: object

    def save_picture(self, path: str | Path, max_grasps: int = 4, *, evaluation=None, evaluated=None,
                     device=None) -> Path:
        """A shaded picture (PNG, :func:`ifg_warp.viz.render_grasps`) of the best grasps (valid first, then by
        energy) on the object, the region orange, contacts red, each captioned with its energy and validity and,
        given the ``EvalResult`` ``evaluation`` of the grasps ``evaluated`` (indices; default the best
        ``len(evaluation.label)``), its simulation verdicts. Written atomically; returns the path."""
        from .viz import grasp_captions, save_grasps_picture

        r = self.result
        order = np.lexsort((r.energy, ~r.valid))
        shown = order[:max_grasps]
        if evaluation is not None and evaluated is None:
            evaluated = order[: len(evaluation.label)]
        return save_grasps_picture(path, self.object, r.grasps, region_faces=self.region_faces,
                                   contact_points=r.contact_points, order=shown, max_grasps=max_grasps,
                                   captions=grasp_captions(shown, r, evaluation, evaluated), device=device,
                                   title=f"{self.object.name} / '{self.label}': region (orange), best grasps, "
                                         "contacts (red)")

def generate(mesh, prompt: str, *, hand="leap", n_grasps: int = 64, segmenter=None, n_views: int = 32,
             cameras="sphere", region_cfg=None, optimize_cfg=None, device=None, seed: int = 0) -> GenerateResult:
    """Propose the useful region for ``prompt`` on ``mesh`` and optimise ``n_grasps`` grasps seeded on it.

    The first label of the region proposal is used (pass a label, or a task with a ``labeler`` through
    :func:`ifg_warp.propose_regions` yourself for several). See :func:`ifg_warp.optimize` for the rest.
    Every argument is checked before any work (a ``ValueError`` naming it: :class:`~ifg_warp.RegionError` for
    the region's, the optimiser's own for the rest).
    """
    from .hand import load_hand
    from .objects import ObjectMesh, load_object
    from .regions import RegionCfg, RegionError, propose_regions
    from .regions.propose import check_prompt
    from .runtime import resolve_device
    from .runtime.args import check_cfg
    from .synthesis import optimize
    from .synthesis.run import check_optimize_args

    # every argument before the region proposal's rendering (the optimiser's own checks would come only after it)
    check_prompt(prompt)
    check_cfg(region_cfg, RegionCfg, "region_cfg", error=RegionError)
    check_optimize_args(n_grasps, seed, optimize_cfg, [mesh], "optimize_cfg")
    load_hand(hand)
    resolve_device(device)
    obj = mesh if isinstance(mesh, ObjectMesh) else load_object(mesh)
    regions = propose_regions(obj, prompt, segmenter=segmenter, n_views=n_views, cameras=cameras, cfg=region_cfg,
                              device=device)
    label = regions.labels[0]
    faces = np.asarray(regions.region_faces[label], dtype=np.int64)
    if faces.size == 0:
        raise RegionError(f"the region proposal for {prompt!r} selected no faces on {obj.name!r}")
    res = optimize(obj, faces, hand=hand, n_grasps=n_grasps, cfg=optimize_cfg, device=device, seed=seed)
    res.grasps.meta.update({"prompt": str(prompt), "label": label})
    return GenerateResult(obj, label, faces, regions, res)
