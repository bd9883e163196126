"""``propose_regions``: the useful-region pipeline (render, segment, clean, filter views, vote, select faces)."""

from __future__ import annotations

import logging
import time

import numpy as np
import trimesh
import warp as wp

from ..enums import CameraLayout, FaceScore
from ..rendering import Cameras, RenderResult, dome_cameras, render, sphere_cameras
from ..runtime import resolve_device
from ..runtime.args import check_cfg, check_int
from .config import RegionCfg, RegionError, RegionResult
from .device_arrays import LazyMasks, as_device, host_copy
from .masks import clean_masks, clean_masks_device, two_means_filter
from .segmenters import (STOP_WORDS, GeometricSegmenter, PartLabelSegmenter, SegmenterError, check_masks,
                         has_part_labels, normalise_words)
from .vote import deproject, face_adjacency, select_faces, smooth_scores, views_tally, vote_device


log = logging.getLogger(__name__)


def default_segmenter(mesh, device=None):
    """The segmenter :func:`propose_regions` uses when given none: :class:`PartLabelSegmenter` for a mesh with part
    labels, :class:`GeometricSegmenter` for one without (its thickness rays on ``device``)."""
    try:
        if has_part_labels(mesh):
            return PartLabelSegmenter(mesh)
        return GeometricSegmenter(mesh, device=device)
    except SegmenterError as e:
        raise RegionError(f"no segmenter given and the default one cannot run: {e}") from e


def segmenter_kind(segmenter) -> str:
    """The name :attr:`RegionResult.segmenter` records: the segmenter's ``kind`` or its class name."""
    kind = getattr(segmenter, "kind", None)
    return kind if isinstance(kind, str) and kind else type(segmenter).__name__


def make_cameras(mesh, cameras, n_views: int, cfg: RegionCfg) -> Cameras:
    if isinstance(cameras, Cameras):
        return cameras
    try:
        layout = CameraLayout.parse(cameras)
    except ValueError:
        raise RegionError(f"cameras must be one of {CameraLayout.choices()} or a Cameras instance, "
                          f"got {cameras!r}") from None
    if layout == CameraLayout.SPHERE:
        return sphere_cameras(mesh, n_views, width=cfg.width, height=cfg.height, fov_deg=cfg.fov_deg)
    return dome_cameras(mesh, n_views, elevation_deg=cfg.elevation_deg, width=cfg.width, height=cfg.height,
                        fov_deg=cfg.fov_deg)


# ----------------------------------------------------------------------------------------------- checks
#: most views ``propose_regions`` renders
MAX_VIEWS = 1024


def check_prompt(prompt, *, labeler=None) -> None:
    """A prompt is a label with at least one word that is not a stop word (``STOP_WORDS``), or a non-empty list of
    such labels; with a ``labeler`` it is a task (one non-empty string). Refusals are :class:`RegionError`."""
    if labeler is not None:
        if not isinstance(prompt, str) or not normalise_words(prompt):
            raise RegionError(f"prompt must be a non-empty task string when a labeler is given, got {prompt!r}")
        return
    if isinstance(prompt, str):
        labels = [prompt]
    elif isinstance(prompt, (list, tuple)):
        labels = list(prompt)
        if not labels:
            raise RegionError("prompt must be a non-empty label or list of labels, got an empty list")
    else:
        raise RegionError(f"prompt must be a label (str) or a list of labels, got {type(prompt).__name__}")
    for lab in labels:
        if not isinstance(lab, str) or not normalise_words(lab):
            raise RegionError(f"prompt must be a non-empty label or list of non-empty labels, got {prompt!r}")
        if all(w in STOP_WORDS for w in normalise_words(lab).split()):
            raise RegionError(f"prompt {lab!r} names no part: it holds only stop words (e.g. 'the', 'part', "
                              "'grasp'); name the part, e.g. 'handle'")


