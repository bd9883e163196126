"""Useful-region proposal (IFG paper, Sec. "Useful Region Proposal"): multi-view masks -> mesh faces.

Pipeline for each label:

1. render ``n_views`` views of the mesh (:mod:`ifg_warp.render`; one Warp launch);
2. segment the label's part in every view with a segmenter (:mod:`ifg_warp.segment`);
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
renders (the same kernels on CPU and CUDA, :mod:`ifg_warp.kernels.regions`). The renderer writes only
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

from __future__ import annotations

import math
import time
from collections.abc import MutableMapping
from dataclasses import dataclass, field

import numpy as np
import warp as wp

from . import _wp
from .render import (
    Cameras, RenderCfg, RenderResult, dome_cameras, launch_views, render, row_blocks, run_chunks, sphere_cameras,
    view_chunks,
)
from .segment import PartLabelSegmenter, SegmenterError, check_masks

__all__ = [
    "RegionCfg",
    "RegionResult",
    "RegionError",
    "propose_regions",
    "two_means_filter",
    "deproject",
    "clean_masks",
    "clean_masks_device",
    "vote_device",
    "select_faces",
    "smooth_face_scores",
]


class RegionError(ValueError):
    """Region proposal failed (bad input, nothing segmented, ...)."""


@dataclass
class RegionCfg:
    """Options of :func:`propose_regions`.

    Attributes:
        width, height: render size [px].
        fov_deg: field of view of the smaller image side [deg].
        elevation_deg: (min, max) camera elevation for ``cameras="dome"`` [deg].
        render: shading options of the RGB views (what a neural segmenter sees).
        open_px, close_px: radius [px] of a morphological opening / closing of each mask (0 = off).
        min_component_px: connected components of a mask smaller than this many pixels are dropped.
        min_component_frac: ... and those smaller than this fraction of the view's largest component.
        kmeans: run the 2-means view filter (False: keep every non-empty view).
        kmeans_merge_ratio: if set, keep all views when mean(small cluster) >= ratio * mean(large
            cluster) (i.e. the two clusters are not distinct); None = the paper (always split).
        score: ranking score per face: "pixels" (tally of masked pixels, the paper), "views" (number of
            kept views that marked the face) or "visible_fraction" (default: marked / visible pixels of
            the face over the kept views, in [0, 1], insensitive to face size and visibility).
        selection: "top_fraction" (the paper: best ``fraction`` of the voted faces) or "threshold"
            (default: voted faces with score >= ``fraction`` x max score; with "visible_fraction" this
            is "marked in >= 60 % of the pixels where it was seen"). :meth:`paper` gives the literal rule.
        fraction: the 60 % of the paper; see ``selection``.
        area_weighted: "top_fraction" measures the fraction by face area instead of face count.
        min_votes: a face counts as voted when its tally reaches this many pixels.
        smooth_iters: iterations of score smoothing over face adjacency (0 = off).
        smooth_weight: per iteration, score <- (1 - w) score + w mean(neighbour scores).
        device_pipeline: segment (when the segmenter has ``device_masks``), clean, size and vote on the
            Warp device (see the module docstring; identical results); False = the host NumPy/OpenCV
            reference path.
    """

    width: int = 128
    height: int = 128
    fov_deg: float = 40.0
    elevation_deg: tuple[float, float] = (20.0, 70.0)
    render: RenderCfg = field(default_factory=RenderCfg)
    open_px: int = 0
    close_px: int = 0
    min_component_px: int = 4
    min_component_frac: float = 0.05
    kmeans: bool = True
    kmeans_merge_ratio: float | None = None
    score: str = "visible_fraction"
    selection: str = "threshold"
    fraction: float = 0.6
    area_weighted: bool = False
    min_votes: int = 1
    smooth_iters: int = 2
    smooth_weight: float = 0.5
    device_pipeline: bool = True

    @classmethod
    def paper(cls, **kw) -> "RegionCfg":
        """The paper's literal rule: pixel tally, top 60 % of the voted faces (by count), no smoothing.

        It returns a high-precision *core* of the part (at most 60 % of the voted faces, so the IoU with
        the whole part stays below ~0.6-0.7); the default cfg recovers the whole part (IoU >= 0.8 in tests).
        """
        base = dict(score="pixels", selection="top_fraction", fraction=0.6, smooth_iters=0)
        base.update(kw)
        return cls(**base)

    def validate(self) -> None:
        if self.score not in ("pixels", "views", "visible_fraction"):
            raise RegionError(f"RegionCfg.score must be 'pixels', 'views' or 'visible_fraction', got {self.score!r}")
        if self.selection not in ("top_fraction", "threshold"):
            raise RegionError(f"RegionCfg.selection must be 'top_fraction' or 'threshold', got {self.selection!r}")
        if not 0.0 < self.fraction <= 1.0:
            raise RegionError(f"RegionCfg.fraction must lie in (0, 1], got {self.fraction}")
        if self.kmeans_merge_ratio is not None and not 0.0 <= self.kmeans_merge_ratio <= 1.0:
            raise RegionError(f"RegionCfg.kmeans_merge_ratio must lie in [0, 1] or be None, got {self.kmeans_merge_ratio}")
        if not 0.0 <= self.smooth_weight <= 1.0:
            raise RegionError(f"RegionCfg.smooth_weight must lie in [0, 1], got {self.smooth_weight}")
        for name in ("open_px", "close_px", "min_component_px", "smooth_iters"):
            if int(getattr(self, name)) < 0:
                raise RegionError(f"RegionCfg.{name} must be >= 0, got {getattr(self, name)}")
        if self.min_votes < 1:
            raise RegionError(f"RegionCfg.min_votes must be >= 1, got {self.min_votes}")


@dataclass
class RegionResult:
    """Useful regions of one mesh, per label.

    Attributes:
        labels: the labels, in order.
        region_faces: label -> int32 indices of the selected faces (into the mesh's faces), sorted.
        votes: label -> (F,) int64 tally: masked pixels per face over the kept views.
        scores: label -> (F,) float64 ranking score (after smoothing).
        masks: label -> (V, H, W) bool masks after cleaning (the ones that voted, for kept views); with the
            device pipeline each is copied from the device on first access.
        mask_sizes: label -> (V,) int64 pixel count of each cleaned mask.
        kept_views: label -> sorted int indices of the views the 2-means filter kept.
        parts: label -> part names it resolved to (PartLabelSegmenter only; else empty).
        render: the views (RGB, depth, face ids, normals, cameras), on the rendering device; an image the
            segmenter did not need (the part-label segmenter reads face ids only) is rendered on first access.
        timings: seconds per stage.
    """

    labels: list[str]
    region_faces: dict[str, np.ndarray]
    votes: dict[str, np.ndarray]
    scores: dict[str, np.ndarray]
    masks: MutableMapping
    mask_sizes: dict[str, np.ndarray]
    kept_views: dict[str, np.ndarray]
    parts: dict[str, list[str]]
    render: RenderResult
    timings: dict[str, float] = field(default_factory=dict)
    prompt: str | list[str] | None = None

    @property
    def n_faces(self) -> int:
        return int(next(iter(self.votes.values())).shape[0]) if self.votes else 0

    def face_mask(self, label: str | None = None) -> np.ndarray:
        """(F,) bool of the selected faces of ``label`` (None: union over all labels)."""
        out = np.zeros(self.n_faces, dtype=bool)
        for lab in [label] if label is not None else self.labels:
            if lab not in self.region_faces:
                raise KeyError(f"no region for label {lab!r}; labels: {self.labels}")
            out[self.region_faces[lab]] = True
        return out

    @property
    def all_faces(self) -> np.ndarray:
        """int32 indices of the union of every label's region."""
        return np.nonzero(self.face_mask())[0].astype(np.int32)


# ----------------------------------------------------------------------------------------- building blocks
def clean_masks(masks: np.ndarray, *, open_px: int = 0, close_px: int = 0, min_component_px: int = 0,
                min_component_frac: float = 0.0) -> np.ndarray:
    """Morphological opening/closing and small-component removal (OpenCV) of (V, H, W) bool masks."""
    import cv2

    m = np.asarray(masks, dtype=bool)
    if m.ndim != 3:
        raise RegionError(f"masks must be (V, H, W), got shape {m.shape}")
    out = np.empty_like(m)
    for v in range(m.shape[0]):
        a = m[v].astype(np.uint8)
        if open_px > 0:
            a = cv2.morphologyEx(a, cv2.MORPH_OPEN, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * open_px + 1,) * 2))
        if close_px > 0:
            a = cv2.morphologyEx(a, cv2.MORPH_CLOSE, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * close_px + 1,) * 2))
        if (min_component_px > 0 or min_component_frac > 0) and a.any():
            n, lab, stats, _ = cv2.connectedComponentsWithStats(a, connectivity=8)
            areas = stats[1:, cv2.CC_STAT_AREA]
            keep_min = max(float(min_component_px), float(min_component_frac) * float(areas.max()))
            keep = np.concatenate([[False], areas >= keep_min])
            a = keep[lab].astype(np.uint8)
        out[v] = a.astype(bool)
    return out


