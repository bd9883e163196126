"""Mesh repairs of :func:`ifg_warp.objects.load_object`: small-hole filling, edge counts, face labels kept in step
with the faces, and the merge / degenerate / duplicate clean-up."""

from __future__ import annotations

import numpy as np
import trimesh

from .mesh import MeshReport

MAX_FILL_HOLE_EDGES = 8
"""``repair=True`` closes boundary loops of at most this many edges ("small holes") with triangle fans."""
MERGE_TOLERANCE = 1e-5
"""``repair=True`` merges vertices closer than this share of the bounding-box diagonal when the mesh is open after the
exact merge (1 um on a 10 cm object): triangle soups whose copies of a vertex differ by float noise (STL exports,
scans in millimetres). Kept only when it closes boundary edges."""


def merge_close_vertices(mesh: trimesh.Trimesh, tol: float) -> int:
    """Merge the vertices of ``mesh`` that lie within ``tol`` [m] of each other (chains included) into one (the
    lowest index of each group keeps its position); returns the number of vertices merged away (now unreferenced;
    faces that collapse become degenerate)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    v = np.asarray(mesh.vertices, dtype=np.float64)
    pairs = cKDTree(v).query_pairs(float(tol), output_type="ndarray")
    if len(pairs) == 0:
        return 0
    n = len(v)
    g = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, comp = connected_components(g, directed=False)
    rep = np.full(comp.max() + 1, n, dtype=np.int64)
    np.minimum.at(rep, comp, np.arange(n))
    new = rep[comp]
    moved = int((new != np.arange(n)).sum())
    if moved:
        mesh.faces = new[np.asarray(mesh.faces)]
    return moved


def drop_refilled_faces(mesh: trimesh.Trimesh, n_before: int) -> int:
    """Remove the faces appended after index ``n_before`` (by hole filling) that repeat a face's vertex set: an
    isolated triangle or a flat pair is not a hole, and closing it onto its own back side makes a zero-volume
    double layer. Returns the number removed."""
    faces = np.asarray(mesh.faces)
    if len(faces) <= n_before:
        return 0
    key = np.sort(faces, axis=1)
    _, first = np.unique(key, axis=0, return_index=True)
    keep = np.zeros(len(faces), bool)
    keep[first] = True
    keep[:n_before] = True
    n_drop = int((~keep).sum())
    if n_drop:
        mesh.faces = faces[keep]
    return n_drop


def fan_fill_small_holes(mesh: trimesh.Trimesh, max_edges: int | None = None) -> int:
    """Close simple boundary loops of at most ``max_edges`` edges with a triangle fan; returns faces added.

    Loops through a vertex with several outgoing boundary edges (pinch points) are left open.
    The fan's winding is opposite to the loop's boundary edges, i.e. consistent with the neighbours.
    """
    max_edges = MAX_FILL_HOLE_EDGES if max_edges is None else max_edges
    if len(mesh.faces) == 0:
        return 0
    edges = mesh.edges  # directed, 3 per face
    _, inv, counts = np.unique(mesh.edges_sorted, axis=0, return_inverse=True, return_counts=True)
    boundary = edges[counts[inv.reshape(-1)] == 1]
    if len(boundary) == 0:
        return 0
    succ: dict[int, int] = {}
    pinched: set[int] = set()
    for a, b in boundary:
        a, b = int(a), int(b)
        if a in succ:
            pinched.add(a)
        succ[a] = b
    new_faces = []
    seen: set[int] = set()
    for start in list(succ):
        if start in seen:
            continue
        loop = [start]
        ok = start not in pinched
        v = succ[start]
        while v != start and len(loop) <= max_edges:
            if v in pinched or v not in succ or v in loop:
                ok = False
                break
            loop.append(v)
            v = succ[v]
        seen.update(loop)
        if not ok or v != start or len(loop) < 3 or len(loop) > max_edges:
            continue
        for i in range(1, len(loop) - 1):
            new_faces.append([loop[0], loop[i + 1], loop[i]])
    if new_faces:
        mesh.faces = np.vstack([mesh.faces, np.asarray(new_faces, dtype=np.int64)])
    return len(new_faces)


def decimate(mesh: trimesh.Trimesh, n_faces: int) -> trimesh.Trimesh:
    """A copy of ``mesh`` decimated to about ``n_faces`` faces with quadric error metrics (fast-simplification),
    float64 vertices; raises ``ImportError`` without the package."""
    # fast-simplification stops early on float64 vertices (0.2.0): decimate a float32 copy
    m32 = trimesh.Trimesh(vertices=np.asarray(mesh.vertices, dtype=np.float32), faces=mesh.faces, process=False)
    out = m32.simplify_quadric_decimation(face_count=int(n_faces))
    return trimesh.Trimesh(vertices=np.asarray(out.vertices, dtype=np.float64), faces=np.asarray(out.faces, np.int64),
                           process=False)


def edge_counts(mesh: trimesh.Trimesh) -> np.ndarray:
    if len(mesh.faces) == 0:
        return np.zeros(0, dtype=np.int64)
    _, counts = np.unique(mesh.edges_sorted, axis=0, return_counts=True)
    return counts


class FaceLabels:
    """Face labels kept in step with the mesh's faces."""

    def __init__(self, labels: np.ndarray | None):
        self.a = labels

    def keep(self, mask: np.ndarray) -> None:
        if self.a is not None:
            self.a = self.a[mask]

    def extend(self, mesh: trimesh.Trimesh) -> None:
        """Faces appended at the end of ``mesh.faces`` take the label of an adjacent labelled face."""
        if self.a is None or len(self.a) == len(mesh.faces):
            return
        lab = np.concatenate([self.a, np.full(len(mesh.faces) - len(self.a), -2, dtype=np.int64)])
        adj = np.asarray(mesh.face_adjacency)
        for _ in range(len(mesh.faces)):
            todo = lab == -2
            if not todo.any() or len(adj) == 0:
                break
            a, b = adj[:, 0], adj[:, 1]
            m1 = todo[a] & ~todo[b]
            m2 = todo[b] & ~todo[a]
            if not (m1.any() or m2.any()):
                break
            lab[a[m1]] = lab[b[m1]]
            lab[b[m2]] = lab[a[m2]]
        lab[lab == -2] = -1
        self.a = lab


