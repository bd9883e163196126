"""The shape diameter function (SDF, Shapira, Shamir and Cohen-Or 2008): the local thickness of a mesh at each face.

A cone of rays leaves every face inwards (:func:`ifg_warp.kernels.thickness.launch_inward_rays`, one Warp
launch for all faces and rays); the face's diameter is the median length of the rays that cross the inside of
the mesh and meet it again from the inside, after dropping the rays farther than a factor
``outlier_ratio`` from that first median (the paper's outlier rule). Faces where every ray failed (open meshes,
inverted patches) take the area-weighted mean of their neighbours'. The result is smoothed over face adjacency
in log space, where thickness ratios (a 4 mm wall against a 12 mm handle) are differences.
"""

from __future__ import annotations

import numpy as np
import trimesh

#: half-angle of the cone of rays around the inward normal [deg] (the paper: 120 deg cone, i.e. 60)
CONE_HALF_ANGLE_DEG = 60.0


def cone_directions(n_rays: int, half_angle_deg: float = CONE_HALF_ANGLE_DEG) -> np.ndarray:
    """(n_rays, 3) unit directions in a cone about +z (a Fibonacci spiral on the cap, the axis first)."""
    if int(n_rays) < 1:
        raise ValueError(f"n_rays must be >= 1, got {n_rays}")
    if not 0.0 <= float(half_angle_deg) < 90.0:
        raise ValueError(f"half_angle_deg must lie in [0, 90), got {half_angle_deg}")
    n = int(n_rays)
    i = np.arange(n, dtype=np.float64)
    cos_max = np.cos(np.radians(half_angle_deg))
    z = 1.0 - (1.0 - cos_max) * i / max(n - 1, 1)  # uniform in solid angle over the cap
    r = np.sqrt(np.clip(1.0 - z * z, 0.0, None))
    phi = i * np.pi * (3.0 - np.sqrt(5.0))
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def face_frames(tm: trimesh.Trimesh) -> np.ndarray:
    """(F, 3, 3) frames whose columns are two unit tangents and the inward unit normal of each face."""
    n = -np.asarray(tm.face_normals, dtype=np.float64)
    a = np.where(np.abs(n[:, :1]) < 0.9, np.array([[1.0, 0.0, 0.0]]), np.array([[0.0, 1.0, 0.0]]))
    t1 = np.cross(n, a)
    t1 /= np.maximum(np.linalg.norm(t1, axis=1, keepdims=True), 1e-300)
    t2 = np.cross(n, t1)
    return np.stack([t1, t2, n], axis=2)


def inward_ray_lengths(mesh, n_rays: int = 24, half_angle_deg: float = CONE_HALF_ANGLE_DEG, device=None) -> np.ndarray:
    """(F, n_rays) float64 inside length of each face's rays [m]; NaN where a ray found no inside wall."""
    import warp as wp

    from ..kernels.thickness import launch_inward_rays
    from ..runtime import init_warp, resolve_device

    tm = getattr(mesh, "trimesh", mesh)
    if not isinstance(tm, trimesh.Trimesh) or len(tm.faces) == 0:
        raise ValueError("shape diameter: mesh must be a non-empty trimesh.Trimesh or ObjectMesh")
    init_warp()
    dev = resolve_device(device)
    diag = float(np.linalg.norm(np.ptp(tm.vertices, axis=0)))
    v = np.ascontiguousarray(tm.vertices, dtype=np.float32)
    f = np.ascontiguousarray(tm.faces, dtype=np.int32).reshape(-1)
    wm = wp.Mesh(points=wp.array(v, dtype=wp.vec3, device=dev), indices=wp.array(f, dtype=wp.int32, device=dev))
    F = len(tm.faces)
    dirs = cone_directions(n_rays, half_angle_deg)
    out = wp.empty((F, len(dirs)), dtype=float, device=dev)
    launch_inward_rays(wm.id, wp.array(np.asarray(tm.triangles_center, np.float32), dtype=wp.vec3, device=dev),
                       wp.array(face_frames(tm).astype(np.float32), dtype=wp.mat33, device=dev),
                       wp.array(dirs.astype(np.float32), dtype=wp.vec3, device=dev), 1e-6 * diag, 2.0 * diag, out,
                       device=dev)
    d = out.numpy().astype(np.float64)
    d[d < 0] = np.nan
    return d