def check_region_args(mesh, prompt, *, segmenter, n_views, cameras, cfg, device, labeler, views) -> RegionCfg:
    """The checks :func:`propose_regions` runs before rendering; returns the cfg (the defaults for None)."""
    cfg = check_cfg(cfg, RegionCfg, error=RegionError)
    cfg.validate()
    tm = getattr(mesh, "trimesh", mesh)
    if not isinstance(tm, trimesh.Trimesh):
        raise RegionError(f"mesh must be a trimesh.Trimesh or an ObjectMesh, got {type(mesh).__name__}")
    F = len(tm.faces)
    if F == 0:
        raise RegionError("mesh is empty (no faces): no region to propose")
    check_prompt(prompt, labeler=labeler)
    if labeler is not None and not callable(labeler):
        raise RegionError(f"labeler must be callable (task, images, part_names) -> labels, got "
                          f"{type(labeler).__name__}")
    if segmenter is not None and not callable(segmenter):
        raise RegionError(f"segmenter must be callable (Segmenter protocol), got {type(segmenter).__name__}")
    if views is not None:
        check_views(views, tm)
        return cfg
    if not isinstance(cameras, Cameras):
        if not isinstance(cameras, str) or cameras not in ("sphere", "dome"):
            raise RegionError(f"cameras must be 'sphere', 'dome' or a Cameras instance, got {cameras!r}")
        check_int(n_views, "n_views", minimum=1, maximum=MAX_VIEWS, error=RegionError)
    try:
        resolve_device(device)
    except ValueError as e:
        raise RegionError(f"device: {e}") from e
    return cfg


def check_views(views, tm) -> None:
    """``views`` must be a non-empty :class:`RenderResult` of the mesh ``tm`` (same face count and bounds when the
    render recorded them; face ids within the mesh's faces when they are on the host)."""
    if not isinstance(views, RenderResult):
        raise RegionError(f"views must be a RenderResult (from ifg_warp.rendering.render), got {type(views).__name__}")
    if views.n_views == 0:
        raise RegionError("zero views in the given render")
    F = len(tm.faces)
    n = views.meta.get("n_faces")
    if n is not None and int(n) != F:
        raise RegionError(f"views were rendered from a mesh of {n} faces, not this mesh ({F} faces)")
    bounds = views.meta.get("mesh_bounds")
    if bounds is not None:
        scale = max(float(np.ptp(tm.bounds, axis=0).max()), 1e-12)
        if not np.allclose(np.asarray(bounds, np.float64), tm.bounds, atol=1e-6 * scale, rtol=0.0):
            raise RegionError(f"views were rendered from another mesh (bounds {bounds}, this mesh "
                              f"{np.asarray(tm.bounds).tolist()})")
    if n is None:  # a RenderResult built from arrays
        worst = int(np.max(views.face_ids)) if views.face_ids.size else -1
        if worst >= F:
            raise RegionError(f"views show face id {worst}, out of range for this mesh ({F} faces): views of "
                              "another mesh")