def two_means_filter(sizes, *, merge_ratio: float | None = None) -> np.ndarray:
    """Indices of the views kept by the paper's 2-means clustering of mask sizes (sorted).

    Exact 1-D 2-means (the split of the sorted sizes with the least within-cluster sum of squares;
    ties -> the first such split), keep the cluster with the larger mean. Degenerate cases keep every
    view with a non-empty mask: fewer than 2 views, all sizes equal, or ``merge_ratio`` given and
    ``mean(small) >= merge_ratio * mean(large)``. Empty masks (size 0) are never kept.
    """
    s = np.asarray(sizes, dtype=np.float64).reshape(-1)
    if s.size == 0:
        raise RegionError("zero views: no mask sizes to cluster")
    if np.any(s < 0) or not np.isfinite(s).all():
        raise RegionError("mask sizes must be finite and >= 0")
    nonempty = np.nonzero(s > 0)[0]
    if s.size < 2 or np.ptp(s) == 0:
        return nonempty
    order = np.argsort(s, kind="stable")
    x = s[order]
    n = x.size
    c1 = np.cumsum(x)
    c2 = np.cumsum(x * x)
    k = np.arange(1, n)  # left cluster = x[:k]
    left_sse = c2[k - 1] - c1[k - 1] ** 2 / k
    right_n = n - k
    right_sum = c1[-1] - c1[k - 1]
    right_sse = (c2[-1] - c2[k - 1]) - right_sum**2 / right_n
    best = int(np.argmin(left_sse + right_sse))
    split = best + 1
    mean_small = c1[split - 1] / split
    mean_large = (c1[-1] - c1[split - 1]) / (n - split)
    if merge_ratio is not None and mean_small >= merge_ratio * mean_large:
        return nonempty
    kept = np.sort(order[split:])
    return kept[s[kept] > 0]


