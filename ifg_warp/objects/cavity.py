"""Enclosed cavities of closed meshes: the lining of space a hand cannot reach.

A hollow container printed or modelled with its walls (a teapot with 2 mm walls) is
a closed surface whose inside is the wall alone: the space within it is outside the solid, so a finger pushed
through the thin wall by the optimiser lands in space that the penetration energy calls free, where a real hand
can never be and where the simulator's convex pieces (which fill the cavity) collide with it. A **cavity** is free
space that a probe ball of radius ``probe`` (under a finger's half-width) cannot reach from outside, yet that holds a
ball of twice that radius (room for a finger: a narrow crevice of the outer surface does not count). The faces that
face such space (their outward normal points into it) are its **lining**; ``load_object`` drops them, so the
cavity becomes part of the solid (the mesh is then open where the lining met the outer wall, and signed distance
uses the winding number, which is about 1 in the cavity).

The test runs on a voxel grid of at most ``max_cells`` cells along the longest side (the surface rasterised,
free space reached by the probe's centre from the grid's padded border, then swept by the probe), with SciPy's
Euclidean distance transform.
"""

from __future__ import annotations

import numpy as np
import trimesh

from .mesh import geometry_sha256

#: probe radius [m]: well under a finger's half-width, so openings no finger passes (a spout's tip, a vent) keep a
#: cavity closed and every opening a fingertip enters opens it
CAVITY_PROBE_RADIUS = 0.004
#: longest side of the voxel grid [cells]
CAVITY_MAX_CELLS = 160


_CACHE: dict[bytes, np.ndarray] = {}  # SHA-256 of the mesh's geometry -> its lining
_CACHE_SIZE = 64


def cached_cavity_lining(mesh: trimesh.Trimesh) -> np.ndarray:
    """:func:`cavity_lining` at the defaults, remembered per mesh (vertices and faces) for this process: loading
    the same object again costs nothing."""
    key = geometry_sha256(mesh).digest()
    if key not in _CACHE:
        if len(_CACHE) >= _CACHE_SIZE:
            _CACHE.pop(next(iter(_CACHE)))
        _CACHE[key] = cavity_lining(mesh)
    return _CACHE[key].copy()


def cavity_lining(mesh: trimesh.Trimesh, probe: float = CAVITY_PROBE_RADIUS,
                  max_cells: int = CAVITY_MAX_CELLS) -> np.ndarray:
    """(F,) bool: the faces of the closed, outward-wound ``mesh`` [m] that line an enclosed cavity (module
    docstring); all False for a mesh without one. ``probe`` [m]: the probe ball's radius."""
    from scipy import ndimage

    nf = len(mesh.faces)
    ext = np.asarray(mesh.extents, np.float64)
    if nf == 0 or not np.all(ext > 0):
        return np.zeros(nf, bool)
    pitch = max(float(ext.max()) / int(max_cells), probe / 3.0)
    if float(ext.min()) < 4.0 * probe:  # no room for a cavity that holds a ball of 2 * probe inside the walls
        return np.zeros(nf, bool)
    pad = int(np.ceil(probe / pitch)) + 2
    origin = np.asarray(mesh.bounds[0], np.float64) - pad * pitch
    shape = tuple(int(np.ceil(e / pitch)) + 2 * pad + 1 for e in ext)

    # rasterise the surface: points on every face no further apart than half a cell
    pts = _surface_points(mesh, 0.5 * pitch)
    occ = np.zeros(shape, bool)
    ijk = np.clip(np.floor((pts - origin) / pitch).astype(np.int64), 0, np.array(shape) - 1)
    occ[ijk[:, 0], ijk[:, 1], ijk[:, 2]] = True

    free = ~occ
    clear = ndimage.distance_transform_edt(free) * pitch  # distance to the surface [m]
    centres = free & (clear > probe)  # where the probe's centre fits
    lab, _ = ndimage.label(centres)
    border = np.unique(np.concatenate([lab[0].ravel(), lab[-1].ravel(), lab[:, 0].ravel(), lab[:, -1].ravel(),
                                       lab[:, :, 0].ravel(), lab[:, :, -1].ravel()]))
    outside = np.isin(lab, border[border > 0])
    swept = ndimage.distance_transform_edt(~outside) * pitch <= probe + pitch  # the probe's reach
    unreached = free & ~swept
    lab2, n2 = ndimage.label(unreached)
    if n2 == 0:
        return np.zeros(nf, bool)
    index = np.arange(1, n2 + 1)
    roomy = np.asarray(ndimage.maximum(clear, lab2, index=index)) >= 2.0 * probe
    if not roomy.any():
        return np.zeros(nf, bool)
    # the solid's own inside is unreached and roomy too: a component is a cavity when its deepest cell is outside
    deepest = np.asarray(ndimage.maximum_position(clear, lab2, index=index[roomy]), np.float64).reshape(-1, 3)
    roomy[roomy] = ~mesh.contains(origin + (deepest + 0.5) * pitch)
    cavity = np.concatenate([[False], roomy])[lab2]

    # a face lines the cavity when the point 1.5 cells out along its outward normal lies in it
    p = np.asarray(mesh.triangles_center, np.float64) + 1.5 * pitch * np.asarray(mesh.face_normals, np.float64)
    q = np.floor((p - origin) / pitch).astype(np.int64)
    inside = np.all((q >= 0) & (q < np.array(shape)), axis=1)
    out = np.zeros(nf, bool)
    out[inside] = cavity[q[inside, 0], q[inside, 1], q[inside, 2]]
    return out


#: most surface points rasterised; beyond it the grids coarsen (a gap in the rasterised surface can only join free
#: space to the outside: a cavity may then be missed, never one made up)
MAX_SURFACE_POINTS = 8_000_000


def _surface_points(mesh: trimesh.Trimesh, spacing: float) -> np.ndarray:
    """Points covering every face of ``mesh`` with gaps below ``spacing`` [m]: barycentric grids per face, the
    grid's resolution set by the face's longest edge (deterministic; coarser when over ``MAX_SURFACE_POINTS``)."""
    tri = np.asarray(mesh.triangles, np.float64)
    edge = np.max(np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2), axis=1)
    res = np.maximum(1, np.ceil(edge / spacing).astype(np.int64))
    total = float(((res + 1) * (res + 2) // 2).sum())
    if total > MAX_SURFACE_POINTS:
        res = np.maximum(1, np.floor(res * np.sqrt(MAX_SURFACE_POINTS / total)).astype(np.int64))
    out = [tri.reshape(-1, 3)]
    for r in np.unique(res):
        sel = tri[res == r]
        i, j = np.meshgrid(np.arange(r + 1), np.arange(r + 1), indexing="ij")
        keep = i + j <= r
        a, b = i[keep] / r, j[keep] / r
        w = np.stack([1.0 - a - b, a, b], 1)  # (K, 3) barycentric weights
        out.append(np.einsum("kc,fcd->fkd", w, sel).reshape(-1, 3))
    return np.concatenate(out)
