"""Names for the parts of an unlabelled mesh, by rules over each part's shape and placement.

The parts come from :func:`ifg_warp.objects.segment_parts`; every part is described by its share of the surface
area, its principal extents (PCA of its vertices: length >= width >= depth), its typical thickness (the median
shape diameter), its place along the object's up axis and principal axis, its neighbours and how many separate
boundary loops it shares with each (a mug's handle meets the body in two loops). The object is assumed in its
resting pose with ``up`` pointing up (``load_object``'s frame: +z).

Two layouts:

* **tool** (the object lies down, height <= ``TOOL_HEIGHT`` x length, and its footprint is elongated, length >=
  ``TOOL_ELONGATION`` x width):
  the *handle* is the bar along that axis (when there are several, a solid one before a shell, then the
  thickest); the parts beyond it
  are the working end, named as a whole: *body* (``BODY_OVER_HANDLE`` times the handle's area: a pan), *blade*
  (flat, thin, long), *bowl* (a thin, cupped shell), *shaft* (a bar along the axis thinner than the handle) or
  *head* (anything else: a block across the axis).
* **body** (everything else): the largest part is the *body*; a small part hanging off the handle or the neck is
  a *trigger*; the parts stacked on top of the body form the top:
  the topmost one is a *cap* (about as wide as what it sits on; a *lid* when nearly as wide as the body),
  together with each part below it that is wider than the part above but narrower than the body (a cap
  tapering up: a flip-top under its spout); what lies between cap and body is the *neck* (the body's shoulder
  when about as wide as the body). A part alone on top is a lid when wide and flat, a cap when narrow and
  short, else a neck; a head much wider than the collar it sits on stays with the neck, as a sprayer's. A bar
  (or a loop that meets the body twice) on the side
  is the *handle*, or the *stem* when it stands upright under the body on a flat foot; a part beyond one end of
  an elongated body and wider than it is the *head* (a flashlight's). Whatever no rule claims is body.

Parts of separate shells (a cap modelled apart from its bottle) count as touching when they come within
``TOUCH_GAP`` of the object's diagonal.

Every rule is stated on ratios (no metres), so the names do not depend on the object's size.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ...objects.segmentation import surface_points

#: the part names the rules produce (canonical words of :data:`~ifg_warp.regions.segmenters.PART_SYNONYMS`
#: and their common variants)
PART_VOCABULARY = ("body", "handle", "neck", "cap", "lid", "trigger", "head", "blade", "bowl", "shaft", "stem")

#: an object lying down (height at most ``TOOL_HEIGHT`` x its length) whose footprint is at least this many times
#: as long as wide is laid out as a tool
TOOL_ELONGATION = 1.5
TOOL_HEIGHT = 0.5
#: a tool's working end with this many times the handle's area is its body (a pan on its handle)
BODY_OVER_HANDLE = 3.0
#: a part whose length is at least this many times its width is a bar
BAR_ELONGATION = 1.5
#: parts that share no edge touch when they come this close, as a share of the object's diagonal
TOUCH_GAP = 0.01
#: surface samples per part for that test (their spacing is added to the gap)
TOUCH_SAMPLES = 1500
#: a part whose typical thickness is at least this share of its depth is solid (a bar), else a shell
SOLID_DEPTH = 0.4
#: a part under the cap at least this many times as wide as the part above it belongs to the cap
CAP_TAPER = 1.25
#: a part between cap and body at least this share of the body's width is the body's shoulder, not a neck
SHOULDER_WIDTH = 0.9
#: a part beyond the end of a body this many times as long as wide, and this many times as wide as the body, is
#: its head
HEAD_BODY_ELONGATION = 2.0
HEAD_WIDTH = 1.2
#: a handle is at least this share of the surface area
HANDLE_MIN_FRAC = 0.02
#: a trigger is at most this share of the surface area
TRIGGER_MAX_FRAC = 0.08


@dataclass
class PartShape:
    """Shape and placement of one part (lengths in metres, areas in square metres).

    Attributes:
        index: the part's index in the segmentation; area_frac: its share of the surface area.
        centroid: (3,) area-weighted centroid; axes: (3, 3) rows = principal directions, longest first;
        extents: (3,) lengths along them (length >= width >= depth); sdf: median shape diameter.
        low, high: lowest and highest point along ``up``; width: longest horizontal extent (perpendicular to
        ``up``); neighbours: part index -> shared boundary length (0 for a part of another shell within
        ``TOUCH_GAP`` of it);
        loops: part index -> number of separate boundary loops shared with it.
    """

    index: int
    area_frac: float
    centroid: np.ndarray
    axes: np.ndarray
    extents: np.ndarray
    sdf: float
    low: float
    high: float
    width: float = 0.0
    neighbours: dict[int, float] = field(default_factory=dict)
    loops: dict[int, int] = field(default_factory=dict)

    @property
    def height(self) -> float:
        return self.high - self.low

    @property
    def elongation(self) -> float:
        return float(self.extents[0] / max(self.extents[1], 1e-12))

    @property
    def flatness(self) -> float:
        return float(self.extents[1] / max(self.extents[2], 1e-12))


def principal_frame(points: np.ndarray, weights: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(centre, axes (3, 3) rows longest first, extents (3,)) of a point set (weighted PCA, then the projections'
    ranges)."""
    p = np.asarray(points, dtype=np.float64)
    w = np.ones(len(p)) if weights is None else np.asarray(weights, dtype=np.float64)
    c = np.average(p, axis=0, weights=w)
    cov = ((p - c) * w[:, None]).T @ (p - c) / max(w.sum(), 1e-300)
    _, vecs = np.linalg.eigh(cov)
    axes = vecs[:, ::-1].T
    proj = (p - c) @ axes.T
    ext = proj.max(axis=0) - proj.min(axis=0)
    order = np.argsort(-ext, kind="stable")
    return c, axes[order], ext[order]