def deproject(face_ids: np.ndarray, masks: np.ndarray, n_faces: int, views=None) -> np.ndarray:
    """Per-face tally (F,) int64: masked foreground pixels that see each face, over ``views`` (default all).

    Exact: a pixel's face is read from the face-id buffer (the face its camera ray hits first).
    """
    fid = np.asarray(face_ids)
    m = np.asarray(masks, dtype=bool)
    if fid.shape != m.shape or fid.ndim != 3:
        raise RegionError(f"face_ids {fid.shape} and masks {m.shape} must both be (V, H, W)")
    if views is not None:
        views = np.asarray(views, dtype=np.int64)
        fid, m = fid[views], m[views]
    sel = fid[m]
    sel = sel[sel >= 0]
    if sel.size and sel.max() >= n_faces:
        raise RegionError(f"face id {int(sel.max())} out of range for {n_faces} faces")
    return np.bincount(sel.astype(np.int64), minlength=int(n_faces)).astype(np.int64)


def _views_tally(face_ids, masks, n_faces, views) -> np.ndarray:
    """Number of the given views in which each face has >= 1 masked pixel."""
    out = np.zeros(n_faces, dtype=np.int64)
    for v in views:
        f = face_ids[v][masks[v]]
        f = np.unique(f[f >= 0])
        out[f] += 1
    return out


# ------------------------------------------------------------------------------ device building blocks
def _device_of(*arrays, device=None):
    for a in arrays:
        if isinstance(a, wp.array):
            return a.device
    return _wp.device(device)


def _face_ids_and_masks(face_ids, masks, device):
    """Both (V, H, W) buffers on one device as Warp arrays (int32 face ids, uint8 masks)."""
    dev = _device_of(face_ids, masks, device=device)
    fid = _as_device(face_ids, wp.int32, dev, "face_ids")
    m = _as_device(masks, wp.uint8, dev, "masks")
    if tuple(m.shape) != tuple(fid.shape):
        raise RegionError(f"face_ids {tuple(fid.shape)} and masks {tuple(m.shape)} must both be (V, H, W)")
    return dev, fid, m


