"""Settings and results of the useful-region stage."""

from __future__ import annotations

from collections.abc import MutableMapping
from dataclasses import dataclass, field

import numpy as np

from ..config_io import Checks, ConfigError, ConfigIO
from ..enums import FaceScore, FaceSelection
from ..rendering import RenderCfg, RenderResult


class RegionError(ValueError):
    """Region proposal failed (bad input, nothing segmented, ...)."""


class RegionCfgError(ConfigError, RegionError):
    """A :class:`RegionCfg` field that is unknown, of the wrong type or out of range."""


@dataclass
class RegionCfg(ConfigIO):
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
    score: FaceScore = FaceScore.VISIBLE_FRACTION
    selection: FaceSelection = FaceSelection.THRESHOLD
    fraction: float = 0.6
    area_weighted: bool = False
    min_votes: int = 1
    smooth_iters: int = 2
    smooth_weight: float = 0.5
    device_pipeline: bool = True

    error_type = RegionCfgError

    @classmethod
    def paper(cls, **kw) -> "RegionCfg":
        """The paper's literal rule: pixel tally, top 60 % of the voted faces (by count), no smoothing.

        It returns a high-precision *core* of the part (at most 60 % of the voted faces, so the IoU with
        the whole part stays below ~0.6-0.7); the default cfg recovers the whole part (IoU >= 0.8 in tests).
        """
        base = dict(score="pixels", selection="top_fraction", fraction=0.6, smooth_iters=0)
        base.update(kw)
        return cls(**base)

    def __post_init__(self) -> None:
        c = Checks(self)
        c.integer("width", "height", "min_votes", lo=1)
        c.number("fov_deg", lo=0, hi=180, lo_open=True, hi_open=True)
        c.interval("elevation_deg", lo=-90, hi=90)
        c.nested("render", RenderCfg)
        c.integer("open_px", "close_px", "min_component_px", "smooth_iters", lo=0)
        c.fraction("min_component_frac", "smooth_weight")
        c.fraction("kmeans_merge_ratio", optional=True)
        c.option("score", FaceScore)
        c.option("selection", FaceSelection)
        c.number("fraction", lo=0, hi=1, lo_open=True)
        c.flag("kmeans", "area_weighted", "device_pipeline")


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
        prompt: the prompt as given.
        segmenter: which segmenter ran: "labels" (the mesh's part labels), "geometric" (the geometric
            decomposition), "transformers" (OWLv2 + SAM) or, for another segmenter, its class name.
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
    segmenter: str = ""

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
