"""Object meshes: loading, validation, documented repairs, signed distance and surface sampling.

``load_object`` turns a mesh file (anything trimesh reads; scenes are concatenated) or a
``trimesh.Trimesh`` into an :class:`ObjectMesh`: a cleaned, float64, metre-scaled mesh plus a
:class:`MeshReport` that lists every problem found and every repair applied.

Validation (each failure raises :class:`ObjectMeshError`, a ``ValueError``, whose message names the
problem and the option that fixes it):

* no faces / empty mesh, face indices out of range;
* NaN or inf vertex coordinates (``repair=True`` drops the faces that touch them);
* degenerate (zero-area) faces, duplicate faces (``repair=True`` drops them);
* non-manifold edges (edges shared by more than two faces; ``repair=True`` keeps the mesh and signs
  distances with the generalised winding number);
* inconsistent or inverted winding (``repair=True`` re-orients faces with ``trimesh.repair.fix_normals``);
* not watertight (``repair=True`` fills small holes: ``trimesh.repair.fill_holes`` for triangle and quad
  holes, then a triangle fan for simple boundary loops of at most :data:`MAX_FILL_HOLE_EDGES` edges; larger
  holes leave the mesh open, and signed distance then uses the winding number: ``sign_mode="winding"``);
* a size that suggests the wrong units: bounding-box diagonal above :data:`MAX_DIAGONAL_M` (2 m:
  "looks like millimetres, pass scale=0.001") or below :data:`MIN_DIAGONAL_M` (5 mm);
* more than ``max_faces`` faces (pass ``simplify_to=`` to decimate with quadric error metrics).

Always applied, also with ``repair=False``: the mesh is rebuilt from its vertices and faces only
(textures, vertex normals and colours are dropped) and coincident vertices (within trimesh's
``tol.merge``, 1e-8 m) are merged: STL and other formats store one vertex per face corner, and merging
them is lossless. ``repair=True`` also removes unreferenced vertices.

Signed-distance cost (CPU, one thread, 100k points, 1,280-face sphere): about 0.33 s in either sign mode.

Part labels: ``mesh.metadata["face_labels"]`` (int array, one per face, -1 = unlabelled) and
``mesh.metadata["part_names"]`` (list of str) are carried through every repair: dropped faces drop
their label, faces added by hole filling take the label of an adjacent face, faces produced by
simplification take the label of the nearest original face. A scene with several geometries and no
labels of its own gets one label per geometry (``part_names`` = geometry names).

Signed distance convention: **positive outside, negative inside** (trimesh's
``proximity.signed_distance`` is positive inside: flip its sign to compare).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
import trimesh

from . import _wp

MAX_DIAGONAL_M = 2.0
"""Largest accepted bounding-box diagonal [m]; larger meshes are almost surely in millimetres."""
MIN_DIAGONAL_M = 0.005
"""Smallest accepted bounding-box diagonal [m] (5 mm)."""
MAX_FILL_HOLE_EDGES = 8
"""``repair=True`` closes boundary loops of at most this many edges ("small holes") with triangle fans."""
DEFAULT_MAX_DIST = 1.0e3
"""Default SDF search radius [m]: effectively unbounded for graspable objects."""

_UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001}


class ObjectMeshError(ValueError):
    """An object mesh that cannot be used as given; the message says what is wrong and how to fix it."""


@dataclass
class MeshReport:
    """What ``load_object`` found and did.

    Attributes:
        issues: problems found in the input (also those that were repaired).
        repairs: repairs applied, in order, with counts.
        watertight: the final mesh is closed (every edge shared by exactly two faces).
        sign_mode: "normal" (pseudo-normal sign, watertight meshes) or "winding" (winding number).
        face_count: faces of the final mesh.
        vertex_count: vertices of the final mesh.
        extents: axis-aligned bounding-box side lengths [m] of the final mesh.
    """

    issues: list[str] = field(default_factory=list)
    repairs: list[str] = field(default_factory=list)
    watertight: bool = False
    sign_mode: str = "normal"
    face_count: int = 0
    vertex_count: int = 0
    extents: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass
class SDFResult:
    """Signed distance query result for N points (float32, mesh frame).

    Attributes:
        distance: (N,) signed distance [m], positive outside, negative inside.
        closest: (N, 3) closest surface point [m].
        normal: (N, 3) unit outward face normal of the closest face.
        gradient: (N, 3) d distance / d point: sign * (p - closest) / |p - closest|, the face normal for
            points on the surface (within 1e-6 m).
        face: (N,) int32 index of the closest face (-1 if none within ``max_dist``).
    """

    distance: np.ndarray
    closest: np.ndarray
    normal: np.ndarray
    gradient: np.ndarray
    face: np.ndarray


class SurfaceSample(NamedTuple):
    """Points on the object surface: ``points`` (n, 3) [m], ``normals`` (n, 3) outward unit face
    normals, ``face_ids`` (n,) int64 face index of each point."""

    points: np.ndarray
    normals: np.ndarray
    face_ids: np.ndarray


class CoarseSDF(NamedTuple):
    """Signed distances on a regular grid of nodes ``origin + h * (i, j, k)`` over the object's bounding box
    (padded by one cell), used by the energy kernels as an exact cull: the SDF is 1-Lipschitz, so a point p
    whose nearest node c has ``sdf(c) > |p - c|`` is outside the object and needs no BVH query.

    Attributes: origin (3,) [m]; h cell size [m]; dims (3,) node counts; values (nx, ny, nz) float32 [m].
    """

    origin: np.ndarray
    h: float
    dims: np.ndarray
    values: np.ndarray


class ObjectMesh:
    """A validated object mesh (see :func:`load_object`).

    Attributes:
        trimesh: the repaired mesh (float64 vertices, metres, object frame).
        name: object name.
        report: :class:`MeshReport`.
        scale: total scale applied to the input coordinates (``scale`` times the ``units`` factor).
        sign_mode: "normal" or "winding" (how signed distance decides inside/outside).
        face_labels: (F,) int64 part label per face (-1 = unlabelled) or None.
        part_names: names of the labels (index = label) or None.
        device: default Warp device for :meth:`sdf` (None -> ``ifg_warp._wp.device(None)``).
    """

    def __init__(
        self,
        mesh: trimesh.Trimesh,
        *,
        name: str,
        report: MeshReport,
        scale: float,
        sign_mode: str,
        face_labels: np.ndarray | None = None,
        part_names: list[str] | None = None,
        device=None,
    ) -> None:
        self.trimesh = mesh
        self.name = name
        self.report = report
        self.scale = float(scale)
        self.sign_mode = sign_mode
        self.face_labels = face_labels
        self.part_names = part_names
        self.device = device
        self._warp_meshes: dict[str, object] = {}
        self._samples_cache: dict[tuple, SurfaceSample] = {}
        self._coarse_sdf: dict[int, CoarseSDF] = {}
        if mesh.is_volume:
            self._centroid = np.asarray(mesh.center_mass, dtype=np.float64)
        else:
            w = mesh.area_faces
            self._centroid = (mesh.triangles_center * w[:, None]).sum(0) / w.sum()

    def __repr__(self) -> str:
        return (
            f"ObjectMesh(name={self.name!r}, faces={len(self.trimesh.faces)}, size={self.size:.4f} m, "
            f"sign_mode={self.sign_mode!r}, watertight={self.report.watertight})"
        )

    # ------------------------------------------------------------------ geometry
    @property
    def centroid(self) -> np.ndarray:
        """Volume centroid (uniform density) if the mesh is a closed volume, else area-weighted surface centroid [m]."""
        return self._centroid.copy()

    @property
    def center_of_mass(self) -> np.ndarray:
        """Alias of :attr:`centroid`."""
        return self.centroid

    @property
    def size(self) -> float:
        """Characteristic length [m]: the axis-aligned bounding-box diagonal (used to normalise torques)."""
        return float(np.linalg.norm(self.trimesh.extents))

    @property
    def extents(self) -> np.ndarray:
        return np.asarray(self.trimesh.extents, dtype=np.float64)

    @property
    def bounds(self) -> np.ndarray:
        return np.asarray(self.trimesh.bounds, dtype=np.float64)

    def face_mask(self, parts) -> np.ndarray:
        """Boolean (F,) mask of the faces whose label is in ``parts`` (names or integer labels)."""
        if self.face_labels is None:
            raise ObjectMeshError(f"object {self.name!r} has no part labels (mesh.metadata['face_labels'])")
        if isinstance(parts, (str, int, np.integer)):
            parts = [parts]
        ids = []
        for p in parts:
            if isinstance(p, str):
                if not self.part_names or p not in self.part_names:
                    raise ObjectMeshError(f"object {self.name!r} has no part named {p!r}; parts: {self.part_names}")
                ids.append(self.part_names.index(p))
            else:
                ids.append(int(p))
        return np.isin(self.face_labels, ids)

    # ------------------------------------------------------------------ Warp
    def warp_mesh(self, device=None):
        """The ``wp.Mesh`` of this object on ``device`` (built once per device, float32 vertices)."""
        import warp as wp

        dev = _wp.device(device if device is not None else self.device)
        key = str(dev)
        wm = self._warp_meshes.get(key)
        if wm is None:
            pts = wp.array(np.ascontiguousarray(self.trimesh.vertices, dtype=np.float32), dtype=wp.vec3, device=dev)
            idx = wp.array(np.ascontiguousarray(self.trimesh.faces, dtype=np.int32).reshape(-1), dtype=wp.int32, device=dev)
            wm = wp.Mesh(points=pts, indices=idx, support_winding_number=True)  # both sign modes use it
            self._warp_meshes[key] = wm
        return wm

    @property
    def use_winding(self) -> bool:
        """True when signed distance must use the winding number (pass to ``kernels.mesh_sdf.sdf_query``)."""
        return self.sign_mode == "winding"

    def sdf(self, points, device=None, max_dist: float = DEFAULT_MAX_DIST) -> SDFResult:
        """Signed distance (positive outside) of ``points`` (N, 3) [m] with closest points, normals, gradients.

        Runs the Warp kernel ``kernels.mesh_sdf.mesh_sdf`` on ``device`` (default :attr:`device`).
        Points farther than ``max_dist`` from the surface get ``distance = max_dist`` and ``face = -1``.
        """
        import warp as wp

        from .kernels import mesh_sdf as _k

        pts = np.asarray(points, dtype=np.float64)
        if pts.shape == (3,):
            pts = pts[None, :]
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise ValueError(f"sdf points must have shape (N, 3), got {pts.shape}")
        if not np.all(np.isfinite(pts)):
            raise ValueError("sdf points contain NaN or inf")
        if not (np.isfinite(max_dist) and max_dist > 0):
            raise ValueError(f"max_dist must be a positive finite distance, got {max_dist}")
        dev = _wp.device(device if device is not None else self.device)
        wm = self.warp_mesh(dev)
        n = len(pts)
        p = wp.array(pts.astype(np.float32), dtype=wp.vec3, device=dev)
        d = wp.empty(n, dtype=wp.float32, device=dev)
        c = wp.empty(n, dtype=wp.vec3, device=dev)
        nrm = wp.empty(n, dtype=wp.vec3, device=dev)
        g = wp.empty(n, dtype=wp.vec3, device=dev)
        f = wp.empty(n, dtype=wp.int32, device=dev)
        _k.mesh_sdf(wm.id, p, float(max_dist), self.use_winding, d, c, nrm, g, f)
        return SDFResult(
            distance=d.numpy().copy(),
            closest=c.numpy().reshape(n, 3).copy(),
            normal=nrm.numpy().reshape(n, 3).copy(),
            gradient=g.numpy().reshape(n, 3).copy(),
            face=f.numpy().copy(),
        )

    def coarse_sdf(self, max_nodes: int = 65536, device=None) -> CoarseSDF:
        """Signed distances on a grid of at most ``max_nodes`` nodes (cubic cells, <= 64 cells along the
        longest side) over the padded bounding box; computed once (on ``device``) and cached."""
        hit = self._coarse_sdf.get(int(max_nodes))
        if hit is not None:
            return hit
        lo, hi = self.bounds
        ext = np.maximum(hi - lo, 1e-6)
        h = max(float(ext.max()) / 64.0, float(np.prod(ext) / max_nodes) ** (1.0 / 3.0))
        for _ in range(8):  # padding adds nodes: grow h until the count fits
            dims = np.ceil(ext / h).astype(np.int64) + 3
            if np.prod(dims) <= max_nodes:
                break
            h *= 1.1
        origin = lo - h
        ii, jj, kk = np.meshgrid(*(np.arange(d) for d in dims), indexing="ij")
        nodes = origin + h * np.stack([ii, jj, kk], -1).reshape(-1, 3)
        vals = self.sdf(nodes, device=device, max_dist=max(10.0 * self.size, 1.0)).distance
        out = CoarseSDF(origin.astype(np.float64), float(h), dims.astype(np.int32),
                        np.asarray(vals, np.float32).reshape(tuple(dims)))
        self._coarse_sdf[int(max_nodes)] = out
        return out

    # ------------------------------------------------------------------ sampling
    def sample_surface(self, n: int, seed: int = 0, method: str = "fps", parts=None, oversample: int = 10,
                       faces=None) -> SurfaceSample:
        """``n`` points on the surface, deterministic for a given ``seed``.

        Args:
            n: number of points.
            seed: random seed (same seed -> same points).
            method: "fps" = farthest-point subset of a dense area-uniform sample of ``max(oversample*n, 2000)``
                points (even coverage); "uniform" = ``n`` area-uniform random points.
            parts: restrict to faces of these parts (names or labels, see :meth:`face_mask`).
            faces: restrict to these face indices (e.g. a proposed region).
            oversample: dense-sample factor for "fps".
        """
        n = int(n)
        if n <= 0:
            raise ValueError(f"sample_surface needs n >= 1, got {n}")
        if method not in ("fps", "uniform"):
            raise ValueError(f"sample_surface method must be 'fps' or 'uniform', got {method!r}")
        # deterministic in its arguments: cache (the optimiser asks for the same samples on every call)
        key = (n, int(seed), method, None if parts is None else repr(parts), int(oversample),
               None if faces is None else hash(np.asarray(faces, dtype=np.int64).tobytes()))
        hit = self._samples_cache.get(key)
        if hit is None:
            hit = self._sample_surface(n, seed, method, parts, oversample, faces)
            if len(self._samples_cache) > 32:
                self._samples_cache.clear()
            self._samples_cache[key] = hit
        return SurfaceSample(*(a.copy() for a in hit))

    def _sample_surface(self, n, seed, method, parts, oversample, faces) -> SurfaceSample:
        mesh = self.trimesh
        weight = np.asarray(mesh.area_faces, dtype=np.float64).copy()
        if parts is not None:
            weight[~self.face_mask(parts)] = 0.0
        if faces is not None:
            keep = np.zeros(len(weight), bool)
            keep[np.asarray(faces, dtype=np.int64)] = True
            weight[~keep] = 0.0
        if (parts is not None or faces is not None) and weight.sum() <= 0:
            raise ObjectMeshError(f"object {self.name!r}: parts {parts!r} / faces select no surface area")
        rng = np.random.default_rng(seed)
        count = n if method == "uniform" else max(int(oversample) * n, 2000)
        pts, fid = trimesh.sample.sample_surface(mesh, count, face_weight=weight, seed=rng)
        pts = np.asarray(pts, dtype=np.float64)
        fid = np.asarray(fid, dtype=np.int64)
        if method == "fps":
            sel = farthest_point_sampling(pts, n, start=int(rng.integers(len(pts))))
            pts, fid = pts[sel], fid[sel]
        return SurfaceSample(points=pts, normals=np.asarray(mesh.face_normals[fid], dtype=np.float64), face_ids=fid)


def farthest_point_sampling(points: np.ndarray, n: int, start: int = 0) -> np.ndarray:
    """Indices of ``n`` points chosen greedily, each the farthest from those already chosen (starts at ``start``)."""
    pts = np.asarray(points, dtype=np.float64)
    m = len(pts)
    if n >= m:
        return np.arange(m)
    sel = np.empty(n, dtype=np.int64)
    sel[0] = start
    x, y, z = (np.ascontiguousarray(pts[:, k]) for k in range(3))  # column-wise: ~6x faster than axis sums
    d2 = (x - x[start]) ** 2 + (y - y[start]) ** 2 + (z - z[start]) ** 2
    t, u = np.empty_like(d2), np.empty_like(d2)
    for i in range(1, n):
        j = int(np.argmax(d2))
        sel[i] = j
        np.subtract(x, x[j], out=t)
        np.multiply(t, t, out=u)
        np.subtract(y, y[j], out=t)
        u += t * t
        np.subtract(z, z[j], out=t)
        u += t * t
        np.minimum(d2, u, out=d2)
    return sel


# ---------------------------------------------------------------------- loading


def _read(path_or_trimesh):
    """-> (vertices, faces, face_labels | None, part_names | None, default name)."""
    if isinstance(path_or_trimesh, (str, os.PathLike)):
        path = os.fspath(path_or_trimesh)
        if not os.path.isfile(path):
            raise ObjectMeshError(f"object mesh file not found: {path}")
        try:
            loaded = trimesh.load(path, process=False)
        except Exception as e:  # trimesh raises many types for unreadable files
            raise ObjectMeshError(f"could not read object mesh file {path}: {type(e).__name__}: {e}") from e
        default_name = os.path.splitext(os.path.basename(path))[0]
    else:
        loaded = path_or_trimesh
        default_name = None

    if isinstance(loaded, trimesh.Scene):
        parts = [g for g in loaded.dump() if isinstance(g, trimesh.Trimesh) and len(g.faces) > 0]
        if not parts:
            raise ObjectMeshError("object mesh is empty: the scene holds no triangle geometry (no faces)")
        if len(parts) == 1:
            loaded = parts[0]
        else:
            verts, faces, labels, names = [], [], [], []
            off = 0
            for i, g in enumerate(parts):
                verts.append(np.asarray(g.vertices, dtype=np.float64))
                faces.append(np.asarray(g.faces, dtype=np.int64) + off)
                labels.append(np.full(len(g.faces), i, dtype=np.int64))
                names.append(str(g.metadata.get("name", f"part_{i}")))
                off += len(g.vertices)
            return np.concatenate(verts), np.concatenate(faces), np.concatenate(labels), names, default_name
    if not isinstance(loaded, trimesh.Trimesh):
        raise ObjectMeshError(
            f"expected a mesh file path or a trimesh.Trimesh, got {type(loaded).__name__} (no triangle faces)"
        )
    meta = loaded.metadata or {}
    labels = meta.get("face_labels")
    names = meta.get("part_names")
    if default_name is None:
        default_name = meta.get("name")
    return (
        np.array(loaded.vertices, dtype=np.float64).reshape(-1, 3),
        np.array(loaded.faces, dtype=np.int64).reshape(-1, 3),
        None if labels is None else np.asarray(labels),
        None if names is None else [str(x) for x in names],
        default_name,
    )


def _fan_fill_small_holes(mesh: trimesh.Trimesh, max_edges: int | None = None) -> int:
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


def _edge_counts(mesh: trimesh.Trimesh) -> np.ndarray:
    if len(mesh.faces) == 0:
        return np.zeros(0, dtype=np.int64)
    _, counts = np.unique(mesh.edges_sorted, axis=0, return_counts=True)
    return counts


class _Labels:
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


def _cleanup(mesh: trimesh.Trimesh, labels: _Labels, repair: bool, report: MeshReport, problems: list[str], stage: str = ""):
    """Merge duplicate vertices, drop degenerate/duplicate faces (repair) or list them as problems."""
    sfx = f" {stage}" if stage else ""
    nv = len(mesh.vertices)
    mesh.merge_vertices(merge_tex=True, merge_norm=True)
    if len(mesh.vertices) < nv:
        report.repairs.append(f"merged {nv - len(mesh.vertices)} duplicate vertices{sfx}")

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


def load_object(
    path_or_trimesh,
    *,
    name: str | None = None,
    scale: float = 1.0,
    repair: bool = True,
    simplify_to: int | None = None,
    max_faces: int = 200_000,
    units: str = "m",
    check_signs: bool = True,
    device=None,
) -> ObjectMesh:
    """Load, validate and (optionally) repair an object mesh; see the module docstring for every check.

    Args:
        path_or_trimesh: mesh file path (any format trimesh loads; scenes are concatenated) or a
            ``trimesh.Trimesh`` (not modified; part labels read from its ``metadata``).
        name: object name (default: file stem, ``metadata["name"]`` or "object").
        scale: factor applied to the coordinates (after the ``units`` conversion).
        repair: apply the documented repairs; with False any problem raises :class:`ObjectMeshError`.
        simplify_to: decimate to about this many faces (quadric decimation, fast-simplification) when the
            mesh has more.
        max_faces: refuse meshes with more faces (after simplification).
        units: unit of the input coordinates: "m", "cm" or "mm".
        device: default Warp device of the returned object (its ``wp.Mesh`` is built there now).
        ``check_signs``: probe 512 points and switch to winding-number signs when the pseudo-normal signs
    disagree on more than 2 % of them (self-intersecting surfaces, e.g. over-decimated thin walls).
    """
    if units not in _UNITS:
        raise ObjectMeshError(f"units must be one of {sorted(_UNITS)}, got {units!r}")
    if not (np.isfinite(scale) and scale > 0):
        raise ObjectMeshError(f"scale must be a positive finite number, got {scale!r}")
    if int(max_faces) < 4:
        raise ObjectMeshError(f"max_faces must be >= 4, got {max_faces}")
    if simplify_to is not None:
        if int(simplify_to) < 4:
            raise ObjectMeshError(f"simplify_to must be >= 4 faces, got {simplify_to}")
        if int(simplify_to) > int(max_faces):
            raise ObjectMeshError(f"simplify_to={simplify_to} exceeds max_faces={max_faces}")
    total_scale = float(scale) * _UNITS[units]

    verts, faces, face_labels, part_names, default_name = _read(path_or_trimesh)
    name = str(name or default_name or "object")
    report = MeshReport()
    problems: list[str] = []

    def fail(msgs):
        raise ObjectMeshError(f"object mesh {name!r}: " + "; ".join(msgs))

    # ---- emptiness and indices
    if len(faces) == 0 or len(verts) == 0:
        fail(["mesh is empty (no faces)"])
    if faces.min() < 0 or faces.max() >= len(verts):
        fail([f"face indices out of range [0, {len(verts)})"])

    # ---- labels
    if face_labels is not None:
        face_labels = np.asarray(face_labels)
        if face_labels.shape != (len(faces),) or not np.issubdtype(face_labels.dtype, np.integer):
            fail([f"metadata['face_labels'] must be an int array of len(faces)={len(faces)}, "
                  f"got dtype {face_labels.dtype} shape {face_labels.shape}"])
        face_labels = face_labels.astype(np.int64)
        n_parts = int(face_labels.max()) + 1 if len(face_labels) else 0
        if part_names is None:
            part_names = [f"part_{i}" for i in range(n_parts)]
        elif n_parts > len(part_names):
            fail([f"face label {n_parts - 1} has no entry in metadata['part_names'] ({len(part_names)} names)"])
        if face_labels.min() < -1:
            fail(["face labels must be >= -1 (-1 = unlabelled)"])
    labels = _Labels(face_labels)

    # ---- NaN / inf vertices
    bad_v = ~np.all(np.isfinite(verts), axis=1)
    if bad_v.any():
        bad_f = bad_v[faces].any(axis=1)
        msg = f"{int(bad_v.sum())} vertices with NaN or inf coordinates (used by {int(bad_f.sum())} faces)"
        report.issues.append(msg)
        if not repair:
            fail([msg + " (repair=True drops the faces that use them)"])
        faces = faces[~bad_f]
        labels.keep(~bad_f)
        verts = np.where(bad_v[:, None], 0.0, verts)  # unreferenced now; removed below
        report.repairs.append(f"dropped {int(bad_f.sum())} faces touching NaN/inf vertices")
        if len(faces) == 0:
            fail(["mesh is empty (no faces) after dropping faces with NaN/inf vertices"])

    mesh = trimesh.Trimesh(vertices=verts * total_scale, faces=faces, process=False, validate=False)
    if total_scale != 1.0:
        report.repairs.append(f"scaled by {total_scale:g} (scale={scale:g}, units={units!r})")
    if bad_v.any():
        nv = len(mesh.vertices)
        mesh.remove_unreferenced_vertices()
        report.repairs.append(f"removed {nv - len(mesh.vertices)} unreferenced vertices (NaN/inf)")

    # ---- size (units)
    diag = float(np.linalg.norm(mesh.extents))
    if diag > MAX_DIAGONAL_M:
        fail([f"bounding-box diagonal {diag:.4g} m looks like millimetres, pass scale=0.001 (or units='mm'); "
              f"objects larger than {MAX_DIAGONAL_M} m are refused"])
    if diag < MIN_DIAGONAL_M:
        fail([f"bounding-box diagonal {diag:.4g} m is below {MIN_DIAGONAL_M * 1000:g} mm: too small (wrong units?); "
              f"pass scale= to convert the coordinates to metres"])

    # ---- face budget
    if len(mesh.faces) > int(max_faces) and simplify_to is None:
        fail([f"too many faces: {len(mesh.faces)} > max_faces={max_faces}; pass simplify_to=N "
              f"(e.g. simplify_to={min(int(max_faces), 20_000)}) to decimate, or raise max_faces"])

    # ---- vertices / degenerate / duplicate faces
    _cleanup(mesh, labels, repair, report, problems)
    if len(mesh.faces) == 0:
        fail(["mesh is empty (no faces) after dropping degenerate faces"])

    # ---- simplification
    if simplify_to is not None and len(mesh.faces) > int(simplify_to):
        n0 = len(mesh.faces)
        centers0 = mesh.triangles_center.copy()
        try:
            # fast-simplification stops early on float64 vertices (0.2.0): decimate a float32 copy
            m32 = trimesh.Trimesh(vertices=np.asarray(mesh.vertices, dtype=np.float32), faces=mesh.faces, process=False)
            mesh = m32.simplify_quadric_decimation(face_count=int(simplify_to))
        except ImportError as e:
            raise ObjectMeshError("simplify_to needs the 'fast-simplification' package (pip install fast-simplification)") from e
        mesh = trimesh.Trimesh(vertices=np.asarray(mesh.vertices, dtype=np.float64), faces=mesh.faces, process=False)
        if labels.a is not None:
            from scipy.spatial import cKDTree

            _, near = cKDTree(centers0).query(mesh.triangles_center)
            labels.a = labels.a[near]
        report.repairs.append(f"simplified {n0} -> {len(mesh.faces)} faces (quadric decimation)")
        _cleanup(mesh, labels, True, report, problems, stage="after simplification")
        if len(mesh.faces) > int(max_faces):
            fail([f"too many faces after simplification: {len(mesh.faces)} > max_faces={max_faces}"])

    sign_mode = "normal"

    # ---- non-manifold edges
    counts = _edge_counts(mesh)
    n_nm = int((counts > 2).sum())
    if n_nm:
        msg = f"{n_nm} non-manifold edges (shared by more than two faces)"
        report.issues.append(msg)
        if repair:
            sign_mode = "winding"
            report.repairs.append("non-manifold: signed distance uses the generalised winding number")
        else:
            problems.append(msg + " (repair=True keeps the mesh and signs distances by winding number)")

    # ---- holes
    n_open = int((counts == 1).sum())
    if n_open:
        msg = f"not watertight: {n_open} boundary edges"
        report.issues.append(msg)
        if repair:
            nf = len(mesh.faces)
            trimesh.repair.fill_holes(mesh)  # triangle and quad holes
            _fan_fill_small_holes(mesh)  # remaining simple loops of <= MAX_FILL_HOLE_EDGES edges
            labels.extend(mesh)
            if len(mesh.faces) > nf:
                report.repairs.append(f"filled holes with {len(mesh.faces) - nf} faces")
        else:
            problems.append(msg + " (repair=True fills small holes and otherwise signs distances by winding number)")

    # ---- winding / orientation
    if repair:
        before = mesh.faces.copy()
        trimesh.repair.fix_normals(mesh, multibody=True)
        n_re = int(np.any(before != mesh.faces, axis=1).sum())
        if n_re:
            report.issues.append(f"{n_re} faces wound inconsistently or inward")
            report.repairs.append(f"re-oriented {n_re} faces (trimesh.repair.fix_normals)")
    else:
        if not mesh.is_winding_consistent:
            problems.append("inconsistent face winding (repair=True re-orients faces)")
        elif mesh.is_watertight and mesh.volume < 0:
            problems.append("faces wound inward (negative volume) (repair=True inverts them)")

    if problems:
        fail(problems)

    watertight = bool(mesh.is_watertight)
    if not watertight:
        sign_mode = "winding"
        if n_open:
            b = int((_edge_counts(mesh) == 1).sum())
            report.repairs.append(
                f"still open after hole filling ({b} boundary edges): signed distance uses the generalised winding number"
            )

    report.watertight = watertight
    report.sign_mode = sign_mode
    report.face_count = len(mesh.faces)
    report.vertex_count = len(mesh.vertices)
    report.extents = tuple(float(x) for x in mesh.extents)

    if labels.a is not None:
        mesh.metadata["face_labels"] = labels.a.copy()
        mesh.metadata["part_names"] = list(part_names)
    mesh.metadata["name"] = name

    obj = ObjectMesh(
        mesh,
        name=name,
        report=report,
        scale=total_scale,
        sign_mode=sign_mode,
        face_labels=labels.a,
        part_names=None if labels.a is None else list(part_names),
        device=device,
    )
    if sign_mode == "normal" and check_signs:
        bad = _sign_disagreement(obj)
        if bad > 0.02:
            # e.g. an over-decimated thin wall that intersects itself: pseudo-normal signs become wrong far
            # from the surface (phantom penetration in the energy); the winding number stays right
            obj.sign_mode = report.sign_mode = "winding"
            report.issues.append(f"pseudo-normal inside/outside signs disagree with the winding number on {bad:.0%} "
                                 "of probe points (self-intersecting surface?)")
            report.repairs.append("signed distance uses the generalised winding number")
    if device is not None:
        obj.warp_mesh(device)
    return obj


def _sign_disagreement(obj: "ObjectMesh", n: int = 512, seed: int = 0) -> float:
    """Share of random probe points (bounding box grown by 10 %, at least 1 mm from the surface) whose
    pseudo-normal sign differs from the winding-number sign."""
    import warp as wp

    from .kernels import mesh_sdf as _k

    lo, hi = obj.bounds
    pad = 0.1 * (hi - lo)
    pts = np.random.default_rng(seed).uniform(lo - pad, hi + pad, size=(n, 3))
    dev = _wp.device(obj.device)
    wm = obj.warp_mesh(dev)
    p = wp.array(pts.astype(np.float32), dtype=wp.vec3, device=dev)
    outs = []
    for winding in (False, True):
        d = wp.empty(n, dtype=wp.float32, device=dev)
        c, nrm, g = (wp.empty(n, dtype=wp.vec3, device=dev) for _ in range(3))
        f = wp.empty(n, dtype=wp.int32, device=dev)
        _k.mesh_sdf(wm.id, p, 1.0e3, winding, d, c, nrm, g, f)
        outs.append(d.numpy().copy())
    far = np.abs(outs[1]) > 1e-3
    if not far.any():
        return 0.0
    return float(np.mean(np.sign(outs[0][far]) != np.sign(outs[1][far])))