def _as_device(a, dtype, dev, name: str):
    """``a`` as a 3-D Warp array of ``dtype`` on ``dev`` (NumPy is uploaded; bool masks as uint8)."""
    if isinstance(a, wp.array):
        if a.ndim != 3 or a.dtype != dtype:
            raise RegionError(f"{name} must be a (V, H, W) wp.array of {dtype.__name__}, got {a.ndim}-D {a.dtype.__name__}")
        return a if a.device == dev else a.to(dev)
    h = np.asarray(a)
    if h.ndim != 3:
        raise RegionError(f"{name} must be (V, H, W), got shape {h.shape}")
    if dtype == wp.uint8:
        h = h.astype(bool).view(np.uint8) if h.dtype != np.uint8 else h
    elif h.dtype != np.int32:
        if not np.issubdtype(h.dtype, np.integer) or (h.size and (h.min() < -1 or h.max() > np.iinfo(np.int32).max)):
            raise RegionError(f"{name} must hold integer face ids in [-1, 2**31 - 1], got dtype {h.dtype}")
        h = h.astype(np.int32)
    return wp.array(np.ascontiguousarray(h), dtype=dtype, device=dev)


def _host_copy(a) -> np.ndarray:
    h = a.numpy()
    return h.copy() if a.device.is_cpu else h  # a CPU .numpy() is a view of Warp's buffer


def clean_masks_device(masks, face_ids, *, min_component_px: int = 0, min_component_frac: float = 0.0,
                       device=None, threads: int | None = None):
    """Device twin of :func:`clean_masks` (no morphology): ``(masks & foreground)``, then drop the 8-connected
    components smaller than ``max(min_component_px, min_component_frac * largest component of the view)``
    pixels, exactly as the OpenCV reference (connected-component labelling by union-find on the device).

    Args:
        masks: (V, H, W) masks: ``wp.array`` of uint8 (0/1) or NumPy bool/0-1 (uploaded).
        face_ids: (V, H, W) face-id buffer, ``wp.array`` of int32 or NumPy; -1 = background.
        min_component_px, min_component_frac: see :class:`RegionCfg` ([px], fraction of the largest).
        device: Warp device when both inputs are NumPy (else the device of the Warp input).
        threads: CPU devices only: split the views over this many threads (None = all cores).

    Returns ``(cleaned (V, H, W) uint8 wp.array, sizes (V,) int64 masked pixels per view)``.
    """
    from .kernels import regions as _k

    if int(min_component_px) < 0 or not float(min_component_frac) >= 0.0:
        raise RegionError(f"min_component_px and min_component_frac must be >= 0, got {min_component_px}, {min_component_frac}")
    dev, fid, m_in = _face_ids_and_masks(face_ids, masks, device)
    V, H, W = fid.shape
    out = wp.empty((V, H, W), dtype=wp.uint8, device=dev)
    sizes = wp.zeros(V, dtype=wp.int32, device=dev)
    if V == 0:
        return out, np.zeros(0, dtype=np.int64)
    if int(min_component_px) == 0 and float(min_component_frac) == 0.0:
        cols, blocks = row_blocks(dev, W, gpu_cols=32)  # 32 px per CUDA thread: few size atomics
        launch_views(_k._mask_count_kernel, (V, H, blocks), inputs=[m_in, fid, cols], outputs=[out, sizes], device=dev,
                     threads=threads)
        return out, _host_copy(sizes).astype(np.int64)
    cols, blocks = row_blocks(dev, W)
    cols_n, blocks_n = row_blocks(dev, W, gpu_cols=32)  # kernels that count pixels: few atomics
    parent = wp.empty((V, H * W), dtype=wp.int32, device=dev)
    area = wp.empty((V, H * W), dtype=wp.int32, device=dev)
    max_area = wp.zeros(V, dtype=wp.int32, device=dev)
    lo, frac = wp.float64(float(min_component_px)), wp.float64(float(min_component_frac))

    def stages(a: int, b: int) -> None:  # every kernel writes only views [a, b): one thread per chunk on CPU
        def sl(x):
            return x[a:b]

        dim, dim_n = (b - a, H, blocks), (b - a, H, blocks_n)
        wp.launch(_k._cc_init_kernel, dim=dim, inputs=[sl(m_in), sl(fid), cols], outputs=[sl(out), sl(parent), sl(area)],
                  device=dev)
        wp.launch(_k._cc_merge_kernel, dim=dim, inputs=[sl(out), cols], outputs=[sl(parent)], device=dev)
        wp.launch(_k._cc_area_kernel, dim=dim, inputs=[sl(out), cols], outputs=[sl(parent), sl(area)], device=dev)
        wp.launch(_k._cc_max_area_kernel, dim=dim_n, inputs=[sl(out), sl(parent), sl(area), cols_n],
                  outputs=[sl(max_area)], device=dev)
        wp.launch(_k._cc_apply_kernel, dim=dim_n, inputs=[sl(parent), sl(area), sl(max_area), lo, frac, cols_n],
                  outputs=[sl(out), sl(sizes)], device=dev)

    run_chunks(stages, view_chunks(dev, V, threads))
    return out, _host_copy(sizes).astype(np.int64)


