"""Useful-region proposal (IFG paper, Sec. "Useful Region Proposal"): multi-view masks -> mesh faces.

Pipeline for each label:

1. render ``n_views`` views of the mesh (:mod:`ifg_warp.rendering`; one Warp launch);
2. segment the label's part in every view with a segmenter (:mod:`ifg_warp.regions.segmenters`);
3. clean each mask with OpenCV (optional opening/closing; drop connected components smaller than
   ``min_component_frac`` of the view's largest one or ``min_component_px`` pixels);
4. **2-means view filter**: cluster the views by mask size (masked pixel count) into two groups with
   the exact 1-D 2-means split and keep the group with the larger mean (the paper's heuristic against
   occluded / failed views); degenerate cases keep every non-empty view: fewer than 2 views, all sizes
   equal, or (when ``kmeans_merge_ratio`` is set) clusters whose means are within that ratio;
5. **deprojection** through the face-id buffer (exact: every masked foreground pixel votes for the face
   it sees) -> per-face tally ``votes`` (masked pixel count over the kept views);
6. **selection**: faces are ranked by ``score`` (``cfg.score``: the tally itself, the number of kept
   views that marked the face, or the fraction of the face's visible pixels that were marked), optionally
   smoothed over face adjacency; ``selection="top_fraction"`` (the paper's "top 60 %") keeps the
   best-ranked faces among **the faces that received at least ``min_votes`` votes** until they make up
   ``fraction`` of that voted set, by face count (``ceil(fraction * n_voted)``) or, with
   ``area_weighted``, by surface area; ``selection="threshold"`` keeps voted faces whose score is at
   least ``fraction`` x the best score.

**Device pipeline** (``RegionCfg.device_pipeline``, default on): steps 1-5 stay on the Warp device that
renders (the same kernels on CPU and CUDA, :mod:`ifg_warp.kernels.votes`). The renderer writes only
the images the segmenter reads (``segmenter.inputs``; the part-label segmenter: face ids only) and
keeps them on the device; a segmenter with ``device_masks`` (the part-label one without corruption)
computes the masks there; cleaning (:func:`clean_masks_device`: foreground clip + 8-connected
component filter by union-find) and the vote (:func:`vote_device`) are kernels, and only the V mask
sizes and the per-face tallies reach the host. Masks of host segmenters are uploaded; morphological
opening/closing (``open_px``/``close_px`` > 0) runs on the host with OpenCV. Results are identical to
the host reference path (``device_pipeline=False``: NumPy/OpenCV): same components, same integer
tallies, then the same float64 host code for steps 4 and 6. ``RegionResult.masks`` and the
``RegionResult.render`` images are copied to the host on first access.
"""

# the stage
from .config import RegionCfg, RegionError, RegionResult
from .propose import make_cameras, propose_regions

# its steps, usable one by one
from .masks import clean_masks, clean_masks_device, two_means_filter
from .vote import deproject, select_faces, smooth_face_scores, vote_device

# segmenters and label proposal
from .labeler import LabelProposalCfg, LabelProposer
from .segmenters import (GeometricSegmenter, MaskCorruption, PartLabelSegmenter, Segmenter, SegmenterError,
                         TransformersSegmenter, corrupt_masks)

__all__ = [
    "RegionCfg", "RegionError", "RegionResult", "make_cameras", "propose_regions",
    "clean_masks", "clean_masks_device", "two_means_filter", "deproject", "select_faces", "smooth_face_scores",
    "vote_device",
    "LabelProposalCfg", "LabelProposer",
    "GeometricSegmenter", "MaskCorruption", "PartLabelSegmenter", "Segmenter", "SegmenterError", "TransformersSegmenter", "corrupt_masks",
]