def face_adjacency_lists(tm: trimesh.Trimesh) -> list[np.ndarray]:
    """Face -> int array of the faces sharing an edge with it."""
    adj = np.asarray(tm.face_adjacency, dtype=np.int64).reshape(-1, 2)
    F = len(tm.faces)
    both = np.concatenate([adj, adj[:, ::-1]])
    order = np.argsort(both[:, 0], kind="stable")
    both = both[order]
    starts = np.searchsorted(both[:, 0], np.arange(F + 1))
    return [both[starts[i]:starts[i + 1], 1] for i in range(F)]


def smooth_over_faces(tm: trimesh.Trimesh, values: np.ndarray, iters: int, weight: float = 0.5) -> np.ndarray:
    """``iters`` rounds of value <- (1 - weight) value + weight * area-weighted mean over edge neighbours."""
    x = np.asarray(values, dtype=np.float64).copy()
    if iters <= 0 or len(tm.face_adjacency) == 0:
        return x
    adj = np.asarray(tm.face_adjacency, dtype=np.int64)
    area = np.asarray(tm.area_faces, dtype=np.float64)
    F = len(x)
    for _ in range(int(iters)):
        acc = np.zeros(F)
        wsum = np.zeros(F)
        np.add.at(acc, adj[:, 0], area[adj[:, 1]] * x[adj[:, 1]])
        np.add.at(wsum, adj[:, 0], area[adj[:, 1]])
        np.add.at(acc, adj[:, 1], area[adj[:, 0]] * x[adj[:, 0]])
        np.add.at(wsum, adj[:, 1], area[adj[:, 0]])
        nb = np.where(wsum > 0, acc / np.maximum(wsum, 1e-300), x)
        x = (1.0 - weight) * x + weight * nb
    return x


def shape_diameter(mesh, *, n_rays: int = 24, half_angle_deg: float = CONE_HALF_ANGLE_DEG,
                   outlier_ratio: float = 2.0, smooth_iters: int = 4, device=None) -> np.ndarray:
    """(F,) float64 shape diameter of each face [m] (see the module docstring).

    Args:
        mesh: ``trimesh.Trimesh`` or ``ObjectMesh`` (closed and outward-wound for meaningful values).
        n_rays: rays per face; half_angle_deg: their cone's half-angle about the inward normal [deg].
        outlier_ratio: rays longer than ``ratio x`` or shorter than ``1 / ratio x`` the first median are dropped.
        smooth_iters: rounds of log-space smoothing over face adjacency (0 = raw values).
        device: Warp device of the ray casts.

    Raises ``ValueError`` when no ray of any face found an inside wall (not a closed surface).
    """
    if not float(outlier_ratio) > 1.0:
        raise ValueError(f"outlier_ratio must be > 1, got {outlier_ratio}")
    tm = getattr(mesh, "trimesh", mesh)
    d = inward_ray_lengths(tm, n_rays, half_angle_deg, device)
    with np.errstate(all="ignore"):
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            med = np.nanmedian(d, axis=1)
            keep = (d <= outlier_ratio * med[:, None]) & (d >= med[:, None] / outlier_ratio)
            sdf = np.nanmedian(np.where(keep, d, np.nan), axis=1)
    ok = np.isfinite(sdf) & (sdf > 0)
    if not ok.any():
        raise ValueError("shape diameter: no inward ray met the mesh from the inside; the mesh is not a closed, "
                         "outward-wound surface (repair it with load_object(repair=True))")
    log = np.where(ok, np.log(np.where(ok, sdf, 1.0)), np.nan)
    if not ok.all():  # fill failed faces from their neighbours, ring by ring
        nbrs = face_adjacency_lists(tm)
        area = np.asarray(tm.area_faces, dtype=np.float64)
        fill = float(np.average(log[ok], weights=area[ok]))
        for _ in range(64):
            bad = np.nonzero(~np.isfinite(log))[0]
            if bad.size == 0:
                break
            new = log.copy()
            for f in bad:
                nb = nbrs[f][np.isfinite(log[nbrs[f]])]
                if nb.size:
                    new[f] = np.average(log[nb], weights=area[nb] + 1e-300)
            if np.array_equal(np.isfinite(new), np.isfinite(log)):
                new[~np.isfinite(new)] = fill  # faces with no finite neighbour at all
            log = new
    return np.exp(smooth_over_faces(tm, log, smooth_iters))
