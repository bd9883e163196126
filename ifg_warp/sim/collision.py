"""Collision geometry of the simulated object: its convex pieces (MuJoCo collides meshes as their convex hulls),
from a convex decomposition when the mesh is concave, and from its wall when it is a shell."""

from __future__ import annotations

import numpy as np
import trimesh

from ..enums import Decompose
from ..objects.cells import hull_piece
from ..objects.decomposition import DEFAULT_MAX_FACES, DEFAULT_TIMEOUT, convex_decomposition, mesh_shell_thickness
from ..objects.mesh import as_trimesh
from ..objects.shells import wall_points


def is_convex_enough(tm: trimesh.Trimesh, tol: float = 0.02) -> bool:
    """True when the mesh volume is within ``tol`` (relative) of its convex hull's volume."""
    try:
        hv = float(tm.convex_hull.volume)
        v = float(abs(tm.volume)) if tm.is_watertight else 0.0
    except Exception:  # degenerate hull
        return False
    return hv > 0 and v > 0 and (hv - v) <= tol * hv


def object_pieces(mesh, *, scale: float = 1.0, decompose: Decompose | str = Decompose.AUTO, threshold: float = 0.05,
                  max_convex_hull: int = 16, cache_dir: str | None = None, timeout: float | None = DEFAULT_TIMEOUT,
                  max_faces: int | None = DEFAULT_MAX_FACES) -> list[trimesh.Trimesh]:
    """Convex collision pieces of the object (MuJoCo collides meshes as their convex hulls).

    ``decompose``: "auto" (convex decomposition when the mesh is not convex), "always", "never" (one hull).
    Decomposition: :func:`ifg_warp.objects.convex_decomposition` (CoACD in a child process stopped after
    ``timeout`` seconds, meshes over ``max_faces`` faces decimated first, cached by mesh hash; a grid-cell
    decomposition with a warning when CoACD fails). A shell (an ``ObjectMesh`` with ``sign_mode="shell"``, or a
    Trimesh that :func:`ifg_warp.objects.shell_reason` calls one) is its wall of ``shell_thickness``: convex slabs
    (:func:`ifg_warp.objects.shell_pieces`), or with "never" the hull of the whole wall.
    Returned pieces are convex hulls with positive volume, in the object frame, scaled by ``scale`` (a shell's wall
    keeps its thickness in metres).
    """
    decompose = Decompose.parse(decompose, "decompose")
    if not (np.isfinite(scale) and scale > 0):
        raise ValueError(f"object scale must be positive, got {scale}")
    tm = as_trimesh(mesh)
    shell = mesh_shell_thickness(mesh)
    if scale != 1.0:
        tm = trimesh.Trimesh(tm.vertices * scale, tm.faces, process=False)
    if shell > 0 and decompose == Decompose.NEVER:
        raw = [p for p in [hull_piece(wall_points(tm, shell))] if p is not None]
    elif shell > 0:
        raw = convex_decomposition(tm, max_convex_hull=max_convex_hull, shell_thickness=shell, seed=0)
    elif decompose == Decompose.NEVER or (decompose == Decompose.AUTO and is_convex_enough(tm)):
        raw = [tm]
    else:
        raw = convex_decomposition(tm, threshold=threshold, max_convex_hull=max_convex_hull, cache_dir=cache_dir,
                                   timeout=timeout, max_faces=max_faces, shell_thickness=0.0)
    pieces = []
    for p in raw:
        try:
            h = p.convex_hull
        except Exception:  # flat or degenerate: Qhull has no hull with volume for it
            continue
        if len(h.faces) >= 4 and h.volume > 1e-12:
            pieces.append(trimesh.Trimesh(np.asarray(h.vertices, np.float64), np.asarray(h.faces, np.int64), process=False))
    if not pieces:
        raise ValueError("object mesh yields no convex collision piece with positive volume (a flat or degenerate "
                         "mesh: load it with load_object, which treats it as a shell of shell_thickness)")
    return pieces


def object_pieces_for(mesh, object_cfg, scale: float = 1.0) -> list[trimesh.Trimesh]:
    """:func:`object_pieces` with the decomposition settings of ``object_cfg`` (a ``SimCfg.object``): the pieces
    :func:`~ifg_warp.sim.evaluate` simulates for ``mesh`` at ``scale``."""
    o = object_cfg
    return object_pieces(mesh, scale=scale, decompose=o.decompose, threshold=o.decompose_threshold,
                         max_convex_hull=o.decompose_max_hulls, timeout=o.decompose_timeout,
                         max_faces=o.decompose_max_faces)