def boundary_loops(tm, face_parts: np.ndarray, a: int, b: int) -> int:
    """Number of connected loops of the edges between parts ``a`` and ``b``."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    pairs = np.asarray(tm.face_adjacency, dtype=np.int64)
    la, lb = face_parts[pairs[:, 0]], face_parts[pairs[:, 1]]
    m = ((la == a) & (lb == b)) | ((la == b) & (lb == a))
    e = np.asarray(tm.face_adjacency_edges, dtype=np.int64)[m]
    if e.size == 0:
        return 0
    verts, inv = np.unique(e.reshape(-1), return_inverse=True)
    inv = inv.reshape(-1, 2)
    g = coo_matrix((np.ones(len(inv)), (inv[:, 0], inv[:, 1])), shape=(len(verts), len(verts)))
    return int(connected_components(g, directed=False)[0])


def describe_parts(tm, parts, up=(0.0, 0.0, 1.0)) -> list[PartShape]:
    """:class:`PartShape` of every part of ``parts`` (a :class:`~ifg_warp.objects.MeshParts` of ``tm``)."""
    up = np.asarray(up, dtype=np.float64) / np.linalg.norm(up)
    area = np.asarray(tm.area_faces, dtype=np.float64)
    total = float(area.sum())
    faces = np.asarray(tm.faces)
    verts = np.asarray(tm.vertices, dtype=np.float64)
    out = []
    for p in range(parts.n_parts):
        f = parts.faces(p)
        v = verts[np.unique(faces[f].reshape(-1))]
        c, axes, ext = principal_frame(v)
        centroid = np.average(np.asarray(tm.triangles_center)[f], axis=0, weights=area[f] + 1e-300)
        s = parts.sdf[f]
        order = np.argsort(s)
        cw = np.cumsum(area[f][order])
        sdf = float(s[order][np.searchsorted(cw, 0.5 * cw[-1])])
        h = v @ up
        flat = v - np.outer(v @ up, up)
        _, _, hext = principal_frame(flat)
        nb = {int(q): float(parts.adjacency[p, q]) for q in np.nonzero(parts.adjacency[p] > 0)[0]}
        out.append(PartShape(p, float(area[f].sum() / total), centroid, axes, ext, sdf, float(h.min()),
                             float(h.max()), float(hext[0]), nb))
    for s in out:
        s.loops = {q: boundary_loops(tm, parts.face_parts, s.index, q) for q in s.neighbours}
    # parts of separate shells (a cap modelled apart from its bottle) touch when they come within a hair of each other
    from scipy.spatial import cKDTree

    gap = TOUCH_GAP * float(np.linalg.norm(np.ptp(verts, axis=0)))
    tri = np.asarray(tm.triangles, dtype=np.float64)
    pts, spacing = [], []
    for p in range(parts.n_parts):
        f = parts.faces(p)
        pts.append(np.concatenate([verts[np.unique(faces[f].reshape(-1))], surface_points(tri, f, area, TOUCH_SAMPLES)]))
        spacing.append(float(np.sqrt(area[f].sum() / TOUCH_SAMPLES)))
    trees = [cKDTree(p) for p in pts]
    for a in range(parts.n_parts):
        for b in range(a + 1, parts.n_parts):
            if b in out[a].neighbours:
                continue
            d, _ = trees[b].query(pts[a], k=1, distance_upper_bound=gap + max(spacing[a], spacing[b]))
            if np.isfinite(d).any():
                out[a].neighbours[b] = 0.0
                out[b].neighbours[a] = 0.0
    return out


# ------------------------------------------------------------------------------------------------- rules
def _tool_names(shapes: list[PartShape], axis: np.ndarray, span: float) -> dict[int, str] | None:
    """Names for a lying, elongated object, or None when no part is a handle-like bar along ``axis``."""
    bars = [s for s in shapes if s.area_frac >= 0.08 and s.elongation >= BAR_ELONGATION
            and abs(float(np.dot(s.axes[0], axis))) > 0.8 and s.extents[0] >= 0.25 * span]
    if not bars:
        return None
    # a solid bar (its thickness near its depth) before a shell (a spoon's bowl: thin for its depth), then the thickest
    handle = max(bars, key=lambda s: (s.sdf >= SOLID_DEPTH * s.extents[2], s.sdf, s.area_frac))
    rest = [s for s in shapes if s.index != handle.index]
    names = {handle.index: "handle"}
    if not rest:
        return names
    frac = sum(s.area_frac for s in rest)
    ext = np.max([s.extents for s in rest], axis=0)
    sdf = float(np.average([s.sdf for s in rest], weights=[s.area_frac for s in rest]))
    lead = max(rest, key=lambda s: s.area_frac)
    along = abs(float(np.dot(lead.axes[0], axis))) > 0.8
    thin = sdf <= 0.25 * ext[1]  # a shell or plate: thin for its own width
    long = ext[0] / max(ext[1], 1e-12) >= 2.0
    if frac >= BODY_OVER_HANDLE * handle.area_frac:
        name = "body"  # a handle sticking out of something much larger (a pan)
    elif thin and long and along:
        name = "blade"  # a plate (a rod is never thin for its own width)
    elif thin and not long:
        name = "bowl"
    elif sdf <= 0.6 * handle.sdf and along and long:
        name = "shaft"
    else:
        name = "head"
    for s in rest:
        names[s.index] = name
    return names


def _horizontal_offset(a: np.ndarray, b: np.ndarray, up: np.ndarray) -> float:
    d = a - b
    return float(np.linalg.norm(d - np.dot(d, up) * up))


def _top_chain(body: PartShape, others: list[PartShape], up: np.ndarray) -> list[PartShape]:
    """The parts stacked on top of the body, bottom to top: each touches the one below, starts near its top,
    rises above it and stays over the body's footprint."""
    by_index = {s.index: s for s in others}
    chain, cur = [], body
    while True:
        rise = float(np.dot(cur.centroid, up))
        cands = [by_index[q] for q in cur.neighbours if q in by_index and by_index[q] not in chain
                 and by_index[q].low >= cur.high - 0.25 * (cur.high - cur.low)
                 and float(np.dot(by_index[q].centroid, up)) > rise
                 and _horizontal_offset(by_index[q].centroid, body.centroid, up) <= 0.5 * body.width]
        if not cands:
            return chain
        cur = max(cands, key=lambda s: s.area_frac)
        chain.append(cur)


