"""Obstacles around a grasped object (clutter): the meshes the hand must stay out of and a table plane, in the
grasped object's frame. :func:`~ifg_warp.synthesis.optimize_batch` takes one per object (``obstacles=``): they
enter the energy as penetration terms (E_scene for the meshes, E_table for the plane; kernels of
:mod:`ifg_warp.kernels.penetration`), the seeding drops hull points whose approach they block, and the final checks
measure how deep each grasp reaches into them."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class Obstacles:
    """What surrounds one grasped object, in that object's frame (metres).

    Attributes:
        meshes: ``ObjectMesh`` es (:func:`ifg_warp.load_object`) the hand must stay out of, already placed in the
            grasped object's frame (the neighbours of a scene).
        table: ``(normal (3,), offset)``: the hand must stay on the side ``normal . x >= offset`` (the table top
            seen from the object); None = no table.
        name: what the obstacles are (messages, metadata).
    """

    meshes: list = field(default_factory=list)
    table: tuple | None = None
    name: str = "obstacles"

    def __post_init__(self) -> None:
        from ..objects import ObjectMesh

        if isinstance(self.meshes, (str, bytes)) or not isinstance(self.meshes, (list, tuple)):
            raise ValueError(f"Obstacles.meshes must be a list of ObjectMesh, got {type(self.meshes).__name__}")
        bad = [k for k, m in enumerate(self.meshes) if not isinstance(m, ObjectMesh)]
        if bad:
            raise ValueError(f"Obstacles.meshes[{bad[0]}] must be an ObjectMesh (ifg_warp.load_object), got "
                             f"{type(self.meshes[bad[0]]).__name__}")
        self.meshes = list(self.meshes)
        if self.table is not None:
            try:
                n, off = self.table
                n = np.asarray(n, np.float64).reshape(-1)
                off = float(off)
                ok = n.shape == (3,) and np.all(np.isfinite(n)) and np.linalg.norm(n) > 0 and np.isfinite(off)
            except (TypeError, ValueError):
                ok = False
            if not ok:
                raise ValueError(f"Obstacles.table must be None or (normal: 3 finite numbers, not all 0, offset: a "
                                 f"finite number) [m], got {self.table!r}")
            self.table = (n / np.linalg.norm(n), off)

    def __bool__(self) -> bool:
        return bool(self.meshes) or self.table is not None

    def distance(self, points, device=None) -> np.ndarray:
        """(P,) signed distance [m] of ``points`` (P, 3) to the nearest obstacle, the table plane included
        (negative inside a mesh or below the table); ``inf`` where there is no obstacle at all. Mesh distances are
        exact within 1 m of a mesh (farther ones read 1 m)."""
        p = np.asarray(points, np.float64).reshape(-1, 3)
        d = np.full(len(p), np.inf)
        for m in self.meshes:
            d = np.minimum(d, m.sdf(p, device=device, max_dist=1.0).distance.astype(np.float64))
        if self.table is not None:
            n, off = self.table
            d = np.minimum(d, p @ n - off)
        return d


def check_obstacles(obstacles, n_meshes: int) -> list:
    """``obstacles`` of :func:`~ifg_warp.synthesis.optimize_batch` (None, one :class:`Obstacles`, or a list with one
    Obstacles or None per mesh) as a list of ``n_meshes`` entries; refuses (``ValueError``) a list of the wrong length
    or an entry that is not an Obstacles."""
    if obstacles is None:
        return [None] * n_meshes
    if isinstance(obstacles, Obstacles):
        obstacles = [obstacles]
    if not isinstance(obstacles, (list, tuple)):
        raise ValueError(f"obstacles must be an Obstacles or a list with one Obstacles (or None) per mesh, got "
                         f"{type(obstacles).__name__}")
    if len(obstacles) != n_meshes:
        raise ValueError(f"obstacles has {len(obstacles)} entries for {n_meshes} meshes")
    for k, o in enumerate(obstacles):
        if o is not None and not isinstance(o, Obstacles):
            raise ValueError(f"obstacles[{k}] must be an Obstacles or None, got {type(o).__name__}")
    return [o if o else None for o in obstacles]