# ----------------------------------------------------------------------------------------------- pipeline
def propose_regions(mesh, prompt, *, segmenter=None, n_views: int = 32, cameras="sphere", cfg: RegionCfg | None = None,
                    device=None, labeler=None, views: RenderResult | None = None) -> RegionResult:
    """Useful regions of ``mesh`` for ``prompt``: render, segment, filter views, deproject, vote, select.

    Args:
        mesh: ``trimesh.Trimesh`` or ``ObjectMesh`` (anything with ``.trimesh``).
        prompt: a label ("handle"), a list of labels, or a task when ``labeler`` is given.
        segmenter: a :class:`~ifg_warp.regions.Segmenter`; default (:func:`default_segmenter`): the
            :class:`PartLabelSegmenter` on the mesh's part labels when it has them, else the
            :class:`GeometricSegmenter` (a part decomposition named by shape rules). ``RegionResult.segmenter``
            says which ran.
        n_views: number of rendered views, an integer in [1, ``MAX_VIEWS``] (ignored when ``cameras`` is a
            :class:`Cameras` or ``views`` is given).
        cameras: "sphere" (single objects), "dome" (clutter) or explicit :class:`Cameras`.
        cfg: :class:`RegionCfg`.
        device: Warp device of the renderer.
        labeler: optional ``labeler(task, images, part_names) -> [labels]`` (e.g. a
            :class:`~ifg_warp.regions.LabelProposer`); without it the prompt is the label.
        views: a :class:`RenderResult` of this mesh to reuse instead of rendering.

    Every argument is checked before anything is rendered (:func:`check_region_args`); a refusal is a
    :class:`RegionError` naming the argument.
    """
    cfg = check_region_args(mesh, prompt, segmenter=segmenter, n_views=n_views, cameras=cameras, cfg=cfg,
                            device=device, labeler=labeler, views=views)
    tm = getattr(mesh, "trimesh", mesh)
    F = len(tm.faces)
    timings: dict[str, float] = {}

    t0 = time.perf_counter()
    if segmenter is None:
        segmenter = default_segmenter(mesh, device)
        log.info("propose_regions: no segmenter given; using the %s segmenter (%s)", segmenter_kind(segmenter),
                 "the mesh's part labels" if isinstance(segmenter, GeometricSegmenter) is False
                 else f"parts found: {', '.join(segmenter.part_names)}")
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
        dev = views.device if views.device is not None else resolve_device(device)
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
    res = RegionResult(labels=labels, region_faces={}, votes={}, scores={}, masks=LazyMasks(), mask_sizes={},
                       kept_views={}, parts={}, render=views, timings=timings, prompt=prompt,
                       segmenter=segmenter_kind(segmenter))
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
                raw = host_copy(raw_dev).view(bool)
            if fg is None:
                fg = views.face_ids >= 0
            m = clean_masks(raw & fg, open_px=cfg.open_px, close_px=cfg.close_px, **clean_kw)
            sizes = m.reshape(V, -1).sum(axis=1).astype(np.int64)
            m_dev = as_device(m, wp.uint8, dev, "masks") if cfg.device_pipeline else None
        else:
            m_dev, sizes = clean_masks_device(raw_dev if raw_dev is not None else raw, fid_dev, threads=threads, **clean_kw)
            m = m_dev
        t_clean += time.perf_counter() - t
        t = time.perf_counter()
        if not sizes.any():
            raise RegionError(f"label {lab!r}: the segmenter marked no pixel of the object in any of the {V} views")
        kept = two_means_filter(sizes, merge_ratio=cfg.kmeans_merge_ratio) if cfg.kmeans else np.nonzero(sizes > 0)[0]
        if cfg.device_pipeline:
            votes, visible, n_views_f = vote_device(fid_dev, m_dev, F, kept, visible=cfg.score == FaceScore.VISIBLE_FRACTION,
                                                    views_tally=cfg.score == FaceScore.VIEWS, threads=threads)
        else:
            votes = deproject(views.face_ids, m, F, views=kept)
            visible = deproject(views.face_ids, fg, F, views=kept) if cfg.score == FaceScore.VISIBLE_FRACTION else None
            n_views_f = views_tally(views.face_ids, m, F, kept) if cfg.score == FaceScore.VIEWS else None
        if cfg.score == FaceScore.PIXELS:
            score = votes.astype(np.float64)
        elif cfg.score == FaceScore.VIEWS:
            score = n_views_f.astype(np.float64)
        else:
            score = np.where(visible > 0, votes / np.maximum(visible, 1), 0.0)
        voted = votes >= cfg.min_votes
        if cfg.smooth_iters > 0:
            if adjacency is None:
                adjacency = face_adjacency(tm) or False
            score = smooth_scores(adjacency, score, cfg.smooth_iters, cfg.smooth_weight)
            voted = voted | (score > 0) & (smooth_scores(adjacency, voted.astype(float), cfg.smooth_iters, cfg.smooth_weight) >= 0.5)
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