def _is_stem(bar: PartShape, body: PartShape, shapes: list[PartShape], up: np.ndarray) -> bool:
    """A slender vertical bar under the middle of the body standing on a flat foot about as wide as the body (a
    glass's stem), not a grip under a housing."""
    if abs(float(np.dot(bar.axes[0], up))) < 0.8 or bar.high > body.low + 0.3 * body.height \
            or _horizontal_offset(bar.centroid, body.centroid, up) > 0.15 * body.width:
        return False
    feet = [shapes[q] for q in bar.neighbours if q != body.index]
    return any(f.height <= 0.25 * f.width and f.width >= 0.6 * body.width and bar.width <= 0.3 * f.width
               and f.high <= bar.low + 0.3 * bar.height for f in feet)


def _body_names(shapes: list[PartShape], up: np.ndarray) -> dict[int, str]:
    body = max(shapes, key=lambda s: s.area_frac)
    names = {body.index: "body"}
    others = [s for s in shapes if s.index != body.index]
    loops = [s for s in others if s.loops.get(body.index, 0) >= 2 and s.area_frac >= HANDLE_MIN_FRAC]
    handle = max(loops, key=lambda s: (s.loops.get(body.index, 0) >= 2, s.area_frac)) if loops else None
    chain = [s for s in _top_chain(body, others, up) if s is not handle]
    if handle is None:
        bars = [s for s in others if s not in chain and s.elongation >= BAR_ELONGATION and body.index in s.neighbours
                and s.area_frac >= HANDLE_MIN_FRAC]
        handle = max(bars, key=lambda s: s.area_frac) if bars else None
    if handle is not None:
        names[handle.index] = "stem" if _is_stem(handle, body, shapes, up) else "handle"
    if chain:
        top = chain[-1]
        if len(chain) == 1:  # alone on top: wide and flat a lid, narrow and short a cap, else a neck (or sprayer)
            if top.width >= 0.7 * body.width:
                names[top.index] = "neck" if top.height >= 0.6 * top.width else "lid"
            else:
                names[top.index] = "neck" if top.height >= 1.2 * top.width else "cap"
        elif top.width <= 1.6 * chain[-2].width:
            # the cap, and below it each part wider than the one above but narrower than the body (a cap tapering
            # up); what lies between cap and body is the neck, unless as wide as the body (a shoulder)
            k = len(chain) - 1
            while k > 0 and CAP_TAPER * chain[k].width <= chain[k - 1].width < SHOULDER_WIDTH * body.width:
                k -= 1
            cap = "lid" if max(s.width for s in chain[k:]) >= 0.7 * body.width else "cap"
            for i, s in enumerate(chain):
                names[s.index] = cap if i >= k else "body" if s.width >= SHOULDER_WIDTH * body.width else "neck"
        else:  # a head much wider than the neck it stands on (a sprayer): one neck assembly
            for s in chain:
                names[s.index] = "neck"
    # triggers: small parts hanging off the handle or the neck (beside or below it, not stacked on it)
    hosts = {s.index: s for s in chain if names[s.index] == "neck"}
    if handle is not None and names[handle.index] == "handle":
        hosts[handle.index] = handle
    for s in others:
        if s.index in names or s.area_frac > TRIGGER_MAX_FRAC:
            continue
        if any(q in hosts and float(np.dot(s.centroid, up)) < hosts[q].high for q in s.neighbours):
            names[s.index] = "trigger"
    # a head: a part beyond one end of an elongated body, wider than the body across its length (a flashlight's)
    if body.elongation >= HEAD_BODY_ELONGATION:
        for s in others:
            along = abs(float(np.dot(s.centroid - body.centroid, body.axes[0])))
            if s.index not in names and body.index in s.neighbours and along >= 0.5 * body.extents[0] \
                    and s.extents[1] >= HEAD_WIDTH * body.extents[1]:
                names[s.index] = "head"
    for s in shapes:
        names.setdefault(s.index, "body")
    return names


def name_parts(tm, parts, up=(0.0, 0.0, 1.0)) -> tuple[list[str], list[PartShape]]:
    """(name of each part, the descriptors the rules read) for a :class:`~ifg_warp.objects.MeshParts` of ``tm``."""
    up = np.asarray(up, dtype=np.float64) / np.linalg.norm(up)
    shapes = describe_parts(tm, parts, up)
    v = np.asarray(tm.vertices, dtype=np.float64)
    h = v @ up
    _, axes, ext = principal_frame(v - np.outer(h, up))  # the footprint: longest horizontal direction first
    names = None
    if float(np.ptp(h)) <= TOOL_HEIGHT * ext[0] and ext[0] >= TOOL_ELONGATION * ext[1]:
        names = _tool_names(shapes, axes[0], float(ext[0]))
    if names is None:
        names = _body_names(shapes, up)
    return [names[s.index] for s in shapes], shapes