def vote_device(face_ids, masks, n_faces: int, views=None, *, visible: bool = False, views_tally: bool = False,
                device=None, threads: int | None = None):
    """Device twin of :func:`deproject` (and of the visible-pixel and per-view tallies), one Warp kernel.

    Args:
        face_ids: (V, H, W) face-id buffer (``wp.array`` int32 or NumPy; -1 = background).
        masks: (V, H, W) masks (``wp.array`` uint8 0/1 or NumPy bool/0-1).
        n_faces: F, the mesh's face count.
        views: indices of the views that vote (default all; repeats count again, as in :func:`deproject`).
        visible: also count every foreground pixel per face (``deproject(face_ids, face_ids >= 0, ...)``).
        views_tally: also count, per face, the voting views with >= 1 masked pixel on it (``_views_tally``).
        device: Warp device when both inputs are NumPy.
        threads: CPU devices only: split the views over this many threads (None = all cores).

    Returns ``(votes, visible, views)``, (F,) int64 host arrays [pixels, pixels, views]; the last two are
    ``None`` unless asked for. Raises :class:`RegionError` on a counted face id >= ``n_faces``.
    """
    from .kernels import regions as _k

    F = int(n_faces)
    if F <= 0:
        raise RegionError(f"n_faces must be positive, got {n_faces}")
    dev, fid, m = _face_ids_and_masks(face_ids, masks, device)
    V, H, W = fid.shape
    vi = np.arange(V, dtype=np.int64) if views is None else np.asarray(views, dtype=np.int64).reshape(-1)
    if vi.size and (vi.min() < 0 or vi.max() >= V):
        raise RegionError(f"view index out of range for {V} views: {vi.min()}..{vi.max()}")
    T = int(vi.size)
    chunks = [(c, a, b) for c, (a, b) in enumerate(view_chunks(dev, T, threads))] if T else []
    C = max(len(chunks), 1)
    votes = wp.zeros((C, F), dtype=wp.int32, device=dev)
    vis = wp.zeros((C, F) if visible else (1, 1), dtype=wp.int32, device=dev)
    seen = wp.zeros((T, F) if views_tally and T else (1, 1), dtype=wp.uint8, device=dev)
    bad = wp.full(C, -1, dtype=wp.int32, device=dev)
    vw = wp.array(vi.astype(np.int32), dtype=wp.int32, device=dev)

    cols, blocks = row_blocks(dev, W)

    def launch(c: int, a: int, b: int) -> None:  # chunk c owns its counters (CPU atomics are not thread-safe)
        wp.launch(_k._vote_kernel, dim=(b - a, H, blocks), inputs=[fid, m, vw[a:b], int(visible), int(views_tally), cols],
                  outputs=[votes[c], vis[c] if visible else vis[0], seen[a:b] if views_tally else seen, bad[c:c + 1]],
                  device=dev)

    if T:
        run_chunks(launch, chunks)
    worst = int(_host_copy(bad).max())
    if worst >= F:
        raise RegionError(f"face id {worst} out of range for {F} faces")
    out_votes = _host_copy(votes).astype(np.int64).sum(axis=0)
    out_vis = _host_copy(vis).astype(np.int64).sum(axis=0) if visible else None
    out_views = None
    if views_tally:
        cnt = wp.zeros(F, dtype=wp.int32, device=dev)
        if T:
            wp.launch(_k._views_count_kernel, dim=F, inputs=[seen], outputs=[cnt], device=dev)
        out_views = _host_copy(cnt).astype(np.int64)
    return out_votes, out_vis, out_views


