"""Convex pieces from clusters of points (bisecting k-means), bounded in time: the decomposition of shells and the
fallback of :func:`ifg_warp.objects.convex_decomposition` when CoACD fails or runs out of time.

* :func:`shell_pieces`: the wall of a shell (``shell_thickness`` around an open or zero-volume surface) as convex
  slabs: the faces are split into patches of similar position and orientation, and each piece is the convex hull
  of its faces moved by +-half the thickness along their normals, so every face's slab lies in a piece.
* :func:`solid_cell_pieces`: a solid as the convex hulls of cells of its points (the mesh vertices and a grid of
  points inside it, inside meaning a winding number above 1/2): coarser than CoACD (a concavity narrower than a
  cell may be bridged) but bounded in time.

Both start from one cluster and split (2-means) the cluster whose hull overfills it most until every hull is
within a tolerance of what it stands for or there are ``max_pieces`` pieces. Every piece is a convex hull with
positive volume; flat or degenerate point sets never reach Qhull's error path (:func:`hull_piece`).
"""

from __future__ import annotations

import numpy as np
import trimesh

from .shells import wall_points

MAX_FIT_POINTS = 20_000
"""Points a 2-means split is fitted on (a random subset of larger clusters; every point is then assigned)."""


def hull_piece(points: np.ndarray, min_volume: float = 1e-12) -> trimesh.Trimesh | None:
    """Convex hull of ``points`` (n, 3) [m] as a float64 mesh, or None when it has no volume above
    ``min_volume`` [m^3] (fewer than 4 points, coplanar or collinear points)."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(pts) < 4:
        return None
    from scipy.spatial import ConvexHull, QhullError

    try:
        ch = ConvexHull(pts)
    except (QhullError, ValueError):
        return None
    if not ch.volume > min_volume:
        return None
    hull = trimesh.convex.convex_hull(pts[ch.vertices])
    if not hull.volume > min_volume:
        return None
    return trimesh.Trimesh(np.asarray(hull.vertices, np.float64), np.asarray(hull.faces, np.int64), process=False)


def _split(features: np.ndarray, rng: np.random.Generator) -> np.ndarray | None:
    """Boolean mask of one half of a 2-means split of ``features``, or None when it does not split."""
    from scipy.cluster.vq import kmeans2, vq

    fit = features
    if len(features) > MAX_FIT_POINTS:
        fit = features[rng.choice(len(features), MAX_FIT_POINTS, replace=False)]
    scale = float(np.abs(fit - fit.mean(0)).max())
    if not scale > 0:
        return None
    centroids, _ = kmeans2(fit / scale, 2, minit="++", seed=rng)
    label, _ = vq(features / scale, centroids)
    half = label == 0
    if half.all() or not half.any():
        return None
    return half


def _bisect(n_items: int, features: np.ndarray, piece_of, excess, max_pieces: int, tol: float, seed: int):
    """Split clusters of items until every piece's ``excess`` is within ``tol`` or there are ``max_pieces``.

    ``piece_of(idx)`` -> convex piece (or None) of the items ``idx``; ``excess(idx, piece)`` -> how much the piece
    overfills what the items stand for (relative; inf for a missing piece)."""
    rng = np.random.default_rng(seed)
    clusters = [np.arange(n_items)]
    pieces = [piece_of(clusters[0])]
    errs = [excess(clusters[0], pieces[0])]
    stuck: set[int] = set()
    while len(clusters) < max_pieces:
        order = [i for i in np.argsort(errs)[::-1] if i not in stuck and errs[i] > tol and len(clusters[i]) > 1]
        if not order:
            break
        i = int(order[0])
        half = _split(features[clusters[i]], rng)
        if half is None:
            stuck.add(i)
            continue
        a, b = clusters[i][half], clusters[i][~half]
        pa, pb = piece_of(a), piece_of(b)
        clusters[i], pieces[i], errs[i] = a, pa, excess(a, pa)
        clusters.append(b)
        pieces.append(pb)
        errs.append(excess(b, pb))
    return [p for p in pieces if p is not None]


def shell_pieces(mesh: trimesh.Trimesh, shell_thickness: float, max_pieces: int = 32, tol: float = 0.5,
                 seed: int = 0) -> list[trimesh.Trimesh]:
    """Convex pieces of the wall of ``shell_thickness`` [m] around the surface of ``mesh`` (metres).

    Faces are clustered by centroid and by orientation (the sign-free ``n n^T`` of their normal, so a soup's
    flipped faces join their neighbours); a cluster is split while its hull's volume exceeds the volume of its
    faces' slabs (area x thickness) by more than ``tol`` (relative), up to ``max_pieces`` pieces. A flat sheet is
    one piece; a bowl of 6 cm radius at 3 mm takes a few dozen.
    """
    t = float(shell_thickness)
    if not (np.isfinite(t) and t > 0):
        raise ValueError(f"shell_thickness must be a positive thickness [m], got {shell_thickness!r}")
    if int(max_pieces) < 1:
        raise ValueError(f"max_pieces must be >= 1, got {max_pieces}")
    area = np.asarray(mesh.area_faces, dtype=np.float64)
    nrm = np.asarray(mesh.face_normals, dtype=np.float64)
    size = float(np.linalg.norm(mesh.extents)) or 1.0
    outer = np.stack([nrm[:, 0] ** 2, nrm[:, 1] ** 2, nrm[:, 2] ** 2, np.sqrt(2) * nrm[:, 0] * nrm[:, 1],
                      np.sqrt(2) * nrm[:, 0] * nrm[:, 2], np.sqrt(2) * nrm[:, 1] * nrm[:, 2]], axis=1)
    features = np.concatenate([np.asarray(mesh.triangles_center) / size, 0.5 * outer], axis=1)

    def piece_of(idx):
        return hull_piece(wall_points(mesh, t, idx))

    def excess(idx, piece):
        if piece is None:
            return np.inf
        return piece.volume / max(float(area[idx].sum()) * t, 1e-18) - 1.0

    pieces = _bisect(len(mesh.faces), features, piece_of, excess, int(max_pieces), float(tol), seed)
    if not pieces:  # degenerate input (no face with area): one hull of every slab corner
        whole = hull_piece(wall_points(mesh, t))
        pieces = [] if whole is None else [whole]
    return pieces


class _WindingQuery:
    """Signed distance [m] to a mesh, signed by its generalised winding number (positive outside; also for open or
    self-intersecting meshes), on ``device`` (None: ``$IFG_WARP_DEVICE``, else the CPU)."""

    def __init__(self, mesh: trimesh.Trimesh, device=None):
        import warp as wp

        from ..runtime import init_warp, resolve_device

        init_warp()
        self.wp, self.dev = wp, resolve_device(device)
        self.mesh = wp.Mesh(points=wp.array(np.asarray(mesh.vertices, np.float32), dtype=wp.vec3, device=self.dev),
                            indices=wp.array(np.asarray(mesh.faces, np.int32).reshape(-1), dtype=wp.int32,
                                             device=self.dev),
                            support_winding_number=True)

    def __call__(self, points: np.ndarray, max_dist: float = 1.0e3) -> np.ndarray:
        from ..kernels import sdf as ksdf

        wp, dev = self.wp, self.dev
        n = len(points)
        if n == 0:
            return np.zeros(0, np.float32)
        p = wp.array(np.asarray(points, np.float32), dtype=wp.vec3, device=dev)
        d = wp.empty(n, dtype=wp.float32, device=dev)
        c, nr, g = (wp.empty(n, dtype=wp.vec3, device=dev) for _ in range(3))
        f = wp.empty(n, dtype=wp.int32, device=dev)
        ksdf.launch_mesh_sdf(self.mesh.id, p, float(max_dist), True, 0.0, d, c, nr, g, f, device=dev)
        return d.numpy()


def _grid_nodes(mesh: trimesh.Trimesh, n_grid: int) -> tuple[np.ndarray, float]:
    lo, hi = np.asarray(mesh.bounds, dtype=np.float64)
    h = max(float((hi - lo).max()) / n_grid, 1e-6)
    axes = [np.arange(lo[i] + 0.5 * h, hi[i], h) if hi[i] - lo[i] > h else np.array([0.5 * (lo[i] + hi[i])])
            for i in range(3)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3), h


def inside_points(mesh: trimesh.Trimesh, n_grid: int = 32) -> np.ndarray:
    """Nodes of a regular grid over the bounding box (about ``n_grid`` along the longest side) whose generalised
    winding number is above 1/2 (inside, also for open or self-intersecting meshes) [m]."""
    nodes, _ = _grid_nodes(mesh, n_grid)
    return nodes[_WindingQuery(mesh)(nodes) < 0.0]


def hull_overhang(piece: trimesh.Trimesh, query, n_samples: int = 256, seed: int = 0) -> float:
    """How far a convex piece reaches outside the object [m]: the largest outside distance (``query``: signed
    distance, positive outside) over its face centroids and ``n_samples`` area-weighted points of its surface."""
    tri = np.asarray(piece.triangles, dtype=np.float64)
    area = np.asarray(piece.area_faces, dtype=np.float64)
    rng = np.random.default_rng(seed)
    f = rng.choice(len(tri), n_samples, p=area / area.sum())
    u, v = rng.random((2, n_samples))
    flip = u + v > 1.0
    u[flip], v[flip] = 1.0 - u[flip], 1.0 - v[flip]
    pts = tri[f, 0] + u[:, None] * (tri[f, 1] - tri[f, 0]) + v[:, None] * (tri[f, 2] - tri[f, 0])
    pts = np.concatenate([tri.mean(1), pts])
    return float(max(query(pts).max(), 0.0))


def solid_cell_pieces(mesh: trimesh.Trimesh, max_pieces: int = 32, tol: float = 0.3, seed: int = 0,
                      n_grid: int = 32, max_overhang: float | None = None) -> list[trimesh.Trimesh]:
    """Convex pieces of a solid: hulls of clusters of its vertices and inside grid points (:func:`inside_points`),
    a cluster split while its hull's volume exceeds its points' share of the solid (grid cells) by more than
    ``tol`` (relative), or while its hull reaches more than ``max_overhang`` [m] outside the mesh
    (:func:`hull_overhang`; default: one grid cell), up to ``max_pieces`` pieces. The overhang bound keeps a small
    concave feature of a nearly convex solid (a bottle's neck above its shoulder) out of one large hull."""
    if int(max_pieces) < 1:
        raise ValueError(f"max_pieces must be >= 1, got {max_pieces}")
    query = _WindingQuery(mesh)
    nodes, h = _grid_nodes(mesh, n_grid)
    inner = nodes[query(nodes) < 0.0]
    gap = h if max_overhang is None else float(max_overhang)
    verts = np.asarray(mesh.vertices, dtype=np.float64)
    pts = np.concatenate([inner, verts])
    lo, hi = np.asarray(mesh.bounds, dtype=np.float64)
    cell = h ** 3
    is_inner = np.zeros(len(pts), bool)
    is_inner[: len(inner)] = True
    size = float(np.linalg.norm(hi - lo)) or 1.0

    def piece_of(idx):
        return hull_piece(pts[idx])

    def excess(idx, piece):
        if piece is None:
            return np.inf
        n_in = int(is_inner[idx].sum())
        over = float(tol) * hull_overhang(piece, query, seed=seed) / gap if gap > 0 else 0.0
        if n_in == 0:  # a surface patch alone: as a shell of one grid cell
            return over
        return max(piece.volume / (n_in * cell) - 1.0, over)

    pieces = _bisect(len(pts), pts / size, piece_of, excess, int(max_pieces), float(tol), seed)
    if not pieces:
        whole = hull_piece(verts)
        pieces = [] if whole is None else [whole]
    return pieces


__all__ = ["hull_piece", "hull_overhang", "shell_pieces", "solid_cell_pieces", "inside_points", "MAX_FIT_POINTS"]
