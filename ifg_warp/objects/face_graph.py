"""The edge graph of a triangle mesh's faces: shared edge lengths, concave dihedral angles, crease edges by
hysteresis, connected components, geodesic distances over face centroids and morphological opening of face sets
(what :func:`ifg_warp.objects.segment_parts` cuts and grows parts with)."""

from __future__ import annotations

import numpy as np
import trimesh


class FaceGraph:
    """Edge-adjacent face pairs of a mesh with their shared edge length [m] and concave dihedral angle [deg]."""

    def __init__(self, tm: trimesh.Trimesh):
        self.n_faces = len(tm.faces)
        self.pairs = np.asarray(tm.face_adjacency, dtype=np.int64).reshape(-1, 2)
        edges = np.asarray(tm.face_adjacency_edges, dtype=np.int64).reshape(-1, 2)
        v = np.asarray(tm.vertices, dtype=np.float64)
        self.length = np.linalg.norm(v[edges[:, 0]] - v[edges[:, 1]], axis=1) if len(edges) else np.zeros(0)
        angle = np.degrees(np.asarray(tm.face_adjacency_angles, dtype=np.float64))
        convex = np.asarray(tm.face_adjacency_convex, dtype=bool) if len(edges) else np.zeros(0, bool)
        self.concave = np.where(convex, 0.0, angle)
        self.edges = edges
        self.area = np.asarray(tm.area_faces, dtype=np.float64)
        self.centers = np.asarray(tm.triangles_center, dtype=np.float64)

    def creases(self, strong_deg: float, weak_deg: float) -> np.ndarray:
        """(E,) bool: the crease edges by hysteresis (as Canny's edge detector): every concave edge sharper than
        ``strong_deg``, and every one sharper than ``weak_deg`` on a chain of such edges (sharing vertices) that
        reaches one sharper than ``strong_deg``. A crease smoothed by a fillet on a fine mesh spreads its angle over
        several rows of edges; its sharpest edges find the rest of its loop."""
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import connected_components

        strong = self.concave > strong_deg
        weak = self.concave > min(weak_deg, strong_deg)
        if not strong.any() or weak.sum() == strong.sum():
            return strong
        e = np.nonzero(weak)[0]
        # weak edges joined through their shared vertices: a graph of vertices, one component per chain
        v = self.edges[e]
        nv = int(v.max()) + 1
        g = coo_matrix((np.ones(len(e)), (v[:, 0], v[:, 1])), shape=(nv, nv))
        _, cc = connected_components(g, directed=False)
        chain = cc[v[:, 0]]
        hit = np.zeros(cc.max() + 1, bool)
        hit[chain[strong[e]]] = True
        out = strong.copy()
        out[e[hit[chain]]] = True
        return out

    def components(self, keep_edge: np.ndarray, subset: np.ndarray | None = None) -> np.ndarray:
        """(F,) component index over the kept edges (faces outside ``subset`` get -1)."""
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import connected_components

        F = self.n_faces
        inside = np.ones(F, bool) if subset is None else subset
        e = keep_edge & inside[self.pairs[:, 0]] & inside[self.pairs[:, 1]]
        p = self.pairs[e]
        g = coo_matrix((np.ones(len(p)), (p[:, 0], p[:, 1])), shape=(F, F))
        _, cc = connected_components(g, directed=False)
        out = np.full(F, -1, dtype=np.int64)
        _, out[inside] = np.unique(cc[inside], return_inverse=True)
        return out

    def distances(self, sources: np.ndarray, within: np.ndarray, limit: float) -> np.ndarray:
        """(F,) geodesic distance [m] (over face centroids) from the ``sources`` faces, moving through ``within``
        faces only, up to ``limit`` (inf beyond)."""
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import dijkstra

        F = self.n_faces
        if not sources.any():
            return np.full(F, np.inf)
        e = within[self.pairs[:, 0]] & within[self.pairs[:, 1]]
        p = self.pairs[e]
        d = np.linalg.norm(self.centers[p[:, 0]] - self.centers[p[:, 1]], axis=1) + 1e-12
        g = coo_matrix((d, (p[:, 0], p[:, 1])), shape=(F, F)).tocsr()
        return dijkstra(g, directed=False, indices=np.nonzero(sources)[0], limit=limit, min_only=True)

    def opened(self, sel: np.ndarray, other: np.ndarray, radius: float, min_area: float = 0.0,
               max_pieces: int = 4) -> list[np.ndarray]:
        """The connected pieces of the faces ``sel`` after a morphological opening of radius ``radius`` [m] against
        ``other`` (faces nearer than ``radius`` to ``other`` are dropped, each remaining component of at least
        ``min_area`` [m^2] grown back by ``radius`` inside ``sel``): strips narrower than 2 ``radius`` vanish.
        At most ``max_pieces``, largest first; empty when nothing is left."""
        if not sel.any():
            return []
        F = self.n_faces
        e = (sel[self.pairs[:, 0]] & other[self.pairs[:, 1]]) | (other[self.pairs[:, 0]] & sel[self.pairs[:, 1]])
        border = np.zeros(F, bool)
        border[self.pairs[e].reshape(-1)] = True
        border &= sel
        core = sel & ~(self.distances(border, sel, radius) < radius)
        if not core.any():
            return []
        cc = self.components(np.ones(len(self.pairs), bool), subset=core)
        sizes = np.bincount(cc[core], weights=self.area[core])
        out = []
        for c in np.argsort(-sizes):
            if sizes[c] < min_area or len(out) >= max_pieces:
                break
            grown = sel & (self.distances(core & (cc == c), sel, radius) <= radius)
            gc = self.components(np.ones(len(self.pairs), bool), subset=grown)
            big = np.argmax(np.bincount(gc[grown], weights=self.area[grown]))
            out.append(np.nonzero(grown & (gc == big))[0])
        return out

    def boundary(self, labels: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """For every pair of distinct labels that touch: (pairs (M, 2) a < b, shared length, mean concave angle)."""
        la, lb = labels[self.pairs[:, 0]], labels[self.pairs[:, 1]]
        cross = la != lb
        a, b = np.minimum(la, lb)[cross], np.maximum(la, lb)[cross]
        ln, cc = self.length[cross], self.concave[cross]
        if a.size == 0:
            return np.zeros((0, 2), np.int64), np.zeros(0), np.zeros(0)
        keys, inv = np.unique(np.stack([a, b], axis=1), axis=0, return_inverse=True)
        inv = inv.reshape(-1)
        length = np.bincount(inv, weights=ln, minlength=len(keys))
        angle = np.bincount(inv, weights=ln * cc, minlength=len(keys)) / np.maximum(length, 1e-300)
        return keys, length, angle