class _LazyMasks(MutableMapping):
    """label -> (V, H, W) bool masks; a Warp (uint8) mask is copied to the host on first access and cached."""

    def __init__(self):
        self._d: dict = {}

    def __getitem__(self, key):
        a = self._d[key]
        if not isinstance(a, np.ndarray):
            a = _host_copy(a).view(bool)
            self._d[key] = a
        return a

    def __setitem__(self, key, value) -> None:
        self._d[key] = value

    def __delitem__(self, key) -> None:
        del self._d[key]

    def __iter__(self):
        return iter(self._d)

    def __len__(self) -> int:
        return len(self._d)

    def __repr__(self) -> str:
        return f"masks({', '.join(map(repr, self._d))})"


def _adjacency(mesh):
    """``(A, deg)``: symmetric (F, F) CSR face adjacency over shared edges and the degree per face, or None."""
    import scipy.sparse as sp

    tm = getattr(mesh, "trimesh", mesh)
    adj = np.asarray(tm.face_adjacency, dtype=np.int64).reshape(-1, 2)
    F = len(tm.faces)
    if len(adj) == 0:
        return None
    rows = np.concatenate([adj[:, 0], adj[:, 1]])
    cols = np.concatenate([adj[:, 1], adj[:, 0]])
    A = sp.csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(F, F))
    return A, np.asarray(A.sum(axis=1)).reshape(-1)


def _smooth(adjacency, scores: np.ndarray, iters: int, weight: float) -> np.ndarray:
    s = np.asarray(scores, dtype=np.float64).copy()
    if iters <= 0 or not adjacency:
        return s
    A, deg = adjacency
    has = deg > 0
    for _ in range(int(iters)):
        nb = A @ s
        nb[has] /= deg[has]
        s = np.where(has, (1.0 - weight) * s + weight * nb, s)
    return s


def smooth_face_scores(mesh, scores: np.ndarray, iters: int, weight: float = 0.5) -> np.ndarray:
    """``iters`` rounds of ``s <- (1 - w) s + w * mean over edge-adjacent faces of s``."""
    if iters <= 0:
        return np.asarray(scores, dtype=np.float64).copy()
    return _smooth(_adjacency(mesh), scores, iters, weight)


def select_faces(scores: np.ndarray, voted: np.ndarray, *, fraction: float = 0.6, selection: str = "top_fraction",
                 areas: np.ndarray | None = None) -> np.ndarray:
    """Sorted int32 indices of the selected faces (see module docstring for the exact rule).

    ``voted`` (F,) bool marks the candidate faces; ``areas`` (F,) turns "top_fraction" into an
    area fraction. Ties in score are broken by face index (stable).
    """
    scores = np.asarray(scores, dtype=np.float64)
    cand = np.nonzero(np.asarray(voted, dtype=bool))[0]
    if cand.size == 0:
        return np.zeros(0, dtype=np.int32)
    if selection == "threshold":
        best = scores[cand].max()
        return np.sort(cand[scores[cand] >= fraction * best]).astype(np.int32)
    order = cand[np.argsort(-scores[cand], kind="stable")]
    if areas is None:
        k = int(math.ceil(fraction * cand.size - 1e-9))
    else:
        a = np.asarray(areas, dtype=np.float64)[order]
        cum = np.cumsum(a)
        k = int(np.searchsorted(cum, fraction * cum[-1] - 1e-15 * cum[-1]) + 1)
    k = min(max(k, 1), cand.size)
    return np.sort(order[:k]).astype(np.int32)


def make_cameras(mesh, cameras, n_views: int, cfg: RegionCfg) -> Cameras:
    if isinstance(cameras, Cameras):
        return cameras
    if cameras == "sphere":
        return sphere_cameras(mesh, n_views, width=cfg.width, height=cfg.height, fov_deg=cfg.fov_deg)
    if cameras == "dome":
        return dome_cameras(mesh, n_views, elevation_deg=cfg.elevation_deg, width=cfg.width, height=cfg.height,
                            fov_deg=cfg.fov_deg)
    raise RegionError(f"cameras must be 'sphere', 'dome' or a Cameras instance, got {cameras!r}")


