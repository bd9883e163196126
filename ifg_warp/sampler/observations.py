"""What a depth camera sees of an object: depth images ray-cast by the project's renderer, a sensor noise model,
back-projection to a point cloud, and clouds from a user's depth image or point-cloud file.

Conventions: pinhole cameras as :mod:`ifg_warp.rendering.cameras` (OpenCV: x right, y down, z forward; depth =
camera-frame z [m], 0 where nothing was hit). Points come back in the **object frame** (the mesh's frame, metres)
or the **camera frame**. The sampler feeds a model the cloud in a frame centred on the cloud (:func:`centre_cloud`),
so a grasp predicted there moves back to the object by adding the centre.

Noise model (:class:`DepthNoiseCfg`): per pixel, Gaussian depth noise of standard deviation ``sigma0 + sigma2 z^2``
(the range-squared growth of structured-light and stereo sensors), a fraction ``dropout`` of the valid pixels set
to 0, and edge flyers: a pixel next to a depth jump larger than ``edge_jump`` takes, with probability
``edge_flyer``, a depth between its own and its neighbour's.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..config_io import Checks, ConfigIO


class ObservationError(ValueError):
    """A depth image, intrinsics or point-cloud file that cannot be turned into a cloud."""


@dataclass
class DepthNoiseCfg(ConfigIO):
    """Depth sensor noise.

    Attributes:
        sigma0: depth noise standard deviation at zero range [m].
        sigma2: growth of the standard deviation with the squared range [1/m] (sigma = sigma0 + sigma2 z^2).
        dropout: fraction of the valid pixels dropped (depth 0), in [0, 1].
        edge_jump: a depth step between neighbours larger than this is an edge [m].
        edge_flyer: probability that an edge pixel becomes a flyer (a depth between the two sides), in [0, 1].
    """

    sigma0: float = 0.001
    sigma2: float = 0.002
    dropout: float = 0.02
    edge_jump: float = 0.02
    edge_flyer: float = 0.3

    def __post_init__(self) -> None:
        c = Checks(self)
        c.nonnegative("sigma0", "sigma2")
        c.fraction("dropout", "edge_flyer")
        c.positive("edge_jump")


@dataclass
class ObservationCfg(ConfigIO):
    """Single- or multi-view depth observations of an object.

    Attributes:
        n_views: cameras (1: a single view, the default).
        width, height: image size [px].
        fov_deg: field of view of the smaller image side [deg].
        distance: camera distance from the object's bounding-sphere centre [m] (None: the object fills the view).
        elevation_deg: (lo, hi) camera elevations above the horizontal plane [deg].
        noise: the sensor noise (None: perfect depth).
        max_points: the cloud is subsampled to at most this many points (3,000 as Get a Grip).
    """

    n_views: int = 1
    width: int = 320
    height: int = 240
    fov_deg: float = 45.0
    distance: float | None = 0.6
    elevation_deg: tuple[float, float] = (20.0, 60.0)
    noise: DepthNoiseCfg | None = field(default_factory=DepthNoiseCfg)
    max_points: int = 3000

    def __post_init__(self) -> None:
        c = Checks(self)
        c.integer("n_views", "width", "height", "max_points", lo=1)
        c.number("fov_deg", lo=0, hi=179, lo_open=True, hi_open=True)
        c.positive("distance", optional=True)
        c.interval("elevation_deg", lo=-90, hi=90)
        if isinstance(self.noise, dict):
            self.noise = DepthNoiseCfg.from_dict(self.noise)


@dataclass
class Observation:
    """Depth views of an object and the cloud they give.

    Attributes:
        points: (P, 3) float32 cloud in the object frame [m] (the target's pixels of every view).
        view: (P,) int32 view of each point.
        depth: (V, H, W) float32 depth images [m], noise included, 0 = no return.
        mask: (V, H, W) bool pixels of the target (before noise: where the object was hit).
        cameras: the :class:`~ifg_warp.rendering.Cameras` of the views.
    """

    points: np.ndarray
    view: np.ndarray
    depth: np.ndarray
    mask: np.ndarray
    cameras: object


def add_depth_noise(depth: np.ndarray, cfg: DepthNoiseCfg, rng: np.random.Generator) -> np.ndarray:
    """``depth`` (..., H, W) [m] with the noise of ``cfg`` (a new array; 0 stays 0 except for flyers)."""
    d = np.array(depth, np.float64, copy=True)
    valid = d > 0
    d[valid] += rng.normal(size=int(valid.sum())) * (cfg.sigma0 + cfg.sigma2 * d[valid] ** 2)
    if cfg.edge_flyer > 0:
        for axis in (-1, -2):
            nb = np.roll(d, 1, axis=axis)
            edge = valid & (np.roll(valid, 1, axis=axis)) & (np.abs(nb - d) > cfg.edge_jump)
            first = [slice(None)] * d.ndim
            first[axis] = 0
            edge[tuple(first)] = False  # np.roll wraps around: the first row / column has no neighbour before it
            edge &= rng.random(d.shape) < cfg.edge_flyer
            t = rng.random(d.shape)
            d = np.where(edge, d + t * (nb - d), d)
    if cfg.dropout > 0:
        d[valid & (rng.random(d.shape) < cfg.dropout)] = 0.0
    d[d < 0] = 0.0
    return d.astype(np.float32)


def backproject(depth: np.ndarray, K: np.ndarray, *, mask: np.ndarray | None = None,
                cam_to_world: np.ndarray | None = None) -> np.ndarray:
    """The (P, 3) float64 points of one depth image (H, W) [m] with intrinsics ``K`` (3, 3) [px]: camera frame, or
    the world / object frame with ``cam_to_world`` (4, 4). Pixels with depth <= 0, non-finite, or outside ``mask``
    are skipped."""
    depth = np.asarray(depth, np.float64)
    K = np.asarray(K, np.float64)
    if depth.ndim != 2:
        raise ObservationError(f"a depth image is (H, W), got shape {depth.shape}")
    if K.shape != (3, 3) or not np.isfinite(K).all() or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise ObservationError(f"intrinsics K must be a 3x3 matrix with positive fx, fy, got {K.tolist()}")
    keep = np.isfinite(depth) & (depth > 0)
    if mask is not None:
        mask = np.asarray(mask, bool)
        if mask.shape != depth.shape:
            raise ObservationError(f"mask shape {mask.shape} differs from the depth image's {depth.shape}")
        keep &= mask
    ii, jj = np.nonzero(keep)
    z = depth[ii, jj]
    pts = np.stack([(jj - K[0, 2]) * z / K[0, 0], (ii - K[1, 2]) * z / K[1, 1], z], axis=1)
    if cam_to_world is not None:
        T = np.asarray(cam_to_world, np.float64)
        if T.shape != (4, 4):
            raise ObservationError(f"cam_to_world must be a 4x4 matrix, got shape {T.shape}")
        pts = pts @ T[:3, :3].T + T[:3, 3]
    return pts


def subsample(points: np.ndarray, n: int, rng: np.random.Generator, *extra: np.ndarray):
    """At most ``n`` rows of ``points`` (and of each ``extra`` array alike), drawn without replacement."""
    if len(points) <= n:
        return (points, *extra) if extra else points
    idx = np.sort(rng.choice(len(points), n, replace=False))
    return (points[idx], *(e[idx] for e in extra)) if extra else points[idx]


def observation_cameras(obj, cfg: ObservationCfg, rng: np.random.Generator):
    """``cfg.n_views`` cameras around ``obj`` at random azimuths and elevations in ``cfg.elevation_deg``."""
    from ..rendering import Cameras, look_at
    from ..rendering.cameras import bounding_sphere

    c, r = bounding_sphere(obj)
    lo, hi = np.deg2rad(cfg.elevation_deg)
    el = rng.uniform(lo, hi, cfg.n_views)
    az = rng.uniform(0.0, 2.0 * np.pi, cfg.n_views)
    dirs = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], axis=1)
    f = 0.5 * min(cfg.width, cfg.height) / np.tan(np.deg2rad(cfg.fov_deg) / 2.0)
    dist = cfg.distance if cfg.distance is not None else 1.1 * r / np.sin(np.deg2rad(cfg.fov_deg) / 2.0)
    eye = c[None] + dist * dirs
    return Cameras(eye, look_at(eye, c), f, f, (cfg.width - 1) / 2.0, (cfg.height - 1) / 2.0, cfg.width, cfg.height)


def observe(obj, cfg: ObservationCfg | None = None, *, seed: int = 0, cameras=None, device=None,
            keep_faces=None) -> Observation:
    """Depth views of ``obj`` (an ``ObjectMesh`` or ``trimesh.Trimesh``, metres) from random cameras (or the given
    ``cameras``), with the sensor noise of ``cfg.noise``, back-projected to one cloud in the object frame and
    subsampled to ``cfg.max_points``. ``keep_faces``: face indices of the target (the rest of the mesh is rendered,
    so it occludes, but its pixels are left out of the mask and the cloud). The same seed gives the same
    observation."""
    from ..rendering import render

    cfg = cfg or ObservationCfg()
    rng = np.random.default_rng(seed)
    cams = cameras if cameras is not None else observation_cameras(obj, cfg, rng)
    res = render(obj, cams, device=device, outputs=("depth",))
    depth = np.asarray(res.depth, np.float32)
    fid = np.asarray(res.face_ids)
    if keep_faces is None:
        mask = fid >= 0
    else:
        n_faces = len(getattr(obj, "trimesh", obj).faces)
        keep = np.zeros(n_faces + 1, bool)  # the last entry: no hit (-1)
        kf = np.asarray(keep_faces, np.int64).reshape(-1)
        if kf.size and (kf.min() < 0 or kf.max() >= n_faces):
            raise ObservationError(f"keep_faces holds face indices outside [0, {n_faces})")
        keep[kf] = True
        mask = keep[fid]
    if cfg.noise is not None:
        depth = add_depth_noise(depth, cfg.noise, rng)
    pts, views = [], []
    for v in range(cams.n_views):
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = cams.rotations[v], cams.positions[v]
        p = backproject(depth[v], cams.K, mask=mask[v], cam_to_world=T)
        pts.append(p)
        views.append(np.full(len(p), v, np.int32))
    points, view = np.concatenate(pts), np.concatenate(views)
    points, view = subsample(points, cfg.max_points, rng, view)
    return Observation(points=points.astype(np.float32), view=view, depth=depth, mask=mask, cameras=cams)


def observe_scene(scene_mesh, target: str, cfg: ObservationCfg | None = None, *, seed: int = 0, device=None
                  ) -> Observation:
    """Depth views of one object of a tabletop scene (a :class:`~ifg_warp.scenes.SceneMesh`, world frame, +z up):
    cameras placed around the target as :func:`observe` places them (``cfg.elevation_deg`` above the table), the
    whole scene rendered (the neighbours and the table occlude), the cloud cut to the target's pixels (the
    instance mask a segmenter would give). Points in the **world frame** [m]: a sampler trained with
    ``TrainCfg.yaw_augmentation`` takes them as they are; its grasps come back in the world frame
    (``scene_mesh.poses[i]`` maps the target's object frame to it)."""
    cfg = cfg or ObservationCfg()
    faces = scene_mesh.object_faces(target)  # refuses an unknown target, naming the scene's objects
    tm = scene_mesh.trimesh
    part = tm.submesh([faces], append=True)
    cams = observation_cameras(part, cfg, np.random.default_rng(seed))
    return observe(tm, cfg, seed=seed, cameras=cams, device=device, keep_faces=faces)


def centre_cloud(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(points - centre, centre)`` with the centre of the cloud's bounding box [m]; an empty cloud is an error."""
    p = np.asarray(points, np.float64).reshape(-1, 3)
    if len(p) == 0:
        raise ObservationError("the cloud is empty: the camera saw none of the object")
    c = 0.5 * (p.min(0) + p.max(0))
    return p - c, c


def load_point_cloud(path) -> np.ndarray:
    """A point cloud file as (P, 3) float64 [file units]: ``.npy`` (P, 3), ``.npz`` (its ``points`` array), or any
    point / mesh format trimesh reads (``.ply``, ``.xyz``, ``.obj``, ...: the vertices). Non-finite rows are dropped."""
    import trimesh

    p = Path(path)
    if not p.is_file():
        raise ObservationError(f"point cloud file {str(p)!r} does not exist")
    try:
        if p.suffix == ".npy":
            a = np.load(p, allow_pickle=False)
        elif p.suffix == ".npz":
            with np.load(p, allow_pickle=False) as z:
                if "points" not in z:
                    raise ObservationError(f"{str(p)!r} holds no 'points' array (it has {sorted(z.files)})")
                a = z["points"]
        else:
            g = trimesh.load(p, process=False)
            a = g.vertices if hasattr(g, "vertices") else np.concatenate([x.vertices for x in g.geometry.values()])
    except ObservationError:
        raise
    except Exception as e:
        raise ObservationError(f"cannot read point cloud {str(p)!r}: {type(e).__name__}: {e}") from e
    a = np.asarray(a, np.float64)
    if a.ndim != 2 or a.shape[1] != 3:
        raise ObservationError(f"a point cloud is a (P, 3) array, {str(p)!r} holds shape {a.shape}")
    a = a[np.isfinite(a).all(1)]
    if len(a) == 0:
        raise ObservationError(f"{str(p)!r} holds no finite point")
    return a