def cleanup(mesh: trimesh.Trimesh, labels: FaceLabels, repair: bool, report: MeshReport, problems: list[str], stage: str = ""):
    """Merge duplicate vertices, drop degenerate/duplicate faces (repair) or list them as problems."""
    sfx = f" {stage}" if stage else ""
    nv = len(mesh.vertices)
    mesh.merge_vertices(merge_tex=True, merge_norm=True)
    if len(mesh.vertices) < nv:
        report.repairs.append(f"merged {nv - len(mesh.vertices)} duplicate vertices{sfx}")
    if repair:
        open_edges = int((edge_counts(mesh) == 1).sum())
        if open_edges:
            tol = MERGE_TOLERANCE * float(np.linalg.norm(mesh.extents))
            before = mesh.faces.copy()
            moved = merge_close_vertices(mesh, tol)
            closed = open_edges - int((edge_counts(mesh) == 1).sum()) if moved else 0
            if closed > 0:
                report.issues.append(f"{open_edges} boundary edges between vertices that differ by float noise{sfx}")
                report.repairs.append(f"merged {moved} vertices within {tol:.3g} m (closing {closed} boundary edges){sfx}")
            elif moved:
                mesh.faces = before  # no seam closed: leave the mesh as it was

    nondeg = mesh.nondegenerate_faces()
    n_deg = int((~nondeg).sum())
    if n_deg:
        msg = f"{n_deg} degenerate (zero-area) faces{sfx}"
        report.issues.append(msg)
        if repair:
            mesh.update_faces(nondeg)
            labels.keep(nondeg)
            report.repairs.append(f"dropped {n_deg} degenerate faces{sfx}")
        else:
            problems.append(msg + " (repair=True drops them)")

    uniq = np.zeros(len(mesh.faces), dtype=bool)
    uniq[mesh.unique_faces()] = True
    n_dup = int((~uniq).sum())
    if n_dup:
        msg = f"{n_dup} duplicate faces{sfx}"
        report.issues.append(msg)
        if repair:
            mesh.update_faces(uniq)
            labels.keep(uniq)
            report.repairs.append(f"dropped {n_dup} duplicate faces{sfx}")
        else:
            problems.append(msg + " (repair=True drops them)")

    if repair:
        nv = len(mesh.vertices)
        mesh.remove_unreferenced_vertices()
        if len(mesh.vertices) < nv:
            report.repairs.append(f"removed {nv - len(mesh.vertices)} unreferenced vertices{sfx}")
