"""Shells: surfaces that enclose no volume of their own (an open bowl, a cup or a sheet modelled as a single
surface, a closed surface with no volume), and what :func:`ifg_warp.objects.load_object` makes of them.

A mesh is a **shell** when, after the repairs (small holes filled), either

* its holes are large: the area that would close its boundary loops (the vector area of each loop, the area of a
  flat loop) exceeds :data:`SHELL_HOLE_FRACTION` of its surface area. The generalised winding number of such a
  surface is near 1/2 in and around its openings (the cavity of a bowl, the inside of a tube), so it calls
  both sides of the wall "outside" away from it and cannot be trusted as an inside test; or
* it is closed but has no volume to speak of: its mean thickness ``2 V / A`` is below a tenth of the shell
  thickness (a sheet closed onto its own back side).

A shell stands for a wall of ``shell_thickness`` (default :data:`DEFAULT_SHELL_THICKNESS`) around the surface:
points within half the thickness of the surface, on either side, are inside
(``ObjectMesh.sign_mode == "shell"``), and the simulator collides the object as convex slabs of that wall
(:func:`ifg_warp.objects.shell_pieces`). A mesh with smaller holes stays a solid whose holes the winding number
bridges (``sign_mode="winding"``).
"""

from __future__ import annotations

import numpy as np
import trimesh

SHELL_HOLE_FRACTION = 0.05
"""Open meshes whose holes' area exceeds this share of the surface area are shells (the winding number's inside is
meaningless there)."""
DEFAULT_SHELL_THICKNESS = 0.003
"""Default wall thickness [m] of a shell (``load_object(shell_thickness=)``): a moulded cup or bowl wall."""


def boundary_loops(mesh: trimesh.Trimesh) -> list[np.ndarray]:
    """The mesh's boundary edges (edges of exactly one face) as loops of vertex indices, in order.

    A boundary component through a pinch vertex (more than two boundary edges meet there) is returned as the
    vertices of its edges in no particular order; :func:`hole_area` then bounds its area from its face-oriented
    edges instead.
    """
    if len(mesh.faces) == 0:
        return []
    edges = np.asarray(mesh.edges_sorted)
    _, inv, counts = np.unique(edges, axis=0, return_inverse=True, return_counts=True)
    directed = np.asarray(mesh.edges)[counts[inv.reshape(-1)] == 1]
    if len(directed) == 0:
        return []
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    n = len(mesh.vertices)
    g = coo_matrix((np.ones(len(directed)), (directed[:, 0], directed[:, 1])), shape=(n, n))
    _, comp = connected_components(g, directed=False)
    loops = []
    edge_comp = comp[directed[:, 0]]
    for c in np.unique(edge_comp):
        e = directed[edge_comp == c]
        verts, deg = np.unique(e.reshape(-1), return_counts=True)
        if np.all(deg == 2):  # a simple loop: walk it (undirected, so the faces' orientation does not matter)
            nbr: dict[int, list[int]] = {}
            for a, b in e:
                nbr.setdefault(int(a), []).append(int(b))
                nbr.setdefault(int(b), []).append(int(a))
            start = int(e[0, 0])
            loop, prev, v = [start], -1, start
            while True:
                a, b = nbr[v]
                nxt = b if a == prev else a
                if nxt == start:
                    break
                loop.append(nxt)
                prev, v = v, nxt
            loops.append(np.asarray(loop, dtype=np.int64))
        else:
            loops.append(e)  # (k, 2) directed edges of a pinched component
    return loops


def hole_area(mesh: trimesh.Trimesh) -> float:
    """Area [m^2] that would close the mesh's holes: the sum over boundary loops of the loop's vector area
    ``|1/2 sum p_i x p_(i+1)|`` (the area of a flat loop; the area of the largest projection of a curved one)."""
    v = np.asarray(mesh.vertices, dtype=np.float64)
    total = 0.0
    for loop in boundary_loops(mesh):
        if loop.ndim == 1:
            p = v[loop] - v[loop].mean(0)
            total += float(np.linalg.norm(0.5 * np.cross(p, np.roll(p, -1, axis=0)).sum(0)))
        else:  # pinched: the face-oriented edges still sum to the loop's vector area
            a, b = v[loop[:, 0]], v[loop[:, 1]]
            c = v[np.unique(loop)].mean(0)
            total += float(np.linalg.norm(0.5 * np.cross(a - c, b - c).sum(0)))
    return total


def shell_reason(mesh: trimesh.Trimesh, shell_thickness: float = DEFAULT_SHELL_THICKNESS) -> str | None:
    """Why ``mesh`` is a shell (see the module docstring), or None when it encloses a volume."""
    area = float(mesh.area)
    if not area > 0.0:
        return None
    counts = np.unique(np.asarray(mesh.edges_sorted), axis=0, return_counts=True)[1]
    if (counts == 1).any():
        frac = hole_area(mesh) / area
        if frac > SHELL_HOLE_FRACTION:
            return (f"open surface: its holes would take {frac:.0%} of its area (more than "
                    f"{SHELL_HOLE_FRACTION:.0%}), so the winding number has no inside")
        return None
    if (counts == 2).all():
        with np.errstate(invalid="ignore", divide="ignore"):  # trimesh divides by the volume for the centre of mass
            thick = 2.0 * abs(float(mesh.volume)) / area
        if thick < 0.1 * shell_thickness:
            return f"closed surface without volume (mean thickness {thick * 1e3:.3g} mm)"
    return None


def wall_points(mesh: trimesh.Trimesh, shell_thickness: float, faces=None) -> np.ndarray:
    """The corners of every face (or of ``faces``) moved by +-``shell_thickness`` / 2 along the face normal [m]:
    their convex hull holds the wall around those faces (each face's slab)."""
    f = np.arange(len(mesh.faces)) if faces is None else np.asarray(faces, dtype=np.int64)
    tri = np.asarray(mesh.triangles, dtype=np.float64)[f]  # (k, 3, 3)
    n = np.asarray(mesh.face_normals, dtype=np.float64)[f][:, None, :] * (0.5 * float(shell_thickness))
    return np.concatenate([tri + n, tri - n]).reshape(-1, 3)


__all__ = ["SHELL_HOLE_FRACTION", "DEFAULT_SHELL_THICKNESS", "boundary_loops", "hole_area", "shell_reason",
           "wall_points"]