# ----------------------------------------------------------------------------------------------- pipeline
def propose_regions(mesh, prompt, *, segmenter=None, n_views: int = 32, cameras="sphere", cfg: RegionCfg | None = None,
                    device=None, labeler=None, views: RenderResult | None = None) -> RegionResult:
    """Useful regions of ``mesh`` for ``prompt``: render, segment, filter views, deproject, vote, select.

    Args:
        mesh: ``trimesh.Trimesh`` or ``ObjectMesh`` (anything with ``.trimesh``).
        prompt: a label ("handle"), a list of labels, or a task when ``labeler`` is given.
        segmenter: a :class:`~ifg_warp.segment.Segmenter`; default :class:`PartLabelSegmenter` on the
            mesh's part labels.
        n_views: number of rendered views (ignored when ``cameras`` is a :class:`Cameras`).
        cameras: "sphere" (single objects), "dome" (clutter) or explicit :class:`Cameras`.
        cfg: :class:`RegionCfg`.
        device: Warp device of the renderer.
        labeler: optional ``labeler(task, images, part_names) -> [labels]`` (e.g. a
            :class:`~ifg_warp.segment.LabelProposer`); without it the prompt is the label.
        views: a :class:`RenderResult` of this mesh to reuse instead of rendering.
    """
    cfg = cfg or RegionCfg()
    cfg.validate()
    tm = getattr(mesh, "trimesh", mesh)
    if not hasattr(tm, "faces"):
        raise RegionError(f"mesh must be a trimesh.Trimesh or an ObjectMesh, got {type(mesh).__name__}")
    F = len(tm.faces)
    if F == 0:
        raise RegionError("mesh is empty (no faces): no region to propose")
    if views is None and not isinstance(cameras, Cameras):
        if isinstance(n_views, bool) or int(n_views) != n_views or n_views <= 0:
            raise RegionError(f"n_views must be a positive integer, got {n_views!r}")
    timings: dict[str, float] = {}

    t0 = time.perf_counter()
    if segmenter is None:
        try:
            segmenter = PartLabelSegmenter(mesh)
        except SegmenterError as e:
            raise RegionError(f"no segmenter given and the default PartLabelSegmenter cannot run: {e}") from e
    if not callable(segmenter):
        raise RegionError(f"segmenter must be callable (Segmenter protocol), got {type(segmenter).__name__}")

    needs = _segmenter_inputs(segmenter)
    if views is None:
        cams = make_cameras(mesh, cameras, n_views, cfg)
        if cams.n_views == 0:
            raise RegionError("zero views: cameras hold no camera")
        outputs = needs | {"face_ids"} | ({"rgb"} if labeler is not None else set())
        views = render(tm, cams, device=device, cfg=cfg.render, outputs=tuple(outputs))
    elif views.n_views == 0:
        raise RegionError("zero views in the given render")
    dev = fid_dev = None
    if cfg.device_pipeline:
        dev = views.device if views.device is not None else _wp.device(device)
        fid_dev = views.device_array("face_ids", dev)
        wp.synchronize_device(dev)
    timings["render"] = time.perf_counter() - t0

    # labels
    if labeler is not None:
        names = getattr(segmenter, "part_names", None)
        labels = list(labeler(str(prompt), views.rgb, names))
    elif isinstance(prompt, str):
        labels = [prompt]
    else:
        labels = list(prompt)
    if not labels or any(not isinstance(lab, str) or not lab.strip() for lab in labels):
        raise RegionError(f"prompt must be a non-empty label or list of non-empty labels, got {prompt!r}")

    V = views.n_views
    shape = views.shape
    res = RegionResult(labels=labels, region_faces={}, votes={}, scores={}, masks=_LazyMasks(), mask_sizes={},
                       kept_views={}, parts={}, render=views, timings=timings, prompt=prompt)
    areas = np.asarray(tm.area_faces, dtype=np.float64) if cfg.area_weighted else None
    adjacency = None  # face adjacency for smoothing: built once, at the first vote
    fg = None if cfg.device_pipeline else views.face_ids >= 0
    threads = cfg.render.cpu_threads
    morphology = cfg.open_px > 0 or cfg.close_px > 0
    t_seg = t_clean = t_vote = 0.0
    for lab in labels:
        t = time.perf_counter()
        if isinstance(segmenter, PartLabelSegmenter):
            try:
                res.parts[lab] = segmenter.resolve(lab)
            except SegmenterError as e:
                raise RegionError(str(e)) from e
        else:
            res.parts[lab] = []
        raw_dev = _device_masks(segmenter, fid_dev, lab, shape, threads) if cfg.device_pipeline else None
        if raw_dev is None:
            try:
                raw = segmenter(views.rgb if "rgb" in needs else None, lab,
                                depth=views.depth if "depth" in needs else None, face_ids=views.face_ids)
            except SegmenterError as e:
                raise RegionError(f"segmenter failed for label {lab!r}: {e}") from e
            raw = check_masks(raw, shape, who=type(segmenter).__name__)
        if dev is not None:
            wp.synchronize_device(dev)
        t_seg += time.perf_counter() - t
        t = time.perf_counter()
        clean_kw = dict(min_component_px=cfg.min_component_px, min_component_frac=cfg.min_component_frac)
        if not cfg.device_pipeline or morphology:  # host OpenCV (the reference; morphology has no kernel)
            if raw_dev is not None:
                raw = _host_copy(raw_dev).view(bool)
            if fg is None:
                fg = views.face_ids >= 0
            m = clean_masks(raw & fg, open_px=cfg.open_px, close_px=cfg.close_px, **clean_kw)
            sizes = m.reshape(V, -1).sum(axis=1).astype(np.int64)
            m_dev = _as_device(m, wp.uint8, dev, "masks") if cfg.device_pipeline else None
        else:
            m_dev, sizes = clean_masks_device(raw_dev if raw_dev is not None else raw, fid_dev, threads=threads, **clean_kw)
            m = m_dev
        t_clean += time.perf_counter() - t
        t = time.perf_counter()
        if not sizes.any():
            raise RegionError(f"label {lab!r}: the segmenter marked no pixel of the object in any of the {V} views")
        kept = two_means_filter(sizes, merge_ratio=cfg.kmeans_merge_ratio) if cfg.kmeans else np.nonzero(sizes > 0)[0]
        if cfg.device_pipeline:
            votes, visible, n_views_f = vote_device(fid_dev, m_dev, F, kept, visible=cfg.score == "visible_fraction",
                                                    views_tally=cfg.score == "views", threads=threads)
        else:
            votes = deproject(views.face_ids, m, F, views=kept)
            visible = deproject(views.face_ids, fg, F, views=kept) if cfg.score == "visible_fraction" else None
            n_views_f = _views_tally(views.face_ids, m, F, kept) if cfg.score == "views" else None
        if cfg.score == "pixels":
            score = votes.astype(np.float64)
        elif cfg.score == "views":
            score = n_views_f.astype(np.float64)
        else:
            score = np.where(visible > 0, votes / np.maximum(visible, 1), 0.0)
        voted = votes >= cfg.min_votes
        if cfg.smooth_iters > 0:
            if adjacency is None:
                adjacency = _adjacency(tm) or False
            score = _smooth(adjacency, score, cfg.smooth_iters, cfg.smooth_weight)
            voted = voted | (score > 0) & (_smooth(adjacency, voted.astype(float), cfg.smooth_iters, cfg.smooth_weight) >= 0.5)
        faces = select_faces(score, voted, fraction=cfg.fraction, selection=cfg.selection, areas=areas)
        t_vote += time.perf_counter() - t
        res.region_faces[lab] = faces
        res.votes[lab] = votes
        res.scores[lab] = score
        res.masks[lab] = m
        res.mask_sizes[lab] = sizes
        res.kept_views[lab] = np.asarray(kept, dtype=np.int64)
    timings.update(segment=t_seg, clean=t_clean, vote=t_vote)
    return res


