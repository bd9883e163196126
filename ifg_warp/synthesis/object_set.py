"""Device data of the objects of one synthesis batch: BVHs, surface samples, region sub-meshes, coarse SDF grids."""

from __future__ import annotations

import numpy as np
import warp as wp

from ..kernels.common import ObjectBatch
from .config import EnergyCfg


def check_region_faces(region_faces, n_faces: int) -> np.ndarray | None:
    """Validate ``region_faces`` (None, or a 1-D integer array of distinct face indices)."""
    if region_faces is None:
        return None
    arr = np.asarray(region_faces)
    if arr.dtype == bool:
        if arr.shape != (n_faces,):
            raise ValueError(f"region_faces as a boolean mask must have shape ({n_faces},), got {arr.shape}")
        arr = np.where(arr)[0]
    if arr.ndim != 1:
        raise ValueError(f"region_faces must be a 1-D array of face indices, got shape {arr.shape}")
    if arr.size == 0:
        raise ValueError("region_faces is empty: pass None to use the whole object, or at least one face index")
    if not np.issubdtype(arr.dtype, np.integer):
        if np.issubdtype(arr.dtype, np.floating) and np.all(np.isfinite(arr)) and np.all(arr == np.round(arr)):
            raise ValueError(f"region_faces must be integer face indices, got dtype {arr.dtype} (cast with .astype(int))")
        raise ValueError(f"region_faces must be integer face indices, got dtype {arr.dtype}")
    if arr.min() < 0 or arr.max() >= n_faces:
        bad = arr[(arr < 0) | (arr >= n_faces)][:5]
        raise ValueError(f"region_faces contains indices out of range [0, {n_faces}): {bad.tolist()}")
    if len(np.unique(arr)) != len(arr):
        raise ValueError("region_faces contains duplicate face indices (use np.unique)")
    return arr.astype(np.int64)


class ObjectSet:
    """Device data for the objects of one batch (mesh BVHs, samples, region sub-meshes)."""

    def __init__(self, objects: list, region_faces: list, cfg: EnergyCfg, device, seed: int = 0):
        if len(region_faces) != len(objects):
            raise ValueError(f"region_faces has {len(region_faces)} entries for {len(objects)} objects")
        region_faces = [check_region_faces(rf, len(o.trimesh.faces)) for o, rf in zip(objects, region_faces)]
        self.objects = objects
        self.device = device
        self.region_faces = region_faces
        n = cfg.n_object_samples
        samples = np.stack([self._samples(o, rf, n, cfg.region_sample_fraction, seed, cfg.object_sample_method)
                            for o, rf in zip(objects, region_faces)]).astype(np.float32)
        self._region_meshes = []
        ids = []
        for o, rf in zip(objects, region_faces):
            if rf is None or len(rf) == len(o.trimesh.faces):
                ids.append(0)
                self._region_meshes.append(None)
                continue
            sub = o.trimesh.submesh([np.asarray(rf)], append=True, repair=False)
            m = wp.Mesh(points=wp.array(np.asarray(sub.vertices, np.float32), dtype=wp.vec3, device=device),
                        indices=wp.array(np.asarray(sub.faces, np.int32).reshape(-1), dtype=wp.int32, device=device))
            self._region_meshes.append(m)
            ids.append(int(m.id))
        s = ObjectBatch()
        s.mesh = wp.array([o.warp_mesh(device).id for o in objects], dtype=wp.uint64, device=device)
        s.winding = wp.array([1 if o.use_winding else 0 for o in objects], dtype=int, device=device)
        s.shell = wp.array([o.half_thickness for o in objects], dtype=float, device=device)
        s.com = wp.array(np.array([o.center_of_mass for o in objects], np.float32), dtype=wp.vec3, device=device)
        s.inv_size = wp.array(np.array([1.0 / o.size for o in objects], np.float32), dtype=float, device=device)
        s.max_dist = wp.array(np.array([o.size for o in objects], np.float32), dtype=float, device=device)
        # the AABB that holds every inside point (a shell's wall reaches half its thickness past the surface)
        s.lower = wp.array(np.array([o.bounds[0] - 1e-4 - o.half_thickness for o in objects], np.float32), dtype=wp.vec3,
                           device=device)
        s.upper = wp.array(np.array([o.bounds[1] + 1e-4 + o.half_thickness for o in objects], np.float32), dtype=wp.vec3,
                           device=device)
        s.region_mesh = wp.array(np.array(ids, np.uint64), dtype=wp.uint64, device=device)
        flags = []
        for o, rf in zip(objects, region_faces):
            f = np.zeros(len(o.trimesh.faces), np.uint8)
            if rf is not None:
                f[np.asarray(rf)] = 1
            flags.append(f)
        s.region_face = wp.array(np.concatenate(flags), dtype=wp.uint8, device=device)
        s.face_start = wp.array(np.cumsum([0] + [len(f) for f in flags[:-1]]).astype(np.int32), dtype=int, device=device)
        s.samples = wp.array(samples, dtype=wp.vec3, device=device)
        grids = [o.coarse_sdf(device=device) for o in objects]
        starts = np.cumsum([0] + [g.values.size for g in grids[:-1]])
        s.grid = wp.array(np.concatenate([g.values.reshape(-1) for g in grids]), dtype=float, device=device)
        s.grid_start = wp.array(starts.astype(np.int32), dtype=int, device=device)
        s.grid_dims = wp.array(np.array([g.dims for g in grids], np.int32), dtype=wp.vec3i, device=device)
        s.grid_origin = wp.array(np.array([g.origin for g in grids], np.float32), dtype=wp.vec3, device=device)
        s.grid_h = wp.array(np.array([g.h for g in grids], np.float32), dtype=float, device=device)
        self.samples_np = samples
        self.struct = s

    @staticmethod
    def _samples(obj, region_faces, n: int, frac: float, seed: int, method: str = "fps") -> np.ndarray:
        """Surface samples (farthest-point or uniform); with a region, ``frac`` of them on the region's faces
        (where the hand is: thin parts such as a mug handle would otherwise get a few dozen samples)."""
        if region_faces is None or frac <= 0 or len(region_faces) == len(obj.trimesh.faces):
            return obj.sample_surface(n, seed=seed, method=method).points
        k = int(round(n * frac))
        reg = obj.sample_surface(k, seed=seed + 17, faces=region_faces, method=method).points
        return np.concatenate([reg, obj.sample_surface(n - k, seed=seed, method=method).points])

    def bind(self, grasp_obj: np.ndarray):
        s = ObjectBatch()
        for k in ("mesh", "winding", "shell", "com", "inv_size", "max_dist", "lower", "upper", "region_mesh", "region_face",
                  "face_start", "samples", "grid", "grid_start", "grid_dims", "grid_origin", "grid_h"):
            setattr(s, k, getattr(self.struct, k))
        s.grasp_obj = wp.array(np.asarray(grasp_obj, np.int32), dtype=int, device=self.device)
        return s

