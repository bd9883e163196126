"""Part decomposition of a mesh without labels: concave creases, thickness (the shape diameter function), waists.

Three cues of where one part of an object ends and the next begins, all from the mesh alone:

1. **Concave creases** (the minima rule of Hoffman and Richards: the visual system cuts shapes along concave
   discontinuities): faces are grown into *patches* across every edge except concave ones whose dihedral
   angle exceeds ``crease_deg``, or ``crease_low_deg`` on a chain of such edges that reaches a sharper one
   (hysteresis: a filleted crease on a fine mesh). A handle welded onto a mug, a cap screwed onto a neck or a
   head fitted onto a hammer handle meet at such a crease.
2. **Thickness jumps** (Shapira, Shamir and Cohen-Or 2008, "consistent mesh partitioning and skeletonisation using
   the shape diameter function"): a patch is split into a thin and a thick side at a threshold of log shape
   diameter (the exact area-weighted 2-means threshold and a grid ``SPLIT_STEP`` apart) when the two sides'
   typical diameters differ by at least ``sdf_ratio`` and the cut is short. The smaller side is *opened* first
   (strips narrower than the thin side's diameter dropped: the rim of a thin wall measures thick, a handle does
   not); the cut's length over the square root of that side's area must stay below ``split_cut``. This separates
   smooth transitions with no crease: a knife blade growing out of its handle, a handle out of a thin mug wall.
3. **Narrow waists and steps** of a large elongated patch's width profile (:func:`split_at_neck`): a spoon's neck
   between bowl and handle end, a hammer's head on its handle once the crease between them is smoothed away.

Patches smaller than ``min_part_frac`` of the surface area are then merged into the neighbour they meet across the
gentlest boundary (the smallest mean concave angle, then the longest shared boundary), smallest first, so grip
ridges join their cap and a lip joins its neck. The result numbers the parts by decreasing area.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import trimesh

from ..config_io import Checks, ConfigError, ConfigIO
from .face_graph import FaceGraph
from .shape_diameter import shape_diameter


#: slices of the width profile of :func:`split_at_neck`
PROFILE_BINS = 32
#: thickness thresholds of a thickness split are tried this ratio apart (from the 2nd to the 98th area percentile
#: of the patch's diameters, with the exact 2-means threshold)
SPLIT_STEP = 1.12
#: most candidate pieces of the smaller side a thickness split tries (largest first)
MAX_SPLIT_PIECES = 4
#: smallest share of the surface area of a patch that :func:`split_at_neck` profiles
NECK_MIN_FRAC = 0.25
#: surface samples of that profile
PROFILE_SAMPLES = 6000


class PartSegmentationError(ValueError):
    """A mesh that cannot be decomposed into parts (empty, no closed surface), or bad settings."""


class PartSegmentationCfgError(ConfigError, PartSegmentationError):
    """A :class:`PartSegmentationCfg` field that is unknown, of the wrong type or out of range."""


@dataclass
class PartSegmentationCfg(ConfigIO):
    """Options of :func:`segment_parts`.

    Attributes:
        crease_deg: a concave edge whose dihedral angle exceeds this separates two patches [deg].
        crease_low_deg: ... and so does one sharper than this on a chain of such edges that reaches one sharper
            than ``crease_deg`` (hysteresis, :meth:`FaceGraph.creases`) [deg].
        sdf_ratio: smallest ratio of the two thickness groups' diameters for a thickness split.
        split_cut: largest cut length of a thickness split over the square root of its smaller side's area: a
            protrusion cut at its base scores ~sqrt(2 pi r / L) (a mug handle ~1.1 for both ends), a disc-like
            patch cut along its rim at least 2 sqrt(pi) ~ 3.5.
        neck_ratio: a waist at most this fraction as wide as the widest slice on each side of it splits an
            elongated patch (:func:`split_at_neck`).
        step_ratio: ... and so does a step between two stretches whose median widths differ by this factor.
        min_part_frac: patches below this fraction of the surface area merge into a neighbour.
        max_splits: most thickness splits per patch (each split may split again, up to this many times).
        n_rays: rays per face for the shape diameter; sdf_smooth_iters: its log-space smoothing rounds.
    """

    crease_deg: float = 25.0
    crease_low_deg: float = 12.5
    sdf_ratio: float = 1.6
    split_cut: float = 3.3
    neck_ratio: float = 0.5
    step_ratio: float = 2.5
    min_part_frac: float = 0.015
    max_splits: int = 3
    n_rays: int = 24
    sdf_smooth_iters: int = 4

    error_type = PartSegmentationCfgError

    def __post_init__(self) -> None:
        c = Checks(self)
        c.number("crease_deg", lo=0, hi=180, lo_open=True, hi_open=True)
        c.number("crease_low_deg", lo=0, hi=180, lo_open=True, hi_open=True)
        c.number("sdf_ratio", lo=1, lo_open=True)
        c.positive("split_cut")
        c.number("min_part_frac", lo=0, hi=0.5)
        c.number("neck_ratio", lo=0, hi=1, lo_open=True, hi_open=True)
        c.number("step_ratio", lo=1, lo_open=True)
        c.integer("max_splits", lo=0)
        c.integer("n_rays", lo=1)
        c.integer("sdf_smooth_iters", lo=0)


@dataclass
class MeshParts:
    """Parts of one mesh.

    Attributes:
        face_parts: (F,) int64 part index of each face, parts numbered by decreasing area.
        sdf: (F,) float64 shape diameter of each face [m].
        areas: (P,) float64 surface area of each part [m^2].
        adjacency: (P, P) float64 length of the boundary each pair of parts shares [m].
    """

    face_parts: np.ndarray
    sdf: np.ndarray
    areas: np.ndarray
    adjacency: np.ndarray
    cfg: PartSegmentationCfg = field(default_factory=PartSegmentationCfg)

    @property
    def n_parts(self) -> int:
        return int(len(self.areas))

    def faces(self, part: int) -> np.ndarray:
        """int64 indices of the faces of ``part``."""
        return np.nonzero(self.face_parts == int(part))[0]


# ---------------------------------------------------------------------------------------------- splitting
def two_means_1d(x: np.ndarray, w: np.ndarray) -> tuple[float, float, float]:
    """Exact weighted 1-D 2-means: (threshold, mean of the low group, mean of the high group)."""
    order = np.argsort(x, kind="stable")
    xs, ws = x[order], w[order]
    cw = np.cumsum(ws)
    cx = np.cumsum(ws * xs)
    cx2 = np.cumsum(ws * xs * xs)
    W, X, X2 = cw[-1], cx[-1], cx2[-1]
    wl, xl, x2l = cw[:-1], cx[:-1], cx2[:-1]
    wr, xr, x2r = W - wl, X - xl, X2 - x2l
    with np.errstate(divide="ignore", invalid="ignore"):
        sse = (x2l - xl * xl / wl) + (x2r - xr * xr / wr)
    sse = np.where((wl > 0) & (wr > 0) & (xs[1:] > xs[:-1]), sse, np.inf)
    if not np.isfinite(sse).any():
        return float(xs[0]), float(xs[0]), float(xs[0])
    k = int(np.argmin(sse))
    return float(0.5 * (xs[k] + xs[k + 1])), float(xl[k] / wl[k]), float(xr[k] / wr[k])


def _majority_smooth(graph: FaceGraph, labels: np.ndarray, inside: np.ndarray, iters: int = 3) -> np.ndarray:
    """Binary labels (0/1) on ``inside`` faces <- the length-weighted majority of self + neighbours, ``iters`` times."""
    lab = labels.astype(np.float64)
    p = graph.pairs[inside[graph.pairs[:, 0]] & inside[graph.pairs[:, 1]]]
    ln = graph.length[inside[graph.pairs[:, 0]] & inside[graph.pairs[:, 1]]]
    for _ in range(iters):
        acc = np.zeros(graph.n_faces)
        wsum = np.zeros(graph.n_faces)
        np.add.at(acc, p[:, 0], ln * lab[p[:, 1]])
        np.add.at(acc, p[:, 1], ln * lab[p[:, 0]])
        np.add.at(wsum, p[:, 0], ln)
        np.add.at(wsum, p[:, 1], ln)
        frac = np.where(wsum > 0, acc / np.maximum(wsum, 1e-300), lab)
        lab = np.where(inside, (0.5 * lab + 0.5 * frac) > 0.5, lab).astype(np.float64)
    return lab.astype(np.int64)


def split_by_thickness(graph: FaceGraph, log_sdf: np.ndarray, faces: np.ndarray, cfg: PartSegmentationCfg):
    """Split a patch (face indices) into its thin and thick groups, or None when the split is not a part boundary
    (groups too alike, a side too small, or a long cut: see :class:`PartSegmentationCfg`)."""
    area = graph.area
    total = float(area[faces].sum())
    if faces.size < 8 or total <= 0:
        return None
    x, w = log_sdf[faces], area[faces]
    order = np.argsort(x)
    cw = np.cumsum(w[order]) / total
    lo_x, hi_x = (float(x[order][np.searchsorted(cw, q)]) for q in (0.02, 0.98))
    grid = np.arange(lo_x, hi_x, np.log(SPLIT_STEP)) if hi_x > lo_x else np.zeros(0)
    thresholds = {two_means_1d(x, w)[0]} | {float(t) for t in grid}
    inside = np.zeros(graph.n_faces, bool)
    inside[faces] = True
    best, best_score = None, cfg.split_cut
    for thr in sorted(thresholds):
        lo, hi = x <= thr, x > thr
        if not lo.any() or not hi.any():
            continue
        if np.average(x[hi], weights=w[hi]) - np.average(x[lo], weights=w[lo]) < np.log(cfg.sdf_ratio):
            continue
        side = np.zeros(graph.n_faces, np.int64)
        side[faces] = hi
        side = _majority_smooth(graph, side, inside)
        radius = float(np.exp(np.average(x[lo], weights=w[lo])))  # the thin side's typical diameter
        a_hi = float(area[faces][side[faces] == 1].sum())
        s_small = 1 if a_hi <= 0.5 * total else 0
        # each sizeable piece of the smaller side, opened (strips narrower than the thin side's diameter dropped),
        # is a candidate part; the rest of the patch (its largest connected piece) the other side
        for part in graph.opened(inside & (side == s_small), inside & (side != s_small), radius,
                                 cfg.min_part_frac * total, MAX_SPLIT_PIECES):
            others = inside.copy()
            others[part] = False
            if not others.any():
                continue
            cc = graph.components(np.ones(len(graph.pairs), bool), subset=others)
            big = np.argmax(np.bincount(cc[others], weights=area[others]))
            pieces = [part, np.nonzero(others & (cc == big))[0]]
            small = float(area[part].sum())
            if small < cfg.min_part_frac * total or float(area[pieces[1]].sum()) < cfg.min_part_frac * total:
                continue
            means = [np.average(log_sdf[q], weights=area[q] + 1e-300) for q in pieces]
            if abs(means[1] - means[0]) < np.log(cfg.sdf_ratio):  # the connected pieces must still differ
                continue
            lab = np.full(graph.n_faces, -1, np.int64)
            lab[pieces[0]], lab[pieces[1]] = 0, 1
            la, lb = lab[graph.pairs[:, 0]], lab[graph.pairs[:, 1]]
            cut = float(graph.length[(la >= 0) & (lb >= 0) & (la != lb)].sum())
            if cut <= 0:  # pieces that do not touch: not a boundary between two parts
                continue
            score = cut / np.sqrt(small)
            if score < best_score:
                best, best_score = pieces, score
    if best is None:
        return None
    pieces = best
    rest = np.setdiff1d(faces, np.concatenate(pieces))
    return pieces, rest


def split_at_neck(graph: FaceGraph, tri: np.ndarray, faces: np.ndarray, cfg: PartSegmentationCfg):
    """Split an elongated patch across its narrowest waist or its sharpest step, or None when it has neither.

    Only patches of at least ``NECK_MIN_FRAC`` of the surface are profiled (the bulk of an object that no crease
    or thickness jump divided, not the parts already found). The patch's width (its extent along the second
    principal direction of ``PROFILE_SAMPLES`` surface points) is profiled in ``PROFILE_BINS`` slices along the
    first. A waist is an interior slice at most ``cfg.neck_ratio`` as wide as the widest slice on *each* side of it
    (a spoon's neck between bowl and handle end; a uniform or tapering bar has none); without a waist, a step is
    the sharpest jump between two slices where the median widths on the two sides differ by ``cfg.step_ratio`` (a
    hammer's head on its handle). The patch is cut by the plane through the waist or step, perpendicular to the
    long direction; each side must hold a tenth of the patch's area."""
    area = graph.area
    total = float(area[faces].sum())
    if faces.size < 16 or total < NECK_MIN_FRAC * float(area.sum()):
        return None
    p = surface_points(tri, faces, area, PROFILE_SAMPLES)
    c = p.mean(axis=0)
    _, vecs = np.linalg.eigh(np.cov((p - c).T))
    t, u = (p - c) @ vecs[:, 2], (p - c) @ vecs[:, 1]
    span_t, span_u = float(np.ptp(t)), float(np.ptp(u))
    if span_t < 2.0 * span_u or span_u <= 0:
        return None
    edges = np.linspace(t.min(), t.max(), PROFILE_BINS + 1)
    b = np.clip(np.searchsorted(edges, t, side="right") - 1, 0, PROFILE_BINS - 1)
    share = np.bincount(b, minlength=PROFILE_BINS) / len(p)
    width = np.array([np.ptp(u[b == k]) if (b == k).sum() >= 4 else np.nan for k in range(PROFILE_BINS)])
    if np.isnan(width).any():
        return None
    best, best_w = None, np.inf
    for k in range(2, PROFILE_BINS - 2):
        left, right = np.percentile(width[:k], 90), np.percentile(width[k + 1:], 90)
        lo_share, hi_share = share[:k].sum(), share[k + 1:].sum()
        if width[k] <= cfg.neck_ratio * min(left, right) and min(lo_share, hi_share) >= 0.1 and width[k] < best_w:
            best, best_w = k, width[k]
    if best is None:  # no waist: a step, where the profile jumps between two plateaus (a head on its handle)
        logw = np.log(np.maximum(width, 1e-12))
        best_jump = np.log(cfg.step_ratio) / 2
        for k in range(1, PROFILE_BINS - 1):
            lo_share, hi_share = share[:k + 1].sum(), share[k + 1:].sum()
            if min(lo_share, hi_share) < 0.1:
                continue
            a, b = np.median(width[:k + 1]), np.median(width[k + 1:])
            jump = abs(logw[k + 1] - logw[k])
            if max(a, b) >= cfg.step_ratio * min(a, b) and jump > best_jump:
                best, best_jump = k, jump
    if best is None:
        return None
    cut = 0.5 * (edges[best] + edges[best + 1])
    tf = (graph.centers[faces] - c) @ vecs[:, 2]
    return [faces[tf <= cut], faces[tf > cut]], np.zeros(0, np.int64)


def surface_points(tri: np.ndarray, faces: np.ndarray, area: np.ndarray, n: int) -> np.ndarray:
    """``n`` points spread over the faces ``faces`` of the triangles ``tri`` (F, 3, 3) by area (fixed seed)."""
    rng = np.random.default_rng(0)
    w = area[faces] / area[faces].sum()
    f = faces[rng.choice(len(faces), size=n, p=w)]
    r = rng.random((n, 2))
    flip = r.sum(axis=1) > 1
    r[flip] = 1 - r[flip]
    t = tri[f]
    return t[:, 0] + r[:, :1] * (t[:, 1] - t[:, 0]) + r[:, 1:] * (t[:, 2] - t[:, 0])


# --------------------------------------------------------------------------------------------------- main
def _relabel_by_area(labels: np.ndarray, area: np.ndarray) -> np.ndarray:
    ids, inv = np.unique(labels, return_inverse=True)
    a = np.bincount(inv, weights=area)
    rank = np.empty(len(ids), np.int64)
    rank[np.argsort(-a, kind="stable")] = np.arange(len(ids))
    return rank[inv]


def _absorb(graph: FaceGraph, labels: np.ndarray, faces: np.ndarray) -> None:
    """Give unlabelled faces (``faces``, labels -1) the label of their labelled neighbours, ring by ring."""
    todo = faces.copy()
    for _ in range(graph.n_faces):
        if todo.size == 0:
            return
        la, lb = labels[graph.pairs[:, 0]], labels[graph.pairs[:, 1]]
        m = (la < 0) & (lb >= 0)
        labels[graph.pairs[m, 0]] = lb[m]
        m = (lb < 0) & (la >= 0)
        labels[graph.pairs[m, 1]] = la[m]
        left = todo[labels[todo] < 0]
        if left.size == todo.size:
            labels[left] = labels.max() + 1  # an island with no labelled neighbour is a part of its own
            return
        todo = left


def _nearest_other(graph: FaceGraph, sel: np.ndarray) -> int:
    """The face outside ``sel`` whose centroid lies nearest to a centroid of a face of ``sel`` (-1: none)."""
    from scipy.spatial import cKDTree

    if sel.all():
        return -1
    rest = np.nonzero(~sel)[0]
    d, i = cKDTree(graph.centers[rest]).query(graph.centers[sel], k=1)
    return int(rest[i[int(np.argmin(d))]])


def merge_small(graph: FaceGraph, labels: np.ndarray, min_area: float) -> np.ndarray:
    """Merge parts smaller than ``min_area`` [m^2] into the neighbour across the gentlest boundary, smallest first
    (one that shares no edge with any other part into the part nearest to it)."""
    labels = labels.copy()
    while True:
        ids, inv = np.unique(labels, return_inverse=True)
        if len(ids) < 2:
            return labels
        a = np.bincount(inv, weights=graph.area)
        small = np.nonzero(a < min_area)[0]
        if small.size == 0:
            return labels
        keys, length, angle = graph.boundary(inv)
        moved = False
        for p in small[np.argsort(a[small])]:
            m = (keys[:, 0] == p) | (keys[:, 1] == p)
            if not m.any():  # a small island (a loose shell or a stray triangle): into the part nearest to it
                near = _nearest_other(graph, inv == p)
                if near < 0:
                    continue
                labels[inv == p] = labels[near]
                moved = True
                break
            nb = np.where(keys[m, 0] == p, keys[m, 1], keys[m, 0])
            ang, ln = angle[m], length[m]
            best = np.lexsort((-ln, np.round(ang / 5.0)))[0]  # gentlest boundary (5 deg bins), then the longest
            labels[inv == p] = ids[nb[best]]
            moved = True
            break
        if not moved:
            return labels


def segment_parts(mesh, cfg: PartSegmentationCfg | None = None, *, device=None) -> MeshParts:
    """Parts of ``mesh`` (``trimesh.Trimesh`` or ``ObjectMesh``) by concave creases and thickness (module docstring).

    Raises :class:`PartSegmentationError` for an empty mesh or one with no closed surface to measure.
    """
    cfg = PartSegmentationCfg() if cfg is None else cfg
    if not isinstance(cfg, PartSegmentationCfg):
        raise PartSegmentationError(f"cfg must be a PartSegmentationCfg, got {type(cfg).__name__}")
    tm = getattr(mesh, "trimesh", mesh)
    if not isinstance(tm, trimesh.Trimesh) or len(tm.faces) == 0:
        raise PartSegmentationError("segment_parts: mesh must be a non-empty trimesh.Trimesh or ObjectMesh")
    try:
        sdf = shape_diameter(tm, n_rays=cfg.n_rays, smooth_iters=cfg.sdf_smooth_iters, device=device)
    except ValueError as e:
        raise PartSegmentationError(str(e)) from e
    graph = FaceGraph(tm)
    log_sdf = np.log(sdf)
    tri = np.asarray(tm.triangles, dtype=np.float64)
    labels = graph.components(~graph.creases(cfg.crease_deg, cfg.crease_low_deg))
    # thickness splits, patch by patch (largest first), each piece may split again
    todo = [(np.nonzero(labels == p)[0], 0) for p in range(labels.max() + 1)]
    out = np.full(graph.n_faces, -1, np.int64)
    n, leftovers = 0, []
    while todo:
        faces, depth = todo.pop()
        res = None
        if depth < cfg.max_splits:
            res = split_by_thickness(graph, log_sdf, faces, cfg) or split_at_neck(graph, tri, faces, cfg)
        if res is None:
            out[faces] = n
            n += 1
            continue
        pieces, rest = res
        todo += [(p, depth + 1) for p in pieces]
        leftovers.append(rest)
    if leftovers:
        _absorb(graph, out, np.concatenate(leftovers))
    out = merge_small(graph, out, cfg.min_part_frac * float(graph.area.sum()))
    out = _relabel_by_area(out, graph.area)
    P = int(out.max()) + 1
    areas = np.bincount(out, weights=graph.area, minlength=P)
    adjacency = np.zeros((P, P))
    keys, length, _ = graph.boundary(out)
    adjacency[keys[:, 0], keys[:, 1]] = length
    adjacency[keys[:, 1], keys[:, 0]] = length
    return MeshParts(face_parts=out, sdf=sdf, areas=areas, adjacency=adjacency, cfg=cfg)
