"""Object meshes as the pipeline uses them: a validated, metre-scaled mesh with signed distance (a Warp kernel),
surface sampling, part labels and a coarse SDF grid; made by :func:`ifg_warp.objects.load_object`.

Signed distance convention: **positive outside, negative inside** (trimesh's ``proximity.signed_distance`` is
positive inside: flip its sign to compare). Its cost: docs/objects.md, *Geometry*.

A **shell** (``sign_mode="shell"``: an open surface with large holes, or a closed one without volume, such as a
bowl or a sheet modelled as a single surface) has no inside of its own: it stands for a wall of
``shell_thickness`` around the surface, and its signed distance is ``|p - c| - shell_thickness / 2`` (c the
closest surface point), negative within half the thickness of the surface on either side.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
import trimesh

from ..enums import SampleMethod, SignMode
from ..runtime import resolve_device
from .sampling import farthest_point_sampling

DEFAULT_MAX_DIST = 1.0e3
"""Default SDF search radius [m]: effectively unbounded for graspable objects."""


def geometry_sha256(mesh):
    """A ``hashlib.sha256`` object over the geometry of a Trimesh or an :class:`ObjectMesh`: its float64 vertices,
    then its int64 faces (callers add what else their key depends on)."""
    tm = getattr(mesh, "trimesh", mesh)
    h = hashlib.sha256(np.ascontiguousarray(tm.vertices, np.float64).tobytes())
    h.update(np.ascontiguousarray(tm.faces, np.int64).tobytes())
    return h


def as_trimesh(mesh) -> trimesh.Trimesh:
    """The ``trimesh.Trimesh`` of an :class:`ObjectMesh` or of a Trimesh; refuses other types, empty meshes and
    non-finite vertices."""
    tm = getattr(mesh, "trimesh", mesh)
    if not isinstance(tm, trimesh.Trimesh):
        raise ValueError(f"mesh must be a trimesh.Trimesh or an ObjectMesh, got {type(mesh).__name__}")
    if len(tm.faces) == 0:
        raise ValueError("mesh is empty (no faces)")
    if not np.all(np.isfinite(tm.vertices)):
        raise ValueError("mesh has non-finite (NaN or inf) vertices")
    return tm


class ObjectMeshError(ValueError):
    """An object mesh that cannot be used as given; the message says what is wrong and how to fix it."""


@dataclass
class MeshReport:
    """What ``load_object`` found and did.

    Attributes:
        issues: problems found in the input (also those that were repaired).
        repairs: repairs applied, in order, with counts.
        watertight: the final mesh is closed (every edge shared by exactly two faces).
        sign_mode: "normal" (pseudo-normal sign, watertight meshes), "winding" (winding number: open or
            non-manifold meshes that enclose a volume) or "shell" (a wall of ``shell_thickness`` around the surface).
        shell_thickness: wall thickness [m] a shell stands for (0 unless ``sign_mode == "shell"``).
        wall_volume: volume [m^3] of a hollow object's walls when its enclosed cavity was made solid
            (:mod:`ifg_warp.objects.cavity`; the simulator weighs the walls, not the filled cavity), else 0.
        face_count: faces of the final mesh.
        vertex_count: vertices of the final mesh.
        extents: axis-aligned bounding-box side lengths [m] of the final mesh.
    """

    issues: list[str] = field(default_factory=list)
    repairs: list[str] = field(default_factory=list)
    watertight: bool = False
    sign_mode: SignMode = SignMode.NORMAL
    shell_thickness: float = 0.0
    wall_volume: float = 0.0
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
        sign_mode: "normal", "winding" or "shell" (how signed distance decides inside/outside).
        shell_thickness: wall thickness [m] of a shell (``sign_mode="shell"``): points within half of it of the
            surface are inside; 0 for solids.
        face_labels: (F,) int64 part label per face (-1 = unlabelled) or None.
        part_names: names of the labels (index = label) or None.
        device: default Warp device for :meth:`sdf` (None -> ``ifg_warp.runtime.resolve_device(None)``).
    """

    def __init__(
        self,
        mesh: trimesh.Trimesh,
        *,
        name: str,
        report: MeshReport,
        scale: float,
        sign_mode: SignMode | str,
        shell_thickness: float = 0.0,
        face_labels: np.ndarray | None = None,
        part_names: list[str] | None = None,
        device=None,
    ) -> None:
        self.trimesh = mesh
        self.name = name
        self.report = report
        self.scale = float(scale)
        t = float(shell_thickness)
        if not (np.isfinite(t) and t >= 0.0):
            raise ObjectMeshError(f"shell_thickness must be a finite thickness >= 0 [m], got {shell_thickness!r}")
        self.shell_thickness = t
        self.sign_mode = sign_mode
        self.face_labels = face_labels
        self.part_names = part_names
        self.device = device
        self._warp_meshes: dict[str, object] = {}
        self._samples_cache: dict[tuple, SurfaceSample] = {}
        self._coarse_sdf: dict[int, CoarseSDF] = {}
        if self.sign_mode != SignMode.SHELL and mesh.is_volume:
            self._centroid = np.asarray(mesh.center_mass, dtype=np.float64)
        else:
            w = mesh.area_faces
            self._centroid = (mesh.triangles_center * w[:, None]).sum(0) / w.sum()

    def __repr__(self) -> str:
        return (
            f"ObjectMesh(name={self.name!r}, faces={len(self.trimesh.faces)}, size={self.size:.4f} m, "
            f"sign_mode={self.sign_mode.value!r}, watertight={self.report.watertight})"
        )

    @property
    def sign_mode(self) -> SignMode:
        """How signed distance decides inside / outside (:class:`~ifg_warp.enums.SignMode`)."""
        return self._sign_mode

    @sign_mode.setter
    def sign_mode(self, value) -> None:
        mode = SignMode.parse(value, "ObjectMesh.sign_mode")
        if mode == SignMode.SHELL and not self.shell_thickness > 0.0:
            raise ObjectMeshError(f"object {self.name!r}: sign_mode='shell' needs shell_thickness > 0 [m], "
                                  f"got {self.shell_thickness!r}")
        self._sign_mode = mode

    # ------------------------------------------------------------------ geometry
    @property
    def centroid(self) -> np.ndarray:
        """Volume centroid (uniform density) if the mesh is a closed volume (not a shell), else the area-weighted
        surface centroid [m]."""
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

        dev = resolve_device(device if device is not None else self.device)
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
        """True when signed distance must use the winding number (pass to ``kernels.sdf.sdf_query``)."""
        return self.sign_mode == SignMode.WINDING

    @property
    def half_thickness(self) -> float:
        """Half the wall thickness [m] of a shell (``kernels.sdf``'s ``shell`` argument); 0.0 for a solid."""
        return 0.5 * self.shell_thickness if self.sign_mode == SignMode.SHELL else 0.0

    def sdf(self, points, device=None, max_dist: float = DEFAULT_MAX_DIST) -> SDFResult:
        """Signed distance (positive outside) of ``points`` (N, 3) [m] with closest points, normals, gradients.

        Runs the Warp kernel of ``kernels.sdf.launch_mesh_sdf`` on ``device`` (default :attr:`device`).
        Points farther than ``max_dist`` from the surface get ``distance = max_dist`` and ``face = -1``.
        """
        import warp as wp

        from ..kernels import sdf as ksdf

        pts = np.asarray(points, dtype=np.float64)
        if pts.shape == (3,):
            pts = pts[None, :]
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise ValueError(f"sdf points must have shape (N, 3), got {pts.shape}")
        if not np.all(np.isfinite(pts)):
            raise ValueError("sdf points contain NaN or inf")
        if not (np.isfinite(max_dist) and max_dist > 0):
            raise ValueError(f"max_dist must be a positive finite distance, got {max_dist}")
        dev = resolve_device(device if device is not None else self.device)
        wm = self.warp_mesh(dev)
        n = len(pts)
        p = wp.array(pts.astype(np.float32), dtype=wp.vec3, device=dev)
        d = wp.empty(n, dtype=wp.float32, device=dev)
        c = wp.empty(n, dtype=wp.vec3, device=dev)
        nrm = wp.empty(n, dtype=wp.vec3, device=dev)
        g = wp.empty(n, dtype=wp.vec3, device=dev)
        f = wp.empty(n, dtype=wp.int32, device=dev)
        ksdf.launch_mesh_sdf(wm.id, p, float(max_dist), self.use_winding, self.half_thickness, d, c, nrm, g, f)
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
    def sample_surface(self, n: int, seed: int = 0, method: SampleMethod | str = SampleMethod.FPS, parts=None, oversample: int = 10,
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
        method = SampleMethod.parse(method, "sample_surface method")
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
        count = n if method == SampleMethod.UNIFORM else max(int(oversample) * n, 2000)
        pts, fid = trimesh.sample.sample_surface(mesh, count, face_weight=weight, seed=rng)
        pts = np.asarray(pts, dtype=np.float64)
        fid = np.asarray(fid, dtype=np.int64)
        if method == SampleMethod.FPS:
            sel = farthest_point_sampling(pts, n, start=int(rng.integers(len(pts))))
            pts, fid = pts[sel], fid[sel]
        return SurfaceSample(points=pts, normals=np.asarray(mesh.face_normals[fid], dtype=np.float64), face_ids=fid)