def _segmenter_inputs(segmenter) -> set[str]:
    """The render outputs a segmenter reads (its ``inputs`` attribute; all of them when absent)."""
    inputs = getattr(segmenter, "inputs", None)
    if inputs is None:
        return {"rgb", "depth", "face_ids"}
    if isinstance(inputs, str):
        inputs = (inputs,)
    bad = set(inputs) - {"rgb", "depth", "face_ids"}
    if bad:
        raise RegionError(f"segmenter.inputs must name render outputs among 'rgb', 'depth', 'face_ids', got {sorted(bad)}")
    return set(inputs)


def _device_masks(segmenter, face_ids, label: str, shape, threads):
    """Masks from ``segmenter.device_masks`` (None when it has none or declines), validated."""
    fn = getattr(segmenter, "device_masks", None)
    if fn is None:
        return None
    try:
        m = fn(face_ids, label, threads=threads)
    except SegmenterError as e:
        raise RegionError(f"segmenter failed for label {label!r}: {e}") from e
    if m is None:
        return None
    who = type(segmenter).__name__
    if not isinstance(m, wp.array) or m.dtype != wp.uint8 or tuple(m.shape) != tuple(shape):
        raise RegionError(f"{who}.device_masks must return a {tuple(shape)} uint8 wp.array (V, H, W), got "
                          f"{type(m).__name__} {getattr(m, 'shape', '')}")
    if m.device != face_ids.device:
        raise RegionError(f"{who}.device_masks returned masks on {m.device}, expected {face_ids.device}")
    return m
