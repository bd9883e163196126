"""The scene kept from one ``evaluate`` call for the next on the same object and settings (:data:`SCENES`).

Every call needs the object's convex pieces (a convex decomposition, or its disk cache), the start-check geometry and
the per-trial template (the hand URDF and the pieces in a Newton builder). A dataset simulates many units of one
object at one scale in a row (its prompts and seeds): the cache keeps the last object's scene, and a call on the same
mesh (by content), scale, ``SimCfg`` and joint order reuses it. The template is only read by the builds (each batch's
model is replicated from it and finalized afresh), so the outcomes are those of a fresh scene, bit for bit
(``tests/test_sim.py``). The models and solvers are not kept: a model's constants (MuJoCo's ``invweight0``, ``acc0``,
...) are computed at the placement it is built with, so a model reloaded with other trials gives slightly other
outcomes than a fresh one. :func:`clear_scene_cache` frees the scene.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass

import numpy as np

from ..objects.decomposition import mesh_shell_thickness
from ..objects.mesh import as_trimesh, geometry_sha256
from .collision import object_pieces_for
from .scene import HandObjectTemplate
from .start_check import hull_planes, piece_check_points


@dataclass
class Scene:
    """What ``evaluate`` builds for an object before its batches: the convex pieces, their hull planes and
    start-check points, the per-trial template, and the seconds the pieces (``decompose_s``: the decomposition or
    its disk cache) and the rest (``template_s``) took this call (hashing the mesh alone when ``reused``)."""

    pieces: list
    planes: object
    check_points: object
    template: HandObjectTemplate
    decompose_s: float = 0.0
    template_s: float = 0.0
    reused: bool = False
    neighbour_geometry: list | None = None  # per neighbour (Surroundings): (hull planes, start-check points)


def scene_key(mesh, scale: float, cfg, joint_names, surroundings=None, pieces=None) -> str:
    """SHA-256 over what a scene depends on: the mesh's vertices and faces, its shell thickness, the scale, the
    ``SimCfg`` (every group), the joint order, the surroundings (every neighbour piece, the table) and the object's
    pieces when given."""
    h = geometry_sha256(as_trimesh(mesh))
    h.update(json.dumps({"shell": float(mesh_shell_thickness(mesh)), "scale": float(scale), "cfg": cfg.to_dict(),
                         "joints": list(joint_names)}, sort_keys=True, default=str).encode())
    if surroundings is not None:
        for pieces in surroundings.neighbours:
            for p in pieces:
                h.update(np.ascontiguousarray(p.vertices, np.float64).tobytes())
            h.update(b"|")
        h.update(json.dumps([surroundings.table_center, surroundings.table_half], default=str).encode())
    if pieces is not None:
        h.update(b"pieces")
        for p in pieces:
            h.update(np.ascontiguousarray(p.vertices, np.float64).tobytes())
            h.update(np.ascontiguousarray(p.faces, np.int64).tobytes())
    return h.hexdigest()


class SceneCache:
    """The last object's :class:`Scene` (see the module docstring)."""

    def __init__(self):
        self.key: str | None = None
        self.scene: Scene | None = None

    def clear(self) -> None:
        self.key, self.scene = None, None

    def scene_for(self, mesh, scale: float, cfg, joint_names, surroundings=None, pieces=None) -> Scene:
        """The scene of ``mesh`` at ``scale`` under ``cfg`` (with ``surroundings``, a
        :class:`~ifg_warp.sim.scene.Surroundings`, or None; with the object's convex ``pieces``, or None to
        decompose it): the kept one when the key matches, else built (and kept in place of the previous one)."""
        t0 = time.perf_counter()
        key = scene_key(mesh, scale, cfg, joint_names, surroundings, pieces)
        if key == self.key and self.scene is not None:
            s = self.scene
            return Scene(s.pieces, s.planes, s.check_points, s.template, time.perf_counter() - t0, 0.0, True,
                         s.neighbour_geometry)
        self.clear()
        pieces = object_pieces_for(mesh, cfg.object, scale=scale) if pieces is None else list(pieces)
        t1 = time.perf_counter()
        scene = Scene(pieces, hull_planes(pieces), piece_check_points(pieces, cfg.success.start_check_spacing),
                      HandObjectTemplate(pieces, cfg, list(joint_names), surroundings))
        if surroundings is not None:
            scene.neighbour_geometry = [(hull_planes(nb), piece_check_points(nb, cfg.success.start_check_spacing))
                                        for nb in surroundings.neighbours]
        scene.decompose_s, scene.template_s = t1 - t0, time.perf_counter() - t1
        self.key, self.scene = key, scene
        return scene


#: the process's scene cache, used by ``evaluate``
SCENES = SceneCache()


def clear_scene_cache() -> None:
    """Forget the kept scene (the next ``evaluate`` builds its own)."""
    SCENES.clear()
